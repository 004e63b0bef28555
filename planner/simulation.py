"""Simulation runs, batches and live control ticks on top of the compiled kernels."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

import numpy as np

from planner import kernels
from planner.following import polyline, route_keep_clear, route_zones
from planner.model import ChairGeometry, ComfortLimits, Gains, InvalidParameter, Scene
from planner.routing import NoRoute, Route, Router
from planner.shaping import NO_ZONES

Mode = Literal["paper", "sampled"]
MODES: tuple[str, ...] = ("paper", "sampled")

#: Default control period of `sampled` mode (20 Hz), s.
DEFAULT_DT = 0.05
# Yaw deceleration a turn in place brakes at towards its heading, rad/s²: a quarter turn takes ~1.8 s
# and a late command overshoots by little (see kernels.turn_tick).
TURN_YAW_DECEL = 1.0
#: A chair that braked to rest after a pose read within its arrival radius has arrived if the pose read at rest is
#: within this many arrival radii (the brake from a creep carries it at most about one radius on).
BRAKE_RADII = 2.0


def arrival_brake(braking_left: float | None, at_end: bool, distance: float, tolerance: float, settled: bool,
                  remaining: float, speed: float, dt: float) -> tuple[float | None, bool]:
    """Arrival of a speed-shaped chair on noisy poses (Fleet and Controller): once a pose is read within the
    arrival radius while the chair cannot stop yet (`settled` False), its profile brakes for the distance left
    then (`remaining`, m), counted down by its own speed (m/s) over each tick `dt`, not for the distance each
    reading gives (on either side of the goal, so that the approach never settled); at rest it is judged on
    BRAKE_RADII arrival radii. `braking_left`: that distance, or None while not braking; `at_end`: the target is
    its leg's end; `distance` to it, m. Returns (`braking_left` from now on, whether the chair is within its
    arrival radius this tick)."""
    if braking_left is not None:
        if settled:  # braked to rest: judged on a radius widened by what the brake may have carried it
            return None, at_end and distance <= BRAKE_RADII * tolerance
        return max(0.0, braking_left - speed * dt), at_end and distance <= tolerance
    within = at_end and distance <= tolerance
    return (remaining if within and not settled else None), within


class Status(StrEnum):
    ARRIVED = "arrived"
    STALLED = "stalled"
    TIMEOUT = "timeout"
    REJECTED = "rejected"


def normalize_angle(theta: float | np.ndarray) -> float | np.ndarray:
    """Wrap to (−π, π]."""
    wrapped = np.pi - np.mod(np.pi - np.asarray(theta, dtype=float), 2.0 * np.pi)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def default_tolerance(chair: ChairGeometry) -> float:
    """Arrival radius: 5 % of the protective radius (2.7 cm for a 0.55 m chair, 0.28 in Example 1)."""
    return 0.05 * chair.protective_radius


def default_max_time(chair: ChairGeometry, start: Sequence[float], goal: Sequence[float]) -> float:
    """Simulated-time limit: twenty times the straight-line time at top speed, plus manoeuvring room."""
    distance = math.hypot(goal[0] - start[0], goal[1] - start[1])
    return 20.0 * (distance + 10.0 * chair.protective_radius) / chair.max_linear_speed


def default_max_steps(max_time: float, dt: float) -> int:
    """Step budget: four times the steps of an unrefined run, so refinement cannot loop unbounded."""
    return int(min(4.0 * max_time / dt + 1000.0, 2.0**62))


def stall_parameters(chair: ChairGeometry) -> tuple[float, float]:
    """(window s, distance m): stalled = moved less than a quarter of r_w in the time top speed
    would cover twenty r_w."""
    radius = chair.protective_radius
    return 20.0 * radius / chair.max_linear_speed, 0.25 * radius


def parameter_vector(chair: ChairGeometry, gains: Gains) -> np.ndarray:
    params = np.empty(kernels.N_PARAMS)
    params[kernels.P_ALPHA] = gains.alpha
    params[kernels.P_CHI] = gains.chi
    params[kernels.P_S] = chair.wheelbase
    params[kernels.P_R] = chair.wheel_radius
    params[kernels.P_ETA] = chair.eta
    params[kernels.P_VRMAX] = chair.v_right_max
    params[kernels.P_VLMAX] = chair.v_left_max
    params[kernels.P_AMAX] = math.inf if chair.max_wheel_accel is None else chair.max_wheel_accel
    params[kernels.P_TURN_DECEL] = TURN_YAW_DECEL
    comfort = chair.comfort
    params[kernels.P_SHAPE] = 0.0 if comfort is None else 1.0
    comfort = ComfortLimits() if comfort is None else comfort
    params[kernels.P_CRUISE] = comfort.cruise_speed
    params[kernels.P_ACCEL] = comfort.max_accel
    params[kernels.P_DECEL] = comfort.max_decel
    params[kernels.P_JERK] = comfort.max_jerk
    params[kernels.P_YAW] = comfort.max_yaw_rate
    params[kernels.P_YAW_ACC] = comfort.max_yaw_accel
    params[kernels.P_LAT] = comfort.max_lateral_accel
    params[kernels.P_SLOW] = comfort.slow_speed
    params[kernels.P_SLOW_GAP] = comfort.slow_clearance
    params[kernels.P_LOOKAHEAD] = comfort.lookahead
    return params


@dataclass(frozen=True)
class _Inflated:
    """Scene arrays as the kernels take them: radii inflated by the chair's r_w (eq. 12)."""

    ox: np.ndarray
    oy: np.ndarray
    R: np.ndarray
    R2: np.ndarray
    beta: np.ndarray
    walls: np.ndarray  # rows in the kernels' W_* layout

    @classmethod
    def of(cls, scene: Scene, chair: ChairGeometry) -> _Inflated:
        R = scene.radius + chair.protective_radius
        source = scene.walls
        walls = np.empty((source.shape[0], kernels.N_WALL_COLS))
        walls[:, kernels.W_X1] = source[:, 0]
        walls[:, kernels.W_Y1] = source[:, 1]
        walls[:, kernels.W_DX] = source[:, 2] - source[:, 0]
        walls[:, kernels.W_DY] = source[:, 3] - source[:, 1]
        length2 = walls[:, kernels.W_DX] ** 2 + walls[:, kernels.W_DY] ** 2
        # A zero-length wall is a disk: 1/|d|² = 0 keeps its closest point at its start.
        walls[:, kernels.W_INV_LEN2] = np.divide(1.0, length2, out=np.zeros_like(length2), where=length2 > 0)
        walls[:, kernels.W_R] = source[:, 4] / 2 + chair.protective_radius
        walls[:, kernels.W_R2] = walls[:, kernels.W_R] ** 2
        walls[:, kernels.W_BETA] = source[:, 5]
        return cls(scene.x, scene.y, R, R * R, scene.beta, np.ascontiguousarray(walls))

    def args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(ox, oy, R, R2, beta, walls), in the order the kernels take them."""
        return self.ox, self.oy, self.R, self.R2, self.beta, self.walls


def _finite_tuple(name: str, values: Sequence[float], length: int) -> tuple[float, ...]:
    try:
        numbers = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise InvalidParameter(name, f"must be {length} numbers") from None
    if len(numbers) != length:
        raise InvalidParameter(name, f"must be {length} numbers, got {len(numbers)}")
    if not all(math.isfinite(v) for v in numbers):
        raise InvalidParameter(name, f"must be finite, got {numbers}")
    return numbers


def check_trip(scene: Scene, chair: ChairGeometry, start: Sequence[float], goal: Sequence[float]) -> str | None:
    """Why a trip from `start` (x, y, θ) to `goal` (x, y) must not begin, or None if it may."""
    try:
        sx, sy, _ = _finite_tuple("start", start, 3)
        gx, gy = _finite_tuple("goal", goal, 2)
    except InvalidParameter as error:
        return str(error)
    radius = chair.protective_radius
    for what, px, py in (("start", sx, sy), ("goal", gx, gy)):
        if scene.count == 0:
            continue
        gaps = scene.clearances(px, py, radius)
        k = int(np.argmin(gaps))
        if gaps[k] <= 0.0:
            label = scene.label(k)
            return (f"{what} ({px:g}, {py:g}) is inside {label} inflated by the chair's protective radius "
                    f"{radius:.3g} (overlap {-gaps[k]:.3g})")
    return None


@dataclass(frozen=True)
class Trace:
    """One row per recorded step (paper) or tick (sampled); v_right, v_left and L_dot are the command
    applied from that state on."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v_right: np.ndarray
    v_left: np.ndarray
    L: np.ndarray
    L_dot: np.ndarray
    waypoint: np.ndarray  # index of the route target being driven to (L is built on it); 0 without a route
    # L at the end of the step for the step's own target (≤ L); it differs from the next row's L where the
    # target moved on (a waypoint switch, or the moving target of speed shaping).
    L_next: np.ndarray = field(default_factory=lambda: np.empty(0))
    # 1 where speed shaping's comfort limits gave way to a safety check or hard cap on that row's command.
    overridden: np.ndarray = field(default_factory=lambda: np.empty(0))

    COLUMNS = ("t", "x", "y", "theta", "v_right", "v_left", "L", "L_dot")

    @classmethod
    def from_array(cls, rows: np.ndarray) -> Trace:
        columns = [np.ascontiguousarray(rows[:, i]) for i in range(kernels.N_COLS)]
        columns[kernels.C_TH] = np.asarray(normalize_angle(columns[kernels.C_TH]), dtype=float).reshape(-1)
        columns[kernels.C_WP] = columns[kernels.C_WP].astype(np.int64)
        return cls(*columns)

    def speed(self, chair: ChairGeometry) -> np.ndarray:
        """The centre point's speed under each row's command, m/s."""
        v = 0.5 * chair.wheel_radius * (self.v_right + self.v_left)
        omega = chair.wheel_radius * (self.v_right - self.v_left) / chair.wheelbase
        speed: np.ndarray = np.hypot(v, chair.eta * omega)
        return speed

    def yaw_rate(self, chair: ChairGeometry) -> np.ndarray:
        """θ̇ under each row's command, rad/s."""
        yaw_rate: np.ndarray = chair.wheel_radius * (self.v_right - self.v_left) / chair.wheelbase
        return yaw_rate

    @classmethod
    def concatenate(cls, first: Trace, second: Trace) -> Trace:
        """`second` continues `first` from its last row (which it repeats)."""
        if not len(first):
            return second
        rows = first.as_array(all_columns=True)
        more = second.as_array(all_columns=True)[1:]
        return cls.from_array(np.vstack([rows[:-1], second.as_array(all_columns=True)[:1], more]))

    @classmethod
    def empty(cls) -> Trace:
        return cls.from_array(np.empty((0, kernels.N_COLS)))

    def __len__(self) -> int:
        return int(self.t.size)

    def as_array(self, all_columns: bool = False) -> np.ndarray:
        names = (*self.COLUMNS, "waypoint", "L_next", "overridden") if all_columns else self.COLUMNS
        if all_columns and self.L_next.size != self.t.size:  # built without them: L, and no overrides
            return np.column_stack([np.asarray(getattr(self, name), dtype=float) for name in names[:-2]]
                                   + [np.asarray(self.L, dtype=float), np.zeros(self.t.size)])
        return np.column_stack([np.asarray(getattr(self, name), dtype=float) for name in names])


