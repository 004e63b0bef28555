"""Pre-flight ETA of a routine's trip: how early an ``arrive_by`` routine must set off.

The same planner run as the control plane's pre-flight (a route through free space unless ROUTING is
off, then a ``sampled`` simulation at the live control period) from the chair's latest pose, turned
into wall-clock seconds with TIME_SCALE. Estimates are keyed by everything they depend on, so the
scheduler can re-estimate cheaply whenever the chair has moved.

An estimate runs in a request thread (POST/PATCH /routines) or the scheduler's, so it has the pre-flight's
wall-clock budget (``service.control.preflight.preflight_budget_s``: PREFLIGHT_BUDGET_S plus 2 ms per obstacle
and wall). The simulation is held to it with the planner's own limit, ``max_time``: a short first run times
a step on this plan, and the full run is given as much chair-clock time as the rest of the budget affords.
An estimate cut short by its budget is, like any ETA that cannot be computed, stored as the routine's
``eta_problem`` (the routine is accepted; it leaves with only ARRIVE_BY_MARGIN_S to spare). The route search
needs no clock of its own: its work is bounded by the routing grid (``planner.routing.MAX_CELLS``, 2 M cells
— about a second on the largest plan the limits accept, far inside any budget), and its time counts against
the estimate's budget.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from floorplans import FloorPlan, FloorPlanError
from floorplans.planning import plan_gains, plan_scene
from planner import (
    ChairGeometry,
    Gains,
    NoRoute,
    Scene,
    SimulationResult,
    Status,
    default_max_time,
    route_keep_clear,
    simulate,
)
from service.chairs.models import ChairRecord
from service.control.preflight import preflight_budget_s
from service.floorplans.models import FloorPlanRecord
from service.lru import LruCache
from service.planning import RouterCache
from service.settings import Settings

log = logging.getLogger(__name__)

#: Control periods simulated by the first, timing run of an estimate (cheap, and long enough to time a step).
PROBE_STEPS = 200
#: Share of the budget left that the full run is planned to take (a step costs more where obstacles crowd).
BUDGET_SHARE = 0.8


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
        self._cache: LruCache[str, EtaEstimate] = LruCache(capacity)

    def key(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str) -> str:
        """Everything an estimate depends on: pose (to 1 cm / 0.01 rad), plan, destination, chair, clock."""
        digest = hashlib.sha256(plan_record.document.encode()).hexdigest()[:16]
        pose = f"{chair.pose_x:.2f},{chair.pose_y:.2f},{chair.pose_theta:.2f}"
        size = chair.size
        return (
            f"{pose}|{destination.casefold()}|{digest}|{size.wheelbase:g},{size.wheel_radius:g},{size.eta:g},"
            f"{size.max_wheel_speed:g}|{self.settings.time_scale:g}@{self.settings.control_hz:g}"
            f"|{'routed' if self.settings.routing else 'direct'}"
            f"|{hashlib.sha256(repr((size.comfort, self.settings.speed_shaping)).encode()).hexdigest()[:8]}"
        )[:200]

    def estimate(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str) -> EtaEstimate:
        key = self.key(chair, plan_record, destination)
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        estimate = self._compute(chair, plan_record, destination, key)
        self._cache.put(key, estimate)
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

    def budget_s(self, plan: FloorPlan) -> float:
        """Wall-clock seconds an estimate on ``plan`` may take: the pre-flight's budget for the plan."""
        return preflight_budget_s(plan, 0, self.settings.preflight_budget_s)

    @staticmethod
    def _over_budget(plan: FloorPlan, budget: float) -> str:
        return (
            f"the ETA's pre-flight ran past its budget of {budget:.3g} s for a plan of {len(plan.obstacles)} "
            f"obstacles and {len(plan.walls)} walls"
        )

    def _compute(self, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str, key: str) -> EtaEstimate:
        plan = plan_record.plan()
        budget = self.budget_s(plan)
        deadline = time.monotonic() + budget
        try:
            goal = plan.destination(destination)
        except FloorPlanError as error:
            return EtaEstimate(None, str(error), key)
        size = chair.size
        geometry = size.geometry()
        if not self.settings.speed_shaping and geometry.comfort is not None:
            geometry = dataclasses.replace(geometry, comfort=None)  # as the live trip will drive
        gains = plan_gains(plan)
        scene = plan_scene(plan, gains)
        start = chair.pose
        waypoints = np.empty((0, 2))  # ROUTING off: the paper's controller straight at the destination
        if self.settings.routing:
            try:
                # The route the live trip drives (planner.Fleet routes a shaped chair clear of the slow zone).
                route = self.routers.route(plan, scene, size.protective_radius, (start[0], start[1]), (goal.x, goal.y),
                                           keep_clear=route_keep_clear(geometry.comfort))
            except NoRoute as no_route:
                return EtaEstimate(None, f"no route from the chair's pose: {no_route.reason}", key)
            waypoints = route.waypoints[:-1]  # the goal is passed on its own
        control_dt = self.settings.control_period_s * self.settings.time_scale
        result = self._simulate_within(deadline, scene, geometry, gains, start, (goal.x, goal.y), control_dt, waypoints)
        if result is None:
            return EtaEstimate(None, self._over_budget(plan, budget), key)
        if result.status != "arrived":
            return EtaEstimate(None, f"the pre-flight from the chair's pose would not arrive: {result.reason}", key)
        return EtaEstimate(result.time_s / self.settings.time_scale, None, key)

    @staticmethod
    def _simulate_within(
        deadline: float,
        scene: Scene,
        geometry: ChairGeometry,
        gains: Gains,
        start: tuple[float, float, float],
        goal: tuple[float, float],
        dt: float,
        waypoints: np.ndarray,
    ) -> SimulationResult | None:
        """The planner's sampled run, or None when it cannot finish by ``deadline`` (``time.monotonic``).

        ``simulate`` runs to its own chair-clock limit in compiled code that no clock interrupts, so the
        budget is passed as that limit: a first run of PROBE_STEPS periods measures what a step costs here,
        and the full run gets the chair-clock time the rest of the budget pays for. A run is deterministic,
        so the first run's outcome, when it ends within those steps, is the full run's.
        """

        def run(max_time: float | None) -> SimulationResult:
            return simulate(
                scene,
                geometry,
                gains,
                start=start,
                goal=goal,
                mode="sampled",
                dt=dt,
                record=False,
                waypoints=waypoints,
                max_time=max_time,
            )

        # The planner's own limit, as simulate works it out: from the length of the way through the targets.
        points = np.vstack([[start[0], start[1]], np.asarray(waypoints, dtype=float).reshape(-1, 2), [goal]])
        way = float(np.sum(np.hypot(*np.diff(points, axis=0).T)))
        limit = default_max_time(geometry, start, (start[0] + way, start[1]))
        if time.monotonic() >= deadline:
            return None  # the route search used it all
        probe = min(limit, PROBE_STEPS * dt)
        began = time.monotonic()
        result = run(probe)
        if result.status != Status.TIMEOUT or probe >= limit:
            return result
        per_step = max(time.monotonic() - began, 1e-9) / max(1, result.steps)
        affordable = BUDGET_SHARE * (deadline - time.monotonic()) / per_step * dt  # chair-clock s
        if affordable >= limit:
            return run(None)  # the budget affords the planner's own limit
        if affordable <= probe:
            return None
        result = run(affordable)
        return None if result.status == Status.TIMEOUT else result
