"""The live controller, the batch form and the single run are one implementation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner import Controller, Scene, Status, advance_pose, simulate, simulate_batch

from .conftest import EXAMPLE_1_GOAL, EXAMPLE_1_START


def test_controller_loop_reproduces_a_sampled_run(example_1) -> None:
    scene, chair, gains = example_1
    start = (*EXAMPLE_1_START, 0.3)
    run = simulate(scene, chair, gains, start, EXAMPLE_1_GOAL, mode="sampled", dt=0.1)
    assert run.status is Status.ARRIVED
    controller = Controller(scene, chair, gains, EXAMPLE_1_GOAL, dt=0.1)
    trace = run.trace
    # Tick by tick from the recorded poses (a free-running copy would drift apart by round-off
    # amplified near the saddle in front of the obstacle).
    for i in range(len(trace) - 1):
        pose = (trace.x[i], trace.y[i], trace.theta[i])
        command = controller.command(*pose)
        assert command.v_right == pytest.approx(trace.v_right[i], rel=1e-7, abs=1e-12)
        assert command.v_left == pytest.approx(trace.v_left[i], rel=1e-7, abs=1e-12)
        assert command.L_dot <= 0.0
        moved = advance_pose(chair, pose, trace.v_right[i], trace.v_left[i], 0.1)
        assert moved[:2] == pytest.approx((trace.x[i + 1], trace.y[i + 1]), abs=1e-9)
        assert command.predicted_pose[:2] == pytest.approx(moved[:2], abs=1e-6)
    final = controller.command(trace.x[-1], trace.y[-1], trace.theta[-1])
    assert final.arrived and final.v_right == 0.0 and final.v_left == 0.0


def test_scaled_ticks_were_needed_and_are_safe(example_1) -> None:
    """Where the controller shortens a command, the full command failed the safety certificate (its arc,
    sampled densely, came within the chord's bulge of an inflated obstacle, or L rose over the period),
    and the shortened one is clear and lowers L."""
    scene, chair, gains = example_1
    dt = 1.0
    run = simulate(scene, chair, gains, (*EXAMPLE_1_START, 0.785), EXAMPLE_1_GOAL, mode="sampled", dt=dt)
    assert run.adjusted_steps > 0
    controller = Controller(scene, chair, gains, EXAMPLE_1_GOAL, dt=dt)
    radius = 10.0 + chair.protective_radius
    fractions = np.linspace(0.0, 1.0, 41)[1:]

    def arc_gap(pose, v_right: float, v_left: float) -> float:
        ends = [advance_pose(chair, pose, v_right, v_left, f * dt) for f in fractions]
        return min(math.hypot(x - 50.0, y - 50.0) for x, y, _ in ends) - radius

    scaled = 0
    for i in range(len(run.trace) - 1):
        pose = (run.trace.x[i], run.trace.y[i], run.trace.theta[i])
        command = controller.command(*pose)
        if command.scale == 1.0 or command.blocked:
            continue
        scaled += 1
        full_right, full_left = command.v_right / command.scale, command.v_left / command.scale
        x_full, y_full, _ = advance_pose(chair, pose, full_right, full_left, dt)
        full_is_risky = arc_gap(pose, full_right, full_left) < 0.25 * math.hypot(
            x_full - pose[0], y_full - pose[1]) or controller.command(x_full, y_full, 0.0).L > command.L
        assert full_is_risky
        assert arc_gap(pose, command.v_right, command.v_left) > 0.0
        x, y, _ = advance_pose(chair, pose, command.v_right, command.v_left, dt)
        assert controller.command(x, y, 0.0).L <= command.L
    assert scaled == run.adjusted_steps


def test_batch_matches_single_runs(example_1) -> None:
    scene, chair, gains = example_1
    thetas = np.linspace(-3.0, 3.0, 7)
    starts = np.column_stack([np.full(7, 10.0), np.full(7, 10.0), thetas])
    batch = simulate_batch(scene, chair, gains, starts, EXAMPLE_1_GOAL, mode="paper", dt=0.05)
    for i, theta in enumerate(thetas):
        single = simulate(scene, chair, gains, (10.0, 10.0, theta), EXAMPLE_1_GOAL, mode="paper", dt=0.05,
                          record=False)
        assert batch.status[i] == single.status.value
        assert batch.steps[i] == single.steps
        assert batch.time_s[i] == pytest.approx(single.time_s)
        assert batch.final_poses[i] == pytest.approx((*single.final_pose[:2], batch.final_poses[i][2]))


def test_several_chairs_with_their_own_goals() -> None:
    from planner import ChairGeometry, Gains

    chair = ChairGeometry(0.56, 0.17, 0.3, 5.0)
    scene = Scene.from_arrays([5.0], [5.0], [1.0], [0.01])
    starts = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 3.0], [0.0, 10.0, -1.0]])
    goals = np.array([[10.0, 10.0], [0.0, 10.0], [10.0, 0.0]])
    batch = simulate_batch(scene, chair, Gains(1.0, 0.01, 1.0), starts, goals)
    assert list(batch.status) == ["arrived"] * 3
    assert np.hypot(*(batch.final_poses[:, :2] - goals).T).max() <= 0.05 * chair.protective_radius


def test_a_saddle_in_front_of_the_obstacle_is_reported_as_a_stall() -> None:
    """Start, obstacle and goal collinear with a heading that keeps the chair on the line: the chair
    runs into the saddle of L in front of the obstacle and stops there (the paper's collinear caveat)."""
    from planner import ChairGeometry, Gains

    chair = ChairGeometry(0.56, 0.17, 0.3, 5.0)
    scene = Scene.from_arrays([5.0], [0.0], [1.0], [0.01])
    result = simulate(scene, chair, Gains(1.0, 0.01, 1.0), (0.0, 0.0, 0.0), (10.0, 0.0), mode="sampled")
    assert result.status is Status.STALLED
    assert "stalled at (" in result.reason
    x, y, _ = result.final_pose
    assert x < 5.0 - 1.0 - chair.protective_radius and abs(y) < 1e-6
