"""FloorPlan look-ups, arrays for the planner, clearance checks, bounds and JSON round trips."""

from __future__ import annotations

import math
import unicodedata
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from floorplans import Chair, FloorPlan, FloorPlanError, limits, parse_plan


def make_plan(**overrides: Any) -> FloorPlan:
    data: dict[str, Any] = {
        "name": "model test",
        "units": "m",
        "obstacles": [
            {"x": 0.0, "y": 0.0, "radius": 1.0, "label": "pillar"},
            {"x": 4.0, "y": 0.0, "radius": 0.5, "beta": 0.2},
            {"x": -2.0, "y": 3.0, "radius": 0.25},
        ],
        "destinations": [
            {"name": "Dining Room", "x": 2.0, "y": 0.0},
            {"name": "lounge", "x": 10.0, "y": -1.0},
            {"name": "Tea room", "x": -2.0, "y": 4.0},
        ],
    }
    data.update(overrides)
    return parse_plan(data)


@pytest.mark.parametrize("query", ["dining room", "DINING ROOM", "  Dining Room ", "dInInG rOoM"])
def test_destination_lookup_ignores_case_and_blanks(query: str) -> None:
    destination = make_plan().destination(query)
    assert (destination.name, destination.x, destination.y) == ("Dining Room", 2.0, 0.0)


def test_unknown_destination_lists_the_known_ones() -> None:
    with pytest.raises(FloorPlanError) as caught:
        make_plan().destination("garden")
    assert str(caught.value) == "unknown destination 'garden'; known: Dining Room, lounge, Tea room"


def test_destination_lookup_does_not_match_prefixes() -> None:
    with pytest.raises(FloorPlanError):
        make_plan().destination("dining")


def test_obstacle_arrays_fill_in_the_default_beta() -> None:
    x, y, radius, beta = make_plan().obstacle_arrays(default_beta=0.01)
    for array in (x, y, radius, beta):
        assert array.dtype == np.float64 and array.shape == (3,)
    np.testing.assert_array_equal(x, [0.0, 4.0, -2.0])
    np.testing.assert_array_equal(y, [0.0, 0.0, 3.0])
    np.testing.assert_array_equal(radius, [1.0, 0.5, 0.25])
    np.testing.assert_array_equal(beta, [0.01, 0.2, 0.01])  # the obstacle's own beta wins
    _, _, _, other = make_plan().obstacle_arrays(default_beta=3.0)
    np.testing.assert_array_equal(other, [3.0, 0.2, 3.0])


def test_obstacle_arrays_of_an_empty_floor() -> None:
    arrays = make_plan(obstacles=[]).obstacle_arrays(default_beta=0.01)
    assert all(array.shape == (0,) and array.dtype == np.float64 for array in arrays)


@pytest.mark.parametrize("bad", [0.0, -0.01, math.nan, math.inf])
def test_obstacle_arrays_reject_a_bad_default_beta(bad: float) -> None:
    with pytest.raises(ValueError, match="default_beta"):
        make_plan().obstacle_arrays(default_beta=bad)


def test_clearance_problems_find_destinations_a_chair_cannot_stand_on() -> None:
    plan = make_plan()
    # Dining Room is 1.0 from the pillar's rim, 1.5 from the second disk's rim; Tea room 0.75 from the third.
    assert plan.clearance_problems(0.5) == []
    problems = plan.clearance_problems(0.8)
    assert len(problems) == 1
    assert "'Tea room'" in problems[0] and "obstacles[2]" in problems[0]
    assert "is 1 from the centre" in problems[0] and "0.25 + 0.8 = 1.05" in problems[0]
    problems = plan.clearance_problems(1.2)
    assert [p.split(" at ")[0] for p in problems] == [
        "destination 'Dining Room'",
        "destination 'Tea room'",
    ]
    assert "('pillar')" in problems[0]


def test_clearance_exactly_touching_is_a_problem() -> None:
    # At distance r_O + r_w the chair's disk touches the obstacle: W_k = 0, outside the controller's domain.
    plan = make_plan()
    assert any("'Dining Room'" in p for p in plan.clearance_problems(1.0))


def test_bounds_cover_disks_and_destinations() -> None:
    plan = make_plan()
    assert plan.bounds() == (-2.25, -1.0, 10.0, 4.0)
    assert plan.bounds(margin=1.5) == (-3.75, -2.5, 11.5, 5.5)
    assert make_plan(obstacles=[]).bounds() == (-2.0, -1.0, 10.0, 4.0)


