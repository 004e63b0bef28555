"""Several chairs on one floor: the coordinator that drives them all at once, and `simulate_fleet`.

One `Fleet` per floor holds every chair standing on it — parked or on a trip — and is ticked once per
control period: `tick(now, poses)` returns one command per chair. The service's control loop, the
pre-flight, the CLI, the tests and the benchmark all drive chairs through it; there is no second copy.

For each chair on a trip, every tick, in priority order:

1. **Other chairs are obstacles, always.** In L, each other chair j is a disk obstacle of radius r_j at
   its current position, inflated by r_i: the moving-obstacle function MO_ij = ½(‖x_i − x_j‖² − (r_i +
   r_j)²) of the authors' multi-robot LbCS papers (Prasad, Sharma & Vanualailai, Robotica 2016), with its
   own weight `beta_chair`, entering L = αH + H(Σβ_k/W_k + Σβ_c/MO_ij) like the furniture. So a chair
   swerves round another in the open instead of stopping.
2. **The safety filter does not rely on the potential.** Every chair's last command is a *committed
   capsule*: the segment from where it was commanded to where that command ends, widened by the arc's
   bulge. A new command is accepted only if its own swept region keeps r_i + r_j + `pair_margin` from
   every other chair's capsule; else it is halved (same arc, shorter), and at worst the chair holds
   still — which is always safe, because its position was checked against every capsule committed
   since. Pairwise, whoever decides later checks against the other's motion until the other decides
   again, so no instant of any two motions brings two disks within the margin.
3. **Coordination, so there are no deadlocks.** Narrow stretches of a route (`planner.traffic`) are
   claimed before they are entered, first come first served; a chair whose claim is refused waits in a
   refuge off the way of the chair it waits for (never inside the passage). In the open, a chair held up
   by another for `impeded_after_s` either makes way (the lower priority one: it moves to a refuge off
   the other's route and waits there until it has passed) or re-routes round it (a chair standing
   still); one that cannot re-route asks the other to make way. Priority: the smaller `priority` key,
   then the earlier start. A chair waiting on another says so (`waiting_for`); it never ends `stalled`
   because of a chair, only `timeout` after `traffic_wait_s` of waiting in all.
4. **Final heading.** A trip with a heading turns in place at its goal (wheels ±w about the axle, the
   same clearance checks) until within `heading_tolerance`, and only then has arrived.

Units: metres, seconds (of the chairs' clock), radians; wheel speeds rad/s.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from planner import kernels
from planner.following import polyline, route_keep_clear, route_zones
from planner.model import ChairGeometry, Gains, InvalidParameter, Scene
from planner.routing import MARGINS, NoRoute, Router
from planner.simulation import (
    DEFAULT_DT,
    Status,
    _Inflated,
    check_trip,
    default_max_time,
    default_tolerance,
    normalize_angle,
    parameter_vector,
    stall_parameters,
)
from planner.traffic import (
    Claim,
    Claims,
    PassageMap,
    Stretch,
    meeting,
    point_at,
    polyline_lengths,
    project,
    refuge,
)

Pose = tuple[float, float, float]

#: A goal with a heading is approached from this many protective radii behind it, along the heading.
APPROACH_RADII = 1.2


@dataclass(frozen=True)
class FleetSettings:
    """How chairs share a floor. Lengths in metres, times in chair-clock seconds."""

    pair_margin: float = 0.05  # kept between two chairs' protective disks at every instant, m
    claim_margin: float = 0.2  # routes closer than r_i + r_j + this share a passage, m
    beta_chair: float = 0.05  # β of the moving-obstacle term MO_ij in L, m² like β_k
    traffic_wait_s: float = 300.0  # a trip fails for traffic after waiting this long in all
    claim_ahead: float = 3.0  # ask for a narrow stretch this far before it starts, m
    impeded_after_s: float = 1.5  # held up by a chair this long: make way, re-route or ask
    retry_s: float = 2.0  # between attempts to re-route round a chair that is in the way
    interaction_range: float = 1.0  # a chair within r_i + r_j + this ahead counts as in the way, m
    heading_tolerance: float = math.radians(5.0)  # a final turn ends within this of the heading, rad
    recheck_s: float = 0.25  # a refused claim is asked again this often
    # Chairs with comfort limits drive speed-shaped (issue 13); False: every chair at the paper's speeds.
    speed_shaping: bool = True

    def __post_init__(self) -> None:
        for name in ("pair_margin", "claim_margin", "beta_chair", "traffic_wait_s", "claim_ahead",
                     "impeded_after_s", "retry_s", "interaction_range", "heading_tolerance", "recheck_s"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise InvalidParameter(name, f"must be a finite number > 0, got {value}")


class Phase(StrEnum):
    PARKED = "parked"  # on the floor, no trip
    DRIVING = "driving"
    WAITING = "waiting"  # holding (or on the way to a place to hold) because of another chair
    TURNING = "turning"  # at the goal, turning in place to the final heading
    DONE = "done"  # the trip ended; the chair is parked where it stopped


@dataclass(frozen=True)
class FleetCommand:
    """One chair's command for one control period."""

    chair: Hashable
    v_right: float  # rad/s, hold for the period
    v_left: float  # rad/s
    phase: Phase
    L: float  # Lyapunov function at the pose read (nan when not driving by LbCS)
    L_dot: float  # dL/dt of this command there (≤ 0 while driving), 1/s
    scale: float  # 1, or less when the safety filter shortened the command
    clearance: float  # gap to the nearest obstacle disk or wall, m
    pair_gap: float  # gap between this chair's protective disk and the nearest other chair's, m
    waypoint: int  # index of the route target being driven to (L's target)
    waiting_for: str | None  # why the chair waits, in plain words, or None
    waiting_chair: Hashable | None  # the chair it waits for, or None
    predicted_pose: Pose  # where the command takes the chair after the period
    status: Status | None = None  # set on the tick the trip ends
    reason: str | None = None


@dataclass(frozen=True)
class Wait:
    """A spell of waiting for another chair: chair-clock seconds from the trip's start."""

    start_s: float
    end_s: float
    reason: str


def _kernel_walls(scene: Scene, radius: float) -> _Inflated:
    chair = ChairGeometry(wheelbase=1.0, wheel_radius=1.0, eta=1.0, max_wheel_speed=1.0)
    inflated = _Inflated.of(scene, chair)
    # _Inflated inflates by the chair's r_w; redo it for `radius`.
    R = scene.radius + radius
    walls = inflated.walls.copy()
    walls[:, kernels.W_R] = scene.walls[:, 4] / 2 + radius
    walls[:, kernels.W_R2] = walls[:, kernels.W_R] ** 2
    return _Inflated(scene.x, scene.y, R, R * R, scene.beta, walls)


@dataclass
class _Trip:
    goal: tuple[float, float]
    heading: float | None
    priority: tuple[float, float, int]
    started_at: float
    max_move_s: float
    tolerance: float
    route: np.ndarray  # polyline from the start through the waypoints to the goal
    lengths: np.ndarray
    stretches: list[Stretch]
    targets: np.ndarray  # what is being driven to now: waypoints, the last one the leg's end
    leg: str = "goal"  # "goal", or "hold" (drive to targets[-1] and wait there)
    wp: int = 0
    phase: Phase = Phase.DRIVING
    progress: float = 0.0
    claim: Claim | None = None
    held: list[Claim] = field(default_factory=list)
    waiting_for: str | None = None
    waiting_chair: Hashable | None = None
    waiting_since: float | None = None
    waited_s: float = 0.0
    waits: list[Wait] = field(default_factory=list)
    resume: str | None = None  # what ends the wait: "claim", "passed", "retry", "turn", "follow"
    impeded_by: Hashable | None = None
    impeded_since: float | None = None
    make_way_for: Hashable | None = None
    # Making way: for whom, and since when (kept across re-asks, so a make-way that gets nowhere shows).
    making_way_for: Hashable | None = None
    making_way_since: float = 0.0
    making_way_xy: tuple[float, float] = (0.0, 0.0)
    # Chairs this trip gave up its right of way to, after they could not make way for it.
    defers_to: set[Hashable] = field(default_factory=set)
    # Single file through a narrow stretch: where the chair followed stood when following began, and the
    # chairs not to be followed any more (they stood still ahead, held by something this wait cannot end).
    followed_xy: tuple[float, float] = (0.0, 0.0)
    unfollowed: set[Hashable] = field(default_factory=set)
    next_retry: float = 0.0
    next_recheck: float = 0.0
    check_t: float = 0.0
    check_xy: tuple[float, float] = (0.0, 0.0)
    reroutes: int = 0
    moved_s: float = 0.0
    path_length: float = 0.0
    min_clearance: float = math.inf
    min_pair_gap: float = math.inf
    max_wheel_speed: float = 0.0
    status: Status | None = None
    reason: str | None = None
    finished_at: float | None = None
    reroute_note: str = ""
    planned: bool = True  # False: route at the first tick
    wanted: np.ndarray | None = None  # the route it waits to drive while chairs on trips stand on it
    first_route: np.ndarray | None = None  # the route as first planned, start first (the pre-flight's)
    # Final heading: the last target is moved to where a turn about the axle ends on the goal.
    aimed: int = 0  # times the last target was re-aimed
    turn_direction: int = 0  # 0 the shorter way; ±1 after the shorter way was blocked
    time_limit_given: bool = False
    start_xy: tuple[float, float] = (0.0, 0.0)  # where the trip began
    # Speed shaping's moving target: the leg as a polyline from where the chair was when `targets` was
    # set (rebuilt whenever `targets` is replaced), its cumulative lengths, speed zones and progress.
    follow_of: np.ndarray | None = None
    follow_path: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))
    follow_cum: np.ndarray = field(default_factory=lambda: np.zeros(1))
    follow_cuts: np.ndarray = field(default_factory=lambda: np.zeros(1))  # its rounded corners (kernels.corner_cuts)
    follow_zones: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    follow_s: float = 0.0
    follow_xy: tuple[float, float] = (0.0, 0.0)  # where the chair was when follow_s was last updated
    follow_target: float = 0.0
    follow_base: int = 0  # index in `targets` of the polyline's first target
    align_checked: bool = False  # whether this leg's first move was checked for a turn in place
    align: tuple[float, int] | None = None  # that turn: the heading (rad) and the way round (±1)

    def count_as_traffic(self, dt: float) -> None:
        """A tick another chair held up: its time counts against the traffic wait limit, not the driving
        budget."""
        self.moved_s -= dt
        self.waited_s += dt


