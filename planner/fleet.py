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
   because of a chair, only `timeout` after `traffic_wait_s` of waiting in all. These rules live in
   `planner.right_of_way` (a mixin of `Fleet`); the records of chairs and trips in `planner.fleet_state`.
4. **Final heading.** A trip with a heading comes in on a straight run-up, from behind the spot or from the
   side, to where a turn in place about the axle (wheels ±w, the same clearance checks) ends with the
   centre point on the spot, and turns until within `heading_tolerance`; it has arrived only on the spot's
   point (within what a chair at rest is judged by) as well. A spot no chair that drives forwards and turns
   in place can end on is refused before the chair moves. These rules live in `planner.parking` (a mixin),
   the geometry of the ways in in `planner.approach`.

Units: metres, seconds (of the chairs' clock), radians; wheel speeds rad/s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import TypedDict

import numpy as np

from planner import kernels
from planner.fleet_state import (
    COL_CAP,
    COL_RADIUS,
    COL_X,
    COL_Y,
    INFLUENCE_M,
    ROW_SIZE,
    STOP_ZONE,
    FleetCommand,
    FleetSettings,
    FleetTrip,
    Member,
    Phase,
    Pose,
    Wait,
    kernel_walls,
)
from planner.following import polyline, route_keep_clear, route_zones
from planner.model import ChairGeometry, Gains, InvalidParameter, Scene
from planner.parking import Parking
from planner.right_of_way import RightOfWay, blocked_by_reason
from planner.routing import MARGINS, NoRoute, Router
from planner.simulation import (
    BRAKE_RADII,
    DEFAULT_DT,
    Status,
    _Inflated,
    arrival_brake,
    check_trip,
    default_max_time,
    default_tolerance,
    normalize_angle,
)
from planner.traffic import Claims, PassageMap, Stretch, polyline_lengths, project

# What `Fleet._obstacles` gives a chair's kernels: (ox, oy, R, R2, beta, walls) with the nearby chairs as disks,
# and those chairs' committed capsules.
Obstacles = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class TripSummary(TypedDict):
    """`Fleet.trip_summary`: a trip's phase, outcome and statistics so far (units as on FleetTrip)."""

    phase: str
    status: str | None  # None while the trip is still going
    reason: str | None
    waiting_for: str | None
    waited_s: float
    waits: list[Wait]
    path_length: float
    min_clearance: float
    min_pair_gap: float
    max_wheel_speed: float
    reroutes: int
    distance_remaining: float
    route: np.ndarray


class Fleet(RightOfWay, Parking):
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
        self._members: dict[Hashable, Member] = {}
        self._own_routers: dict[float, Router] = {}
        self._routers = routers
        self._inflated: dict[float, _Inflated] = {}
        self._starts = 0
        self.now = 0.0
        self._rows = np.zeros((0, ROW_SIZE))  # one row per chair (views of it live in each member)
        self._order: list[Member] = []
        self._fastest = 0.0  # the largest top speed of any chair on the floor, m/s

    def _reindex(self) -> None:
        """Rebuild the per-chair arrays after a chair joined or left (each member writes through its row)."""
        self._order = list(self._members.values())
        rows = np.zeros((len(self._order), ROW_SIZE))
        for index, member in enumerate(self._order):
            rows[index] = member.row
            rows[index, COL_RADIUS] = member.radius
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
            self._inflated[key] = kernel_walls(self.scene, key)
        return self._inflated[key]

    def place(self, chair_id: Hashable, geometry: ChairGeometry, pose: Sequence[float],
              label: str | None = None) -> None:
        """A chair standing on the floor (parked), or a parked chair's new pose. Refused inside an obstacle.
        `label`: how reasons name it (default "chair <id>")."""
        if not self.settings.speed_shaping and geometry.comfort is not None:
            geometry = dataclasses.replace(geometry, comfort=None)
        pose3 = (float(pose[0]), float(pose[1]), float(pose[2]))
        member = self._members.get(chair_id)
        if member is not None and label is not None:
            member.label = label
        if member is not None and member.geometry == geometry:
            member.pose = pose3
            if member.trip is None or member.trip.phase is Phase.DONE:
                member.capsule = (pose3[0], pose3[1], pose3[0], pose3[1], 0.0)
            return
        if member is not None and member.trip is not None and member.trip.phase is not Phase.DONE:
            raise InvalidParameter("chair", f"chair {chair_id} is on a trip; its geometry cannot change now")
        self._members[chair_id] = Member(chair_id, geometry, self.gains, pose3,
                                          self._inflated_for(geometry.protective_radius))
        if label is not None:
            self._members[chair_id].label = label
        self._reindex()

    def set_link(self, chair_id: Hashable, lag_s: float, max_wheel_speed: float | None = None) -> None:
        """A chair whose commands take effect up to `lag_s` s after its pose was read (a remote chair's
        round trip): every tick's safety check, and the motion the other chairs keep clear of, cover
        dt + lag_s instead of dt; its speed profile still steps by dt, the time from one command to the next.
        `max_wheel_speed` (rad/s) slows it down below its own limit; None lifts that cap. A shaped chair
        takes the cap as a top speed of its centre point, r · max_wheel_speed (the same travel per command),
        which its profile levels off under: on the wheels the cap would fall and rise with the curvature
        and cut the profile with a jolt in every curve."""
        member = self._members[chair_id]
        if not (math.isfinite(lag_s) and lag_s >= 0.0):
            raise InvalidParameter("lag_s", f"must be a finite number ≥ 0, got {lag_s}")
        if max_wheel_speed is not None and not (math.isfinite(max_wheel_speed) and max_wheel_speed > 0.0):
            raise InvalidParameter("max_wheel_speed", f"must be a finite number > 0, got {max_wheel_speed}")
        member.lag_s = float(lag_s)
        geometry = member.geometry
        right, left = geometry.v_right_max, geometry.v_left_max
        if member.shaping:
            assert geometry.comfort is not None
            cruise = geometry.comfort.cruise_speed
            if max_wheel_speed is not None:
                cruise = min(cruise, max_wheel_speed * geometry.wheel_radius)
            member.params[kernels.P_CRUISE] = cruise
        elif max_wheel_speed is not None:
            right, left = min(right, max_wheel_speed), min(left, max_wheel_speed)
        member.params[kernels.P_VRMAX], member.params[kernels.P_VLMAX] = right, left

    def set_command_delay(self, chair_id: Hashable, delay_s: float) -> None:
        """How long after its pose was read a chair's command may be sent, s (the caller's own tick: reading
        every pose, this tick, sending every command). Meanwhile the chair goes on with the command it holds,
        for at most dt: its distance to other chairs, and the capsule they keep clear of, allow for that
        (`_link_slack`). Its own arcs stay dt long: the chair holds each command for dt from when it lands."""
        member = self._members[chair_id]
        if not (math.isfinite(delay_s) and delay_s >= 0.0):
            raise InvalidParameter("delay_s", f"must be a finite number ≥ 0, got {delay_s}")
        member.delay_s = float(delay_s)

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

    def trip_summary(self, chair_id: Hashable) -> TripSummary | None:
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
        if heading is not None:
            problem = self._parking_problem(member, (gx, gy), float(heading))
            if problem:
                return problem
        if waypoints is not None:
            points = np.asarray(waypoints, dtype=float).reshape(-1, 2)
            if points.shape[0] == 0 or not np.allclose(points[-1], (gx, gy)):
                points = np.vstack([points, [[gx, gy]]])
        else:
            points = np.array([[gx, gy]])  # routed at the trip's first tick, round the chairs standing then
        route = np.vstack([[[x, y]], points])
        lengths = polyline_lengths(route)
        self._starts += 1
        trip = FleetTrip(goal=(gx, gy), heading=None if heading is None else float(heading),
                     priority=(float(priority), now, self._starts), started_at=now,
                     max_move_s=math.inf if max_time is None else float(max_time),
                     tolerance=default_tolerance(member.geometry) if tolerance is None else float(tolerance),
                     route=route, lengths=lengths, stretches=self._stretches(member, route),
                     targets=np.ascontiguousarray(points), check_t=now, check_xy=(x, y),
                     planned=waypoints is not None or not self.routing, time_limit_given=max_time is not None,
                     start_xy=(x, y))
        member.trip = trip
        member.previous_speed = 0.0
        if waypoints is not None and trip.heading is not None and self.routing:
            way_in = self._with_approach(member, points)
            if way_in is not points:
                trip.targets = np.ascontiguousarray(way_in)
                trip.route = np.vstack([[[x, y]], way_in])
                trip.lengths = polyline_lengths(trip.route)
                trip.stretches = self._stretches(member, trip.route)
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
            late = member.lag_s + member.delay_s > 0.0
            if late or member.in_flight:
                member.slack = self._link_slack(member)
            commands[member.id] = command = self._tick_one(member)
            if late and (command.v_right != 0.0 or command.v_left != 0.0):
                xd, yd, yaw = kernels.velocity(0.0, command.v_right, command.v_left, member.params)
                member.in_flight.append((self.now, math.hypot(xd, yd), abs(yaw)))
        if include_idle:
            for member in self._order:
                if member.id not in commands:
                    commands[member.id] = self._idle_command(member)
        return commands

    def _link_slack(self, member: Member) -> float:
        """How far a late chair may be from the pose just read when its new command takes effect, m.

        The command lands up to lag = lag_s + delay_s after the read; until then the chair goes on with the
        commands still in flight (each held for dt once it lands). So it starts the new arc up to v·lag
        further on, and turned by up to ω·lag, which swings the new arc (at most v_max·(dt + lag) long) by
        that angle. Only commands sent within lag + dt of now can still move it: a chair that was standing
        starts exactly where it was read."""
        lag = member.lag_s + member.delay_s
        horizon = self.now - lag - self.dt
        member.in_flight = [entry for entry in member.in_flight if entry[0] > horizon]
        if not member.in_flight:
            return 0.0
        speed = max(entry[1] for entry in member.in_flight)
        yaw = max(entry[2] for entry in member.in_flight)
        # The chair's top speed under its wheel-speed caps (a link's cap scales it down), and a shaped chair's
        # under its profile's top speed (where a link's cap goes for it).
        P, geometry = member.params, member.geometry
        top: float = geometry.max_linear_speed * max(P[kernels.P_VRMAX], P[kernels.P_VLMAX]) / max(
            geometry.v_right_max, geometry.v_left_max)
        if member.shaping:
            top = min(top, P[kernels.P_CRUISE])
        return lag * (speed + yaw * top * (self.dt + lag))

    def _idle_command(self, member: Member) -> FleetCommand:
        """Zero for a chair without a running trip (its gaps are not worked out: nobody drives it)."""
        trip = member.trip
        return FleetCommand(member.id, 0.0, 0.0, member.phase, math.nan, 0.0, 0.0, math.nan, math.nan, 0, None,
                            None, member.pose, None if trip is None else trip.status,
                            None if trip is None else trip.reason)

    def _gaps(self, member: Member) -> tuple[float, float]:
        ob = member.inflated
        x, y, _ = member.pose
        gap = float(kernels.clearance(x, y, ob.ox, ob.oy, ob.R, ob.walls))
        if len(self._order) < 2:
            return gap, math.inf
        rows = self._rows
        gaps = np.hypot(rows[:, COL_X] - x, rows[:, COL_Y] - y) - rows[:, COL_RADIUS] - member.radius
        gaps[member.index] = math.inf
        return gap, float(gaps.min())

    def _near(self, member: Member) -> np.ndarray:
        """Indices of the other chairs that matter to `member` this tick: within INFLUENCE_M, or able to
        come within the pair margin before the next tick (both at top speed, with room to spare)."""
        rows = self._rows
        x, y, _ = member.pose
        reach = max(INFLUENCE_M, self.settings.pair_margin + 1.5 * (member.geometry.max_linear_speed
                                                                      + self._fastest) * (self.dt + member.lag_s)
                    + 0.2)
        # Distance to the nearer end of each capsule (a chair may be anywhere along it).
        to_start = np.hypot(rows[:, COL_CAP] - x, rows[:, COL_CAP + 1] - y)
        to_end = np.hypot(rows[:, COL_CAP + 2] - x, rows[:, COL_CAP + 3] - y)
        gaps = np.minimum(to_start, to_end) - rows[:, COL_CAP + 4] - rows[:, COL_RADIUS] - member.radius
        gaps[member.index] = math.inf
        return np.flatnonzero(gaps < reach)

    def _obstacles(self, member: Member) -> Obstacles:
        """Kernel arrays for one chair: the floor's obstacles and the nearby other chairs as disks
        (MO_ij), and those chairs' committed capsules."""
        ob = member.inflated
        near = self._near(member) if len(self._order) > 1 else np.empty(0, dtype=np.int64)
        member.near = near
        if near.size == 0:
            return (*ob.args(), kernels.NO_CAPS)
        rows = self._rows[near]
        R_chairs = rows[:, COL_RADIUS] + member.radius
        R = np.concatenate([ob.R, R_chairs])
        caps = np.empty((near.size, kernels.N_CAP_COLS))
        caps[:, :5] = rows[:, COL_CAP:COL_CAP + 5]
        caps[:, kernels.K_NEED] = R_chairs + self.settings.pair_margin + member.slack
        return (np.concatenate([ob.ox, rows[:, COL_X]]), np.concatenate([ob.oy, rows[:, COL_Y]]), R, R * R,
                np.concatenate([ob.beta, np.full(near.size, self.settings.beta_chair)]), ob.walls, caps)

    def _member_of_cap(self, member: Member, index: int) -> Member | None:
        """The chair behind row `index` of the capsules `_obstacles` last gave this member."""
        near = member.near
        if index < 0 or near is None or index >= near.size:
            return None
        return self._order[int(near[index])]

    def _tick_one(self, member: Member) -> FleetCommand:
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
                blocker = self._parked_blocker(member, trip.goal)
                if blocker is not None:
                    self._end(member, Status.REJECTED, blocked_by_reason(blocker))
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
        self._check_parking_order(member)
        if trip.phase is Phase.WAITING:
            self._check_wait_over(member)
        if trip.phase is Phase.TURNING or (trip.phase is Phase.WAITING and trip.resume == "turn"):
            return self._turn(member, gap, pair)
        if trip.phase is Phase.WAITING and trip.leg == "hold" and self._at_end_of_leg(member):
            self._watch_impediment(member, moved=False, limiter=None)
            return self._hold(member, gap, pair)

        # Drive by LbCS towards the active target.
        ox, oy, R, R2, beta, walls, caps = self._obstacles(member)
        self._end_leg_where_the_way_in_bends(trip)
        a, b, last, remaining = self._target(member)
        if last and trip.leg == "goal" and trip.heading is not None and trip.aimed == 0 and trip.turn_stop is None and (
                math.hypot(x - trip.goal[0], y - trip.goal[1]) <= 2.0 * member.geometry.eta + member.radius):
            self._aim_turn(member)
            a, b, last, remaining = self._target(member)
        settled = not member.shaping or bool(kernels.can_stop(member.motion, self.dt, member.params))
        if trip.braking_for is not trip.targets:
            trip.braking_left = None  # new targets (re-aimed, re-routed, a hold): approached afresh
        trip.braking_left, within = arrival_brake(trip.braking_left, last, math.hypot(x - a, y - b), trip.tolerance,
                                                  settled, remaining, float(member.motion[kernels.M_SPEED]), self.dt)
        trip.braking_for = None if trip.braking_left is None else trip.targets
        if last and trip.leg == "goal" and within and settled and trip.approach_stops:
            # Stopped where the way in starts: from here straight to the stop, facing it.
            trip.approach_stops.pop(0)
            trip.targets = np.array([self._run_up_stop(member)])
            trip.wp = 0
            a, b, last, remaining = self._target(member)
        elif last and trip.leg == "goal" and within and settled:
            if trip.heading is None:
                self._end(member, Status.ARRIVED, "")
                return self._hold(member, gap, pair)
            if self._aim_turn(member, at_rest=True):
                a, b = trip.targets[trip.wp]
            elif not self._turn_ends_on_goal(member) and self._reapproach(member):
                a, b, last, remaining = self._target(member)
            else:
                trip.phase = Phase.TURNING
                return self._turn(member, gap, pair)
        if last and trip.leg == "hold" and within and settled:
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
            x, y, theta, a, b, L, f, g, self.dt, self.dt + member.lag_s, member.params, ox, oy, R, R2, beta, walls,
            member.previous_speed, caps, member.motion,
            -remaining if trip.braking_left is None else -trip.braking_left,
            trip.follow_zones, min(gap, pair))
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
        member.capsule = (x, y, float(x1), float(y1), float(bulge) + member.slack)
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

    def _target(self, member: Member) -> tuple[float, float, bool, float]:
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
            trip.follow_zones = STOP_ZONE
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

    def _align(self, member: Member, a: float, b: float, L: float, f: float, g: float, obstacles: Obstacles,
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
            x, y, theta, heading, self.dt, self.dt + member.lag_s, params, ox, oy, R, R2, beta, walls,
            member.previous_speed,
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
        member.capsule = (x, y, float(x1), float(y1), float(bulge) + member.slack)
        trip.path_length += float(length) * self.dt / (self.dt + member.lag_s)
        trip.max_wheel_speed = max(trip.max_wheel_speed, abs(vr), abs(vl))
        return FleetCommand(member.id, float(vr), float(vl), trip.phase, float(L), float(l_dot), float(scale), gap,
                            pair, trip.wp, trip.waiting_for, trip.waiting_chair,
                            (float(x1), float(y1), float(normalize_angle(th1))))

    def _lyapunov(self, member: Member) -> tuple[float, float, float]:
        """L, f, g at the chair's pose for its active target (with the other chairs in it, as driving has)."""
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        a, b = trip.targets[min(trip.wp, trip.targets.shape[0] - 1)]
        ox, oy, R, R2, beta, walls, _ = self._obstacles(member)
        L, f, g, _, _ = kernels.evaluate(x, y, a, b, member.params[kernels.P_ALPHA], ox, oy, R, R2, beta, walls,
                                         x, y, 0.0)
        return float(L), float(f), float(g)

    def _hold(self, member: Member, gap: float, pair: float, L: float = math.nan) -> FleetCommand:
        trip = member.trip
        member.previous_speed = 0.0
        member.motion[:] = 0.0
        # A lagging chair goes on with its last commands until the zero lands.
        member.capsule = (member.pose[0], member.pose[1], member.pose[0], member.pose[1], member.slack)
        assert trip is not None
        if not math.isfinite(L):
            L = self._lyapunov(member)[0]
        return FleetCommand(member.id, 0.0, 0.0, trip.phase, L, 0.0, 0.0, gap, pair, trip.wp, trip.waiting_for,
                            trip.waiting_chair, member.pose, trip.status if trip.phase is Phase.DONE else None,
                            trip.reason if trip.phase is Phase.DONE else None)

    def _turn(self, member: Member, gap: float, pair: float) -> FleetCommand:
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
            x, y, theta, trip.heading, self.dt, self.dt + member.lag_s, member.params, ox, oy, R, R2, beta, walls,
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
        member.capsule = (x, y, float(x1), float(y1), float(bulge) + member.slack)
        trip.path_length += float(length) * self.dt / (self.dt + member.lag_s)  # the arc checked is longer
        trip.max_wheel_speed = max(trip.max_wheel_speed, abs(vr), abs(vl))
        # Not LbCS: the turn swings the centre point off the goal a little, so L may rise while it lasts.
        L, f, g = self._lyapunov(member)
        xd, yd, _ = kernels.velocity(theta, float(vr), float(vl), member.params)
        return FleetCommand(member.id, float(vr), float(vl), Phase.TURNING, L, float(f * xd + g * yd), float(scale),
                            gap, pair, trip.wp, trip.waiting_for, trip.waiting_chair,
                            (float(x1), float(y1), float(normalize_angle(th1))))

    def _at_end_of_leg(self, member: Member) -> bool:
        trip = member.trip
        assert trip is not None
        a, b = trip.targets[-1]
        return math.hypot(member.pose[0] - a, member.pose[1] - b) <= max(trip.tolerance, 0.5 * member.radius)

    def _end(self, member: Member, status: Status, reason: str) -> None:
        trip = member.trip
        assert trip is not None
        self._stop_waiting(member)
        self._release_claims(member)
        trip.phase = Phase.DONE
        trip.status = status
        trip.finished_at = self.now
        x, y, theta = member.pose
        off_goal = math.hypot(x - trip.goal[0], y - trip.goal[1])
        if status is Status.ARRIVED and trip.heading is not None and off_goal > BRAKE_RADII * trip.tolerance:
            # On the heading but not on the spot: not there (a rider is not at the table 0.5 m behind it).
            trip.status = status = Status.STALLED
            reason = (f"stalled {off_goal:.2f} m from the spot's point after turning onto its heading: no clear "
                      f"way in to turn onto it on the point")
        if status is Status.ARRIVED and not reason:
            reason = f"arrived {off_goal:.3g} from the goal after {self.now - trip.started_at:.4g} s"
            if trip.heading is not None:
                off = abs(float(normalize_angle(trip.heading - theta)))
                reason += f", facing {theta:.3g} rad ({math.degrees(off):.1f}° from the spot's heading)"
            if trip.waited_s > 0:
                reason += f"; waited {trip.waited_s:.3g} s for other chairs"
        trip.reason = reason + trip.reroute_note

    def _replan(self, member: Member, note: str | None) -> None:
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

    def _set_route(self, member: Member, points: np.ndarray) -> None:
        trip = member.trip
        assert trip is not None
        x, y, _ = member.pose
        if trip.first_route is None:
            # As routed, without the way in to a final turn: a live trip given it as its waypoints works that
            # out again (start_trip), round the chairs standing still then.
            trip.first_route = np.vstack([[[x, y]], points])
        points = self._with_approach(member, points)
        self._release_claims(member)
        trip.route = np.vstack([[[x, y]], points])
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

    def _route(self, member: Member, start: tuple[float, float], goal: tuple[float, float],
               also: np.ndarray | None = None, chairs: bool = True, only_parked: bool = False) -> np.ndarray:
        """Waypoints (goal last) round the floor's obstacles and every chair not driving (plus `also`);
        `chairs` False: round the floor's obstacles only; `only_parked`: round the chairs without a trip."""
        if not self.routing:
            return np.array([goal], dtype=float)
        extra = self._standing_disks(member, goal, chairs, only_parked)
        if also is not None and also.shape[0]:
            also = also.copy()
            also[:, 2] += max(0.0, self.settings.pair_margin - MARGINS[-1] * member.radius)
            extra = np.vstack([extra, also])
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

    def _standing_disks(self, member: Member, goal: tuple[float, float], chairs: bool = True,
                        only_parked: bool = False) -> np.ndarray:
        """Rows (x, y, r) of the chairs not driving (`only_parked`: those without a trip; none without
        `chairs`), a chair on the goal left out, as disks for routing round them."""
        standing = [(m.pose[0], m.pose[1], m.radius) for m in self._members.values()
                    if chairs and m is not member and not m.moving
                    and (not only_parked or m.trip is None or m.trip.phase is Phase.DONE)
                    and math.hypot(m.pose[0] - goal[0], m.pose[1] - goal[1]) > 1e-9]
        extra = np.array(standing, dtype=float).reshape(-1, 3)
        # Up to the pair margin: where it must, the router keeps only MARGINS[-1] r_w from a disk, and a route
        # passing another chair nearer than r_i + r_j + pair_margin is one the safety check will not let it drive
        # (it is held there for good, "driving", its time counted as traffic).
        extra[:, 2] += max(0.0, self.settings.pair_margin - MARGINS[-1] * member.radius)
        return extra

    def _stretches(self, member: Member, route: np.ndarray) -> list[Stretch]:
        if not self.routing:
            return []
        buffer = 2.0 * member.radius + self.settings.claim_margin
        return self.passages(member.radius).stretches(route, buffer=buffer, min_gap=2.0 * member.radius)


# ----- spots ---------------------------------------------------------------------------------------


def choose_spot(spots: Sequence[Sequence[float]] | Sequence[tuple[float, float, float | None]], radius: float,
                standing: np.ndarray, claimed: Sequence[int] = (),
                margin: float = FleetSettings.pair_margin) -> int | None:
    """The first spot, in the order listed, that no other trip has claimed and no chair stands on.

    `spots`: rows (x, y, ...), e.g. a destination's spot poses (x, y, θ or None); `standing`: other chairs as
    rows (x, y, protective radius). A spot is taken when a chair's disk is within `margin` of the disk a chair
    of `radius` would fill there. List a destination's spots farthest-from-the-door first, so that early
    arrivals do not block later ones.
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
