"""The trip runner: pre-flight, then one asyncio task per trip ticking at CONTROL_HZ.

Life of a trip in here:

1. ``submit`` (after the trip's row is committed) registers it and starts its task on the event loop.
2. Pre-flight: the planner simulates the whole trip from the chair's current pose in ``sampled`` mode
   with the very period the live loop will use. If that run does not arrive, the trip fails with the
   planner's reason and the chair is never commanded.
3. Ticks: read the pose, ask ``planner.Controller`` for wheel speeds, command them with a hold time of
   one period, buffer a telemetry sample. A periodic flusher writes every trip's buffered samples and
   progress in one transaction per batch (``TripStore.write_batch``).
4. The trip ends when the controller says arrived (succeeded) or blocked (failed), when it overruns its
   time budget, when the driver reports unhealthy, or when a caregiver cancels it or stops the chair.

Request threads talk to the runner through the thread-safe methods ``submit``, ``cancel_trip`` and
``emergency_stop``; everything else runs on the event loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import math
import sys
import threading
from collections.abc import Coroutine
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from floorplans.planning import plan_gains, plan_scene
from planner import (
    ChairGeometry,
    Command,
    Controller,
    Gains,
    NoRoute,
    Router,
    Scene,
    SimulationResult,
    simulate,
)
from service.chairs.models import ChairStatus
from service.drivers.base import ChairDriver, DriverHealth, Pose3
from service.drivers.registry import DriverRegistry
from service.metrics import RunnerMetrics
from service.planning import RouterCache
from service.settings import Settings
from service.trips.models import TripStatus
from service.trips.store import Ending, Progress, SampleRow, TripJob, TripStore

log = logging.getLogger(__name__)

T = TypeVar("T")

# Wait this long (wall-clock seconds) for a trip to be halted and written before giving up on a request.
HALT_TIMEOUT_S = 10.0
# Extra chair-clock seconds a trip may take beyond TRIP_TIME_LIMIT_FACTOR × its pre-flight time.
TRIP_TIME_SLACK_S = 30.0
GIL_SWITCH_INTERVAL_S = 0.001


@dataclass
class ActiveTrip:
    """The runner's in-memory state of one queued or running trip."""

    trip_id: int
    chair_id: int
    task: asyncio.Task[None] | None = None
    driver: ChairDriver | None = None
    ending: Ending | None = None  # set by whoever stops the trip from outside, before cancelling the task
    finishing: bool = False  # the final write is under way; no more batches for it
    running: bool = False  # pre-flight passed; ticks are being run
    pose: Pose3 | None = None
    samples: list[SampleRow] = field(default_factory=list)
    seq: int = 0
    distance_travelled: float = 0.0
    controller: Controller | None = None
    chair_seconds_per_metre: float = 0.0  # pre-flight time over route length: turns distance into ETA
    time_scale: float = 1.0
    ticks: int = 0
    late_ticks: int = 0
    max_lateness_s: float | None = None
    progress_dirty: bool = False

    def progress(self) -> Progress | None:
        if self.pose is None or not self.running or self.controller is None:
            return None
        # Along the route: to the active waypoint, then leg by leg to the goal.
        remaining = self.controller.distance_remaining(self.pose[0], self.pose[1])
        done = self.distance_travelled / (self.distance_travelled + remaining) if remaining > 0 else 1.0
        eta_s = remaining * self.chair_seconds_per_metre / self.time_scale
        return Progress(
            trip_id=self.trip_id,
            chair_id=self.chair_id,
            pose=self.pose,
            progress=min(1.0, max(0.0, done)),
            distance_travelled=self.distance_travelled,
            distance_remaining=remaining,
            eta_s=eta_s,
            ticks=self.ticks,
            late_ticks=self.late_ticks,
            max_tick_lateness_ms=None if self.max_lateness_s is None else self.max_lateness_s * 1000.0,
        )


