"""Routed LbCS (beyond the paper) and walls as line segments."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from planner import (
    ChairGeometry,
    Controller,
    Gains,
    InvalidParameter,
    NoRoute,
    Route,
    Router,
    Scene,
    Status,
    advance_pose,
    kernels,
    routing,
    simulate,
)
from planner.simulation import _Inflated

from .conftest import chairs, gains

CHAIR = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.28, max_wheel_speed=5.9)
GAINS = Gains(alpha=1.0, beta=0.01, chi=1.0)


def wall_clearances(scene: Scene, chair: ChairGeometry, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Gap between the chair's disk and every obstacle at each point, by numpy (independent of kernels)."""
    return np.array([scene.clearances(x, y, chair.protective_radius) for x, y in zip(xs, ys, strict=True)])


def cup(open_towards_start: bool = True) -> Scene:
    """A U of walls around (5, 0), open towards x < 5: LbCS from (0, 0) to (10, 0) is trapped inside."""
    walls = [[6.5, -2.0, 6.5, 2.0, 0.15, 0.01], [3.5, 2.0, 6.5, 2.0, 0.15, 0.01], [3.5, -2.0, 6.5, -2.0, 0.15, 0.01]]
    return Scene.from_arrays([], [], [], [], walls=walls)


def doorway(width: float) -> Scene:
    """A closed 6 m × 6 m room spanning x 5…11, y −3…3, whose west wall has a door of clear `width`
    centred at y = 1."""
    half = width / 2 + 0.075  # the wall's half thickness eats into the opening
    t, b = 0.15, 0.01
    walls = [[5.0, -3.0, 5.0, 1.0 - half, t, b], [5.0, 1.0 + half, 5.0, 3.0, t, b],
             [5.0, 3.0, 11.0, 3.0, t, b], [11.0, 3.0, 11.0, -3.0, t, b], [11.0, -3.0, 5.0, -3.0, t, b]]
    return Scene.from_arrays([], [], [], [], walls=walls)


def test_wall_potential_and_gradient_match_the_minimum_distance_form() -> None:
    """W = ½(|x − P(x)|² − (r_w + t/2)²), ∇W = x − P(x): f, g are the gradient of L by finite differences."""
    scene = Scene.from_arrays([], [], [], [], walls=[[0.0, 0.0, 4.0, 1.0, 0.2, 0.05]])
    ob = _Inflated.of(scene, CHAIR)

    def lyapunov(x: float, y: float) -> float:
        return kernels.evaluate(x, y, 6.0, 5.0, 1.0, *ob.args(), x, y, 0.0)[0]

    for x, y in [(1.0, 2.0), (-1.5, 0.5), (5.0, -1.0), (2.0, -1.2)]:
        L, f, g, w, _ = kernels.evaluate(x, y, 6.0, 5.0, 1.0, *ob.args(), x, y, 0.0)
        # Closest point of the segment, by brute force along it.
        along = np.linspace(0, 1, 200001)
        px, py = 4.0 * along, 1.0 * along
        d2 = np.min((x - px) ** 2 + (y - py) ** 2)
        H = 0.5 * ((x - 6.0) ** 2 + (y - 5.0) ** 2)
        W = 0.5 * (d2 - (CHAIR.protective_radius + 0.1) ** 2)
        assert w == pytest.approx(W, rel=1e-6)
        assert L == pytest.approx(H + H * 0.05 / W, rel=1e-6)
        h = 1e-6
        assert f == pytest.approx((lyapunov(x + h, y) - lyapunov(x - h, y)) / (2 * h), rel=1e-5, abs=1e-6)
        assert g == pytest.approx((lyapunov(x, y + h) - lyapunov(x, y - h)) / (2 * h), rel=1e-5, abs=1e-6)


def test_plain_lbcs_is_trapped_in_a_cup_and_the_route_gets_out() -> None:
    scene = cup()
    plain = simulate(scene, CHAIR, GAINS, (0.0, 0.0, 0.0), (10.0, 0.0))
    assert plain.status is Status.STALLED
    routed = simulate(scene, CHAIR, GAINS, (0.0, 0.0, 0.0), (10.0, 0.0), route=True)
    assert routed.status is Status.ARRIVED, routed.reason
    assert len(routed.waypoints) >= 2
    trace = routed.trace
    assert wall_clearances(scene, CHAIR, trace.x, trace.y).min() > 0
    # L decreases along each leg (it may jump when the target switches to the next waypoint).
    same_leg = np.diff(trace.waypoint) == 0
    assert np.all(np.diff(trace.L)[same_leg] <= 0)
    assert np.all(trace.L_dot <= 0)
    # The chair does not stop at waypoints: it is still moving when it switches.
    switches = np.flatnonzero(np.diff(trace.waypoint) > 0)
    assert switches.size == len(routed.waypoints) - 1
    speeds = np.hypot(np.diff(trace.x), np.diff(trace.y)) / np.diff(trace.t)
    assert np.all(speeds[switches] > 0.1 * speeds.max())


