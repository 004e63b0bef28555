"""Speed shaping: comfort limits at every tick, the paper's invariants kept, no jolts.

Checked from the recorded commands with numpy (finite differences of the centre point's speed and of the
yaw rate), not by the kernels' own statistics — those are checked against the same differences.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from floorplans import load_plan
from floorplans.planning import plan_chair, plan_gains, plan_scene
from planner import ChairGeometry, Gains, Router, Status, advance_pose, route_keep_clear, simulate, simulate_fleet
from planner.model import ComfortLimits, InvalidParameter, Scene
from planner.shaping import braking_distance, next_speed

from .conftest import chairs, gains, point_clearances, scenes

COMMON = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much,
                                                                         HealthCheck.too_slow])
SLACK = 1e-6


@st.composite
def comfort_limits(draw: st.DrawFn) -> ComfortLimits:
    cruise = draw(st.floats(0.3, 1.2))
    return ComfortLimits(cruise_speed=cruise, max_accel=draw(st.floats(0.2, 1.0)),
                         max_decel=draw(st.floats(0.3, 1.2)), max_jerk=draw(st.floats(0.5, 3.0)),
                         max_yaw_rate=draw(st.floats(0.3, 1.5)), max_yaw_accel=draw(st.floats(0.5, 3.0)),
                         slow_speed=draw(st.floats(0.1, cruise)), slow_clearance=draw(st.floats(0.05, 0.5)),
                         lookahead=draw(st.floats(0.3, 1.5)))


def _comfort_violations(trace, chair: ChairGeometry, limits: ComfortLimits, dt: float) -> list[str]:
    """Ticks (outside those the safety checks overrode, and the tick after, which recovers from one) whose
    commanded motion breaks a comfort limit. The chair is at rest before the first row."""
    speed = np.concatenate([[0.0], trace.speed(chair)])
    yaw = np.concatenate([[0.0], trace.yaw_rate(chair)])
    times = np.concatenate([[trace.t[0] - dt], trace.t])
    accel = np.diff(speed) / dt
    jerk = np.diff(np.concatenate([[0.0], accel])) / dt  # at rest, no acceleration either
    yaw_accel = np.diff(yaw) / dt
    excused = np.concatenate([[False], trace.overridden.astype(bool)])
    excused_next = excused | np.concatenate([[False], excused[:-1]])
    found = []
    for i in np.flatnonzero(~excused[1:]):  # accel[i] is the change into row i + 1
        if accel[i] > limits.max_accel + SLACK or -accel[i] > limits.max_decel + SLACK:
            found.append(f"t={times[i + 1]:.2f}: acceleration {accel[i]:.3g} m/s²")
        if abs(yaw_accel[i]) > limits.max_yaw_accel + SLACK and not excused_next[i + 1]:
            found.append(f"t={times[i + 1]:.2f}: yaw acceleration {yaw_accel[i]:.3g} rad/s²")
    for i in range(jerk.size):  # jerk[i] is the change of acceleration into row i + 1
        if not excused_next[max(0, i) : i + 2].any() and abs(jerk[i]) > limits.max_jerk + SLACK:
            found.append(f"t={times[i + 1]:.2f}: jerk {jerk[i]:.3g} m/s³")
    over = np.flatnonzero((speed > limits.cruise_speed + SLACK) | (np.abs(yaw) > limits.max_yaw_rate + SLACK))
    found += [f"t={trace.t[i]:.2f}: speed {speed[i]:.3g} m/s, yaw rate {yaw[i]:.3g} rad/s" for i in over]
    return found


@COMMON
@given(chair=chairs(), gain=gains(), limits=comfort_limits(), data=st.data(),
       dt=st.sampled_from([0.02, 0.05, 0.1, 0.25]))
def test_shaped_runs_keep_the_paper_invariants_and_the_comfort_limits(chair: ChairGeometry, gain: Gains,
                                                                     limits: ComfortLimits, data: st.DataObject,
                                                                     dt: float) -> None:
    chair = dataclasses.replace(chair, comfort=limits)
    scene, start, goal = data.draw(scenes(chair))
    max_time = 120.0
    result = simulate(scene, chair, gain, start, goal, mode="sampled", dt=dt, max_time=max_time)
    trace = result.trace
    assert result.status in {Status.ARRIVED, Status.STALLED, Status.TIMEOUT}
    assert result.reason
    assert len(trace) == result.steps + 1
    assert np.all(np.abs(trace.v_right) <= chair.v_right_max)
    assert np.all(np.abs(trace.v_left) <= chair.v_left_max)
    assert np.all(trace.L_dot <= 0.0)
    assert np.all(trace.L_next <= trace.L), "L must not rise over a tick for that tick's target"
    if scene.count:
        assert point_clearances(scene, chair, trace.x, trace.y).min() > 0.0
        xs, ys = [], []
        for i in range(len(trace) - 1):
            for fraction in (0.25, 0.5, 0.75):
                x, y, _ = advance_pose(chair, (trace.x[i], trace.y[i], trace.theta[i]), trace.v_right[i],
                                       trace.v_left[i], fraction * dt)
                xs.append(x)
                ys.append(y)
        if xs:
            assert point_clearances(scene, chair, np.array(xs), np.array(ys)).min() > 0.0
    assert result.time_s <= max_time + dt + 1e-9
    # The hard caps hold at every tick: cruise speed, yaw rate, lateral acceleration (speed × yaw rate).
    speed, yaw = trace.speed(chair), np.abs(trace.yaw_rate(chair))
    assert speed.max() <= limits.cruise_speed + SLACK
    assert yaw.max() <= limits.max_yaw_rate + SLACK
    assert (speed * yaw).max() <= limits.max_lateral_accel + SLACK
    # Acceleration, deceleration, jerk and yaw acceleration, at every tick the limits were not overridden at —
    # at control rates of 20 Hz and faster (at 10 Hz a jerk step is too coarse for the slowest zones).
    if dt <= 0.05:
        assert _comfort_violations(trace, chair, limits, dt) == []
    # The run's own statistics agree with the trace, and count every override the trace marks.
    assert result.comfort is not None
    assert result.comfort.overridden_ticks == int(trace.overridden.sum())
    speed = np.concatenate([[0.0], trace.speed(chair)])  # from rest
    assert result.comfort.max_accel == pytest.approx(max(0.0, float(np.max(np.diff(speed)) / dt)), abs=1e-6)


def test_an_arrival_still_turning_where_no_move_lowers_l_counts_its_stop_as_overridden() -> None:
    # Hypothesis's example (2026-12-20): at the goal, turning under a safety override (0.1 m/s at the centre),
    # no command lowered L any more, so the run ended "arrived" and stopped in one tick (-5 m/s²) — and
    # counted that stop as planned. An unplanned stop is the safety's: it must be marked and counted.
    limits = ComfortLimits(cruise_speed=1.119096806686554, max_accel=0.6536558236775314,
                           max_decel=0.54951425973185, max_jerk=2.215111557066173, max_yaw_rate=1.0,
                           max_yaw_accel=1.399553679968085, max_lateral_accel=0.5, slow_speed=1.0,
                           slow_clearance=0.25, lookahead=1.0)
    chair = ChairGeometry(wheelbase=0.9149617807961592, wheel_radius=0.28477229313592717, eta=0.19873139477500606,
                          max_wheel_speed=4.402105700408028, comfort=limits)
    scene = Scene(x=np.array([0.0, 8.260134655564638, 1.2]), y=np.array([7.640625, 0.3633834477143073,
                                                                        1.6564972302354382]),
                  radius=np.array([0.125, 0.16224125738451028, 0.99999]),
                  beta=np.array([0.2, 0.203125, 0.42691770612833996]))
    dt = 0.02
    result = simulate(scene, chair, Gains(alpha=4.402105700408028), (2.5072669219291415, 0.0, -0.6945202905716434),
                      (11.87658887131887, 0.5274512889007004), mode="sampled", dt=dt, max_time=120.0)
    assert result.status is Status.ARRIVED
    assert _comfort_violations(result.trace, chair, limits, dt) == []
    # The stop (from the last command to rest) is within the deceleration and yaw-acceleration limits, or it is
    # marked as not the profile's. (Since 2026-12-21 the profile eases off in time here and the stop is planned.)
    trace = result.trace
    last_speed, last_yaw = trace.speed(chair)[-2], abs(trace.yaw_rate(chair)[-2])
    planned = last_speed / dt <= limits.max_decel and last_yaw / dt <= limits.max_yaw_accel * (1 + 1e-9)
    assert planned or trace.overridden[-1]
    assert result.comfort is not None and result.comfort.overridden_ticks == int(trace.overridden.sum())


@COMMON
@given(v=st.floats(0.0, 1.5), a=st.floats(-1.0, 1.0), v_end=st.floats(0.0, 1.0), decel=st.floats(0.2, 1.5),
       jerk=st.floats(0.3, 3.0))
@example(v=1.125, a=-0.8125, v_end=1.0, decel=1.0, jerk=3.0)
def test_braking_distance_is_what_a_jerk_limited_brake_covers(v: float, a: float, v_end: float, decel: float,
                                                             jerk: float) -> None:
    """Integrated at fine steps: ramp the acceleration down at the jerk limit to at most −decel, and ease it
    back to zero at the jerk limit just in time to level off at v_end (or cross it while still easing). The
    distance to v_end agrees with the closed form; and no brake within −decel does it in less than
    (v² − v_end²) / 2·decel."""
    d = braking_distance(v, a, v_end, decel, jerk)
    assert d >= 0.0
    if v + max(a, 0.0) * a / (2 * jerk) <= v_end:
        assert d == 0.0
        return
    h = 2e-5
    speed, acc, travelled = v, a, 0.0
    for _ in range(2_000_000):
        # Easing off from here levels off at speed − acc²/(2·jerk) (acc < 0): start when one more step of
        # braking would level off below v_end. (Starting a step late levels off below v_end, and the speed
        # then crosses it some ms early, on a tangent: 2-4 mm short, the example below.)
        easing = acc < 0.0 and speed + acc * h - (acc - jerk * h) ** 2 / (2 * jerk) <= v_end
        target = 0.0 if easing else -decel
        acc += max(-jerk * h, min(jerk * h, target - acc))
        travelled += speed * h + 0.5 * acc * h * h
        speed += acc * h
        if (speed <= v_end and acc <= 0.0) or (easing and acc >= 0.0):
            break
    assert travelled == pytest.approx(d, rel=1e-2, abs=1e-3)
    if -decel <= a <= 0.0:
        assert d >= (v * v - v_end * v_end) / (2 * decel) - 1e-9


@COMMON
@given(cruise=st.floats(0.3, 1.2), zone_at=st.floats(0.5, 8.0), zone_speed=st.floats(0.05, 0.5),
       length=st.floats(1.0, 12.0), dt=st.sampled_from([0.02, 0.05]))
def test_the_profile_keeps_its_limits_and_meets_zones_and_the_stop(cruise: float, zone_at: float,
                                                                  zone_speed: float, length: float,
                                                                  dt: float) -> None:
    limits = ComfortLimits(cruise_speed=cruise, slow_speed=min(cruise, 0.3))
    zones = np.array([[min(zone_at, length), min(zone_at, length) + 0.5, zone_speed], [length, math.inf, 0.0]])
    v = a = s = 0.0
    speeds, accels, positions = [0.0], [0.0], [0.0]
    for _ in range(20_000):
        v1, a1, _ = next_speed(v, a, dt, s, cruise, zones, limits.max_accel, limits.max_decel, limits.max_jerk)
        s += 0.5 * (v + v1) * dt
        v, a = v1, a1
        speeds.append(v)
        accels.append(a)
        positions.append(s)
        if length - s < 1e-3 and v < limits.max_jerk * dt * dt:
            break
    speeds, accels, positions = np.array(speeds), np.array(accels), np.array(positions)
    assert positions[-1] <= length + 1e-3, "the stop is not overrun"
    assert length - positions[-1] < 1e-3, "the profile reaches the stop"
    assert np.all(np.diff(speeds) / dt <= limits.max_accel + SLACK)
    assert np.all(-np.diff(speeds) / dt <= limits.max_decel + SLACK)
    assert np.all(np.abs(np.diff(accels)) / dt <= limits.max_jerk + SLACK)
    assert speeds.max() <= cruise + SLACK
    inside = (positions >= zones[0, 0]) & (positions <= zones[0, 1])
    assert np.all(speeds[inside] <= zone_speed + 1e-4)


def test_acceleration_jerk_and_yaw_acceleration_hold_at_every_tick_in_open_scenes() -> None:
    """Open rooms with disks, no route, the default chair: every tick keeps the limits, but those where a safety
    check, a hard cap or the law's own turn (a yaw-rate change no speed factor can soften) overrode them."""
    from planner import Scene

    chair = ChairGeometry(0.56, 0.17, 0.28, 5.9, comfort=ComfortLimits())
    rng = np.random.default_rng(7)
    found: list[str] = []
    for _ in range(12):
        scene = Scene.from_arrays(rng.uniform(0, 12, 6), rng.uniform(0, 12, 6), rng.uniform(0.1, 1.5, 6), [0.05])
        points = [p for p in rng.uniform(-2, 14, (40, 2)) if scene.min_clearance(*p, chair.protective_radius) > 0.01]
        start, goal = points[0], points[1]
        result = simulate(scene, chair, Gains(), (*start, rng.uniform(-np.pi, np.pi)), goal, max_time=120.0)
        found += _comfort_violations(result.trace, chair, chair.comfort, 0.05)
    assert found == []


