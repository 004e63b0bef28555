"""Fleet traffic under a live service's timing: trips that start some seconds apart (one request after
another, each behind its pre-flight) and ticks that now and then come late (a loaded machine; the chair
holds each command for one period, then stands).

The clean-clone CI run of 2026-12-20 failed `test_fleet_live::test_eight_chairs_from_the_park_to_the_
dining_room_at_once`: two of the eight chairs waited for each other at the dining room's door until the
traffic wait limit. The same jam comes back here, deterministically, with the seeds below; each one ended
in a different ring of waits before it was mended (see each case)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from floorplans import load_plan
from floorplans.planning import plan_chair, plan_gains, plan_scene
from planner import kernels
from planner.fleet import Fleet, FleetCommand, FleetSettings, Phase, choose_spot
from planner.simulation import normalize_angle, parameter_vector

CARE_HOME = load_plan("care_home")
CARE_GAINS = plan_gains(CARE_HOME)
CARE_SCENE = plan_scene(CARE_HOME, CARE_GAINS)
CARE_CHAIR = plan_chair(CARE_HOME)
assert CARE_CHAIR is not None
DT = 0.25  # chair seconds per tick: the live tests' 40 Hz at time scale 10
LIMIT_S = 420.0  # chair seconds: every trip must have ended by then (300 s traffic limit plus the drive)


def _eight_to_dining_with_live_timing(seed: int, stagger_s: float, late_factor: float, latency_s: float = 0.0,
                                     declared: bool = False) -> tuple[list, float]:
    """Eight chairs from the chair park to their own dining room spots, trip k starting at a random time
    within `stagger_s`; one tick in five is late by up to `late_factor` periods. With `latency_s`, each command
    takes effect up to that long after its pose was read, the chair going on under its previous one until then
    (as in `_four_way_crossing_with_latency`); `declared`: the fleet is told (Fleet.set_command_delay). Returns
    the trips' summaries and the least gap between two chairs' protective disks (sampled every 20 ms of chair
    time with a latency, at every tick without)."""
    rng = random.Random(seed)
    park = CARE_HOME.destination("chair park").spot_poses()
    dining = CARE_HOME.destination("dining room").spot_poses()
    fleet = Fleet(CARE_SCENE, CARE_GAINS, dt=DT, settings=FleetSettings())
    poses: dict[int, tuple[float, float, float]] = {}
    for k in range(8):
        x, y, theta = park[k]
        poses[k] = (float(x), float(y), float(theta or 0.0))
        fleet.place(k, CARE_CHAIR, poses[k])
        if declared:
            fleet.set_command_delay(k, latency_s)
    spots: list[int] = []
    for _ in range(8):
        spot = choose_spot(dining, CARE_CHAIR.protective_radius, np.empty((0, 3)), spots)
        assert spot is not None
        spots.append(spot)
    starts = sorted(rng.uniform(0.0, stagger_s) for _ in range(8))
    params = parameter_vector(CARE_CHAIR, CARE_GAINS)
    radius = CARE_CHAIR.protective_radius
    active: dict[int, tuple[float, float, float, float]] = {}  # the command each chair drives: start, end, v_R, v_L
    started: set[int] = set()
    least_gap = math.inf

    def note_gap() -> None:
        nonlocal least_gap
        xy = np.array([poses[k][:2] for k in range(8)])
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1]) + np.diag([math.inf] * 8)
        least_gap = min(least_gap, float(d.min()) - 2.0 * radius)

    t = 0.0
    while t < LIMIT_S:
        for k in range(8):
            if k not in started and t >= starts[k]:
                gx, gy, heading = dining[spots[k]]
                assert fleet.start_trip(k, (gx, gy), heading=heading, priority=1.0, now=t, check_goal=False) is None
                started.add(k)
        commands = fleet.tick(t, poses, include_idle=False)
        period = DT * (1.0 + (rng.random() * late_factor if rng.random() < 0.2 else 0.0))
        if latency_s == 0.0:
            for k, command in commands.items():
                if command.v_right or command.v_left:
                    x1, y1, th1, _, _ = kernels.arc(*poses[k], command.v_right, command.v_left, min(period, DT),
                                                    params)
                    poses[k] = (float(x1), float(y1), float(normalize_angle(th1)))
            note_gap()
        else:
            plans = {k: _commands_in_flight(active, k, commands.get(k), t, rng.uniform(0.0, latency_s)
                                            if k in commands else 0.0) for k in range(8)}
            steps = max(1, math.ceil(period / 0.02))
            for i in range(1, steps + 1):
                t0, t1 = t + (i - 1) * period / steps, t + i * period / steps
                for k in range(8):
                    poses[k] = _in_flight_motion(poses[k], plans[k], t0, t1, params)
                note_gap()
        t += period
        if len(started) == 8 and all(fleet.phase(k) in (Phase.DONE, Phase.PARKED) for k in range(8)):
            break
    return [fleet.trip_summary(k) for k in range(8)], least_gap


@pytest.mark.parametrize(("seed", "stagger_s", "late_factor"), [
    # A chair making way for another kept its claim on the door's passage while the other waited to enter
    # it; the waiting chair's record of whom it waited for was stale, so neither saw the ring.
    (20, 6.0, 1.0),
    (115, 2.0, 2.0),
    # A chair pushed past the passage it waited for kept waiting for it: its claim had been let go as done,
    # and nothing ended the wait.
    (68, 6.0, 1.0),
    (97, 6.0, 1.0),
    # Routes round standing chairs kept only the router's tightest margin (5 % of r_w) from them, less than the
    # pair margin the safety check keeps between chairs: a chair sent along such a route was held there for
    # good ("driving", its time counted as traffic), and the chair waiting for it with it.
    (172, 2.0, 2.0),
    (541, 50.0, 1.0),
    # Two chairs reached the hall door side by side, both holding its passage the same way: the one beside was
    # pushed against the jamb, wedged between it and the other chair with no command the safety checks would
    # let it drive — "driving" for good. They go through in single file now.
    (558, 50.0, 1.0),
    # With clearance-keeping routes round standing chairs (2026-12-21): seed 541 ringed, chair 4 making way for
    # 3 kept its claim on the dining door's passage while 6, whom 3 waited for, waited for it; seed 348 left a
    # chair 7 mm nearer the hall wall than the router's tightest margin, and no route left from there.
    (348, 20.0, 1.0),
    # A longer ring (after the yaw-growth cap became a cap of the tick alone, 2026-12-21): chair 3 claimed the
    # passage 4 held, 4 followed 2, and 2 waited for 3 to make way; 3, told to make way for 4, stood off 4's way
    # already and stayed. It now makes way for the chair waiting for it.
    (33, 6.0, 1.0),
])
def test_eight_chairs_sent_apart_on_a_late_control_loop_all_reach_their_dining_spots(
        seed: int, stagger_s: float, late_factor: float) -> None:
    summaries, least_gap = _eight_to_dining_with_live_timing(seed, stagger_s, late_factor)
    assert all(s is not None and s["status"] is not None and s["reason"] for s in summaries), summaries
    assert [s["status"] for s in summaries] == ["arrived"] * 8, [s["reason"] for s in summaries]
    assert least_gap > 0.0


@pytest.mark.parametrize("seed", [100, 101, 102])
def test_eight_chairs_whose_commands_land_late_keep_the_pair_margin_and_reach_their_dining_spots(seed: int) -> None:
    """The live service's read-to-send delay at time scale 10 (up to one period, 0.25 chair s), declared to the
    fleet as the service declares it (WHEELCHAIR_NAV_COMMAND_DELAY_CHECK, on by default). Undeclared, these
    seeds ended with least gaps of 0.022, 0.030 and 0.029 m (inside the 0.05 m pair margin) and chairs jammed at
    the hall and dining room doors until the traffic limit ("making way for chair 1")."""
    summaries, least_gap = _eight_to_dining_with_live_timing(seed, 2.0, 1.0, latency_s=0.25, declared=True)
    assert all(s is not None and s["status"] is not None and s["reason"] for s in summaries), summaries
    assert [s["status"] for s in summaries] == ["arrived"] * 8, [s["reason"] for s in summaries]
    assert least_gap >= FleetSettings().pair_margin


def _commands_in_flight(active: dict[int, tuple[float, float, float, float]], k: int, command: FleetCommand | None,
                        t: float, delay: float) -> list[tuple[float, float, float, float]]:
    """What drives chair k from the tick at t on: the command it drives (`active`, start, end, v_R, v_L) until
    the new one lands at t + delay, then the new one, held DT. Updates `active`."""
    pieces = [active[k]] if k in active else []
    if command is not None:
        if k in active:  # the previous command ends when the new one lands
            start, end, v_right, v_left = active.pop(k)
            pieces = [(start, min(end, t + delay), v_right, v_left)]
        if command.v_right or command.v_left:
            active[k] = (t + delay, t + delay + DT, command.v_right, command.v_left)
            pieces.append(active[k])
    return pieces


def _in_flight_motion(pose: tuple[float, float, float], pieces: list[tuple[float, float, float, float]],
                      t0: float, t1: float, params: np.ndarray) -> tuple[float, float, float]:
    """The pose at t1 of a chair at `pose` at t0 driving `pieces` (start, end, v_R, v_L), standing between."""
    for start, end, v_right, v_left in pieces:
        a, b = max(start, t0), min(end, t1)
        if b > a and (v_right or v_left):
            x1, y1, th1, _, _ = kernels.arc(*pose, v_right, v_left, b - a, params)
            pose = (float(x1), float(y1), float(normalize_angle(th1)))
    return pose


def _four_way_crossing_with_latency(seed: int, latency_s: float, stagger_s: float, late_factor: float,
                                    declared: bool) -> tuple[list, float]:
    """The live test's four-way crossing of the care home's hall (a fifth chair parked on the lounge's first
    spot; the first chair sent once the second is on its way), with a live chair's command latency: the
    command computed from the pose read at t takes effect at t + d, d uniform in [0, latency_s], the chair
    going on with its previous command (held DT) until then. One tick in five is late by up to `late_factor`
    periods. `declared`: the fleet is told each chair's latency bound (Fleet.set_command_delay). Returns the trips'
    summaries and the least gap between two chairs' protective disks, sampled every 10 ms of chair time."""
    rng = random.Random(seed)
    half = math.pi / 2
    lounge = CARE_HOME.destination("lounge").spot_poses()
    poses = {0: (16.5, 2.5, half), 1: (16.5, 11.0, -half), 2: (12.5, 6.0, 0.0), 3: (21.0, 8.5, math.pi),
             4: (float(lounge[0][0]), float(lounge[0][1]), float(lounge[0][2] or 0.0))}
    goals = {0: (16.5, 11.0, None), 1: (16.5, 2.5, None), 2: (*lounge[1][:2], lounge[1][2]), 3: (12.5, 6.0, None)}
    # The service's time limits for these trips (twice the pre-flight's time plus a minute).
    limits = {0: 87.75, 1: 87.75, 2: 150.5, 3: 102.2}
    fleet = Fleet(CARE_SCENE, CARE_GAINS, dt=DT, settings=FleetSettings())
    for k, pose in poses.items():
        fleet.place(k, CARE_CHAIR, pose)
        if declared and k in goals:
            fleet.set_command_delay(k, latency_s)
    release = rng.uniform(1.2, 5.0)  # how far chair 1 is from its start when chair 0 is sent
    starts = {1: 0.0, 2: rng.uniform(0.0, stagger_s), 3: rng.uniform(0.0, stagger_s)}
    params = parameter_vector(CARE_CHAIR, CARE_GAINS)
    radius = CARE_CHAIR.protective_radius
    active: dict[int, tuple[float, float, float, float]] = {}  # the command each chair drives: start, end, v_R, v_L
    started: set[int] = set()
    least_gap = math.inf
    t = 0.0
    while t < 300.0:
        for k, (gx, gy, heading) in goals.items():
            due = (k == 0 and 1 in started and math.dist(poses[1][:2], (16.5, 11.0)) >= release) or (
                k != 0 and t >= starts[k])
            if k not in started and due:
                assert fleet.start_trip(k, (gx, gy), heading=heading, priority=1.0, now=t, max_time=limits[k],
                                        check_goal=False) is None
                started.add(k)
        commands = fleet.tick(t, poses, include_idle=False)
        period = DT * (1.0 + (rng.random() * late_factor if rng.random() < 0.2 else 0.0))
        plans = {k: _commands_in_flight(active, k, commands.get(k), t, rng.uniform(0.0, latency_s)
                                        if k in commands else 0.0) for k in goals}
        steps = max(1, math.ceil(period / 0.01))
        for i in range(1, steps + 1):
            t0, t1 = t + (i - 1) * period / steps, t + i * period / steps
            for k in goals:
                poses[k] = _in_flight_motion(poses[k], plans[k], t0, t1, params)
            xy = np.array([poses[k][:2] for k in sorted(poses)])
            d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1]) + np.diag([math.inf] * 5)
            least_gap = min(least_gap, float(d.min()) - 2.0 * radius)
        t += period
        if len(started) == 4 and all(fleet.phase(k) in (Phase.DONE, Phase.PARKED) for k in goals):
            break
    return [fleet.trip_summary(k) for k in goals], least_gap