@dataclass(frozen=True)
class ComfortStats:
    """How the ride felt, over a whole run (the final stop included): the centre point's largest
    acceleration and deceleration m/s², |jerk| m/s³, |yaw rate| rad/s and |yaw acceleration| rad/s²; ticks where speed
    shaping could not keep every comfort limit (a safety check or hard cap overrode it); driving ticks
    with a wheel turning backwards (turns in place aside)."""

    max_accel: float
    max_decel: float
    max_jerk: float
    max_yaw_rate: float
    max_yaw_accel: float
    overridden_ticks: int
    backwards_ticks: int

    @classmethod
    def of(cls, stats: np.ndarray) -> ComfortStats:
        return cls(float(stats[kernels.S_ACCEL]), float(stats[kernels.S_DECEL]), float(stats[kernels.S_JERK]),
                   float(stats[kernels.S_YAW]), float(stats[kernels.S_YAW_ACC]), int(stats[kernels.S_UNMET]),
                   int(stats[kernels.S_BACKWARDS]))

    def merged(self, other: ComfortStats) -> ComfortStats:
        """The two legs of a re-routed run as one."""
        return ComfortStats(max(self.max_accel, other.max_accel), max(self.max_decel, other.max_decel),
                            max(self.max_jerk, other.max_jerk), max(self.max_yaw_rate, other.max_yaw_rate),
                            max(self.max_yaw_accel, other.max_yaw_accel),
                            self.overridden_ticks + other.overridden_ticks,
                            self.backwards_ticks + other.backwards_ticks)

    def within(self, limits: ComfortLimits, slack: float = 1e-6) -> bool:
        """Every limit kept on every tick."""
        return (self.max_accel <= limits.max_accel + slack and self.max_decel <= limits.max_decel + slack
                and self.max_jerk <= limits.max_jerk + slack and self.max_yaw_rate <= limits.max_yaw_rate + slack
                and self.max_yaw_accel <= limits.max_yaw_accel + slack and self.overridden_ticks == 0
                and self.backwards_ticks == 0)