def _care_home() -> tuple:
    plan = load_plan("care_home")
    gains = plan_gains(plan)
    return plan, plan_scene(plan, gains), gains, dataclasses.replace(plan_chair(plan), comfort=ComfortLimits())


def test_care_home_entrance_to_lounge_has_no_jolt_and_no_wheel_running_backwards() -> None:
    """The jolts measured on this trip before speed shaping: speed jumps at waypoint switches (4–5 m/s²), the left
    wheel backwards at the start, 53.6 s for about 11 m."""
    plan, scene, gains, chair = _care_home()
    lounge = plan.destination("lounge")
    dt = 0.05
    result = simulate(scene, chair, gains, (16.5, 1.6, math.pi / 2), (lounge.x, lounge.y), route=True, dt=dt)
    assert result.status is Status.ARRIVED, result.reason
    limits = chair.comfort
    assert limits is not None
    speed = result.trace.speed(chair)
    change = np.diff(speed)
    assert change.max() <= limits.max_accel * dt + SLACK
    assert -change.min() <= limits.max_decel * dt + SLACK
    assert result.trace.v_right.min() >= 0.0 and result.trace.v_left.min() >= 0.0
    assert _comfort_violations(result.trace, chair, limits, dt) == []
    unshaped = simulate(scene, dataclasses.replace(chair, comfort=None), gains, (16.5, 1.6, math.pi / 2),
                        (lounge.x, lounge.y), route=True, dt=dt)
    assert result.time_s < 0.6 * unshaped.time_s
    assert result.min_clearance > 0.0


