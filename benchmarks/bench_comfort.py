"""The ride (issue 13): every ordered pair of care-home destinations, routed, 20 Hz, the default chair with
speed shaping, against the same trips without it and against the lower bound
path length / cruise speed + the time to accelerate and brake at the limits.

    .venv/bin/python benchmarks/bench_comfort.py [--quick]

Writes the "comfort" section of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor

from _report import CpuWatch, ensure_repo_on_path, machine_markdown, table, write_section

ensure_repo_on_path()

import numpy as np  # noqa: E402

from floorplans import load_plan  # noqa: E402
from floorplans.planning import plan_chair, plan_gains, plan_scene  # noqa: E402
from planner import ComfortLimits, Router, SimulationResult, Status, kernels, route_keep_clear, simulate  # noqa: E402
from planner.following import ROUTE_CLEARANCE_OVER_SLOW, polyline, route_zones  # noqa: E402
from planner.shaping import next_speed  # noqa: E402
from planner.simulation import _Inflated  # noqa: E402

DT = 0.05


def lower_bound(length: float, limits: ComfortLimits) -> float:
    """Fastest time over `length` m from rest to rest at cruise speed, accelerating and braking at the
    limits (a trapezoid; a triangle when too short to reach cruise), jerk aside."""
    v, a, d = limits.cruise_speed, limits.max_accel, limits.max_decel
    ramps = v * v / (2 * a) + v * v / (2 * d)
    if length >= ramps:
        return length / v + v / (2 * a) + v / (2 * d)
    peak = math.sqrt(2 * length * a * d / (a + d))
    return peak / a + peak / d


def zone_bound(points: np.ndarray, limits: ComfortLimits, inflated: _Inflated) -> float:
    """Time of the speed profile alone along the route (planner.shaping.next_speed at 20 Hz with the same
    limits, the route's corner and narrow-stretch zones and the stop): what the chair would take if it ran
    the route exactly; the rest of a trip's time is the LbCS path's own (the turn at the start, corners cut)."""
    path, cum = polyline(points[0], points[1:])
    zones = route_zones(path, cum, limits, inflated.ox, inflated.oy, inflated.R, inflated.walls)
    total = float(cum[-1])
    zones = np.vstack([zones.reshape(-1, 3), [[total, math.inf, 0.0]]])
    v = a = s = t = 0.0
    while total - s > 1e-3 and t < 10_000:
        v1, a, _ = next_speed(v, a, DT, s, limits.cruise_speed, zones, limits.max_accel, limits.max_decel,
                              limits.max_jerk)
        s += 0.5 * (v + v1) * DT
        v = v1
        t += DT
    return t


def quantile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else math.nan


def slow_share(points: np.ndarray, limits: ComfortLimits, inflated: _Inflated) -> float:
    """Share of the route's length (the polyline `points`) within the slow-zone clearance of an obstacle."""
    path, cum = polyline(points[0], points[1:])
    s = np.linspace(0.0, float(cum[-1]), max(2, math.ceil(float(cum[-1]) / 0.02) + 1))
    gaps = kernels.clearances(np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1]), inflated.ox,
                              inflated.oy, inflated.R, inflated.walls)
    return float(np.mean(gaps < limits.slow_clearance))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="the first 40 pairs only")
    args = parser.parse_args(argv)
    began = time.perf_counter()
    watch = CpuWatch()
    plan = load_plan("care_home")
    gains = plan_gains(plan)
    scene = plan_scene(plan, gains)
    chair = plan_chair(plan)
    assert chair is not None and chair.comfort is not None
    plain = dataclasses.replace(chair, comfort=None)
    limits = chair.comfort
    router = Router(scene, chair.protective_radius)
    places = {d.name: (*d.spot_poses()[0][:2], d.spot_poses()[0][2] or 0.0) for d in plan.destinations}
    pairs = [(a, b) for a in places for b in places if a != b]
    if args.quick:
        pairs = pairs[:40]

    inflated = _Inflated.of(scene, chair)

    keep_clear = route_keep_clear(limits)

    def run(pair: tuple[str, str]) -> tuple[tuple[str, str], float, SimulationResult, SimulationResult, float,
                                            dict[str, float | SimulationResult]]:
        start, goal = places[pair[0]], places[pair[1]][:2]
        shortest = router.route(start[:2], goal)
        # What a shaped chair drives (simulate(route=True), the fleet, the service): clear of the slow zone where
        # the floor has room. The lower bound stays the shortest route's.
        route = router.route(start[:2], goal, keep_clear=keep_clear)
        shaped = simulate(scene, chair, gains, start, goal, waypoints=route.waypoints, dt=DT, record=False)
        unshaped = simulate(scene, plain, gains, start, goal, waypoints=shortest.waypoints, dt=DT, record=False)
        points = np.vstack([[start[:2]], route.waypoints])
        bound = zone_bound(points, limits, inflated)
        # The same trip on the shortest route (what shaped chairs drove until 2026-12-21).
        short_points = np.vstack([[start[:2]], shortest.waypoints])
        other = {"slow": slow_share(points, limits, inflated),
                 "short_slow": slow_share(short_points, limits, inflated),
                 "short_bound": zone_bound(short_points, limits, inflated),
                 "short_run": simulate(scene, chair, gains, start, goal, waypoints=shortest.waypoints, dt=DT,
                                       record=False)}
        return pair, shortest.length, shaped, unshaped, bound, other

    with ThreadPoolExecutor(max_workers=2) as pool:  # the kernels release the GIL
        results = list(pool.map(run, pairs))
    arrived = [r for r in results if r[2].status is Status.ARRIVED]
    arrived_before = sum(r[3].status is Status.ARRIVED for r in results)
    contacts = sum(r[2].min_clearance <= 0.0 for r in results)
    ratios = [r[2].time_s / lower_bound(r[1], limits) for r in arrived]
    zone_ratios = [r[2].time_s / r[4] for r in arrived if r[4] > 0]
    speedups = [r[3].time_s / r[2].time_s for r in arrived if r[3].status is Status.ARRIVED]
    comforts = [r[2].comfort for r in results if r[2].comfort is not None]
    kept = sum(c.within(limits) for c in comforts)
    worst = {
        "acceleration (m/s²)": (max(c.max_accel for c in comforts), limits.max_accel),
        "deceleration (m/s²)": (max(c.max_decel for c in comforts), limits.max_decel),
        "jerk (m/s³)": (max(c.max_jerk for c in comforts), limits.max_jerk),
        "yaw rate (rad/s)": (max(c.max_yaw_rate for c in comforts), limits.max_yaw_rate),
        "yaw acceleration (rad/s²)": (max(c.max_yaw_accel for c in comforts), limits.max_yaw_accel),
    }
    overridden = sum(c.overridden_ticks for c in comforts)
    backwards = sum(c.backwards_ticks for c in comforts)
    entrance = next((r for r in results if r[0] == ("entrance", "lounge")), None)
    failures = [f"{a} → {b}: {s.status.value}: {s.reason[:140]}" for (a, b), _, s, _, _, _ in results
                if s.status is not Status.ARRIVED][:10]
    unkept = sorted(((c.overridden_ticks, r[0]) for r in results if (c := r[2].comfort) and not c.within(limits)),
                    reverse=True)[:8]

    # The paper's examples in paper mode: speed shaping must change nothing there.
    paper_rows = []
    for name in ("paper_example_1", "paper_example_2", "paper_example_3"):
        example = load_plan(name)
        example_chair = plan_chair(example)
        assert example_chair is not None
        example_gains = plan_gains(example)
        example_scene = plan_scene(example, example_gains)
        start, target = example.destination("start"), example.destination("target")
        runs = [simulate(example_scene, c, example_gains, (start.x, start.y, 0.0), (target.x, target.y), mode="paper",
                         dt=0.01, record=False) for c in (example_chair, dataclasses.replace(example_chair,
                                                                                             comfort=ComfortLimits()))]
        same = runs[0].status == runs[1].status and runs[0].time_s == runs[1].time_s \
            and runs[0].final_pose == runs[1].final_pose
        paper_rows.append([name, runs[0].status.value, f"{runs[0].time_s:.2f}", "yes" if same else "NO"])

    median_ratio = statistics.median(ratios) if ratios else math.nan
    # Shortest routes, against the same lower bound (the shortest route's length).
    profile_ratios = [r[4] / lower_bound(r[1], limits) for r in results]
    short_profile_ratios = [r[5]["short_bound"] / lower_bound(r[1], limits) for r in results]
    short_runs = [r[5]["short_run"] for r in results]
    short_arrived = [(r[5]["short_run"], r[1]) for r in results if r[5]["short_run"].status is Status.ARRIVED]
    short_ratios = [run.time_s / lower_bound(length, limits) for run, length in short_arrived]
    short_overridden = sum(run.comfort.overridden_ticks for run in short_runs if run.comfort is not None)
    short_kept = sum(run.comfort is not None and run.comfort.within(limits) for run in short_runs)
    short_entrance = next((r[5]["short_run"] for r in results if r[0] == ("entrance", "lounge")), None)
    route_rows = [
        ["share of the route within the slow-zone clearance (median)",
         f"{statistics.median(r[5]['slow'] for r in results):.2f}",
         f"{statistics.median(r[5]['short_slow'] for r in results):.2f}"],
        ["the route's own speed profile / lower bound (median; p90)",
         f"{statistics.median(profile_ratios):.2f}; {quantile(profile_ratios, 0.9):.2f}",
         f"{statistics.median(short_profile_ratios):.2f}; {quantile(short_profile_ratios, 0.9):.2f}"],
        ["driven: arrived", f"{len(arrived)} / {len(results)}", f"{len(short_arrived)} / {len(results)}"],
        ["driven: median time / lower bound", f"{median_ratio:.2f}" if ratios else "n/a",
         f"{statistics.median(short_ratios):.2f}" if short_ratios else "n/a"],
        ["driven: trips keeping every limit on every tick", f"{kept} / {len(comforts)}",
         f"{short_kept} / {len(short_runs)}"],
        ["driven: ticks where a safety check or hard cap overrode the limits", str(overridden), str(short_overridden)],
        ["driven: closest approach (m)", f"{min(r[2].min_clearance for r in results):.3f}",
         f"{min(run.min_clearance for run in short_runs):.3f}"],
        ["driven: entrance → lounge (s)", "n/a" if entrance is None else f"{entrance[2].time_s:.1f}",
         "n/a" if short_entrance is None else f"{short_entrance.time_s:.1f}"],
    ]
    elapsed = time.perf_counter() - began
    rows = [
        ["trips (ordered pairs of destinations)", str(len(results)), ""],
        ["arrived with shaping / without", f"{len(arrived)} / {arrived_before}", "all of today's"],
        ["contacts (clearance ≤ 0)", str(contacts), "0"],
        ["median time / lower bound", f"{median_ratio:.2f}", "≤ 1.25"],
        ["p90 time / lower bound", f"{quantile(ratios, 0.9):.2f}", ""],
        ["median time / the route's own speed profile (slow zones and corners in)",
         f"{statistics.median(zone_ratios):.2f}" if zone_ratios else "n/a", ""],
        ["median speed-up over unshaped", f"{statistics.median(speedups):.2f}×" if speedups else "n/a", ""],
        ["trips keeping every limit on every tick", f"{kept} / {len(comforts)}", "all"],
        ["ticks where a safety check or hard cap overrode the limits", str(overridden), "0"],
        ["driving ticks with a wheel backwards", str(backwards), "0"],
        *[[f"largest {what}", f"{value:.3g} (limit {limit:g})", "≤ limit"] for what, (value, limit) in worst.items()],
        ["entrance → lounge", "n/a" if entrance is None else
         f"{entrance[2].time_s:.1f} s (unshaped {entrance[3].time_s:.1f} s, bound "
         f"{lower_bound(entrance[1], limits):.1f} s)", "≤ 20 s"],
    ]
    markdown = "\n".join([
        "## The ride: speed shaping on the care home (`benchmarks/bench_comfort.py`)",
        "",
        machine_markdown([f"- {len(results)} trips, care home, routed, {1 / DT:g} Hz, the plan's chair and comfort "
                          f"limits; {elapsed:.0f} s on 2 threads; {watch.summary()}"]),
        "",
        "Goals (issue 13): arrivals stay 100 % of today's, 0 contacts, median trip time ≤ 1.25× the lower bound "
        "(route length / cruise speed + the time to accelerate and brake at the limits), no limit exceeded on any "
        "trip, entrance → lounge in ≤ 20 s; the paper's examples unchanged in paper mode.",
        "",
        table(["", "measured", "goal"], rows),
        "",
        table(["paper mode", "status", "time", "same with comfort limits"], paper_rows),
        "",
        "What falls short, and why. (1) Trip time: the lower bound runs the whole shortest route at cruise "
        "speed. A shaped chair's route keeps the slow-zone clearance + "
        f"{ROUTE_CLEARANCE_OVER_SLOW:g} m from obstacles where the floor has room (`planner.route_keep_clear`: A* "
        "with an inflation cost, string pulling that keeps the path's own clearance), but doors and narrow gaps "
        "leave none: a 1.4 m bedroom door leaves a 1.06 m chair 0.17 m each side, where it keeps to the slow-zone "
        "speed (0.3 m/s), and corners cap the speed by the yaw-rate and lateral limits. Against the route's own "
        "speed profile (the same limits, zones and corners, the route followed exactly) the trips take the median "
        "ratio above: the shaping itself loses little. (2) Entrance → lounge starts from the entrance spot, which "
        "faces out of the front door: the chair first turns half a circle in place (≈ 4 s), and the lounge door "
        "is a slow zone. (3) Limits: a tick counts as overridden where a safety check (clearance, L) or a hard cap "
        "(yaw rate, its growth, lateral acceleration, wheel speeds) cut the profile's speed, or where the profile "
        "found no acceleration that keeps every limit from then on. Until 2026-12-21 the profile took the cap "
        "from the yaw rate's allowed growth this tick as one to stay under from then on; accelerating out of a "
        "corner's slow stretch, that cap (rising by P_YAW_ACC·dt / curvature a tick) came within what easing off "
        "at the jerk limit overshoots, and the tick was counted (24, one a trip, while its command kept every "
        "limit). It is now a cap of the tick alone.",
        "",
        "Shaped chairs' routes against the shortest routes they drove until 2026-12-21 (the same chair and "
        "shaping, the target rounding corners in both; the same lower bound, the shortest route's length):",
        "",
        table(["", "clearance-keeping routes (driven)", "shortest routes (before)"], route_rows),
        "",
        f"About {statistics.median(r[5]['short_slow'] for r in results):.0%} of a shortest route's length lies "
        "within the slow-zone clearance, so even its own speed profile takes about twice the lower bound; routes "
        "that keep clear cut that share to the table's. Their overridden ticks were many more (2,676 on "
        "2026-12-20) until (a) the profile foresaw the slow zones the chair meets where it cuts corners (it "
        "predicts the chair's path as a point chasing the look-ahead target), (b) the target stopped jumping — a "
        "chair cutting a corner crosses its bisector, where the route's nearest point jumps to the next leg, and "
        "the target a look-ahead further on jumped with it (up to 18 chair steps in one tick); progress along a "
        "route now grows by at most `kernels.PROGRESS_RATE` (2) times the distance the chair moved — and (c) the "
        "target rounds the route's corners (`kernels.corner_cuts`: a quadratic Bézier over up to a look-ahead "
        "either side of a vertex, keeping the legs' clearance but 0.05 m) instead of turning on the spot, where "
        "its direction, and the LbCS direction with it, turned at once: a step in the yaw rate asked of the "
        "chair. On shortest routes, which hug what they turn round, rounding cuts towards the obstacle and leaves "
        "more overrides than it removes (the right-hand column); on clearance-keeping ones, fewer.",
        "",
        *(["Trips that did not arrive:", "", *[f"- {line}" for line in failures], ""] if failures else []),
        *(["Trips that broke a limit somewhere (most overridden ticks first):", "",
           *[f"- {a} → {b}: {ticks} ticks overridden" for ticks, (a, b) in unkept], ""] if unkept else []),
    ])
    write_section("comfort", markdown)
    print(markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
