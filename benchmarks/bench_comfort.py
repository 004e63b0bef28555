"""The ride (issue 13): every ordered pair of care-home destinations, routed, 20 Hz, the default chair with
speed shaping, against the same trips without it and against the lower bound
path length / cruise speed + the time to accelerate and brake at the limits. Then bridged chairs: the real
service drives care-home trips over chair-sim on loopback, each beside the same trip on a simulated chair,
and the ride is measured per control period from what each chair did (chair-sim's integrated state).

    .venv/bin/python benchmarks/bench_comfort.py [--quick] [--bridged N]

Writes the "comfort" section of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from _report import CpuWatch, ensure_repo_on_path, machine_markdown, table, write_section

ensure_repo_on_path()

import numpy as np  # noqa: E402

from floorplans import load_plan  # noqa: E402
from floorplans.planning import plan_chair, plan_gains, plan_scene  # noqa: E402
from planner import ComfortLimits, Router, SimulationResult, Status, kernels, route_keep_clear, simulate  # noqa: E402
from planner.following import ROUTE_CLEARANCE_OVER_SLOW, polyline, route_zones  # noqa: E402
from planner.shaping import next_speed  # noqa: E402
from planner.simulation import _Inflated  # noqa: E402
from service.tools.chair_sim import ride  # noqa: E402

DT = 0.05
KEY = "bench-comfort-caregiver-key-0"
# The README's walkthrough: the chair in the park (its centre point; chair-sim's base_link η behind it).
PARK = (25.0, 0.8, -math.pi / 2)
# chair-sim's faults for the trips over a slow, jittery link (tests/service/test_bridge_live.py's).
LATENCY_FLAGS = ("--latency-ms", "100", "--jitter-ms", "30")
LATENCY_TRIPS = 2
# The bridged rides before the profile stepped by the control period alone (it stepped by the period plus the
# link's round trip): this script's bridged part at cfa8024, 2026-12-24, the same trips.
BEFORE = (
    "Before (the same trips at cfa8024, 2026-12-24, when the profile stepped by the period plus the link's "
    "measured round trip — the link timeout, 0.5 s, until three round trips were measured, then about 44 ms on "
    "loopback): over the clean link the bridged chairs' largest acceleration was 5.27 m/s², deceleration "
    "1.01 m/s², yaw acceleration up to the final approach 11.4 rad/s² (0 → 0.24 m/s and 0 → 0.55 rad/s in one "
    "tick at the start of every trip, then 0.94 m/s² wherever they sped up), and 300 of 5,558 commands stepped "
    "more than a period's change; worked out from the poses, 536 m/s², 1,226 ticks above 0.55 m/s². Over "
    "100 ± 30 ms: 5.42 m/s², 1.2 m/s², 14.9 rad/s², 92 of 2,855 commands."
)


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


def _serve(work: Path) -> tuple[subprocess.Popen[bytes], Any]:
    """The real service on a free loopback port (SQLite in `work`), and a client for it once it answers."""
    import httpx
    from bench_bridge import free_port

    port = free_port()
    env = {**os.environ, "WHEELCHAIR_NAV_DATABASE_URL": f"sqlite:///{work / 'comfort.db'}",
           "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{KEY}", "WHEELCHAIR_NAV_ACCESS_LOG": "false",
           "WHEELCHAIR_NAV_BRIDGE_HOSTS": "127.0.0.1"}
    server = subprocess.Popen([sys.executable, "-m", "service.cli", "serve", "--port", str(port)],
                              cwd=Path(__file__).resolve().parent.parent, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0, headers={"Authorization": f"Bearer {KEY}"})
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        try:
            if http.get("/healthz").status_code == 200:
                return server, http
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    server.kill()
    raise RuntimeError("the service did not start")


def _before_approach(events: list[dict[str, Any]], eta: float, reach: float) -> list[dict[str, Any]]:
    """chair-sim's motion records up to where the chair's centre point first came within `reach` of where it
    stopped (the final approach, where a heading re-aims the target)."""
    motion = [row for row in events if row["event"] == "motion"]
    if not motion:
        return motion
    last = motion[-1]
    end = (last["x"] + eta * math.cos(last["theta"]), last["y"] + eta * math.sin(last["theta"]))
    for k, row in enumerate(motion):
        if math.hypot(row["x"] + eta * math.cos(row["theta"]) - end[0],
                      row["y"] + eta * math.sin(row["theta"]) - end[1]) <= reach:
            return motion[:k]
    return motion


def _speed(chair: Any, v_right: float, v_left: float) -> float:
    """The centre point's speed for these wheel speeds, m/s (eq. 6)."""
    v = 0.5 * chair.wheel_radius * (v_right + v_left)
    return math.hypot(v, chair.eta * chair.wheel_radius * (v_right - v_left) / chair.wheelbase)


