"""Pydantic models of the floor-plan JSON format.

A plan is a set of disk obstacles (walls are rows of overlapping disks, furniture a disk or a few), named
destinations and optional defaults for the chair and the controller gains. Lengths are metres when
``units`` is ``"m"``; the paper's examples keep its unitless numbers and say ``"units": "paper"``.

The models are strict (no string-to-number coercion, no unknown keys) because a typo in a hand-edited
plan must fail loudly rather than silently fall back to a default.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from floorplans.errors import FloorPlanError, Issue

_LENGTH = "metres (the paper's length unit when units is 'paper')"

_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class Obstacle(BaseModel):
    """A solid disk O_k (paper eq. 9): a piece of wall, furniture or a column."""

    model_config = _STRICT

    x: FiniteFloat = Field(description=f"x of the disk centre o_k1, {_LENGTH}")
    y: FiniteFloat = Field(description=f"y of the disk centre o_k2, {_LENGTH}")
    radius: PositiveFloat = Field(description=f"disk radius r_Ok > 0, {_LENGTH}")
    label: str | None = Field(
        default=None, description="what the disk is, for people and plots, e.g. 'wall', 'dining table 2'"
    )
    beta: PositiveFloat | None = Field(
        default=None,
        description=(
            "obstacle-avoidance parameter β_k > 0 for this disk (paper eq. 13), in m² (paper: length²) "
            "since it multiplies H/W_k; omitted = the run's default beta"
        ),
    )


class Destination(BaseModel):
    """A named point the chair's centre can be sent to (the target centre (a, b), paper eq. 10)."""

    model_config = _STRICT

    name: str = Field(description="unique name, matched case-insensitively, e.g. 'dining room'")
    x: FiniteFloat = Field(description=f"x of the target point, {_LENGTH}")
    y: FiniteFloat = Field(description=f"y of the target point, {_LENGTH}")

    @model_validator(mode="before")
    @classmethod
    def _strip_name(cls, data: object) -> object:
        # Names are keys people type; surrounding blanks are never meant.
        if isinstance(data, dict) and isinstance(data.get("name"), str):
            return {**data, "name": data["name"].strip()}
        return data

    @property
    def key(self) -> str:
        """The form used to compare names: stripped and case-folded."""
        return self.name.strip().casefold()


class Chair(BaseModel):
    """Default chair geometry for the plan (paper Fig. 2, eqs 1 and 21-23)."""

    model_config = _STRICT

    wheelbase: PositiveFloat = Field(description=f"distance ς between the two drive wheels, {_LENGTH}")
    wheel_radius: PositiveFloat = Field(description=f"drive-wheel radius r, {_LENGTH}")
    eta: PositiveFloat = Field(
        description=(
            f"distance η from the axle centre to the chair's centre point, {_LENGTH}; must be > 0 "
            "because steering that offset point is what makes the chair controllable by eq. 20"
        )
    )
    max_wheel_speed: PositiveFloat = Field(
        description="largest wheel angular velocity v_Rmax = v_Lmax, rad/s (paper: rad per time unit)"
    )

    @property
    def protective_radius(self) -> float:
        """r_w = sqrt((ς/2)² + (η + r)²): the disk enclosing the chair (after paper eq. 1)."""
        return math.hypot(self.wheelbase / 2, self.eta + self.wheel_radius)


class Gains(BaseModel):
    """Default controller parameters (paper eqs 11, 13, 22-23)."""

    model_config = _STRICT

    alpha: PositiveFloat = Field(description="target-convergence parameter α > 0 (eq. 11), a dimensionless weight")
    beta: PositiveFloat = Field(
        description="default obstacle-avoidance parameter β_k > 0 (eq. 13), m², for obstacles without their own"
    )
    chi: PositiveFloat = Field(
        description=(
            "χ > 0 in the wheel-speed bound (eqs 21-23), in the units of f and g (m); "
            "larger = gentler approach to the target"
        )
    )