WALLS: list[dict[str, Any]] = [
    {"x1": -3.0, "y1": -2.0, "x2": 12.0, "y2": -2.0, "thickness": 0.2, "label": "south wall"},
    {"x1": 12.0, "y1": -2.0, "x2": 12.0, "y2": 6.0, "thickness": 0.5, "beta": 0.3},
    {"x1": -4.0, "y1": 6.5, "x2": -4.0, "y2": 2.0, "thickness": 0.1},
]


def test_wall_array_has_the_planners_columns_and_fills_in_the_default_beta() -> None:
    rows = make_plan(walls=WALLS).wall_array(default_beta=0.01)
    assert rows.dtype == np.float64 and rows.shape == (3, 6)
    np.testing.assert_array_equal(
        rows,
        [
            [-3.0, -2.0, 12.0, -2.0, 0.2, 0.01],
            [12.0, -2.0, 12.0, 6.0, 0.5, 0.3],  # the wall's own beta wins
            [-4.0, 6.5, -4.0, 2.0, 0.1, 0.01],  # ends kept in the order given
        ],
    )
    assert make_plan(walls=WALLS).wall_array(default_beta=2.0)[:, 5].tolist() == [2.0, 0.3, 2.0]


def test_wall_array_of_a_plan_without_walls_is_empty_with_six_columns() -> None:
    rows = make_plan().wall_array(default_beta=0.01)
    assert rows.shape == (0, 6) and rows.dtype == np.float64


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_wall_array_rejects_a_bad_default_beta(bad: float) -> None:
    with pytest.raises(ValueError, match="default_beta"):
        make_plan(walls=WALLS).wall_array(default_beta=bad)


def test_wall_array_feeds_the_planners_scene() -> None:
    # The planner's CLI builds its Scene this way (planner.cli.plan_scene); the rows must be accepted as they are.
    from planner import Scene

    plan = make_plan(walls=WALLS)
    scene = Scene.from_arrays(*plan.obstacle_arrays(0.01), walls=plan.wall_array(0.01))
    assert scene.count == 6
    # Scene and FloorPlan agree on where the chair's disk touches a wall: Dining Room (2, 0) is 2 from
    # the south wall's centre line, so a chair of r_w 1.5 keeps 2 - 0.1 - 1.5 = 0.4 from it.
    assert scene.clearances(2.0, 0.0, 1.5)[3] == pytest.approx(0.4)
    assert scene.bounds() == pytest.approx(plan.bounds())  # here the walls enclose every destination


def test_clearance_problems_include_walls() -> None:
    plan = make_plan(walls=WALLS)
    # Dining Room (2, 0): 2.0 from the south wall's centre line; Tea room (-2, 4): 2.0 from the west wall's;
    # lounge (10, -1): 1.0 from the south wall, 2.0 from the east wall.
    assert plan.clearance_problems(0.5) == []
    problems = [p for p in plan.clearance_problems(0.95) if "walls[" in p]  # (Tea room is too near a disk)
    assert len(problems) == 1
    assert problems[0].startswith("destination 'lounge' at (10, -1) is 1 from the centre line of walls[0]")
    assert "('south wall') from (-3, -2) to (12, -2) thickness 0.2" in problems[0]
    assert "0.1 + 0.95 = 1.05" in problems[0]
    problems = plan.clearance_problems(1.96)
    walls_named = [p.split("centre line of ")[1].split(" ")[0] for p in problems if "centre line" in p]
    assert walls_named == ["walls[0]", "walls[0]", "walls[1]", "walls[2]"]  # Dining Room, lounge x2, Tea room


def test_clearance_exactly_touching_a_wall_is_a_problem() -> None:
    plan = make_plan(walls=[{"x1": 0.0, "y1": 2.0, "x2": 4.0, "y2": 2.0, "thickness": 0.5}])
    # Dining Room (2, 0) is 2 from the wall's centre line: 0.25 + 1.75 touches (W = 0).
    assert any("'Dining Room'" in p and "walls[0]" in p for p in plan.clearance_problems(1.75))
    assert not any("walls[0]" in p for p in plan.clearance_problems(1.7))


def test_clearance_to_a_wall_is_measured_to_its_segment_not_its_line() -> None:
    # Beyond the end of a short wall the distance is to the end point (the wall's rounded end).
    plan = make_plan(walls=[{"x1": 2.0, "y1": 1.0, "x2": 2.0, "y2": 3.0, "thickness": 0.2}])
    assert not any("walls[0]" in p for p in plan.clearance_problems(0.85))  # 1.0 from the end (2, 1)
    assert any("walls[0]" in p for p in plan.clearance_problems(0.95))