def _simulated_motion(samples: list[dict[str, Any]], chair: Any) -> list[dict[str, Any]]:
    """A simulated chair's motion as chair-sim's records, from its telemetry: each tick's command held for one
    period from the tick (service.control.drivers.sim holds it for its hold time), then standing until the next."""
    rows = []
    for here, after in itertools.pairwise(samples):
        gap = after["t"] - here["t"]
        v = 0.5 * chair.wheel_radius * (here["v_right"] + here["v_left"])
        omega = chair.wheel_radius * (here["v_right"] - here["v_left"]) / chair.wheelbase
        # Positions of base_link, as chair-sim logs them (the telemetry's are the centre point's, η ahead).
        pose = {"x": after["x"] - chair.eta * math.cos(after["theta"]),
                "y": after["y"] - chair.eta * math.sin(after["theta"]), "theta": after["theta"]}
        rows.append({"event": "motion", "span": min(gap, DT), "v": v, "omega": omega, **pose})
        if gap > DT:
            rows.append({"event": "motion", "span": gap - DT, "v": 0.0, "omega": 0.0, **pose})
    return rows


def _from_poses(samples: list[dict[str, Any]]) -> tuple[float, int]:
    """Peak acceleration worked out tick by tick from the telemetry's poses (m/s²) and the ticks above
    0.55 m/s²: how the issue measured it, pose age and all."""
    speeds, times = [], []
    for a, b in itertools.pairwise(samples):
        if b["t"] > a["t"]:
            speeds.append(math.hypot(b["x"] - a["x"], b["y"] - a["y"]) / (b["t"] - a["t"]))
            times.append(b["t"])
    accels = [(v1 - v0) / (t1 - t0) for v0, v1, t0, t1 in zip(speeds, speeds[1:], times, times[1:], strict=False)
              if t1 > t0]
    return (max(accels, default=0.0), sum(a > 0.55 for a in accels))


def _late_ticks(samples: list[dict[str, Any]]) -> int:
    """Ticks that came more than a millisecond over a period after the one before (telemetry times)."""
    return sum(b["t"] - a["t"] > DT + 0.001 for a, b in itertools.pairwise(samples))


def bridged_rides(count: int, latency_trips: int) -> list[dict[str, Any]]:
    """`count` clean-link trips (the README's first) and `latency_trips` over 100 ± 30 ms, each over chair-sim
    beside the same trip on a simulated chair; two of each at a time (the machine has 2 cores)."""
    from bench_bridge import Sim, trip_pairs

    plan = load_plan("care_home")
    chair = plan_chair(plan)
    assert chair is not None
    cases: list[tuple[tuple[float, float, float], str, tuple[str, ...]]] = [(PARK, "lounge", ())]
    pairs = trip_pairs(count + latency_trips)
    cases += [(start, goal, ()) for start, goal in pairs[:count - 1]]
    cases += [(start, goal, LATENCY_FLAGS) for start, goal in pairs[count - 1:count - 1 + latency_trips]]
    approach = 2.0 * chair.eta + chair.protective_radius  # where a heading re-aims the target (Fleet._aim_turn)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        server, http = _serve(work)
        try:
            for first in range(0, len(cases), 2):
                batch = []
                for k, (start, goal, flags) in enumerate(cases[first:first + 2], start=first):
                    sim = Sim(work / f"trip-{k}.jsonl", start, "--log-motion", *flags)
                    trips = {}
                    for kind in ("bridged", "simulated"):
                        floor = http.post("/floorplans", json={**plan.to_dict(), "name": f"care home {k} {kind}"})
                        body: dict[str, Any] = {"name": f"{kind}-{k}", "floorplan_id": floor.json()["id"],
                                                "pose": dict(zip(("x", "y", "theta"), start, strict=True))}
                        if kind == "bridged":
                            body |= {"driver": "rosbridge", "bridge": {"url": sim.url}}
                        created = http.post("/chairs", json=body).json()
                        trips[kind] = http.post("/navigate", json={"chair_id": created["id"],
                                                                   "destination": goal}).json()["trip_id"]
                    batch.append((k, start, goal, flags, sim, trips))
                deadline = time.monotonic() + 400
                while time.monotonic() < deadline:
                    states = [http.get(f"/trips/{t}").json()["status"] for *_, trips in batch for t in trips.values()]
                    if all(s in ("succeeded", "failed", "cancelled", "interrupted") for s in states):
                        break
                    time.sleep(1.0)
                for k, start, goal, flags, sim, trips in batch:
                    sim.kill()
                    events = sim.events()
                    row: dict[str, Any] = {"trip": k, "start": start, "goal": goal, "latency": bool(flags)}
                    for kind, trip_id in trips.items():
                        trip = http.get(f"/trips/{trip_id}").json()
                        samples = http.get(f"/trips/{trip_id}/telemetry").json()["samples"]
                        motion = events if kind == "bridged" else _simulated_motion(samples, chair)
                        row[kind] = {"status": trip["status"], "reason": trip["reason"],
                                     "ride": ride(motion, chair.eta, DT),
                                     "before_approach": ride(_before_approach(motion, chair.eta, approach),
                                                             chair.eta, DT),
                                     "poses": _from_poses(samples), "late": _late_ticks(samples),
                                     "ticks": len(samples)}
                    commands = [_speed(chair, e["v_right"], e["v_left"]) for e in events if e["event"] == "command"]
                    limits = chair.comfort
                    assert limits is not None
                    row["steps_over"] = sum(
                        (b - a) / DT > limits.max_accel * 1.01 or (a - b) / DT > limits.max_decel * 1.01
                        for a, b in zip([0.0, *commands], commands, strict=False))
                    row["commands"] = len(commands)
                    rows.append(row)
        finally:
            server.send_signal(signal.SIGKILL)
            server.wait()
            http.close()
    return rows


