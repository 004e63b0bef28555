"""One floor's chairs driven together: a ``planner.Fleet`` and the control task that ticks it.

Every chair on a floor — parked or on a trip — is in the floor's fleet, so each trip's safety filter
checks every other chair. One task per floor ticks all of that
floor's trips at CONTROL_HZ: read every driven chair's pose, ask the fleet for every command, send them.
It runs on the control plane's event loop (``service.control.local``) and exits when its last trip ends.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, cast

from floorplans import FloorPlan
from floorplans.planning import plan_gains, plan_scene
from planner import ChairGeometry, Fleet, FleetCommand, Phase, Status
from service.chairs.models import ChairStatus
from service.control.drivers.base import ChairDriver, LinkLost, Pose3, link_limits
from service.control.store import Ending, FloorChair, Progress, SampleRow
from service.trips.models import TripStatus

if TYPE_CHECKING:
    import numpy as np

    from planner import FleetSettings, Router
    from service.control.metrics import ControlPlaneMetrics
    from service.planning import RouterCache
    from service.settings import Settings

log = logging.getLogger(__name__)

# The command delay the safety check allows for: the largest read→send delay of the floor's ticks in the last
# DELAY_WINDOW_S, times DELAY_HEADROOM, plus DELAY_FLOOR_S of wall time for what a tick cannot see (the driver's
# own write, the scheduler waking the chair's side). Never more than one period of chair time: a chair holds
# each command for one period and then stands, so however late a tick is, the chair has moved on for at most
# that long since its pose was read.
DELAY_WINDOW_S = 2.0
DELAY_HEADROOM = 1.5
DELAY_FLOOR_S = 0.002
# The fleet's clock (``FloorLoop.fleet_now``) counts one gap between its readings as at most this many control
# periods. A simulated chair moves one period per command and then stands (its motors' watchdog), and a
# bridged chair's base does the same: when a starved process ticks far apart, the chairs cover a period's
# distance per tick whatever the clock did meanwhile, and the fleet's stall watch, traffic waits and time
# limits must judge progress in the time the chairs could move, not in the time nobody ticked.
FLEET_GAP_PERIODS = 2.0


PHASE_NAMES = {Phase.DRIVING: "driving", Phase.WAITING: "waiting", Phase.TURNING: "turning", Phase.DONE: "driving",
               Phase.PARKED: "driving"}


@dataclass
class ActiveTrip:
    """The control plane's in-memory state of one queued or running trip."""

    trip_id: int
    chair_id: int
    floorplan_id: int
    task: asyncio.Task[None] | None = None
    driver: ChairDriver | None = None
    ending: Ending | None = None  # set by whoever stops the trip from outside, before cancelling the task
    finishing: bool = False  # the final write is under way; no more batches for it
    handed_back: bool = False  # given back unstarted (shutdown, lost floor): nothing is written for it
    running: bool = False  # pre-flight passed; ticks are being run
    link_lag_s: float = 0.0  # the round trip its floor's safety check allows for (bridged chairs)
    command_delay_s: float = 0.0  # the floor's read→send delay its distance to other chairs allows for, chair s
    floor: FloorLoop | None = None
    outcome: asyncio.Future[Ending] | None = None  # set by the floor when the fleet ends the trip
    goal: tuple[float, float] | None = None
    heading: float | None = None
    routine: bool = False  # a routine's trip: it goes before ad-hoc ones where chairs meet
    pose: Pose3 | None = None
    samples: list[SampleRow] = field(default_factory=list)
    seq: int = 0
    distance_travelled: float = 0.0
    chair_started: float = 0.0  # floor chair clock when it started moving
    chair_seconds_per_metre: float = 0.0  # pre-flight time over route length: turns distance into ETA
    time_scale: float = 1.0
    ticks: int = 0
    late_ticks: int = 0
    max_lateness_s: float | None = None
    progress_dirty: bool = False
    waiting_for: str | None = None
    waiting_chair: int | None = None  # the chair the fleet says this one stands still for, if any
    waited_s: float = 0.0
    remaining: float | None = None  # along the route to the goal, m, as of the last tick

    def note_tick(self, lateness: float, late: bool) -> None:
        self.ticks += 1
        if late:
            self.late_ticks += 1
        if self.max_lateness_s is None or lateness > self.max_lateness_s:
            self.max_lateness_s = lateness

    def record(self, t: float, pose: Pose3, v_right: float, v_left: float, command: FleetCommand) -> None:
        # The column is NOT NULL and SQLite stores NaN as NULL: an undefined L (only inside an inflated
        # obstacle) is stored as +inf, which the API shows as null.
        L = command.L if math.isfinite(command.L) else math.inf
        L_dot = command.L_dot if math.isfinite(command.L_dot) else 0.0
        self.samples.append((self.seq, t, pose[0], pose[1], pose[2], v_right, v_left, L, L_dot, command.waypoint,
                             PHASE_NAMES[command.phase]))
        self.seq += 1

    def progress(self) -> Progress | None:
        if self.pose is None or not self.running or self.remaining is None:
            return None
        remaining = self.remaining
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
            waiting_for=self.waiting_for,
            waited_s=self.waited_s,
        )


