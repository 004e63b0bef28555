"""FloorPlan look-ups, arrays for the planner, clearance checks, bounds and JSON round trips."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from floorplans import Chair, FloorPlan, FloorPlanError, parse_plan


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

coordinates = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=1e-6, max_value=1e3, allow_nan=False, allow_infinity=False)
labels = st.none() | st.text(max_size=20)
names = st.text(min_size=1, max_size=16).filter(lambda name: name.strip() != "")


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
            obstacle["beta"] = draw(positive)
        # Keep only obstacles no destination centre is inside (that would be invalid, tested elsewhere).
        if all(math.hypot(d["x"] - obstacle["x"], d["y"] - obstacle["y"]) >= obstacle["radius"] for d in destinations):
            obstacles.append(obstacle)
    data: dict[str, Any] = {
        "name": draw(st.text(min_size=1, max_size=30)),
        "units": draw(st.sampled_from(["m", "paper"])),
        "obstacles": obstacles,
        "destinations": destinations,
    }
    if draw(st.booleans()):
        data["chair"] = {key: draw(positive) for key in ("wheelbase", "wheel_radius", "eta", "max_wheel_speed")}
    if draw(st.booleans()):
        data["gains"] = {key: draw(positive) for key in ("alpha", "beta", "chi")}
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
