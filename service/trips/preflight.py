"""The pre-flight: a trip simulated whole before its chair moves — in worker processes, off the control
plane, on every core.

``run_preflight`` is a plain function of picklable values so that it runs in a process pool
(``PreflightPool``): there it holds no lock the control loop needs and no share of its GIL, so many
pre-flights at once (a routine firing for every chair at noon) cannot delay a tick. Each worker keeps its
own routers (the clearance grids) by plan content and chair size.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial

from floorplans import FloorPlan
from floorplans.planning import plan_gains, plan_scene
from planner import ChairGeometry, FleetChairResult, FleetSettings, Router, Scene, simulate_fleet
from service.planning import RouterCache, plan_key

log = logging.getLogger(__name__)

Pose3 = tuple[float, float, float]


@dataclass(frozen=True)
class PreflightInput:
    """Everything a pre-flight needs, by value (it crosses a process boundary)."""

    plan: FloorPlan
    geometry: ChairGeometry
    start: Pose3
    goal: tuple[float, float]
    heading: float | None
    parked: tuple[tuple[ChairGeometry, Pose3], ...]  # chairs standing, spots others claimed
    movers: tuple[tuple[ChairGeometry, Pose3, tuple[float, float], float | None], ...]  # chairs on trips
    dt: float  # chair-clock s per control tick (the live period)
    settings: FleetSettings
    routing: bool
    max_crowd: int = 12  # an ETA run with the moving chairs only when there are at most this many


@dataclass(frozen=True)
class Preflight:
    """The pre-flight's verdict: the solo run (feasibility, the route) and the ETA with the fleet."""

    run: FleetChairResult
    eta_s: float  # chair-clock s, the waits for other chairs included


_ROUTERS = RouterCache()
_SCENES: dict[str, Scene] = {}


def _scene_of(plan: FloorPlan) -> tuple[str, Scene]:
    key = plan_key(plan)
    scene = _SCENES.get(key)
    if scene is None:
        if len(_SCENES) > 16:
            _SCENES.clear()
        scene = _SCENES[key] = plan_scene(plan, plan_gains(plan))
    return key, scene


def run_preflight(job: PreflightInput, routers: Callable[[float], Router] | None = None) -> Preflight:
    """Round the standing chairs and the claimed spots; then, with the other chairs on trips moving too
    (up to ``max_crowd`` of them), for the ETA with their waits. ``simulate_fleet`` is the very
    coordinator the live trip is driven by."""
    _, scene = _scene_of(job.plan)
    gains = plan_gains(job.plan)
    if routers is None:
        def routers(radius: float) -> Router:
            return _ROUTERS.router(job.plan, scene, radius)

    solo = simulate_fleet(scene, [(job.geometry, job.start, job.goal)], gains, headings=[job.heading],
                          parked=list(job.parked), dt=job.dt, settings=job.settings, routing=job.routing,
                          routers=routers, record=False)
    run = solo.chairs[0]
    eta = run.time_s
    if run.arrived and job.movers and len(job.movers) <= job.max_crowd:
        movers = list(job.movers)
        standing = [p for p in job.parked if all(p[1][:2] != m[2] for m in movers)]
        crowd = simulate_fleet(
            scene, [(job.geometry, job.start, job.goal)] + [(g, pose, goal) for g, pose, goal, _ in movers], gains,
            headings=[job.heading] + [heading for *_, heading in movers], parked=standing, dt=job.dt,
            settings=job.settings, routing=job.routing, routers=routers, record=False)
        if crowd.chairs[0].arrived:
            eta = max(eta, crowd.chairs[0].time_s)
    return Preflight(run, eta)


def _noop() -> None:
    return None


def _warm_worker() -> None:
    """Load the planner's compiled kernels in a new worker, so its first real pre-flight does not wait."""
    from service.trips.runner import _warm_up_planner

    _warm_up_planner(0.05)


class PreflightPool:
    """Pre-flights on ``processes`` worker processes (0: on threads of this process, for small set-ups and
    tests). Started on first use; ``close`` cancels what has not started."""

    def __init__(self, processes: int, routers: RouterCache) -> None:
        self.processes = processes
        self._routers = routers
        self._executor: Executor | None = None

    def _pool(self) -> Executor:
        if self._executor is None:
            if self.processes > 0:
                # spawn, not fork: the parent runs threads (the control plane, the writer) that a fork
                # would copy mid-flight.
                self._executor = ProcessPoolExecutor(max_workers=self.processes,
                                                     mp_context=multiprocessing.get_context("spawn"),
                                                     initializer=_warm_worker)
            else:
                self._executor = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)),
                                                    thread_name_prefix="preflight")
        return self._executor

    def start(self) -> None:
        """Start the workers now (each loads the planner's kernels), so the first trip does not wait."""
        pool = self._pool()
        if self.processes > 0:
            for _ in range(self.processes):
                pool.submit(_noop)

    async def run(self, job: PreflightInput) -> Preflight:
        loop = asyncio.get_running_loop()
        if self.processes > 0:
            return await loop.run_in_executor(self._pool(), run_preflight, job)
        _, scene = _scene_of(job.plan)

        def routers(radius: float) -> Router:
            return self._routers.router(job.plan, scene, radius)

        return await loop.run_in_executor(self._pool(), partial(run_preflight, job, routers))

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None
