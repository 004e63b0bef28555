"""Chairs that must get past each other on floors generated outside the project's own plans
(`floorplans.generate_floors`): each case a standoff once seen in the liveness benchmark."""

from __future__ import annotations

import math

from floorplans.generate_floors import generate_floor, trip_set
from floorplans.planning import plan_chair, plan_gains, plan_scene
from planner import ChairGeometry, Gains, Scene, Status, simulate_fleet

CHAIR = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.28, max_wheel_speed=5.9)


def run(kind: str, seed: int, chairs: list[int]):
    floor = generate_floor(kind, seed)
    gains = plan_gains(floor.plan)
    scene, chair = plan_scene(floor.plan, gains), plan_chair(floor.plan)
    assert chair is not None
    trips = [trip_set(floor, seed)[k] for k in chairs]
    return simulate_fleet(scene, [(chair, start, goal[:2]) for start, goal in trips], gains,
                          headings=[goal[2] for _, goal in trips], dt=0.05, record=False)


def test_two_chairs_swap_a_dead_end_and_an_alcove_of_a_corridor_narrow_throughout() -> None:
    """A corridor 1.93 m wide has no place where two chairs pass, so no place to make way that is not narrow:
    the chair making way goes to the part of the corridor the other does not drive, instead of standing
    where it is until the traffic wait limit ends both trips."""
    result = run("corridor", 1, [0, 1])
    assert [c.status for c in result.chairs] == [Status.ARRIVED, Status.ARRIVED], [c.reason for c in result.chairs]
    assert result.min_pair_distance > 0.0
    assert max(c.waited_s for c in result.chairs) < 60.0, [c.waits for c in result.chairs]


def test_a_chair_bound_for_the_mouth_of_a_dead_end_lets_the_one_bound_for_its_back_in_first() -> None:
    """A bay 1.7 m wide and 5 m deep off a room, two places in it one behind the other. The chair for the
    place at the mouth gets there first; parked there, it would shut the other out for good (parked chairs
    do not move). It waits off the other's way until that one is past its place, then parks."""
    t, beta = 0.15, 0.01
    walls = [[0, 0, 11, 0, t, beta], [11, 0, 11, 8, t, beta], [11, 8, 0, 8, t, beta], [0, 8, 0, 5.85, t, beta],
             [0, 4.15, 0, 0, t, beta],  # the room, open on the west at y 4.15-5.85 into the bay
             [0, 4.15, -5, 4.15, t, beta], [0, 5.85, -5, 5.85, t, beta], [-5, 4.15, -5, 5.85, t, beta]]
    scene = Scene.from_arrays([], [], [], [], walls=walls, wall_labels=("wall",) * len(walls))
    back, mouth = (-4.2, 5.0), (-1.9, 5.0)
    rows = [(CHAIR, (2.0, 5.0, math.pi), mouth), (CHAIR, (6.0, 3.0, math.pi), back)]
    result = simulate_fleet(scene, rows, Gains(), dt=0.05, record=False)
    assert [c.status for c in result.chairs] == [Status.ARRIVED, Status.ARRIVED], [c.reason for c in result.chairs]
    assert result.min_pair_distance > 0.0
    waits = result.chairs[0].waits
    assert "letting chair 1 reach its place first" in [w.reason for w in waits], waits
    assert result.chairs[1].time_s < result.chairs[0].time_s, "the chair for the back parks first"
    assert not result.chairs[1].waits, "the chair bound for the back is never held up"
