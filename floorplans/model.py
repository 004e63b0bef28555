"""Pydantic models of the floor-plan JSON format.

A plan is a set of disk obstacles (furniture as a disk or a few, columns), walls as thick line segments,
named destinations and optional defaults for the chair and the controller gains. Lengths are metres when
``units`` is ``"m"``; the paper's examples keep its unitless numbers and say ``"units": "paper"``.

The models are strict (no string-to-number coercion, no unknown keys) because a typo in a hand-edited
plan must fail loudly rather than silently fall back to a default.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, model_validator

from floorplans import limits
from floorplans.errors import FloorPlanError, Issue
from floorplans.limits import Angle, Coordinate, Gain, Label, Name, Size

_LENGTH = "metres (the paper's length unit when units is 'paper')"

_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)

Wheelbase = Annotated[float, Field(ge=limits.WHEELBASE_RANGE[0], le=limits.WHEELBASE_RANGE[1], allow_inf_nan=False)]
WheelRadius = Annotated[float, Field(ge=limits.WHEEL_RADIUS_RANGE[0], le=limits.WHEEL_RADIUS_RANGE[1],
                                     allow_inf_nan=False)]
Eta = Annotated[float, Field(ge=limits.ETA_RANGE[0], le=limits.ETA_RANGE[1], allow_inf_nan=False)]
WheelSpeed = Annotated[float, Field(gt=0, le=limits.MAX_WHEEL_SPEED, allow_inf_nan=False)]


class Obstacle(BaseModel):
    """A solid disk O_k (paper eq. 9): a piece of wall, furniture or a column."""

    model_config = _STRICT

    x: Coordinate = Field(description=f"x of the disk centre o_k1, {_LENGTH}")
    y: Coordinate = Field(description=f"y of the disk centre o_k2, {_LENGTH}")
    radius: Size = Field(description=f"disk radius r_Ok, {_LENGTH}")
    label: Label | None = Field(
        default=None, description="what the disk is, for people and plots, e.g. 'wall', 'dining table 2'"
    )
    beta: Gain | None = Field(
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

    x1: Coordinate = Field(description=f"x of the segment's first end (on the wall's centre line), {_LENGTH}")
    y1: Coordinate = Field(description=f"y of the segment's first end, {_LENGTH}")
    x2: Coordinate = Field(description=f"x of the segment's second end, {_LENGTH}")
    y2: Coordinate = Field(description=f"y of the segment's second end, {_LENGTH}")
    thickness: Size = Field(
        description=f"wall thickness > 0, {_LENGTH}; the solid part reaches thickness/2 from the segment"
    )
    label: Label | None = Field(default=None,
                                description="what the wall is, for people and plots, e.g. 'corridor wall'")
    beta: Gain | None = Field(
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

    x: Coordinate = Field(description=f"x of the chair's centre point when parked here, {_LENGTH}")
    y: Coordinate = Field(description=f"y of the chair's centre point when parked here, {_LENGTH}")
    theta: Angle | None = Field(
        default=None,
        description="heading to turn to on arrival, radians from the +x axis counter-clockwise (e.g. facing "
        "the table); omitted = arrive facing whichever way the approach left the chair",
    )


class Destination(BaseModel):
    """A named place chairs are sent to (the target centre (a, b), paper eq. 10), with its parking spots."""

    model_config = _STRICT

    name: Name = Field(description="unique name, matched case-insensitively, e.g. 'dining room'")
    x: Coordinate = Field(description=f"x of the target point (the one spot when `spots` is absent), {_LENGTH}")
    y: Coordinate = Field(description=f"y of the target point (the one spot when `spots` is absent), {_LENGTH}")
    spots: list[Spot] | None = Field(
        default=None,
        min_length=1,
        max_length=limits.MAX_SPOTS_PER_DESTINATION,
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


def _limit(description: str, default: float, upper: float, unit: str) -> Any:
    return Field(default=default, gt=0, le=upper, allow_inf_nan=False,
                 description=f"{description}, {unit} (default {default:g})")


class Comfort(BaseModel):
    """How the chair may move with a person in it (beyond the paper): speed shaping keeps the chair's
    centre point to these in sampled and live runs; paper mode ignores them. The README says where the
    defaults come from (they are planner.ComfortLimits'). Safety checks override them when they must."""

    model_config = _STRICT

    speed_shaping: bool = Field(default=True, description="false: the paper's speeds (LbCS as published), "
                                                          "none of the limits below applied")
    cruise_speed: float = _limit("top speed in the open", 0.8, limits.MAX_SPEED, "m/s")
    max_accel: float = _limit("speeding up", 0.5, limits.MAX_ACCEL, "m/s²")
    max_decel: float = _limit("slowing down for a planned stop or a slower stretch; an emergency stop is not "
                              "limited", 0.7, limits.MAX_ACCEL, "m/s²")
    max_jerk: float = _limit("rate of change of the acceleration", 1.0, limits.MAX_JERK, "m/s³")
    max_yaw_rate: float = _limit("turning rate", 0.8, limits.MAX_YAW_RATE, "rad/s")
    max_yaw_accel: float = _limit("change of the turning rate", 1.0, limits.MAX_YAW_ACCEL, "rad/s²")
    max_lateral_accel: float = _limit("sideways acceleration while turning on the move (speed × turning rate)",
                                      0.5, limits.MAX_ACCEL, "m/s²")
    slow_speed: float = _limit("top speed near obstacles and through doorways; at most cruise_speed", 0.3,
                               limits.MAX_SPEED, "m/s")
    slow_clearance: float = _limit("'near' for slow_speed: a clearance below this", 0.3, limits.MAX_LOOKAHEAD,
                                   _LENGTH)
    lookahead: float = _limit("how far along its route the chair aims, which rounds its corners", 0.8,
                              limits.MAX_LOOKAHEAD, _LENGTH)

    @model_validator(mode="after")
    def _slow_below_cruise(self) -> Comfort:
        if self.slow_speed > self.cruise_speed:
            raise ValueError(f"slow_speed: must be ≤ cruise_speed ({self.cruise_speed:g} m/s), got "
                             f"{self.slow_speed:g}")
        return self


class Chair(BaseModel):
    """Default chair geometry for the plan (paper Fig. 2, eqs 1 and 21-23)."""

    model_config = _STRICT

    wheelbase: Wheelbase = Field(description=f"distance ς between the two drive wheels, {_LENGTH}")
    wheel_radius: WheelRadius = Field(description=f"drive-wheel radius r, {_LENGTH}")
    eta: Eta = Field(
        description=(
            f"distance η from the axle centre to the chair's centre point, {_LENGTH}; must be > 0 "
            "because steering that offset point is what makes the chair controllable by eq. 20"
        )
    )
    max_wheel_speed: WheelSpeed = Field(
        description="largest wheel angular velocity v_Rmax = v_Lmax, rad/s (paper: rad per time unit)"
    )
    comfort: Comfort = Field(default_factory=Comfort,
                             description="speed and comfort limits (speed shaping); omitted = the defaults")

    @property
    def protective_radius(self) -> float:
        """r_w = sqrt((ς/2)² + (η + r)²): the disk enclosing the chair (after paper eq. 1)."""
        return math.hypot(self.wheelbase / 2, self.eta + self.wheel_radius)


class Gains(BaseModel):
    """Default controller parameters (paper eqs 11, 13, 22-23)."""

    model_config = _STRICT

    alpha: Gain = Field(description="target-convergence parameter α > 0 (eq. 11), a dimensionless weight")
    beta: Gain = Field(
        description="default obstacle-avoidance parameter β_k > 0 (eq. 13), m², for obstacles without their own"
    )
    chi: Gain = Field(
        description=(
            "χ > 0 in the wheel-speed bound (eqs 21-23), in the units of f and g (m); "
            "larger = gentler approach to the target"
        )
    )


class FloorPlan(BaseModel):
    """A floor: obstacles, named destinations and optional chair/gains defaults."""

    model_config = _STRICT

    name: Label = Field(min_length=1, description="human-readable name of the floor")
    units: Literal["m", "paper"] = Field(
        description="'m' = all lengths in metres; 'paper' = the paper's unitless numbers (its examples)"
    )
    obstacles: list[Obstacle] = Field(default_factory=list, max_length=limits.MAX_OBSTACLES,
                                      description="solid disks the chair must avoid")
    walls: list[Wall] = Field(
        default_factory=list,
        max_length=limits.MAX_WALLS,
        description="walls as thick line segments the chair must avoid; omitted when there are none",
    )
    destinations: list[Destination] = Field(
        min_length=1, max_length=limits.MAX_DESTINATIONS,
        description="named target points; at least one, names unique case-insensitively"
    )
    chair: Chair | None = Field(default=None, description="default chair geometry for runs on this floor")
    gains: Gains | None = Field(default=None, description="default controller gains for runs on this floor")

    _extent: tuple[float, float, float, float] = PrivateAttr(default=(0.0, 0.0, 0.0, 0.0))

    @model_validator(mode="after")
    def _check_consistency(self) -> FloorPlan:
        issues = self._size_issues()
        if not issues:  # the pairwise checks below are only affordable within the size limits
            issues = [*self._name_issues(), *self._inside_obstacle_issues(), *self._inside_wall_issues(),
                      *self._spot_spacing_issues()]
        if issues:
            if len(issues) > MAX_ISSUES:
                issues = [*issues[:MAX_ISSUES], ("", f"... and {len(issues) - MAX_ISSUES} more problems")]
            # FloorPlanError is a ValueError, so pydantic wraps it; parse_plan unwraps it again.
            raise FloorPlanError(issues)
        return self

    def _size_issues(self) -> list[Issue]:
        issues: list[Issue] = []
        # Derived from the fields alone, so two equal plans still compare equal.
        self._extent = self.bounds()
        spots = sum(len(destination.spots or ()) for destination in self.destinations)
        if spots > limits.MAX_SPOTS:
            issues.append(("destinations", f"{spots} spots in all; a plan may have at most {limits.MAX_SPOTS}"))
        x0, y0, x1, y1 = self._extent
        for axis, low, high in (("x", x0, x1), ("y", y0, y1)):
            if high - low > limits.MAX_EXTENT:
                issues.append(("", f"the plan spans {high - low:.6g} along {axis} ({low:.6g} to {high:.6g}); "
                               f"a plan may span at most {limits.MAX_EXTENT:g}"))
        return issues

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

    def _point_array(self) -> tuple[list[tuple[str, str, float, float]], np.ndarray]:
        points = self._points()
        return points, np.array([(x, y) for *_, x, y in points], dtype=np.float64).reshape(len(points), 2)

    def _inside_obstacle_issues(self) -> list[Issue]:
        # A chair's centre can never be inside a solid disk: such a destination is a typo in x or y.
        if not self.obstacles:
            return []
        points, xy = self._point_array()
        ox, oy, radius, _ = self.obstacle_arrays(1.0)
        inside = np.hypot(xy[:, :1] - ox, xy[:, 1:] - oy) < radius  # (points, obstacles), vectorised
        return [(points[p][0], f"{points[p][1]} is inside {_describe_obstacle(k, self.obstacles[k])}")
                for p, k in zip(*np.nonzero(inside), strict=True)]

    def _inside_wall_issues(self) -> list[Issue]:
        # Like a centre inside a disk: a destination inside a wall's thickness is a typo in x or y.
        if not self.walls:
            return []
        points, xy = self._point_array()
        inside = _segment_distances(xy, self.wall_array(1.0)) < self.wall_array(1.0)[:, 4] / 2
        return [(points[p][0], f"{points[p][1]} is inside {_describe_wall(k, self.walls[k])}")
                for p, k in zip(*np.nonzero(inside), strict=True)]

    def _spot_spacing_issues(self) -> list[Issue]:
        # Two chairs of the plan's size parked on two spots closer than 2 r_w would overlap.
        if self.chair is None:
            return []
        needed = 2.0 * self.chair.protective_radius
        spots = [(index, k, destination.name, spot) for index, destination in enumerate(self.destinations)
                 for k, spot in enumerate(destination.spots or [])]
        if len(spots) < 2:
            return []
        xy = np.array([(spot.x, spot.y) for *_, spot in spots], dtype=np.float64)
        distances = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        issues: list[Issue] = []
        for a, b in zip(*np.nonzero(np.triu(distances < needed, k=1)), strict=True):
            (_, k, name, spot), (j, m, other_name, other) = spots[a], spots[b]
            distance = float(distances[a, b])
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
        segment; the planner would reject such a trip before moving. Vectorised: a plan of thousands of
        obstacles and spots is checked in milliseconds.
        """
        if not (math.isfinite(protective_radius) and protective_radius >= 0):
            raise ValueError(f"protective_radius must be a finite number >= 0, got {protective_radius!r}")
        places = []
        for destination in self.destinations:
            places.append((f"destination {destination.name!r}", destination.x, destination.y))
            places += [(f"spot {k} of destination {destination.name!r}", spot.x, spot.y)
                       for k, spot in enumerate(destination.spots or [])]
        xy = np.array([(x, y) for _, x, y in places], dtype=np.float64).reshape(len(places), 2)
        found: list[tuple[int, int, str]] = []  # (place, order, message): one place's problems stay together
        if self.obstacles:
            ox, oy, radius, _ = self.obstacle_arrays(1.0)
            distance = np.hypot(xy[:, :1] - ox, xy[:, 1:] - oy)
            for p, k in zip(*np.nonzero(distance <= radius + protective_radius), strict=True):
                what, x, y = places[p]
                obstacle = self.obstacles[k]
                needed = obstacle.radius + protective_radius
                found.append((p, k, f"{what} at ({x:g}, {y:g}) is {distance[p, k]:.3g} from the centre of "
                                    f"{_describe_obstacle(k, obstacle)}; a chair needs more than "
                                    f"{obstacle.radius:.3g} + {protective_radius:.3g} = {needed:.3g}"))
        if self.walls:
            walls = self.wall_array(1.0)
            distance = _segment_distances(xy, walls)
            for p, k in zip(*np.nonzero(distance <= walls[:, 4] / 2 + protective_radius), strict=True):
                what, x, y = places[p]
                wall = self.walls[k]
                needed = wall.thickness / 2 + protective_radius
                found.append((p, len(self.obstacles) + k,
                              f"{what} at ({x:g}, {y:g}) is {distance[p, k]:.3g} from the centre line of "
                              f"{_describe_wall(k, wall)}; a chair needs more than "
                              f"{wall.thickness / 2:.3g} + {protective_radius:.3g} = {needed:.3g}"))
        return [message for *_, message in sorted(found)]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``bounds()``, computed once when the plan was validated: the floor's box, where chairs may stand and
        be sent."""
        return self._extent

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

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict; unset optional fields are left out rather than written as null, and an
        empty wall list is left out so that plans without walls read as they did before walls existed."""
        return self.model_dump(mode="json", exclude_none=True, exclude=self._empty_lists())

    def to_json(self, indent: int | None = 2) -> str:
        return self.model_dump_json(indent=indent, exclude_none=True, exclude=self._empty_lists())

    def _empty_lists(self) -> set[str]:
        return set() if self.walls else {"walls"}


#: A plan with more problems than this lists the first ones and how many more there are.
MAX_ISSUES = 50


def _segment_distances(xy: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance from each point (rows of ``xy``) to each wall's centre-line segment: shape (points, walls)."""
    ax, ay, bx, by = (walls[:, k] for k in range(4))
    dx, dy = bx - ax, by - ay
    length = np.hypot(dx, dy)
    # Divided by the length twice, as in Wall.distance, so a tiny wall does not underflow to 0.
    along = ((xy[:, :1] - ax) * dx + (xy[:, 1:] - ay) * dy) / length / length
    t = np.clip(along, 0.0, 1.0)
    distances: np.ndarray = np.hypot(xy[:, :1] - (ax + t * dx), xy[:, 1:] - (ay + t * dy))
    return distances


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