def test_a_turn_in_place_comes_first_when_the_goal_is_behind() -> None:
    """Starting with the goal behind it, the chair turns about its axle (wheels opposite) before it drives;
    on the way no wheel runs backwards, and L never rises."""
    chair = ChairGeometry(0.56, 0.17, 0.28, 5.9, comfort=ComfortLimits())
    from planner import Scene

    result = simulate(Scene.empty(), chair, Gains(), (0.0, 0.0, math.pi), (4.0, 0.0), dt=0.05)
    assert result.status is Status.ARRIVED, result.reason
    trace = result.trace
    turning = trace.v_right * trace.v_left < 0
    assert turning[:5].all(), "it starts by turning in place"
    first_drive = int(np.argmin(turning))
    assert not turning[first_drive:].any(), "once driving, no wheel runs backwards"
    assert np.all(np.diff(trace.L) <= 1e-12)
    assert result.comfort is not None and result.comfort.backwards_ticks == 0
    assert np.abs(trace.yaw_rate(chair)).max() <= chair.comfort.max_yaw_rate + SLACK


def test_paper_mode_ignores_the_comfort_limits() -> None:
    plan, scene, gains, chair = _care_home()
    dining = plan.destination("dining room")
    plain = simulate(scene, dataclasses.replace(chair, comfort=None), gains, (16.5, 1.6, 1.0), (dining.x, dining.y),
                     mode="paper", dt=0.1, max_time=30.0)
    shaped = simulate(scene, chair, gains, (16.5, 1.6, 1.0), (dining.x, dining.y), mode="paper", dt=0.1,
                      max_time=30.0)
    assert shaped.comfort is None
    np.testing.assert_array_equal(plain.trace.x, shaped.trace.x)
    assert plain.status == shaped.status and plain.time_s == shaped.time_s


