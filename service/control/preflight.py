"""The pre-flight: a trip simulated whole before its chair moves — in worker processes, off the control
plane, on every core.

``run_preflight`` is a plain function of picklable values so that it runs in a process pool
(``PreflightPool``): there it holds no lock the control loop needs and no share of its GIL, so many
pre-flights at once (a routine firing for every chair at noon) cannot delay a tick. Each worker keeps its
own routers (the clearance grids) by plan content and chair size.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import logging
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from floorplans import FloorPlan
from floorplans.planning import plan_gains, plan_scene
from planner import ChairGeometry, FleetChairResult, FleetSettings, Gains, Router, Scene, Status, simulate_fleet
from service.budgets import MB, MemoryBudgetExceeded, memory_budget
from service.control import preflight_worker as worker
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
    # Chairs on trips, in the order they set off: geometry, pose, goal, heading, routine (True) or ad hoc.
    movers: tuple[tuple[ChairGeometry, Pose3, tuple[float, float], float | None, bool], ...]
    dt: float  # chair-clock s per control tick (the live period)
    settings: FleetSettings
    routing: bool
    routine: bool = False  # this trip is a routine's (it goes before ad-hoc trips where chairs meet)
    max_crowd: int = 12  # an ETA run with the moving chairs only when there are at most this many
    budget_s: float = math.inf  # wall-clock seconds the pre-flight may take (PreflightPool sets it)
    memory_bytes: int = 0  # memory it may take in its worker process (0: no cap; PreflightPool sets it)
    slot: int = -1  # its cancel flag in the pool's shared array (-1: none)
    parked_labels: tuple[str, ...] = ()  # how reasons name each of `parked` (none: the planner's numbering)


@dataclass(frozen=True)
class Preflight:
    """The pre-flight's verdict: the solo run (feasibility, the route) and the ETA with the fleet."""

    run: FleetChairResult
    eta_s: float  # chair-clock s, the waits for other chairs included
    compute_s: float = 0.0  # wall-clock s the pre-flight took where it ran (its queue not included)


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


#: A chair standing farther than this (gap between the disks, m) from every point a pre-flight's chair passed
#: cannot have changed its run: beyond the fleet's influence distance (planner.fleet_state.INFLUENCE_M, 1.5 m) no
#: command term or safety check sees it; the rest is room for the route's clearance preference.
RELEVANT_GAP_M = 2.5
#: Rounds of "run with the chairs near the path, check that no left-out chair came near" before all are used.
PRUNE_ROUNDS = 3


def _gaps_to_path(path: np.ndarray, others: np.ndarray, radius: float) -> np.ndarray:
    """Least gap (m) between the disk of radius ``radius`` moved along ``path`` (points) and each other disk
    (rows x, y, r)."""
    if others.size == 0:
        return np.empty(0)
    if len(path) == 1:
        centre = np.hypot(others[:, 0] - path[0, 0], others[:, 1] - path[0, 1])
    else:
        a, b = path[:-1], path[1:]
        d = b - a
        length2 = np.maximum((d * d).sum(axis=1), 1e-18)
        rel_x = others[:, None, 0] - a[None, :, 0]
        rel_y = others[:, None, 1] - a[None, :, 1]
        t = np.clip((rel_x * d[None, :, 0] + rel_y * d[None, :, 1]) / length2[None, :], 0.0, 1.0)
        centre = np.hypot(rel_x - t * d[None, :, 0], rel_y - t * d[None, :, 1]).min(axis=1)
    gaps: np.ndarray = centre - others[:, 2] - radius
    return gaps


def _disks(entries: Sequence[tuple[ChairGeometry, Sequence[float]]]) -> np.ndarray:
    return np.array([(pose[0], pose[1], geometry.protective_radius) for geometry, pose in entries],
                    dtype=np.float64).reshape(len(entries), 3)