@dataclass(frozen=True)
class SimulationResult:
    status: Status
    reason: str
    time_s: float
    path_length: float
    min_clearance: float
    max_wheel_speed: float
    max_wheel_accel: float
    steps: int
    L_start: float
    L_end: float
    final_pose: tuple[float, float, float]
    adjusted_steps: int = 0
    trace: Trace = field(default_factory=Trace.empty, repr=False)
    # Route targets, goal last (after a re-route: the first plan's, then the second's; trace.waypoint indexes it).
    waypoints: np.ndarray = field(default_factory=lambda: np.empty((0, 2)), repr=False)
    reroutes: int = 0
    comfort: ComfortStats | None = None  # with speed shaping on

    @property
    def arrived(self) -> bool:
        return self.status is Status.ARRIVED

    def summary(self) -> dict[str, object]:
        """The CLI's --json object (non-finite numbers become None so the JSON stays valid)."""

        def number(value: float) -> float | None:
            return float(value) if math.isfinite(value) else None

        return {
            "status": self.status.value,
            "reason": self.reason,
            "time_s": number(self.time_s),
            "path_length": number(self.path_length),
            "min_clearance": number(self.min_clearance),
            "max_wheel_speed": number(self.max_wheel_speed),
            "max_wheel_accel": number(self.max_wheel_accel),
            "steps": int(self.steps),
            "L_start": number(self.L_start),
            "L_end": number(self.L_end),
            **({} if self.comfort is None else {"comfort": {
                key: (number(value) if isinstance(value, float) else value)
                for key, value in self.comfort.__dict__.items()}}),
        }