@dataclass(frozen=True)
class FloorSnapshot:
    """The other chairs on a floor as a pre-flight needs them (chair-clock poses, metres, radians)."""

    parked: tuple[tuple[ChairGeometry, Pose3], ...]  # standing chairs, and spots other trips have claimed
    # Chairs on trips, oldest trip first: geometry, pose, goal, heading, routine or ad hoc.
    movers: tuple[tuple[ChairGeometry, Pose3, tuple[float, float], float | None, bool], ...]
    parked_labels: tuple[str, ...] = ()  # how a pre-flight's reason names each of `parked`


class FloorHost(Protocol):
    """What a floor's loop needs of the control plane that runs it (``LocalControlPlane``)."""

    settings: Settings
    control_dt: float  # chair seconds per tick
    period_s: float  # wall seconds per tick
    fleet_settings: FleetSettings
    routers: RouterCache
    metrics: ControlPlaneMetrics

    def owns(self, floorplan_id: int) -> bool: ...

    def lease_lapsed_reason(self) -> str: ...

    def chairs_on_trips(self) -> set[int]: ...

    def note_waiting_chair(self, active: ActiveTrip, chair_id: int | None) -> None: ...

    def within_limits(self, command: FleetCommand, geometry: ChairGeometry) -> tuple[float, float]: ...


