"""The shipped plans are solvable by the planner.

Care home: with routing (planner.Router waypoints, then LbCS from waypoint to waypoint), in the mode the
service uses (sampled, 20 Hz), every destination from the entrance and from every other destination;
trips into the staff stores are refused before moving because their doors are too narrow. Plain LbCS
(no route) is no longer expected to reach every room from the entrance: the home has real walls and
doors now, and a potential field alone stops behind the first wall between it and the goal.

Paper examples: plain LbCS in both modes, from several start headings (the paper says only that θ0 was
"randomly generated").
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import pytest

from floorplans import FloorPlan, load_plan, parse_plan
from floorplans.generate_care_home import STORE_POINTS
from floorplans.generate_paper_examples import CHECK_HEADINGS
from floorplans.planning import parking_problems, plan_chair, plan_gains, plan_scene
from planner import ChairGeometry, Gains, Router, Scene, route_keep_clear, simulate


def planner_inputs(plan: FloorPlan) -> tuple[Scene, ChairGeometry, Gains]:
    chair = plan_chair(plan)
    assert chair is not None and plan.gains is not None
    gains = plan_gains(plan)
    return plan_scene(plan, gains), chair, gains


@dataclass(frozen=True)
class CareHome:
    plan: FloorPlan
    scene: Scene
    chair: ChairGeometry
    gains: Gains
    router: Router


CARE_HOME = load_plan("care_home")
REACHABLE = [d.name for d in CARE_HOME.destinations if d.name not in STORE_POINTS]
# The tea room → hall trips once stalled in the tea room's 1.4 m doorway: the chair switched to a
# waypoint 9.5 m away, and L = H (α + Σ β/W) scales the jambs' repulsion with H = ½|x − waypoint|², so
# the door's mouth became a local minimum. The router now splits legs longer than 4 r_w; these pairs
# are kept in the suite as the regression for it.
@pytest.fixture(scope="module")
def care_home() -> CareHome:
    scene, chair, gains = planner_inputs(CARE_HOME)
    # One router for every trip: its clearance grid is the costly part.
    return CareHome(CARE_HOME, scene, chair, gains, Router(scene, chair.protective_radius))


def pair_params() -> list[object]:
    params = []
    for start in REACHABLE:
        for goal in REACHABLE:
            if start == goal:
                continue
            params.append(pytest.param(start, goal, id=f"{start} -> {goal}"))
    return params


@pytest.mark.parametrize(("start_name", "goal_name"), pair_params())
def test_care_home_destination_is_reachable_with_routing(care_home: CareHome, start_name: str, goal_name: str) -> None:
    start, goal = care_home.plan.destination(start_name), care_home.plan.destination(goal_name)
    heading = math.atan2(goal.y - start.y, goal.x - start.x)
    result = simulate(
        care_home.scene,
        care_home.chair,
        care_home.gains,
        (start.x, start.y, heading),
        (goal.x, goal.y),
        mode="sampled",
        dt=0.05,
        route=True,
        router=care_home.router,
        record=False,
    )
    assert result.status == "arrived", result.reason
    assert result.min_clearance > 0
    assert math.hypot(result.final_pose[0] - goal.x, result.final_pose[1] - goal.y) < 0.05
    # The chair follows its route — for a speed-shaped chair, the one clear of the slow zone — with no long
    # detours around the waypoints.
    keep_clear = route_keep_clear(care_home.chair.comfort)
    route = care_home.router.route((start.x, start.y), (goal.x, goal.y), keep_clear=keep_clear)
    assert result.path_length < 1.15 * route.length


@pytest.mark.parametrize("store", list(STORE_POINTS))
@pytest.mark.parametrize("start_name", REACHABLE)
def test_store_rooms_are_refused_before_moving(care_home: CareHome, store: str, start_name: str) -> None:
    # Their 0.8 m doors are narrower than the chair's protective disk (2 r_w ≈ 1.06 m).
    start = care_home.plan.destination(start_name)
    result = simulate(
        care_home.scene,
        care_home.chair,
        care_home.gains,
        (start.x, start.y, 0.0),
        STORE_POINTS[store],
        mode="sampled",
        dt=0.05,
        route=True,
        router=care_home.router,
        record=False,
    )
    assert result.status == "rejected"
    assert result.reason.startswith("no gap wide enough"), result.reason
    narrowest = float(result.reason.split("narrowest ")[1].split(" m")[0])
    assert narrowest < 2 * care_home.chair.protective_radius
    assert result.steps == 0 and result.path_length == 0.0


def test_plain_lbcs_keeps_clearance_but_needs_routing_in_the_care_home(care_home: CareHome) -> None:
    # Without a route the paper's controller still never touches a wall or a piece of furniture, and every
    # trip ends with arrived or stalled; but the walls between the entrance and most rooms trap it.
    entrance = care_home.plan.destination("entrance")
    statuses = []
    for name in REACHABLE:
        if name == "entrance":
            continue
        goal = care_home.plan.destination(name)
        heading = math.atan2(goal.y - entrance.y, goal.x - entrance.x)
        result = simulate(
            care_home.scene,
            care_home.chair,
            care_home.gains,
            (entrance.x, entrance.y, heading),
            (goal.x, goal.y),
            mode="sampled",
            dt=0.05,
            record=False,
        )
        assert result.min_clearance > 0, name
        statuses.append(result.status)
    assert set(statuses) <= {"arrived", "stalled"}
    assert statuses.count("stalled") >= len(statuses) // 2  # the layout is meant to need routing


def test_the_planners_cli_scene_has_the_walls() -> None:
    # `python -m planner simulate care_home --route` must drive among the walls, not only the disks.
    from planner.cli import _setup, build_parser

    entrance = CARE_HOME.destination("entrance")
    args = build_parser().parse_args(
        ["simulate", "care_home", "--start", f"{entrance.x},{entrance.y},0", "--goal", "lounge", "--route"])
    cli_scene, _, gains, _, _ = _setup(args)
    assert cli_scene.walls.shape == (len(CARE_HOME.walls), 6)
    assert (cli_scene.walls == CARE_HOME.wall_array(gains.beta)).all()
    assert cli_scene.count == len(CARE_HOME.obstacles) + len(CARE_HOME.walls)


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


def test_the_care_home_s_spots_can_all_be_parked_on_facing_their_headings() -> None:
    plan = load_plan("care_home")
    chair = plan_chair(plan)
    assert chair is not None
    assert parking_problems(plan, [chair]) == []


def test_a_spot_a_chair_would_have_to_reverse_into_is_named_with_its_field() -> None:
    corners = [(0, 0), (8, 0), (8, 6), (0, 6), (0, 0)]
    box = [{"x1": x1, "y1": y1, "x2": x2, "y2": y2, "thickness": 0.2}
           for (x1, y1), (x2, y2) in itertools.pairwise(corners)]
    spots = [{"x": 2.0, "y": 1.1, "theta": math.pi / 2}, {"x": 4.0, "y": 0.9, "theta": math.pi / 2},
             {"x": 6.0, "y": 0.9, "theta": -math.pi / 2}]
    plan = parse_plan({"name": "room", "units": "m", "obstacles": [], "walls": box,
                       "destinations": [{"name": "Lounge", "x": 4.0, "y": 3.0, "spots": spots}],
                       "chair": {"wheelbase": 0.56, "wheel_radius": 0.17, "eta": 0.28, "max_wheel_speed": 5.9}})
    chair = plan_chair(plan)
    assert chair is not None
    # 1.0 m from the wall's face facing away it can come in from the side and turn; 0.8 m it cannot (the axle
    # would stand nearer the wall than the chair's disk reaches); facing the wall it drives straight in.
    ((path, message),) = parking_problems(plan, [chair])
    assert path == "destinations[0].spots[1]"
    assert "spot 1 (4, 0.9) of 'Lounge'" in message
    # A smaller chair fits where the plan's does not; a bigger one is named by its size.
    small = ChairGeometry(wheelbase=0.4, wheel_radius=0.12, eta=0.15, max_wheel_speed=5.0)
    assert parking_problems(plan, [small]) == []
    assert [p for p, _ in parking_problems(plan, [small, chair])] == ["destinations[0].spots[1]"]
