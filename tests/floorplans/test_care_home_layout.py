"""The care home's geometry obeys the rules that make it usable by a routed chair.

Everything is computed from care_home.json: doorways are found as gaps between collinear wall segments
(generate_care_home.doorways, itself checked on a small plan below) and their clear widths measured
from the wall ends and thicknesses.
"""

from __future__ import annotations

import math
from typing import Any

import pytest

from floorplans import FloorPlan, load_plan, parse_plan
from floorplans.generate_care_home import STORE_POINTS, Doorway, doorways, loose_wall_ends
from floorplans.planning import reachability_warnings

REQUIRED_DESTINATIONS = [
    "entrance",
    "dining room",
    "lounge",
    "tea room",
    "washroom",
    "nurse station",
    "bedroom 1",
]
ROUTING_DOOR_MARGIN = 0.25  # a door the chair must use is at least 2 r_w + 0.25 m (routing needs ~2 r_w + 0.15)
STANDING_MARGIN = 0.15  # destinations keep r_w + 0.15 m from every obstacle and wall
# 6 bedrooms and washroom off the corridor, dining room and hall onto it, lounge from it and from the hall,
# dining room from the hall, tea room from the dining room, nurse station from the hall, the front door.
PASSABLE_DOORWAYS = 15


@pytest.fixture(scope="module")
def plan() -> FloorPlan:
    return load_plan("care_home")


@pytest.fixture(scope="module")
def r_w(plan: FloorPlan) -> float:
    assert plan.chair is not None
    return plan.chair.protective_radius


@pytest.fixture(scope="module")
def doors(plan: FloorPlan) -> list[Doorway]:
    return doorways(plan)


def nearest_door(doors: list[Doorway], x: float, y: float) -> Doorway:
    return min(doors, key=lambda door: math.dist(door.centre, (x, y)))


def test_care_home_is_a_real_home_in_metres(plan: FloorPlan) -> None:
    assert plan.units == "m"
    assert len(plan.obstacles) >= 40  # furniture alone; walls come on top
    assert len(plan.walls) >= 20
    names = plan.destination_names
    for name in REQUIRED_DESTINATIONS:
        assert name in names
    assert sum(name.startswith("bedroom ") for name in names) >= 4
    labels = {o.label for o in plan.obstacles}
    for furniture in ("dining table 1", "armchair 1", "sofa", "bed 1", "toilet", "nurse station desk", "planter"):
        assert furniture in labels
    assert all(o.label for o in plan.obstacles)  # every disk says what it is
    assert all(w.label for w in plan.walls)  # and every wall
    assert "wall" not in labels  # walls are segments now, no longer rows of disks


def test_care_home_chair_is_a_real_powered_wheelchair(plan: FloorPlan, r_w: float) -> None:
    chair, gains = plan.chair, plan.gains
    assert chair is not None and gains is not None
    assert chair.wheelbase == pytest.approx(0.56) and chair.wheel_radius == pytest.approx(0.17)
    assert 0.25 <= chair.eta <= 0.30
    assert 0.50 <= r_w <= 0.55
    assert chair.max_wheel_speed * chair.wheel_radius == pytest.approx(1.0, abs=0.05)  # ~1 m/s at the rim
    assert 0.5 <= gains.alpha <= 2.0 and 0.005 <= gains.beta <= 0.05 and 0.5 <= gains.chi <= 2.0


def test_walls_are_real_walls(plan: FloorPlan) -> None:
    assert all(0.12 <= w.thickness <= 0.2 for w in plan.walls)
    assert all(w.beta is None for w in plan.walls)  # the plan's gains.beta, like the furniture
    # Every piece of furniture and every destination is indoors: inside the outer walls' inner faces.
    outer = [w for w in plan.walls if w.label == "outer wall"]
    xmin = min(min(w.x1, w.x2) for w in outer) + outer[0].thickness / 2
    xmax = max(max(w.x1, w.x2) for w in outer) - outer[0].thickness / 2
    ymin = min(min(w.y1, w.y2) for w in outer) + outer[0].thickness / 2
    ymax = max(max(w.y1, w.y2) for w in outer) - outer[0].thickness / 2
    for o in plan.obstacles:
        assert xmin <= o.x - o.radius and o.x + o.radius <= xmax, o
        assert ymin <= o.y - o.radius and o.y + o.radius <= ymax, o
    for d in plan.destinations:
        assert xmin < d.x < xmax and ymin < d.y < ymax, d


