"""Pydantic models of the floor-plan JSON format.

A plan is a set of disk obstacles (furniture as a disk or a few, columns), walls as thick line segments,
named destinations and optional defaults for the chair and the controller gains. Lengths are metres when
``units`` is ``"m"``; the paper's examples keep its unitless numbers and say ``"units": "paper"``.

The models are strict (no string-to-number coercion, no unknown keys) because a typo in a hand-edited
plan must fail loudly rather than silently fall back to a default.
"""

from __future__ import annotations

import itertools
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


class Wall(BaseModel):
    """A straight wall: the segment (x1, y1)-(x2, y2) grown by half its thickness on every side.

    The planner avoids it with the minimum-distance form of the authors' later LbCS papers,
    W = ½(|x − P(x)|² − (r_w + thickness/2)²) with P(x) the closest point of the segment; so the
    solid part is a capsule (rounded ends), and the clear width of a door between two collinear walls
    is the distance between their facing ends minus half of each thickness.
    """

    model_config = _STRICT

    x1: FiniteFloat = Field(description=f"x of the segment's first end (on the wall's centre line), {_LENGTH}")
    y1: FiniteFloat = Field(description=f"y of the segment's first end, {_LENGTH}")
    x2: FiniteFloat = Field(description=f"x of the segment's second end, {_LENGTH}")
    y2: FiniteFloat = Field(description=f"y of the segment's second end, {_LENGTH}")
    thickness: PositiveFloat = Field(
        description=f"wall thickness > 0, {_LENGTH}; the solid part reaches thickness/2 from the segment"
    )
    label: str | None = Field(default=None, description="what the wall is, for people and plots, e.g. 'corridor wall'")
    beta: PositiveFloat | None = Field(
        default=None,
        description=(
            "obstacle-avoidance parameter β > 0 for this wall, in m² (paper: length²) like a disk's β_k; "
            "omitted = the run's default beta"
        ),
    )

    @model_validator(mode="after")
    def _check_length(self) -> Wall:
        # A zero-length wall would be a disk in disguise (and has no direction for door checks).
        if not (0.0 < self.length < math.inf):
            ends = f"from ({self.x1:g}, {self.y1:g}) to ({self.x2:g}, {self.y2:g})"
            # Path "" = this wall: the loader prefixes it with walls[i].
            raise FloorPlanError([("", f"segment length must be > 0 and finite, got {self.length!r} {ends}")])
        return self

    @property
    def length(self) -> float:
        """Length of the centre-line segment, in the plan's units."""
        return math.hypot(self.x2 - self.x1, self.y2 - self.y1)

    def distance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the centre-line segment (not to the wall's surface)."""
        dx, dy = self.x2 - self.x1, self.y2 - self.y1
        # Divided by the length twice rather than by dx² + dy², which can underflow to 0 for a tiny wall.
        along = ((x - self.x1) * dx + (y - self.y1) * dy) / self.length / self.length
        t = min(1.0, max(0.0, along))
        return math.hypot(x - (self.x1 + t * dx), y - (self.y1 + t * dy))


class Spot(BaseModel):
    """One place a chair can park at a destination: a point for the chair's centre and how it faces."""

    model_config = _STRICT

    x: FiniteFloat = Field(description=f"x of the chair's centre point when parked here, {_LENGTH}")
    y: FiniteFloat = Field(description=f"y of the chair's centre point when parked here, {_LENGTH}")
    theta: FiniteFloat | None = Field(
        default=None,
        description="heading to turn to on arrival, radians from the +x axis counter-clockwise (e.g. facing "
        "the table); omitted = arrive facing whichever way the approach left the chair",
    )


class Destination(BaseModel):
    """A named place chairs are sent to (the target centre (a, b), paper eq. 10), with its parking spots."""

    model_config = _STRICT

    name: str = Field(description="unique name, matched case-insensitively, e.g. 'dining room'")
    x: FiniteFloat = Field(description=f"x of the target point (the one spot when `spots` is absent), {_LENGTH}")
    y: FiniteFloat = Field(description=f"y of the target point (the one spot when `spots` is absent), {_LENGTH}")
    spots: list[Spot] | None = Field(
        default=None,
        min_length=1,
        description="parking spots, each a pose; a trip takes the first one, in this order, that no chair "
        "stands on and no other trip has claimed — list the ones farthest from the door first",
    )

    def spot_poses(self) -> list[tuple[float, float, float | None]]:
        """(x, y, θ or None) of every spot; the destination's own point when it lists none."""
        if not self.spots:
            return [(self.x, self.y, None)]
        return [(spot.x, spot.y, spot.theta) for spot in self.spots]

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
    walls: list[Wall] = Field(
        default_factory=list,
        description="walls as thick line segments the chair must avoid; omitted when there are none",
    )
    destinations: list[Destination] = Field(
        min_length=1, description="named target points; at least one, names unique case-insensitively"
    )
    chair: Chair | None = Field(default=None, description="default chair geometry for runs on this floor")
    gains: Gains | None = Field(default=None, description="default controller gains for runs on this floor")

    @model_validator(mode="after")
    def _check_consistency(self) -> FloorPlan:
        issues = [*self._name_issues(), *self._inside_obstacle_issues(), *self._inside_wall_issues(),
                  *self._spot_spacing_issues()]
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

    def _points(self) -> list[tuple[str, str, float, float]]:
        """(field path, description, x, y) of every destination point and every spot."""
        points = []
        for index, destination in enumerate(self.destinations):
            points.append((f"destinations[{index}]", f"centre ({destination.x:g}, {destination.y:g}) of "
                           f"{destination.name!r}", destination.x, destination.y))
            for k, spot in enumerate(destination.spots or []):
                points.append((f"destinations[{index}].spots[{k}]", f"spot {k} ({spot.x:g}, {spot.y:g}) of "
                               f"{destination.name!r}", spot.x, spot.y))
        return points

    def _inside_obstacle_issues(self) -> list[Issue]:
        # A chair's centre can never be inside a solid disk: such a destination is a typo in x or y.
        issues: list[Issue] = []
        for path, where, x, y in self._points():
            for obstacle_index, obstacle in enumerate(self.obstacles):
                if math.hypot(x - obstacle.x, y - obstacle.y) < obstacle.radius:
                    issues.append((path, f"{where} is inside {_describe_obstacle(obstacle_index, obstacle)}"))
        return issues

    def _inside_wall_issues(self) -> list[Issue]:
        # Like a centre inside a disk: a destination inside a wall's thickness is a typo in x or y.
        issues: list[Issue] = []
        for path, where, x, y in self._points():
            for wall_index, wall in enumerate(self.walls):
                if wall.distance(x, y) < wall.thickness / 2:
                    issues.append((path, f"{where} is inside {_describe_wall(wall_index, wall)}"))
        return issues

    def _spot_spacing_issues(self) -> list[Issue]:
        # Two chairs of the plan's size parked on two spots closer than 2 r_w would overlap.
        if self.chair is None:
            return []
        needed = 2.0 * self.chair.protective_radius
        spots = [(index, k, destination.name, spot) for index, destination in enumerate(self.destinations)
                 for k, spot in enumerate(destination.spots or [])]
        issues: list[Issue] = []
        for (_, k, name, spot), (j, m, other_name, other) in itertools.combinations(spots, 2):
            distance = math.hypot(spot.x - other.x, spot.y - other.y)
            if distance < needed:
                issues.append((f"destinations[{j}].spots[{m}]",
                               f"spot {m} ({other.x:g}, {other.y:g}) of {other_name!r} is {distance:.3g} from spot {k} "
                               f"({spot.x:g}, {spot.y:g}) of {name!r}; two parked chairs of the plan's size need "
                               f"at least 2 r_w = {needed:.3g}"))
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
        _check_default_beta(default_beta)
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

    def wall_array(self, default_beta: float) -> np.ndarray:
        """The walls as a float64 array of shape (n, 6), columns x1, y1, x2, y2, thickness, beta.

        This is the planner's Scene layout for walls; walls without their own beta get ``default_beta``.
        """
        _check_default_beta(default_beta)
        rows = [(w.x1, w.y1, w.x2, w.y2, w.thickness, default_beta if w.beta is None else w.beta) for w in self.walls]
        return np.array(rows, dtype=np.float64).reshape(len(rows), 6)

    def clearance_problems(self, protective_radius: float) -> list[str]:
        """Destinations where a chair of protective radius r_w could not stand.

        A chair centred on a destination overlaps obstacle k when the centre is within r_Ok + r_w of
        o_k (W_k <= 0 in paper eq. 12), and a wall when it is within thickness/2 + r_w of the wall's
        segment; the planner would reject such a trip before moving.
        """
        if not (math.isfinite(protective_radius) and protective_radius >= 0):
            raise ValueError(f"protective_radius must be a finite number >= 0, got {protective_radius!r}")
        problems: list[str] = []
        for destination in self.destinations:
            places = [(f"destination {destination.name!r}", destination.x, destination.y)]
            places += [(f"spot {k} of destination {destination.name!r}", spot.x, spot.y)
                       for k, spot in enumerate(destination.spots or [])]
            for what, x, y in places:
                for obstacle_index, obstacle in enumerate(self.obstacles):
                    distance = math.hypot(x - obstacle.x, y - obstacle.y)
                    needed = obstacle.radius + protective_radius
                    if distance <= needed:
                        problems.append(
                            f"{what} at ({x:g}, {y:g}) is {distance:.3g} from the centre of "
                            f"{_describe_obstacle(obstacle_index, obstacle)}; a chair needs more than "
                            f"{obstacle.radius:.3g} + {protective_radius:.3g} = {needed:.3g}"
                        )
                for wall_index, wall in enumerate(self.walls):
                    distance = wall.distance(x, y)
                    needed = wall.thickness / 2 + protective_radius
                    if distance <= needed:
                        problems.append(
                            f"{what} at ({x:g}, {y:g}) is {distance:.3g} from the centre line of "
                            f"{_describe_wall(wall_index, wall)}; a chair needs more than "
                            f"{wall.thickness / 2:.3g} + {protective_radius:.3g} = {needed:.3g}"
                        )
        return problems

    def bounds(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) enclosing every obstacle disk, wall and destination, grown by ``margin``.

        A wall counts as its two ends grown by half its thickness (the box of its rounded ends).
        """
        points = [(x, y) for _, _, x, y in self._points()]
        xs_low = [o.x - o.radius for o in self.obstacles] + [p[0] for p in points]
        xs_high = [o.x + o.radius for o in self.obstacles] + [p[0] for p in points]
        ys_low = [o.y - o.radius for o in self.obstacles] + [p[1] for p in points]
        ys_high = [o.y + o.radius for o in self.obstacles] + [p[1] for p in points]
        for w in self.walls:
            half = w.thickness / 2
            xs_low.append(min(w.x1, w.x2) - half)
            xs_high.append(max(w.x1, w.x2) + half)
            ys_low.append(min(w.y1, w.y2) - half)
            ys_high.append(max(w.y1, w.y2) + half)
        return (min(xs_low) - margin, min(ys_low) - margin, max(xs_high) + margin, max(ys_high) + margin)

    # ----- serialisation --------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The JSON-ready dict; unset optional fields are left out rather than written as null, and an
        empty wall list is left out so that plans without walls read as they did before walls existed."""
        return self.model_dump(mode="json", exclude_none=True, exclude=self._empty_lists())

    def to_json(self, indent: int | None = 2) -> str:
        return self.model_dump_json(indent=indent, exclude_none=True, exclude=self._empty_lists())

    def _empty_lists(self) -> set[str]:
        return set() if self.walls else {"walls"}


def _check_default_beta(default_beta: float) -> None:
    if not (math.isfinite(default_beta) and default_beta > 0):
        raise ValueError(f"default_beta must be a finite number > 0, got {default_beta!r}")


def _describe_wall(index: int, wall: Wall) -> str:
    label = f" ({wall.label!r})" if wall.label else ""
    return (
        f"walls[{index}]{label} from ({wall.x1:g}, {wall.y1:g}) to ({wall.x2:g}, {wall.y2:g}) "
        f"thickness {wall.thickness:g}"
    )


def _describe_obstacle(index: int, obstacle: Obstacle) -> str:
    label = f" ({obstacle.label!r})" if obstacle.label else ""
    return f"obstacles[{index}]{label} at ({obstacle.x:g}, {obstacle.y:g}) radius {obstacle.radius:g}"