# Speed shaping's zones for a leg without a route: the stop at its end (s is minus the distance left).
_STOP_ZONE = np.array([[0.0, math.inf, 0.0]])

# Columns of the fleet's per-chair arrays.
_X, _Y, _RADIUS, _CAP = 0, 1, 2, 3
_ROW = 8
#: Other chairs farther than this (gap between disks, m) are left out of a chair's L and of its safety
#: check for the tick — unless they could come that close within it (then they are in).
INFLUENCE_M = 1.5
#: Chairs that have moved less than this many r_w are where they were.
_SAME_PLACE_RADII = 0.1
#: Two chairs this close (m) in their distances to a narrow stretch they share are level with each other.
_LEVEL_M = 0.1


class _Member:
    """A chair on the floor: its geometry, kernel parameters, pose and committed motion."""

    def __init__(self, chair_id: Hashable, geometry: ChairGeometry, gains: Gains, pose: Pose,
                 inflated: _Inflated) -> None:
        self.id = chair_id
        self.geometry = geometry
        self.radius = geometry.protective_radius
        self.params = parameter_vector(geometry, gains)
        self.inflated = inflated
        # Its row of the fleet's arrays (x, y, r_w, capsule x0, y0, x1, y1, reach): set by Fleet._reindex.
        self.row = np.zeros(_ROW)
        self.index = -1
        self.pose = pose
        # The committed capsule: from (x0, y0) to (x1, y1), the chair's disk straying `reach` from it.
        self.capsule = (pose[0], pose[1], pose[0], pose[1], 0.0)
        self.trip: _Trip | None = None
        self.previous_speed = 0.0
        self.shaping = geometry.comfort is not None
        self.motion = np.zeros(kernels.N_MOTION)  # speed shaping's state: speed, acceleration, yaw rate
        # How long after its pose was read a command may take effect (a bridged chair's link), s: the
        # safety check of each tick covers the period plus this.
        self.lag_s = 0.0

    @property
    def pose(self) -> Pose:
        return self._pose

    @pose.setter
    def pose(self, value: Pose) -> None:
        self._pose = value
        self.row[_X], self.row[_Y] = value[0], value[1]

    @property
    def capsule(self) -> tuple[float, float, float, float, float]:
        return self._capsule

    @capsule.setter
    def capsule(self, value: tuple[float, float, float, float, float]) -> None:
        self._capsule = value
        self.row[_CAP:_CAP + 5] = value

    @property
    def phase(self) -> Phase:
        return Phase.PARKED if self.trip is None else self.trip.phase

    @property
    def moving(self) -> bool:
        """On a trip and not standing still at a place it waits in."""
        trip = self.trip
        if trip is None or trip.phase is Phase.DONE:
            return False
        if trip.phase is Phase.WAITING and trip.leg == "hold":
            a, b = trip.targets[-1]
            return math.hypot(self.pose[0] - a, self.pose[1] - b) > max(trip.tolerance, 0.5 * self.radius)
        return True


