"""What the fleet coordinator knows of each chair on a floor and of its trip, and the settings it runs by.

`planner.fleet` drives the chairs; `planner.right_of_way` decides who waits for whom. Both read and
write the records here. Units: metres, seconds (of the chairs' clock), radians.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Hashable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from planner import kernels
from planner.model import ChairGeometry, Gains, InvalidParameter, Scene
from planner.simulation import Status, _Inflated, parameter_vector
from planner.traffic import Claim, Stretch

Pose = tuple[float, float, float]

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
    # Chairs with comfort limits drive speed-shaped; False: every chair at the paper's speeds.
    speed_shaping: bool = True
    # Chairs not on a trip never move (a simulation, a pre-flight): a trip that only they bar from its goal
    # ends at once, naming the chair in the way, instead of waiting for it to leave.
    parked_stay: bool = False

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


def kernel_walls(scene: Scene, radius: float) -> _Inflated:
    chair = ChairGeometry(wheelbase=1.0, wheel_radius=1.0, eta=1.0, max_wheel_speed=1.0)
    inflated = _Inflated.of(scene, chair)
    # _Inflated inflates by the chair's r_w; redo it for `radius`.
    R = scene.radius + radius
    walls = inflated.walls.copy()
    walls[:, kernels.W_R] = scene.walls[:, 4] / 2 + radius
    walls[:, kernels.W_R2] = walls[:, kernels.W_R] ** 2
    return _Inflated(scene.x, scene.y, R, R * R, scene.beta, walls)


@dataclass
class FleetTrip:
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
    resume: str | None = None  # what ends the wait: "claim", "passed", "retry", "turn", "follow", "arrived"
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
    next_order_check: float = 0.0  # when next to ask whether parking at the goal would shut another chair in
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
    # The way in to a final turn (Fleet._with_approach): where the chair stops to turn onto the run-up's line
    # (none when it comes in along it), and the stop, where the turn onto the heading ends on the goal.
    approach_stops: list[tuple[float, float]] = field(default_factory=list)
    turn_stop: tuple[float, float] | None = None
    reapproaches: int = 0  # times it drove off to come in again (Fleet._reapproach)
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
    # Speed shaping on noisy poses (simulation.arrival_brake): the distance (m) the chair brakes for since a pose
    # was read within its arrival radius before it could stop (None: not braking), and the targets it was read
    # for (new targets end the brake).
    braking_left: float | None = None
    braking_for: np.ndarray | None = None

    def count_as_traffic(self, dt: float) -> None:
        """A tick another chair held up: its time counts against the traffic wait limit, not the driving
        budget."""
        self.moved_s -= dt
        self.waited_s += dt


# Speed shaping's zones for a leg without a route: the stop at its end (s is minus the distance left).
STOP_ZONE = np.array([[0.0, math.inf, 0.0]])

# Columns of the fleet's per-chair arrays.
COL_X, COL_Y, COL_RADIUS, COL_CAP = 0, 1, 2, 3
ROW_SIZE = 8
#: Other chairs farther than this (gap between disks, m) are left out of a chair's L and of its safety
#: check for the tick — unless they could come that close within it (then they are in).
INFLUENCE_M = 1.5
#: Chairs that have moved less than this many r_w are where they were.
SAME_PLACE_RADII = 0.1
#: Two chairs this close (m) in their distances to a narrow stretch they share are level with each other.
LEVEL_M = 0.1


class Member:
    """A chair on the floor: its geometry, kernel parameters, pose and committed motion."""

    def __init__(self, chair_id: Hashable, geometry: ChairGeometry, gains: Gains, pose: Pose,
                 inflated: _Inflated) -> None:
        self.id = chair_id
        self.label = f"chair {chair_id}"  # how reasons name it
        self.geometry = geometry
        self.radius = geometry.protective_radius
        self.params = parameter_vector(geometry, gains)
        self.inflated = inflated
        # Its row of the fleet's arrays (x, y, r_w, capsule x0, y0, x1, y1, reach): set by Fleet._reindex.
        self.row = np.zeros(ROW_SIZE)
        self.index = -1
        self.pose = pose
        # The committed capsule: from (x0, y0) to (x1, y1), the chair's disk straying `reach` from it.
        self.capsule = (pose[0], pose[1], pose[0], pose[1], 0.0)
        self.trip: FleetTrip | None = None
        self.previous_speed = 0.0
        self.shaping = geometry.comfort is not None
        self.motion = np.zeros(kernels.N_MOTION)  # speed shaping's state: speed, acceleration, yaw rate
        # How long after its pose was read a command may take effect (a bridged chair's link), s: the
        # safety check of each tick covers the period plus this.
        self.lag_s = 0.0
        # How long after its pose was read its command may be sent (the caller's tick), s: only the distance
        # to other chairs allows for it (Fleet.set_command_delay).
        self.delay_s = 0.0
        # Commands that may still be moving the chair after its next pose is read (a link's lag): (chair
        # time sent, centre-point speed m/s, yaw rate rad/s). Only kept while lag_s + delay_s > 0.
        self.in_flight: list[tuple[float, float, float]] = []
        # How far the chair may be, this tick, from where the pose read says it is by the time its command
        # takes effect, m (link_slack): added to its checked distance from other chairs and to the reach
        # of the capsule they keep clear of.
        self.slack = 0.0
        # The other chairs `Fleet._obstacles` last gave its kernels, by index (None before its first tick): row k
        # of those capsules is chair near[k].
        self.near: np.ndarray | None = None

    @property
    def pose(self) -> Pose:
        return self._pose

    @pose.setter
    def pose(self, value: Pose) -> None:
        self._pose = value
        self.row[COL_X], self.row[COL_Y] = value[0], value[1]

    @property
    def capsule(self) -> tuple[float, float, float, float, float]:
        return self._capsule

    @capsule.setter
    def capsule(self, value: tuple[float, float, float, float, float]) -> None:
        self._capsule = value
        self.row[COL_CAP:COL_CAP + 5] = value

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


def distance_to_line(point: np.ndarray, line: np.ndarray) -> float:
    """The shortest distance from `point` to the polyline `line` (rows x, y; one row: a point), m."""
    line = np.asarray(line, dtype=float).reshape(-1, 2)
    if line.shape[0] == 1:
        return float(math.hypot(point[0] - line[0, 0], point[1] - line[0, 1]))
    best = math.inf
    for a, b in itertools.pairwise(line):
        best = min(best, math.sqrt(kernels._point_segment_distance2(point[0], point[1], a[0], a[1], b[0] - a[0],
                                                                     b[1] - a[1])))
    return best
