"""Adapters from stored floor plans and chair profiles to the planner's value objects.

Kept in one module so the floorplans, chairs and trips domains agree on how a plan becomes a Scene.
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

from floorplans import FloorPlan
from planner import ChairGeometry, Gains, Route, Router, Scene


@dataclass(frozen=True)
class ChairSize:
    """The four numbers of a chair profile (metres, rad/s)."""

    wheelbase: float
    wheel_radius: float
    eta: float
    max_wheel_speed: float

    @property
    def protective_radius(self) -> float:
        """r_w = sqrt((ς/2)² + (η + r)²), metres: the disk about the centre point enclosing the chair."""
        return math.hypot(self.wheelbase / 2.0, self.eta + self.wheel_radius)

    def geometry(self) -> ChairGeometry:
        return ChairGeometry(
            wheelbase=self.wheelbase,
            wheel_radius=self.wheel_radius,
            eta=self.eta,
            max_wheel_speed=self.max_wheel_speed,
        )


def plan_gains(plan: FloorPlan) -> Gains:
    if plan.gains is None:
        return Gains()
    return Gains(alpha=plan.gains.alpha, beta=plan.gains.beta, chi=plan.gains.chi)


def plan_scene(plan: FloorPlan, gains: Gains) -> Scene:
    """Disks and walls of ``plan``; obstacles without their own β get the gains' default β."""
    x, y, radius, beta = plan.obstacle_arrays(gains.beta)
    labels = tuple(obstacle.label or f"obstacles[{index}]" for index, obstacle in enumerate(plan.obstacles))
    wall_labels = tuple(wall.label or f"walls[{index}]" for index, wall in enumerate(plan.walls))
    return Scene.from_arrays(
        x, y, radius, beta, labels=labels, walls=plan.wall_array(gains.beta), wall_labels=wall_labels
    )


class RouterCache:
    """One planner ``Router`` per (floor-plan document, chair size): its clearance grid is the costly part.

    Routers are not safe to share between threads, so each is used under its own lock.
    """

    def __init__(self, capacity: int = 16) -> None:
        self._capacity = capacity
        self._routers: OrderedDict[tuple[str, float], tuple[Router, threading.Lock]] = OrderedDict()
        self._lock = threading.Lock()

    def route(
        self,
        plan: FloorPlan,
        scene: Scene,
        protective_radius: float,
        start: tuple[float, float],
        goal: tuple[float, float],
    ) -> Route:
        """Waypoints (the goal last) from ``start`` to ``goal``; raises ``planner.NoRoute`` with the reason."""
        key = (hashlib.sha256(plan.to_json(indent=None).encode()).hexdigest(), round(protective_radius, 9))
        with self._lock:
            entry = self._routers.get(key)
            if entry is None:
                entry = (Router(scene, protective_radius), threading.Lock())
                self._routers[key] = entry
                while len(self._routers) > self._capacity:
                    self._routers.popitem(last=False)
            self._routers.move_to_end(key)
        router, router_lock = entry
        with router_lock:
            return router.route(start, goal)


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
