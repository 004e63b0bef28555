"""Pre-flight ETA of a routine's trip: how early an ``arrive_by`` routine must set off.

The same planner run as the trip runner's pre-flight (a route through free space unless ROUTING is
off, then a ``sampled`` simulation at the live control period) from the chair's latest pose, turned
into wall-clock seconds with TIME_SCALE. Estimates are keyed by everything they depend on, so the
scheduler can re-estimate cheaply whenever the chair has moved.
"""

from __future__ import annotations

import hashlib
import logging
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from floorplans import FloorPlanError
from floorplans.planning import plan_gains, plan_scene
from planner import NoRoute, simulate
from service.chairs.models import ChairRecord
from service.floorplans.models import FloorPlanRecord
from service.planning import RouterCache
from service.settings import Settings

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EtaEstimate:
    seconds: float | None  # wall-clock seconds, None when the pre-flight would not arrive
    problem: str | None  # why there is no estimate
    key: str  # the inputs it was computed for


class Estimator(Protocol):
    """What the routines need from an estimator (tests substitute a fixed one)."""

    def key(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str) -> str: ...

    def estimate(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str) -> EtaEstimate: ...


class RouteCheck(Protocol):
    """Whether a chair can reach a destination at all (the router's verdict, not an ETA)."""

    def route_problem(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str) -> str | None: ...


class EtaEstimator:
    """Estimates trip durations with the planner; thread-safe, with a small cache by input key."""

    def __init__(self, settings: Settings, routers: RouterCache | None = None, capacity: int = 256) -> None:
        self.settings = settings
        self.routers = routers or RouterCache()
        self._cache: OrderedDict[str, EtaEstimate] = OrderedDict()
        self._capacity = capacity
        self._lock = threading.Lock()

    def key(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str) -> str:
        """Everything an estimate depends on: pose (to 1 cm / 0.01 rad), plan, destination, chair, clock."""
        digest = hashlib.sha256(plan_record.document.encode()).hexdigest()[:16]
        pose = f"{chair.pose_x:.2f},{chair.pose_y:.2f},{chair.pose_theta:.2f}"
        size = chair.size
        return (
            f"{pose}|{destination.casefold()}|{digest}|{size.wheelbase:g},{size.wheel_radius:g},{size.eta:g},"
            f"{size.max_wheel_speed:g}|{self.settings.time_scale:g}@{self.settings.control_hz:g}"
            f"|{'routed' if self.settings.routing else 'direct'}"
        )[:200]

    def estimate(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str) -> EtaEstimate:
        key = self.key(chair, plan_record, destination)
        with self._lock:
            cached = self._cache.get(key)
            if cached is not None:
                self._cache.move_to_end(key)
                return cached
        estimate = self._compute(chair, plan_record, destination, key)
        with self._lock:
            self._cache[key] = estimate
            while len(self._cache) > self._capacity:
                self._cache.popitem(last=False)
        return estimate

    def route_problem(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str) -> str | None:
        """The router's reason no route leads from the chair's pose to ``destination``, or None when one does.

        Asked whatever ROUTING says: with it off the chair drives straight, but a destination no route
        reaches (walled in, or every way narrower than the chair) cannot be reached that way either.
        The route is remembered by the router, so the ETA's pre-flight that follows reuses it.
        """
        plan = plan_record.plan()
        try:
            goal = plan.destination(destination)
        except FloorPlanError:
            return None  # not this check's business: the caller reports an unknown destination
        scene = plan_scene(plan, plan_gains(plan))
        start = chair.pose
        try:
            self.routers.route(plan, scene, chair.size.protective_radius, (start[0], start[1]), (goal.x, goal.y))
        except NoRoute as no_route:
            return no_route.reason
        return None

    def _compute(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str, key: str) -> EtaEstimate:
        plan = plan_record.plan()
        try:
            goal = plan.destination(destination)
        except FloorPlanError as error:
            return EtaEstimate(None, str(error), key)
        size = chair.size
        geometry = size.geometry()
        gains = plan_gains(plan)
        scene = plan_scene(plan, gains)
        start = chair.pose
        waypoints = np.empty((0, 2))  # ROUTING off: the paper's controller straight at the destination
        if self.settings.routing:
            try:
                route = self.routers.route(plan, scene, size.protective_radius, (start[0], start[1]), (goal.x, goal.y))
            except NoRoute as no_route:
                return EtaEstimate(None, f"no route from the chair's pose: {no_route.reason}", key)
            waypoints = route.waypoints[:-1]  # the goal is passed on its own
        control_dt = self.settings.control_period_s * self.settings.time_scale
        result = simulate(
            scene,
            geometry,
            gains,
            start=start,
            goal=(goal.x, goal.y),
            mode="sampled",
            dt=control_dt,
            record=False,
            waypoints=waypoints,
        )
        if result.status != "arrived":
            return EtaEstimate(None, f"the pre-flight from the chair's pose would not arrive: {result.reason}", key)
        return EtaEstimate(result.time_s / self.settings.time_scale, None, key)
