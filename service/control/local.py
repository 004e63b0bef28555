"""The control plane that drives every chair, on its own thread and event loop in this process.

Nothing a request handler, a database query, a report or the routine scheduler does runs on the control
plane's loop, so none of it can hold up a control tick or an emergency stop. Request threads talk to the
control plane only through its thread-safe methods (``submit``, ``cancel_trip``, ``emergency_stop``,
``place_chair``, ``driver_health``); the database is reached from the control plane only through the
``TripStore`` writer thread.

Life of a trip in here:

1. ``submit`` (after the trip's row is committed) registers it and starts its task on the control loop.
2. A trip queued for a spot (``wait: true``, every spot taken) asks for one every second, first come
   first served, until one is free or its deadline passes.
3. Pre-flight (worker thread): ``planner.simulate_fleet`` drives the whole trip from the chair's pose
   with the live control period, round the chairs standing on the floor and the spots other trips have
   claimed, turning to the spot's heading at the end. If it does not arrive, the trip fails with the
   planner's reason and the chair is never commanded. With other chairs on trips, a second run with
   them moving too gives the ETA including the waits for them.
4. The trip joins its floor's ``FloorLoop`` (``service.control.floor``): one task per floor ticks every
   chair on it at CONTROL_HZ through one ``planner.Fleet``. A periodic flusher writes every trip's
   buffered samples and progress in one transaction per batch.
5. The trip ends when the fleet says so (arrived, blocked, too slow, waited too long for traffic), when
   the driver reports unhealthy, or when a caregiver cancels it or stops the chair.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import datetime as dt
import gc
import logging
import math
import sys
import threading
import time
from collections.abc import Awaitable, Callable, Coroutine
from concurrent.futures import Future
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from planner import (
    ChairGeometry,
    FleetCommand,
    FleetSettings,
)
from planner.warm_up import warm_up
from service.chairs.models import ChairStatus
from service.control.capacity import ControlCapacity
from service.control.client import STOP_ANSWER_S, ControlPlaneExit, StopOutcome, StopPending
from service.control.drivers.base import DriverHealth, LinkLost, LinkState, Pose3, link_limits
from service.control.drivers.registry import DriverRegistry
from service.control.floor import ActiveTrip, FloorLoop, lease_lost_ending, link_lost_ending
from service.control.metrics import ControlPlaneMetrics
from service.control.preflight import PreflightInput, PreflightPool
from service.control.store import Ending, Progress, SampleRow, TripJob, TripStore
from service.control.thread import ControlThread
from service.db import utcnow
from service.planning import ChairSize, RouterCache, plan_key
from service.settings import Settings
from service.trips.models import TripSource, TripStatus

if TYPE_CHECKING:
    from service.control.ownership import FloorOwnership

log = logging.getLogger(__name__)

T = TypeVar("T")

# Wait this long (wall-clock seconds) for a trip to be halted and written before giving up on a request.
HALT_TIMEOUT_S = 10.0
# How long a trip waits for a bridged chair's link (opened at its first trip) and a first pose, s.
DRIVER_READY_WAIT_S = 5.0
# Extra chair-clock seconds of driving a trip may take beyond TRIP_TIME_LIMIT_FACTOR × its pre-flight time: room
# for the traffic the pre-flight could not foresee (chairs sent later). Speed shaping halved trip times, so the
# factor alone gives that traffic half the room it had; 60 s gives it back.
TRIP_TIME_SLACK_S = 60.0
# Start-up waits this long at most for the pre-flight workers to load the planner (s).
PREFLIGHT_WARM_UP_S = 30.0
# Wall-clock seconds between a spot-waiting trip's attempts to claim a spot.
SPOT_RETRY_S = 1.0
# A queued trip no process has taken after this long (wall-clock s) counts as stranded.
STRANDED_AFTER_S = 10.0
GIL_SWITCH_INTERVAL_S = 0.001
#: How often the control loop checks that it still holds the leases of the floors it drives, s.
LEASE_WATCH_S = 0.1
#: How long a stop or cancel for a chair another process drives waits for that process to act, s.
REMOTE_WAIT_S = 3.0
#: How often it looks meanwhile, s.
REMOTE_POLL_S = 0.05
#: After a halt, how long the control plane waits for the stop's request to ask for the trip's ending before it ends
#: the trip itself (the request may never come: its handler died between the two), wall-clock s. The wheels are
#: halted meanwhile; the wait is long enough that a loaded machine's slow request still records its own reason.
STOP_FOLLOW_UP_S = 5.0
#: The reason a stop ended by the control plane itself records.
STOP_REQUEST_LOST = "emergency stop (its request did not complete)"

class LocalControlPlane:
    def __init__(self, settings: Settings, session_factory: sessionmaker[Session], owner: str) -> None:
        self.settings = settings
        self.period_s = settings.control_period_s
        self.control_dt = self.period_s * settings.time_scale  # chair seconds per tick
        self.fleet_settings = FleetSettings(pair_margin=settings.pair_margin_m, traffic_wait_s=settings.traffic_wait_s,
                                            speed_shaping=settings.speed_shaping)
        self.metrics = ControlPlaneMetrics()
        # Who drives a trip (leases.process_identity, made before the engines, whose sessions carry its fence
        # name): written on the trip when this process takes it, so no other process's supervisor takes it for
        # stranded, and every write for it is fenced on it.
        self.owner = owner
        # Why the last renewal of the floor leases failed (None after one that succeeded): said on the trips of
        # a floor given up when its lease ran out unrenewed — a locked or unreachable database, not a takeover.
        self.lease_problem: str | None = None
        self.store = TripStore(session_factory, self.metrics, self.owner)
        self.drivers = DriverRegistry(settings.time_scale, settings.link_timeout_s, settings.control_period_s)
        self.routers = RouterCache()
        self.preflights = PreflightPool(settings.preflight_processes, self.routers, settings.preflight_budget_s,
                                        memory_mb=settings.preflight_memory_mb)
        self._control: ControlThread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._by_trip: dict[int, ActiveTrip] = {}
        self._by_chair: dict[int, ActiveTrip] = {}
        self._floors: dict[int, FloorLoop] = {}
        # Admission: how many chairs drive at once, in arrival order, with loans (service.control.capacity).
        self.capacity = ControlCapacity(settings, self.metrics, self.period_s, self._by_trip.get)
        self._capacity_pump: asyncio.Task[None] | None = None
        self._flusher: asyncio.Task[None] | None = None
        self._closing = False
        self._warned_speed_limit = False
        self._speed_limits: dict[ChairGeometry, tuple[float, float]] = {}
        # Which floors this process may drive, and until when (monotonic s): set by the floor ownership
        # thread (``service.control.ownership``) as it takes and renews their leases.
        self.ownership: FloorOwnership | None = None
        self.engines: tuple[Engine, ...] = ()  # disposed at shutdown (``service.control.hosts`` makes them)
        # A control plane on a thread is never restarted (ControlPlaneProcess keeps those of its processes).
        self.exits: list[ControlPlaneExit] = []
        self._floor_deadlines: dict[int, float] = {}
        self._lease_watch: asyncio.Task[None] | None = None
        self._submitted: set[int] = set()  # handed over, not yet started on the control loop
        self._stops_awaited: collections.Counter[int] = collections.Counter()  # halts whose request is to come
        self._stop_records: set[asyncio.Task[Any]] = set()  # emergency stops' records still being written
        self._supervisor: asyncio.Task[None] | None = None

    # ----- life cycle -------------------------------------------------------------------------------

    async def start(self) -> None:
        """Start the control plane's thread and loop (called on the application's loop)."""
        self._control = ControlThread()
        self._loop = self._control.start()
        await asyncio.wrap_future(self._control.submit(self._start_on_control_plane()))
        # Everything loaded so far (FastAPI, SQLAlchemy, numba's compiled kernels: ~200k objects) lives as
        # long as the process. Freezing it keeps full collections from scanning it again: otherwise one
        # takes ~60 ms on this machine and every chair misses a tick.
        gc.collect()
        gc.freeze()
        # Request and writer threads run Python too; a thread holding the GIL keeps it for up to the
        # switch interval (5 ms by default) before the control loop gets it back.
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL_S))
        self.metrics.watch_garbage_collector()

    async def _start_on_control_plane(self) -> None:
        loop = asyncio.get_running_loop()
        self._flusher = loop.create_task(self._flush_periodically(), name="telemetry-flusher")
        self._supervisor = loop.create_task(self._supervise(), name="supervisor")
        self._lease_watch = loop.create_task(self._watch_leases(), name="lease-watch")
        self._capacity_pump = loop.create_task(self.capacity.pump(), name="capacity-pump")
        self.preflights.start()  # its workers load the planner at a lower priority, alongside this
        if self.settings.warm_up_planner:
            # Compile the planner's kernels off the loop so the first trip's ticks are not held up.
            await asyncio.to_thread(warm_up, self.control_dt)
            if not await self.preflights.warmed(PREFLIGHT_WARM_UP_S):
                log.warning("the pre-flight workers had not loaded the planner %.0f s after start-up; the first "
                            "pre-flights may be late", PREFLIGHT_WARM_UP_S)

    async def shutdown(self) -> None:
        """Stop every chair that is moving; their trips end ``interrupted`` and the chairs ``stopped``."""
        if self._control is None:
            return
        await asyncio.wrap_future(self._control.submit(self._shutdown_on_control_plane()))
        self._control.stop()
        self.preflights.close()
        self.store.close()
        self.metrics.unwatch_garbage_collector()
        if self.ownership is not None:  # then the floors, so another process takes them at once
            await asyncio.to_thread(self.ownership.stop)
        for engine in self.engines:
            engine.dispose()

    async def _shutdown_on_control_plane(self) -> None:
        self._closing = True
        self.capacity.closing = True  # the trips waiting for room are handed back, not started
        # The supervisor first: the trips handed back below leave the control plane before their hand-back is
        # written, and it would take them for strays meanwhile.
        if self._supervisor is not None:
            self._supervisor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._supervisor
        ending = Ending(
            TripStatus.INTERRUPTED,
            "the service shut down during the trip",
            ChairStatus.STOPPED,
            "the service shut down while the chair was on a trip; check the rider, then release the chair",
        )
        # Trips whose chair has not moved yet are handed back (another process starts them); the moving
        # ones stop: a chair is never handed over mid-trip.
        unstarted = [active for active in self._by_trip.values() if not active.running]
        await asyncio.gather(*(self._hand_back(active) for active in unstarted))
        await asyncio.gather(*(self._halt(active, ending) for active in list(self._by_trip.values())))
        if unstarted:
            await self.store.call(self.store.hand_back, [active.trip_id for active in unstarted])
        for task in (self._flusher, self._supervisor, self._lease_watch, self._capacity_pump):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        self._flush_once()
        await asyncio.to_thread(self.drivers.close_all)

    # ----- thread-safe API for request handlers -----------------------------------------------------

    def submit(self, trip_id: int, chair_id: int, floorplan_id: int) -> None:
        """A ``queued`` trip was committed (any thread): drive it now if this process owns its floor; else
        the floor's owner starts it (told by NOTIFY or finding it when it polls), or this process takes the
        floor if nobody holds it."""
        if self.owns(floorplan_id):
            self.submit_local(trip_id, chair_id, floorplan_id)
        elif self.ownership is not None:
            self.ownership.wake()

    def submit_local(self, trip_id: int, chair_id: int, floorplan_id: int) -> None:
        """Start driving a committed ``queued`` trip on a floor this process owns (callable from any thread;
        a trip already started is left alone)."""
        loop = self._require_loop()
        if trip_id in self._submitted:
            return
        self._submitted.add(trip_id)
        loop.call_soon_threadsafe(self._start_trip, trip_id, chair_id, floorplan_id)

    def owns(self, floorplan_id: int) -> bool:
        """True while this process holds the floor's lease (as of its last renewal)."""
        deadline = self._floor_deadlines.get(floorplan_id)
        return deadline is not None and time.monotonic() < deadline

    def set_floor_deadlines(self, deadlines: dict[int, float]) -> None:
        """The floor ownership thread renewed or took floors: drive each until its deadline (monotonic s);
        any other floor is no longer ours."""
        self._floor_deadlines = deadlines

    def lease_lapsed_reason(self) -> str:
        """Why a floor whose lease ran out unrenewed was given up: the database refused or did not answer the
        renewals (``lease_problem``, set by the ownership thread), or nothing tried (this process stalled)."""
        problem = self.lease_problem
        if problem:
            return f"this process could not renew the floor's lease in time: {problem}"
        waiting = self.ownership.looking_for() if self.ownership is not None else 0.0
        if waiting > LEASE_WATCH_S:
            return (f"this process could not renew the floor's lease in time: the database has not answered the "
                    f"renewal for {waiting:.1f} s")
        return "this process could not renew the floor's lease in time (it stalled)"

    def drop_floor(self, floorplan_id: int, why: str | None = None) -> None:
        """This process no longer holds the floor's lease (any thread): its moving chairs stop and their trips
        end ``interrupted`` saying ``why``; its unstarted trips are handed back untouched (the floor's new
        owner starts them)."""
        self._floor_deadlines.pop(floorplan_id, None)
        loop = self._require_loop()
        loop.call_soon_threadsafe(lambda: loop.create_task(self._drop_floor(floorplan_id, why)))

    async def _drop_floor(self, floorplan_id: int, why: str | None = None) -> None:
        trips = [active for active in self._by_trip.values() if active.floorplan_id == floorplan_id]
        if trips:
            # The same ending as the floor's own tick gives when it finds the lease gone first.
            ending = lease_lost_ending(why or self.lease_lapsed_reason())
            log.error("floor %s given up with %d trip(s) on it: %s", floorplan_id, len(trips), ending.reason)
            unstarted = [active for active in trips if not active.running]
            await asyncio.gather(*(self._hand_back(active) for active in unstarted))
            await asyncio.gather(*(self._halt(active, ending) for active in trips if active.running))
            # In the database too: whoever holds the floor next — this process again, after a stall that did
            # not cost the lease — takes them on (an owner left set would keep every process off them).
            handed = [active.trip_id for active in unstarted if active.handed_back]
            if handed:
                try:
                    await self.store.call(self.store.hand_back, handed)
                except Exception:
                    log.exception("could not write the hand-back of trips %s; the supervisor hands them back",
                                  handed)
        self._forget_drivers_of(floorplan_id)

    def _forget_drivers_of(self, floorplan_id: int) -> None:
        """The floor is another process's now: its chairs' drivers go (a simulated chair's pose would be stale
        when the floor comes back; a bridged chair's link is closed, so that the chair has one client)."""
        floor = self._floors.get(floorplan_id)
        if floor is None:
            return
        idle = [chair_id for chair_id in floor.chair_ids() if chair_id not in self._by_chair]
        loop = asyncio.get_running_loop()
        for driver in self.drivers.forget_all(idle):
            loop.run_in_executor(None, driver.close)

    async def _watch_leases(self) -> None:
        """On the control loop: a floor whose lease this process could not renew in time is given up here,
        even when the ownership thread itself is stuck (the database hangs)."""
        while True:
            await asyncio.sleep(LEASE_WATCH_S)
            now = time.monotonic()
            for floorplan_id in {active.floorplan_id for active in self._by_trip.values()}:
                deadline = self._floor_deadlines.get(floorplan_id)
                if deadline is not None and now >= deadline:
                    del self._floor_deadlines[floorplan_id]
                    await self._drop_floor(floorplan_id)

    async def _hand_back(self, active: ActiveTrip) -> None:
        """Stop working on a trip whose chair has not moved, writing nothing: another process takes it."""
        if active.finishing or active.ending is not None or active.running:
            return
        active.handed_back = True
        if active.floor is not None:
            active.floor.end(active.chair_id, "handed back")
        if active.task is not None:
            active.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.shield(active.task)

    def halt_now(self, chair_id: int) -> None:
        """Stop the chair's wheels at once, before anything else is known or done (any thread; returns at
        once). The trip's ending and the chair's state follow from ``emergency_stop``."""
        self.metrics.emergency_stops.inc()
        self._require_loop().call_soon_threadsafe(self._halt_wheels, chair_id)

    async def emergency_stop_async(self, chair_id: int, reason: str) -> StopOutcome:
        """From an async handler: halt the chair, end its trip ``cancelled`` and keep it ``stopped`` (all on
        the control plane and its own database connection); returns the chair as then stored, and its
        active trip's id (None), or None when there is no such chair — or, when the database has not taken the
        record within STOP_ANSWER_S, a ``StopPending`` (the record is written when it answers)."""
        return await asyncio.wait_for(asyncio.wrap_future(self.emergency_stop_future(chair_id, reason)),
                                      HALT_TIMEOUT_S)

    def emergency_stop_future(self, chair_id: int, reason: str) -> Future[StopOutcome]:
        """``_emergency_stop`` on the control loop, from any thread (its answer comes within STOP_ANSWER_S)."""
        return asyncio.run_coroutine_threadsafe(self._emergency_stop(chair_id, reason), self._require_loop())

    async def _emergency_stop(self, chair_id: int, reason: str) -> StopOutcome:
        if self._stops_awaited[chair_id] > 0:
            self._stops_awaited[chair_id] -= 1
        asked = time.monotonic()
        active = self._by_chair.get(chair_id)
        driver = active.driver if active is not None and active.driver is not None else self.drivers.get(chair_id)
        # Halted: this process drives the chair's trip, or holds its driver, or the chair stands on a floor this
        # process drives (then nothing else can move it). Otherwise only the database knows who drives it.
        mine = active is not None or driver is not None or any(
            chair_id in floor.geometries and self.owns(floorplan_id) for floorplan_id, floor in self._floors.items())
        # The record goes on to the end whatever the caller does: a database that is away delays it, and the
        # writer retries until it answers (the chair stays halted meanwhile: no floor commands it any more).
        stored_at, abandoned = asyncio.Event(), threading.Event()
        record = asyncio.get_running_loop().create_task(
            self._stop_and_record(chair_id, reason, stored_at, abandoned), name=f"stop-record-{chair_id}")
        self._stop_records.add(record)
        record.add_done_callback(self._stop_records.discard)
        record.add_done_callback(_log_failure)
        if driver is not None:
            # The wheels were stopped by halt_now, ahead of this; stopping again is how to know it is done (a
            # bridged chair: the zero command sent). Never more than the answer's time.
            with contextlib.suppress(Exception):
                await asyncio.wait_for(driver.stop(), STOP_ANSWER_S)
        # A database known to be away is not waited for at all.
        left = 0.0 if self.store.database_away() else STOP_ANSWER_S - (time.monotonic() - asked)
        done, _ = await asyncio.wait({record}, timeout=max(0.0, left))
        if record not in done and stored_at.is_set():
            # The database answers: the rest is another process acting on the stop, awaited as before.
            done, _ = await asyncio.wait({record}, timeout=REMOTE_WAIT_S + STOP_ANSWER_S)
        if record in done:
            return record.result()
        if mine:
            log.warning("chair %d: emergency stop answered before its record (the database has not answered for "
                        "%.1f s); the record follows", chair_id, time.monotonic() - asked)
        else:
            # Its caller hears that the stop failed (and sends it again): nothing of it is done later — a stop
            # delivered when the database is back could halt a chair released and sent on since.
            abandoned.set()
            record.cancel()
            log.warning("chair %d: emergency stop of a chair this process does not drive, with the database away; "
                        "answered 503 and dropped", chair_id)
        return StopPending(chair_id, halted=mine, trip_id=None if active is None else active.trip_id,
                           waited_s=time.monotonic() - asked)

    def _follow_up_halt(self, chair_id: int) -> None:
        """A halt whose request never asked for the trip's ending: end it here, so that no chair is left
        halted with its trip ``running`` (on the control loop)."""
        if self._stops_awaited[chair_id] <= 0:
            return
        self._stops_awaited[chair_id] -= 1
        log.warning("chair %d: emergency stop request did not complete; ending its trip", chair_id)
        task = asyncio.get_running_loop().create_task(self._stop_and_record(chair_id, STOP_REQUEST_LOST),
                                                      name=f"stop-follow-up-{chair_id}")
        task.add_done_callback(_log_failure)

    async def _stop_and_record(self, chair_id: int, reason: str, stored_at: asyncio.Event | None = None,
                               abandoned: threading.Event | None = None) -> tuple[Any, int | None] | None:
        """Halt, then record: the trip ended, the chair ``stopped``; for a chair another process drives, the stop
        posted to it and its acting awaited (briefly). ``stored_at`` is set once the chair's ``stopped`` is
        stored: the database answers, and what is left is up to the other process. Once ``abandoned`` is set,
        nothing more is written."""
        ending = Ending(TripStatus.CANCELLED, reason, ChairStatus.STOPPED, reason)
        here = await self._halt_chair(chair_id, ending)
        await self.store.call_first(self.store.stop_chair, chair_id, reason, abandoned)
        if stored_at is not None:
            stored_at.set()
        stored = await self.store.call(self.store.read_chair, chair_id)
        if here or stored is None or stored[1] is None:
            return stored
        # Its trip is driven by another process: ask the floor's owner, and wait (briefly) until it acted.
        await self.store.call(self.store.post_request, stored[0].floorplan_id, "stop", chair_id, None, reason,
                              abandoned)

        async def trip_ended() -> bool:
            nonlocal stored
            stored = await self.store.call(self.store.read_chair, chair_id)
            return stored is None or stored[1] is None

        await _wait_for_remote(trip_ended)
        return stored

    def _halt_wheels(self, chair_id: int) -> None:
        """On the control loop, first thing: no further command for this chair, and its wheels stopped."""
        active = self._by_chair.get(chair_id)
        if active is not None and active.floor is not None:
            active.floor.end(chair_id, "emergency stop")
        driver = active.driver if active is not None and active.driver is not None else self.drivers.get(chair_id)
        if driver is not None:
            asyncio.get_running_loop().create_task(driver.stop(), name=f"halt-{chair_id}")
        self._stops_awaited[chair_id] += 1
        asyncio.get_running_loop().call_later(STOP_FOLLOW_UP_S, self._follow_up_halt, chair_id)

    def cancel_trip(self, trip_id: int, reason: str) -> bool:
        """Stop the trip's chair and end it ``cancelled``; False when this process is not driving it."""
        ending = Ending(TripStatus.CANCELLED, reason, ChairStatus.IDLE)
        return self._call_from_thread(self._halt_trip(trip_id, ending))

    def cancel_remote_trip(self, trip_id: int, floorplan_id: int, reason: str) -> bool:
        """Ask the process driving the trip to cancel it and wait (briefly) until it has ended; False when
        it has not ended meanwhile (request thread)."""
        return self._call_from_thread(self._cancel_remote(trip_id, floorplan_id, reason))

    async def _cancel_remote(self, trip_id: int, floorplan_id: int, reason: str) -> bool:
        if await self._halt_trip(trip_id, Ending(TripStatus.CANCELLED, reason, ChairStatus.IDLE)):
            return True  # it came here meanwhile
        await self.store.call(self.store.post_request, floorplan_id, "cancel", None, trip_id, reason)

        async def trip_ended() -> bool:
            return not await self.store.call(self.store.trip_is_active, trip_id)

        return await _wait_for_remote(trip_ended)

    def emergency_stop(self, chair_id: int, reason: str) -> bool:
        """Halt the chair's wheels now and end its trip ``cancelled``; the chair becomes ``stopped``."""
        ending = Ending(TripStatus.CANCELLED, reason, ChairStatus.STOPPED, reason)
        return self._call_from_thread(self._halt_chair(chair_id, ending))

    def driver_health(self, chair_id: int) -> DriverHealth:
        """The chair driver's health (a chair without a driver yet is taken as healthy)."""
        return self._call_from_thread(self._driver_health(chair_id))

    def place_chair(self, floorplan_id: int, chair_id: int, size: ChairSize, pose: Pose3) -> None:
        """A chair registered on a floor: the floor's other chairs must keep clear of it from now on (told
        to the floor's owner when that is another process)."""
        loop = self._require_loop()
        loop.call_soon_threadsafe(self._place_chair, floorplan_id, chair_id, size, pose)
        if not self.owns(floorplan_id):
            self._post_soon(floorplan_id, "place", chair_id)

    def place_stored_chair(self, floorplan_id: int, chair_id: int) -> None:
        """Another process registered a chair on a floor this process drives: keep clear of it (as stored)."""
        loop = self._require_loop()

        async def place() -> None:
            stored = await self.store.call(self.store.read_chair, chair_id)
            if stored is not None:
                chair = stored[0]
                self._place_chair(floorplan_id, chair_id, chair.size, chair.pose)

        loop.call_soon_threadsafe(lambda: loop.create_task(place()))

    def _post_soon(self, floorplan_id: int, kind: str, chair_id: int | None) -> None:
        """Post a control request for the floor's owner from the control plane's writer (any thread)."""
        loop = self._require_loop()

        async def post() -> None:
            try:
                await self.store.call(self.store.post_request, floorplan_id, kind, chair_id, None, None)
            except Exception:
                log.exception("could not post a %s request for floor %s", kind, floorplan_id)

        loop.call_soon_threadsafe(lambda: loop.create_task(post()))

    def link_state(self, chair_id: int) -> LinkState | None:
        """The chair's link as its driver last saw it (any thread; reads a snapshot, never waits)."""
        driver = self.drivers.get(chair_id)
        return None if driver is None else driver.link_state()

    def link_snapshot(self, floors: set[int]) -> dict[int, dict[str, dict[str, Any]]]:
        """The links of the bridged chairs on ``floors`` (those this process drives), by floor and chair id,
        for the other processes to show (any thread; written with the lease renewal)."""
        snapshot: dict[int, dict[str, dict[str, Any]]] = {}
        for floorplan_id, floor in list(self._floors.items()):
            if floorplan_id not in floors:
                continue
            for chair_id in list(floor.geometries):
                state = self.link_state(chair_id)
                if state is not None:
                    snapshot.setdefault(floorplan_id, {})[str(chair_id)] = dataclasses.asdict(state)
        return snapshot

    def bridge_changed(self, chair_id: int, floorplan_id: int | None = None) -> None:
        """The chair's link settings changed: its old link is closed; the next trip opens the new one (in
        the floor's owner too, when that is another process)."""
        loop = self._require_loop()
        if floorplan_id is not None and not self.owns(floorplan_id):
            self._post_soon(floorplan_id, "link", chair_id)

        def drop() -> None:
            if chair_id in self._by_chair:
                return  # on a trip (refused by the API): the settings apply from its next trip
            driver = self.drivers.forget(chair_id)
            if driver is not None:
                loop.run_in_executor(None, driver.close)

        loop.call_soon_threadsafe(drop)

    def writer_health(self) -> tuple[bool, str | None]:
        """Whether the control plane's last database write succeeded, and what is wrong if not (any thread)."""
        writer = self.store.writer
        if writer.healthy:
            return True, None
        return False, f"database writes fail and are being retried: {writer.last_error}"

    def metrics_text(self) -> str:
        """The control plane's metrics in the Prometheus text format (any thread)."""
        self.control_capacity()
        return self.metrics.prometheus_text()

    def floor_deadlines(self) -> dict[int, float]:
        """The floors this process drives and until when (monotonic s, as of the last lease renewal)."""
        return dict(self._floor_deadlines)

    def link_states(self) -> dict[int, LinkState]:
        """Every bridged chair's link as its driver last saw it (any thread; never waits)."""
        states = {}
        for chair_id in self.drivers.chair_ids():
            state = self.link_state(chair_id)
            if state is not None:
                states[chair_id] = state
        return states

    def drives_on(self, floorplan_id: int) -> bool:
        """Whether this process has a trip (queued or running) on the floor (any thread; a snapshot). A trip
        handed over but not started yet is queued in the database, where ``leases.floors_with_work`` sees it."""
        return any(active.floorplan_id == floorplan_id for active in list(self._by_trip.values()))

    def chairs_on_trips(self) -> set[int]:
        """Chairs with a queued or running trip in this process (control loop)."""
        return set(self._by_chair)

    def _place_chair(self, floorplan_id: int, chair_id: int, size: ChairSize, pose: Pose3) -> None:
        floor = self._floors.get(floorplan_id)
        if floor is not None:
            floor.place(chair_id, size.geometry(), pose)

    async def _driver_health(self, chair_id: int) -> DriverHealth:
        driver = self.drivers.get(chair_id)
        return DriverHealth(ok=True, detail="no driver yet") if driver is None else await driver.health()

    def _require_loop(self) -> asyncio.AbstractEventLoop:
        if self._loop is None:
            raise RuntimeError("control plane not started")
        return self._loop

    def _call_from_thread(self, coroutine: Coroutine[Any, Any, T]) -> T:
        loop = self._require_loop()
        if self._control is not None and threading.current_thread() is self._control.thread:
            coroutine.close()
            raise RuntimeError("blocking control-plane call made from the control plane's own thread")
        return asyncio.run_coroutine_threadsafe(coroutine, loop).result(timeout=HALT_TIMEOUT_S)

    # ----- halting (control loop) -------------------------------------------------------------------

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
            # Out of the floor's hands before anything else: no further tick commands this chair.
            if active.floor is not None:
                active.floor.end(active.chair_id, ending.reason or ending.status.value)
            if active.task is not None:
                active.task.cancel()
            if active.driver is not None:
                await active.driver.stop()
        if active.task is not None:
            # Wait until the trip's final state is written (shielded: our caller may time out).
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.shield(active.task)

    # ----- one trip (control loop) ------------------------------------------------------------------

    def _start_trip(self, trip_id: int, chair_id: int, floorplan_id: int) -> None:
        self._submitted.discard(trip_id)
        if trip_id in self._by_trip or self._closing:
            return  # already driven; or shutting down: left queued for another process (or the next start)
        active = ActiveTrip(trip_id=trip_id, chair_id=chair_id, floorplan_id=floorplan_id)
        self._by_trip[trip_id] = active
        self._by_chair[chair_id] = active
        self.metrics.trips_started.inc()
        self.metrics.active_trips.set(len(self._by_trip))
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
            outcome = None if active.handed_back else active.ending or Ending(
                TripStatus.INTERRUPTED,
                "the trip's task was cancelled",
                ChairStatus.STOPPED,
                "trip task cancelled",
            )
        except LinkLost as lost:
            # Before the floor's watchdog had it (the start's pose read): the same ending.
            self.metrics.link_losses.inc()
            outcome = link_lost_ending(str(lost))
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
            if active.floor is not None:
                active.floor.end(active.chair_id, (outcome.reason if outcome else None) or "trip ended")
            if active.driver is not None:
                final_pose = await active.driver.stop()
                if active.running:
                    active.pose = final_pose
                if active.floor is not None and active.chair_id in active.floor.geometries:
                    active.floor.place(active.chair_id, active.floor.geometries[active.chair_id], final_pose)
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
            self.capacity.ended(active.trip_id)  # its room goes to the next in line at once
            self._by_trip.pop(active.trip_id, None)
            if self._by_chair.get(active.chair_id) is active:
                del self._by_chair[active.chair_id]
            self.metrics.active_trips.set(len(self._by_trip))

    def driving_count(self) -> int:
        """Chairs this process is driving now (or has let through to drive), on every floor."""
        return self.capacity.driving_count()

    def control_capacity(self) -> int:
        """Chairs this process lets drive at once now (``ControlCapacity.limit``)."""
        return self.capacity.limit()

    def note_waiting_chair(self, active: ActiveTrip, chair_id: int | None) -> None:
        """The fleet says ``active``'s chair now stands still for ``chair_id`` (None: for no chair)."""
        self.capacity.note_waiting_chair(active, chair_id)

    def _floor_for(self, job: TripJob) -> FloorLoop:
        """The floor's coordinator, built on first use and rebuilt when its plan was replaced."""
        key = plan_key(job.plan)
        floor = self._floors.get(job.floorplan_id)
        if floor is None or (floor.key != key and not floor.trips):
            floor = self._floors[job.floorplan_id] = FloorLoop(self, job.floorplan_id, key, job.plan)
        floor.sync(job.floor_chairs)
        return floor

    async def _claim_goal(self, active: ActiveTrip, job: TripJob, floor: FloorLoop) -> TripJob | Ending | None:
        """Wait for the trip's place (a free spot, or its point) to be free, first come first served, until
        the trip's deadline."""
        deadline = job.spot_deadline or (utcnow() + dt.timedelta(seconds=self.settings.traffic_wait_s))
        last_reason = None
        while True:
            got = await self.store.call(self.store.claim_goal, job.trip_id, floor.live_poses())
            if got is None or isinstance(got, TripJob):
                return got
            if got != last_reason:
                last_reason = got
                active.waiting_for = got
                await self.store.call(self.store.set_waiting, job.trip_id, got)
            if utcnow() >= deadline:
                waited = (utcnow() - deadline).total_seconds()
                return Ending(TripStatus.FAILED, f"its place did not become free in time: {got} (deadline passed "
                              f"{waited:.0f} s ago)", ChairStatus.IDLE)
            await asyncio.sleep(SPOT_RETRY_S)

    async def _run_trip(self, active: ActiveTrip) -> Ending | None:
        job = await self.store.call(self.store.load_job, active.trip_id, self.owner)
        if job is None:
            return None  # cancelled or finished by someone else before it started
        floor = self._floor_for(job)
        driver, replaced = self.drivers.get_or_create(job.chair_id, job.driver_kind, job.size, job.stored_pose,
                                                      job.bridge)
        if replaced is not None:
            asyncio.get_running_loop().run_in_executor(None, replaced.close)
        active.driver = driver
        await driver.wait_ready(DRIVER_READY_WAIT_S)  # a bridged chair's link, opened just now
        health = await driver.health()
        if not health.ok:
            why = f"chair driver not healthy: {health.detail}"
            return Ending(TripStatus.FAILED, why, ChairStatus.OFFLINE, why)
        start = await driver.pose()
        active.pose = start
        geometry = job.size.geometry()
        _, too_slow = link_limits(driver.latency_bound_s(), self.control_dt, geometry.max_linear_speed,
                                  geometry.wheel_radius, self.settings.link_timeout_s)
        if too_slow is not None:
            return Ending(TripStatus.FAILED, f"chair {job.chair_id} cannot be driven: {too_slow}", ChairStatus.IDLE)
        floor.place(job.chair_id, geometry, start)
        if job.goal_pending:
            claimed = await self._claim_goal(active, job, floor)
            if claimed is None or isinstance(claimed, Ending):
                return claimed
            job = claimed
            floor = self._floor_for(job)
            active.waiting_for = None
        active.goal = job.goal
        active.heading = job.goal_theta
        active.routine = job.source == TripSource.ROUTINE.value

        control_dt = self.control_dt
        self.metrics.preflights.inc()
        departs_at = None if job.depart_at is None else time.time() + (job.depart_at - utcnow()).total_seconds()
        snapshot = floor.snapshot(job.chair_id, departs_at)
        asked = time.monotonic()
        preflight = await self.preflights.run(PreflightInput(
            job.plan, geometry, start, job.goal, job.goal_theta, snapshot.parked, snapshot.movers, control_dt,
            self.fleet_settings, self.settings.routing, routine=active.routine, parked_labels=snapshot.parked_labels))
        self.metrics.preflight_seconds.observe(time.monotonic() - asked)
        self.metrics.preflight_compute_seconds.observe(preflight.compute_s)
        run = preflight.run
        if not run.arrived:
            return Ending(TripStatus.FAILED, f"pre-flight {run.status.value}: {run.reason}", ChairStatus.IDLE,
                          preflight_status=run.status.value)
        if job.depart_at is not None and utcnow() < job.depart_at:
            # Fired ahead so that the pre-flight is done in time: the chair leaves at its departure.
            leave = job.depart_at
            active.waiting_for = f"ready; leaves at {leave:%H:%M:%S} UTC (its scheduled departure)"
            assert departs_at is not None
            floor.departing[job.chair_id] = (active, departs_at)
            try:
                await self.store.call(self.store.set_waiting, job.trip_id, active.waiting_for, run.status.value)
                await asyncio.sleep(max(0.0, (leave - utcnow()).total_seconds()))
            finally:
                floor.departing.pop(job.chair_id, None)
            active.waiting_for = None
            moved = await driver.pose()
            if math.hypot(moved[0] - start[0], moved[1] - start[1]) > 0.05:
                return Ending(TripStatus.FAILED, "the chair moved while waiting to depart; send it again",
                              ChairStatus.IDLE)
        await self.capacity.wait(active, job.trip_id, lambda why: self.store.call(
            self.store.set_waiting, job.trip_id, why, run.status.value))
        route = run.route
        route_length = float(np.sum(np.hypot(*np.diff(route, axis=0).T))) if route.shape[0] > 1 else 0.0
        active.time_scale = driver.time_scale
        active.chair_seconds_per_metre = run.time_s / route_length if route_length > 0 else 0.0
        # The trip's clocks start at one instant, before the write: telemetry's t (the floor's chair clock)
        # and started_at (UTC) then tell the same time however long the write takes, so a sample put on the
        # wall clock (started_at + t / time scale) is where the chair was then.
        started_at, chair_started = utcnow(), floor.now()
        marked = await self.store.call_first(  # the chair leaves when this is written: ahead of the queue
            self.store.mark_running,
            job.trip_id,
            start,
            run.time_s,
            run.path_length,
            run.min_clearance,
            route_length,
            preflight.eta_s / driver.time_scale,
            run.status.value,
            preflight.eta_s,
            started_at,
        )
        if not marked:
            return None
        # The live trip drives the very route the pre-flight arrived on, with the same period.
        time_limit = run.time_s * self.settings.trip_time_limit_factor + TRIP_TIME_SLACK_S
        priority = 0.0 if active.routine else 1.0
        loop = asyncio.get_running_loop()
        active.outcome = loop.create_future()
        active.chair_started = chair_started
        active.pose = await driver.pose()
        refused = floor.begin(active, geometry, job.goal, job.goal_theta, route[1:] if route.shape[0] > 1 else None,
                          priority, time_limit)
        if refused is not None:
            return Ending(TripStatus.FAILED, f"cannot start: {refused}", ChairStatus.IDLE)
        active.floor = floor
        active.running = True
        return await active.outcome

    def within_limits(self, command: FleetCommand, geometry: ChairGeometry) -> tuple[float, float]:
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

    # ----- telemetry batches (control loop) ---------------------------------------------------------

    async def _flush_periodically(self) -> None:
        while True:
            await asyncio.sleep(self.settings.telemetry_flush_s)
            try:
                self._flush_once()
            except Exception:
                log.exception("could not hand telemetry to the writer; trips go on")

    async def _supervise(self) -> None:
        """Trips this process took in the database that no task of its drives (a failed hand-over, a crashed
        task): a queued one is handed back (its chair never moved; the floor's owner starts it), a running one
        ends ``interrupted`` with the reason and its chair ``stopped`` (a caregiver checks the rider)."""
        while True:
            await asyncio.sleep(self.settings.supervisor_s)
            try:
                rows = await self.store.call(self.store.active_trips)
                now = utcnow()
                for trip_id, chair_id, status, owner, created_at in rows:
                    if trip_id in self._by_trip or trip_id in self._submitted or owner != self.owner:
                        continue  # driven; or another process's (or nobody's yet: the floor's owner starts it)
                    if status == TripStatus.QUEUED.value and (now - created_at).total_seconds() < STRANDED_AFTER_S:
                        continue  # just taken, on its way to a task
                    if status == TripStatus.QUEUED.value:
                        # Its chair never moved: it is handed back, and the floor's owner starts it.
                        log.warning("trip %s: queued, taken by this process but not driven; handed back", trip_id)
                        await self.store.call(self.store.hand_back, [trip_id])
                        self.metrics.stranded_trips.inc()
                        continue
                    ending = Ending(TripStatus.INTERRUPTED, "stranded: no task was driving the running trip "
                                    "(found by the supervisor)", ChairStatus.STOPPED,
                                    "a trip was left without a driver; check the rider, then release the chair")
                    log.warning("trip %s %s: %s", trip_id, ending.status.value, ending.reason)
                    await self.store.call(self.store.finish, trip_id, chair_id, ending, [], None, None)
                    self.metrics.stranded_trips.inc()
                    self.metrics.trip_finished(ending.status.value)
            except asyncio.CancelledError:
                raise
            except Exception:
                log.exception("the supervisor's look at the trips failed; it tries again")

    def _flush_once(self) -> None:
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
            # Handed over, not awaited: the writer sheds what it cannot keep up with, never the loop.
            self.store.writer.submit_telemetry(samples, progress)


async def _wait_for_remote(done: Callable[[], Awaitable[bool]]) -> bool:
    """Poll ``done`` until it says the other process has acted, for at most REMOTE_WAIT_S; its last answer."""
    deadline = time.monotonic() + REMOTE_WAIT_S
    while not await done():
        if time.monotonic() >= deadline:
            return False
        await asyncio.sleep(REMOTE_POLL_S)
    return True


def _log_failure(task: asyncio.Task[Any]) -> None:
    if not task.cancelled() and task.exception() is not None:
        log.error("%s failed", task.get_name(), exc_info=task.exception())
