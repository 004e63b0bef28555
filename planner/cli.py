"""`python -m planner simulate PLAN --start X,Y,THETA --goal NAME|X,Y ...` — one run on a floor plan;
`python -m planner fleet PLAN --chair X,Y,THETA:GOAL --chair ...` — several chairs at once;
`python -m planner tune PLAN [--chair ...]` — choose the gains for a floor (sweep, then the fastest safe and
comfortable setting).

Exit codes: 0 arrived (every chair), 1 stalled, 3 timeout, 4 rejected (the worst chair's), 2 bad command
line or floor plan.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import cast

import numpy as np

from planner.model import ChairGeometry, ComfortLimits, Gains, InvalidParameter, Scene
from planner.plot import unit_names
from planner.simulation import DEFAULT_DT, MODES, SimulationResult, Status, simulate

EXIT_CODES = {Status.ARRIVED: 0, Status.STALLED: 1, Status.TIMEOUT: 3, Status.REJECTED: 4}
EXIT_USAGE = 2


class UsageError(Exception):
    pass


def _numbers(text: str, count: int, flag: str) -> tuple[float, ...]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise UsageError(f"{flag}: expected {count} comma-separated numbers, got {text!r}") from None
    if len(values) != count:
        raise UsageError(f"{flag}: expected {count} comma-separated numbers, got {text!r}")
    if not all(math.isfinite(v) for v in values):
        raise UsageError(f"{flag}: numbers must be finite, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m planner", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    sim = commands.add_parser("simulate", help="drive a chair on a floor plan and report how the run ended")
    sim.add_argument("plan", help="floor-plan JSON file, or the name of a shipped sample (e.g. care_home)")
    sim.add_argument("--start", required=True, metavar="X,Y,THETA", help="start pose: position, heading (rad)")
    sim.add_argument("--goal", required=True, metavar="NAME|X,Y", help="destination name in the plan, or a point")
    chair = sim.add_argument_group("chair (overrides the plan's defaults)")
    chair.add_argument("--wheelbase", type=float, help="ς, distance between the drive wheels")
    chair.add_argument("--wheel-radius", type=float, help="r, drive-wheel radius")
    chair.add_argument("--eta", type=float, help="η, axle centre to the chair's centre point")
    chair.add_argument("--max-wheel-speed", type=float, help="v_Rmax = v_Lmax, rad/s")
    chair.add_argument("--max-wheel-accel", type=float,
                       help="comfort limit on speeding a wheel up in sampled mode, rad/s² (default: none)")
    gains = sim.add_argument_group("gains (override the plan's defaults)")
    gains.add_argument("--alpha", type=float, help="α, target convergence (eq. 11)")
    gains.add_argument("--beta", type=float, help="β, obstacle avoidance for obstacles without their own (eq. 13)")
    gains.add_argument("--chi", type=float, help="χ, wheel-speed bound parameter (eqs 21-23)")
    sim.add_argument("--mode", choices=MODES, default="sampled",
                     help="paper: RK4 of eqs 6+20; sampled: held commands, exact arcs (default)")
    sim.add_argument("--dt", type=float, default=DEFAULT_DT, help=f"step or control period, s (default {DEFAULT_DT})")
    sim.add_argument("--tolerance", type=float, help="arrival radius (default 5%% of the protective radius)")
    sim.add_argument("--max-time", type=float, help="simulated-time limit, s")
    sim.add_argument("--no-shaping", action="store_true",
                     help="sampled mode without speed shaping: the paper's speeds (the plan's chair.comfort "
                          "applies otherwise; paper mode never shapes)")
    sim.add_argument("--route", action="store_true",
                     help="plan waypoints through free space first, so local minima do not trap the chair "
                          "(beyond the paper; off by default so the paper's runs stay the paper's)")
    sim.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    sim.add_argument("--trace", type=Path, metavar="FILE.csv", help="write one row per step or tick")
    sim.add_argument("--plot", type=Path, metavar="FILE.png", help="draw the paper's figures 7-10 for the run")

    fleet = commands.add_parser("fleet", help="drive several chairs on one floor at once (they share it)")
    fleet.add_argument("plan", help="floor-plan JSON file, or the name of a shipped sample (e.g. care_home)")
    fleet.add_argument("--chair", action="append", required=True, metavar="X,Y,THETA:GOAL", dest="chairs",
                       help="one chair: start pose, then a destination name (it takes a free spot there) or "
                            "X,Y; repeat for every chair")
    fleet.add_argument("--parked", action="append", default=[], metavar="X,Y,THETA",
                       help="a chair of the plan's size standing still throughout; repeatable")
    fleet.add_argument("--dt", type=float, default=DEFAULT_DT, help=f"control period, s (default {DEFAULT_DT})")
    fleet.add_argument("--traffic-wait", type=float, default=300.0,
                       help="a chair gives up after waiting this long for others in all, s (default 300)")
    fleet.add_argument("--no-route", action="store_true",
                       help="drive straight at the goals with the paper's controller (no routes, no passages)")
    fleet.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    fleet.add_argument("--plot", type=Path, metavar="FILE.png", help="draw every chair's path on the floor")

    tune = commands.add_parser("tune", help="sweep the gains and the look-ahead over seeded trips between the "
                                            "plan's destinations and choose the fastest safe, comfortable setting")
    tune.add_argument("plan", help="floor-plan JSON file, or the name of a shipped sample (e.g. care_home)")
    tune.add_argument("--chair", metavar="WHEELBASE,RADIUS,ETA,MAX_WHEEL_SPEED",
                      help="the chair to tune for (default: the plan's; its comfort limits are the plan's)")
    tune.add_argument("--alpha", default="0.5,1,2", metavar="LIST", help="α values to try (default 0.5,1,2)")
    tune.add_argument("--beta", default="0.005,0.01,0.02", metavar="LIST",
                      help="β values to try for obstacles without their own (default 0.005,0.01,0.02)")
    tune.add_argument("--chi", default="0.5,1,2", metavar="LIST", help="χ values to try (default 0.5,1,2)")
    tune.add_argument("--lookahead", default="0.6,0.8,1.0", metavar="LIST",
                      help="route look-ahead values to try, m (default 0.6,0.8,1.0)")
    tune.add_argument("--trips", type=int, default=12, help="trips between destinations to sample (default 12)")
    tune.add_argument("--seed", type=int, default=1, help="seed of the trip sample (default 1)")
    tune.add_argument("--dt", type=float, default=DEFAULT_DT, help=f"control period, s (default {DEFAULT_DT})")
    tune.add_argument("--json", action="store_true", help="print one JSON object on the last line")
    return parser


def _setup(args: argparse.Namespace) -> tuple[Scene, ChairGeometry, Gains, tuple[float, float, float],
                                              tuple[float, float]]:
    from floorplans import FloorPlanError, load_plan
    from floorplans.planning import comfort_limits, plan_gains, plan_scene

    try:
        plan = load_plan(args.plan)
    except (FloorPlanError, OSError) as error:
        raise UsageError(f"plan {args.plan}: {error}") from None
    start_x, start_y, start_theta = _numbers(args.start, 3, "--start")
    start = (start_x, start_y, start_theta)
    if "," in args.goal:
        goal_x, goal_y = _numbers(args.goal, 2, "--goal")
        goal = (goal_x, goal_y)
    else:
        try:
            destination = plan.destination(args.goal)
        except FloorPlanError as error:
            raise UsageError(f"--goal: {error}") from None
        goal = (destination.x, destination.y)

    defaults = plan.chair
    values = {
        "wheelbase": args.wheelbase if args.wheelbase is not None else getattr(defaults, "wheelbase", None),
        "wheel_radius": args.wheel_radius if args.wheel_radius is not None else getattr(defaults, "wheel_radius", None),
        "eta": args.eta if args.eta is not None else getattr(defaults, "eta", None),
        "max_wheel_speed": (args.max_wheel_speed if args.max_wheel_speed is not None
                            else getattr(defaults, "max_wheel_speed", None)),
    }
    missing = [name for name, value in values.items() if value is None]
    if missing:
        flags = ", ".join("--" + name.replace("_", "-") for name in missing)
        raise UsageError(f"the plan has no chair defaults: give {flags}")
    base = plan_gains(plan)
    comfort = None
    if args.mode == "sampled" and not args.no_shaping:
        comfort = comfort_limits(defaults.comfort) if defaults is not None else ComfortLimits()
    try:
        dimensions = cast(dict[str, float], values)  # none is None: `missing` is empty
        chair = ChairGeometry(**dimensions, max_wheel_accel=args.max_wheel_accel, comfort=comfort)
        gains = Gains(
            alpha=base.alpha if args.alpha is None else args.alpha,
            beta=base.beta if args.beta is None else args.beta,
            chi=base.chi if args.chi is None else args.chi,
        )
    except InvalidParameter as error:
        raise UsageError(f"--{error.field.replace('_', '-')}: {str(error).split(': ', 1)[1]}") from None
    return plan_scene(plan, gains), chair, gains, start, goal


def _plan_units(name: str) -> str:
    """The units of plan ``name`` ("m" or "paper"), for labels (``_setup`` has loaded the plan already)."""
    from floorplans import load_plan

    return load_plan(name).units


def write_trace(result: SimulationResult, path: Path, with_waypoint: bool = False) -> None:
    columns = ((*result.trace.COLUMNS, "waypoint", "L_next", "overridden") if with_waypoint
               else result.trace.COLUMNS)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for row in result.trace.as_array(all_columns=with_waypoint):
            writer.writerow(np.format_float_positional(v, precision=10, trim="-") if math.isfinite(v) else ""
                            for v in row)


def simulate_command(args: argparse.Namespace) -> int:
    scene, chair, gains, start, goal = _setup(args)
    result = simulate(scene, chair, gains, start, goal, mode=args.mode, dt=args.dt, tolerance=args.tolerance,
                      max_time=args.max_time, record=bool(args.trace or args.plot), route=args.route)
    if args.trace:
        write_trace(result, args.trace, with_waypoint=args.route)
    if args.plot:
        from planner.plot import PlottingUnavailable, plot_run, save_figure

        try:
            # Sampled runs hold each command for one period (dt); paper runs are continuous (RK4 steps).
            figure = plot_run(result.trace, scene, chair, goal, waypoints=result.waypoints[:-1],
                              title=f"{args.plan}: {result.status.value} — {args.mode} mode, dt={args.dt:g}",
                              units=_plan_units(args.plan), period_s=args.dt if args.mode == "sampled" else 0.0,
                              status=result.status.value, reason=result.reason)
            save_figure(figure, args.plot)
        except PlottingUnavailable as error:
            print(f"--plot: {error}", file=sys.stderr)
            return EXIT_USAGE
    summary = result.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{result.status.value}: {result.reason}")
        for key in ("time_s", "path_length", "min_clearance", "max_wheel_speed", "max_wheel_accel", "steps",
                    "L_start", "L_end"):
            print(f"  {key:16} {summary[key]}")
        if result.comfort is not None:
            c = result.comfort
            accel = unit_names(_plan_units(args.plan))[2]
            jerk = accel.replace("²", "³")
            print(f"  comfort          peak accel {c.max_accel:.3g} {accel}, decel {c.max_decel:.3g} {accel}, "
                  f"jerk {c.max_jerk:.3g} {jerk}, yaw {c.max_yaw_rate:.3g} rad/s, yaw accel "
                  f"{c.max_yaw_accel:.3g} rad/s²; "
                  f"{c.overridden_ticks} ticks overridden by safety, {c.backwards_ticks} with a wheel backwards")
    return EXIT_CODES[result.status]


def fleet_command(args: argparse.Namespace) -> int:
    from floorplans import FloorPlanError, load_plan
    from floorplans.planning import plan_chair, plan_gains, plan_scene
    from planner import FleetSettings, choose_spot, simulate_fleet

    try:
        plan = load_plan(args.plan)
    except (FloorPlanError, OSError) as error:
        raise UsageError(f"plan {args.plan}: {error}") from None
    chair = plan_chair(plan)
    if chair is None:
        raise UsageError("the plan has no chair defaults; fleet runs use the plan's chair")
    if not (math.isfinite(args.dt) and args.dt > 0):
        raise UsageError(f"--dt: must be a finite number > 0, got {args.dt}")
    if not (math.isfinite(args.traffic_wait) and args.traffic_wait > 0):
        raise UsageError(f"--traffic-wait: must be a finite number > 0, got {args.traffic_wait}")
    parked = [_numbers(text, 3, "--parked") for text in args.parked]
    standing = np.array([(p[0], p[1], chair.protective_radius) for p in parked]).reshape(-1, 3)
    claimed: dict[str, list[int]] = {}
    rows, headings, spots, refused = [], [], [], {}
    for index, text in enumerate(args.chairs):
        start_text, separator, goal_text = text.partition(":")
        if not separator or not goal_text:
            raise UsageError(f"--chair {text!r}: expected X,Y,THETA:GOAL")
        start = _numbers(start_text, 3, "--chair")
        heading, spot = None, None
        if "," in goal_text:
            goal = _numbers(goal_text, 2, "--chair")
        else:
            try:
                destination = plan.destination(goal_text)
            except FloorPlanError as error:
                raise UsageError(f"--chair {text!r}: {error}") from None
            poses = destination.spot_poses()
            taken = claimed.setdefault(destination.key, [])
            spot = choose_spot(poses, chair.protective_radius, standing, taken)
            if spot is None:
                refused[index] = f"all {len(poses)} spots at {destination.name} are taken"
                spot_pose = poses[0]
            else:
                taken.append(spot)
                spot_pose = poses[spot]
                # The chair sent there stands there: spots too close to it are taken as well.
                standing = np.vstack([standing, [(spot_pose[0], spot_pose[1], chair.protective_radius)]])
            goal, heading = (spot_pose[0], spot_pose[1]), spot_pose[2]
        rows.append((chair, start, goal))
        headings.append(heading)
        spots.append(spot)
    gains = plan_gains(plan)
    scene = plan_scene(plan, gains)
    result = simulate_fleet(scene, rows, gains, headings=headings, parked=[(chair, p) for p in parked], dt=args.dt,
                            settings=FleetSettings(traffic_wait_s=args.traffic_wait), routing=not args.no_route,
                            record=bool(args.plot), spots=spots)
    summary = result.summary()
    for index, why in refused.items():
        summary["chairs"][index] = {**summary["chairs"][index], "status": Status.REJECTED.value, "reason": why}
    if args.plot:
        from planner.plot import PlottingUnavailable, plot_fleet, save_figure

        try:
            closest = result.min_pair_distance
            title = f"{args.plan}: {len(rows)} chair{'s' if len(rows) != 1 else ''}"
            if math.isfinite(closest):  # infinite with no second chair to approach
                title += f", closest approach {closest:.3g} {unit_names(plan.units)[0]}"
            figure = plot_fleet([c.trace for c in result.chairs], [chair.protective_radius] * len(rows),
                                [c.goal for c in result.chairs], scene, title=title, units=plan.units)
            save_figure(figure, args.plot)
        except PlottingUnavailable as error:
            print(f"--plot: {error}", file=sys.stderr)
            return EXIT_USAGE
    statuses = [Status(entry["status"]) for entry in summary["chairs"]]
    if args.json:
        print(json.dumps(summary))
    else:
        for index, entry in enumerate(summary["chairs"]):
            at_spot = "" if entry["spot"] is None else f" (spot {entry['spot']})"
            print(f"chair {index}{at_spot}: {entry['status']}: {entry['reason']}")
        least = summary["min_pair_distance"]
        print("closest approach between two chairs' disks: "
              + ("none (no two chairs)" if least is None else f"{least} {unit_names(plan.units)[0]}"))
    return max(EXIT_CODES[status] for status in statuses)


def _values(text: str, flag: str) -> list[float]:
    values = _numbers(text, len(text.split(",")), flag)
    if not values or any(v <= 0 for v in values):
        raise UsageError(f"{flag}: expected positive comma-separated numbers, got {text!r}")
    return list(values)


def tune_command(args: argparse.Namespace) -> int:
    from floorplans import FloorPlanError, load_plan
    from floorplans.planning import comfort_limits, plan_chair, plan_scene
    from planner.tune import sample_trips, tune

    try:
        plan = load_plan(args.plan)
    except (FloorPlanError, OSError) as error:
        raise UsageError(f"plan {args.plan}: {error}") from None
    chair = plan_chair(plan)
    if args.chair:
        wheelbase, radius, eta, speed = _numbers(args.chair, 4, "--chair")
        comfort = comfort_limits(plan.chair.comfort) if plan.chair is not None else ComfortLimits()
        try:
            chair = ChairGeometry(wheelbase, radius, eta, speed, comfort=comfort)
        except InvalidParameter as error:
            raise UsageError(f"--chair: {error}") from None
    if chair is None:
        raise UsageError("the plan has no chair defaults: give --chair")
    if chair.comfort is None:
        raise UsageError("the plan's chair has speed shaping off (comfort.speed_shaping false): nothing to tune "
                         "for comfort")
    if args.trips < 1:
        raise UsageError(f"--trips: must be ≥ 1, got {args.trips}")
    if not (math.isfinite(args.dt) and args.dt > 0):
        raise UsageError(f"--dt: must be a finite number > 0, got {args.dt}")
    # Each destination's first spot, facing its heading (none given: east).
    places = [(x, y, theta or 0.0) for destination in plan.destinations for x, y, theta in destination.spot_poses()[:1]]
    if len(places) < 2:
        raise UsageError("the plan needs at least two destinations to tune on")
    trips = sample_trips(places, args.trips, args.seed)
    alphas, betas = _values(args.alpha, "--alpha"), _values(args.beta, "--beta")
    chis, lookaheads = _values(args.chi, "--chi"), _values(args.lookahead, "--lookahead")
    result = tune(lambda beta: plan_scene(plan, Gains(beta=beta)), chair, trips, alphas, betas, chis, lookaheads,
                  dt=args.dt)
    rows = [{"alpha": r.setting.alpha, "beta": r.setting.beta, "chi": r.setting.chi,
             "lookahead": r.setting.lookahead, "arrived": r.arrived, "trips": r.trips,
             "comfort_kept": r.comfort_kept,
             "min_clearance": r.min_clearance if math.isfinite(r.min_clearance) else None,
             "median_time_s": r.median_time_s if math.isfinite(r.median_time_s) else None,
             "p90_time_s": r.p90_time_s if math.isfinite(r.p90_time_s) else None,
             "overridden_ticks": r.overridden_ticks, "qualifies": r.qualifies}
            for r in result.results]
    choice = None if result.choice is None else rows[result.results.index(result.choice)]
    if args.json:
        print(json.dumps({"trips": len(result.trips), "unroutable": result.unroutable, "settings": rows,
                          "choice": choice, "fallback": result.fallback}))
    else:
        print(f"{len(result.trips)} trips between the destinations of {plan.name!r} (seed {args.seed}; "
              f"{result.unroutable} without a route left out), sampled mode, dt {args.dt:g} s")
        print(f"{'alpha':>7} {'beta':>7} {'chi':>5} {'look m':>6} {'arrived':>8} {'comfort':>8} {'clear m':>8} "
              f"{'median s':>9} {'p90 s':>7} {'overridden':>10}")
        for r in result.results:
            mark = " *" if r is result.choice else ("" if r.qualifies else "  (fails)")
            print(f"{r.setting.alpha:7g} {r.setting.beta:7g} {r.setting.chi:5g} {r.setting.lookahead:6g} "
                  f"{r.arrived:>4}/{r.trips:<3} {r.comfort_kept:>4}/{r.trips:<3} {r.min_clearance:8.3f} "
                  f"{r.median_time_s:9.2f} {r.p90_time_s:7.2f} {r.overridden_ticks:10d}{mark}")
        if choice is None:
            print("no setting qualified: under none did every trip arrive with clearance kept")
        else:
            if result.fallback:
                print("no setting kept every comfort limit on every trip; the choice is the one that overrode them "
                      "least (see 'overridden': ticks where a safety check or hard cap cut the command)")
            print(f"choice: alpha {choice['alpha']:g}, beta {choice['beta']:g}, chi {choice['chi']:g}, lookahead "
                  f"{choice['lookahead']:g} m — put them in the plan's \"gains\" and \"chair\".\"comfort\"")
    return 0 if choice is not None and not result.fallback else 1


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "fleet":
            return fleet_command(args)
        if args.command == "tune":
            return tune_command(args)
        return simulate_command(args)
    except UsageError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