def test_comfort_limits_are_validated_by_field() -> None:
    with pytest.raises(InvalidParameter, match="max_jerk"):
        ComfortLimits(max_jerk=0.0)
    with pytest.raises(InvalidParameter, match="slow_speed"):
        ComfortLimits(cruise_speed=0.5, slow_speed=0.6)
    with pytest.raises(InvalidParameter, match="lookahead"):
        ComfortLimits(lookahead=math.nan)


def test_shaped_chairs_in_a_fleet_arrive_without_touching_and_without_jolts() -> None:
    plan, scene, gains, chair = _care_home()
    lounge, dining = plan.destination("lounge"), plan.destination("dining room")
    rows = [(chair, (16.5, 1.6, math.pi / 2), (lounge.x, lounge.y)),
            (chair, (lounge.x, lounge.y, math.pi), (dining.x, dining.y))]
    result = simulate_fleet(scene, rows, gains, record=True)
    assert [c.status for c in result.chairs] == [Status.ARRIVED, Status.ARRIVED], [c.reason for c in result.chairs]
    assert result.min_pair_distance > 0.0
    for entry in result.chairs:
        rows = entry.trace  # t, x, y, θ, v_R, v_L, ...: the command held from each row
        speed = np.hypot(0.5 * chair.wheel_radius * (rows[:, 4] + rows[:, 5]),
                         chair.eta * chair.wheel_radius * (rows[:, 4] - rows[:, 5]) / chair.wheelbase)
        assert speed.max() <= chair.comfort.cruise_speed + SLACK
        # The fleet's safety checks may cut a command for the other chair; apart from those, smooth.
        assert np.percentile(np.abs(np.diff(speed)) / 0.05, 99) <= chair.comfort.max_decel + SLACK