def test_route_is_close_to_the_shortest_way_round() -> None:
    scene = cup()
    route = Router(scene, CHAIR.protective_radius).route((0.0, 0.0), (10.0, 0.0))
    # Shortest way: round a corner of the U at (6.5, ±2) inflated by r_w + t/2; a lower bound is the
    # two straight lines via that corner.
    corner = 2.0 + CHAIR.protective_radius + 0.075
    lower = math.dist((0, 0), (6.5, corner)) + math.dist((6.5, corner), (10, 0))
    assert lower <= route.length <= 1.15 * lower
    assert route.narrowest_gap > CHAIR.protective_radius


def test_doorway_wide_enough_is_used_and_too_narrow_is_refused_with_the_widths() -> None:
    start, goal = (0.0, -2.0, 0.0), (9.0, -1.5)
    wide = simulate(doorway(1.4), CHAIR, GAINS, start, goal, route=True)
    assert wide.status is Status.ARRIVED, wide.reason
    assert wall_clearances(doorway(1.4), CHAIR, wide.trace.x, wide.trace.y).min() > 0
    narrow = simulate(doorway(0.8), CHAIR, GAINS, start, goal, route=True)
    assert narrow.status is Status.REJECTED
    assert narrow.steps == 0
    assert narrow.reason.startswith("no gap wide enough for this chair: narrowest ")
    narrowest = float(narrow.reason.split("narrowest ")[1].split(" m")[0])
    needed = float(narrow.reason.split("chair needs ")[1].split(" m")[0])
    assert narrowest == pytest.approx(0.8, abs=0.25)
    assert needed > 2 * CHAIR.protective_radius


def test_a_route_asked_to_keep_clear_keeps_clear_where_there_is_room_and_a_door_s_middle_where_not() -> None:
    r = CHAIR.protective_radius
    keep = 0.45
    # In the open: a table (a 1 m disk) on the straight line; the shortest route grazes it.
    table = Scene.from_arrays([5.0], [0.2], [1.0], [0.01])
    router = Router(table, r)
    shortest = router.route((0.0, 0.0), (10.0, 0.0))
    roomy = router.route((0.0, 0.0), (10.0, 0.0), keep_clear=keep)
    assert shortest.narrowest_gap - r < keep - 0.1
    assert roomy.narrowest_gap - r >= keep - routing.SHORTCUT_SLACK - router.cell
    assert roomy.length <= 1.1 * shortest.length
    # Through a door 0.3 m wider than the chair: 0.15 m each side at most, so along its middle.
    door = doorway(2 * r + 0.3)
    router = Router(door, r)
    start, goal = (2.0, -2.0), (8.0, -2.0)
    hugging = router.route(start, goal)
    middle = router.route(start, goal, keep_clear=keep)
    assert middle.narrowest_gap - r >= 0.15 - routing.SHORTCUT_SLACK - router.cell
    assert middle.narrowest_gap > hugging.narrowest_gap + 0.04
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(InvalidParameter, match="keep_clear"):
            router.route(start, goal, keep_clear=bad)


def test_enclosed_destination_is_refused_at_once() -> None:
    ring = [[3.0, -3.0, 3.0, 3.0, 0.15, 0.01], [3.0, 3.0, 9.0, 3.0, 0.15, 0.01],
            [9.0, 3.0, 9.0, -3.0, 0.15, 0.01], [9.0, -3.0, 3.0, -3.0, 0.15, 0.01]]
    scene = Scene.from_arrays([], [], [], [], walls=ring)
    result = simulate(scene, CHAIR, GAINS, (0.0, 0.0, 0.0), (6.0, 0.0), route=True)
    assert result.status is Status.REJECTED
    assert result.reason.startswith("destination enclosed")
    with pytest.raises(NoRoute):
        Router(scene, CHAIR.protective_radius).route((0.0, 0.0), (6.0, 0.0))


