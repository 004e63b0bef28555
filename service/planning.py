"""Chair profiles, the routers' cache and position checks shared by the floorplans, chairs and trips
domains (a plan becomes a Scene in ``floorplans.planning``)."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import lru_cache

import planner
from floorplans import FloorPlan
from floorplans.model import Comfort
from floorplans.planning import comfort_limits
from planner import ChairGeometry, Route, Router, Scene


@dataclass(frozen=True)
class ChairSize:
    """The numbers of a chair profile (metres, rad/s) and its comfort limits (planner.ComfortLimits' fields in
    order, m/s, m/s², m/s³, rad/s, rad/s², m; None: speed shaping off)."""

    wheelbase: float
    wheel_radius: float
    eta: float
    max_wheel_speed: float
    comfort: tuple[float, ...] | None = None

    @classmethod
    def of(cls, wheelbase: float, wheel_radius: float, eta: float, max_wheel_speed: float,
           comfort: Comfort | dict[str, object] | None) -> ChairSize:
        """From stored or posted values; `comfort` a floor-plan Comfort block or its dict (None: the defaults)."""
        if isinstance(comfort, Comfort):
            values = _comfort_values(comfort)
        else:  # a stored chair's dict: validated once per distinct block (chair lists ask every second)
            values = _stored_comfort_values(tuple(sorted((comfort or {}).items())))
        return cls(wheelbase, wheel_radius, eta, max_wheel_speed, values)

    @property
    def protective_radius(self) -> float:
        """r_w, metres: the disk about the centre point enclosing the chair (the planner's formula)."""
        return self.geometry().protective_radius

    def geometry(self) -> ChairGeometry:
        return _geometry(self)


def _comfort_values(block: Comfort) -> tuple[float, ...] | None:
    limits = comfort_limits(block)
    return None if limits is None else tuple(limits.as_dict().values())


@lru_cache(maxsize=256)
def _stored_comfort_values(items: tuple[tuple[str, object], ...]) -> tuple[float, ...] | None:
    return _comfort_values(Comfort.model_validate(dict(items)))


@lru_cache(maxsize=256)
def _geometry(size: ChairSize) -> ChairGeometry:
    # Validated once per profile: listing chairs asks for r_w of every chair, every second.
    comfort = None if size.comfort is None else planner.ComfortLimits(*size.comfort)
    return ChairGeometry(wheelbase=size.wheelbase, wheel_radius=size.wheel_radius, eta=size.eta,
                         max_wheel_speed=size.max_wheel_speed, comfort=comfort)


class RouterCache:
    """Routers by (floor-plan document, chair size): the planner's cache, keyed by the plan's content so
    an edited plan gets a new clearance grid. Routers lock themselves, so this may be shared."""

    def __init__(self, capacity: int = 16) -> None:
        self._routers = planner.RouterCache(size=capacity)

    def router(self, plan: FloorPlan, scene: Scene, protective_radius: float) -> Router:
        """The Router for ``plan`` and a chair of radius r_w (built once: the clearance grid is the costly part)."""
        # Over everything the plan holds (destinations and spots too), so it need not grow later.
        return self._routers.get((plan_key(plan), round(protective_radius, 9)), scene, protective_radius,
                                 extent=plan.bounds())

    def route(
        self,
        plan: FloorPlan,
        scene: Scene,
        protective_radius: float,
        start: tuple[float, float],
        goal: tuple[float, float],
        keep_clear: float = 0.0,
    ) -> Route:
        """Waypoints (the goal last) from ``start`` to ``goal``, keeping ``keep_clear`` m from obstacles where
        the floor has room (``planner.route_keep_clear``); raises ``planner.NoRoute`` with the reason."""
        return self.router(plan, scene, protective_radius).route(start, goal, keep_clear=keep_clear)


def plan_key(plan: FloorPlan) -> str:
    """A fingerprint of a plan's content: an edited plan gets new routers and a new floor coordinator."""
    return hashlib.sha256(plan.to_json(indent=None).encode()).hexdigest()


def outside_floor_problem(plan: FloorPlan, x: float, y: float) -> tuple[str, str] | None:
    """(field, why) when (x, y) lies outside the floor — the box round every wall, obstacle and destination of
    the plan — else None. A point outside is a typo (or the car park): no trip goes there."""
    x0, y0, x1, y1 = plan.extent
    for name, value, low, high in (("x", x, x0, x1), ("y", y, y0, y1)):
        if not low <= value <= high:
            return name, (f"{name} = {value:g} is outside floor plan {plan.name!r}, which spans {low:g} to {high:g} "
                          f"in {name}")
    return None


def position_clearance_problem(plan: FloorPlan, protective_radius: float, x: float, y: float) -> str | None:
    """Why a chair of radius r_w cannot stand at (x, y) on ``plan``, or None when it can.

    The chair's protective disk must not touch any obstacle: |p - o_k| > r_Ok + r_w for every disk, and
    the distance to every wall's centre-line segment must exceed thickness/2 + r_w.
    """
    worst: tuple[float, str] | None = None
    for index, obstacle in enumerate(plan.obstacles):
        needed = obstacle.radius + protective_radius
        gap = math.hypot(x - obstacle.x, y - obstacle.y) - needed
        if gap <= 0 and (worst is None or gap < worst[0]):
            label = f" ({obstacle.label!r})" if obstacle.label else ""
            what = f"obstacles[{index}]{label} at ({obstacle.x:g}, {obstacle.y:g}) radius {obstacle.radius:g}"
            worst = (gap, f"{what}: its centre must be more than {needed:.3g} from the obstacle's centre")
    for index, wall in enumerate(plan.walls):
        needed = wall.thickness / 2 + protective_radius
        gap = wall.distance(x, y) - needed
        if gap <= 0 and (worst is None or gap < worst[0]):
            label = f" ({wall.label!r})" if wall.label else ""
            what = f"walls[{index}]{label} from ({wall.x1:g}, {wall.y1:g}) to ({wall.x2:g}, {wall.y2:g})"
            worst = (gap, f"{what}: its centre must be more than {needed:.3g} from the wall's centre line")
    if worst is None:
        return None
    return f"({x:g}, {y:g}) is too close for a chair of protective radius {protective_radius:.3g} to {worst[1]}"
