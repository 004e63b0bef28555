"""The safety invariants over random scenes, chairs and gains (hypothesis).

At every sample: |v_R| ≤ v_Rmax, |v_L| ≤ v_Lmax, dL/dt ≤ 0; at every step: clearance > 0 (W_k > 0);
every run ends with a status in a bounded number of steps. Checked with numpy here, not by the kernels.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner import ChairGeometry, Gains, Status, advance_pose, simulate

from .conftest import chairs, gains, point_clearances, scenes

COMMON = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much,
                                                                         HealthCheck.too_slow])
ENDED = {Status.ARRIVED, Status.STALLED, Status.TIMEOUT}


def _assert_invariants(result, scene, chair: ChairGeometry, dt: float, max_time: float) -> None:
    trace = result.trace
    assert result.status in ENDED
    assert result.reason
    assert len(trace) == result.steps + 1
    assert np.all(np.abs(trace.v_right) <= chair.v_right_max)
    assert np.all(np.abs(trace.v_left) <= chair.v_left_max)
    assert np.all(trace.L_dot <= 0.0)
    assert np.all(np.diff(trace.L) <= 0.0), "L must not rise from one step to the next"
    if scene.count:
        assert point_clearances(scene, chair, trace.x, trace.y).min() > 0.0
        assert result.min_clearance > 0.0
    # Bounded: the run cannot outlast its time limit by more than one step.
    assert result.time_s <= max_time + dt + 1e-9


@COMMON
@given(chair=chairs(), gain=gains(), data=st.data(), dt=st.sampled_from([0.02, 0.05, 0.1, 0.25]))
def test_sampled_mode_keeps_the_invariants(chair: ChairGeometry, gain: Gains, data: st.DataObject,
                                           dt: float) -> None:
    scene, start, goal = data.draw(scenes(chair))
    max_time = 120.0
    result = simulate(scene, chair, gain, start, goal, mode="sampled", dt=dt, max_time=max_time)
    _assert_invariants(result, scene, chair, dt, max_time)
    # Between ticks the chair follows the exact arc of its held command: it must stay clear there too.
    trace = result.trace
    if scene.count and len(trace) > 1:
        fractions = np.linspace(0.0, 1.0, 9)[1:-1]
        xs, ys = [], []
        for i in range(len(trace) - 1):
            pose = (trace.x[i], trace.y[i], trace.theta[i])
            for fraction in fractions:
                x, y, _ = advance_pose(chair, pose, trace.v_right[i], trace.v_left[i], fraction * dt)
                xs.append(x)
                ys.append(y)
        assert point_clearances(scene, chair, np.array(xs), np.array(ys)).min() > 0.0


@COMMON
@given(chair=chairs(), gain=gains(), data=st.data(), dt=st.sampled_from([0.01, 0.1, 0.5, 1.0]))
def test_paper_mode_keeps_the_invariants_at_any_step(chair: ChairGeometry, gain: Gains, data: st.DataObject,
                                                     dt: float) -> None:
    scene, start, goal = data.draw(scenes(chair))
    max_time = 120.0
    result = simulate(scene, chair, gain, start, goal, mode="paper", dt=dt, max_time=max_time)
    _assert_invariants(result, scene, chair, dt, max_time)
    # The recorded polyline never cuts through an inflated obstacle between two steps.
    trace = result.trace
    if scene.count and len(trace) > 1:
        fractions = np.linspace(0.0, 1.0, 9)[1:-1]
        xs = (trace.x[:-1, None] + fractions[None, :] * np.diff(trace.x)[:, None]).ravel()
        ys = (trace.y[:-1, None] + fractions[None, :] * np.diff(trace.y)[:, None]).ravel()
        assert point_clearances(scene, chair, xs, ys).min() > 0.0


@COMMON
@given(chair=chairs(), gain=gains(), data=st.data())
def test_arrivals_end_within_tolerance_and_other_ends_say_where(chair: ChairGeometry, gain: Gains,
                                                                data: st.DataObject) -> None:
    scene, start, goal = data.draw(scenes(chair))
    result = simulate(scene, chair, gain, start, goal, mode="sampled", max_time=120.0, record=False)
    distance = float(np.hypot(result.final_pose[0] - goal[0], result.final_pose[1] - goal[1]))
    if result.status is Status.ARRIVED:
        assert distance <= 0.05 * chair.protective_radius
    else:
        assert "from the goal" in result.reason
