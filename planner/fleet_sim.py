"""`simulate_fleet`: several chairs on one floor at once, driven by one `planner.fleet.Fleet`, with the
exact arcs of eq. 6 between ticks and the smallest distance between any two chairs checked throughout."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypedDict

import numpy as np

from planner import kernels
from planner.fleet import Fleet
from planner.fleet_state import FleetSettings, Phase, Wait
from planner.model import ChairGeometry, Gains, InvalidParameter, Scene
from planner.routing import Router
from planner.simulation import DEFAULT_DT, Status, default_max_time, normalize_angle, parameter_vector

Pose = tuple[float, float, float]


class ChairSummary(TypedDict):
    """`FleetChairResult.summary`: JSON-ready, non-finite numbers as None."""

    status: str
    reason: str
    time_s: float | None
    path_length: float | None
    spot: int | None
    waited_s: float | None
    min_clearance: float | None
    final_pose: list[float | None]


class WaitSummary(TypedDict):
    """One wait of one chair in `FleetResult.summary`."""

    chair: int
    start_s: float
    end_s: float
    reason: str


class FleetSummary(TypedDict):
    """`FleetResult.summary`: the CLI's --json object."""

    chairs: list[ChairSummary]
    min_pair_distance: float | None
    waits: list[WaitSummary]
    time_s: float


@dataclass(frozen=True)
class FleetChairResult:
    """One chair's run in `simulate_fleet`."""

    status: Status
    reason: str
    time_s: float  # from the start to the end of its trip, chair s
    path_length: float  # m
    min_clearance: float  # to obstacles, m
    waited_s: float  # in all, waiting for other chairs
    waits: tuple[Wait, ...]
    final_pose: Pose
    goal: tuple[float, float]
    heading: float | None
    spot: int | None = None
    trace: np.ndarray = field(default_factory=lambda: np.empty((0, FLEET_TRACE_COLUMNS_COUNT)), repr=False)
    # The route as first planned: the start, the waypoints, the goal (m); a live trip can drive the same.
    route: np.ndarray = field(default_factory=lambda: np.empty((0, 2)), repr=False)

    @property
    def arrived(self) -> bool:
        return self.status is Status.ARRIVED

    @property
    def traffic_timeout(self) -> bool:
        return self.status is Status.TIMEOUT and "traffic wait limit" in self.reason

    def summary(self) -> ChairSummary:
        def number(value: float) -> float | None:
            return float(value) if math.isfinite(value) else None

        return {"status": self.status.value, "reason": self.reason, "time_s": number(self.time_s),
                "path_length": number(self.path_length), "spot": self.spot, "waited_s": number(self.waited_s),
                "min_clearance": number(self.min_clearance),
                "final_pose": [number(v) for v in self.final_pose]}


#: Columns of a fleet trace row: time, pose, the command held from it, L, the active waypoint, phase code.
FLEET_TRACE_COLUMNS = ("t", "x", "y", "theta", "v_right", "v_left", "L", "L_dot", "waypoint", "phase")
FLEET_TRACE_COLUMNS_COUNT: int = len(FLEET_TRACE_COLUMNS)  # annotated: FleetChairResult (above) refers to it
#: How often (in ticks) `simulate_fleet` asks its `stop` callback.
STOP_CHECK_TICKS = 10
PHASE_CODES = {Phase.PARKED: 0, Phase.DRIVING: 1, Phase.WAITING: 2, Phase.TURNING: 3, Phase.DONE: 4}


@dataclass(frozen=True)
class FleetResult:
    chairs: tuple[FleetChairResult, ...]
    min_pair_distance: float  # least gap between two chairs' protective disks at any instant, m
    time_s: float  # until the last trip ended, chair s
    ticks: int
    tick_seconds: float = 0.0  # wall-clock time spent deciding commands (Fleet.tick), s

    @property
    def contacts(self) -> int:
        return int(self.min_pair_distance <= 0.0)

    def summary(self) -> FleetSummary:
        return {"chairs": [c.summary() for c in self.chairs],
                "min_pair_distance": self.min_pair_distance if math.isfinite(self.min_pair_distance) else None,
                "waits": [{"chair": i, "start_s": w.start_s, "end_s": w.end_s, "reason": w.reason}
                          for i, c in enumerate(self.chairs) for w in c.waits],
                "time_s": self.time_s}