def _rejected(reason: str) -> SimulationResult:
    nan = math.nan
    return SimulationResult(Status.REJECTED, reason, 0.0, 0.0, nan, 0.0, 0.0, 0, nan, nan, (nan, nan, nan))


def _reason(outcome: int, mode: str, t: float, x: float, y: float, goal: Sequence[float],
            adjusted: int, window: float, tolerance: float) -> tuple[Status, str]:
    distance = math.hypot(x - goal[0], y - goal[1])
    where = f"({x:.4g}, {y:.4g}), {distance:.4g} from the goal"
    adjusted_note = ""
    if adjusted:
        what = "steps refined" if mode == "paper" else "ticks scaled down"
        adjusted_note = f"; {adjusted} {what} to keep clearance and a decreasing L"
    if outcome == kernels.ARRIVED:
        return Status.ARRIVED, f"arrived within {tolerance:.3g} of the goal after {t:.4g} s{adjusted_note}"
    if outcome == kernels.STALLED:
        return Status.STALLED, (f"stalled at {where}: no progress for {window:.3g} s "
                                f"(a local minimum of the Lyapunov function){adjusted_note}")
    if outcome == kernels.BLOCKED:
        return Status.STALLED, (f"stalled at {where}: no command keeps clearance and decreases L "
                                f"(stopped before a step that would touch an obstacle){adjusted_note}")
    if outcome == kernels.TIMEOUT:
        return Status.TIMEOUT, f"timeout after {t:.4g} s at {where}{adjusted_note}"
    if outcome == kernels.STEP_LIMIT:
        return Status.TIMEOUT, (f"step budget used up after {t:.4g} s at {where}: steps refined so far that "
                                f"time hardly advances{adjusted_note}")
    return Status.STALLED, f"non-finite state at {where}"


