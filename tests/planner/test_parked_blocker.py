"""A chair parked where it bars every way to a goal does not move by itself: a simulation (and so a service
pre-flight) ends that trip ``rejected`` at once, naming the parked chair, instead of waiting for it."""

from __future__ import annotations

import math
import time

from planner import ChairGeometry, FleetSettings, Gains, Scene, Status, simulate_fleet

CHAIR = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.28, max_wheel_speed=5.9)
# A 12 x 8 m floor with a wall at x = 6 and its only door at y 3.2-4.8.
WALLS = [[0, 0, 12, 0, 0.2, 0.01], [12, 0, 12, 8, 0.2, 0.01], [12, 8, 0, 8, 0.2, 0.01], [0, 8, 0, 0, 0.2, 0.01],
         [6, 0, 6, 3.2, 0.12, 0.01], [6, 4.8, 6, 8, 0.12, 0.01]]
SCENE = Scene.from_arrays([], [], [], [], walls=WALLS)


def test_a_chair_parked_in_the_only_door_rejects_the_trip_at_once_naming_it() -> None:
    began = time.perf_counter()
    result = simulate_fleet(SCENE, [(CHAIR, (2.0, 4.0, 0.0), (10.0, 4.0))], Gains(), dt=0.05,
                            parked=[(CHAIR, (6.0, 4.0, math.pi / 2))], parked_labels=["chair 17 (Mr Lee's)"])
    elapsed = time.perf_counter() - began
    run = result.chairs[0]
    assert run.status is Status.REJECTED, run.reason
    assert "chair 17 (Mr Lee's)" in run.reason and "(6.0, 4.0)" in run.reason, run.reason
    assert run.time_s < 1.0  # rejected on its first tick: it did not drive to the door to wait there
    # Before, the chair waited for the parked one until the traffic wait limit (300 chair-s).
    assert elapsed < 60.0


def test_the_default_label_counts_the_parked_chair_after_the_moving_ones() -> None:
    result = simulate_fleet(SCENE, [(CHAIR, (2.0, 4.0, 0.0), (10.0, 4.0))], Gains(), dt=0.05,
                            parked=[(CHAIR, (6.0, 4.0, 0.0))])
    assert result.chairs[0].status is Status.REJECTED and "chair 1, parked at" in result.chairs[0].reason


def test_a_parked_chair_beside_the_door_is_driven_past() -> None:
    result = simulate_fleet(SCENE, [(CHAIR, (2.0, 4.0, 0.0), (10.0, 4.0))], Gains(), dt=0.05,
                            parked=[(CHAIR, (7.0, 1.5, 0.0))])
    assert result.chairs[0].arrived, result.chairs[0].reason


def test_a_chair_bound_for_the_door_lets_the_chair_bound_through_it_go_first() -> None:
    # Chair 0's goal is the door; parked there, it would leave chair 1, bound through it, no way at all. It
    # waits off chair 1's way until chair 1 is through, then parks.
    result = simulate_fleet(SCENE, [(CHAIR, (4.0, 4.0, 0.0), (6.0, 4.0)), (CHAIR, (1.0, 1.5, 0.0), (10.0, 4.0))],
                            Gains(), dt=0.05, settings=FleetSettings())
    first, second = result.chairs
    assert first.arrived and second.arrived, (first.reason, second.reason)
    assert "letting chair 1 reach its place first" in [w.reason for w in first.waits], first.waits
    assert result.min_pair_distance > 0


def test_a_chair_that_parked_in_the_door_before_another_set_out_rejects_that_trip() -> None:
    # Parked in the door before chair 1's trip began, chair 0 is a standing chair like any other.
    result = simulate_fleet(SCENE, [(CHAIR, (1.0, 1.5, 0.0), (10.0, 4.0))], Gains(), dt=0.05,
                            parked=[(CHAIR, (6.0, 4.0, 0.0))], parked_labels=["chair 0"])
    run = result.chairs[0]
    assert run.status is Status.REJECTED and "chair 0, parked at (6.0, 4.0)" in run.reason, run.reason