def _positions_along(chairs: list[ChairGeometry], poses: np.ndarray, commands: np.ndarray, dt: float,
                     fractions: np.ndarray) -> np.ndarray:
    """Centre points of every chair at each fraction of the period under its held command: the exact
    arcs of eq. 6, vectorised (chairs × fractions × 2)."""
    r = np.array([c.wheel_radius for c in chairs])
    s = np.array([c.wheelbase for c in chairs])
    eta = np.array([c.eta for c in chairs])
    v = 0.5 * r * (commands[:, 0] + commands[:, 1])
    omega = r * (commands[:, 0] - commands[:, 1]) / s
    t = fractions[None, :] * dt
    theta0 = poses[:, 2][:, None]
    turn = omega[:, None] * t
    half = 0.5 * turn
    small = np.abs(half) < 1e-9
    sinc = np.where(small, 1.0 - half * half / 6.0, np.sin(half) / np.where(small, 1.0, half))
    chord = v[:, None] * t * sinc
    ax = poses[:, 0][:, None] - eta[:, None] * np.cos(theta0) + chord * np.cos(theta0 + half)
    ay = poses[:, 1][:, None] - eta[:, None] * np.sin(theta0) + chord * np.sin(theta0 + half)
    theta1 = theta0 + turn
    return np.stack([ax + eta[:, None] * np.cos(theta1), ay + eta[:, None] * np.sin(theta1)], axis=2)