def _route_for(scene: Scene, chair: ChairGeometry, start: Sequence[float], goal: Sequence[float],
               router: Router | None, shaped: bool) -> Route:
    if router is None:
        router = Router(scene, chair.protective_radius)
    elif not math.isclose(router.radius, chair.protective_radius):
        raise InvalidParameter("router", "was built for another chair size")
    return router.route(start[:2], goal, keep_clear=route_keep_clear(chair.comfort) if shaped else 0.0)


def simulate(
    scene: Scene,
    chair: ChairGeometry,
    gains: Gains,
    start: Sequence[float],
    goal: Sequence[float],
    *,
    mode: Mode = "sampled",
    dt: float = DEFAULT_DT,
    tolerance: float | None = None,
    max_time: float | None = None,
    record: bool = True,
    route: bool = False,
    router: Router | None = None,
    waypoints: np.ndarray | Sequence[Sequence[float]] | None = None,
    switch_radius: float | None = None,
) -> SimulationResult:
    """Drive the chair from `start` (x, y, θ) to `goal` (x, y); every run ends with a status and reason.

    `paper`: eqs 6 + 20 integrated by RK4 with step `dt` (refined where needed to keep the
    invariants). `sampled`: the controller at period `dt`, wheel speeds held, exact arcs.
    `route`: first plan waypoints through free space (`router`, if given, is reused — build one per
    floor plan and chair size); no route → `rejected` with the reason; a stall on the way triggers one
    re-route from where the chair stopped. `waypoints` drives through given points instead. The chair
    moves on from a waypoint within `switch_radius` (default r_w) once the next is in plain sight.
    """
    if mode not in MODES:
        return _rejected(f"mode: must be one of {', '.join(MODES)}, got {mode!r}")
    for name, value in (("dt", dt), ("tolerance", tolerance), ("max_time", max_time),
                        ("switch_radius", switch_radius)):
        if value is not None and not (math.isfinite(value) and value > 0):
            return _rejected(f"{name}: must be a finite number > 0, got {value}")
    problem = check_trip(scene, chair, start, goal)
    if problem is not None:
        return _rejected(problem)
    sx, sy, sth = (float(v) for v in start)
    gx, gy = (float(v) for v in goal)
    shaped = mode == "sampled" and chair.comfort is not None
    if waypoints is not None:
        points = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        if points.shape[0] and np.allclose(points[-1], (gx, gy)):
            points = points[:-1]  # a route's waypoints end at the goal already
        targets = np.vstack([points, [[gx, gy]]])
        if not np.all(np.isfinite(targets)):
            return _rejected("waypoints: must be finite")
    elif route:
        try:
            targets = _route_for(scene, chair, (sx, sy), (gx, gy), router, shaped).waypoints
        except NoRoute as error:
            return _rejected(error.reason)
    else:
        targets = np.array([[gx, gy]])
    tolerance = default_tolerance(chair) if tolerance is None else float(tolerance)
    path_estimate = float(np.sum(np.hypot(*np.diff(np.vstack([[sx, sy], targets]), axis=0).T)))
    if max_time is None:
        max_time = default_max_time(chair, (sx, sy), (sx + path_estimate, sy))
    window, distance = stall_parameters(chair)
    inflated = _Inflated.of(scene, chair)
    params = parameter_vector(chair, gains)
    switch = chair.protective_radius if switch_radius is None else float(switch_radius)

    def leg(pose: tuple[float, float, float], legs: np.ndarray, time_left: float) -> kernels.RunResult:
        legs = np.ascontiguousarray(legs)
        zones = NO_ZONES
        if shaped and chair.comfort is not None and legs.shape[0] > 1:
            points, cum = polyline(pose[:2], legs)
            zones = route_zones(points, cum, chair.comfort, inflated.ox, inflated.oy, inflated.R, inflated.walls)
        return kernels.run(pose[0], pose[1], pose[2], legs, switch, params, *inflated.args(),
                           mode == "sampled", float(dt), tolerance, time_left, window, distance,
                           default_max_steps(time_left, dt), record, zones)

    (outcome, t, steps, adjusted, path, min_clear, max_speed, max_accel, L0, L1, x, y, th, _, stats, rows) = leg(
        (sx, sy, sth), targets, max_time)
    comfort = ComfortStats.of(stats) if shaped else None
    trace = Trace.from_array(rows) if record else Trace.empty()
    reroutes = 0
    reroute_note = ""
    if route and waypoints is None and outcome in (kernels.STALLED, kernels.BLOCKED) and t < max_time:
        # One fresh route from where the chair stopped, before giving up.
        reroutes = 1
        try:
            fresh = _route_for(scene, chair, (x, y), (gx, gy), router, shaped).waypoints
        except NoRoute as error:
            reroute_note = f"; re-route from there failed: {error.reason}"
        else:
            (outcome, t2, steps2, adjusted2, path2, clear2, speed2, accel2, _, L1, x, y, th, _, stats2,
             rows2) = leg((x, y, th), fresh, max_time - t)
            if comfort is not None:
                comfort = comfort.merged(ComfortStats.of(stats2))
            if record:
                # Times and waypoint indices continue those of the first plan: result.waypoints holds both.
                rows2[:, kernels.C_T] += t
                rows2[:, kernels.C_WP] += targets.shape[0]
                trace = Trace.concatenate(trace, Trace.from_array(rows2))
            targets = np.vstack([targets, fresh])
            t, steps, adjusted, path = t + t2, steps + steps2, adjusted + adjusted2, path + path2
            min_clear, max_speed, max_accel = min(min_clear, clear2), max(max_speed, speed2), max(max_accel, accel2)
            reroute_note = "; re-routed once after a stall"
    status, reason = _reason(outcome, mode, t, x, y, (gx, gy), adjusted, window, tolerance)
    return SimulationResult(
        status, reason + reroute_note, float(t), float(path), float(min_clear), float(max_speed), float(max_accel),
        int(steps), float(L0), float(L1), (float(x), float(y), float(normalize_angle(th))), int(adjusted),
        trace, targets, reroutes, comfort,
    )


