"""Several chairs on one floor (planner.fleet): no two chairs ever touch, nobody waits forever, spots and
final headings. Distances are checked here with numpy on the recorded traces, not by the kernels."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from floorplans import load_plan
from floorplans.planning import plan_chair, plan_gains, plan_scene
from planner import (
    ChairGeometry,
    Fleet,
    FleetSettings,
    Gains,
    Phase,
    Scene,
    Status,
    advance_pose,
    choose_spot,
    simulate_fleet,
)
from planner.traffic import _distance_to_polyline, refuge

CARE_HOME = load_plan("care_home")
CARE_GAINS = plan_gains(CARE_HOME)
CARE_SCENE = plan_scene(CARE_HOME, CARE_GAINS)
CARE_CHAIR = plan_chair(CARE_HOME)
assert CARE_CHAIR is not None
ENDED = {Status.ARRIVED, Status.STALLED, Status.TIMEOUT, Status.REJECTED}
DRIVING = 1  # phase code of a row driven by LbCS (planner.fleet.PHASE_CODES)
WAITING = 2  # phase code of a row spent waiting for another chair (or on the way to where it waits)


def room(width: float, depth: float, extra_walls: list[list[float]] = ()) -> list[list[float]]:
    t = 0.2
    walls = [[0, 0, width, 0, t, 0.01], [width, 0, width, depth, t, 0.01], [width, depth, 0, depth, t, 0.01],
             [0, depth, 0, 0, t, 0.01]]
    return walls + [list(w) for w in extra_walls]


def pair_gaps(result, chairs: list[ChairGeometry], dt: float, substeps: int = 8) -> float:
    """Smallest gap between two chairs' protective disks over the whole run: at every tick and at
    `substeps` points of every arc between ticks (each chair parked at its final pose once done)."""
    ticks = max(len(c.trace) for c in result.chairs)
    fractions = np.linspace(0.0, 1.0, substeps + 1)
    positions = np.empty((len(chairs), ticks, substeps + 1, 2))
    for i, (chair, run) in enumerate(zip(chairs, result.chairs, strict=True)):
        rows = run.trace
        for k in range(ticks):
            if k < len(rows):
                pose = tuple(rows[k, 1:4])
                vr, vl = rows[k, 4], rows[k, 5]
            else:
                pose, vr, vl = run.final_pose, 0.0, 0.0
            for m, fraction in enumerate(fractions):
                positions[i, k, m] = advance_pose(chair, pose, vr, vl, fraction * dt)[:2]
    best = math.inf
    for i in range(len(chairs)):
        for j in range(i + 1, len(chairs)):
            d = np.hypot(*(positions[i] - positions[j]).transpose(2, 0, 1))
            best = min(best, float(d.min()) - chairs[i].protective_radius - chairs[j].protective_radius)
    return best


def assert_fleet_invariants(result, chairs: list[ChairGeometry], scene: Scene, dt: float,
                            settings_: FleetSettings) -> None:
    assert result.min_pair_distance > 0.0
    # The filter keeps the pair margin on swept regions; the independent check must agree (rounding aside).
    assert pair_gaps(result, chairs, dt) > settings_.pair_margin - 1e-6
    for chair, run in zip(chairs, result.chairs, strict=True):
        assert run.status in ENDED
        assert run.reason
        if run.status is Status.STALLED:
            assert "chair" not in run.reason, "a chair must never end stalled because of another chair"
        rows = run.trace
        if not len(rows):
            continue
        assert np.all(np.abs(rows[:, 4]) <= chair.v_right_max + 1e-12)
        assert np.all(np.abs(rows[:, 5]) <= chair.v_left_max + 1e-12)
        driving = rows[:, 9] == DRIVING
        assert np.all(rows[driving, 7] <= 0.0), "dL/dt ≤ 0 while driving by LbCS"
        if scene.count:
            gaps = np.array([scene.min_clearance(x, y, chair.protective_radius) for x, y in rows[:, 1:3]])
            assert gaps.min() > 0.0


@st.composite
def floors(draw: st.DrawFn) -> tuple[Scene, list[ChairGeometry], list[tuple], list[tuple], list]:
    width, depth = draw(st.sampled_from([(10.0, 8.0), (12.0, 6.0), (14.0, 9.0)]))
    extra = []
    if draw(st.booleans()):
        # An inner wall with a door one chair wide (x = width / 2, door from y = door to door + 1.4).
        door = draw(st.floats(1.0, depth - 2.4))
        extra = [[width / 2, 0.0, width / 2, door, 0.12, 0.01], [width / 2, door + 1.4, width / 2, depth, 0.12, 0.01]]
    count = draw(st.integers(0, 4))
    disks = [(draw(st.floats(1.0, width - 1.0)), draw(st.floats(1.0, depth - 1.0)), draw(st.floats(0.15, 0.5)))
             for _ in range(count)]
    scene = Scene.from_arrays([d[0] for d in disks], [d[1] for d in disks], [d[2] for d in disks], [0.01],
                              walls=room(width, depth, extra))
    n = draw(st.integers(2, 6))
    sizes = [ChairGeometry(wheelbase=0.5, wheel_radius=0.15, eta=0.25, max_wheel_speed=5.0),
             ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.28, max_wheel_speed=5.9)]
    chairs = [sizes[draw(st.integers(0, 1))] for _ in range(n)]
    # Starts and goals from a lattice 1.3 m apart (two chairs' disks never overlap), clear of obstacles.
    lattice = [(x, y) for x in np.arange(0.8, width - 0.5, 1.3) for y in np.arange(0.8, depth - 0.5, 1.3)
               if scene.min_clearance(x, y, 0.53) > 0.05]
    assume(len(lattice) >= 2 * n)
    picks = draw(st.lists(st.integers(0, len(lattice) - 1), min_size=2 * n, max_size=2 * n, unique=True))
    starts = [(*lattice[k], draw(st.floats(-math.pi, math.pi))) for k in picks[:n]]
    goals = [lattice[k] for k in picks[n:]]
    headings = [draw(st.one_of(st.none(), st.floats(-math.pi, math.pi))) for _ in chairs]
    return scene, chairs, starts, goals, headings


NAMED_CHAIR = re.compile(r"\bchair (\d+)\b")


def waiting_cycle_at_timeouts(result) -> list[str]:
    """Traffic timeouts that only ended a waiting cycle: at the instant a chair gave up for traffic, follow whom
    it waited for, whom that chair waited for then, and so on (each wait's reason names the chair). The chain
    must end at a chair that was not waiting — parked, or driving — and never come back round: a ring of chairs
    each waiting for the next is a deadlock the coordinator must break itself, not the wait limit."""
    problems = []
    for index, run in enumerate(result.chairs):
        if not run.traffic_timeout:
            continue
        at = run.time_s
        chain, said = [index], [run.reason]
        named = NAMED_CHAIR.search(run.reason.partition(": ")[2])
        while named is not None:
            other = int(named.group(1))
            if other in chain:
                ring = " → ".join(f"chair {k}" for k in [*chain, other])
                problems.append(f"chair {index} timed out at {at:g} s, ending a waiting cycle {ring} ("
                                + "; ".join(f"chair {k}: {text}" for k, text in zip(chain, said, strict=True)) + ")")
                break
            chain.append(other)
            them = result.chairs[other]
            if them.time_s < at - 1e-9:
                break  # its trip had ended: it stood parked, and a parked chair waits for nobody
            covering = [w for w in them.waits if w.start_s - 1e-9 <= at <= w.end_s + 1e-9]
            if not covering:
                break  # not waiting: it was driving
            said.append(covering[-1].reason)
            named = NAMED_CHAIR.search(covering[-1].reason)
    return problems


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                                                  HealthCheck.data_too_large])
@given(floor=floors(), dt=st.sampled_from([0.05, 0.1, 0.25]))
def test_random_floors_keep_chairs_apart_and_every_chair_ends(floor, dt: float) -> None:
    scene, chairs, starts, goals, headings = floor
    fleet_settings = FleetSettings(traffic_wait_s=60.0)
    result = simulate_fleet(scene, [(c, s, g) for c, s, g in zip(chairs, starts, goals, strict=True)], Gains(),
                            headings=headings, dt=dt, settings=fleet_settings, max_time=400.0)
    assert_fleet_invariants(result, chairs, scene, dt, fleet_settings)
    # Bounded: nobody is left driving or waiting when the run ends.
    assert result.time_s <= 400.0 + dt + 1e-9
    for run, heading in zip(result.chairs, headings, strict=True):
        if run.status is Status.ARRIVED and heading is not None:
            assert abs(math.remainder(run.final_pose[2] - heading, 2 * math.pi)) <= math.radians(5.0) + 1e-9
    # No traffic timeout only ended a ring of chairs waiting for each other.
    assert waiting_cycle_at_timeouts(result) == []


# ----- named cases ----------------------------------------------------------------------------------------

CHAIR = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.28, max_wheel_speed=5.9)


def run_named(scene: Scene, rows, **kwargs):
    dt = kwargs.pop("dt", 0.05)
    fleet_settings = kwargs.pop("settings", FleetSettings())
    result = simulate_fleet(scene, rows, Gains(), dt=dt, settings=fleet_settings, **kwargs)
    chairs = [r[0] for r in rows]
    assert_fleet_invariants(result, chairs, scene, dt, fleet_settings)
    return result


def assert_waited_before_the_passage(scene: Scene, result, chairs: list[ChairGeometry]) -> None:
    """The one chair that waited did so outside the one-way passage (the fleet's PassageMap of the floor):
    at no tick of its wait, on its way to where it waits included, was its centre in a narrow place, and
    where it waited kept its disk clear of every point at which the other chair drove through the passage."""
    (waiter,) = [k for k, run in enumerate(result.chairs) if run.waits]
    (other,) = [k for k in range(len(chairs)) if k != waiter]
    passages = Fleet(scene, Gains()).passages(chairs[waiter].protective_radius)
    rows = result.chairs[waiter].trace
    waiting = rows[rows[:, 9] == WAITING]
    assert len(waiting), "the wait is in the trace"
    assert not passages.narrow_along(waiting[:, 1:3]).any(), "it waits before the passage, not inside it"
    driven = result.chairs[other].trace[:, 1:3]
    through = driven[passages.narrow_along(driven)]
    assert len(through), "the other chair drove through the passage"
    gap = np.hypot(waiting[:, None, 0] - through[None, :, 0], waiting[:, None, 1] - through[None, :, 1]).min()
    assert gap > chairs[waiter].protective_radius + chairs[other].protective_radius, gap


def test_head_on_in_a_corridor_one_chair_wide() -> None:
    # Two rooms joined by a corridor 1.4 m wide and 6 m long: two chairs cannot pass in it.
    corridor = [[4, 0, 4, 3.3, 0.12, 0.01], [4, 4.7, 4, 8, 0.12, 0.01], [10, 0, 10, 3.3, 0.12, 0.01],
                [10, 4.7, 10, 8, 0.12, 0.01], [4, 3.3, 10, 3.3, 0.12, 0.01], [4, 4.7, 10, 4.7, 0.12, 0.01]]
    scene = Scene.from_arrays([], [], [], [], walls=room(14, 8, corridor),
                              wall_labels=("outer",) * 4 + ("corridor wall",) * 6)
    result = run_named(scene, [(CHAIR, (1.5, 4.0, 0.0), (12.5, 4.0)), (CHAIR, (12.5, 4.2, math.pi), (1.5, 4.0))])
    assert all(run.arrived for run in result.chairs)
    waited = [run for run in result.chairs if run.waits]
    assert len(waited) == 1, "one chair waits for the other, outside the corridor"
    assert "waiting for chair" in waited[0].waits[0].reason
    assert "corridor wall" in waited[0].waits[0].reason
    assert_waited_before_the_passage(scene, result, [CHAIR, CHAIR])


def test_two_chairs_through_one_doorway_in_opposite_directions() -> None:
    door = [[6, 0, 6, 3.2, 0.12, 0.01], [6, 4.8, 6, 8, 0.12, 0.01]]
    scene = Scene.from_arrays([], [], [], [], walls=room(12, 8, door))
    result = run_named(scene, [(CHAIR, (2.0, 4.0, 0.0), (10.0, 4.0)), (CHAIR, (10.0, 4.3, math.pi), (2.0, 4.0))])
    assert all(run.arrived for run in result.chairs)
    assert sum(1 for run in result.chairs if run.waited_s > 0) == 1
    assert_waited_before_the_passage(scene, result, [CHAIR, CHAIR])


@pytest.mark.parametrize("leaver_priority", [0.0, 1.0])
def test_two_chairs_swap_places_through_a_doorway_whoever_has_priority(leaver_priority: float) -> None:
    # Chair 0 stands by the door and leaves through it; chair 1 comes the other way to take its place. Once
    # (the care home's dining-room door) the later chair, given priority, had chair 0 make way
    # while chair 0 still held the door: each waited for the other until both timed out.
    door = [[6, 0, 6, 3.2, 0.12, 0.01], [6, 4.8, 6, 8, 0.12, 0.01]]
    scene = Scene.from_arrays([], [], [], [], walls=room(12, 8, door))
    result = run_named(scene, [(CHAIR, (4.6, 4.0, 0.0), (10.0, 4.0)), (CHAIR, (10.0, 4.0, math.pi), (4.6, 4.0))],
                       priorities=[leaver_priority, 1.0 - leaver_priority])
    assert [run.status for run in result.chairs] == [Status.ARRIVED, Status.ARRIVED], \
        [run.reason for run in result.chairs]


def test_a_chair_asked_to_make_way_without_a_way_out_is_not_waited_for_until_the_wait_limit() -> None:
    # Hypothesis's example, four of its six chairs: chair 2 parks at its goal by the west wall; chair 3 (bound
    # north past it) and chair 1 (bound for a point beside it) meet there, where chair 3, hemmed in by the wall
    # and chairs 1 and 2, cannot make way. Neither may wait for the other until the wait limit (60 s). Chair 3
    # faces north on its place in the corner (in the example south, its back to the wall: no chair that drives
    # forwards can park so, and that trip is refused now).
    walls = room(10.0, 8.0, [[5.0, 0.0, 5.0, 1.5, 0.12, 0.01], [5.0, 2.9, 5.0, 8.0, 0.12, 0.01]])
    scene = Scene.from_arrays([4.5786, 2.2575, 8.0], [1.2151, 2.1611, 5.1527], [0.2, 0.1855, 0.2231], [0.01],
                              walls=walls)
    small = ChairGeometry(wheelbase=0.5, wheel_radius=0.15, eta=0.25, max_wheel_speed=5.0)
    rows = [(CHAIR, (0.8, 6.0, 0.0), (6.0, 6.0)), (small, (3.4, 6.0, 0.0), (0.8, 3.4)),
            (CHAIR, (2.1, 4.7, -1.906), (0.8, 4.7)), (small, (2.1, 3.4, 0.1168), (0.8, 7.3))]
    result = run_named(scene, rows, headings=[None, 1.6059, None, 1.5708], dt=0.25,
                       settings=FleetSettings(traffic_wait_s=60.0), max_time=400.0)
    assert waiting_cycle_at_timeouts(result) == []
    assert [run.status for run in result.chairs] == [Status.ARRIVED] * 4, [run.reason for run in result.chairs]
    # Chair 1's place beside chair 2 would shut chair 3 in: chair 1 lets chair 3 by before it parks, so the two
    # never meet where neither can make way.
    assert "letting chair 3 reach its place first" in [w.reason for w in result.chairs[1].waits]
    assert not any("chair 1" in w.reason for w in result.chairs[3].waits), result.chairs[3].waits


def test_a_chair_making_way_by_a_door_goes_to_a_place_it_can_reach() -> None:
    # Hypothesis's example (2026-12-21): a wall at x = 6 with a door at y 3.14-4.54. Chair 3 parks at its goal
    # by the door's east side; chair 0, coming east through the door, meets chair 1 beside its goal north of
    # chair 3 and asks it to make way. The nearest refuge as the crow flies lay west of the wall, through the
    # door chair 0 stood in: chair 1 could not drive there, held where it was, and both waited 60 s until
    # the wait limit ended both trips. A refuge is now one the chair can reach past the chairs standing still.
    walls = room(12.0, 6.0, [[6.0, 0.0, 6.0, 3.14, 0.12, 0.01], [6.0, 4.54, 6.0, 6.0, 0.12, 0.01]])
    scene = Scene.from_arrays([], [], [], [0.01], walls=walls)
    small = ChairGeometry(wheelbase=0.5, wheel_radius=0.15, eta=0.25, max_wheel_speed=5.0)
    trips = [((4.7, 2.1), (11.2, 0.8)), ((9.9, 2.1), (7.3, 4.7)), ((3.4, 4.7), (0.8, 0.8)),
             ((9.9, 3.4), (7.3, 3.4)), ((4.7, 0.8), (0.8, 2.1)), ((11.2, 4.7), (11.2, 3.4))]
    rows = [(CHAIR if k == 0 else small, (*start, 0.0), goal) for k, (start, goal) in enumerate(trips)]
    # Without chair 1's heading (0.0 in the example): coming in from the side to turn onto it, chair 1 lets
    # chair 0 by first and is never asked to make way.
    result = run_named(scene, rows, headings=[None, None, None, None, None, None],
                       settings=FleetSettings(traffic_wait_s=60.0), max_time=400.0)
    assert waiting_cycle_at_timeouts(result) == []
    assert [run.status for run in result.chairs] == [Status.ARRIVED] * 6, [run.reason for run in result.chairs]
    making_way = [w for w in result.chairs[1].waits if w.reason == "making way for chair 0"]
    assert making_way, [w.reason for w in result.chairs[1].waits]
    # It made way east of the wall, the side it stood on, and its wait ended before any wait limit.
    rows1 = result.chairs[1].trace
    during = rows1[(rows1[:, 0] >= making_way[0].start_s) & (rows1[:, 0] <= making_way[0].end_s)]
    assert (during[:, 1] > 6.0).all()
    assert making_way[0].end_s - making_way[0].start_s < 60.0


def test_a_refuge_is_one_the_chair_can_reach_past_the_chairs_standing_still() -> None:
    # The scene above at the moment chair 1 was asked to make way: chair 0 in the door, chair 3 parked.
    walls = room(12.0, 6.0, [[6.0, 0.0, 6.0, 3.14, 0.12, 0.01], [6.0, 4.54, 6.0, 6.0, 0.12, 0.01]])
    fleet = Fleet(Scene.from_arrays([], [], [], [0.01], walls=walls), Gains())
    radius = 0.4717
    standing = np.array([[6.2, 3.78, 0.53], [7.3, 3.4, radius]])
    line = np.array([[6.2, 3.78], [6.8, 4.37], [7.31, 4.47], [7.78, 4.39], [8.58, 3.68], [9.89, 2.24], [11.2, 0.8]])
    here = (6.84, 4.76)
    args = (fleet.router(radius), fleet.passages(radius), here, [line], 1.2, standing)
    crow_flies = refuge(*args)
    reachable = refuge(*args, reach_from=here, blocking=standing)
    assert crow_flies is not None and crow_flies[0] < 6.0, crow_flies  # behind the wall: what went wrong
    assert reachable is not None and reachable[0] > 6.0, reachable
    assert _distance_to_polyline(np.array([reachable]), line)[0] >= 1.2
    route = fleet.router(radius).route(here, reachable, extra=standing)  # drivable past both chairs
    assert route.waypoints.shape[0] >= 1


def test_head_on_in_the_open_the_chairs_pass_each_other() -> None:
    scene = Scene.from_arrays([], [], [], [], walls=room(12, 8))
    result = run_named(scene, [(CHAIR, (2.0, 4.0, 0.0), (10.0, 4.0)), (CHAIR, (10.0, 4.0, math.pi), (2.0, 4.0))])
    assert all(run.arrived for run in result.chairs)


def test_four_way_crossing_in_the_care_home_hall() -> None:
    half = math.pi / 2
    rows = [(CARE_CHAIR, (16.5, 2.5, half), (16.5, 11.0)), (CARE_CHAIR, (16.5, 11.0, -half), (16.5, 2.5)),
            (CARE_CHAIR, (12.5, 6.0, 0.0), (21.0, 8.5)), (CARE_CHAIR, (21.0, 8.5, math.pi), (12.5, 6.0))]
    result = simulate_fleet(CARE_SCENE, rows, CARE_GAINS)
    assert_fleet_invariants(result, [r[0] for r in rows], CARE_SCENE, 0.05, FleetSettings())
    assert all(run.arrived for run in result.chairs), [run.reason for run in result.chairs]


def test_eight_chairs_to_the_dining_room_at_once_each_to_its_own_spot() -> None:
    park = CARE_HOME.destination("chair park").spot_poses()
    dining = CARE_HOME.destination("dining room").spot_poses()
    assert len(park) >= 8 and len(dining) >= 8
    spots: list[int] = []
    for _ in range(8):
        spot = choose_spot(dining, CARE_CHAIR.protective_radius, np.empty((0, 3)), spots)
        assert spot is not None
        spots.append(spot)
    assert sorted(spots) == list(range(8))
    rows = [(CARE_CHAIR, park[i], dining[spots[i]][:2]) for i in range(8)]
    result = simulate_fleet(CARE_SCENE, rows, CARE_GAINS, headings=[dining[s][2] for s in spots], record=True)
    assert_fleet_invariants(result, [r[0] for r in rows], CARE_SCENE, 0.05, FleetSettings())
    assert all(run.arrived for run in result.chairs), [run.reason for run in result.chairs]
    for run, spot in zip(result.chairs, spots, strict=True):
        x, y, theta = dining[spot]
        assert math.hypot(run.final_pose[0] - x, run.final_pose[1] - y) < 0.1
        assert abs(math.remainder(run.final_pose[2] - theta, 2 * math.pi)) <= math.radians(5.0)


def test_a_spot_where_a_chair_is_parked_is_not_chosen_and_a_goal_there_is_refused() -> None:
    dining = CARE_HOME.destination("dining room").spot_poses()
    r = CARE_CHAIR.protective_radius
    standing = np.array([[dining[0][0] + 0.3, dining[0][1], r]])
    assert choose_spot(dining, r, standing) == 1
    assert choose_spot(dining, r, standing, claimed=[1]) == 2
    everywhere = np.array([[x, y, r] for x, y, _ in dining])
    assert choose_spot(dining, r, everywhere) is None
    fleet = Fleet(CARE_SCENE, CARE_GAINS)
    fleet.place("parked", CARE_CHAIR, dining[0])
    fleet.place("sent", CARE_CHAIR, (16.5, 6.0, 0.0))
    why = fleet.start_trip("sent", dining[0][:2])
    assert why is not None and "chair parked stands at the goal" in why
    result = simulate_fleet(CARE_SCENE, [(CARE_CHAIR, (16.5, 6.0, 0.0), dining[0][:2])], CARE_GAINS,
                            parked=[(CARE_CHAIR, dining[0])])
    assert result.chairs[0].status is Status.REJECTED
    assert "parked at the goal" in result.chairs[0].reason


def test_a_parked_chair_in_a_corridor_is_routed_round_or_waited_for_with_a_reason() -> None:
    # A corridor 2.6 m wide: room to pass a chair parked against one side, none past one in the middle.
    walls = room(14, 2.8)
    side = run_named(Scene.from_arrays([], [], [], [], walls=walls), [(CHAIR, (1.0, 1.4, 0.0), (13.0, 1.4))],
                     parked=[(CHAIR, (7.0, 0.75, 0.0))])
    assert side.chairs[0].arrived
    # In the middle of a corridor one chair wide plus a bit: no way past; it waits, says why, gives up.
    narrow = Scene.from_arrays([], [], [], [], walls=room(14, 1.7))
    blocked = run_named(narrow, [(CHAIR, (1.0, 0.85, 0.0), (13.0, 0.85))], parked=[(CHAIR, (7.0, 0.85, 0.0))],
                        settings=FleetSettings(traffic_wait_s=20.0))
    run = blocked.chairs[0]
    assert run.status in (Status.TIMEOUT, Status.REJECTED)
    assert "chair 1" in run.reason


def test_a_final_heading_is_reached_by_turning_in_place() -> None:
    scene = Scene.from_arrays([], [], [], [], walls=room(8, 6))
    for heading in (0.0, 1.2, math.pi, -2.0):
        result = run_named(scene, [(CHAIR, (2.0, 3.0, 0.0), (6.0, 3.0))], headings=[heading])
        run = result.chairs[0]
        assert run.arrived
        assert abs(math.remainder(run.final_pose[2] - heading, 2 * math.pi)) <= math.radians(5.0)
        assert math.hypot(run.final_pose[0] - 6.0, run.final_pose[1] - 3.0) < 0.1
        turning = run.trace[run.trace[:, 9] == 3]
        if abs(heading) > 0.5:
            assert len(turning), "the turn is done in place at the end"
            # In place: wheels opposite (the axle centre does not move).
            assert np.allclose(turning[:, 4], -turning[:, 5])


def test_two_chairs_side_by_side_go_through_a_door_in_single_file() -> None:
    # Side by side in the hall, both bound through the dining room door (1.9 m, too narrow for two): the same
    # way, both may hold its passage, but abreast at the door the LbCS push between them would shove one against
    # the jamb and wedge it there. The one behind (here level: the later claim) follows the other through.
    dining = CARE_HOME.destination("dining room").spot_poses()
    rows = [(CARE_CHAIR, (16.0, 5.2, math.pi), dining[0][:2]), (CARE_CHAIR, (16.0, 6.6, math.pi), dining[1][:2])]
    result = simulate_fleet(CARE_SCENE, rows, CARE_GAINS, headings=[dining[0][2], dining[1][2]], record=True)
    assert_fleet_invariants(result, [r[0] for r in rows], CARE_SCENE, 0.05, FleetSettings())
    assert all(run.arrived for run in result.chairs), [run.reason for run in result.chairs]
    follows = [w.reason for run in result.chairs for w in run.waits if w.reason.startswith("following chair")]
    assert len(follows) == 1 and "the dining room wall" in follows[0], follows


def test_chairs_wait_for_each_other_with_a_reason_on_the_fleet() -> None:
    door = [[6, 0, 6, 3.2, 0.12, 0.01], [6, 4.8, 6, 8, 0.12, 0.01]]
    scene = Scene.from_arrays([], [], [], [], walls=room(12, 8, door), wall_labels=("outer",) * 4 + ("door wall",) * 2)
    fleet = Fleet(scene, Gains(), dt=0.05)
    fleet.place(1, CHAIR, (2.0, 4.0, 0.0))
    fleet.place(2, CHAIR, (10.0, 4.3, math.pi))
    assert fleet.start_trip(1, (10.0, 4.0), now=0.0, check_goal=False) is None
    assert fleet.start_trip(2, (2.0, 4.0), now=0.0, check_goal=False) is None
    commands = fleet.tick(0.0)
    reasons = {c.chair: c.waiting_for for c in commands.values()}
    assert reasons[1] is None
    assert reasons[2] is not None
    assert reasons[2].startswith("waiting for chair 1 to clear the passage by the door wall at (6.0, ")
    assert commands[2].phase is Phase.WAITING and commands[2].waiting_chair == 1


def test_fleet_cli_prints_one_json_line_and_exits_zero_when_all_arrive() -> None:
    command = [sys.executable, "-m", "planner", "fleet", "care_home", "--chair", "16.5,1.6,1.57:dining room",
               "--chair", "21.0,8.5,3.14:entrance", "--json"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert set(summary) >= {"chairs", "min_pair_distance", "waits"}
    assert summary["min_pair_distance"] > 0
    first = summary["chairs"][0]
    assert set(first) >= {"status", "reason", "time_s", "path_length", "spot"}
    assert first["status"] == "arrived" and first["spot"] == 0
    assert summary["chairs"][1]["status"] == "arrived"


def test_fleet_cli_refuses_bad_chairs_with_the_flag_named() -> None:
    from planner.cli import main

    assert main(["fleet", "care_home", "--chair", "16.5,1.6:dining room"]) == 2
    assert main(["fleet", "care_home", "--chair", "16.5,1.6,0"]) == 2
    assert main(["fleet", "care_home", "--chair", "16.5,1.6,0:kitchen"]) == 2


@pytest.mark.parametrize("point", [(14.0, 6.0), (19.0, 8.5), (9.5, 12.5), (5.0, 13.5), (22.0, 13.5)])
def test_doors_and_the_corridor_are_narrow_and_the_hall_is_not(point: tuple[float, float]) -> None:
    fleet = Fleet(CARE_SCENE, CARE_GAINS)
    passages = fleet.passages(CARE_CHAIR.protective_radius)
    assert passages.is_narrow(*point)
    for wide in ((16.5, 6.0), (9.5, 6.0), (26.0, 3.0)):
        assert not passages.is_narrow(*wide)


@pytest.mark.parametrize("seed", range(6))
def test_a_turn_ends_on_its_heading_when_its_commands_take_effect_late(seed: int) -> None:
    # A live chair keeps its previous command until the next one arrives: here each new command takes
    # effect a random part of a tick (up to 0.8) after the pose it was computed from was read, as when
    # the runner's ticks come late. Regression: CI saw a chair end 6° off its spot's heading; arrival was
    # judged on a pose read while the chair still turned on a fast command, then it stopped wherever
    # that command had taken it.
    rng = np.random.default_rng(seed)
    scene = Scene.from_arrays([], [], [], [], walls=room(8, 6))
    dt = 0.25  # the live tests' 40 Hz at time scale 10
    for heading in (math.pi / 2, -2.5, math.pi, -0.7):
        fleet = Fleet(scene, Gains(), dt=dt)
        pose = (2.0, 3.0, 0.0)
        fleet.place(1, CHAIR, pose)
        assert fleet.start_trip(1, (5.0, 3.0), heading=heading, now=0.0, check_goal=False) is None
        in_flight = (0.0, 0.0)
        for k in range(2000):
            command = fleet.tick(k * dt, {1: pose})[1]
            lag = float(rng.uniform(0.0, 0.8))
            pose = advance_pose(CHAIR, pose, *in_flight, lag * dt)  # the old command, until the new one lands
            if command.status is not None:
                break
            in_flight = (command.v_right, command.v_left)
            pose = advance_pose(CHAIR, pose, *in_flight, (1.0 - lag) * dt)
        assert command.status is Status.ARRIVED, command.reason
        # Where the chair stopped, not where it was last seen.
        assert abs(math.remainder(pose[2] - heading, 2 * math.pi)) <= math.radians(5.0), heading


@pytest.mark.parametrize("lag", [0.1, 0.3])
def test_a_chair_whose_commands_come_late_arrives_clear_and_within_its_link_cap(lag: float) -> None:
    # A bridged chair: every command takes effect `lag` s after the pose it was computed from was read,
    # the chair going on with its previous command meanwhile. Declared with Fleet.set_link, the lag
    # lengthens every tick's checked arc to dt + lag, and the link's speed cap holds at every tick; the
    # real path, checked finely, never touches the pillar it skims.
    scene = Scene.from_arrays([4.0], [3.35], [0.4], [0.01], walls=room(8, 6))
    dt, cap = 0.05, 3.0
    fleet = Fleet(scene, Gains(), dt=dt)
    pose = (1.5, 3.0, 0.0)
    fleet.place(1, CHAIR, pose)
    fleet.set_link(1, lag, max_wheel_speed=cap)
    assert fleet.start_trip(1, (6.5, 3.0), now=0.0, check_goal=False) is None
    pending: list[tuple[float, tuple[float, float]]] = []  # (takes effect at, wheel speeds)
    applied = (0.0, 0.0)
    t, least, checked = 0.0, math.inf, 0
    for _ in range(4000):
        command = fleet.tick(t, {1: pose})[1]
        if command.status is not None:
            break
        assert max(abs(command.v_right), abs(command.v_left)) <= cap + 1e-9
        if command.phase is Phase.DRIVING:
            # The committed arc (whose end other chairs keep clear of) is the motion over dt + lag.
            end = advance_pose(CHAIR, pose, command.v_right, command.v_left, dt + lag)
            assert command.predicted_pose == pytest.approx(end, abs=1e-9)
            checked += 1
        pending.append((t + lag, (command.v_right, command.v_left)))
        for _step in range(10):  # the real chair between ticks, finely
            t_next = t + dt / 10
            while pending and pending[0][0] <= t_next:
                applied = pending.pop(0)[1]
            pose = advance_pose(CHAIR, pose, *applied, dt / 10)
            least = min(least, scene.min_clearance(pose[0], pose[1], CHAIR.protective_radius))
            t = t_next
    assert command.status is Status.ARRIVED, command.reason
    assert least > 0.0
    assert checked > 50


def test_fleets_sharing_a_router_share_its_passage_map_until_the_grid_grows() -> None:
    # Pre-flights are many short fleet simulations of one floor: the passage map (a distance transform of
    # the whole floor) is made once per router grid, not once per simulation; a grown grid gets a new one.
    from planner.routing import Router

    router = Router(CARE_SCENE, CARE_CHAIR.protective_radius)
    first = Fleet(CARE_SCENE, CARE_GAINS, routers=lambda radius: router).passages(CARE_CHAIR.protective_radius)
    second = Fleet(CARE_SCENE, CARE_GAINS, routers=lambda radius: router).passages(CARE_CHAIR.protective_radius)
    assert second is first and first.version == router.version
    other_margin = Fleet(CARE_SCENE, CARE_GAINS, settings=FleetSettings(pair_margin=0.3),
                         routers=lambda radius: router).passages(CARE_CHAIR.protective_radius)
    assert other_margin is not first  # the map depends on the pair margin
    _, _, xmax, ymax = CARE_SCENE.bounds()
    router._extend((xmax + 20.0, ymax + 20.0))  # a route that ends outside the grid grows it
    grown = Fleet(CARE_SCENE, CARE_GAINS, routers=lambda radius: router).passages(CARE_CHAIR.protective_radius)
    assert grown is not first and grown.version == router.version > first.version
    assert grown.narrow.shape == router.grid.field.shape