def test_a_stall_mid_run_triggers_one_reroute() -> None:
    """A route whose first plan leads into the cup (as a stale plan might): the chair stalls there, and
    simulate plans once more from where it stopped and arrives."""
    scene = cup()

    class FirstPlanIntoTheCup(Router):
        calls = 0

        def route(self, start, goal, **options):  # type: ignore[no-untyped-def]
            self.calls += 1
            if self.calls == 1:
                return Route(np.array([[4.5, 0.0], goal]), 0.0, 0.0, 0.0)
            return super().route(start, goal, **options)

    router = FirstPlanIntoTheCup(scene, CHAIR.protective_radius)
    result = simulate(scene, CHAIR, GAINS, (0.0, 0.0, 0.0), (10.0, 0.0), route=True, router=router)
    assert router.calls == 2
    assert result.reroutes == 1
    assert result.status is Status.ARRIVED, result.reason
    assert "re-routed once after a stall" in result.reason
    assert wall_clearances(scene, CHAIR, result.trace.x, result.trace.y).min() > 0
    assert np.all(np.diff(result.trace.t) > 0)


def test_live_controller_follows_a_route() -> None:
    scene = cup()
    router = Router(scene, CHAIR.protective_radius)
    route = router.route((0.0, 0.0), (10.0, 0.0))
    controller = Controller(scene, CHAIR, GAINS, (10.0, 0.0), dt=0.05, waypoints=route.waypoints)
    pose = (0.0, 0.0, 0.0)
    remaining = [controller.distance_remaining(*pose[:2])]
    for _ in range(4000):
        command = controller.command(*pose)
        if command.arrived:
            break
        assert not command.blocked
        assert abs(command.v_right) <= CHAIR.v_right_max and abs(command.v_left) <= CHAIR.v_left_max
        pose = advance_pose(CHAIR, pose, command.v_right, command.v_left, 0.05)
        assert scene.min_clearance(pose[0], pose[1], CHAIR.protective_radius) > 0
        remaining.append(controller.distance_remaining(*pose[:2]))
    assert command.arrived
    assert remaining[0] == pytest.approx(route.length, rel=1e-6)
    assert remaining[-1] < 0.05


@st.composite
def walled_scenes(draw: st.DrawFn, chair: ChairGeometry) -> tuple[Scene, tuple, tuple]:
    disks = draw(st.integers(0, 5))
    walls = draw(st.integers(1, 4))
    xs = [draw(st.floats(0.0, 10.0)) for _ in range(disks)]
    ys = [draw(st.floats(0.0, 10.0)) for _ in range(disks)]
    radii = [draw(st.floats(0.1, 1.0)) for _ in range(disks)]
    rows = []
    for _ in range(walls):
        x1, y1 = draw(st.floats(0.0, 10.0)), draw(st.floats(0.0, 10.0))
        angle, length = draw(st.floats(-math.pi, math.pi)), draw(st.floats(0.5, 6.0))
        rows.append([x1, y1, x1 + length * math.cos(angle), y1 + length * math.sin(angle),
                     draw(st.floats(0.05, 0.3)), draw(st.floats(0.001, 0.2))])
    scene = Scene.from_arrays(xs, ys, radii, [0.01] * disks, walls=rows)

    def free_point() -> tuple[float, float]:
        x, y = draw(st.floats(-1.0, 11.0)), draw(st.floats(-1.0, 11.0))
        assume(scene.min_clearance(x, y, chair.protective_radius) > 1e-3)
        return x, y

    start, goal = free_point(), free_point()
    return scene, (*start, draw(st.floats(-math.pi, math.pi))), goal


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(chair=chairs(), gain=gains(), data=st.data(), route=st.booleans(), mode=st.sampled_from(["sampled", "paper"]))
def test_invariants_hold_with_walls_and_routes(chair: ChairGeometry, gain: Gains, data: st.DataObject,
                                               route: bool, mode: str) -> None:
    scene, start, goal = data.draw(walled_scenes(chair))
    dt = 0.05 if mode == "sampled" else 0.1
    result = simulate(scene, chair, gain, start, goal, mode=mode, dt=dt, route=route, max_time=120.0)
    assert result.status in set(Status)
    assert result.reason
    if result.status is Status.REJECTED:
        assert route and result.steps == 0
        return
    trace = result.trace
    assert np.all(np.abs(trace.v_right) <= chair.v_right_max)
    assert np.all(np.abs(trace.v_left) <= chair.v_left_max)
    assert np.all(trace.L_dot <= 0)
    same_leg = np.diff(trace.waypoint) == 0
    assert np.all(np.diff(trace.L)[same_leg] <= 0)
    assert wall_clearances(scene, chair, trace.x, trace.y).min() > 0
    assert result.min_clearance > 0
    assert result.time_s <= 2 * 120.0 + dt


