"""A shaped fleet chair whose commands land late (`Fleet.set_link`, a bridged chair's measured round trip)
keeps its comfort limits as a chair driven directly does.

The round trip widens the safety check: each command's arc is checked, and its capsule committed, over the
period plus the round trip. The comfort profile must still step by the period alone — the time from one
command to the next, over which the chair really changes speed. Stepped by period + round trip, the chair
speeds up (period + round trip) / period times as hard as its limit: 0.94 m/s² at the 44 ms round trip of
chair-sim on loopback, 5.3 m/s² at the 0.5 s assumed before any round trip is measured (limit 0.5).

The chair here is what chair-sim is on a clean link: each command applied as it is given and held for one
period along its exact arc, the pose read back at the next tick.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from floorplans import load_plan
from floorplans.planning import plan_chair, plan_gains, plan_scene
from planner import kernels
from planner.fleet import Fleet, FleetSettings, Phase
from planner.simulation import Status, normalize_angle, parameter_vector

PLAN = load_plan("care_home")
GAINS = plan_gains(PLAN)
SCENE = plan_scene(PLAN, GAINS)
CHAIR = plan_chair(PLAN)
assert CHAIR is not None and CHAIR.comfort is not None
LIMITS = CHAIR.comfort
DT = 0.05
# The README's walkthrough: the chair in the park facing the wall, sent to the lounge (it turns first).
START = (25.0, 0.8, -math.pi / 2)
TOLERANCE = 1.01  # the profile's own resolution is far finer; this is rounding, not a jolt
BLIND_TRAVEL_M = 0.25  # as the service caps a slow link's speed (service.control.drivers.base.link_limits)


def _drive(lag_s: float, goal: str = "lounge") -> tuple[Status, dict[str, float], float]:
    """The trip's status, its ride's peaks (per period, from the commands as applied) and least clearance."""
    fleet = Fleet(SCENE, GAINS, dt=DT, settings=FleetSettings(speed_shaping=True))
    fleet.place(0, CHAIR, START)
    cap = BLIND_TRAVEL_M / (DT + lag_s)
    fleet.set_link(0, lag_s, cap / CHAIR.wheel_radius if cap < CHAIR.max_linear_speed else None)
    destination = PLAN.destination(goal)
    assert fleet.start_trip(0, (destination.x, destination.y), now=0.0) is None
    params = parameter_vector(CHAIR, GAINS)
    inflated = fleet._members[0].inflated
    pose = START
    speeds, yaws = [0.0], [0.0]
    least = math.inf
    t = 0.0
    while t < 300.0 and fleet.phase(0) is not Phase.DONE:
        command = fleet.tick(t, {0: pose}, include_idle=False)[0]
        assert abs(command.v_right) <= CHAIR.v_right_max + 1e-9 and abs(command.v_left) <= CHAIR.v_left_max + 1e-9
        if command.phase is not Phase.TURNING and math.isfinite(command.L_dot):
            assert command.L_dot <= 1e-12, (t, command.L_dot)
        xd, yd, yaw = kernels.velocity(pose[2], command.v_right, command.v_left, params)
        speeds.append(math.hypot(xd, yd))  # the centre point's speed is constant along the arc
        yaws.append(yaw)
        if command.v_right or command.v_left:
            x1, y1, th1, _, _ = kernels.arc(*pose, command.v_right, command.v_left, DT, params)
            pose = (float(x1), float(y1), float(normalize_angle(th1)))
        least = min(least, float(kernels.clearance(pose[0], pose[1], inflated.ox, inflated.oy, inflated.R,
                                                   inflated.walls)))
        t += DT
    summary = fleet.trip_summary(0)
    assert summary is not None
    accel = np.diff(speeds) / DT
    ride = {"accel": float(accel.max()), "decel": float(-accel.min()),
            "jerk": float(np.abs(np.diff(accel)).max() / DT), "yaw_rate": float(np.abs(yaws).max()),
            "yaw_accel": float(np.abs(np.diff(yaws)).max() / DT)}
    return Status(summary["status"]), ride, least


@pytest.mark.parametrize("lag_s", [0.0, 0.044, 0.2, 0.5])  # none, measured on loopback, a slow link, the worst
def test_a_late_landing_command_keeps_every_comfort_limit(lag_s: float) -> None:
    status, ride, least = _drive(lag_s)
    assert status is Status.ARRIVED
    assert least > 0.0
    assert ride["accel"] <= LIMITS.max_accel * TOLERANCE, ride
    assert ride["decel"] <= LIMITS.max_decel * TOLERANCE, ride
    assert ride["jerk"] <= LIMITS.max_jerk * TOLERANCE, ride
    assert ride["yaw_rate"] <= LIMITS.max_yaw_rate * TOLERANCE, ride
    assert ride["yaw_accel"] <= LIMITS.max_yaw_accel * TOLERANCE, ride