def test_a_slow_zone_where_the_chair_cuts_a_corner_is_foreseen_though_the_route_keeps_clear_of_it() -> None:
    from planner.following import polyline, pursuit_path, route_zones
    from planner.simulation import _Inflated

    comfort = ComfortLimits()
    chair = dataclasses.replace(ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.28, max_wheel_speed=5.9),
                                comfort=comfort)
    # A right-angle corner round a post at the inside: the route passes 0.4 m from it (outside the 0.3 m slow
    # zone); aiming `lookahead` ahead, the chair cuts the corner towards the post.
    corner = np.array([5.0, 0.0])
    offset = chair.protective_radius + 0.4 + 0.2  # the post's radius is 0.2 m
    post = corner + np.array([offset, offset]) / math.sqrt(2.0)
    scene = Scene.from_arrays([post[0]], [post[1]], [0.2], [0.01])
    ob = _Inflated.of(scene, chair)
    points, cum = polyline((0.0, 0.0), np.array([corner, [5.0, 5.0]]))
    progress, cut = pursuit_path(points, cum, comfort.lookahead)
    assert np.all(np.diff(progress) >= 0.0) and math.dist(cut[-1], (5.0, 5.0)) < comfort.lookahead
    route_gaps = np.hypot(*(points[1] - post)) - 0.2 - chair.protective_radius
    assert route_gaps > comfort.slow_clearance  # the route itself is clear of the slow zone
    cut_gaps = np.hypot(cut[:, 0] - post[0], cut[:, 1] - post[1]) - 0.2 - chair.protective_radius
    assert cut_gaps.min() < comfort.slow_clearance  # but the chair's path is not
    zones = route_zones(points, cum, comfort, ob.ox, ob.oy, ob.R, ob.walls)
    slow = zones[zones[:, 2] == comfort.slow_speed]
    assert slow.shape[0] >= 1
    inside = progress[cut_gaps < comfort.slow_clearance]
    assert slow[:, 0].min() <= inside.min() and slow[:, 1].max() >= inside.max()