class FloorLoop:
    def __init__(self, control_plane: FloorHost, floorplan_id: int, key: str, plan: FloorPlan) -> None:
        self.control_plane = control_plane
        self.floorplan_id = floorplan_id
        self.key = key
        self.plan = plan
        gains = plan_gains(plan)
        self.scene = plan_scene(plan, gains)
        self.gains = gains
        routers = control_plane.routers
        known: dict[float, Router] = {}

        def router(radius: float) -> Router:
            # Kept here too: the shared cache hashes the whole plan to find it.
            found = known.get(radius)
            if found is None:
                found = known[radius] = routers.router(plan, self.scene, radius)
            return found

        self.router = router
        self.fleet = Fleet(self.scene, gains, dt=control_plane.control_dt, settings=control_plane.fleet_settings,
                           routers=router,
                           routing=control_plane.settings.routing)
        self.trips: dict[int, ActiveTrip] = {}  # chair id → the trip it is driving on this floor
        self.geometries: dict[int, ChairGeometry] = {}
        # Chairs the database had claimed for a trip (``busy``) when a trip last started here: trips queued
        # before it — by another process, or not yet handed to this one — whose chairs are leaving too.
        self._claimed: set[int] = set()
        # Chairs whose trips passed their pre-flight and wait to leave at their departure (fired ahead): the
        # trip and that departure (epoch s). Until then they stand where they are.
        self.departing: dict[int, tuple[ActiveTrip, float]] = {}
        self.task: asyncio.Task[None] | None = None
        self._clock: Callable[[], float] = lambda: time.monotonic() * control_plane.settings.time_scale
        # Each tick's largest delay from a chair's pose read to its command sent, wall s: a command lands
        # that long after the pose it was computed from (at 20 chairs, most of it is the fleet's tick).
        self._delays: deque[float] = deque(maxlen=max(1, math.ceil(DELAY_WINDOW_S / control_plane.period_s)))
        self.command_delay_s = 0.0  # the bound the fleet's checks use now, chair s
        self._fleet_clock: tuple[float, float] | None = None  # the chair clock and the fleet's clock last read

    def _note_delay(self, delay_s: float) -> bool:
        """Take one tick's read→send delay (wall s); True when the bound grew (apply it at once)."""
        self._delays.append(delay_s)
        bound = self._delay_bound()
        if bound > self.command_delay_s:
            self.command_delay_s = bound
            return True
        return False

    def _relax_delay(self) -> None:
        """Let the bound come down to the window's (at the health check: a spike has passed)."""
        if self._delays:
            self.command_delay_s = self._delay_bound()

    def _delay_bound(self) -> float:
        wall = max(self._delays) * DELAY_HEADROOM + DELAY_FLOOR_S
        return min(wall * self.control_plane.settings.time_scale, self.control_plane.control_dt)

    def now(self) -> float:
        """The floor's chair clock, s (all chairs on a floor share the service's time scale)."""
        return self._clock()

    def fleet_now(self, chair_now: float | None = None) -> float:
        """The fleet's clock, chair s: it advances with the chair clock (``chair_now``, read now if not given)
        but counts one gap between readings as at most FLEET_GAP_PERIODS control periods. Telemetry, ETAs and
        started_at keep the chair clock; the fleet's safety checks read poses and the period's capsules, not
        the clock, so only when waits and stalls are judged depends on this."""
        if chair_now is None:
            chair_now = self.now()
        if self._fleet_clock is None:
            fleet_now = chair_now
        else:
            last_chair, last_fleet = self._fleet_clock
            gap = min(max(0.0, chair_now - last_chair), FLEET_GAP_PERIODS * self.control_plane.control_dt)
            fleet_now = last_fleet + gap
        self._fleet_clock = (chair_now, fleet_now)
        return fleet_now

    # ----- who is on the floor ---------------------------------------------------------------------

    def place(self, chair_id: int, geometry: ChairGeometry, pose: Pose3) -> None:
        """A chair standing on the floor (not driving): its pose as the database knows it."""
        if chair_id in self.trips:
            return
        self.geometries[chair_id] = geometry
        self.fleet.place(chair_id, geometry, pose)

    def sync(self, chairs: Iterable[FloorChair]) -> None:
        claimed = set()
        for chair in chairs:
            self.place(chair.chair_id, chair.size.geometry(), chair.pose)
            if chair.status == ChairStatus.BUSY.value:
                claimed.add(chair.chair_id)
        self._claimed = claimed

    def live_poses(self) -> dict[int, Pose3]:
        """Where the floor sees each of its chairs now."""
        return {c: self.fleet.pose(c) for c in self.chair_ids()}

    def chair_ids(self) -> list[int]:
        """The chairs placed on this floor (the fleet hands back the ids it was given: always ints here)."""
        return [cast(int, chair_id) for chair_id in self.fleet.chair_ids()]

    def snapshot(self, chair_id: int, departs_at: float | None = None) -> FloorSnapshot:
        """The other chairs as `chair_id`'s pre-flight sees them, for a chair leaving at `departs_at` (epoch s;
        None: now). A chair waiting to leave at its own departure is a mover if it leaves first (or at the
        same time), else parked where it stands: it is still there when this one passes."""
        parked: list[tuple[ChairGeometry, Pose3]] = []
        labels: list[str] = []
        movers = []
        leaving = self.control_plane.chairs_on_trips() | self._claimed
        leaves = time.time() if departs_at is None else departs_at
        for other in self.chair_ids():
            if other == chair_id or other not in self.geometries:
                continue
            geometry = self.geometries[other]
            active = self.trips.get(other)
            if active is None and other in self.departing:
                waiting, at = self.departing[other]
                if at > leaves:
                    parked.append((geometry, self.fleet.pose(other)))
                    labels.append(f"chair {other}")
                    continue
                active = waiting
            if active is None or active.goal is None:
                # A chair whose trip has not started moving yet is leaving too: the fleet waits for it.
                if other not in leaving:
                    parked.append((geometry, self.fleet.pose(other)))
                    labels.append(f"chair {other}")
                continue
            pose = self.fleet.pose(other)
            movers.append((active.trip_id, (geometry, pose, active.goal, active.heading, active.routine)))
            # Its claimed place will be taken by the time this chair gets there — unless it is where this
            # chair stands now (they swap places): then it is free until this chair has left.
            mine = self.fleet.pose(chair_id) if chair_id in self.geometries else None
            reach = geometry.protective_radius + self.geometries.get(chair_id, geometry).protective_radius
            if mine is None or math.hypot(active.goal[0] - mine[0], active.goal[1] - mine[1]) > reach:
                parked.append((geometry, (active.goal[0], active.goal[1], active.heading or 0.0)))
                labels.append(f"chair {other} (where it is going)")
        return FloorSnapshot(tuple(parked), tuple(mover for _, mover in sorted(movers, key=lambda m: m[0])),
                             tuple(labels))

    # ----- trips -----------------------------------------------------------------------------------

    def begin(self, active: ActiveTrip, geometry: ChairGeometry, goal: tuple[float, float], heading: float | None,
              waypoints: np.ndarray | None, priority: float, max_time: float) -> str | None:
        """Start driving ``active`` on this floor; returns why it cannot start, or None."""
        self.geometries[active.chair_id] = geometry
        self.fleet.place(active.chair_id, geometry, active.pose or (0.0, 0.0, 0.0))
        # The service gave the trip a place no parked chair stands on; a chair still there is leaving.
        why = self.fleet.start_trip(active.chair_id, goal, heading=heading, priority=priority, now=self.fleet_now(),
                                    waypoints=waypoints, max_time=max_time, check_goal=False)
        if why is not None:
            return why
        self.trips[active.chair_id] = active
        self.check_link(active)
        active.remaining = self.fleet.distance_remaining(active.chair_id)
        if self.task is None or self.task.done():
            self.task = asyncio.get_running_loop().create_task(self._run(), name=f"floor-{self.floorplan_id}")
        return None

    def check_link(self, active: ActiveTrip) -> str | None:
        """Fit the chair's safety check to how late its commands land: its link's measured round trip
        (bridged chairs; their speed is fitted to it too) and the floor's read→send delay (every chair).
        Returns why the link is too slow to drive on, or None."""
        if active.driver is None:
            return None
        link = active.driver.latency_bound_s()
        if link != active.link_lag_s:
            geometry = self.geometries[active.chair_id]
            cap, too_slow = link_limits(link, self.control_plane.control_dt, geometry.max_linear_speed,
                                        geometry.wheel_radius, self.control_plane.settings.link_timeout_s)
            if too_slow is not None:
                return too_slow
            active.link_lag_s = link
            self.fleet.set_link(active.chair_id, link, cap)
            if cap is not None:
                log.info("chair %s: round trip %.0f ms, slowed to %.2f m/s", active.chair_id, link * 1000,
                         cap * geometry.wheel_radius)
        self._pass_delay(active)
        return None

    def _pass_delay(self, active: ActiveTrip) -> None:
        """Give the fleet the floor's read→send delay for the chair (when the service allows for it)."""
        if self.control_plane.settings.command_delay_check and active.command_delay_s != self.command_delay_s:
            active.command_delay_s = self.command_delay_s
            self.fleet.set_command_delay(active.chair_id, self.command_delay_s)

    def end(self, chair_id: int, reason: str) -> None:
        """Stop driving the chair's trip (cancelled, stopped, failed elsewhere); it stays on the floor, parked."""
        self.fleet.stop_trip(chair_id, reason)
        self.fleet.clear_trip(chair_id)
        self.trips.pop(chair_id, None)

    # ----- the control task ------------------------------------------------------------------------

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        control_plane = self.control_plane
        period = control_plane.period_s
        control_dt = control_plane.control_dt
        metrics = control_plane.metrics
        next_tick = loop.time()
        next_health = next_tick + control_plane.settings.health_check_s
        try:
            while self.trips:
                now = loop.time()
                lateness = max(0.0, now - next_tick)
                late = metrics.observe_tick(lateness, period)
                if late:
                    next_tick = now  # skip the missed ticks rather than replaying them in a burst
                if not control_plane.owns(self.floorplan_id):
                    # The lease lapsed (this process stalled, or the database is unreachable): another
                    # process may own the floor now. Not one more command: every chair stops here.
                    for _, active in list(self.trips.items()):
                        await self._conclude(active, lease_lost_ending(control_plane.lease_lapsed_reason()))
                    break
                trips = list(self.trips.items())
                poses: dict[Hashable, Pose3] = {}
                lost: list[tuple[ActiveTrip, LinkLost]] = []
                read_at: dict[int, float] = {}
                for chair_id, active in trips:
                    active.note_tick(lateness, late)
                    if active.driver is not None:
                        try:
                            poses[chair_id] = await active.driver.pose()
                            read_at[chair_id] = loop.time()
                        except LinkLost as error:
                            lost.append((active, error))
                for active, link_lost in lost:
                    # The link watchdog: no fresh pose, no driving. Zero velocity goes out while the link is
                    # up; the chair stays stopped until a caregiver has checked the rider.
                    control_plane.metrics.link_losses.inc()
                    log.warning("trip %s: %s", active.trip_id, link_lost)
                    await self._conclude(active, link_lost_ending(str(link_lost)))
                trips = [(chair_id, active) for chair_id, active in trips if chair_id in poses]
                chair_now = self.now()
                commands = self.fleet.tick(self.fleet_now(chair_now), poses)
                delay = 0.0
                for chair_id, active in trips:
                    if self.trips.get(chair_id) is not active or active.driver is None:
                        continue  # halted while this tick read poses
                    await self._apply(active, commands[chair_id], poses[chair_id], chair_now, control_dt)
                    delay = max(delay, loop.time() - read_at[chair_id])
                if trips and self._note_delay(delay) and control_plane.settings.command_delay_check:
                    # Later than the checks allowed for: from the next tick on they allow for this.
                    for _, active in list(self.trips.items()):
                        self._pass_delay(active)
                if now >= next_health:
                    next_health = now + control_plane.settings.health_check_s
                    self._relax_delay()
                    for chair_id, active in list(self.trips.items()):
                        if active.driver is None:
                            continue
                        too_slow = self.check_link(active)
                        if too_slow is not None:
                            why = f"lost contact with chair {chair_id}: {too_slow}"
                            await self._conclude(active, link_lost_ending(why))
                            continue
                        health = await active.driver.health()
                        if not health.ok and self.trips.get(chair_id) is active:
                            why = f"chair driver not healthy: {health.detail}"
                            await self._conclude(active, Ending(TripStatus.FAILED, why, ChairStatus.OFFLINE, why))
                metrics.observe_tick_work(loop.time() - now, len(trips))
                next_tick = next_tick_at(next_tick, now, period, any(
                    active.driver is not None and active.driver.keeps_last_command for active in self.trips.values()))
                await asyncio.sleep(max(0.0, next_tick - loop.time()))
        except Exception as error:
            log.exception("floor %s: control task failed", self.floorplan_id)
            # Unknown state: stop every chair of the floor and keep it stopped until a person looks.
            for _, active in list(self.trips.items()):
                await self._conclude(active, Ending(TripStatus.FAILED, f"internal error: {error}", ChairStatus.STOPPED,
                                                    "internal error on a trip"))

    async def _apply(self, active: ActiveTrip, command: FleetCommand, pose: Pose3, chair_now: float,
                     control_dt: float) -> None:
        assert active.driver is not None
        previous = active.pose or pose
        active.distance_travelled += math.hypot(pose[0] - previous[0], pose[1] - previous[1])
        active.pose = pose
        active.progress_dirty = True
        active.waiting_for = command.waiting_for
        waited_for = command.waiting_chair if isinstance(command.waiting_chair, int) else None
        if waited_for != active.waiting_chair:
            self.control_plane.note_waiting_chair(active, waited_for)
        active.waited_s = self.fleet.waited_s(active.chair_id)
        active.remaining = 0.0 if command.status is Status.ARRIVED else self.fleet.distance_remaining(active.chair_id)
        t = chair_now - active.chair_started
        if command.status is not None:
            stopped = active.pose = await active.driver.stop()
            active.record(t, stopped, 0.0, 0.0, command)
            await self._conclude(active, _ending(command))
            return
        v_right, v_left = self.control_plane.within_limits(command, self.geometries[active.chair_id])
        await active.driver.command_wheel_speeds(v_right, v_left, hold_s=control_dt)
        active.record(t, pose, v_right, v_left, command)

    async def _conclude(self, active: ActiveTrip, ending: Ending) -> None:
        """The trip ended on this floor: stop the chair, hand the ending to the trip's task."""
        if self.trips.get(active.chair_id) is not active:
            return
        self.fleet.stop_trip(active.chair_id, ending.reason or ending.status.value)
        self.fleet.clear_trip(active.chair_id)
        self.trips.pop(active.chair_id, None)
        if active.driver is not None:
            final = await active.driver.stop()
            active.pose = final
            self.fleet.place(active.chair_id, self.geometries[active.chair_id], final)
        if active.outcome is not None and not active.outcome.done():
            active.outcome.set_result(ending)