class Fleet:
    """The chairs of one floor and their trips; call `tick` once per control period `dt` (chair s).

    `routers(radius)` gives the Router for a chair size (the service shares its cache); by default the
    fleet builds and keeps its own. Not thread-safe: one floor, one coordinator, one thread.
    """

    def __init__(self, scene: Scene, gains: Gains, *, dt: float = DEFAULT_DT,
                 settings: FleetSettings | None = None,
                 routers: Callable[[float], Router] | None = None, routing: bool = True) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidParameter("dt", f"must be a finite number > 0, got {dt}")
        self.scene = scene
        self.gains = gains
        self.dt = float(dt)
        self.settings = settings or FleetSettings()
        self.routing = routing
        self.claims = Claims(self.settings.claim_margin)
        self.stale_claims_dropped = 0  # claims found held by a chair no longer on a trip (should stay 0)
        self._members: dict[Hashable, _Member] = {}
        self._own_routers: dict[float, Router] = {}
        self._routers = routers
        self._inflated: dict[float, _Inflated] = {}
        self._starts = 0
        self.now = 0.0
        self._rows = np.zeros((0, _ROW))  # one row per chair (views of it live in each member)
        self._order: list[_Member] = []
        self._fastest = 0.0  # the largest top speed of any chair on the floor, m/s

    def _reindex(self) -> None:
        """Rebuild the per-chair arrays after a chair joined or left (each member writes through its row)."""
        self._order = list(self._members.values())
        rows = np.zeros((len(self._order), _ROW))
        for index, member in enumerate(self._order):
            rows[index] = member.row
            rows[index, _RADIUS] = member.radius
            member.row = rows[index]
            member.index = index
        self._rows = rows
        self._fastest = max((m.geometry.max_linear_speed for m in self._order), default=0.0)

    # ----- the floor ------------------------------------------------------------------------------

    def router(self, radius: float) -> Router:
        key = round(float(radius), 9)
        if self._routers is not None:
            return self._routers(key)
        if key not in self._own_routers:
            self._own_routers[key] = Router(self.scene, key)
        return self._own_routers[key]

    def passages(self, radius: float) -> PassageMap:
        """The passage map of the router for `radius`, made once per its grid (and shared by every fleet on it)."""
        margin = self.settings.pair_margin
        return self.router(radius).derived(("passages", margin), lambda r: PassageMap(r, margin))

    def _inflated_for(self, radius: float) -> _Inflated:
        key = round(float(radius), 9)
        if key not in self._inflated:
            self._inflated[key] = _kernel_walls(self.scene, key)
        return self._inflated[key]

    def place(self, chair_id: Hashable, geometry: ChairGeometry, pose: Sequence[float]) -> None:
        """A chair standing on the floor (parked), or a parked chair's new pose. Refused inside an obstacle."""
        if not self.settings.speed_shaping and geometry.comfort is not None:
            geometry = dataclasses.replace(geometry, comfort=None)
        pose3 = (float(pose[0]), float(pose[1]), float(pose[2]))
        member = self._members.get(chair_id)
        if member is not None and member.geometry == geometry:
            member.pose = pose3
            if member.trip is None or member.trip.phase is Phase.DONE:
                member.capsule = (pose3[0], pose3[1], pose3[0], pose3[1], 0.0)
            return
        if member is not None and member.trip is not None and member.trip.phase is not Phase.DONE:
            raise InvalidParameter("chair", f"chair {chair_id} is on a trip; its geometry cannot change now")
        self._members[chair_id] = _Member(chair_id, geometry, self.gains, pose3,
                                          self._inflated_for(geometry.protective_radius))
        self._reindex()

    def set_link(self, chair_id: Hashable, lag_s: float, max_wheel_speed: float | None = None) -> None:
        """A chair whose commands take effect up to `lag_s` s after its pose was read (a remote chair's
        round trip): every tick's safety check, and the motion the other chairs keep clear of, cover
        dt + lag_s instead of dt. `max_wheel_speed` (rad/s) slows it down below its own limit; None lifts
        that cap."""
        member = self._members[chair_id]
        if not (math.isfinite(lag_s) and lag_s >= 0.0):
            raise InvalidParameter("lag_s", f"must be a finite number ≥ 0, got {lag_s}")
        member.lag_s = float(lag_s)
        right, left = member.geometry.v_right_max, member.geometry.v_left_max
        if max_wheel_speed is not None:
            right, left = min(right, max_wheel_speed), min(left, max_wheel_speed)
        member.params[kernels.P_VRMAX], member.params[kernels.P_VLMAX] = right, left

    def remove(self, chair_id: Hashable) -> None:
        """The chair leaves the floor (deleted, moved to another plan)."""
        self.claims.release_chair(chair_id)
        if self._members.pop(chair_id, None) is not None:
            self._reindex()

    def chair_ids(self) -> list[Hashable]:
        return list(self._members)

    def pose(self, chair_id: Hashable) -> Pose:
        return self._members[chair_id].pose

    def phase(self, chair_id: Hashable) -> Phase:
        return self._members[chair_id].phase

    def waiting_for(self, chair_id: Hashable) -> str | None:
        trip = self._members[chair_id].trip
        return None if trip is None else trip.waiting_for

    def waited_s(self, chair_id: Hashable) -> float:
        """Chair-clock seconds the chair's trip has waited for other chairs so far."""
        trip = self._members[chair_id].trip
        if trip is None:
            return 0.0
        return trip.waited_s + (0.0 if trip.waiting_since is None else self.now - trip.waiting_since)

    def trip_summary(self, chair_id: Hashable) -> dict[str, object] | None:
        member = self._members.get(chair_id)
        if member is None or member.trip is None:
            return None
        trip = member.trip
        return {
            "phase": trip.phase.value,
            "status": None if trip.status is None else trip.status.value,
            "reason": trip.reason,
            "waiting_for": trip.waiting_for,
            "waited_s": trip.waited_s + (0.0 if trip.waiting_since is None else self.now - trip.waiting_since),
            "waits": list(trip.waits),
            "path_length": trip.path_length,
            "min_clearance": trip.min_clearance,
            "min_pair_gap": trip.min_pair_gap,
            "max_wheel_speed": trip.max_wheel_speed,
            "reroutes": trip.reroutes,
            "distance_remaining": self.distance_remaining(chair_id),
            "route": trip.route.copy() if trip.first_route is None else trip.first_route.copy(),
        }

    def others_as_disks(self, chair_id: Hashable | None = None, only_parked: bool = False) -> np.ndarray:
        """Every other chair as a disk (x, y, protective radius); `only_parked`: those not driving."""
        rows = [(m.pose[0], m.pose[1], m.radius) for m in self._members.values()
                if m.id != chair_id and (not only_parked or not m.moving)]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def occupied(self, x: float, y: float, radius: float, chair_id: Hashable | None = None) -> Hashable | None:
        """The chair standing within reach of a chair of `radius` at (x, y) (parked or not), or None."""
        for m in self._members.values():
            if m.id == chair_id:
                continue
            if math.hypot(m.pose[0] - x, m.pose[1] - y) <= m.radius + radius + self.settings.pair_margin:
                return m.id
        return None

    # ----- trips ----------------------------------------------------------------------------------

    def start_trip(self, chair_id: Hashable, goal: Sequence[float], *, heading: float | None = None,
                   priority: float = 0.0, now: float | None = None, waypoints: np.ndarray | None = None,
                   max_time: float | None = None, tolerance: float | None = None,
                   check_goal: bool = True) -> str | None:
        """Send a parked chair to `goal` (x, y), turning to `heading` (rad) there if given.

        `waypoints`: a route planned beforehand (the pre-flight's, goal last or not); else the fleet
        routes round the obstacles and the chairs standing still. Returns why the trip cannot start, or
        None. `priority`: smaller goes first where chairs meet (the service: routines 0, others 1).
        `check_goal` False skips refusing a goal where another chair stands (it is about to leave).
        """
        member = self._members.get(chair_id)
        if member is None:
            return f"chair {chair_id} is not on this floor"
        if member.trip is not None and member.trip.phase is not Phase.DONE:
            return f"chair {chair_id} is already on a trip"
        now = self.now if now is None else float(now)
        x, y, _ = member.pose
        problem = check_trip(self.scene, member.geometry, member.pose, goal)
        if problem:
            return problem
        gx, gy = float(goal[0]), float(goal[1])
        standing = self.occupied(gx, gy, member.radius, chair_id) if check_goal else None
        if standing is not None and math.hypot(gx - x, gy - y) > 1e-9:
            return f"chair {standing} stands at the goal ({gx:g}, {gy:g})"
        if heading is not None and not math.isfinite(heading):
            return f"heading: must be finite, got {heading}"
        if waypoints is not None:
            points = np.asarray(waypoints, dtype=float).reshape(-1, 2)
            if points.shape[0] == 0 or not np.allclose(points[-1], (gx, gy)):
                points = np.vstack([points, [[gx, gy]]])
        else:
            points = np.array([[gx, gy]])  # routed at the trip's first tick, round the chairs standing then
        route = np.vstack([[[x, y]], points])
        lengths = polyline_lengths(route)
        self._starts += 1
        trip = _Trip(goal=(gx, gy), heading=None if heading is None else float(heading),
                     priority=(float(priority), now, self._starts), started_at=now,
                     max_move_s=math.inf if max_time is None else float(max_time),
                     tolerance=default_tolerance(member.geometry) if tolerance is None else float(tolerance),
                     route=route, lengths=lengths, stretches=self._stretches(member, route),
                     targets=np.ascontiguousarray(points), check_t=now, check_xy=(x, y),
                     planned=waypoints is not None or not self.routing, time_limit_given=max_time is not None,
                     start_xy=(x, y))
        member.trip = trip
        member.previous_speed = 0.0
        return None

    def stop_trip(self, chair_id: Hashable, reason: str, status: Status = Status.STALLED) -> None:
        """End the chair's trip now (cancelled, emergency stop, lost link); it stays on the floor, parked."""
        member = self._members.get(chair_id)
        if member is None or member.trip is None or member.trip.phase is Phase.DONE:
            return
        self._end(member, status, reason)
        member.capsule = (member.pose[0], member.pose[1], member.pose[0], member.pose[1], 0.0)

    def clear_trip(self, chair_id: Hashable) -> None:
        """Forget a finished trip (the chair is parked)."""
        member = self._members.get(chair_id)
        if member is not None and (member.trip is None or member.trip.phase is Phase.DONE):
            member.trip = None

    def distance_remaining(self, chair_id: Hashable) -> float:
        """Along the route from the chair's progress to the goal, m."""
        member = self._members[chair_id]
        trip = member.trip
        if trip is None:
            return 0.0
        if trip.phase is Phase.DONE:
            return 0.0 if trip.status is Status.ARRIVED else float(trip.lengths[-1] - trip.progress)
        x, y, _ = member.pose
        ahead = trip.lengths > trip.progress
        if not ahead.any():
            return math.hypot(x - trip.goal[0], y - trip.goal[1])
        first = int(np.argmax(ahead))
        rest = float(trip.lengths[-1] - trip.lengths[first])
        return math.hypot(x - trip.route[first, 0], y - trip.route[first, 1]) + rest

    # ----- the tick -------------------------------------------------------------------------------

    def tick(self, now: float, poses: Mapping[Hashable, Sequence[float]] | None = None,
             include_idle: bool = True) -> dict[Hashable, FleetCommand]:
        """Take the chairs' poses (`poses`: those that may have moved), decide every command for the next
        `dt`. Chairs without a running trip get a zero command (and a parked chair's capsule is its disk);
        `include_idle` False leaves their commands out."""
        self.now = float(now)
        if poses:
            for chair_id, pose in poses.items():
                member = self._members.get(chair_id)
                if member is not None:
                    member.pose = (float(pose[0]), float(pose[1]), float(pose[2]))
        commands: dict[Hashable, FleetCommand] = {}
        driving = []
        for member in self._order:
            trip = member.trip
            if trip is not None and trip.phase is not Phase.DONE:
                driving.append(member)
            elif member.previous_speed != 0.0 or member.capsule[:2] != member.capsule[2:4] \
                    or member.capsule[:2] != member.pose[:2]:
                member.capsule = (member.pose[0], member.pose[1], member.pose[0], member.pose[1], 0.0)
                member.previous_speed = 0.0
                member.motion[:] = 0.0
        driving.sort(key=lambda m: m.trip.priority if m.trip is not None else (0.0, 0.0, 0))
        self._drop_stale_claims()
        self._break_cycles()
        for member in driving:
            commands[member.id] = self._tick_one(member)
        if include_idle:
            for member in self._order:
                if member.id not in commands:
                    commands[member.id] = self._idle_command(member)
        return commands

    def _idle_command(self, member: _Member) -> FleetCommand:
        """Zero for a chair without a running trip (its gaps are not worked out: nobody drives it)."""
        trip = member.trip
        return FleetCommand(member.id, 0.0, 0.0, member.phase, math.nan, 0.0, 0.0, math.nan, math.nan, 0, None,
                            None, member.pose, None if trip is None else trip.status,
                            None if trip is None else trip.reason)

    def _gaps(self, member: _Member) -> tuple[float, float]:
        ob = member.inflated
        x, y, _ = member.pose
        gap = float(kernels.clearance(x, y, ob.ox, ob.oy, ob.R, ob.walls))
        if len(self._order) < 2:
            return gap, math.inf
        rows = self._rows
        gaps = np.hypot(rows[:, _X] - x, rows[:, _Y] - y) - rows[:, _RADIUS] - member.radius
        gaps[member.index] = math.inf
        return gap, float(gaps.min())

    def _near(self, member: _Member) -> np.ndarray:
        """Indices of the other chairs that matter to `member` this tick: within INFLUENCE_M, or able to
        come within the pair margin before the next tick (both at top speed, with room to spare)."""
        rows = self._rows
        x, y, _ = member.pose
        reach = max(INFLUENCE_M, self.settings.pair_margin + 1.5 * (member.geometry.max_linear_speed
                                                                      + self._fastest) * (self.dt + member.lag_s)
                    + 0.2)
        # Distance to the nearer end of each capsule (a chair may be anywhere along it).
        to_start = np.hypot(rows[:, _CAP] - x, rows[:, _CAP + 1] - y)
        to_end = np.hypot(rows[:, _CAP + 2] - x, rows[:, _CAP + 3] - y)
        gaps = np.minimum(to_start, to_end) - rows[:, _CAP + 4] - rows[:, _RADIUS] - member.radius
        gaps[member.index] = math.inf
        return np.flatnonzero(gaps < reach)

    def _obstacles(self, member: _Member) -> tuple[np.ndarray, ...]:
        """Kernel arrays for one chair: the floor's obstacles and the nearby other chairs as disks
        (MO_ij), and those chairs' committed capsules."""
        ob = member.inflated
        near = self._near(member) if len(self._order) > 1 else np.empty(0, dtype=np.int64)
        member.near = near
        if near.size == 0:
            return (*ob.args(), kernels.NO_CAPS)
        rows = self._rows[near]
        R_chairs = rows[:, _RADIUS] + member.radius
        R = np.concatenate([ob.R, R_chairs])
        caps = np.empty((near.size, kernels.N_CAP_COLS))
        caps[:, :5] = rows[:, _CAP:_CAP + 5]
        caps[:, kernels.K_NEED] = R_chairs + self.settings.pair_margin
        return (np.concatenate([ob.ox, rows[:, _X]]), np.concatenate([ob.oy, rows[:, _Y]]), R, R * R,
                np.concatenate([ob.beta, np.full(near.size, self.settings.beta_chair)]), ob.walls, caps)

    def _member_of_cap(self, member: _Member, index: int) -> _Member | None:
        """The chair behind row `index` of the capsules `_obstacles` last gave this member."""
        near = getattr(member, "near", None)
        if index < 0 or near is None or index >= near.size:
            return None
        return self._order[int(near[index])]

    def _tick_one(self, member: _Member) -> FleetCommand:
        trip = member.trip
        assert trip is not None
        now = self.now
        x, y, theta = member.pose
        gap, pair = self._gaps(member)
        if not trip.planned:
            trip.planned = True
            try:
                points = self._route(member, (x, y), trip.goal)
            except NoRoute as error:
                # Only the chairs standing in the way block it: drive the way they block and wait at them.
                try:
                    points = self._route(member, (x, y), trip.goal, chairs=False)
                except NoRoute:
                    self._end(member, Status.REJECTED, error.reason)
                    return self._hold(member, gap, pair)
            self._set_route(member, points)
        if not trip.time_limit_given and math.isinf(trip.max_move_s):
            trip.max_move_s = default_max_time(member.geometry, (x, y), (x + float(trip.lengths[-1]), y))
        trip.progress = project(trip.route, trip.lengths, x, y, trip.progress, window=2.0)
        trip.min_clearance = min(trip.min_clearance, gap)
        trip.min_pair_gap = min(trip.min_pair_gap, pair)

        if trip.moved_s > trip.max_move_s:
            self._end(member, Status.TIMEOUT,
                      f"timeout after {trip.moved_s:.4g} s of driving at ({x:.4g}, {y:.4g}), "
                      f"{math.hypot(x - trip.goal[0], y - trip.goal[1]):.4g} from the goal")
            return self._hold(member, gap, pair)
        waited = trip.waited_s + (0.0 if trip.waiting_since is None else now - trip.waiting_since)
        if waited > self.settings.traffic_wait_s:
            self._end(member, Status.TIMEOUT,
                      f"waited {waited:.0f} s for other chairs, longer than the traffic wait limit of "
                      f"{self.settings.traffic_wait_s:.0f} s: {trip.waiting_for or 'traffic'}")
            return self._hold(member, gap, pair)

        # Every tick not spent waiting for another chair counts against the driving budget, held or not:
        # so no state can keep a chair out of both limits.
        if trip.phase is not Phase.WAITING:
            trip.moved_s += self.dt
        self._update_claims(member)
        if trip.make_way_for is not None and trip.phase is not Phase.TURNING and trip.resume != "turn":
            self._make_way(member, trip.make_way_for)
            trip.make_way_for = None
        if trip.phase is Phase.WAITING:
            self._check_wait_over(member)
        if trip.phase is Phase.TURNING or (trip.phase is Phase.WAITING and trip.resume == "turn"):
            return self._turn(member, gap, pair)
        if trip.phase is Phase.WAITING and trip.leg == "hold" and self._at_end_of_leg(member):
            self._watch_impediment(member, moved=False, limiter=None)
            return self._hold(member, gap, pair)

        # Drive by LbCS towards the active target.
        ox, oy, R, R2, beta, walls, caps = self._obstacles(member)
        a, b, last, remaining = self._target(member)
        if last and trip.leg == "goal" and trip.heading is not None and trip.aimed == 0 and math.hypot(
                x - trip.goal[0], y - trip.goal[1]) <= 2.0 * member.geometry.eta + member.radius:
            self._aim_turn(member)
            a, b, last, remaining = self._target(member)
        settled = not member.shaping or bool(kernels.can_stop(member.motion, self.dt, member.params))
        if last and trip.leg == "goal" and math.hypot(x - a, y - b) <= trip.tolerance and settled:
            if trip.heading is None:
                self._end(member, Status.ARRIVED, "")
                return self._hold(member, gap, pair)
            if self._aim_turn(member):
                a, b = trip.targets[trip.wp]
            else:
                trip.phase = Phase.TURNING
                return self._turn(member, gap, pair)
        if last and trip.leg == "hold" and math.hypot(x - a, y - b) <= trip.tolerance and settled:
            return self._hold(member, gap, pair)
        L, f, g, w, _ = kernels.evaluate(x, y, a, b, member.params[kernels.P_ALPHA], ox, oy, R, R2, beta, walls,
                                         x, y, 0.0)
        if not (w > 0.0 and math.isfinite(L)):
            # Inside an inflated disk: only a chair can do this (pose noise); hold, it is on its way.
            self._watch_impediment(member, moved=False, limiter=self._nearest_chair(member))
            return self._hold(member, gap, pair, L=L)
        if member.shaping:
            aligned = self._align(member, a, b, L, f, g, (ox, oy, R, R2, beta, walls, caps), gap, pair)
            if aligned is not None:
                return aligned
        (scale, _, vr, vl, l_dot, x1, y1, th1, _, _, _, _, length, bulge, limiter, _) = kernels.sampled_tick(
            x, y, theta, a, b, L, f, g, self.dt + member.lag_s, member.params, ox, oy, R, R2, beta, walls,
            member.previous_speed, caps, member.motion, -remaining, trip.follow_zones, min(gap, pair))
        blocker = self._member_of_cap(member, int(limiter))
        if scale == 0.0:
            if blocker is not None and trip.phase is not Phase.WAITING:
                # Held by another chair's committed motion: traffic (a face-off must not use up the trip's
                # time limit).
                trip.count_as_traffic(self.dt)
            self._watch_impediment(member, moved=False, limiter=blocker)
            if blocker is None:
                # No chair in the way, yet no command keeps clearance and lowers L: a local minimum (or an
                # obstacle the law presses against) — the stall watch decides, as for a chair that creeps.
                self._watch_stall(member)
            return self._hold(member, gap, pair, L=L)
        member.previous_speed = max(abs(vr), abs(vl))
        member.capsule = (x, y, float(x1), float(y1), float(bulge))
        trip.path_length += float(length) * self.dt / (self.dt + member.lag_s)  # the arc checked is longer
        trip.max_wheel_speed = max(trip.max_wheel_speed, abs(vr), abs(vl))
        if blocker is not None and scale < 0.5 and trip.phase is not Phase.WAITING:
            # Slowed to under half by another chair's committed motion (following it, passing it): traffic,
            # like a hold for it.
            trip.count_as_traffic(self.dt)
        self._watch_impediment(member, moved=True, limiter=blocker if scale < 0.5 else None)
        self._watch_stall(member)
        if trip.phase is Phase.DONE:
            return self._hold(member, gap, pair, L=L)
        return FleetCommand(member.id, float(vr), float(vl), trip.phase, float(L), float(l_dot), float(scale), gap,
                            pair, trip.wp, trip.waiting_for, trip.waiting_chair,
                            (float(x1), float(y1), float(normalize_angle(th1))))

    def _target(self, member: _Member) -> tuple[float, float, bool, float]:
        """(a, b) the target LbCS drives at this tick, whether it is the leg's end, and the distance left
        along the leg, m. Without speed shaping: the active waypoint, switched as `simulate` switches;
        with it, a target moving along the leg (kernels.carrot), and the leg's speed zones."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        ob = member.inflated
        end = trip.targets.shape[0] - 1
        if not member.shaping or end == 0:
            # Without a route (one target, the goal or a hold point) the paper's law drives straight at it;
            # a moving target on the straight line could lead the chair into what the line crosses.
            trip.wp = int(kernels.next_waypoint(x, y, trip.wp, trip.targets, member.radius, *ob.args()))
            a, b = trip.targets[trip.wp]
            rest = trip.targets[trip.wp:]
            legs = float(np.sum(np.hypot(*np.diff(rest, axis=0).T))) if rest.shape[0] > 1 else 0.0
            trip.follow_zones = _STOP_ZONE
            if trip.follow_of is not trip.targets:
                trip.follow_of = trip.targets
                trip.align_checked = False  # a new leg: its first move may need a turn in place
            return float(a), float(b), trip.wp == end, math.hypot(x - a, y - b) + legs
        if trip.follow_of is not trip.targets:
            # From here through the targets not yet reached (a re-aimed goal keeps the waypoints passed).
            trip.follow_of = trip.targets
            trip.follow_base = min(trip.wp, end)
            trip.follow_path, trip.follow_cum = polyline((x, y), trip.targets[trip.follow_base:])
            trip.follow_cuts = kernels.corner_cuts(trip.follow_path, trip.follow_cum,
                                                   member.params[kernels.P_LOOKAHEAD], ob.ox, ob.oy, ob.R, ob.walls)
            comfort = member.geometry.comfort
            assert comfort is not None
            zones = route_zones(trip.follow_path, trip.follow_cum, comfort, ob.ox, ob.oy, ob.R, ob.walls,
                                cuts=trip.follow_cuts)  # params' look-ahead is comfort.lookahead
            total = float(trip.follow_cum[-1])
            # The leg's end is a stop: the zones measure from its end backwards (s = −distance left).
            trip.follow_zones = np.ascontiguousarray(np.vstack([
                np.column_stack([zones[:, 0] - total, zones[:, 1] - total, zones[:, 2]]).reshape(-1, 3),
                [[0.0, math.inf, 0.0]]]))
            trip.follow_s = 0.0
            trip.follow_xy = (x, y)
            trip.follow_target = 0.0
            trip.align_checked = False  # a new leg: its first move may need a turn in place
        path, cum = trip.follow_path, trip.follow_cum
        lookahead = member.params[kernels.P_LOOKAHEAD]
        moved = math.hypot(x - trip.follow_xy[0], y - trip.follow_xy[1])
        trip.follow_xy = (x, y)
        trip.follow_s = float(kernels.progress_on_path(x, y, path, cum, trip.follow_s, 2.0 + lookahead,
                                                       kernels.PROGRESS_RATE * moved))
        a, b, s_target, segment = kernels.carrot(x, y, path, cum, trip.follow_cuts, trip.follow_s, lookahead,
                                                 *ob.args(), trip.follow_target)
        trip.follow_target = float(s_target)
        trip.wp = min(trip.follow_base + int(segment), end)
        total = float(cum[-1])
        return float(a), float(b), s_target >= total, math.hypot(x - a, y - b) + total - float(s_target)

    def _align(self, member: _Member, a: float, b: float, L: float, f: float, g: float, obstacles: tuple,
               gap: float, pair: float) -> FleetCommand | None:
        """A turn in place before the leg's first move when LbCS would run a wheel backwards (speed shaping),
        as `simulate` turns (kernels.run): towards the target as seen from the axle, the way round where L
        falls, on the yaw profile. None: no turn (any more), drive."""
        trip = member.trip
        assert trip is not None
        x, y, theta = member.pose
        params = member.params
        if not trip.align_checked:
            trip.align_checked = True
            vr0, vl0, _ = kernels.wheel_speeds(f, g, theta, params)
            if min(vr0, vl0) < 0.0:
                eta = member.geometry.eta
                heading = math.atan2(b - (y - eta * math.sin(theta)), a - (x - eta * math.cos(theta)))
                trip.align = (heading, 1 if math.cos(theta) * (-g) - math.sin(theta) * (-f) >= 0.0 else -1)
        if trip.align is None:
            return None
        heading, direction = trip.align
        error = float(normalize_angle(heading - theta))
        if abs(error) <= kernels.ALIGNED and abs(member.motion[kernels.M_YAW]) <= params[kernels.P_YAW_ACC] * self.dt:
            trip.align = None
            return None
        ox, oy, R, R2, beta, walls, caps = obstacles
        saved = member.motion.copy()
        scale, vr, vl, x1, y1, th1, length, bulge, _ = kernels.turn_tick(
            x, y, theta, heading, self.dt + member.lag_s, params, ox, oy, R, R2, beta, walls, member.previous_speed,
            caps, direction if abs(error) > kernels.ALIGNED else 0, member.motion)
        L1, _, _, _, _ = kernels.evaluate(float(x1), float(y1), a, b, params[kernels.P_ALPHA], ox, oy, R, R2, beta,
                                          walls, float(x1), float(y1), 0.0)
        xd, yd, _ = kernels.velocity(theta, float(vr), float(vl), params)
        l_dot = f * xd + g * yd
        if scale == 0.0 or not (L1 <= L and math.isfinite(L1)) or l_dot > 0.0 or (vr == 0.0 and vl == 0.0):
            member.motion[:] = saved  # the turn does not help (any more): drive by LbCS from here
            trip.align = None
            return None
        member.previous_speed = max(abs(vr), abs(vl))
        member.capsule = (x, y, float(x1), float(y1), float(bulge))
        trip.path_length += float(length) * self.dt / (self.dt + member.lag_s)
        trip.max_wheel_speed = max(trip.max_wheel_speed, abs(vr), abs(vl))
        return FleetCommand(member.id, float(vr), float(vl), trip.phase, float(L), float(l_dot), float(scale), gap,
                            pair, trip.wp, trip.waiting_for, trip.waiting_chair,
                            (float(x1), float(y1), float(normalize_angle(th1))))

    def _lyapunov(self, member: _Member) -> tuple[float, float, float]:
        """L, f, g at the chair's pose for its active target (with the other chairs in it, as driving has)."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        a, b = trip.targets[min(trip.wp, trip.targets.shape[0] - 1)]
        ox, oy, R, R2, beta, walls, _ = self._obstacles(member)
        L, f, g, _, _ = kernels.evaluate(x, y, a, b, member.params[kernels.P_ALPHA], ox, oy, R, R2, beta, walls,
                                         x, y, 0.0)
        return float(L), float(f), float(g)

    def _hold(self, member: _Member, gap: float, pair: float, L: float = math.nan) -> FleetCommand:
        trip = member.trip
        member.previous_speed = 0.0
        member.motion[:] = 0.0
        member.capsule = (member.pose[0], member.pose[1], member.pose[0], member.pose[1], 0.0)
        assert trip is not None
        if not math.isfinite(L):
            L = self._lyapunov(member)[0]
        return FleetCommand(member.id, 0.0, 0.0, trip.phase, L, 0.0, 0.0, gap, pair, trip.wp, trip.waiting_for,
                            trip.waiting_chair, member.pose, trip.status if trip.phase is Phase.DONE else None,
                            trip.reason if trip.phase is Phase.DONE else None)

    def _aim_turn(self, member: _Member) -> bool:
        """Move the last target to where a turn in place ends with the centre point on the goal.

        Turning about the axle swings the centre point (η ahead of it) round a circle of radius η: to end
        at the goal G facing θ_s, the axle must stand at A = G − η u(θ_s), so the chair is sent to
        A + η u(θ), θ its heading now. Re-aimed (at most three times) while the predicted end of the turn
        is more than the tolerance from G; True when the target moved.
        """
        trip = member.trip
        assert trip is not None and trip.heading is not None
        _, _, theta = member.pose
        eta = member.geometry.eta
        gx, gy = trip.goal
        ax, ay = gx - eta * math.cos(trip.heading), gy - eta * math.sin(trip.heading)
        aim = (ax + eta * math.cos(theta), ay + eta * math.sin(theta))
        current = trip.targets[-1]
        if math.hypot(aim[0] - current[0], aim[1] - current[1]) <= trip.tolerance or trip.aimed >= 4:
            return False
        ob = member.inflated
        if float(kernels.clearance(aim[0], aim[1], ob.ox, ob.oy, ob.R, ob.walls)) <= 0.0:
            trip.aimed = 4  # no room there: turn at the goal itself
            return False
        standing = self.occupied(aim[0], aim[1], member.radius, member.id)
        if standing is not None:
            if not self._members[standing].moving:
                trip.aimed = 4  # a parked chair there: turn at the goal itself
            return False  # a chair passing by: aim again on a later tick
        trip.aimed += 1
        trip.targets = np.ascontiguousarray(np.vstack([trip.targets[:-1], [aim]]))
        trip.wp = min(trip.wp, trip.targets.shape[0] - 1)
        return True

    def _turn(self, member: _Member, gap: float, pair: float) -> FleetCommand:
        trip = member.trip
        assert trip is not None and trip.heading is not None
        x, y, theta = member.pose
        error = float(normalize_angle(trip.heading - theta))
        # Arrival is judged on a pose read after a held tick: a live chair keeps turning on its last
        # command until the next one arrives, so a chair seen on the heading mid-turn is first held.
        settled = member.previous_speed == 0.0
        if abs(error) <= min(self.settings.heading_tolerance, math.radians(0.5)) or (
                abs(error) <= self.settings.heading_tolerance and settled and trip.impeded_since is not None):
            if settled:
                self._end(member, Status.ARRIVED, "")
            return self._hold(member, gap, pair)
        ox, oy, R, R2, beta, walls, caps = self._obstacles(member)
        scale, vr, vl, x1, y1, th1, length, bulge, limiter = kernels.turn_tick(
            x, y, theta, trip.heading, self.dt + member.lag_s, member.params, ox, oy, R, R2, beta, walls,
            member.previous_speed,
            caps, trip.turn_direction, member.motion)
        if scale == 0.0:
            blocker = self._member_of_cap(member, int(limiter))
            if abs(error) <= self.settings.heading_tolerance:
                if settled:
                    self._end(member, Status.ARRIVED, "")
                return self._hold(member, gap, pair)
            if trip.turn_direction == 0:
                # The shorter way round is blocked: the other way sweeps the other side of the axle.
                trip.turn_direction = -1 if error > 0 else 1
                return self._hold(member, gap, pair)
            if blocker is not None:
                # Another chair in the way of the turn, passing by or standing: wait for it (the traffic wait
                # limit applies, so a chair that never moves ends the trip as traffic, not a stall), then try
                # both ways again.
                what = "pass" if blocker.moving else "move"
                self._start_waiting(member, f"waiting for chair {blocker.id} to {what} before turning to the "
                                    f"spot's heading", blocker.id, "turn")
                trip.turn_direction = 0
                return self._hold(member, gap, pair)
            what = "an obstacle" if blocker is None else f"chair {blocker.id} standing beside it"
            self._end(member, Status.STALLED,
                      f"reached the goal but cannot turn to the heading {trip.heading:.3g} rad without touching "
                      f"{what} ({math.degrees(abs(error)):.0f}° left to turn either way)")
            return self._hold(member, gap, pair)
        if trip.phase is Phase.WAITING:
            self._stop_waiting(member)
            trip.phase = Phase.TURNING
        member.previous_speed = max(abs(vr), abs(vl))
        member.capsule = (x, y, float(x1), float(y1), float(bulge))
        trip.path_length += float(length) * self.dt / (self.dt + member.lag_s)  # the arc checked is longer
        trip.max_wheel_speed = max(trip.max_wheel_speed, abs(vr), abs(vl))
        # Not LbCS: the turn swings the centre point off the goal a little, so L may rise while it lasts.
        L, f, g = self._lyapunov(member)
        xd, yd, _ = kernels.velocity(theta, float(vr), float(vl), member.params)
        return FleetCommand(member.id, float(vr), float(vl), Phase.TURNING, L, float(f * xd + g * yd), float(scale),
                            gap, pair, trip.wp, trip.waiting_for, trip.waiting_chair,
                            (float(x1), float(y1), float(normalize_angle(th1))))

    def _at_end_of_leg(self, member: _Member) -> bool:
        trip = member.trip
        assert trip is not None
        a, b = trip.targets[-1]
        return math.hypot(member.pose[0] - a, member.pose[1] - b) <= max(trip.tolerance, 0.5 * member.radius)

    def _end(self, member: _Member, status: Status, reason: str) -> None:
        trip = member.trip
        assert trip is not None
        self._stop_waiting(member)
        self._release_claims(member)
        trip.phase = Phase.DONE
        trip.status = status
        trip.finished_at = self.now
        if status is Status.ARRIVED and not reason:
            x, y, theta = member.pose
            off_goal = math.hypot(x - trip.goal[0], y - trip.goal[1])
            reason = f"arrived {off_goal:.3g} from the goal after {self.now - trip.started_at:.4g} s"
            if trip.heading is not None:
                off = abs(float(normalize_angle(trip.heading - theta)))
                reason += f", facing {theta:.3g} rad ({math.degrees(off):.1f}° from the spot's heading)"
            if trip.waited_s > 0:
                reason += f"; waited {trip.waited_s:.3g} s for other chairs"
        trip.reason = reason + trip.reroute_note

    # ----- waiting and claims ----------------------------------------------------------------------

    def _start_waiting(self, member: _Member, reason: str, chair: Hashable | None, resume: str) -> None:
        trip = member.trip
        assert trip is not None
        if trip.waiting_since is None:
            trip.waiting_since = self.now
        trip.phase = Phase.WAITING
        trip.waiting_for = reason
        trip.waiting_chair = chair
        trip.resume = resume

    def _stop_waiting(self, member: _Member) -> None:
        trip = member.trip
        assert trip is not None
        if trip.waiting_since is not None:
            trip.waited_s += self.now - trip.waiting_since
            trip.waits.append(Wait(trip.waiting_since - trip.started_at, self.now - trip.started_at,
                                   trip.waiting_for or "another chair"))
        trip.waiting_since = None
        trip.waiting_for = None
        trip.waiting_chair = None
        trip.resume = None
        trip.wanted = None
        if trip.phase is Phase.WAITING:
            trip.phase = Phase.DRIVING
        trip.impeded_by = None
        trip.impeded_since = None
        trip.check_t = self.now
        trip.check_xy = (member.pose[0], member.pose[1])

    def _update_claims(self, member: _Member) -> None:
        """Let go of stretches behind the chair; ask for the next one when near it; go through a narrow
        stretch shared the same way in single file."""
        trip = member.trip
        assert trip is not None
        for claim in list(trip.held):
            claim.progress = trip.progress
            if claim.done:
                self.claims.release(claim)
                trip.held.remove(claim)
        self._keep_single_file(member)
        if trip.claim is not None:
            trip.claim.progress = trip.progress
            if trip.claim.done:
                self.claims.release(trip.claim)
                trip.claim = None
        if trip.claim is None:
            nxt = next((s for s in trip.stretches if s.end_s > trip.progress
                        and all(c.stretch is not s for c in trip.held)), None)
            if nxt is None or trip.progress < nxt.start_s - self.settings.claim_ahead:
                if trip.phase is Phase.WAITING and trip.resume == "claim":
                    # The stretch waited for is behind the chair now (it was pushed through it, or its
                    # route changed): nothing is left to wait for — a wait kept up would never end.
                    self._resume_route(member, trip.progress)
                return
            trip.claim = self.claims.make(member.id, member.radius, trip.route, nxt, self.now)
            trip.claim.progress = trip.progress
        claim = trip.claim
        if claim.granted:
            return
        if self.now < trip.next_recheck and trip.resume == "claim":
            return
        trip.next_recheck = self.now + self.settings.recheck_s
        if self.claims.request(claim):
            trip.held.append(claim)
            trip.claim = None
            if trip.resume == "claim":
                self._resume_route(member, claim.stretch.start_s)
            return
        blocker = self.claims.blocker(claim)
        if trip.resume == "claim":
            # Still waiting: say, and know, who for now (the first chair waited for may long be gone; a stale
            # id would hide a ring of waits from `_break_cycles` and from a chair making way for this one).
            now_for = f"chair {blocker.chair}" if blocker is not None else "another chair"
            trip.waiting_for = f"waiting for {now_for} to clear {claim.stretch.label}"
            trip.waiting_chair = None if blocker is None else blocker.chair
            return
        other = None if blocker is None else self._members.get(blocker.chair)
        who = f"chair {blocker.chair}" if blocker is not None else "another chair"
        self._start_waiting(member, f"waiting for {who} to clear {claim.stretch.label}", None if other is None
                            else other.id, "claim")
        # Wait before the stretch — or, if that is in the way of the chair waited for, in a refuge near it.
        start = point_at(trip.route, max(claim.stretch.start_s, trip.progress))
        if trip.progress >= claim.stretch.start_s:
            start = np.array([member.pose[0], member.pose[1]])
        # Off the way of the chair waited for: its claimed stretch and wherever it goes after it.
        avoid = [] if blocker is None else [blocker.samples]
        if other is not None and other.trip is not None:
            avoid.append(self._remaining_line(other))
        place = self._waiting_place(member, start, avoid, other)
        self._drive_to_hold(member, place)

    def _chair_to_follow(self, member: _Member) -> tuple[Claim, Claim, _Member] | None:
        """(this chair's claim, the other's, the other chair) when a chair sharing a narrow stretch the same
        way is to go through it first and is not yet a chair's length ahead: two abreast do not fit a narrow
        place (the one beside is pushed against the jamb and wedged there). Only before the stretch: a chair in it goes
        on. Who goes first is one order for both chairs — the nearer to its stretch, then the earlier claim —
        so two chairs never both wait for the other."""
        trip = member.trip
        assert trip is not None
        for claim in trip.held:
            ahead_of_it = claim.stretch.start_s - trip.progress
            if ahead_of_it <= 0.0:
                continue
            for other in self.claims.all():
                if other.chair == member.id or not other.granted or other.done or other.chair in trip.unfollowed:
                    continue
                spacing = member.radius + other.radius + self.settings.claim_margin
                ahead_of_other = other.stretch.start_s - other.progress
                if ahead_of_other - ahead_of_it >= _LEVEL_M or ahead_of_it - ahead_of_other >= spacing:
                    continue  # behind this chair (it follows), or far enough ahead
                if abs(ahead_of_other - ahead_of_it) < _LEVEL_M and other.sequence > claim.sequence:
                    continue  # level with it, and this chair claimed first
                leader = self._members.get(other.chair)
                if leader is None or leader.trip is None or (leader.trip.phase is Phase.WAITING and (
                        leader.trip.resume == "passed" or leader.trip.waiting_chair == member.id)):
                    continue  # stepping aside, or waiting for this chair: it is not going through first
                share, oppose = meeting(claim, other, self.settings.claim_margin)
                if share and not oppose:
                    return claim, other, leader
        return None

    def _keep_single_file(self, member: _Member) -> None:
        trip = member.trip
        assert trip is not None
        if trip.phase is Phase.WAITING and trip.resume != "follow":
            return
        found = self._chair_to_follow(member)
        if found is None:
            if trip.phase is Phase.WAITING and trip.resume == "follow":
                self._resume_route(member, trip.progress)
            return
        claim, other, leader = found
        reason = f"following chair {other.chair} through {claim.stretch.label}"
        if trip.phase is Phase.WAITING:
            if trip.waiting_chair != other.chair:
                trip.followed_xy = (leader.pose[0], leader.pose[1])
            elif (self.now - (trip.waiting_since or self.now) > 2.0 * self.settings.impeded_after_s
                  and math.dist(trip.followed_xy, leader.pose[:2]) < _SAME_PLACE_RADII * leader.radius
                  and leader.trip is not None and leader.trip.phase is not Phase.WAITING):
                # It has not moved since this chair began to follow it, and waits for nothing: it is held
                # (by this chair, perhaps); following it would hold both for good.
                trip.unfollowed.add(other.chair)
                self._resume_route(member, trip.progress)
                return
            trip.waiting_for, trip.waiting_chair = reason, other.chair
            return
        trip.followed_xy = (leader.pose[0], leader.pose[1])
        self._start_waiting(member, reason, other.chair, "follow")
        self._drive_to_hold(member, (member.pose[0], member.pose[1]))  # hold where it is

    def _waiting_place(self, member: _Member, near: np.ndarray, avoid: list[np.ndarray],
                       other: _Member | None) -> tuple[float, float]:
        keep = member.radius + (other.radius if other is not None else member.radius) + self.settings.claim_margin
        clear = all(_distance_to_line(near, line) >= keep for line in avoid if line.shape[0])
        statics = self.others_as_disks(member.id)
        goals = [m.trip.goal for m in self._members.values()
                 if m is not member and m.trip is not None and m.trip.phase is not Phase.DONE]
        if goals:
            statics = np.vstack([statics, [(gx, gy, member.radius) for gx, gy in goals]])
        if clear and self.passages(member.radius).is_narrow(float(near[0]), float(near[1])) is False:
            near_ok = all(math.hypot(near[0] - sx, near[1] - sy) >= sr + member.radius + 0.2
                          for sx, sy, sr in statics)
            if near_ok:
                return float(near[0]), float(near[1])
        router = self.router(member.radius)
        # Only where it can drive to, past the chairs standing still (the one it makes way for included).
        standing = self.others_as_disks(member.id, only_parked=True)
        here = (member.pose[0], member.pose[1])
        found = refuge(router, self.passages(member.radius), (float(near[0]), float(near[1])), avoid, keep + 0.1,
                       statics, reach_from=here, blocking=standing)
        if found is None:
            found = refuge(router, self.passages(member.radius), here, avoid, keep + 0.1, statics,
                           reach_from=here, blocking=standing)
        if found is None:
            return member.pose[0], member.pose[1]
        return found

    def _drive_to_hold(self, member: _Member, place: tuple[float, float]) -> None:
        """Drive to `place` (routing round obstacles and standing chairs) and hold there."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        if math.hypot(place[0] - x, place[1] - y) <= trip.tolerance:
            points = np.array([place])
        else:
            try:
                points = self._route(member, (x, y), place)
            except NoRoute:
                points = np.array([[x, y]])  # nowhere better to go: hold where it is
        trip.targets = np.ascontiguousarray(points)
        trip.wp = 0
        trip.leg = "hold"

    def _resume_route(self, member: _Member, from_s: float) -> None:
        """Back onto the trip's route at arc length `from_s` (after waiting off it), then on to the goal."""
        trip = member.trip
        assert trip is not None
        self._stop_waiting(member)
        rejoin = point_at(trip.route, from_s)
        later = trip.route[trip.lengths > from_s + 1e-9]
        points = np.vstack([[rejoin], later]) if later.shape[0] else np.array([rejoin])
        if points.shape[0] > 1 and math.hypot(*(points[0] - points[1])) < 1e-6:
            points = points[1:]
        x, y, _ = member.pose
        if trip.leg == "hold" and math.hypot(rejoin[0] - x, rejoin[1] - y) > member.radius:
            try:
                back = self._route(member, (x, y), (float(rejoin[0]), float(rejoin[1])))
                points = np.vstack([back[:-1], points]) if back.shape[0] > 1 else points
            except NoRoute:
                pass
        trip.targets = np.ascontiguousarray(points)
        trip.wp = 0
        trip.leg = "goal"

    def _check_wait_over(self, member: _Member) -> None:
        trip = member.trip
        assert trip is not None
        if trip.resume in ("claim", "turn", "follow"):
            # _update_claims resumes a claim when granted, and a chair following another through a narrow
            # stretch once that one is ahead; _turn a turn once it is clear.
            return
        if trip.resume == "passed":
            other = self._members.get(trip.waiting_chair)
            if other is None or other.trip is None or other.trip.phase is Phase.DONE:
                self._replan(member, note=None)
                return
            if self._holds_up_a_claim(member):
                # Stepped aside yet still holding a passage another chair now waits to enter: the chair it makes
                # way for (each would wait for the other for good), or one that chair waits for in turn (a ring:
                # harness seed 541, 3 waiting for 6 waiting for 4's passage, 4 making way for 3). It lets go, and
                # claims again when it drives on.
                self._release_claims(member)
            if other.trip.phase is Phase.WAITING and other.trip.waiting_chair == member.id:
                return  # it still waits for this chair to be out of its way
            waited = self.now - (trip.waiting_since if trip.waiting_since is not None else self.now)
            if waited >= self.settings.retry_s and not self._in_way_of(member, other):
                self._replan(member, note=None)
            return
        if trip.resume == "retry" and self.now >= trip.next_retry:
            trip.next_retry = self.now + self.settings.retry_s
            other = self._members.get(trip.waiting_chair)
            if other is None or not self._blocks(member, other):
                self._replan(member, note=None)
                return
            self._route_round(member, other)

    def _release_claims(self, member: _Member) -> None:
        """Let go of every passage `member` holds or has asked for (it claims them again when it drives on)."""
        trip = member.trip
        assert trip is not None
        self.claims.release_chair(member.id)
        trip.claim = None
        trip.held = []

    def _holds_up_a_claim(self, member: _Member) -> bool:
        """Whether any other chair waits for a stretch that a claim of `member`'s keeps it out of."""
        return any(self._holds_up_claim_of(member, other) for other in self._members.values() if other is not member)

    def _holds_up_claim_of(self, member: _Member, other: _Member) -> bool:
        """Whether `other` waits for a stretch that a claim of `member`'s keeps it out of."""
        other_trip = other.trip
        if other_trip is None or other_trip.resume != "claim" or other_trip.claim is None \
                or other_trip.claim.granted:
            return False
        blocker = self.claims.blocker(other_trip.claim)
        return blocker is not None and blocker.chair == member.id

    def _in_way_of(self, member: _Member, other: _Member) -> bool:
        """Whether `member` stands within reach of what remains of `other`'s route."""
        if other.trip is None:
            return False
        line = self._remaining_line(other)
        keep = member.radius + other.radius + self.settings.claim_margin
        return _distance_to_line(np.array(member.pose[:2]), line) < keep

    def _blocks(self, member: _Member, other: _Member) -> bool:
        """Whether `other` still stands in `member`'s way: near its remaining route, ahead of it."""
        trip = member.trip
        assert trip is not None
        ahead = trip.route[trip.lengths >= trip.progress]
        line = np.vstack([[member.pose[:2]], ahead]) if ahead.shape[0] else np.array([member.pose[:2]])
        keep = member.radius + other.radius + self.settings.pair_margin + 0.05
        return _distance_to_line(np.array(other.pose[:2]), line) < keep

    # ----- held up by a chair ----------------------------------------------------------------------

    def _nearest_chair(self, member: _Member) -> _Member | None:
        best, best_gap = None, math.inf
        for other in self._members.values():
            if other is member:
                continue
            gap = (math.hypot(other.pose[0] - member.pose[0], other.pose[1] - member.pose[1])
                   - other.radius - member.radius)
            if gap < best_gap:
                best, best_gap = other, gap
        return best

    def _chair_ahead(self, member: _Member) -> _Member | None:
        """The nearest chair within the interaction range that lies towards the chair's target."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        a, b = trip.targets[min(trip.wp, trip.targets.shape[0] - 1)]
        hx, hy = a - x, b - y
        norm = math.hypot(hx, hy)
        best, best_gap = None, math.inf
        for other in self._members.values():
            if other is member:
                continue
            dx, dy = other.pose[0] - x, other.pose[1] - y
            gap = math.hypot(dx, dy) - other.radius - member.radius
            if gap > self.settings.interaction_range:
                continue
            if norm > 1e-9 and (dx * hx + dy * hy) / norm < -0.5 * member.radius:
                continue  # behind
            if gap < best_gap:
                best, best_gap = other, gap
        return best

    def _watch_impediment(self, member: _Member, moved: bool, limiter: _Member | None) -> None:
        trip = member.trip
        assert trip is not None
        if trip.phase is Phase.WAITING and trip.resume in ("claim", "passed", "follow"):
            return
        culprit = limiter
        if culprit is None and not moved:
            culprit = self._chair_ahead(member)
        if culprit is None:
            if moved:
                trip.impeded_by = None
                trip.impeded_since = None
            return
        if trip.impeded_by != culprit.id:
            trip.impeded_by = culprit.id
            trip.impeded_since = self.now
            return
        if trip.impeded_since is None or self.now - trip.impeded_since < self.settings.impeded_after_s:
            return
        if trip.phase is Phase.WAITING and trip.resume == "retry":
            return
        trip.impeded_since = self.now
        self._resolve(member, culprit)

    def _watch_stall(self, member: _Member) -> None:
        """No progress over a window while nothing else explains it: a local minimum of L; re-route once."""
        trip = member.trip
        assert trip is not None
        window, distance = stall_parameters(member.geometry)
        if self.now - trip.check_t < window:
            return
        x, y, _ = member.pose
        a, b = trip.targets[min(trip.wp, trip.targets.shape[0] - 1)]
        moved = math.hypot(x - trip.check_xy[0], y - trip.check_xy[1])
        left = math.hypot(trip.check_xy[0] - a, trip.check_xy[1] - b)
        trip.check_t, trip.check_xy = self.now, (x, y)
        if moved >= min(distance, 0.5 * left):
            return
        culprit = self._chair_ahead(member)
        if culprit is not None:
            self._resolve(member, culprit)
            return
        if trip.reroutes == 0 and self.routing:
            trip.reroutes += 1
            trip.reroute_note = "; re-routed once after a stall"
            self._replan(member, note=None)
            return
        self._end(member, Status.STALLED,
                  f"stalled at ({x:.4g}, {y:.4g}), {math.hypot(x - trip.goal[0], y - trip.goal[1]):.4g} from the "
                  f"goal: no progress for {window:.3g} s (a local minimum of the Lyapunov function)")

    def _resolve(self, member: _Member, other: _Member) -> None:
        """`member` has been held up by `other` for a while: make way, re-route round it, or ask it to."""
        trip = member.trip
        assert trip is not None
        other_trip = other.trip
        other_active = other_trip is not None and other_trip.phase is not Phase.DONE
        if other_active and other.moving and self._goes_first(other, member):
            self._make_way(member, other.id)
            return
        self._route_round(member, other)

    def _leaving_goal_of(self, member: _Member, other: _Member) -> bool:
        """Whether `member` set off from where `other` is bound and is still near it: `other` cannot arrive
        until it has gone, so asking `member` to make way for `other` would only trap both."""
        trip, other_trip = member.trip, other.trip
        if trip is None or other_trip is None or other_trip.phase is Phase.DONE:
            return False
        reach = member.radius + other.radius + self.settings.claim_margin
        goal = other_trip.goal
        return (math.dist(trip.start_xy, goal) < reach
                and math.dist(member.pose[:2], goal) < reach + 2.0 * member.radius)

    def _goes_first(self, member: _Member, other: _Member) -> bool:
        """Right of way where `member` and `other` meet: a chair leaving the other's goal first; otherwise the
        smaller priority key (routines first, then earlier departure) — unless one gave its right of way
        to the other after that one could not make way for it."""
        if member.trip is not None and other.id in member.trip.defers_to:
            return False
        if other.trip is not None and member.id in other.trip.defers_to:
            return True
        if self._leaving_goal_of(member, other):
            return True
        if self._leaving_goal_of(other, member):
            return False
        if member.trip is None or other.trip is None:
            return other.trip is None
        return member.trip.priority < other.trip.priority

    def _remaining_line(self, member: _Member) -> np.ndarray:
        """Where a chair on a trip still means to go: from its pose along the route it wants (the one it
        waits to drive, if it is held up) to its goal."""
        trip = member.trip
        assert trip is not None
        if trip.wanted is not None:
            return np.vstack([[member.pose[:2]], trip.wanted])
        ahead = trip.route[trip.lengths >= trip.progress]
        return np.vstack([[member.pose[:2]], ahead]) if ahead.shape[0] else np.array([member.pose[:2]])

    def _make_way(self, member: _Member, for_chair: Hashable) -> None:
        """Move to a refuge off `for_chair`'s remaining route and wait there until it has passed."""
        trip = member.trip
        other = self._members.get(for_chair)
        assert trip is not None
        if other is None or other.trip is None or other.trip.phase is Phase.DONE:
            return
        line = self._remaining_line(other)
        # If a chair waits for a passage this chair holds, this chair gives it up: it will not drive it until
        # the other has passed (and claims it again then); held by a chair waiting in a refuge, it would keep
        # the other out for good — each waiting for the other, directly or round a ring of chairs.
        if self._holds_up_a_claim(member):
            self._release_claims(member)
        if trip.making_way_for != other.id or math.dist(trip.making_way_xy, member.pose[:2]) > member.radius:
            trip.making_way_for, trip.making_way_since = other.id, self.now
            trip.making_way_xy = (member.pose[0], member.pose[1])
        self._start_waiting(member, f"making way for chair {other.id}", other.id, "passed")
        # Off its way, and out of reach of its turn about the axle (the centre point swings round a
        # circle of radius η): a chair hemmed in may have to turn before it can go anywhere.
        eta = other.geometry.eta
        x, y, theta = other.pose
        ax, ay = x - eta * math.cos(theta), y - eta * math.sin(theta)
        angles = np.linspace(0.0, 2.0 * math.pi, 13)
        swing = np.column_stack([ax + eta * np.cos(angles), ay + eta * np.sin(angles)])
        place = self._waiting_place(member, np.array(member.pose[:2]), [line, swing], other)
        self._drive_to_hold(member, place)

    def _cannot_make_way(self, member: _Member, other: _Member) -> bool:
        """Whether `other`, asked to make way for `member`, has been at it for long enough to be out of the
        way by now and has hardly moved: hemmed in, it cannot, and asking again only keeps both waiting."""
        other_trip = other.trip
        if other_trip is None or other_trip.phase is not Phase.WAITING or other_trip.resume != "passed" \
                or other_trip.making_way_for != member.id:
            return False
        patience = 2.0 * self.settings.retry_s + self.settings.impeded_after_s
        return (self.now - other_trip.making_way_since >= patience
                and math.dist(other_trip.making_way_xy, other.pose[:2]) <= other.radius)

    def _route_round(self, member: _Member, other: _Member) -> None:
        """A new route round `other` and every chair standing still. If there is none, wait and retry; if
        one exists past the parked chairs alone, the chairs on trips standing on it are in the way — wait
        for the nearest of them (a wait cycle between two chairs is broken in `_break_cycles`)."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        extra = [other.pose[0], other.pose[1], other.radius]
        try:
            points = self._route(member, (x, y), trip.goal, also=np.array([extra]))
        except NoRoute:
            blamed = other
            try:
                past_parked = self._route(member, (x, y), trip.goal, only_parked=True)
            except NoRoute:
                past_parked = None
            if past_parked is not None:
                trip.wanted = past_parked
                line = np.vstack([[member.pose[:2]], past_parked])
                in_way = [m for m in self._members.values() if m is not member and m.trip is not None
                          and m.trip.phase is not Phase.DONE and not m.moving
                          and _distance_to_line(np.array(m.pose[:2]), line) < m.radius + member.radius
                          + self.settings.pair_margin]
                if in_way:
                    blamed = min(in_way, key=lambda m: math.dist(m.pose[:2], member.pose[:2]))
            where = f"({blamed.pose[0]:.1f}, {blamed.pose[1]:.1f})"
            if blamed.trip is not None and blamed.trip.phase is not Phase.DONE:
                if self._goes_first(member, blamed) and self._cannot_make_way(member, blamed):
                    # It cannot get out of this chair's way: this chair gives up its right of way and makes
                    # way for it instead (room to turn included), and it drives on.
                    trip.defers_to.add(blamed.id)
                    blamed.trip.making_way_for = None
                    self._replan(blamed, note=None)
                    self._make_way(member, blamed.id)
                    return
                if self._goes_first(member, blamed):
                    blamed.trip.make_way_for = member.id
                reason = f"waiting for chair {blamed.id} at {where} to make way"
            else:
                reason = f"waiting for chair {blamed.id}, parked at {where}, to move out of the way"
            self._start_waiting(member, reason, blamed.id, "retry")
            trip.next_retry = self.now + self.settings.retry_s
            trip.targets = np.array([[x, y]])
            trip.wp = 0
            trip.leg = "hold"
            return
        self._stop_waiting(member)
        self._set_route(member, points)

    def _drop_stale_claims(self) -> None:
        """A claim outlives its trip only by mistake, and would then block a passage for good: let go of any
        held by a chair no longer on a trip."""
        for claim in self.claims.all():
            member = self._members.get(claim.chair)
            if member is None or member.trip is None or member.trip.phase is Phase.DONE:
                self.stale_claims_dropped += 1
                self.claims.release(claim)

    def _break_cycles(self) -> None:
        """Chairs on trips waiting for each other in a ring (A for B, B for A, or longer). A chair waiting
        for a passage another holds steps aside for that chair (the holder has the right of way);
        otherwise the one with the lowest priority in the ring makes way for the chair that waits for it."""
        waits = {m.id: m.trip.waiting_chair for m in self._members.values()
                 if m.trip is not None and m.trip.phase is Phase.WAITING
                 and m.trip.resume in ("retry", "turn", "claim", "follow") and m.trip.waiting_chair is not None}
        for start in list(waits):
            ring = [start]
            while ring[-1] in waits and len(ring) <= len(waits):
                nxt = waits[ring[-1]]
                if nxt == start:
                    members = [self._members[c] for c in ring]
                    claimants = [m for m in members if m.trip is not None and m.trip.resume == "claim"]
                    if claimants:
                        # It steps aside for the chair holding the passage it claims — or, when it stands off
                        # that chair's way (a longer ring: harness seed 33, 3 claiming 4's passage, 4 following
                        # 2, 2 waiting for 3 to make way), for the chair that waits for it.
                        yielder = claimants[0]
                        holder = self._members[waits[yielder.id]]
                        index = ring.index(yielder.id)
                        self._make_way(yielder, holder.id if self._in_way_of(yielder, holder) else ring[index - 1])
                    else:
                        # The last in right of way (a chair leaving another's goal is never it).
                        lowest = members[0]
                        for candidate in members[1:]:
                            if self._goes_first(lowest, candidate):
                                lowest = candidate
                        index = ring.index(lowest.id)
                        self._make_way(lowest, ring[index - 1])
                    for chair in ring:
                        waits.pop(chair, None)
                    break
                if nxt in ring:
                    break
                ring.append(nxt)

    def _replan(self, member: _Member, note: str | None) -> None:
        """A fresh route from where the chair is to its goal, round every chair standing still."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        try:
            points = self._route(member, (x, y), trip.goal)
        except NoRoute as error:
            blocker = self._nearest_chair(member)
            if blocker is not None:
                self._start_waiting(member, f"waiting for a way past chair {blocker.id}: {error.reason}", blocker.id,
                                    "retry")
                trip.next_retry = self.now + self.settings.retry_s
                trip.targets = np.array([[x, y]])
                trip.wp = 0
                trip.leg = "hold"
                return
            self._end(member, Status.STALLED, f"stalled at ({x:.4g}, {y:.4g}): re-route failed: {error.reason}")
            return
        self._stop_waiting(member)
        self._set_route(member, points)

    def _with_approach(self, member: _Member, points: np.ndarray) -> np.ndarray:
        """With a final heading: a waypoint `APPROACH_RADII` r_w behind the goal along that heading, so the
        chair drives its last stretch facing the way it must end and the turn in place there is small
        (left out where it is not clear, or not in plain sight of the goal and of the point before it)."""
        trip = member.trip
        assert trip is not None
        if trip.heading is None or not self.routing or points.shape[0] == 0:
            return points
        gx, gy = trip.goal
        back = APPROACH_RADII * member.radius
        px, py = gx - back * math.cos(trip.heading), gy - back * math.sin(trip.heading)
        previous = points[-2] if points.shape[0] > 1 else np.array(member.pose[:2])
        if math.hypot(px - previous[0], py - previous[1]) < 0.5 * back or math.hypot(
                gx - previous[0], gy - previous[1]) < back:
            return points  # already coming from there, or starting next to the goal
        router = self.router(member.radius)
        need = member.radius * (1.0 + MARGINS[-1])
        ob = member.inflated
        if (float(kernels.clearance(px, py, ob.ox, ob.oy, ob.R, ob.walls)) <= MARGINS[-1] * member.radius
                or router.sight((px, py), (gx, gy)) < need or router.sight(previous, (px, py)) < need):
            return points
        return np.vstack([points[:-1], [[px, py]], points[-1:]])

    def _set_route(self, member: _Member, points: np.ndarray) -> None:
        trip = member.trip
        assert trip is not None
        points = self._with_approach(member, points)
        x, y, _ = member.pose
        self._release_claims(member)
        trip.route = np.vstack([[[x, y]], points])
        if trip.first_route is None:
            trip.first_route = trip.route.copy()
        trip.lengths = polyline_lengths(trip.route)
        trip.stretches = self._stretches(member, trip.route)
        trip.progress = 0.0
        trip.targets = np.ascontiguousarray(points)
        trip.wp = 0
        trip.leg = "goal"
        trip.check_t = self.now
        trip.check_xy = (x, y)
        # Already inside a narrow stretch: it is this chair's to leave (it cannot wait outside it).
        for stretch in trip.stretches:
            if stretch.start_s <= 0.0 < stretch.end_s:
                claim = self.claims.make(member.id, member.radius, trip.route, stretch, self.now)
                self.claims.request(claim)
                claim.granted = True
                trip.held.append(claim)

    def _route(self, member: _Member, start: tuple[float, float], goal: tuple[float, float],
               also: np.ndarray | None = None, chairs: bool = True, only_parked: bool = False) -> np.ndarray:
        """Waypoints (goal last) round the floor's obstacles and every chair not driving (plus `also`);
        `chairs` False: round the floor's obstacles only; `only_parked`: round the chairs without a trip."""
        if not self.routing:
            return np.array([goal], dtype=float)
        standing = [(m.pose[0], m.pose[1], m.radius) for m in self._members.values()
                    if chairs and m is not member and not m.moving
                    and (not only_parked or m.trip is None or m.trip.phase is Phase.DONE)
                    and math.hypot(m.pose[0] - goal[0], m.pose[1] - goal[1]) > 1e-9]
        extra = np.array(standing, dtype=float).reshape(-1, 3)
        if also is not None and also.shape[0]:
            extra = np.vstack([extra, also])
        # Up to the pair margin: where it must, the router keeps only MARGINS[-1] r_w from a disk, and a route
        # passing another chair nearer than r_i + r_j + pair_margin is one the safety check will not let it drive
        # (it is held there for good, "driving", its time counted as traffic).
        extra[:, 2] += max(0.0, self.settings.pair_margin - MARGINS[-1] * member.radius)
        # A chair the route starts next to would make the start look enclosed: keep what it stands in free.
        if extra.shape[0]:
            gaps = np.hypot(extra[:, 0] - start[0], extra[:, 1] - start[1]) - extra[:, 2] - member.radius
            extra = extra[gaps > 0.06 * member.radius]
        # A shaped chair's route keeps clear of the slow zone where there is room, round standing chairs too
        # (a soft cost: where there is no room it passes as near as the margins allow).
        keep_clear = route_keep_clear(member.geometry.comfort) if member.shaping else 0.0
        route = self.router(member.radius).route(start, goal, extra=extra if extra.shape[0] else None,
                                                 keep_clear=keep_clear)
        return np.ascontiguousarray(route.waypoints)

    def _stretches(self, member: _Member, route: np.ndarray) -> list[Stretch]:
        if not self.routing:
            return []
        buffer = 2.0 * member.radius + self.settings.claim_margin
        return self.passages(member.radius).stretches(route, buffer=buffer, min_gap=2.0 * member.radius)