def door_plan(width: float, thickness: float = 0.15) -> dict[str, Any]:
    """A 6 m square room whose south wall has one door of clear ``width`` centred at x = 3 (walls 0-4),
    and north of it a corridor (walls 5, 6) with a partition collinear with the room's east wall on its
    far side: the 3 m between the two is crossed by a corridor wall, so it is no door."""
    half = width / 2 + thickness / 2
    wall = {"thickness": thickness}
    return {
        "name": "door test",
        "units": "m",
        "walls": [
            {"x1": 0.0, "y1": 0.0, "x2": 3.0 - half, "y2": 0.0, **wall},
            {"x1": 6.0, "y1": 0.0, "x2": 3.0 + half, "y2": 0.0, **wall},  # drawn towards the door
            {"x1": 6.0, "y1": 0.0, "x2": 6.0, "y2": 6.0, **wall},
            {"x1": 6.0, "y1": 6.0, "x2": 0.0, "y2": 6.0, **wall},
            {"x1": 0.0, "y1": 6.0, "x2": 0.0, "y2": 0.0, **wall},
            {"x1": -2.0, "y1": 7.0, "x2": 10.0, "y2": 7.0, **wall},
            {"x1": -2.0, "y1": 9.0, "x2": 10.0, "y2": 9.0, **wall},
            {"x1": 6.0, "y1": 9.0, "x2": 6.0, "y2": 11.0, **wall},
        ],
        "destinations": [{"name": "inside", "x": 3.0, "y": 3.0}],
    }


@pytest.mark.parametrize("width", [0.8, 1.3, 1.8])
def test_doorways_are_found_with_their_clear_width(width: float) -> None:
    plan = parse_plan(door_plan(width))
    found = doorways(plan)
    assert len(found) == 1
    assert found[0].width == pytest.approx(width)
    assert found[0].centre == pytest.approx((3.0, 0.0))


def test_a_wall_that_stops_short_is_a_loose_end() -> None:
    data = door_plan(1.4)
    data["walls"] = data["walls"][:5]  # the room alone: every end is joined or frames the door
    assert loose_wall_ends(parse_plan(data)) == []
    data["walls"][2]["y2"] = 5.7  # the east wall misses the north wall: a 0.15 m slit
    ends = loose_wall_ends(parse_plan(data))
    assert len(ends) == 2 and "walls[2]: end (6, 5.7) is loose" in ends[0] and "(6, 6)" in ends[1]


def test_doors_are_wide_enough_for_routing_or_plainly_too_narrow(
    plan: FloorPlan, r_w: float, doors: list[Doorway]
) -> None:
    passable = [door for door in doors if door.width >= 2 * r_w]
    narrow = [door for door in doors if door.width < 2 * r_w]
    # No door in between: every door the chair may use leaves room for routing's margin.
    assert all(door.width >= 2 * r_w + ROUTING_DOOR_MARGIN for door in passable), [d.width for d in passable]
    assert len(passable) == PASSABLE_DOORWAYS
    # The narrow ones are the store rooms' doors, one each.
    assert len(narrow) == len(STORE_POINTS)
    assert {id(nearest_door(doors, *point)) for point in STORE_POINTS.values()} == {id(door) for door in narrow}


def test_rooms_the_chair_must_reach_have_doors_of_at_least_1_3_m(plan: FloorPlan, doors: list[Doorway]) -> None:
    for destination in plan.destinations:
        if destination.name in STORE_POINTS:
            continue
        door = nearest_door(doors, destination.x, destination.y)
        assert door.width >= 1.3, (destination.name, door)


def test_the_front_door_is_the_only_opening_in_the_outer_walls(plan: FloorPlan, doors: list[Doorway]) -> None:
    xmin, ymin, xmax, ymax = plan.bounds()

    def on_outline(door: Doorway) -> bool:
        x, y = door.centre
        return min(x - xmin, xmax - x, y - ymin, ymax - y) < 0.2

    on_outline_doors = [door for door in doors if on_outline(door)]
    assert len(on_outline_doors) == 1
    entrance = plan.destination("entrance")
    assert math.dist(on_outline_doors[0].centre, (entrance.x, entrance.y)) < 2.0


def test_every_wall_end_is_joined_or_frames_a_door(plan: FloorPlan) -> None:
    assert loose_wall_ends(plan) == []


def test_furniture_stands_clear_of_walls(plan: FloorPlan) -> None:
    for o in plan.obstacles:
        for w in plan.walls:
            assert w.distance(o.x, o.y) >= o.radius + w.thickness / 2, (o, w)


def test_destinations_leave_room_for_the_chair(plan: FloorPlan, r_w: float) -> None:
    assert plan.clearance_problems(r_w + STANDING_MARGIN) == []


def test_store_points_leave_room_for_the_chair(plan: FloorPlan, r_w: float) -> None:
    # A chair could stand in each store; a refusal is about the door, not about the point.
    stores = [{"name": name, "x": x, "y": y} for name, (x, y) in STORE_POINTS.items()]
    data = {**plan.to_dict(), "destinations": stores}
    assert parse_plan(data).clearance_problems(r_w + STANDING_MARGIN) == []


def test_every_destination_is_reachable_and_the_stores_are_not(plan: FloorPlan) -> None:
    # Issue 11: the shipped plan once offered the linen store, which its own chairs can never enter.
    assert reachability_warnings(plan) == []
    stores = [{"name": name, "x": x, "y": y} for name, (x, y) in STORE_POINTS.items()]
    with_stores = parse_plan({**plan.to_dict(), "destinations": [*plan.to_dict()["destinations"], *stores]})
    warned = reachability_warnings(with_stores)
    assert len(warned) == len(STORE_POINTS)
    for name, text in zip(STORE_POINTS, warned, strict=True):
        assert f"destination {name!r} cannot be reached" in text and "no gap wide enough" in text
