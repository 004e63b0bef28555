"""The shipped plans are solvable by the planner's plain LbCS controller.

Care home: every destination from the entrance, start heading pointing at the destination, in the
mode the service uses (sampled, 20 Hz). Paper examples: in both modes, from several start headings
(the paper says only that θ0 was "randomly generated").
"""

from __future__ import annotations

import math

import pytest

from floorplans import FloorPlan, load_plan
from floorplans.generate_paper_examples import CHECK_HEADINGS
from planner import ChairGeometry, Gains, Scene, simulate


def planner_inputs(plan: FloorPlan) -> tuple[Scene, ChairGeometry, Gains]:
    assert plan.chair is not None and plan.gains is not None
    chair = ChairGeometry(
        wheelbase=plan.chair.wheelbase,
        wheel_radius=plan.chair.wheel_radius,
        eta=plan.chair.eta,
        max_wheel_speed=plan.chair.max_wheel_speed,
    )
    gains = Gains(alpha=plan.gains.alpha, beta=plan.gains.beta, chi=plan.gains.chi)
    labels = tuple(obstacle.label or "" for obstacle in plan.obstacles)
    scene = Scene.from_arrays(*plan.obstacle_arrays(default_beta=plan.gains.beta), labels=labels)
    return scene, chair, gains


CARE_HOME = load_plan("care_home")


@pytest.mark.parametrize("name", [d.name for d in CARE_HOME.destinations if d.name != "entrance"])
def test_care_home_destination_is_reachable_from_the_entrance(name: str) -> None:
    scene, chair, gains = planner_inputs(CARE_HOME)
    start, goal = CARE_HOME.destination("entrance"), CARE_HOME.destination(name)
    heading = math.atan2(goal.y - start.y, goal.x - start.x)
    result = simulate(
        scene,
        chair,
        gains,
        (start.x, start.y, heading),
        (goal.x, goal.y),
        mode="sampled",
        dt=0.05,
        record=False,
    )
    assert result.status == "arrived", result.reason
    assert result.min_clearance > 0
    assert math.hypot(result.final_pose[0] - goal.x, result.final_pose[1] - goal.y) < 0.05
    # A nearly straight trip: the design keeps furniture off the line, so no long detours.
    assert result.path_length < 1.25 * math.hypot(goal.x - start.x, goal.y - start.y)


@pytest.mark.parametrize("mode,dt", [("paper", 0.01), ("sampled", 0.05)])
@pytest.mark.parametrize("heading", CHECK_HEADINGS, ids=lambda h: f"theta0={h:.2f}")
@pytest.mark.parametrize("example", [1, 2, 3])
def test_paper_example_arrives(example: int, heading: float, mode: str, dt: float) -> None:
    plan = load_plan(f"paper_example_{example}")
    scene, chair, gains = planner_inputs(plan)
    start, goal = plan.destination("start"), plan.destination("target")
    result = simulate(
        scene, chair, gains, (start.x, start.y, heading), (goal.x, goal.y), mode=mode, dt=dt, record=False
    )  # type: ignore[arg-type]
    assert result.status == "arrived", result.reason
    assert result.min_clearance > 0
    assert result.L_end < result.L_start