def simulate_fleet(
    scene: Scene,
    chairs: Sequence[tuple[ChairGeometry, Sequence[float], Sequence[float]]],
    gains: Gains | None = None,
    *,
    headings: Sequence[float | None] | None = None,
    parked: Sequence[tuple[ChairGeometry, Sequence[float]]] = (),
    dt: float = DEFAULT_DT,
    settings: FleetSettings | None = None,
    routing: bool = True,
    routers: Callable[[float], Router] | None = None,
    max_time: float | None = None,
    record: bool = True,
    priorities: Sequence[float] | None = None,
    spots: Sequence[int | None] | None = None,
    substeps: int = 8,
    stop: Callable[[], str | None] | None = None,
    parked_labels: Sequence[str] | None = None,
) -> FleetResult:
    """Several chairs on one floor at once: `chairs` rows (geometry, start (x, y, θ), goal (x, y)).

    Every chair leaves at t = 0 and is driven by one `Fleet` at period `dt` (sampled mode: wheel speeds
    held, exact arcs); `parked` chairs stand still throughout. Returns one result per chair plus the
    smallest gap between any two chairs' protective disks, checked at every tick and at `substeps`
    points of every arc in between. `max_time` bounds the whole run (default: the longest chair's limit
    plus the traffic wait limit). `stop`, asked every STOP_CHECK_TICKS ticks, may end the run early with a
    reason (a wall-clock budget, a cancelled request): the chairs still going end `timeout` with it.
    `parked_labels` name the parked chairs in reasons (default "chair <n>", n counted after the moving ones).
    Parked chairs never move here, so a trip that only they bar from its goal ends `rejected` at once.
    """
    gains = gains or Gains()
    settings = dataclasses.replace(settings or FleetSettings(), parked_stay=True)
    labels = [f"chair {len(chairs) + k}" for k in range(len(parked))] if parked_labels is None else list(parked_labels)
    if len(labels) != len(parked):
        raise InvalidParameter("parked_labels", f"one label per parked chair: {len(labels)} for {len(parked)}")
    fleet = Fleet(scene, gains, dt=dt, settings=settings, routers=routers, routing=routing)
    ids = list(range(len(chairs)))
    geometries = [c[0] for c in chairs] + [p[0] for p in parked]
    for index, (geometry, start, _) in enumerate(chairs):
        fleet.place(index, geometry, start)
    for k, (geometry, pose) in enumerate(parked):
        fleet.place(len(chairs) + k, geometry, pose, label=labels[k])
    rejected: dict[int, str] = {}
    limit = 0.0
    for index, (geometry, start, goal) in enumerate(chairs):
        heading = None if headings is None else headings[index]
        priority = 0.0 if priorities is None else float(priorities[index])
        # Chairs that leave now do not block a goal; a parked chair, or a goal taken already, does.
        why = None
        radius = geometry.protective_radius
        for k, (other, pose) in enumerate(parked):
            if math.hypot(pose[0] - goal[0], pose[1] - goal[1]) <= (other.protective_radius + radius
                                                                     + settings.pair_margin):
                why = f"{labels[k]} is parked at the goal ({goal[0]:g}, {goal[1]:g})"
        for earlier in range(index):
            other, _, other_goal = chairs[earlier]
            if earlier not in rejected and math.hypot(other_goal[0] - goal[0], other_goal[1] - goal[1]) <= (
                    other.protective_radius + radius + settings.pair_margin):
                why = f"chair {earlier} is sent to the same place ({goal[0]:g}, {goal[1]:g})"
        if why is None:
            why = fleet.start_trip(index, goal, heading=heading, priority=priority, now=0.0, check_goal=False)
        if why is not None:
            rejected[index] = why
        else:
            limit = max(limit, default_max_time(geometry, start, goal))
    if max_time is None:
        max_time = limit + settings.traffic_wait_s + 60.0
    everyone = ids + [len(chairs) + k for k in range(len(parked))]
    poses = np.array([fleet.pose(i) for i in everyone], dtype=float)
    traces: dict[int, list[tuple[float, ...]]] = {i: [] for i in ids}
    fractions = np.linspace(0.0, 1.0, max(2, substeps + 1))
    radii = np.array([g.protective_radius for g in geometries])
    pair_need = radii[:, None] + radii[None, :]
    np.fill_diagonal(pair_need, -np.inf)
    min_pair = math.inf
    if len(everyone) > 1:
        d = np.hypot(poses[:, None, 0] - poses[None, :, 0], poses[:, None, 1] - poses[None, :, 1]) - pair_need
        min_pair = float(d.min())
    t = 0.0
    ticks = 0
    tick_seconds = 0.0
    moved = list(range(len(everyone)))
    ended: dict[int, float] = {}
    stopped: str | None = None
    while True:
        active = [i for i in ids if i not in rejected and fleet.phase(i) not in (Phase.DONE, Phase.PARKED)]
        if not active or t > max_time:
            break
        if stop is not None and ticks % STOP_CHECK_TICKS == 0:
            stopped = stop()
            if stopped is not None:
                break
        began = time.perf_counter()
        # Only the chairs that moved have new poses (parked ones stand still; their commands are zero).
        commands = fleet.tick(t, {everyone[k]: tuple(poses[k]) for k in moved}, include_idle=False)
        tick_seconds += time.perf_counter() - began
        held = np.zeros((len(everyone), 2))
        for k, i in enumerate(everyone):
            command = commands.get(i)
            if command is None:
                continue
            held[k] = (command.v_right, command.v_left)
            if i in traces and record and (i not in ended):
                traces[i].append((t, *poses[k], command.v_right, command.v_left, command.L, command.L_dot,
                                  command.waypoint, PHASE_CODES[command.phase]))
            if command.status is not None and i in traces and i not in ended:
                ended[i] = t
        path = _positions_along(geometries, poses, held, dt, fractions)
        moving = np.flatnonzero((held[:, 0] != 0.0) | (held[:, 1] != 0.0))
        if len(everyone) > 1 and moving.size:
            # Only pairs with a moving chair can come closer; two standing chairs keep their distance.
            diff = path[moving][:, None, :, :] - path[None, :, :, :]
            d = np.sqrt((diff ** 2).sum(axis=3)).min(axis=2) - pair_need[moving]
            min_pair = min(min_pair, float(d.min()))
        moved = []
        for k in range(len(everyone)):
            if held[k, 0] != 0.0 or held[k, 1] != 0.0:
                moved.append(k)
                geometry = geometries[k]
                params = parameter_vector(geometry, gains)
                x1, y1, th1, _, _ = kernels.arc(poses[k, 0], poses[k, 1], poses[k, 2], held[k, 0], held[k, 1], dt,
                                                params)
                poses[k] = (x1, y1, float(normalize_angle(th1)))
        t += dt
        ticks += 1
    # Trips still going when time ran out (or the run was stopped).
    why = stopped or f"the fleet simulation's time limit of {max_time:.4g} s ran out"
    for i in ids:
        if i not in rejected and fleet.phase(i) not in (Phase.DONE, Phase.PARKED):
            fleet.stop_trip(i, why, Status.TIMEOUT)
            ended.setdefault(i, t)
    results = []
    for index, (_, start, goal) in enumerate(chairs):
        heading = None if headings is None else headings[index]
        spot = None if spots is None else spots[index]
        k = everyone.index(index)
        if index in rejected:
            results.append(FleetChairResult(Status.REJECTED, rejected[index], 0.0, 0.0, math.nan, 0.0, (),
                                            (float(start[0]), float(start[1]), float(start[2])),
                                            (float(goal[0]), float(goal[1])),
                                            heading, spot))
            continue
        summary = fleet.trip_summary(index)
        assert summary is not None
        assert summary["status"] is not None  # every trip has ended by now (those still going were stopped above)
        status = Status(summary["status"])
        rows = np.array(traces[index], dtype=float).reshape(-1, FLEET_TRACE_COLUMNS_COUNT)
        if record and rows.shape[0]:
            rows[:, 3] = normalize_angle(rows[:, 3])
        results.append(FleetChairResult(
            status, str(summary["reason"]), float(ended.get(index, t)), float(summary["path_length"]),
            float(summary["min_clearance"]), float(summary["waited_s"]), tuple(summary["waits"]),
            (float(poses[k, 0]), float(poses[k, 1]), float(normalize_angle(poses[k, 2]))),
            (float(goal[0]), float(goal[1])), heading, spot, rows, np.asarray(summary["route"])))
    return FleetResult(tuple(results), min_pair, t, ticks, tick_seconds)