@pytest.mark.parametrize(("seed", "latency_s"), [
    # Undeclared, seed 120 ended in a stand-off at 0.014 m (chairs 0 and 1 nose to nose until the 300 s
    # limit), 121 in three "timeout … of driving" at 0.013 m, 122 at 0.020 m: each command swept an arc from the
    # pose read while the chair was still up to v·d further on under the previous one — the CI failure of
    # 2026-12-21 (test_fleet_live's four-way crossing, chairs nose to nose 0.047 m apart at time scale 10).
    (120, 0.12),
    (121, 0.12),
    (122, 0.12),
    # Commands landing as late as a whole period: seed 221 left chairs 0 and 1 each making way for the other
    # (told to a tick apart), each waiting for the other to pass until the traffic limit.
    (205, 0.25),
    (221, 0.25),
])
def test_a_four_way_crossing_whose_commands_land_late_keeps_the_pair_margin_and_arrives(
        seed: int, latency_s: float) -> None:
    summaries, least_gap = _four_way_crossing_with_latency(seed, latency_s, 3.0, 1.0, declared=True)
    assert all(s is not None and s["status"] is not None and s["reason"] is not None for s in summaries), summaries
    assert [s["status"] for s in summaries] == ["arrived"] * 4, [s["reason"] for s in summaries]
    assert least_gap >= FleetSettings().pair_margin
