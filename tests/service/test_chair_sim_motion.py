"""chair-sim's ground truth: the state it integrates (``--log-motion``) and the ride measured from it per
control period (`service.tools.chair_sim.ride`)."""

from __future__ import annotations

import io
import json
import math
from typing import Any

import pytest

from service.tools.chair_sim import ChairSim, ChairState, Faults, ride

ETA = 0.28


class Clock:
    def __init__(self) -> None:
        self.now = 50.0

    def __call__(self) -> float:
        return self.now


def _sim(clock: Clock, log: io.StringIO) -> ChairSim:
    state = ChairState(0.0, 0.0, 0.0, wheelbase=0.56, wheel_radius=0.17, max_wheel_speed=5.9)
    return ChairSim(state, cmd_topic="/cmd_vel", pose_topic="/odom", frame="map", cmd_timeout_s=0.5,
                    faults=Faults(), log_file=log, clock=clock, log_motion=True)


def _twist(v: float, omega: float = 0.0) -> dict[str, Any]:
    return {"linear": {"x": v, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": omega}}


def _events(log: io.StringIO) -> list[dict[str, Any]]:
    return [json.loads(line) for line in log.getvalue().splitlines()]


def test_a_command_takes_effect_when_it_arrives_not_at_the_next_physics_step() -> None:
    clock, log = Clock(), io.StringIO()
    sim = _sim(clock, log)
    clock.now += 0.003  # 3 ms after the last physics step
    sim._command(_twist(0.5))
    clock.now += 0.007
    sim.integrate(clock.now)  # the next physics step
    assert sim.state.x == pytest.approx(0.5 * 0.007)  # not 0.5 × 0.010
    spans = [(row["span"], row["v"]) for row in _events(log) if row["event"] == "motion"]
    assert spans == [(pytest.approx(0.003), 0.0), (pytest.approx(0.007), 0.5)]


def test_the_base_stops_at_its_own_timeout_within_a_span() -> None:
    clock, log = Clock(), io.StringIO()
    sim = _sim(clock, log)
    sim._command(_twist(0.4))
    clock.now += 0.53  # the timeout (0.5 s) fell 30 ms before this step
    sim.integrate(clock.now)
    assert sim.state.x == pytest.approx(0.4 * 0.5)
    assert not sim.state.moving
    motion = [row for row in _events(log) if row["event"] == "motion"]
    assert [(round(row["span"], 6), row["v"]) for row in motion] == [(0.5, 0.4), (0.03, 0.0)]


def _log(steps: list[tuple[float, float]]) -> list[dict[str, Any]]:
    """A motion log of spans (duration s, speed m/s) driving straight ahead."""
    return [{"event": "motion", "span": span, "v": v, "omega": 0.0} for span, v in steps]


def test_the_ride_is_measured_per_control_period() -> None:
    period = 0.05
    # A speed step of 0.025 m/s every period: 0.5 m/s², however the spans fall.
    ramp = [(0.05, 0.025 * k) for k in range(20)]
    assert ride(_log(ramp), ETA, period).max_accel == pytest.approx(0.5, rel=0.02)
    # One step of 0.24 m/s: over the period it falls in, 4.8 m/s².
    jump = [(0.5, 0.0), (0.5, 0.24)]
    measured = ride(_log(jump), ETA, period)
    assert measured.max_accel == pytest.approx(4.8, rel=0.02)
    assert measured.max_speed == pytest.approx(0.24)
    # A steady speed sampled at uneven times (a 2 ms span after a late one) is no acceleration at all; the
    # distance between two raw samples over their gap would read as one.
    steady = [(0.048, 0.5), (0.002, 0.5)] * 20
    assert ride(_log(steady), ETA, period).max_accel == pytest.approx(0.0, abs=1e-9)


def test_the_ride_counts_the_centre_point_and_the_turn() -> None:
    # Turning in place at 0.5 rad/s after rest: the centre point (η ahead of the axle) swings at η · 0.5 m/s.
    turn = [{"event": "motion", "span": 0.5, "v": 0.0, "omega": 0.0},
            {"event": "motion", "span": 0.5, "v": 0.0, "omega": 0.5}]
    measured = ride(turn, ETA, 0.05)
    assert measured.max_speed == pytest.approx(ETA * 0.5)
    assert measured.max_yaw_rate == pytest.approx(0.5)
    assert measured.max_yaw_accel == pytest.approx(0.5 / 0.05, rel=0.02)
    assert ride([], ETA, 0.05).max_accel == 0.0
    assert math.isfinite(measured.max_jerk)
