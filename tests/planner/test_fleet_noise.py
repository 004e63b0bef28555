"""A shaped fleet chair driven on the poses a real chair's odometry gives: white noise on every reading
(σ 2 cm, 1° on the axle's pose, as `chair-sim --odom-noise 0.02 0.01745`), read up to 20 ms before the tick,
commands landing a few ms later and a measured round trip allowed for (`Fleet.set_link`).

The clean-clone CI run of df23a05 failed `test_bridge_live::test_bridged_trips_arrive_through_latency_drop_
noise_and_slip`: with speed shaping on, the chair on the noisy link ended "stalled … 0.034 from the goal"
after 21 s of dithering round it. Each reading put the goal on another side, so the approach's speed profile
never brought it to rest (`kernels.can_stop`), and arrival waits for that. Seeds 7 and 9 below stalled
the same way before the mend (`FleetTrip.braking_for`)."""

from __future__ import annotations

import math
import random

import pytest

from floorplans import FloorPlan
from floorplans.planning import plan_chair, plan_gains, plan_scene
from planner import kernels
from planner.fleet import Fleet, FleetSettings, Phase
from planner.simulation import Controller, Status, normalize_angle, parameter_vector

ROOM = FloorPlan.model_validate({
    "name": "noisy odometry room",
    "units": "m",
    "obstacles": [{"x": 4.0, "y": 3.25, "radius": 0.35, "label": "table"}],
    "walls": [
        {"x1": 0, "y1": 0, "x2": 8, "y2": 0, "thickness": 0.2},
        {"x1": 8, "y1": 0, "x2": 8, "y2": 6, "thickness": 0.2},
        {"x1": 8, "y1": 6, "x2": 0, "y2": 6, "thickness": 0.2},
        {"x1": 0, "y1": 6, "x2": 0, "y2": 0, "thickness": 0.2},
    ],
    "destinations": [{"name": "window", "x": 6.3, "y": 3.0}],
    "chair": {"wheelbase": 0.56, "wheel_radius": 0.17, "eta": 0.28, "max_wheel_speed": 5.9,
              "comfort": {"cruise_speed": 0.3, "slow_speed": 0.2}},
    "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0},
})
GAINS = plan_gains(ROOM)
SCENE = plan_scene(ROOM, GAINS)
CHAIR = plan_chair(ROOM)
assert CHAIR is not None
DT = 0.05  # chair seconds per tick: 20 Hz at time scale 1, as a bridged chair drives
LIMIT_S = 120.0


def _window_trip_on_noisy_poses(seed: int, noise_m: float, noise_rad: float) -> tuple[dict, float, float, float]:
    """The trip's summary, its chair time, the least clearance of the true pose and how far the true centre
    point ended from the goal, m."""
    rng = random.Random(seed)
    fleet = Fleet(SCENE, GAINS, dt=DT, settings=FleetSettings(speed_shaping=True))
    eta = CHAIR.eta
    pose = (1.5 + eta, 3.0, 0.0)
    fleet.place(0, CHAIR, pose)
    fleet.set_link(0, 0.044)  # the p99 round trip the live run measured
    fleet.set_command_delay(0, 0.007)
    goal = ROOM.destination("window")
    assert fleet.start_trip(0, (goal.x, goal.y), heading=None, priority=1.0, now=0.0) is None
    params = parameter_vector(CHAIR, GAINS)
    inflated = fleet._members[0].inflated
    least = math.inf
    read = pose  # where the chair was when its pose was last published
    t = 0.0
    while t < LIMIT_S and fleet.phase(0) not in (Phase.DONE, Phase.PARKED):
        axle_x = read[0] - eta * math.cos(read[2]) + rng.gauss(0.0, noise_m)
        axle_y = read[1] - eta * math.sin(read[2]) + rng.gauss(0.0, noise_m)
        theta = read[2] + rng.gauss(0.0, noise_rad)
        seen = (axle_x + eta * math.cos(theta), axle_y + eta * math.sin(theta), theta)
        command = fleet.tick(t, {0: seen}, include_idle=False)[0]
        assert abs(command.v_right) <= CHAIR.v_right_max and abs(command.v_left) <= CHAIR.v_left_max
        read = pose
        if command.v_right or command.v_left:
            x1, y1, th1, _, _ = kernels.arc(*pose, command.v_right, command.v_left, DT, params)
            x2, y2, th2, _, _ = kernels.arc(*pose, command.v_right, command.v_left, DT - rng.uniform(0.0, 0.02),
                                            params)
            pose = (float(x1), float(y1), float(normalize_angle(th1)))
            read = (float(x2), float(y2), float(normalize_angle(th2)))
        least = min(least, float(kernels.clearance(pose[0], pose[1], inflated.ox, inflated.oy, inflated.R,
                                                   inflated.walls)))
        t += DT
    return fleet.trip_summary(0), t, least, math.hypot(pose[0] - goal.x, pose[1] - goal.y)