def test_bounds_cover_walls_with_half_their_thickness() -> None:
    plan = make_plan(walls=WALLS)
    # A wall reaches half its thickness beyond its ends in every direction: the east wall's 0.5 thickness
    # takes it to x 12.25 and, around its end (12, -2), to y -2.25; the thin west wall to x -4.05, y 6.55.
    assert plan.bounds() == (-4.05, -2.25, 12.25, 6.55)
    assert plan.bounds(margin=1.0) == (-5.05, -3.25, 13.25, 7.55)


def test_walls_only_plan_has_bounds() -> None:
    plan = make_plan(obstacles=[], walls=WALLS[:1])
    assert plan.bounds() == (-3.1, -2.1, 12.1, 4.0)


def test_to_dict_leaves_out_an_empty_wall_list_but_keeps_walls() -> None:
    assert "walls" not in make_plan().to_dict() and '"walls"' not in make_plan().to_json()
    assert "walls" not in make_plan(walls=[]).to_dict()
    data = make_plan(walls=WALLS).to_dict()
    assert data["walls"][0] == WALLS[0] and data["walls"][2] == WALLS[2]  # no null label or beta written
    assert parse_plan(make_plan(walls=WALLS).to_json()).walls == make_plan(walls=WALLS).walls


def test_wall_field_descriptions_give_units() -> None:
    # Schema readers (the service's upload docs) see what each number means.
    from floorplans import Wall

    for name in ("x1", "y1", "x2", "y2", "thickness"):
        assert "metres" in (Wall.model_fields[name].description or ""), name
    assert "m²" in (Wall.model_fields["beta"].description or "")


def test_chair_protective_radius_is_the_papers_r_w() -> None:
    chair = Chair(wheelbase=5.0, wheel_radius=2.0, eta=3.0, max_wheel_speed=1.0)
    assert chair.protective_radius == pytest.approx(math.sqrt(2.5**2 + 5.0**2))


def test_plans_are_immutable() -> None:
    plan = make_plan()
    with pytest.raises(ValueError, match="frozen"):
        plan.name = "other"  # type: ignore[misc]


def test_to_json_leaves_out_unset_optional_fields() -> None:
    text = make_plan().to_json()
    assert "null" not in text and '"chair"' not in text and '"label": "pillar"' in text


# ----- round trip -----------------------------------------------------------------------------------

# Within the format's limits (floorplans.limits): a box of at most 150 + 100 on each side of 0 spans ≤ 500.
coordinates = st.floats(min_value=-150, max_value=150, allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=limits.MIN_SIZE, max_value=limits.MAX_SIZE, allow_nan=False, allow_infinity=False)
gains = st.floats(min_value=limits.GAIN_RANGE[0], max_value=1e3, allow_nan=False, allow_infinity=False)
# Text as people type it: no control characters or surrogates, already in NFC (which the format applies).
text = st.text(alphabet=st.characters(exclude_categories=("Cc", "Cs")), max_size=20).filter(
    lambda value: unicodedata.normalize("NFC", value) == value)
labels = st.none() | text
names = text.filter(lambda name: name.strip() != "")


def chair_values(draw: st.DrawFn) -> dict[str, float]:
    def within(low: float, high: float) -> float:
        return draw(st.floats(min_value=low, max_value=high, allow_nan=False, allow_infinity=False))

    return {"wheelbase": within(*limits.WHEELBASE_RANGE), "wheel_radius": within(*limits.WHEEL_RADIUS_RANGE),
            "eta": within(*limits.ETA_RANGE), "max_wheel_speed": within(1e-3, limits.MAX_WHEEL_SPEED)}


def segment_distance(wall: dict[str, Any], x: float, y: float) -> float:
    dx, dy = wall["x2"] - wall["x1"], wall["y2"] - wall["y1"]
    t = min(1.0, max(0.0, ((x - wall["x1"]) * dx + (y - wall["y1"]) * dy) / (dx * dx + dy * dy)))
    return math.hypot(x - (wall["x1"] + t * dx), y - (wall["y1"] + t * dy))


