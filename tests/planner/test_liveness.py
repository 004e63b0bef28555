"""Chairs that must get past each other on floors generated outside the project's own plans
(`floorplans.generate_floors`): each case a standoff once seen in the liveness benchmark."""

from __future__ import annotations

from floorplans.generate_floors import generate_floor, trip_set
from floorplans.planning import plan_chair, plan_gains, plan_scene
from planner import Status, simulate_fleet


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