@pytest.mark.parametrize("seed", [7, 9, 0, 1, 2, 3])
def test_a_shaped_chair_on_noisy_odometry_comes_to_rest_at_its_goal(seed: int) -> None:
    clean, clean_s, _, _ = _window_trip_on_noisy_poses(seed, 0.0, 0.0)
    assert clean["status"] == Status.ARRIVED, clean["reason"]
    summary, took_s, least, off_goal = _window_trip_on_noisy_poses(seed, 0.02, math.radians(1.0))
    assert summary["status"] == Status.ARRIVED, summary["reason"]
    assert least > 0.0
    # The dithering was the whole delay: 21 s and a stall. Noise slows the drive itself a little (the
    # yaw-rate caps see a heading that jumps by a degree or two), not the stop.
    assert took_s <= 1.5 * clean_s, (took_s, clean_s, summary["reason"])
    # Judged on noisy readings, at rest: within a few σ of the goal, not merely somewhere near it.
    assert off_goal <= 0.1, (off_goal, summary["reason"])


def _controller_trip_on_noisy_poses(seed: int, noise_m: float, noise_rad: float) -> tuple[bool, float]:
    """`Controller` (one chair, no fleet) on the same readings: whether it arrived, and its chair time."""
    rng = random.Random(seed)
    goal = ROOM.destination("window")
    # Routed below the table, as the service's trips are (unrouted, noise keeps the chair creeping at the
    # table's near side, where the straight line to the goal meets it).
    controller = Controller(SCENE, CHAIR, GAINS, (goal.x, goal.y), dt=DT, waypoints=[(3.0, 2.2), (5.0, 2.2)])
    params = parameter_vector(CHAIR, GAINS)
    eta = CHAIR.eta
    pose = read = (1.5 + eta, 3.0, 0.0)
    t = 0.0
    while t < LIMIT_S:
        axle_x = read[0] - eta * math.cos(read[2]) + rng.gauss(0.0, noise_m)
        axle_y = read[1] - eta * math.sin(read[2]) + rng.gauss(0.0, noise_m)
        theta = read[2] + rng.gauss(0.0, noise_rad)
        command = controller.command(axle_x + eta * math.cos(theta), axle_y + eta * math.sin(theta), theta)
        if command.arrived:
            return True, t
        read = pose
        x1, y1, th1, _, _ = kernels.arc(*pose, command.v_right, command.v_left, DT, params)
        x2, y2, th2, _, _ = kernels.arc(*pose, command.v_right, command.v_left, DT - rng.uniform(0.0, 0.02), params)
        pose = (float(x1), float(y1), float(normalize_angle(th1)))
        read = (float(x2), float(y2), float(normalize_angle(th2)))
        t += DT
    return False, t


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_single_chair_controller_on_noisy_odometry_comes_to_rest_at_its_goal(seed: int) -> None:
    arrived, clean_s = _controller_trip_on_noisy_poses(seed, 0.0, 0.0)
    assert arrived
    arrived, took_s = _controller_trip_on_noisy_poses(seed, 0.02, math.radians(1.0))
    assert arrived and took_s <= 1.5 * clean_s, (arrived, took_s, clean_s)