class TripRunner:
    def __init__(self, settings: Settings, session_factory: sessionmaker[Session]) -> None:
        self.settings = settings
        self.period_s = settings.control_period_s
        self.metrics = RunnerMetrics()
        self.store = TripStore(session_factory, self.metrics)
        self.drivers = DriverRegistry(settings.time_scale)
        self.routers = RouterCache()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._by_trip: dict[int, ActiveTrip] = {}
        self._by_chair: dict[int, ActiveTrip] = {}
        self._flusher: asyncio.Task[None] | None = None
        self._closing = False
        self._warned_speed_limit = False
        self._speed_limits: dict[ChairGeometry, tuple[float, float]] = {}

    # ----- life cycle (event loop) ----------------------------------------------------------------

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._flusher = self._loop.create_task(self._flush_periodically(), name="telemetry-flusher")
        if self.settings.warm_up_planner:
            # Compile the planner's kernels off the loop so the first trip's ticks are not held up.
            await asyncio.to_thread(_warm_up_planner, self.period_s * self.settings.time_scale)
        # Everything loaded so far (FastAPI, SQLAlchemy, numba's compiled kernels: ~200k objects) lives as
        # long as the process. Freezing it keeps full collections from scanning it again: otherwise one
        # takes ~60 ms on this machine and every trip misses a tick.
        gc.collect()
        gc.freeze()
        # Request and writer threads run Python too; a thread holding the GIL keeps it for up to the
        # switch interval (5 ms by default) before the loop gets it back — every wake-up of every tick.
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL_S))
        self.metrics.watch_garbage_collector()

    async def shutdown(self) -> None:
        """Stop every chair that is moving; their trips end ``interrupted`` and the chairs ``stopped``."""
        self._closing = True
        ending = Ending(
            TripStatus.INTERRUPTED,
            "the service shut down during the trip",
            ChairStatus.STOPPED,
            "the service shut down while the chair was on a trip; check the rider, then release the chair",
        )
        await asyncio.gather(*(self._halt(active, ending) for active in list(self._by_trip.values())))
        if self._flusher is not None:
            self._flusher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._flusher
        await self._flush_once()
        self.store.close()
        self.metrics.unwatch_garbage_collector()

    # ----- thread-safe API for request handlers ---------------------------------------------------

    def submit(self, trip_id: int, chair_id: int) -> None:
        """Start driving a committed ``queued`` trip (callable from any thread)."""
        loop = self._require_loop()
        loop.call_soon_threadsafe(self._start_trip, trip_id, chair_id)

    def cancel_trip(self, trip_id: int, reason: str) -> bool:
        """Stop the trip's chair and end it ``cancelled``; False when the runner is not driving it."""
        ending = Ending(TripStatus.CANCELLED, reason, ChairStatus.IDLE)
        return self._call_from_thread(self._halt_trip(trip_id, ending))

    def emergency_stop(self, chair_id: int, reason: str) -> bool:
        """Halt the chair's wheels now and end its trip ``cancelled``; the chair becomes ``stopped``."""
        ending = Ending(TripStatus.CANCELLED, reason, ChairStatus.STOPPED, reason)
        return self._call_from_thread(self._halt_chair(chair_id, ending))

    def driver_health(self, chair_id: int) -> DriverHealth:
        """The chair driver's health (a chair without a driver yet is taken as healthy)."""
        return self._call_from_thread(self._driver_health(chair_id))

    async def _driver_health(self, chair_id: int) -> DriverHealth:
        driver = self.drivers.get(chair_id)
        return DriverHealth(ok=True, detail="no driver yet") if driver is None else await driver.health()

    def _require_loop(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            raise RuntimeError("trip runner not started")
        return self._loop

    def _call_from_thread(self, coroutine: Coroutine[Any, Any, T]) -> T:
        loop = self._require_loop()
        if threading.get_ident() == getattr(loop, "_thread_id", None):
            coroutine.close()
            raise RuntimeError("blocking runner call made from the event loop thread")
        return asyncio.run_coroutine_threadsafe(coroutine, loop).result(timeout=HALT_TIMEOUT_S)

    # ----- halting (event loop) -------------------------------------------------------------------

    async def _halt_trip(self, trip_id: int, ending: Ending) -> bool:
        active = self._by_trip.get(trip_id)
        if active is None:
            return False
        await self._halt(active, ending)
        return True

    async def _halt_chair(self, chair_id: int, ending: Ending) -> bool:
        active = self._by_chair.get(chair_id)
        if active is None:
            driver = self.drivers.get(chair_id)
            if driver is not None:
                await driver.stop()
            return False
        await self._halt(active, ending)
        return True

    async def _halt(self, active: ActiveTrip, ending: Ending) -> None:
        if not active.finishing and active.ending is None:
            active.ending = ending
            # Cancel before stopping: the task cannot run between these lines, and once cancelled it
            # never reaches another wheel command.
            if active.task is not None:
                active.task.cancel()
            if active.driver is not None:
                await active.driver.stop()
        if active.task is not None:
            # Wait until the trip's final state is written (shielded: our caller may time out).
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.shield(active.task)

    # ----- one trip (event loop) ------------------------------------------------------------------

    def _start_trip(self, trip_id: int, chair_id: int) -> None:
        if trip_id in self._by_trip:
            return
        active = ActiveTrip(trip_id=trip_id, chair_id=chair_id)
        self._by_trip[trip_id] = active
        self._by_chair[chair_id] = active
        self.metrics.trips_started_total += 1
        self.metrics.active_trips = len(self._by_trip)
        if self._closing:
            active.ending = Ending(TripStatus.INTERRUPTED, "the service was shutting down", ChairStatus.IDLE)
        active.task = self._require_loop().create_task(self._drive(active), name=f"trip-{trip_id}")

    async def _drive(self, active: ActiveTrip) -> None:
        outcome: Ending | None
        try:
            if active.ending is not None:
                outcome = active.ending
            else:
                outcome = await self._run_trip(active)
        except asyncio.CancelledError:
            task = asyncio.current_task()
            if task is not None:
                task.uncancel()
            outcome = active.ending or Ending(
                TripStatus.INTERRUPTED,
                "the trip's task was cancelled",
                ChairStatus.STOPPED,
                "trip task cancelled",
            )
        except Exception as error:
            log.exception("trip %s failed with an internal error", active.trip_id)
            # Unknown state: keep the chair stopped until a person looks at it.
            outcome = Ending(
                TripStatus.FAILED, f"internal error: {error}", ChairStatus.STOPPED, "internal error on a trip"
            )
        await self._finish(active, outcome)

    async def _finish(self, active: ActiveTrip, outcome: Ending | None) -> None:
        active.finishing = True
        final_pose: Pose3 | None = None
        try:
            if active.driver is not None:
                final_pose = await active.driver.stop()
                if active.running:
                    active.pose = final_pose
            if outcome is not None:
                samples, active.samples = active.samples, []
                await self.store.call(
                    self.store.finish,
                    active.trip_id,
                    active.chair_id,
                    outcome,
                    samples,
                    active.progress(),
                    final_pose,
                )
                self.metrics.trip_finished(outcome.status.value)
                log.info("trip %s %s: %s", active.trip_id, outcome.status.value, outcome.reason or "")
        except Exception:
            log.exception("could not record the end of trip %s", active.trip_id)
        finally:
            self._by_trip.pop(active.trip_id, None)
            if self._by_chair.get(active.chair_id) is active:
                del self._by_chair[active.chair_id]
            self.metrics.active_trips = len(self._by_trip)

    async def _run_trip(self, active: ActiveTrip) -> Ending | None:
        job = await self.store.call(self.store.load_job, active.trip_id)
        if job is None:
            return None  # cancelled or finished by someone else before it started
        driver = self.drivers.get_or_create(job.chair_id, job.driver_kind, job.size, job.stored_pose)
        active.driver = driver
        health = await driver.health()
        if not health.ok:
            why = f"chair driver not healthy: {health.detail}"
            return Ending(TripStatus.FAILED, why, ChairStatus.OFFLINE, why)

        start = await driver.pose()
        control_dt = self.period_s * driver.time_scale  # chair seconds per tick
        geometry = job.size.geometry()
        gains = plan_gains(job.plan)
        scene = plan_scene(job.plan, gains)
        self.metrics.preflights_total += 1
        try:
            route, preflight = await asyncio.to_thread(self._preflight, job, scene, geometry, gains, start, control_dt)
        except NoRoute as no_route:
            return Ending(TripStatus.FAILED, f"pre-flight found no route: {no_route.reason}", ChairStatus.IDLE)
        if preflight.status != "arrived":
            return Ending(TripStatus.FAILED, f"pre-flight {preflight.status}: {preflight.reason}", ChairStatus.IDLE)
        # The live controller drives the very route the pre-flight arrived on, with the same period.
        controller = Controller(scene, geometry, gains, goal=job.goal, dt=control_dt, waypoints=route)

        active.pose = start
        active.time_scale = driver.time_scale
        active.controller = controller
        route_length = controller.distance_remaining(start[0], start[1])
        active.chair_seconds_per_metre = preflight.time_s / route_length if route_length > 0 else 0.0
        first_eta = preflight.time_s / driver.time_scale
        marked = await self.store.call(
            self.store.mark_running,
            job.trip_id,
            start,
            preflight.time_s,
            preflight.path_length,
            preflight.min_clearance,
            route_length,
            first_eta,
        )
        if not marked:
            return None
        active.running = True
        time_limit = preflight.time_s * self.settings.trip_time_limit_factor + TRIP_TIME_SLACK_S
        return await self._tick_loop(active, driver, controller, geometry, control_dt, time_limit)

    async def _tick_loop(
        self,
        active: ActiveTrip,
        driver: ChairDriver,
        controller: Controller,
        geometry: ChairGeometry,
        control_dt: float,
        time_limit_s: float,
    ) -> Ending:
        loop = asyncio.get_running_loop()
        period = self.period_s
        metrics = self.metrics
        next_tick = loop.time()
        next_health = next_tick + self.settings.health_check_s
        trip_started = driver.now()
        previous = active.pose
        assert previous is not None
        while True:
            now = loop.time()
            lateness = max(0.0, now - next_tick)
            if metrics.observe_tick(lateness, period):
                active.late_ticks += 1
                next_tick = now  # skip the missed ticks rather than replaying them in a burst
            active.ticks += 1
            if active.max_lateness_s is None or lateness > active.max_lateness_s:
                active.max_lateness_s = lateness

            pose = await driver.pose()
            t = driver.now() - trip_started
            command = controller.command(*pose)
            active.distance_travelled += math.hypot(pose[0] - previous[0], pose[1] - previous[1])
            active.pose = previous = pose
            active.progress_dirty = True

            if command.arrived or command.blocked:
                # Stop at once (a late previous tick may still be holding a command) and log where it stood.
                pose = active.pose = await driver.stop()
                self._record(active, t, pose, 0.0, 0.0, command)
                if command.arrived:
                    return Ending(TripStatus.SUCCEEDED, None, ChairStatus.IDLE)
                return Ending(
                    TripStatus.FAILED,
                    f"blocked at ({pose[0]:.3g}, {pose[1]:.3g}), {command.distance_to_goal:.3g} m from the "
                    f"target: no wheel command keeps the chair clear of obstacles "
                    f"(clearance {command.clearance:.3g} m)",
                    ChairStatus.IDLE,
                )
            v_right, v_left = self._within_limits(command, geometry)
            await driver.command_wheel_speeds(v_right, v_left, hold_s=control_dt)
            self._record(active, t, pose, v_right, v_left, command)

            if t > time_limit_s:
                return Ending(
                    TripStatus.FAILED,
                    f"took longer than {time_limit_s:.0f} s (chair clock) at ({pose[0]:.3g}, {pose[1]:.3g}), "
                    f"{command.distance_to_goal:.3g} m from the target",
                    ChairStatus.IDLE,
                )
            if now >= next_health:
                next_health = now + self.settings.health_check_s
                health = await driver.health()
                if not health.ok:
                    why = f"chair driver not healthy: {health.detail}"
                    return Ending(TripStatus.FAILED, why, ChairStatus.OFFLINE, why)

            next_tick += period
            await asyncio.sleep(max(0.0, next_tick - loop.time()))

    def _record(self, active: ActiveTrip, t: float, pose: Pose3, v_right: float, v_left: float, cmd: Command) -> None:
        active.samples.append((active.seq, t, pose[0], pose[1], pose[2], v_right, v_left, cmd.L, cmd.L_dot))
        active.seq += 1

    def _within_limits(self, command: Command, geometry: ChairGeometry) -> tuple[float, float]:
        """The controller bounds the speeds itself (eqs 21–23); this is a second line of defence.

        Scaling both wheels by one factor keeps the arc's curvature: the chair drives a shorter piece of
        the same, already checked arc.
        """
        limits = self._speed_limits.get(geometry)
        if limits is None:
            limits = self._speed_limits[geometry] = (geometry.v_right_max, geometry.v_left_max)
        excess = max(abs(command.v_right) / limits[0], abs(command.v_left) / limits[1])
        if excess <= 1.0:
            return command.v_right, command.v_left
        if not self._warned_speed_limit:
            self._warned_speed_limit = True
            log.warning("controller asked for %.3g× the wheel-speed limit; scaled down", excess)
        return command.v_right / excess, command.v_left / excess

    def _preflight(
        self, job: TripJob, scene: Scene, geometry: ChairGeometry, gains: Gains, start: Pose3, dt: float
    ) -> tuple[np.ndarray, SimulationResult]:
        """Route through free space (setting ROUTING), then simulate the whole trip on it (worker thread).

        Returns the route's intermediate waypoints and the run; raises ``NoRoute`` when there is none.
        No re-route after a stall here: the live trip must be able to repeat exactly what was simulated.
        """
        if self.settings.routing:
            route = self.routers.route(job.plan, scene, geometry.protective_radius, (start[0], start[1]), job.goal)
            waypoints = route.waypoints[:-1]  # the goal is passed on its own
        else:
            waypoints = np.empty((0, 2))
        result = simulate(
            scene, geometry, gains, start=start, goal=job.goal, mode="sampled", dt=dt, record=False, waypoints=waypoints
        )
        return waypoints, result

    # ----- telemetry batches (event loop) ---------------------------------------------------------

    async def _flush_periodically(self) -> None:
        while True:
            await asyncio.sleep(self.settings.telemetry_flush_s)
            try:
                await self._flush_once()
            except Exception:
                log.exception("telemetry batch failed; samples of this batch are lost, trips go on")

    async def _flush_once(self) -> None:
        samples: dict[int, list[SampleRow]] = {}
        progress: list[Progress] = []
        for active in self._by_trip.values():
            if active.finishing:
                continue
            if active.samples:
                samples[active.trip_id], active.samples = active.samples, []
            if active.progress_dirty:
                active.progress_dirty = False
                snapshot = active.progress()
                if snapshot is not None:
                    progress.append(snapshot)
        if samples or progress:
            await self.store.call(self.store.write_batch, samples, progress)


def _warm_up_planner(dt: float) -> None:
    """One tiny routed trip and one controller call, so numba compiles (or loads) every kernel now."""
    geometry = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.3, max_wheel_speed=5.0)
    scene = Scene.from_arrays([2.0], [0.3], [0.3], [0.01], walls=[[2.0, -2.0, 2.0, -1.0, 0.1, 0.01]])
    route = Router(scene, geometry.protective_radius).route((0.0, 0.0), (4.0, 0.0))
    waypoints = route.waypoints[:-1]
    simulate(scene, geometry, Gains(), start=(0.0, 0.0, 0.0), goal=(4.0, 0.0), dt=dt, record=False, waypoints=waypoints)
    Controller(scene, geometry, Gains(), goal=(4.0, 0.0), dt=dt, waypoints=waypoints).command(0.0, 0.0, 0.0)