class FloorPlan(BaseModel):
    """A floor: obstacles, named destinations and optional chair/gains defaults."""

    model_config = _STRICT

    name: str = Field(min_length=1, description="human-readable name of the floor")
    units: Literal["m", "paper"] = Field(
        description="'m' = all lengths in metres; 'paper' = the paper's unitless numbers (its examples)"
    )
    obstacles: list[Obstacle] = Field(default_factory=list, description="solid disks the chair must avoid")
    destinations: list[Destination] = Field(
        min_length=1, description="named target points; at least one, names unique case-insensitively"
    )
    chair: Chair | None = Field(default=None, description="default chair geometry for runs on this floor")
    gains: Gains | None = Field(default=None, description="default controller gains for runs on this floor")

    @model_validator(mode="after")
    def _check_consistency(self) -> FloorPlan:
        issues = [*self._name_issues(), *self._inside_obstacle_issues()]
        if issues:
            # FloorPlanError is a ValueError, so pydantic wraps it; parse_plan unwraps it again.
            raise FloorPlanError(issues)
        return self

    def _name_issues(self) -> list[Issue]:
        issues: list[Issue] = []
        first_index_by_key: dict[str, int] = {}
        for index, destination in enumerate(self.destinations):
            path = f"destinations[{index}].name"
            if not destination.name:
                issues.append((path, "must not be empty"))
                continue
            earlier = first_index_by_key.setdefault(destination.key, index)
            if earlier != index:
                first = f"destinations[{earlier}] {self.destinations[earlier].name!r}"
                message = f"duplicate destination name {destination.name!r} (same as {first})"
                issues.append((path, message))
        return issues

    def _inside_obstacle_issues(self) -> list[Issue]:
        # A chair's centre can never be inside a solid disk: such a destination is a typo in x or y.
        issues: list[Issue] = []
        for index, destination in enumerate(self.destinations):
            for obstacle_index, obstacle in enumerate(self.obstacles):
                if math.hypot(destination.x - obstacle.x, destination.y - obstacle.y) < obstacle.radius:
                    where = f"centre ({destination.x:g}, {destination.y:g}) of {destination.name!r}"
                    issues.append(
                        (
                            f"destinations[{index}]",
                            f"{where} is inside {_describe_obstacle(obstacle_index, obstacle)}",
                        )
                    )
        return issues

    # ----- look-ups -------------------------------------------------------------------------------

    def destination(self, name: str) -> Destination:
        """The destination called ``name`` (case-insensitive, surrounding blanks ignored)."""
        key = name.strip().casefold()
        for destination in self.destinations:
            if destination.key == key:
                return destination
        known = ", ".join(destination.name for destination in self.destinations)
        raise FloorPlanError(f"unknown destination {name!r}; known: {known}")

    @property
    def destination_names(self) -> list[str]:
        return [destination.name for destination in self.destinations]

    def obstacle_arrays(self, default_beta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, radius, beta) as float64 arrays, one entry per obstacle, for the planner's Scene.

        Obstacles without their own beta get ``default_beta`` (usually the run's gains.beta).
        """
        if not (math.isfinite(default_beta) and default_beta > 0):
            raise ValueError(f"default_beta must be a finite number > 0, got {default_beta!r}")
        count = len(self.obstacles)
        x = np.fromiter((o.x for o in self.obstacles), dtype=np.float64, count=count)
        y = np.fromiter((o.y for o in self.obstacles), dtype=np.float64, count=count)
        radius = np.fromiter((o.radius for o in self.obstacles), dtype=np.float64, count=count)
        beta = np.fromiter(
            (default_beta if o.beta is None else o.beta for o in self.obstacles),
            dtype=np.float64,
            count=count,
        )
        return x, y, radius, beta

    def clearance_problems(self, protective_radius: float) -> list[str]:
        """Destinations where a chair of protective radius r_w could not stand.

        A chair centred on a destination overlaps obstacle k when the centre is within r_Ok + r_w of
        o_k (W_k <= 0 in paper eq. 12); the planner would reject such a trip before moving.
        """
        if not (math.isfinite(protective_radius) and protective_radius >= 0):
            raise ValueError(f"protective_radius must be a finite number >= 0, got {protective_radius!r}")
        problems: list[str] = []
        for destination in self.destinations:
            for obstacle_index, obstacle in enumerate(self.obstacles):
                distance = math.hypot(destination.x - obstacle.x, destination.y - obstacle.y)
                needed = obstacle.radius + protective_radius
                if distance <= needed:
                    problems.append(
                        f"destination {destination.name!r} at ({destination.x:g}, {destination.y:g}) is "
                        f"{distance:.3g} from the centre of {_describe_obstacle(obstacle_index, obstacle)}; "
                        f"a chair needs more than {obstacle.radius:.3g} + {protective_radius:.3g} "
                        f"= {needed:.3g}"
                    )
        return problems

    def bounds(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) enclosing every obstacle disk and destination, grown by ``margin``."""
        xs_low = [o.x - o.radius for o in self.obstacles] + [d.x for d in self.destinations]
        xs_high = [o.x + o.radius for o in self.obstacles] + [d.x for d in self.destinations]
        ys_low = [o.y - o.radius for o in self.obstacles] + [d.y for d in self.destinations]
        ys_high = [o.y + o.radius for o in self.obstacles] + [d.y for d in self.destinations]
        return (min(xs_low) - margin, min(ys_low) - margin, max(xs_high) + margin, max(ys_high) + margin)

    # ----- serialisation --------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The JSON-ready dict; unset optional fields are left out rather than written as null."""
        return self.model_dump(mode="json", exclude_none=True)

    def to_json(self, indent: int | None = 2) -> str:
        return self.model_dump_json(indent=indent, exclude_none=True)


def _describe_obstacle(index: int, obstacle: Obstacle) -> str:
    label = f" ({obstacle.label!r})" if obstacle.label else ""
    return f"obstacles[{index}]{label} at ({obstacle.x:g}, {obstacle.y:g}) radius {obstacle.radius:g}"