def test_router_cache_builds_each_grid_once_and_routes_are_remembered() -> None:
    from planner import RouterCache

    cache = RouterCache(size=2)
    scene = cup()
    first = cache.get(("cup", 1, CHAIR.protective_radius), scene, CHAIR.protective_radius)
    assert cache.get(("cup", 1, CHAIR.protective_radius), scene, CHAIR.protective_radius) is first
    route = first.route((0.0, 0.0), (10.0, 0.0))
    assert first.route((0.0, 0.0), (10.0, 0.0)) is route
    # A new plan version is a new grid; the least recently used entry goes when the cache is full.
    cache.get(("cup", 2, CHAIR.protective_radius), scene, CHAIR.protective_radius)
    cache.get(("cup", 3, CHAIR.protective_radius), scene, CHAIR.protective_radius)
    assert cache.get(("cup", 1, CHAIR.protective_radius), scene, CHAIR.protective_radius) is not first


def test_router_cache_is_bounded_by_the_cells_it_holds_not_only_by_count() -> None:
    from planner import RouterCache

    scene = cup()
    one = RouterCache().get("probe", scene, CHAIR.protective_radius)
    cells = one.grid.nx * one.grid.ny
    cache = RouterCache(size=16, max_cells=int(2.5 * cells))  # room for two such grids, not three
    routers = [cache.get(("cup", k), scene, CHAIR.protective_radius) for k in range(3)]
    assert cache.cells() == 2 * cells
    assert cache.get(("cup", 2), scene, CHAIR.protective_radius) is routers[2]
    assert cache.get(("cup", 0), scene, CHAIR.protective_radius) is not routers[0]  # the oldest went
    # One grid past the bound on its own is still kept (the search needs it), alone.
    tiny = RouterCache(max_cells=1)
    first = tiny.get("a", scene, CHAIR.protective_radius)
    assert tiny.get("a", scene, CHAIR.protective_radius) is first
    tiny.get("b", scene, CHAIR.protective_radius)
    assert tiny.cells() == cells


def test_long_legs_are_split_so_far_targets_do_not_trap_the_chair_in_doorways() -> None:
    router = Router(doorway(1.4), CHAIR.protective_radius)
    route = router.route((0.0, -2.0), (9.0, -1.5))
    legs = np.hypot(*np.diff(np.vstack([[0.0, -2.0], route.waypoints]), axis=0).T)
    assert legs.max() <= router.max_leg + 1e-9


def test_comfort_ramp_limits_speeding_up_but_never_slowing_down() -> None:
    ramped = ChairGeometry(0.56, 0.17, 0.28, 5.9, max_wheel_accel=2.0)
    scene = cup()
    result = simulate(scene, ramped, GAINS, (0.0, 0.0, 0.0), (10.0, 0.0), route=True)
    assert result.status is Status.ARRIVED, result.reason
    trace = result.trace
    speed = np.maximum(np.abs(trace.v_right), np.abs(trace.v_left))
    assert speed[0] <= 2.0 * 0.05 + 1e-12  # from rest
    assert np.all(np.diff(speed)[:-1] <= 2.0 * 0.05 + 1e-9)
    assert np.all(trace.L_dot <= 0)


@settings(max_examples=25, deadline=None)
@given(gap=st.floats(0.001, 0.025), along=st.floats(1.5, 8.5), keep_clear=st.sampled_from([0.0, 0.45]))
def test_a_chair_left_nearer_a_wall_than_the_margins_gets_a_route_that_takes_it_no_nearer(
        gap: float, along: float, keep_clear: float) -> None:
    # Harness seed 348 (2026-12-21): driving left a chair 7 mm from its protective disk touching the hall wall,
    # nearer than the router's tightest margin (5 % of r_w). A* counts the start itself as free but no cell round
    # it, so every route from there failed ("no gap wide enough"), and the chair waited at the wall for good.
    t = 0.2
    walls = [[0, 0, 10, 0, t, 0.01], [10, 0, 10, 6, t, 0.01], [10, 6, 0, 6, t, 0.01], [0, 6, 0, 0, t, 0.01]]
    scene = Scene.from_arrays([], [], [], [0.01], walls=walls)
    r = CHAIR.protective_radius
    low, high = 0.0, 2.0  # the start's y where its disk's gap to the wall y = 0 is `gap`
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if scene.min_clearance(along, mid, r) < gap else (low, mid)
    start = (along, high)
    router = Router(scene, r)
    route = router.route(start, (5.0, 4.0), keep_clear=keep_clear)
    points = [start, *map(tuple, route.waypoints)]
    stands = router.sight(start, start)
    assert stands < r * (1.0 + routing.MARGINS[-1])  # the case: nearer the wall than the tightest margin
    assert router.sight(points[0], points[1]) >= stands - 1e-9  # it leaves getting no nearer
    for a, b in itertools.pairwise(points[1:]):
        assert router.sight(a, b) > r  # and drives on clear of its protective disk