def next_tick_at(scheduled: float, started: float, period: float, keeps_last_command: bool) -> float:
    """When the tick after one `scheduled` at that time (loop s) and `started` at that time should start.

    On the grid, `period` after the scheduled time, so that a tick a little late is made up for — unless a
    chair on the floor keeps its last command until the next one lands (a bridged base): then never sooner
    than a period after this tick started. Its speed changes only when a command lands, by one period's step
    of its profile; a command a period late then one on time would put two steps less than a period apart,
    a harder acceleration than the profile's."""
    following = scheduled + period
    return max(following, started + period) if keeps_last_command else following


def lease_lost_ending(why: str = "this process no longer holds the floor's lease") -> Ending:
    """The trips of a floor this process gave up: interrupted, the chairs stopped, ``why`` said on both."""
    return Ending(TripStatus.INTERRUPTED, f"stopped: {why}", ChairStatus.STOPPED,
                  f"{why}; check the rider, then release the chair")


def link_lost_ending(why: str) -> Ending:
    """A bridged chair lost: the trip fails with the reason, the chair stays stopped until a caregiver has
    checked the rider."""
    return Ending(TripStatus.FAILED, why, ChairStatus.STOPPED, why)


def _ending(command: FleetCommand) -> Ending:
    """The trip's ending from the fleet's final command (the planner's status and reason)."""
    reason = command.reason or ""
    if command.status is Status.ARRIVED:
        return Ending(TripStatus.SUCCEEDED, None, ChairStatus.IDLE)
    if command.status is Status.REJECTED:
        return Ending(TripStatus.FAILED, f"no route: {reason}", ChairStatus.IDLE)
    if command.phase is Phase.DONE and command.status is Status.TIMEOUT:
        return Ending(TripStatus.FAILED, reason, ChairStatus.IDLE)
    return Ending(TripStatus.FAILED, f"blocked: {reason}", ChairStatus.IDLE)