def bridged_markdown(rows: list[dict[str, Any]], limits: ComfortLimits) -> list[str]:
    """The bridged section's table and notes."""
    def peak(kind: str, field: str, latency: bool, part: str = "ride") -> str:
        values = [getattr(r[kind][part], field) for r in rows if r["latency"] is latency]
        return f"{max(values):.3g}" if values else "–"

    lines = []
    for latency, what in ((False, "loopback, chair-sim's default flags (the README's)"),
                          (True, "100 ± 30 ms each way (chair-sim --latency-ms 100 --jitter-ms 30)")):
        chosen = [r for r in rows if r["latency"] is latency]
        if not chosen:
            continue
        arrived = {kind: sum(r[kind]["status"] == "succeeded" for r in chosen) for kind in ("bridged", "simulated")}
        table_rows = [
            ["trips arrived", f"{arrived['bridged']} / {len(chosen)}", f"{arrived['simulated']} / {len(chosen)}", ""],
            ["largest acceleration (m/s²)", peak("bridged", "max_accel", latency),
             peak("simulated", "max_accel", latency), f"{limits.max_accel:g}"],
            ["largest deceleration (m/s²)", peak("bridged", "max_decel", latency),
             peak("simulated", "max_decel", latency), f"{limits.max_decel:g}"],
            ["largest speed (m/s)", peak("bridged", "max_speed", latency), peak("simulated", "max_speed", latency),
             f"{limits.cruise_speed:g}"],
            ["largest yaw rate (rad/s)", peak("bridged", "max_yaw_rate", latency),
             peak("simulated", "max_yaw_rate", latency), f"{limits.max_yaw_rate:g}"],
            ["largest yaw acceleration up to the final approach (rad/s²)",
             peak("bridged", "max_yaw_accel", latency, "before_approach"),
             peak("simulated", "max_yaw_accel", latency, "before_approach"), f"{limits.max_yaw_accel:g}"],
            ["largest yaw acceleration, the final approach in (rad/s²)", peak("bridged", "max_yaw_accel", latency),
             peak("simulated", "max_yaw_accel", latency), f"{limits.max_yaw_accel:g}"],
            ["ticks more than 1 ms over a period after the one before (of all)",
             f"{sum(r['bridged']['late'] for r in chosen)} of {sum(r['bridged']['ticks'] for r in chosen)}",
             f"{sum(r['simulated']['late'] for r in chosen)} of {sum(r['simulated']['ticks'] for r in chosen)}", ""],
            ["commands whose speed step exceeds one period's change (of all sent)",
             f"{sum(r['steps_over'] for r in chosen)} of {sum(r['commands'] for r in chosen)}", "", "0"],
            ["tick by tick from the telemetry's poses: peak acceleration (m/s²)",
             f"{max(r['bridged']['poses'][0] for r in chosen):.3g}",
             f"{max(r['simulated']['poses'][0] for r in chosen):.3g}", ""],
            ["… ticks above 0.55 m/s² (all trips)", str(sum(r["bridged"]["poses"][1] for r in chosen)),
             str(sum(r["simulated"]["poses"][1] for r in chosen)), ""],
        ]
        lines += [f"{what}:", "", table(["", "bridged (chair-sim)", "simulated (same trips, same service)", "limit"],
                                        table_rows), ""]
    failed = [f"- trip {r['trip']} {kind} ({r['start'][:2]} → {r['goal']}): {r[kind]['status']}: {r[kind]['reason']}"
              for r in rows for kind in ("bridged", "simulated") if r[kind]["status"] != "succeeded"]
    if failed:
        lines += ["Trips that did not arrive:", "", *failed, ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="the first 40 pairs only, 2 bridged trips")
    parser.add_argument("--bridged", type=int, help="bridged trips over a clean link (default 6; 0: none), and two "
                        "over a slow one")
    args = parser.parse_args(argv)
    bridged_count = args.bridged if args.bridged is not None else (2 if args.quick else 6)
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
    bridged_began = time.perf_counter()
    bridged = bridged_rides(bridged_count, LATENCY_TRIPS) if bridged_count > 0 else []
    bridged_s = time.perf_counter() - bridged_began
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
        *([
            "### Bridged chairs over chair-sim, against simulated ones",
            "",
            f"The real service (20 Hz, time scale 1) drives {sum(not r['latency'] for r in bridged)} care-home trips "
            "over chair-sim on loopback — the first the README's walkthrough, chair park → lounge — and "
            f"{sum(r['latency'] for r in bridged)} over a slow link, each beside the same trip on a simulated chair "
            f"on the same service, two of each at a time; {bridged_s:.0f} s. Goal (issue 31): a bridged chair keeps "
            "its limits as a simulated one does.",
            "",
            "Measured per control period (50 ms) from what each chair did: chair-sim's integrated state (`--log-"
            "motion`, `service.tools.chair_sim.ride`: the centre point's mean speed over each period, its change from"
            " one period to the next, every window start 1 ms apart), and for a simulated chair its commands as it "
            "holds them (each for one period from its tick). Not from the telemetry's poses: the last two rows of "
            "each table are speeds worked out tick by tick from them (how the issue measured), which mix in how old "
            "each pose was when read (50 Hz odometry throttled to one a tick) — not the chair's motion.",
            "",
            *bridged_markdown(bridged, limits),
            BEFORE,
            "",
            "Reading the tables. (1) A bridged chair's commands keep its limits on a clean link (the commands "
            "row); what it does over a period can still exceed them by a few per cent where a command reaches "
            "chair-sim a few ms early after one a few ms late (both processes' schedulers on a shared machine). "
            "The floor does not bring a tick sooner after a late one when it drives a bridged base "
            "(`floor.next_tick_at`): its ticks slip instead, hence its many ticks just over a period. (2) A "
            "simulated chair holds each command for exactly one period (`service.control.drivers.sim`: never further "
            "than the arc the checks passed) and stands when it runs out, so a tick more than a period after the one "
            "before stops it for the difference: the dips in its column, on a machine whose other processes used "
            "a share of the cores (above); its commands keep the limits (the 156 trips above). (3) The yaw "
            "acceleration with the final approach in: a trip to a spot with a heading re-aims its last target near "
            "the goal (`Fleet._aim_turn`, to where the turn to the heading ends), which bends the way faster than "
            "the limit on every chair, simulated ones too; not fixed here. (4) Over the slow link the commands "
            "reach the chair 70–130 ms after they leave, in order: one held back behind the one before lands with "
            "the next, and the chair takes two periods' steps at once. No service can smooth what the network does "
            "to its commands' timing: the base's own acceleration limit keeps that ride smooth (README, \"What "
            "stays on the chair\"). Its few commands over a period's change came on the final approach (the "
            "planner, fed poses 0.1 s old, reproduces them there: the re-aimed bend's yaw-rate cap cuts the speed).",
            "",
        ] if bridged else []),
    ])
    write_section("comfort", markdown)
    print(markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