@pytest.mark.parametrize("waypoints", [[(4.0, 0.0), (4.0, 4.0), (0.0, 4.0)],
                                       [(3.0, 0.0), (5.0, 2.0), (5.0, 5.0), (2.0, 6.0)],
                                       [(2.0, 0.0), (2.0, 2.0), (4.0, 2.0), (4.0, 4.0)]])
def test_corners_on_an_open_floor_keep_every_limit_on_every_tick(waypoints: list[tuple[float, float]]) -> None:
    # Found on the care home (2026-12-21): a chair cutting a corner crosses its bisector, where the route's
    # nearest point jumps to the next leg; the target a look-ahead further on jumped with it (up to 18 chair
    # steps in one tick), and the LbCS direction with it, faster than the yaw-acceleration limit: 2-3 ticks
    # overridden on each of these routes, most of the overrides of clearance-keeping care-home routes.
    chair = ChairGeometry(0.56, 0.17, 0.28, 5.9, comfort=ComfortLimits(lookahead=0.5))
    dt = 0.05
    result = simulate(Scene.empty(), chair, Gains(), (0.0, 0.0, 0.0), waypoints[-1], waypoints=waypoints[:-1], dt=dt)
    assert result.status is Status.ARRIVED, result.reason
    assert result.comfort is not None and result.comfort.overridden_ticks == 0
    assert _comfort_violations(result.trace, chair, chair.comfort, dt) == []


@pytest.mark.parametrize(("start", "goal"), [("tea room", "bedroom 1"), ("dining room", "chair park"),
                                             ("lounge", "nurse station")])
def test_accelerating_out_of_a_corner_keeps_every_limit_with_no_tick_overridden(start: str, goal: str) -> None:
    # Found by bench_comfort (2026-12-21): one tick a trip on 24 care-home trips was counted overridden. The
    # profile took the cap from the yaw rate's allowed growth this tick as a cap to stay under from then on;
    # accelerating out of a corner's slow stretch, easing off at the jerk limit would overshoot it, so the
    # profile found no acceleration keeping every limit, though the cap rose again the next tick.
    plan, scene, gains, _ = _care_home()
    chair = plan_chair(plan)  # the plan's own comfort limits (its tuned look-ahead), as bench_comfort drives
    assert chair is not None and chair.comfort is not None
    a, b = plan.destination(start).spot_poses()[0], plan.destination(goal).spot_poses()[0]
    dt = 0.05
    route = Router(scene, chair.protective_radius).route(a[:2], b[:2], keep_clear=route_keep_clear(chair.comfort))
    result = simulate(scene, chair, gains, (a[0], a[1], a[2] or 0.0), (b[0], b[1]), waypoints=route.waypoints, dt=dt)
    assert result.status is Status.ARRIVED, result.reason
    assert result.comfort is not None and result.comfort.overridden_ticks == 0
    assert _comfort_violations(result.trace, chair, chair.comfort, dt) == []
    assert result.min_clearance > 0.0