@dataclass(frozen=True)
class BatchResult:
    """Outcomes of many runs; arrays of length N. `status` holds Status values as strings."""

    status: np.ndarray
    time_s: np.ndarray
    steps: np.ndarray
    path_length: np.ndarray
    min_clearance: np.ndarray
    max_wheel_speed: np.ndarray
    max_wheel_accel: np.ndarray
    L_start: np.ndarray
    L_end: np.ndarray
    final_poses: np.ndarray
    comfort: list[ComfortStats | None] | None = None  # per row, with speed shaping on (None: rejected)


_OUTCOME_STATUS = {
    kernels.ARRIVED: Status.ARRIVED.value,
    kernels.STALLED: Status.STALLED.value,
    kernels.BLOCKED: Status.STALLED.value,
    kernels.TIMEOUT: Status.TIMEOUT.value,
    kernels.STEP_LIMIT: Status.TIMEOUT.value,
    kernels.NONFINITE: Status.STALLED.value,
}


def simulate_batch(
    scene: Scene,
    chair: ChairGeometry,
    gains: Gains,
    starts: np.ndarray,
    goals: np.ndarray,
    *,
    mode: Mode = "sampled",
    dt: float = DEFAULT_DT,
    tolerance: float | None = None,
    max_time: float | None = None,
) -> BatchResult:
    """Many chairs or initial conditions at once: `starts` (N, 3), `goals` (N, 2) or one (2,).

    Rows whose start or goal is inside an inflated obstacle come back `rejected` without running.
    """
    if mode not in MODES:
        raise InvalidParameter("mode", f"must be one of {', '.join(MODES)}, got {mode!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise InvalidParameter("dt", f"must be a finite number > 0, got {dt}")
    starts = np.ascontiguousarray(np.asarray(starts, dtype=float).reshape(-1, 3))
    goals = np.ascontiguousarray(np.broadcast_to(np.asarray(goals, dtype=float), (starts.shape[0], 2)))
    rejected = np.array([check_trip(scene, chair, s, g) is not None for s, g in zip(starts, goals, strict=True)],
                        dtype=bool)
    tolerance = default_tolerance(chair) if tolerance is None else float(tolerance)
    limits = np.array([default_max_time(chair, s, g) if max_time is None else float(max_time)
                       for s, g in zip(starts, goals, strict=True)])
    window, distance = stall_parameters(chair)
    inflated = _Inflated.of(scene, chair)
    run_rows = np.flatnonzero(~rejected)
    out = np.full((starts.shape[0], 13 + kernels.N_STATS), np.nan)
    if run_rows.size:
        out[run_rows] = kernels.run_batch(
            starts[run_rows], goals[run_rows], parameter_vector(chair, gains), *inflated.args(),
            mode == "sampled", float(dt), tolerance, limits[run_rows], window, distance,
            np.array([default_max_steps(limit, dt) for limit in limits[run_rows]], dtype=np.int64))
    status = np.array([Status.REJECTED.value if rejected[i] else _OUTCOME_STATUS[int(out[i, 0])]
                       for i in range(starts.shape[0])], dtype=object)
    comfort = None
    if mode == "sampled" and chair.comfort is not None:
        comfort = [None if rejected[i] else ComfortStats.of(out[i, 13:]) for i in range(starts.shape[0])]
    return BatchResult(status, out[:, 1], np.nan_to_num(out[:, 2]).astype(np.int64), out[:, 4], out[:, 5],
                       out[:, 6], out[:, 7], out[:, 8], out[:, 9], out[:, 10:13], comfort)


def advance_pose(chair: ChairGeometry, pose: Sequence[float], v_right: float, v_left: float,
                 duration: float) -> tuple[float, float, float]:
    """Where constant wheel speeds (rad/s) take the chair in `duration` s: exact arc of eq. 6."""
    x, y, theta = (float(v) for v in pose)
    params = parameter_vector(chair, Gains())
    x1, y1, th1, _, _ = kernels.arc(x, y, theta, float(v_right), float(v_left), float(duration), params)
    return float(x1), float(y1), float(normalize_angle(th1))


@dataclass(frozen=True)
class Command:
    """One control period's decision for a live chair."""

    v_right: float  # rad/s, hold for the period
    v_left: float  # rad/s
    L: float  # Lyapunov function at the pose read
    L_dot: float  # dL/dt of this command at that pose (≤ 0)
    scale: float  # 1, or less when the safety check shortened the command
    clearance: float  # gap between chair disk and nearest obstacle disk at the pose read, m
    distance_to_goal: float  # m
    arrived: bool  # within tolerance: speeds are zero
    blocked: bool  # no command keeps clearance and decreases L: speeds are zero
    predicted_pose: tuple[float, float, float]  # where the command takes the chair after the period


class Controller:
    """The sampled controller for a live chair: call `command` once per control period `dt`.

    With `waypoints` (a route's intermediate points), it drives to each in turn and the goal last,
    switching as `simulate` does; it keeps which waypoint is active between calls.
    """

    def __init__(self, scene: Scene, chair: ChairGeometry, gains: Gains, goal: Sequence[float],
                 dt: float = DEFAULT_DT, tolerance: float | None = None,
                 waypoints: np.ndarray | Sequence[Sequence[float]] | None = None,
                 switch_radius: float | None = None) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise InvalidParameter("dt", f"must be a finite number > 0, got {dt}")
        self.goal = _finite_tuple("goal", goal, 2)
        self.chair = chair
        self.dt = float(dt)
        self.tolerance = default_tolerance(chair) if tolerance is None else float(tolerance)
        self.switch_radius = chair.protective_radius if switch_radius is None else float(switch_radius)
        self._params = parameter_vector(chair, gains)
        self._inflated = _Inflated.of(scene, chair)
        self._previous_speed = 0.0  # the chair is taken to be at rest before the first command
        self._motion = np.zeros(kernels.N_MOTION)  # speed shaping's state (with chair.comfort)
        self._goal_zone = np.array([[0.0, math.inf, 0.0]])
        # Speed shaping: the distance left (m) when a pose was first read within the tolerance but the chair could
        # not stop yet, counted down by its own speed; None until then. Its profile brakes for that, not for the
        # distance a noisy pose reads each tick (as Fleet does: FleetTrip.braking_for).
        self._braking_left: float | None = None
        self.set_route(waypoints)

    def set_route(self, waypoints: np.ndarray | Sequence[Sequence[float]] | None) -> None:
        """Drive through `waypoints` (then the goal) from now on: a new route, e.g. after a stall."""
        points = np.empty((0, 2)) if waypoints is None else np.asarray(waypoints, dtype=float).reshape(-1, 2)
        # A route ending at the goal already (Route.waypoints does) is taken as it is.
        if points.shape[0] and np.allclose(points[-1], self.goal):
            points = points[:-1]
        self.targets = np.ascontiguousarray(np.vstack([points, [self.goal]]))
        self.waypoint = 0
        self._braking_left = None

    def distance_to_goal(self, x: float, y: float) -> float:
        """Straight-line distance to the goal, m."""
        return math.hypot(x - self.goal[0], y - self.goal[1])

    def distance_remaining(self, x: float, y: float) -> float:
        """Along the route: to the active waypoint, then leg by leg to the goal, m."""
        rest = self.targets[self.waypoint:]
        legs = float(np.sum(np.hypot(*np.diff(rest, axis=0).T))) if rest.shape[0] > 1 else 0.0
        return math.hypot(x - rest[0, 0], y - rest[0, 1]) + legs

    def command(self, x: float, y: float, theta: float) -> Command:
        ob = self._inflated
        pose = (float(x), float(y), float(theta))
        self.waypoint = int(kernels.next_waypoint(pose[0], pose[1], self.waypoint, self.targets, self.switch_radius,
                                                  *ob.args()))
        a, b = self.targets[self.waypoint]
        distance = self.distance_to_goal(x, y)
        gap = float(kernels.clearance(pose[0], pose[1], ob.ox, ob.oy, ob.R, ob.walls))
        L, f, g, w, _ = kernels.evaluate(pose[0], pose[1], a, b, self._params[kernels.P_ALPHA], *ob.args(),
                                         pose[0], pose[1], 0.0)
        final = self.waypoint == self.targets.shape[0] - 1
        settled = self.chair.comfort is None or bool(kernels.can_stop(self._motion, self.dt, self._params))
        remaining = self.distance_remaining(x, y)
        self._braking_left, within = arrival_brake(self._braking_left, final, distance, self.tolerance, settled,
                                                   remaining, float(self._motion[kernels.M_SPEED]), self.dt)
        if within and settled:
            self.halted()
            return Command(0.0, 0.0, float(L), 0.0, 0.0, gap, distance, True, False, pose)
        if not (w > 0.0 and math.isfinite(L)):
            self.halted()
            return Command(0.0, 0.0, float(L), 0.0, 0.0, gap, distance, False, True, pose)
        # Speed shaping (with chair.comfort) brakes for the goal along the route; this controller switches
        # waypoints as `simulate` without shaping does.
        left = remaining if self._braking_left is None else self._braking_left
        (scale, _, vr, vl, l_dot, x1, y1, th1, *_rest) = kernels.sampled_tick(
            pose[0], pose[1], pose[2], a, b, L, f, g, self.dt, self.dt, self._params, *ob.args(), self._previous_speed,
            kernels.NO_CAPS, self._motion, -left, self._goal_zone, gap)
        self._previous_speed = max(abs(vr), abs(vl))
        return Command(float(vr), float(vl), float(L), float(l_dot), float(scale), gap, distance, False,
                       scale == 0.0, (float(x1), float(y1), float(normalize_angle(th1))))

    def halted(self) -> None:
        """The chair was stopped from outside (or held): ramp up from rest again."""
        self._previous_speed = 0.0
        self._motion[:] = 0.0