def _distance_to_line(point: np.ndarray, line: np.ndarray) -> float:
    line = np.asarray(line, dtype=float).reshape(-1, 2)
    if line.shape[0] == 1:
        return float(math.hypot(point[0] - line[0, 0], point[1] - line[0, 1]))
    best = math.inf
    for a, b in itertools.pairwise(line):
        best = min(best, math.sqrt(kernels._point_segment_distance2(point[0], point[1], a[0], a[1], b[0] - a[0],
                                                                     b[1] - a[1])))
    return best


# ----- spots ---------------------------------------------------------------------------------------


def choose_spot(spots: Sequence[Sequence[float]], radius: float, standing: np.ndarray,
                claimed: Sequence[int] = (), margin: float = FleetSettings.pair_margin) -> int | None:
    """The first spot, in the order listed, that no other trip has claimed and no chair stands on.

    `spots`: rows (x, y, ...); `standing`: other chairs as rows (x, y, protective radius). A spot is
    taken when a chair's disk is within `margin` of the disk a chair of `radius` would fill there. List a
    destination's spots farthest-from-the-door first, so that early arrivals do not block later ones.
    """
    taken = set(claimed)
    standing = np.asarray(standing, dtype=float).reshape(-1, 3)
    for index, spot in enumerate(spots):
        if index in taken:
            continue
        if standing.shape[0]:
            gaps = np.hypot(standing[:, 0] - spot[0], standing[:, 1] - spot[1]) - standing[:, 2] - radius
            if np.any(gaps <= margin):
                continue
        return index
    return None
