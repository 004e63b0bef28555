"""Arrival means at the spot (planner.approach, Fleet's approach and last turn): a chair that reports arrived
stands within its arrival radius of the spot's point, on the heading; a spot no chair can turn onto is
refused before anyone moves. Distances are measured here on the run's final pose."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner import ChairGeometry, Gains, Scene, Status, simulate_fleet
from planner.approach import approaches, axle_place, can_park, scene_checks
from planner.simulation import BRAKE_RADII, default_tolerance

CHAIR = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.28, max_wheel_speed=5.9)
TOLERANCE = default_tolerance(CHAIR)
HEADING_TOLERANCE = math.radians(5.0)


def room(width: float, depth: float, extra: list[list[float]] = ()) -> Scene:
    t = 0.2
    walls = [[0, 0, width, 0, t, 0.01], [width, 0, width, depth, t, 0.01], [width, depth, 0, depth, t, 0.01],
             [0, depth, 0, 0, t, 0.01], *extra]
    return Scene.from_arrays([], [], [], [], walls=walls)


def park(scene: Scene, start: tuple[float, float, float], spot: tuple[float, float], heading: float):
    run = simulate_fleet(scene, [(CHAIR, start, spot)], Gains(), headings=[heading], record=False).chairs[0]
    off = math.hypot(run.final_pose[0] - spot[0], run.final_pose[1] - spot[1])
    turn = abs(math.remainder(run.final_pose[2] - heading, 2 * math.pi))
    return run, off, turn


def test_a_spot_with_its_back_to_a_wall_is_parked_on_by_coming_in_from_the_side() -> None:
    # 1.1 m from the wall's centre line (1.0 from its face) facing into the room: straight in from behind there
    # is no room (the run-up would be in the wall), and a chair that drove in facing the wall and turned round
    # on the point ended 0.59 m out in the room, reported "arrived".
    run, off, turn = park(room(8, 6), (4.0, 4.5, -math.pi / 2), (4.0, 1.1), math.pi / 2)
    assert run.status is Status.ARRIVED, run.reason
    assert off <= TOLERANCE, off
    assert turn <= HEADING_TOLERANCE


@pytest.mark.parametrize(("start", "spot", "heading"), [
    ((1.0, 3.0, 0.0), (4.0, 3.0), math.pi / 2),  # a quarter turn at the end: was 0.092 m off
    ((1.0, 1.0, 0.0), (6.0, 5.0), 2.0),  # came in askew: was 0.090 m off
    ((6.0, 4.0, 0.0), (1.1, 3.0), 0.0),  # back to the west wall: was 0.583 m off
])
def test_a_chair_ends_its_last_turn_on_the_spot_s_point(start, spot, heading) -> None:
    # Within the arrival radius as a chair at rest is judged (BRAKE_RADII of it: the brake may carry it on).
    run, off, turn = park(room(8, 6), start, spot, heading)
    assert run.status is Status.ARRIVED, run.reason
    assert off <= BRAKE_RADII * TOLERANCE, off
    assert turn <= HEADING_TOLERANCE


def test_a_spot_no_chair_can_turn_onto_is_refused_before_it_moves() -> None:
    # 0.9 m from the wall's centre line facing away from it: the axle would stand 0.52 m from the wall's face,
    # less than the chair's 0.53 m disk, on every heading from which the chair could have driven in.
    scene = room(8, 6)
    assert not can_park(scene, CHAIR, (4.0, 0.9), math.pi / 2)
    run, _, _ = park(scene, (4.0, 4.5, -math.pi / 2), (4.0, 0.9), math.pi / 2)
    assert run.status is Status.REJECTED
    assert "cannot park on the spot at (4, 0.9)" in run.reason
    assert run.path_length == 0.0
    # Facing the wall it is parked on straight in.
    assert can_park(scene, CHAIR, (4.0, 0.9), -math.pi / 2)
    assert park(scene, (4.0, 4.5, -math.pi / 2), (4.0, 0.9), -math.pi / 2)[0].status is Status.ARRIVED


def test_the_ways_in_are_the_clear_ones_straight_in_first() -> None:
    scene = room(8, 6)
    gap, sight = scene_checks(scene, CHAIR)
    r, eta = CHAIR.protective_radius, CHAIR.eta
    open_floor = approaches((4.0, 3.0), 0.0, r, eta, gap, sight)
    assert open_floor[0].turn == 0.0 and open_floor[0].stop == pytest.approx((4.0, 3.0))
    assert {w.turn for w in open_floor} >= {0.0, math.pi / 2, -math.pi / 2, math.pi}
    by_wall = approaches((4.0, 1.1), math.pi / 2, r, eta, gap, sight)
    assert by_wall and all(w.turn != 0.0 for w in by_wall)
    for way in by_wall:
        # The stop is on the circle of radius η about the axle's place, and the turn by `turn` ends facing θ_s.
        ax, ay = axle_place((4.0, 1.1), math.pi / 2, eta)
        assert math.hypot(way.stop[0] - ax, way.stop[1] - ay) == pytest.approx(eta)
        assert gap(*way.run_up) > 0.0 and gap(*way.stop) > 0.0


@st.composite
def parking_cases(draw):
    width, depth = draw(st.floats(5.0, 9.0)), draw(st.floats(4.0, 7.0))
    extra = []
    if draw(st.booleans()):  # a partition with a door
        x = draw(st.floats(2.5, width - 2.5))
        door = draw(st.floats(1.0, depth - 2.4))
        extra = [[x, 0.0, x, door, 0.12, 0.01], [x, door + 1.4, x, depth, 0.12, 0.01]]
    scene = room(width, depth, extra)
    r = CHAIR.protective_radius + 0.15
    spot = (draw(st.floats(r, width - r)), draw(st.floats(r, depth - r)))
    start = (draw(st.floats(r, width - r)), draw(st.floats(r, depth - r)), draw(st.floats(-math.pi, math.pi)))
    heading = draw(st.floats(-math.pi, math.pi))
    return scene, start, spot, heading


@given(parking_cases())
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_a_chair_reported_arrived_is_on_its_spot_facing_its_heading(case) -> None:
    # The invariant, on rooms drawn at random: arrived means within the arrival radius (as judged at rest,
    # BRAKE_RADII of it) of the point and the heading tolerance of the heading; a trip that cannot end so
    # is refused before it moves or ends with a reason that says so.
    scene, start, spot, heading = case
    run, off, turn = park(scene, start, spot, heading)
    if run.status is Status.ARRIVED:
        assert off <= BRAKE_RADII * TOLERANCE, (off, run.reason)
        assert turn <= HEADING_TOLERANCE
    elif run.status is Status.REJECTED:
        assert run.path_length == 0.0 and run.reason
    else:
        assert run.reason