def _solo(job: PreflightInput, scene: Scene, gains: Gains, routers: Callable[[float], Router],
          stop: Callable[[], str | None]) -> FleetChairResult:
    """The trip alone among the standing chairs — only those near its path, which is exact: the run is
    repeated with any left-out chair its path came near, and a chair never near the path could not have
    changed it. On a floor of a hundred parked chairs this makes a pre-flight several times cheaper."""
    parked = list(job.parked)
    labels = list(job.parked_labels) if len(job.parked_labels) == len(parked) else None
    disks = _disks(parked)
    radius = job.geometry.protective_radius
    path = np.array([job.start[:2], job.goal], dtype=np.float64)
    keep = _gaps_to_path(path, disks, radius) < RELEVANT_GAP_M
    for _ in range(PRUNE_ROUNDS):
        chosen = [entry for entry, kept in zip(parked, keep, strict=True) if kept]
        chosen_labels = None if labels is None else [label for label, kept in zip(labels, keep, strict=True) if kept]
        result = simulate_fleet(scene, [(job.geometry, job.start, job.goal)], gains, headings=[job.heading],
                                parked=chosen, dt=job.dt, settings=job.settings, routing=job.routing, routers=routers,
                                record=True, stop=stop, parked_labels=chosen_labels).chairs[0]
        trace = result.trace[:, 1:3] if len(result.trace) else path
        near = _gaps_to_path(trace, disks, radius) < RELEVANT_GAP_M
        if not np.any(near & ~keep) or (result.status is Status.TIMEOUT and stop() is not None):
            return result
        keep |= near
    return simulate_fleet(scene, [(job.geometry, job.start, job.goal)], gains, headings=[job.heading],
                          parked=parked, dt=job.dt, settings=job.settings, routing=job.routing, routers=routers,
                          record=False, stop=stop, parked_labels=labels).chairs[0]


def run_preflight(job: PreflightInput, routers: Callable[[float], Router] | None = None) -> Preflight:
    """Round the standing chairs and the claimed spots; then, with the other chairs on trips moving too
    (up to ``max_crowd`` of those whose way comes near this chair's path), for the ETA with their waits.
    ``simulate_fleet`` is the very coordinator the live trip is driven by. In a worker process the run is
    held to ``job.memory_bytes``: past it the verdict is ``rejected`` with that reason."""
    began = time.perf_counter()
    try:
        with memory_budget(job.memory_bytes if worker.IN_WORKER else 0,
                           f"the pre-flight (a plan of {len(job.plan.obstacles)} obstacles and "
                           f"{len(job.plan.walls)} walls)"):
            verdict = _run_preflight(job, routers)
            return dataclasses.replace(verdict, compute_s=time.perf_counter() - began)
    except MemoryBudgetExceeded as error:
        refused = FleetChairResult(Status.REJECTED, str(error), 0.0, 0.0, math.inf, 0.0, (), job.start, job.goal,
                                   job.heading)
        return Preflight(refused, math.inf)