@st.composite
def valid_plans(draw: st.DrawFn) -> dict[str, Any]:
    destination_names = draw(st.lists(names, min_size=1, max_size=6, unique_by=lambda name: name.strip().casefold()))
    destinations = [{"name": name, "x": draw(coordinates), "y": draw(coordinates)} for name in destination_names]
    obstacles = []
    for _ in range(draw(st.integers(min_value=0, max_value=8))):
        obstacle: dict[str, Any] = {"x": draw(coordinates), "y": draw(coordinates), "radius": draw(positive)}
        label = draw(labels)
        if label is not None:
            obstacle["label"] = label
        if draw(st.booleans()):
            obstacle["beta"] = draw(gains)
        # Keep only obstacles no destination centre is inside (that would be invalid, tested elsewhere).
        if all(math.hypot(d["x"] - obstacle["x"], d["y"] - obstacle["y"]) >= obstacle["radius"] for d in destinations):
            obstacles.append(obstacle)
    walls = []
    for _ in range(draw(st.integers(min_value=0, max_value=6))):
        wall: dict[str, Any] = {key: draw(coordinates) for key in ("x1", "y1", "x2", "y2")}
        wall["thickness"] = draw(positive)
        label = draw(labels)
        if label is not None:
            wall["label"] = label
        if draw(st.booleans()):
            wall["beta"] = draw(gains)
        # Keep only walls of positive length that no destination centre is inside (invalid, tested elsewhere).
        if math.hypot(wall["x2"] - wall["x1"], wall["y2"] - wall["y1"]) < 1e-3:
            continue
        if all(segment_distance(wall, d["x"], d["y"]) >= wall["thickness"] / 2 + 1e-6 for d in destinations):
            walls.append(wall)
    data: dict[str, Any] = {
        "name": draw(names),
        "units": draw(st.sampled_from(["m", "paper"])),
        "obstacles": obstacles,
        "destinations": destinations,
    }
    if walls or draw(st.booleans()):
        data["walls"] = walls  # sometimes an explicit empty list, which to_dict leaves out again
    if draw(st.booleans()):
        data["chair"] = chair_values(draw)
    if draw(st.booleans()):
        data["gains"] = {key: draw(gains) for key in ("alpha", "beta", "chi")}
    return data


@settings(max_examples=200, deadline=None)
@given(valid_plans())
def test_valid_plans_round_trip_through_json(data: dict[str, Any]) -> None:
    plan = parse_plan(data)
    text = plan.to_json()
    again = parse_plan(text)
    assert again == plan
    assert again.to_json() == text
    assert parse_plan(plan.to_dict()) == plan
    # Nothing is lost or invented: names are only stripped, numbers kept bit for bit.
    assert [d.name for d in again.destinations] == [d["name"].strip() for d in data["destinations"]]
    assert [o.radius for o in again.obstacles] == [o["radius"] for o in data["obstacles"]]
    walls = data.get("walls", [])
    assert [(w.x1, w.y1, w.x2, w.y2, w.thickness) for w in again.walls] == [
        (w["x1"], w["y1"], w["x2"], w["y2"], w["thickness"]) for w in walls
    ]
    assert ("walls" in plan.to_dict()) == bool(walls)
    # The planner's array carries every wall, in order, each with its own beta or the default.
    rows = again.wall_array(default_beta=0.5)
    assert rows.shape == (len(walls), 6)
    assert rows[:, 5].tolist() == [w.get("beta", 0.5) for w in walls]
    # bounds() contains every wall end, every disk and every destination.
    xmin, ymin, xmax, ymax = again.bounds()
    for w in walls:
        assert xmin <= min(w["x1"], w["x2"]) and max(w["x1"], w["x2"]) <= xmax
        assert ymin <= min(w["y1"], w["y2"]) and max(w["y1"], w["y2"]) <= ymax


@settings(max_examples=100, deadline=None)
@given(valid_plans(), st.data())
def test_breaking_one_radius_is_reported_at_that_obstacle(data: dict[str, Any], pick: st.DataObject) -> None:
    if not data["obstacles"]:
        return
    index = pick.draw(st.integers(min_value=0, max_value=len(data["obstacles"]) - 1))
    data["obstacles"][index]["radius"] = pick.draw(st.sampled_from([0.0, -1.0, math.nan, math.inf]))
    with pytest.raises(FloorPlanError) as caught:
        parse_plan(data)
    assert caught.value.paths == [f"obstacles[{index}].radius"]


@settings(max_examples=100, deadline=None)
@given(valid_plans(), st.data())
def test_breaking_one_wall_is_reported_at_that_wall(data: dict[str, Any], pick: st.DataObject) -> None:
    if not data.get("walls"):
        return
    index = pick.draw(st.integers(min_value=0, max_value=len(data["walls"]) - 1))
    wall = data["walls"][index]
    how = pick.draw(st.sampled_from(["thickness", "beta", "x1", "zero length"]))
    if how == "zero length":
        wall["x2"], wall["y2"] = wall["x1"], wall["y1"]
        expected = f"walls[{index}]"
    else:
        wall[how] = pick.draw(st.sampled_from([0.0, -1.0, math.nan, math.inf]) if how != "x1" else st.just(math.nan))
        expected = f"walls[{index}].{how}"
    with pytest.raises(FloorPlanError) as caught:
        parse_plan(data)
    assert caught.value.paths == [expected]