def test_progress_along_a_route_grows_by_at_most_the_advance_allowed() -> None:
    from planner import kernels

    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    cum = np.array([0.0, 2.0, 4.0])
    # Inside the corner, past its bisector: the nearest point is on the second leg, 0.5 m up it.
    x, y = 1.8, 0.5
    assert kernels.progress_on_path(x, y, path, cum, 1.6, 3.0, np.inf) == pytest.approx(2.5)
    assert kernels.progress_on_path(x, y, path, cum, 1.6, 3.0, 0.1) == pytest.approx(1.7)
    assert kernels.progress_on_path(x, y, path, cum, 1.6, 3.0, 0.0) == pytest.approx(1.6)


def test_the_target_rounds_a_corner_smoothly_and_keeps_the_legs_clearance() -> None:
    from planner import kernels

    path = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0]])
    cum = np.array([0.0, 3.0, 6.0])
    nothing = (np.empty(0), np.empty(0), np.empty(0), np.empty((0, kernels.N_WALL_COLS)))
    cuts = kernels.corner_cuts(path, cum, 0.8, *nothing)
    assert cuts.tolist() == [0.0, 0.8, 0.0]  # the look-ahead either side; the ends stay as they are
    s = np.linspace(0.0, 6.0, 6001)
    points = np.array([kernels.point_on_route(path, cum, cuts, v)[:2] for v in s])
    steps = np.diff(points, axis=0)
    heading = np.unwrap(np.arctan2(steps[:, 1], steps[:, 0]))
    assert np.abs(np.diff(heading)).max() < math.radians(0.5)  # no kink: the direction turns a little per mm
    assert heading[-1] - heading[0] == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(points[s <= 2.2], np.column_stack([s[s <= 2.2], np.zeros((s <= 2.2).sum())]), atol=1e-12)
    # A post inside the corner: the rounding shrinks (or goes) so as to keep the legs' clearance but CUT_SLACK.
    ox, oy, R = np.array([2.6]), np.array([0.45]), np.array([0.3])
    walls = np.empty((0, kernels.N_WALL_COLS))
    tight = kernels.corner_cuts(path, cum, 0.8, ox, oy, R, walls)
    assert tight[1] < 0.8
    near = np.array([kernels.point_on_route(path, cum, tight, v)[:2] for v in np.linspace(2.0, 4.0, 201)])
    legs = np.array([kernels.point_on_path(path, cum, v)[:2] for v in np.linspace(2.0, 4.0, 201)])
    assert (kernels.clearances(near[:, 0].copy(), near[:, 1].copy(), ox, oy, R, walls).min()
            >= kernels.clearances(legs[:, 0].copy(), legs[:, 1].copy(), ox, oy, R, walls).min() - kernels.CUT_SLACK)


def test_a_shaped_chair_drives_a_route_clear_of_the_slow_zone_where_there_is_room() -> None:
    from planner import Router, route_keep_clear

    plan, scene, gains, chair = _care_home()
    lounge = plan.destination("lounge")
    router = Router(scene, chair.protective_radius)
    start, goal = (16.5, 1.6, math.pi / 2), (lounge.x, lounge.y)
    shaped = simulate(scene, chair, gains, start, goal, route=True, router=router, dt=0.05, record=False)
    plain = simulate(scene, dataclasses.replace(chair, comfort=None), gains, start, goal, route=True, router=router,
                     dt=0.05, record=False)
    keep = route_keep_clear(chair.comfort)
    assert keep == pytest.approx(chair.comfort.slow_clearance + 0.15)
    np.testing.assert_array_equal(shaped.waypoints, router.route(start[:2], goal, keep_clear=keep).waypoints)
    np.testing.assert_array_equal(plain.waypoints, router.route(start[:2], goal).waypoints)
    assert not np.array_equal(shaped.waypoints, plain.waypoints)
    assert shaped.status is Status.ARRIVED and shaped.min_clearance > 0.0