def _run_preflight(job: PreflightInput, routers: Callable[[float], Router] | None) -> Preflight:
    _, scene = _scene_of(job.plan)
    gains = plan_gains(job.plan)
    if routers is None:
        def routers(radius: float) -> Router:
            return _ROUTERS.router(job.plan, scene, radius)

    stop = _stopper(job)
    run = _solo(job, scene, gains, routers, stop)
    eta = run.time_s
    if run.arrived and job.movers:
        radius = job.geometry.protective_radius
        # A moving chair can delay this one only if its way (from where it is to its goal) comes near this
        # chair's path: the others are left out of the ETA run. Its real route may bend, hence the slack.
        path = run.trace[:, 1:3] if len(run.trace) else np.array([job.start[:2], job.goal])
        movers = [m for m in job.movers
                  if _gaps_to_path(np.array([m[1][:2], m[2]], dtype=np.float64),
                                   _disks([(job.geometry, p) for p in path[:: max(1, len(path) // 200)]]),
                                   m[0].protective_radius).min() < RELEVANT_GAP_M + MOVER_SLACK_M]
        if movers and len(movers) <= job.max_crowd:
            standing = [p for p in job.parked if all(p[1][:2] != m[2] for m in movers)]
            # Only the standing chairs near this chair's path or a mover's way: a chair far from every
            # one of them cannot change the ETA, and each one costs every tick of the run.
            if standing:
                disks = _disks(standing)
                near = _gaps_to_path(path, disks, radius) < RELEVANT_GAP_M
                for mover in movers:
                    way = np.array([mover[1][:2], mover[2]], dtype=np.float64)
                    near |= _gaps_to_path(way, disks, mover[0].protective_radius) < RELEVANT_GAP_M + MOVER_SLACK_M
                standing = [entry for entry, kept in zip(standing, near, strict=True) if kept]
            # Ranked as live: every moving chair set off before this trip, so it goes first where they meet.
            crowd = simulate_fleet(
                scene, [(job.geometry, job.start, job.goal)] + [(g, pose, goal) for g, pose, goal, *_ in movers],
                gains, headings=[job.heading] + [heading for *_, heading, _ in movers], parked=standing, dt=job.dt,
                settings=job.settings, routing=job.routing, routers=routers, record=False,
                priorities=[eta_priority(job.routine)] + [eta_priority(routine, moving=True)
                                                          for *_, routine in movers],
                stop=lambda: "ETA run cut short" if stop() is not None else None)
            if crowd.chairs[0].arrived:
                eta = max(eta, crowd.chairs[0].time_s)
    return Preflight(_without_trace(run), eta)


#: Extra distance (m) a moving chair's straight way is given for the bends of its real route.
MOVER_SLACK_M = 2.0
def eta_priority(routine: bool, moving: bool = False) -> float:
    """A chair's rank in the ETA run (planner.fleet: the smaller `priority` goes first where chairs meet, ties
    to the earlier start). Live, the control plane gives routines 0 and ad-hoc trips 1, ties going to the earlier
    start: every moving chair set off before this trip, so it ranks before this one in its own class. The
    simulation starts all chairs at once, so this trip's chair is put after the moving chairs of its class
    (+0.5), and before the ad-hoc ones if it is a routine's; the moving chairs tie within a class, in listed
    (start) order."""
    return (0.0 if routine else 1.0) + (0.0 if moving else 0.5)


CANCEL_SLOTS = 256


def _stopper(job: PreflightInput) -> Callable[[], str | None]:
    """Why the pre-flight must end now — cancelled, or over its wall-clock budget — or None."""
    deadline = time.monotonic() + job.budget_s
    flags = worker.CANCEL_FLAGS

    def stop() -> str | None:
        if job.slot >= 0 and flags is not None and flags[job.slot]:
            return "the pre-flight was abandoned (the trip was cancelled or its chair stopped)"
        if time.monotonic() > deadline:
            return (f"the pre-flight ran past its budget of {job.budget_s:.0f} s for a plan of "
                    f"{len(job.plan.obstacles)} obstacles and {len(job.plan.walls)} walls")
        return None

    return stop


def preflight_budget_s(plan: FloorPlan, parked: int, base_s: float) -> float:
    """Wall-clock seconds a pre-flight on ``plan`` may take: ``base_s`` for a care home's floor, plus time for
    each obstacle and wall (the per-tick cost grows with them) and each standing chair."""
    return base_s + BUDGET_PER_ELEMENT_S * (len(plan.obstacles) + len(plan.walls) + parked)


#: Extra pre-flight budget per obstacle, wall or parked chair, s: ~10k elements double a 20 s base.
BUDGET_PER_ELEMENT_S = 0.002


def preflight_memory_bytes(plan: FloorPlan, parked: int, base_mb: float) -> int:
    """Memory a pre-flight on ``plan`` may take in its worker, bytes: ``base_mb`` for a care home's floor (its
    route grids, at most ``planner.routing.MAX_CELLS`` cells each, and the recorded trace), plus some for each
    obstacle, wall and standing chair (their arrays and the kernels' copies); 0 when ``base_mb`` is 0."""
    if base_mb <= 0:
        return 0
    return int(base_mb * MB + MEMORY_PER_ELEMENT_BYTES * (len(plan.obstacles) + len(plan.walls) + parked))


#: Extra pre-flight memory per obstacle, wall or parked chair, bytes: 10k elements add 200 MB.
MEMORY_PER_ELEMENT_BYTES = 20_000


def _without_trace(run: FleetChairResult) -> FleetChairResult:
    # The trace only served the pruning check; the verdict crosses a process boundary, keep it small.
    return dataclasses.replace(run, trace=np.empty((0, run.trace.shape[1] if run.trace.ndim == 2 else 0)))


def _noop() -> int:
    return os.getpid()


class PreflightPool:
    """Pre-flights on ``processes`` worker processes (0: on threads of this process, for small set-ups and
    tests). Started on first use; ``close`` cancels what has not started."""

    def __init__(self, processes: int, routers: RouterCache, budget_s: float = 20.0,
                 slots: int = CANCEL_SLOTS, memory_mb: float = 0.0) -> None:
        self.processes = processes
        self._routers = routers
        self.budget_s = budget_s
        self.memory_mb = memory_mb
        self._executor: Executor | None = None
        self._started: list[Future[int]] = []
        self._context = multiprocessing.get_context("spawn")
        # Slots of the cancel flags: a byte per submitted job, shared with the workers without a lock (one
        # writer per slot at a time: the pool sets it, the job reads it). A job waits for a slot rather than
        # run without one: a pre-flight nobody can abandon would keep a core busy after its trip was cancelled.
        self.slots = slots
        self._flags: Any = self._context.Array("b", slots, lock=False) if processes > 0 else bytearray(slots)
        self._free_slots = list(range(slots))
        self._slot_waiters: collections.deque[asyncio.Future[int]] = collections.deque()

    @property
    def free_slots(self) -> int:
        """Cancel slots not held by a job (all of them when nothing runs or waits in the workers)."""
        return len(self._free_slots)

    async def _take_slot(self) -> int:
        if self._free_slots:
            return self._free_slots.pop()
        waiter: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        self._slot_waiters.append(waiter)
        try:
            return await waiter
        except asyncio.CancelledError:
            if waiter.done() and not waiter.cancelled():
                self._give_slot(waiter.result())  # handed over just as the wait was cancelled
            raise

    def _give_slot(self, slot: int) -> None:
        """On the event loop: the slot goes to the oldest job still waiting for one, or back to the free list."""
        while self._slot_waiters:
            waiter = self._slot_waiters.popleft()
            if not waiter.done():
                waiter.set_result(slot)
                return
        self._free_slots.append(slot)

    def _pool(self) -> Executor:
        if self._executor is None:
            if self.processes > 0:
                # spawn, not fork: the parent runs threads (the control plane, the writer) that a fork
                # would copy mid-flight.
                self._executor = ProcessPoolExecutor(max_workers=self.processes, mp_context=self._context,
                                                     initializer=worker.start_worker,
                                                     initargs=(self._flags, os.getpid()))
            else:
                worker.CANCEL_FLAGS = self._flags
                self._executor = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)),
                                                    thread_name_prefix="preflight")
        return self._executor

    def start(self) -> None:
        """Start the workers now (each loads the planner's kernels), so the first trip does not wait."""
        pool = self._pool()
        if self.processes > 0:
            self._started = [pool.submit(_noop) for _ in range(self.processes)]

    async def warmed(self, timeout_s: float) -> bool:
        """Wait (up to `timeout_s`) until the workers `start` began have loaded the planner: a routine due just
        after a start-up is pre-flighted on time. False when they had not by then (it goes on regardless)."""
        started, self._started = self._started, []
        if not started:
            return True
        try:
            await asyncio.wait_for(asyncio.gather(*(asyncio.wrap_future(f) for f in started)), timeout_s)
        except Exception:  # a timeout, or a worker that failed to start: the pool reports that on first use
            return False
        return True

    async def run(self, job: PreflightInput) -> Preflight:
        """The pre-flight of ``job`` within its budget; cancelling the awaiting task abandons it in the worker
        too (within a few ticks), so a cancelled trip or a stopped chair does not keep a core busy."""
        loop = asyncio.get_running_loop()
        slot = await self._take_slot()
        self._flags[slot] = 0
        job = dataclasses.replace(job, slot=slot, budget_s=preflight_budget_s(job.plan, len(job.parked),
                                                                              self.budget_s),
                                  memory_bytes=preflight_memory_bytes(job.plan, len(job.parked), self.memory_mb))
        if self.processes > 0:
            future = self._pool().submit(run_preflight, job)
        else:
            _, scene = _scene_of(job.plan)

            def routers(radius: float) -> Router:
                return self._routers.router(job.plan, scene, radius)

            future = self._pool().submit(run_preflight, job, routers)

        def release(_: object) -> None:  # the slot is free again once the job has really ended
            with contextlib.suppress(RuntimeError):  # the loop closed first (shutdown): nothing to free
                loop.call_soon_threadsafe(self._give_slot, slot)

        future.add_done_callback(release)
        try:
            return await asyncio.wrap_future(future)
        except asyncio.CancelledError:
            self._flags[slot] = 1
            raise

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None
