"""The paper's three examples arrive, with L decreasing along them, in both modes."""

from __future__ import annotations

import numpy as np
import pytest

from planner import ChairGeometry, Gains, Scene, Status, simulate

from .conftest import EXAMPLE_1_GOAL, EXAMPLE_1_START, point_clearances


def _plan_setup(name: str) -> tuple[Scene, ChairGeometry, Gains, tuple[float, float], tuple[float, float]]:
    from floorplans import load_plan
    from floorplans.planning import plan_chair, plan_gains, plan_scene

    plan = load_plan(name)
    chair, gains = plan_chair(plan), plan_gains(plan)
    assert chair is not None and plan.gains is not None
    scene = plan_scene(plan, gains)
    start, goal = plan.destination("start"), plan.destination("target")
    return scene, chair, gains, (start.x, start.y), (goal.x, goal.y)


RUNS = [(mode, dt, theta0) for mode, dt in [("paper", 0.01), ("paper", 0.5), ("sampled", 0.05), ("sampled", 0.2)]
        for theta0 in [0.0, 0.785, 1.5, -2.0, 3.0]
        # θ0 = 0.785 heads along the start–obstacle–target line, the collinear case the paper warns of:
        # a coarsely sampled chair lingers at the saddle of L in front of the obstacle (tested below).
        if not (mode == "sampled" and dt > 0.1 and theta0 == 0.785)]


@pytest.mark.parametrize(("mode", "dt", "theta0"), RUNS)
def test_example_1_arrives_safely(example_1, theta0: float, mode: str, dt: float) -> None:
    scene, chair, gains = example_1
    result = simulate(scene, chair, gains, (*EXAMPLE_1_START, theta0), EXAMPLE_1_GOAL, mode=mode, dt=dt)
    assert result.status is Status.ARRIVED, result.reason
    trace = result.trace
    assert np.all(np.diff(trace.L) <= 0.0)
    assert trace.L[-1] < 1e-3 * trace.L[0]
    assert point_clearances(scene, chair, trace.x, trace.y).min() > 0.0
    # The obstacle sits on the straight line: the path must go round it, so it is longer than the line.
    straight = float(np.hypot(EXAMPLE_1_GOAL[0] - EXAMPLE_1_START[0], EXAMPLE_1_GOAL[1] - EXAMPLE_1_START[1]))
    assert result.path_length > straight


def test_coarse_step_that_a_plain_rk4_drives_through_the_obstacle_is_refined(example_1) -> None:
    """θ0 = 0.785, dt = 0.5: fixed-step RK4 passes through the obstacle (clearance ≈ −13.5)."""
    scene, chair, gains = example_1
    result = simulate(scene, chair, gains, (*EXAMPLE_1_START, 0.785), EXAMPLE_1_GOAL, mode="paper", dt=0.5)
    assert result.status is Status.ARRIVED
    assert result.min_clearance > 0.0
    assert result.adjusted_steps > 0
    assert "refined" in result.reason
    steps = np.diff(result.trace.t)
    assert steps.min() < 0.5 <= steps.max() + 1e-12


def test_collinear_start_at_a_coarse_rate_is_reported_as_a_stall_at_the_saddle(example_1) -> None:
    scene, chair, gains = example_1
    result = simulate(scene, chair, gains, (*EXAMPLE_1_START, 0.785), EXAMPLE_1_GOAL, mode="sampled", dt=0.2)
    assert result.status is Status.STALLED
    x, y, _ = result.final_pose
    assert abs(x - y) < 0.5 and x < 50.0  # on the diagonal, in front of the obstacle
    assert f"stalled at ({x:.4g}, {y:.4g})" in result.reason
    assert result.min_clearance > 0.0


@pytest.mark.parametrize("name", ["paper_example_2", "paper_example_3"])
@pytest.mark.parametrize(("mode", "dt"), [("paper", 0.01), ("sampled", 0.05)])
def test_examples_2_and_3_arrive(name: str, mode: str, dt: float) -> None:
    scene, chair, gains, start, goal = _plan_setup(name)
    assert scene.count == 5
    result = simulate(scene, chair, gains, (*start, 1.0), goal, mode=mode, dt=dt)
    assert result.status is Status.ARRIVED, result.reason
    assert np.all(np.diff(result.trace.L) <= 0.0)
    assert point_clearances(scene, chair, result.trace.x, result.trace.y).min() > 0.0
