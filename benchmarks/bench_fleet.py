"""Several chairs on the care home at once (issue 9): contacts, arrivals, waits, trip time over solo.

    .venv/bin/python benchmarks/bench_fleet.py            # 100 seeded trip sets for each N in 2, 4, 8, 12
    .venv/bin/python benchmarks/bench_fleet.py --quick    # 10 sets each

Each set sends N chairs at once from N distinct places of the care home (spots and destination points,
the unreachable linen store left out) to N other distinct places, each chair taking the spot's heading:
`planner.simulate_fleet` at 20 Hz, routed. Every chair's solo trip (alone on the floor) is the yardstick
for its trip time. The per-tick cost is the wall time of `Fleet.tick` (every chair's command for one
control period) divided by the chairs on trips. Runs on both cores (one process per core).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import CpuWatch, ensure_repo_on_path, machine_markdown, table, write_section

ensure_repo_on_path()

from floorplans import load_plan  # noqa: E402
from floorplans.planning import plan_chair, plan_gains, plan_scene  # noqa: E402
from planner import Status, simulate_fleet  # noqa: E402

DT = 0.05
SIZES = (2, 4, 8, 12)
PLAN = load_plan("care_home")
GAINS = plan_gains(PLAN)
SCENE = plan_scene(PLAN, GAINS)
CHAIR = plan_chair(PLAN)
PLACES = [(x, y, theta) for d in PLAN.destinations if d.name != "linen store" for x, y, theta in d.spot_poses()]


Place = tuple[float, float, float]


def trip_sets(n: int, count: int, seed: int) -> list[list[tuple[Place, Place]]]:
    rng = random.Random(seed * 1000 + n)
    sets = []
    for _ in range(count):
        picks = rng.sample(range(len(PLACES)), 2 * n)
        starts = [PLACES[k] for k in picks[:n]]
        goals = [PLACES[k] for k in picks[n:]]
        starts = [(x, y, rng.uniform(-math.pi, math.pi) if th is None else th) for x, y, th in starts]
        sets.append(list(zip(starts, goals, strict=True)))
    return sets


def run_set(trips: list) -> dict[str, object]:
    rows = [(CHAIR, start, goal[:2]) for start, goal in trips]
    result = simulate_fleet(SCENE, rows, GAINS, headings=[goal[2] for _, goal in trips], dt=DT, record=False)
    return {
        "min_pair": result.min_pair_distance,
        "chairs": [(c.status.value, c.time_s, c.traffic_timeout, c.reason) for c in result.chairs],
        "tick_seconds": result.tick_seconds,
        "ticks": result.ticks,
        "chair_ticks": sum(int(c.time_s / DT) for c in result.chairs),
    }


def run_solo(trip: tuple) -> tuple[str, float]:
    start, goal = trip
    result = simulate_fleet(SCENE, [(CHAIR, start, goal[:2])], GAINS, headings=[goal[2]], dt=DT, record=False)
    return result.chairs[0].status.value, result.chairs[0].time_s


def percentile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="10 sets per N instead of 100")
    parser.add_argument("--sets", type=int, default=None, help="sets per N")
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args(argv)
    count = args.sets or (10 if args.quick else 100)
    watch = CpuWatch()
    began = time.perf_counter()
    sets = {n: trip_sets(n, count, args.seed) for n in SIZES}
    solos = sorted({(s, g) for n in SIZES for trips in sets[n] for s, g in trips})
    context = multiprocessing.get_context("fork")
    with context.Pool(2) as pool:
        solo = dict(zip(solos, pool.map(run_solo, solos, chunksize=4), strict=True))
        results = {n: pool.map(run_set, sets[n], chunksize=1) for n in SIZES}
    rows = []
    failures: list[str] = []
    budget = {}
    for n in SIZES:
        trips = [t for trips in sets[n] for t in trips]
        outcomes = [c for r in results[n] for c in r["chairs"]]
        contacts = sum(1 for r in results[n] if r["min_pair"] <= 0.0)
        arrived = sum(1 for c in outcomes if c[0] == Status.ARRIVED.value)
        waited_out = sum(1 for c in outcomes if c[2])
        ratios = []
        for trip, outcome in zip(trips, outcomes, strict=True):
            solo_status, solo_time = solo[trip]
            if outcome[0] == Status.ARRIVED.value and solo_status == Status.ARRIVED.value and solo_time > 0:
                ratios.append(outcome[1] / solo_time)
            elif outcome[0] != Status.ARRIVED.value and len(failures) < 12:
                failures.append(f"N={n}: {trip[0][:2]} → {trip[1][:2]}: {outcome[0]}: {outcome[3][:160]}")
        solo_failed = sum(1 for trip in trips if solo[trip][0] != Status.ARRIVED.value)
        per_chair_us = (sum(r["tick_seconds"] for r in results[n]) / max(1, sum(r["chair_ticks"] for r in results[n])))
        per_tick_ms = statistics.median(r["tick_seconds"] / max(1, r["ticks"]) for r in results[n]) * 1e3
        budget[n] = per_tick_ms / (DT * 1e3)
        closest = min(r["min_pair"] for r in results[n])
        rows.append([str(n), str(count), str(len(outcomes)), str(contacts), f"{closest:.3f}",
                     f"{100 * arrived / len(outcomes):.1f} %", str(waited_out), str(solo_failed),
                     f"{statistics.median(ratios):.2f}" if ratios else "n/a", f"{percentile(ratios, 0.9):.2f}",
                     f"{per_chair_us * 1e6:.0f} µs", f"{per_tick_ms:.2f} ms ({100 * budget[n]:.1f} % of 50 ms)"])
    elapsed = time.perf_counter() - began
    header = ["N", "sets", "trips", "sets with a contact", "closest approach (m)", "arrived", "timed out waiting",
              "solo trip fails too", "median time / solo", "p90 time / solo", "tick cost per chair",
              "Fleet.tick per tick (median)"]
    markdown = "\n".join([
        "## Several chairs on one floor (`benchmarks/bench_fleet.py`)",
        "",
        machine_markdown([f"- {count} seeded sets per N (seed {args.seed}), care home, 20 Hz, routed; "
                          f"{elapsed:.0f} s on 2 processes; {watch.summary()}"]),
        "",
        "Goals (issue 9): 0 contacts at every N; ≥ 99 % of trips arrive for N ≤ 8; median trip time ≤ 1.3× solo "
        "at N = 4; one core drives 12 chairs at 20 Hz with ≤ 10 % of its time (Fleet.tick ≤ 5 ms per tick).",
        "",
        table(header, rows),
        "",
        "A contact is any instant (ticks and 8 points of every arc between them) at which two chairs' protective "
        "disks overlap; the closest approach is the least gap between two disks over all sets. "
        "\"Solo trip fails too\" counts trips that do not arrive even alone on the floor (not traffic).",
        "",
        *(["Trips that did not arrive (first few):", "", *[f"- {line}" for line in failures], ""] if failures else []),
    ])
    write_section("fleet", markdown)
    print(markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
