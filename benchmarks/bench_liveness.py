"""Do all the chairs get there? Many chairs at once on generated floors the planner was not tuned to, and the
care home's noon rush.

    .venv/bin/python benchmarks/bench_liveness.py            # 200 floors (50 seeds of each kind)
    .venv/bin/python benchmarks/bench_liveness.py --quick    # 20 floors

Each case is one floor of `floorplans.generate_floors` (corridor with alcoves, ring corridor, hall and dining
room behind one door, furnished room) and one set of 6-12 chairs sent at once (`trip_set`), driven by
`planner.simulate_fleet` at 20 Hz, routed, with the default traffic wait limit. Every chair's trip is first
run alone on the floor: a goal the chair cannot reach even alone is unreachable, counted apart and left out
of the set. The makespan is the time until the last chair of the set arrived (or its trip ended), over the
slowest of the set's solo trips. The noon rush: ten chairs from the lounge and the chair park to the care
home's dining room (its eight places) and the tea room and washroom beside it.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import CpuWatch, ensure_repo_on_path, machine_markdown, table, write_section

ensure_repo_on_path()

from floorplans import load_plan  # noqa: E402
from floorplans.generate_floors import KINDS, Trip, generate_floor, trip_set  # noqa: E402
from floorplans.planning import plan_chair, plan_gains, plan_scene  # noqa: E402
from planner import Status, simulate_fleet  # noqa: E402

DT = 0.05
#: The longest a chair may wait at a time (the issue's goal), chair s.
WAIT_GOAL_S = 120.0

Case = tuple[str, int]  # floor kind and seed ("care_home", 0 for the noon rush)


def noon_rush() -> list[Trip]:
    plan = load_plan("care_home")
    by_name = {d.name: d.spot_poses() for d in plan.destinations}
    starts = [*by_name["chair park"], *by_name["lounge"][:2]]
    goals = [*by_name["dining room"], *by_name["tea room"], *by_name["washroom"]]
    return [((x, y, theta or 0.0), goal) for (x, y, theta), goal in zip(starts, goals, strict=True)]


def case_setup(case: Case):
    kind, seed = case
    if kind == "care_home":
        plan = load_plan("care_home")
        trips = noon_rush()
    else:
        floor = generate_floor(kind, seed)
        plan = floor.plan
        trips = trip_set(floor, seed)
    gains = plan_gains(plan)
    return plan_scene(plan, gains), gains, plan_chair(plan), trips


def run_case(case: Case) -> dict[str, object]:
    scene, gains, chair, trips = case_setup(case)
    solo = []
    for start, goal in trips:
        alone = simulate_fleet(scene, [(chair, start, goal[:2])], gains, headings=[goal[2]], dt=DT, record=False)
        solo.append((alone.chairs[0].status.value, alone.chairs[0].time_s, alone.chairs[0].reason))
    reachable = [k for k, (status, _, _) in enumerate(solo) if status == Status.ARRIVED.value]
    began = time.perf_counter()
    result = simulate_fleet(scene, [(chair, trips[k][0], trips[k][1][:2]) for k in reachable], gains,
                            headings=[trips[k][1][2] for k in reachable], dt=DT, record=False)
    compute_s = time.perf_counter() - began
    chairs = [{"status": c.status.value, "time_s": c.time_s, "reason": c.reason, "traffic_timeout": c.traffic_timeout,
               "longest_wait_s": max((w.end_s - w.start_s for w in c.waits), default=0.0),
               "off_goal_m": math.hypot(c.final_pose[0] - c.goal[0], c.final_pose[1] - c.goal[1])}
              for c in result.chairs]
    slowest_solo = max((solo[k][1] for k in reachable), default=math.nan)
    ends = [c["time_s"] for c in chairs]
    unreachable = [solo[k][2] for k in range(len(trips)) if k not in reachable]
    return {"case": case, "chairs": chairs, "unreachable": unreachable,
            "min_pair": result.min_pair_distance, "makespan_ratio": (max(ends) / slowest_solo) if ends else math.nan,
            "makespan_s": max(ends, default=0.0), "compute_s": compute_s}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="5 seeds of each kind instead of 50")
    parser.add_argument("--seeds", type=int, default=None, help="seeds of each floor kind")
    args = parser.parse_args(argv)
    seeds = args.seeds or (5 if args.quick else 50)
    watch = CpuWatch()
    began = time.perf_counter()
    cases: list[Case] = [("care_home", 0)] + [(kind, seed) for seed in range(1, seeds + 1) for kind in KINDS]
    context = multiprocessing.get_context("fork")
    with context.Pool(2) as pool:
        # The slow cases (standoffs run to the traffic wait limit) spread over both workers as they come.
        results = pool.map(run_case, cases, chunksize=1)
    elapsed = time.perf_counter() - began
    rows = []
    failures: list[str] = []
    for kind in KINDS:
        mine = [r for r in results if r["case"][0] == kind]
        chairs = [c for r in mine for c in r["chairs"]]
        arrived = sum(1 for c in chairs if c["status"] == Status.ARRIVED.value)
        ratios = [r["makespan_ratio"] for r in mine if r["chairs"]]
        sizes = Counter(len(r["chairs"]) + len(r["unreachable"]) for r in mine)
        rows.append([
            kind, str(len(mine)), f"{min(sizes)}-{max(sizes)}", str(len(chairs)),
            str(sum(len(r["unreachable"]) for r in mine)),
            f"{100 * arrived / max(1, len(chairs)):.1f} % ({arrived})",
            str(sum(1 for r in mine if r["min_pair"] <= 0.0)), f"{min(r['min_pair'] for r in mine):.3f}",
            str(sum(1 for c in chairs if c["traffic_timeout"])),
            str(sum(1 for c in chairs if c["longest_wait_s"] > WAIT_GOAL_S)),
            f"{max(c['longest_wait_s'] for c in chairs):.0f} s",
            f"{statistics.median(ratios):.2f}", f"{max(ratios):.2f}",
            str(sum(1 for c in chairs if c["status"] == Status.ARRIVED.value and c["off_goal_m"] > 0.05)),
        ])
        for r in mine:
            for c in r["chairs"]:
                if c["status"] != Status.ARRIVED.value and len(failures) < 20:
                    failures.append(f"{kind} {r['case'][1]}: {c['status']}: {c['reason'][:200]}")
    rush = next(r for r in results if r["case"][0] == "care_home")
    rush_arrived = sum(1 for c in rush["chairs"] if c["status"] == Status.ARRIVED.value)
    every = [c for r in results if r["case"][0] != "care_home" for c in r["chairs"]]
    total_arrived = sum(1 for c in every if c["status"] == Status.ARRIVED.value)
    header = ["floors", "cases", "chairs per case", "chairs driven", "goals unreachable alone", "arrived",
              "cases with a contact", "closest approach (m)", "traffic wait limit reached",
              f"waits > {WAIT_GOAL_S:g} s",
              "longest wait", "median makespan / slowest solo", "worst makespan / slowest solo",
              "arrived > 5 cm off the spot"]
    markdown = "\n".join([
        "## Liveness: every chair arrives? (`benchmarks/bench_liveness.py`)",
        "",
        machine_markdown([f"- {seeds} seeds of each floor kind, `floorplans.generate_floors`; 20 Hz, routed, "
                          f"traffic wait limit 300 s; {elapsed:.0f} s on 2 processes; {watch.summary()}"]),
        "",
        "Goals (issue 33): ≥ 99.5 % of chairs arrive, 0 contacts, no wait over 120 s, median makespan ≤ 1.5× the "
        "slowest solo trip, the traffic wait limit never reached; the noon rush: all 10 arrive.",
        "",
        table(header, rows),
        "",
        f"All generated floors: {total_arrived} of {len(every)} chairs arrived "
        f"({100 * total_arrived / max(1, len(every)):.1f} %).",
        "",
        f"Noon rush on the care home (10 chairs, lounge and chair park to the dining room, tea room and washroom): "
        f"{rush_arrived} of {len(rush['chairs'])} arrived, makespan {rush['makespan_s']:.0f} s "
        f"({rush['makespan_ratio']:.2f}× the slowest solo trip), {rush['compute_s']:.0f} s of compute.",
        "",
        *(["Chairs that did not arrive (first few):", "", *[f"- {line}" for line in failures], ""] if failures else []),
    ])
    write_section("liveness", markdown)
    print(markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
