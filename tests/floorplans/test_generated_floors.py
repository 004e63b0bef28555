"""The generated floors of the liveness benchmark: valid plans, reproducible, places a chair can reach, and trip
sets that send every chair from a place of its own to a place of its own."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from floorplans import parse_plan
from floorplans.generate_floors import KINDS, SPACING, generate_floor, trip_set
from floorplans.planning import parking_problems, plan_chair, reachability_warnings

SEEDS = range(1, 13)


@pytest.mark.parametrize("kind", KINDS)
def test_every_generated_floor_is_a_valid_plan_whose_places_a_chair_can_reach(kind: str) -> None:
    for seed in SEEDS:
        floor = generate_floor(kind, seed)
        assert floor.plan.name.startswith(f"{kind} {seed}:")
        assert len(floor.places) >= 4, (kind, seed, floor.places)
        gaps = [math.dist(a[:2], b[:2]) for k, a in enumerate(floor.places) for b in floor.places[k + 1:]]
        assert min(gaps) >= SPACING - 1e-3, (kind, seed)
        if kind != "furnished":  # furniture strewn at random may enclose a place; the benchmark finds those
            assert reachability_warnings(floor.plan) == [], (kind, seed)
        # What the plan round-trips to is the same plan (it is what the service would store).
        assert parse_plan(floor.plan.model_dump(mode="json", exclude_none=True)) == floor.plan
        # Every place can be parked on facing its heading (a table place a chair would have to reverse into is
        # left out), so that the plan is one the service accepts.
        chair = plan_chair(floor.plan)
        assert chair is not None
        assert parking_problems(floor.plan, [chair]) == [], (kind, seed)


def test_the_same_kind_and_seed_give_the_same_floor_and_other_seeds_other_floors() -> None:
    for kind in KINDS:
        assert generate_floor(kind, 3) == generate_floor(kind, 3)
        assert generate_floor(kind, 3).plan != generate_floor(kind, 4).plan


def test_an_unknown_kind_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="unknown floor kind 'maze'"):
        generate_floor("maze", 1)


@pytest.mark.parametrize("kind", KINDS)
def test_a_trip_set_sends_each_chair_from_a_place_of_its_own_to_another(kind: str) -> None:
    for seed in SEEDS:
        floor = generate_floor(kind, seed)
        trips = trip_set(floor, seed)
        starts = [start[:2] for start, _ in trips]
        goals = [goal[:2] for _, goal in trips]
        assert len(set(starts)) == len(starts) and len(set(goals)) == len(goals), (kind, seed)
        assert all(start != goal for start, goal in zip(starts, goals, strict=True)), (kind, seed)
        assert 2 <= len(trips) <= 12, (kind, seed)
        places = {place[:2] for place in floor.places}
        assert set(starts) <= places and set(goals) <= places
        assert all(abs(start[2]) <= math.pi + 1e-4 for start, _ in trips)  # headings rounded to 4 places
        if floor.starts:  # the dining floor: a rush one way or the other, between the bays and the tables
            bays = {p[:2] for p in floor.starts}
            assert set(starts) <= bays or set(goals) <= bays, (kind, seed)
        else:  # two places stay free, so chairs can swap places by way of them
            assert len(trips) <= len(floor.places) - 2
        assert trip_set(floor, seed) == trips


def test_the_command_line_prints_the_plan_and_refuses_an_unknown_kind() -> None:
    done = subprocess.run([sys.executable, "-m", "floorplans.generate_floors", "ring", "2"], capture_output=True,
                          text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    assert parse_plan(json.loads(done.stdout)) == generate_floor("ring", 2).plan
    refused = subprocess.run([sys.executable, "-m", "floorplans.generate_floors", "maze", "2"], capture_output=True,
                             text=True, timeout=60, check=False)
    assert refused.returncode == 2 and "kind" in refused.stderr
