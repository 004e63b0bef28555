"""Plain vs routed LbCS on a seeded suite of trap scenes, against a grid-search ground truth (issue 5).

    .venv/bin/python benchmarks/bench_routing.py                 # 200 scenes (seeds 1…200), writes `routing`
    .venv/bin/python benchmarks/bench_routing.py --quick         # 40 scenes
    .venv/bin/python benchmarks/bench_routing.py --seed 1000 --count 500
    .venv/bin/python benchmarks/bench_routing.py --seeds 17,42   # reproduce scenes 17 and 42, print all
    .venv/bin/python benchmarks/bench_routing.py --seeds 17 --plot   # … and draw them into benchmarks/.build/
    .venv/bin/python benchmarks/bench_routing.py --no-write      # print the section, leave BENCHMARKS.md alone

Scenes come from `routing_scenes.make(seed)` (cups, doorways, corridors, clutter at three densities,
enclosed goals); the ground truth — reachable or not, the narrowest gap on the widest way, and the
shortest collision-free path — from `routing_truth.ground_truth`, a 2 cm grid search written
independently of the planner's router. Each scene is driven twice in `sampled` mode at dt 0.05: plain
LbCS (`route=False`) and routed LbCS (`route=True`, one `Router` per scene, built and queried under a
timer first). Contacts are counted three ways: the run's own min_clearance, every trace point re-checked
against the obstacles here, and the arcs between trace points re-driven here at 8 sub-steps each.

Per-scene results go to `benchmarks/.build/routing_results.json`. Benchmarks do not fail on goals: the
report says whether each was met and lists the failing seeds.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import re
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import routing_scenes as rs
import routing_truth as rt
from _report import BUILD_DIR, ROOT, CpuWatch, ensure_repo_on_path, load_average, machine_markdown, table, write_section

ensure_repo_on_path()

from planner import ChairGeometry, Gains, NoRoute, Router, Scene, SimulationResult, Status, simulate  # noqa: E402

SECTION = "routing"
CHAIR = ChairGeometry(wheelbase=rs.WHEELBASE, wheel_radius=rs.WHEEL_RADIUS, eta=rs.ETA,
                      max_wheel_speed=rs.MAX_WHEEL_SPEED)
GAINS = Gains(alpha=1.0, beta=0.01, chi=1.0)
BETA = 0.01  # every obstacle's β_k
DT = 0.05
R_W = CHAIR.protective_radius
#: The router keeps at least this fraction of r_w beyond r_w (planner.routing.MARGINS[-1]); reachable
#: scenes whose narrowest gap leaves less are flagged "tight".
TIGHT = 0.05
SUBSTEPS = 8
#: Arrived routed runs longer than this many times the shortest path are listed with the failures.
DETOUR = 1.25
#: Bins of the ground truth's narrowest gap (m) for the by-gap table.
GAP_BINS = (2 * R_W, 2 * R_W * (1 + TIGHT), 1.2, 1.3, 1.4, 1.6, math.inf)
RESULTS = BUILD_DIR / "routing_results.json"

GOAL_ARRIVAL = 0.98
GOAL_REFUSAL = 1.0
GOAL_RATIO = 1.15

assert abs(R_W - rs.R_W) < 1e-12


# ----- one scene ------------------------------------------------------------------------------------


@dataclass
class Run:
    status: str
    reason: str
    time_s: float
    path_length: float
    min_clearance: float  # as the run reports it (nan when rejected)
    trace_clearance: float  # least gap over the trace points, re-checked here
    swept_clearance: float  # least gap over the arcs between trace points, re-driven here
    arc_mismatch: float  # largest gap between a re-driven arc's end and the next trace point, m
    max_wheel_accel: float
    reroutes: int
    targets: int  # waypoints incl. the goal
    sim_s: float  # wall time of simulate()

    @property
    def moved(self) -> bool:
        return self.status != Status.REJECTED.value

    @property
    def contact(self) -> bool:
        return self.moved and (self.min_clearance <= 0 or self.trace_clearance <= 0)

    @property
    def swept_contact(self) -> bool:
        return self.moved and self.swept_clearance <= 0


@dataclass
class Record:
    seed: int
    family: str
    variant: str
    detail: str
    obstacles: int
    redraws: int
    start: tuple[float, float, float]
    goal: tuple[float, float]
    reachable: bool
    bottleneck: float  # clearance beyond r_w at the narrowest point of the widest way, m
    shortest: float  # ground-truth shortest path, m (nan if unreachable)
    grid_shortest: float
    truth_verified: bool
    truth_spread: float
    truth_s: float
    truth_cells: int
    plain: Run
    routed: Run
    build_s: float  # Router construction
    query_s: float  # Router.route
    route_length: float  # the router's polyline (nan if none)
    route_error: str  # NoRoute reason, if any
    plain_trace: list[list[float]] = field(default_factory=list)  # x, y (only kept with --plot)
    routed_trace: list[list[float]] = field(default_factory=list)

    @property
    def tight(self) -> bool:
        return self.reachable and self.bottleneck < TIGHT * R_W

    @property
    def marginal(self) -> bool:
        """Within a grid cell of the chair's width: the grid's reachable/unreachable may be off."""
        return abs(self.bottleneck) < rt.CELL / math.sqrt(2)

    def ratio(self, run: Run) -> float:
        if not (self.reachable and run.status == Status.ARRIVED.value):
            return math.nan
        return run.path_length / self.shortest


def to_scene(sc: rs.Scenario) -> Scene:
    walls = np.column_stack([sc.walls, np.full(sc.walls.shape[0], BETA)]) if sc.walls.shape[0] else None
    return Scene.from_arrays(sc.disks[:, 0], sc.disks[:, 1], sc.disks[:, 2], np.full(sc.disks.shape[0], BETA),
                             walls=walls)


def swept_points(result: SimulationResult, substeps: int = SUBSTEPS) -> tuple[np.ndarray, np.ndarray, float]:
    """Points along the arcs the chair drove between trace rows (eq. 6 with the recorded wheel speeds
    held, solved here in closed form), and the largest mismatch of an arc's end with the next row."""
    tr = result.trace
    if len(tr) < 2:
        return tr.x.copy(), tr.y.copy(), 0.0
    r, s, eta = CHAIR.wheel_radius, CHAIR.wheelbase, CHAIR.eta
    x, y, th = tr.x[:-1], tr.y[:-1], tr.theta[:-1]
    tau = np.diff(tr.t)
    v = 0.5 * r * (tr.v_right[:-1] + tr.v_left[:-1])
    w = r * (tr.v_right[:-1] - tr.v_left[:-1]) / s
    ax, ay = x - eta * np.cos(th), y - eta * np.sin(th)
    f = (np.arange(1, substeps + 1) / substeps)[None, :]
    dt = tau[:, None] * f
    th1 = th[:, None] + w[:, None] * dt
    turning = np.abs(w[:, None] * dt) > 1e-9
    safe_w = np.where(np.abs(w) > 1e-12, w, 1.0)[:, None]
    bx = np.where(turning, (np.sin(th1) - np.sin(th)[:, None]) * (v[:, None] / safe_w),
                  v[:, None] * dt * np.cos(th)[:, None])
    by = np.where(turning, (np.cos(th)[:, None] - np.cos(th1)) * (v[:, None] / safe_w),
                  v[:, None] * dt * np.sin(th)[:, None])
    px = ax[:, None] + bx + eta * np.cos(th1)
    py = ay[:, None] + by + eta * np.sin(th1)
    mismatch = float(np.max(np.hypot(px[:, -1] - tr.x[1:], py[:, -1] - tr.y[1:])))
    return px.ravel(), py.ravel(), mismatch


def measure(sc: rs.Scenario, result: SimulationResult, sim_s: float) -> Run:
    nan = math.nan
    if result.status is Status.REJECTED:
        return Run(result.status.value, result.reason, 0.0, 0.0, nan, nan, nan, 0.0, 0.0, 0,
                   int(result.waypoints.shape[0]), sim_s)
    tr = result.trace
    trace_gap = float(rt.point_clearance(tr.x, tr.y, sc.disks, sc.walls).min()) - R_W
    px, py, mismatch = swept_points(result)
    swept_gap = float(rt.point_clearance(px, py, sc.disks, sc.walls).min()) - R_W if px.size else trace_gap
    return Run(result.status.value, result.reason, result.time_s, result.path_length, result.min_clearance,
               trace_gap, min(trace_gap, swept_gap), mismatch, result.max_wheel_accel, result.reroutes,
               int(result.waypoints.shape[0]), sim_s)


def router_extent(scene: Scene, sc: rs.Scenario) -> tuple[float, float, float, float]:
    """The scene's bounds grown to take in start and goal (as the planner does when it builds its own)."""
    xmin, ymin, xmax, ymax = scene.bounds()
    (sx, sy, _), (gx, gy) = sc.start, sc.goal
    return min(xmin, sx, gx), min(ymin, sy, gy), max(xmax, sx, gx), max(ymax, sy, gy)


def run_scene(sc: rs.Scenario, keep_traces: bool = False) -> Record:
    truth = rt.ground_truth(sc.disks, sc.walls, sc.start[:2], sc.goal, R_W)
    scene = to_scene(sc)
    began = time.perf_counter()
    plain = simulate(scene, CHAIR, GAINS, sc.start, sc.goal, mode="sampled", dt=DT, route=False)
    plain_s = time.perf_counter() - began

    began = time.perf_counter()
    router = Router(scene, R_W, router_extent(scene, sc))
    built = time.perf_counter()
    route_length, route_error = math.nan, ""
    try:
        route_length = router.route(sc.start[:2], sc.goal).length
    except NoRoute as error:
        route_error = error.reason
    queried = time.perf_counter()
    routed = simulate(scene, CHAIR, GAINS, sc.start, sc.goal, mode="sampled", dt=DT, route=True, router=router)
    routed_s = time.perf_counter() - queried

    record = Record(
        sc.seed, sc.family, sc.variant, sc.detail, sc.obstacles, sc.redraws, sc.start, sc.goal,
        truth.reachable, truth.bottleneck, truth.length, truth.grid_length, truth.verified, truth.spread,
        truth.seconds, truth.cells, measure(sc, plain, plain_s), measure(sc, routed, routed_s),
        built - began, queried - built, route_length, route_error)
    if keep_traces:
        record.plain_trace = np.column_stack([plain.trace.x, plain.trace.y]).tolist()
        record.routed_trace = np.column_stack([routed.trace.x, routed.trace.y]).tolist()
    return record


def warm_up() -> float:
    """Compile or cache-load every numba kernel on a small scene; returns the seconds it took."""
    began = time.perf_counter()
    sc = rs.make(1)
    rt.ground_truth(sc.disks, sc.walls, sc.start[:2], sc.goal, R_W)
    scene = to_scene(sc)
    router = Router(scene, R_W, router_extent(scene, sc))
    simulate(scene, CHAIR, GAINS, sc.start, sc.goal, mode="sampled", dt=DT, route=True, router=router, max_time=1.0)
    simulate(scene, CHAIR, GAINS, sc.start, sc.goal, mode="sampled", dt=DT, max_time=1.0)
    return time.perf_counter() - began


def resolution_check(records: list[Record], scenes: int) -> dict[str, float]:
    """The ground truth of the first `scenes` reachable scenes again on a grid half as fine."""
    lengths, gaps, agree = [], [], 0
    chosen = [r for r in records if r.reachable][:scenes]
    for r in chosen:
        sc = rs.make(r.seed)
        fine = rt.ground_truth(sc.disks, sc.walls, sc.start[:2], sc.goal, R_W, cell=rt.CELL / 2)
        agree += fine.reachable
        if fine.reachable:
            lengths.append(abs(r.shortest / fine.length - 1))
            gaps.append(abs(r.bottleneck - fine.bottleneck))
    return {"scenes": len(chosen), "agree": agree, "length": max(lengths, default=math.nan),
            "gap": max(gaps, default=math.nan)}


def planner_version() -> str:
    """The commit, whether planner/ has uncommitted changes, and a digest of planner/*.py as run."""
    digest = hashlib.sha256()
    for path in sorted((ROOT / "planner").glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "planner"], cwd=ROOT, capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit, dirty = "unknown", ""
    return f"commit {commit}{' + uncommitted changes' if dirty else ''}, planner/*.py sha256 {digest.hexdigest()[:12]}"


# ----- statistics -----------------------------------------------------------------------------------


def pct(num: int, den: int) -> str:
    return f"{num}/{den} ({100.0 * num / den:.1f} %)" if den else "—"


def quantile(values: Iterable[float], q: float) -> float:
    data = [v for v in values if math.isfinite(v)]
    return float(np.quantile(data, q)) if data else math.nan


def num(value: float, digits: int = 3) -> str:
    return "—" if not math.isfinite(value) else f"{value:.{digits}g}"


def ms(seconds: float) -> str:
    return "—" if not math.isfinite(seconds) else f"{seconds * 1e3:.3g} ms"


@dataclass
class Figures:
    scenes: int
    reachable: int
    unreachable: int
    arrived: int  # on reachable scenes
    refused: int  # `rejected` on unreachable scenes
    false_refusals: int  # `rejected` on reachable scenes
    arrived_unreachable: int  # should be impossible: the ground truth says there is no way
    contacts: int
    swept_contacts: int
    ratio_median: float
    ratio_p90: float
    ratio_max: float
    time_median: float
    accel_median: float
    accel_max: float
    plan_median: float
    plan_max: float


def figures(records: list[Record], which: str) -> Figures:
    runs = [(r, getattr(r, which)) for r in records]
    reach = [(r, x) for r, x in runs if r.reachable]
    unreach = [(r, x) for r, x in runs if not r.reachable]
    arrived = [(r, x) for r, x in reach if x.status == Status.ARRIVED.value]
    moved = [x for _, x in runs if x.moved]
    ratios = [r.ratio(x) for r, x in arrived]
    plans = [r.build_s + r.query_s for r in records] if which == "routed" else []
    return Figures(
        len(records), len(reach), len(unreach), len(arrived),
        sum(x.status == Status.REJECTED.value for _, x in unreach),
        sum(x.status == Status.REJECTED.value for _, x in reach),
        sum(x.status == Status.ARRIVED.value for _, x in unreach),
        sum(x.contact for _, x in runs), sum(x.swept_contact for _, x in runs),
        quantile(ratios, 0.5), quantile(ratios, 0.9), max(ratios, default=math.nan),
        quantile([x.time_s for _, x in arrived], 0.5),
        quantile([x.max_wheel_accel for x in moved], 0.5), max((x.max_wheel_accel for x in moved), default=math.nan),
        quantile(plans, 0.5), max(plans, default=math.nan))


# ----- report ---------------------------------------------------------------------------------------


def met(ok: bool) -> str:
    return "yes" if ok else "**no**"


def summary_table(plain: Figures, routed: Figures) -> str:
    def rate(f: Figures, num_: int, den: int) -> str:
        return pct(num_, den)

    rows = [
        ["arrived, of reachable scenes", rate(plain, plain.arrived, plain.reachable),
         rate(routed, routed.arrived, routed.reachable), f"≥ {GOAL_ARRIVAL:.0%}",
         met(routed.reachable == 0 or routed.arrived / routed.reachable >= GOAL_ARRIVAL)],
        ["refused (`rejected`), of unreachable scenes", rate(plain, plain.refused, plain.unreachable),
         rate(routed, routed.refused, routed.unreachable), "100 %",
         met(routed.refused == routed.unreachable)],
        ["refused although reachable", str(plain.false_refusals), str(routed.false_refusals), "—", "—"],
        ["arrived although ground truth says unreachable", str(plain.arrived_unreachable),
         str(routed.arrived_unreachable), "0", met(routed.arrived_unreachable == 0)],
        ["contacts (min_clearance ≤ 0 or a trace point inside an inflated obstacle)", str(plain.contacts),
         str(routed.contacts), "0", met(routed.contacts == 0 and plain.contacts == 0)],
        [f"contacts on the arcs between trace points ({SUBSTEPS} sub-steps re-driven)", str(plain.swept_contacts),
         str(routed.swept_contacts), "0", met(routed.swept_contacts == 0 and plain.swept_contacts == 0)],
        ["path length / shortest path, median (arrived runs)", num(plain.ratio_median, 4),
         num(routed.ratio_median, 4), f"≤ {GOAL_RATIO}", met(routed.ratio_median <= GOAL_RATIO)],
        ["path length / shortest path, p90", num(plain.ratio_p90, 4), num(routed.ratio_p90, 4), "—", "—"],
        ["path length / shortest path, max", num(plain.ratio_max, 4), num(routed.ratio_max, 4), "—", "—"],
        ["time to arrive, median", f"{num(plain.time_median)} s", f"{num(routed.time_median)} s", "—", "—"],
        ["max wheel acceleration per run, median / max (rad/s²)",
         f"{num(plain.accel_median)} / {num(plain.accel_max)}",
         f"{num(routed.accel_median)} / {num(routed.accel_max)}", "—", "—"],
        ["planning time (Router build + route query), median / max", "—",
         f"{ms(routed.plan_median)} / {ms(routed.plan_max)}", "—", "—"],
    ]
    return table(["figure", "plain LbCS", "routed LbCS", "goal", "met (routed)?"], rows)


def group_table(records: list[Record], key: Callable[[Record], str]) -> str:
    groups: dict[str, list[Record]] = {}
    for r in records:
        groups.setdefault(key(r), []).append(r)
    rows = []
    for name in sorted(groups, key=lambda k: (rs.FAMILIES.index(k.split(" / ")[0]) if k.split(" / ")[0]
                                               in rs.FAMILIES else 99, k)):
        rec = groups[name]
        p, q = figures(rec, "plain"), figures(rec, "routed")
        rows.append([
            name, str(len(rec)), f"{q.reachable} / {q.unreachable}",
            pct(p.arrived, p.reachable), pct(q.arrived, q.reachable),
            pct(q.refused, q.unreachable), f"{p.contacts} / {q.contacts}",
            f"{num(p.ratio_median, 3)} / {num(q.ratio_median, 3)}", num(q.ratio_p90, 3),
            f"{num(p.time_median)} / {num(q.time_median)} s",
            f"{num(q.accel_median)} / {num(q.accel_max)}",
            f"{ms(q.plan_median)} / {ms(q.plan_max)}",
        ])
    return table(["scenes", "n", "reachable / not", "plain arrived", "routed arrived", "routed refused",
                  "contacts plain / routed", "path ratio median plain / routed", "routed ratio p90",
                  "time median plain / routed", "routed max accel median / max", "planning median / max"], rows)


def truth_note(r: Record) -> str:
    if r.reachable:
        return f"reachable, shortest {r.shortest:.2f} m, narrowest gap {2 * (R_W + r.bottleneck):.3f} m"
    if r.bottleneck + R_W <= 0:
        return "unreachable: closed off even for a point"
    return f"unreachable: narrowest gap {2 * (R_W + r.bottleneck):.3f} m < chair {2 * R_W:.3f} m"


def routed_failures(records: list[Record]) -> list[tuple[Record, str]]:
    out = []
    for r in records:
        x = r.routed
        why = []
        if r.reachable and x.status != Status.ARRIVED.value:
            why.append("did not arrive")
        if not r.reachable and x.status != Status.REJECTED.value:
            why.append("not refused")
        if x.contact or x.swept_contact:
            why.append("contact")
        if math.isfinite(r.ratio(x)) and r.ratio(x) > DETOUR:
            why.append(f"long detour: path {r.ratio(x):.2f}× shortest (the router's route "
                       f"{r.route_length / r.shortest:.2f}×)")
        if why:
            out.append((r, ", ".join(why)))
    return out


def gap_table(records: list[Record]) -> str:
    """Routed outcomes on reachable scenes by the ground truth's narrowest gap on the widest way."""
    rows = []
    for lo, hi in itertools.pairwise(GAP_BINS):
        rec = [r for r in records if r.reachable and lo < 2 * (R_W + r.bottleneck) <= hi]
        if not rec:
            continue
        arrived = [r for r in rec if r.routed.status == Status.ARRIVED.value]
        refused = sum(r.routed.status == Status.REJECTED.value for r in rec)
        detours = sum(math.isfinite(r.ratio(r.routed)) and r.ratio(r.routed) > DETOUR for r in rec)
        label = f"{lo:.3f}–{hi:.3f} m" if math.isfinite(hi) else f"> {lo:.3f} m"
        rows.append([label, str(len(rec)), pct(len(arrived), len(rec)), str(refused), str(detours),
                     num(quantile([r.ratio(r.routed) for r in arrived], 0.5), 4),
                     pct(sum(r.plain.status == Status.ARRIVED.value for r in rec), len(rec))])
    return table(["narrowest gap (chair 2 r_w = " + f"{2 * R_W:.3f} m)", "reachable scenes", "routed arrived",
                  "routed refused", f"routed detours > {DETOUR}×", "routed path ratio median", "plain arrived"], rows)


def pattern_lines(records: list[Record]) -> list[str]:
    """What the routed failures have in common, from the data."""
    failing = routed_failures(records)
    if not failing:
        return []
    def category(r: Record, why: str) -> str:
        reason = r.routed.reason.split(":")[0] if r.routed.status != Status.ARRIVED.value else ""
        return f"{why.split(':')[0]} ({r.routed.status}{': ' + reason if reason else ''})"

    kinds = Counter(category(r, why) for r, why in failing)
    lines = ["Routed failures: " + "; ".join(f"{k} — {v}" for k, v in kinds.most_common()) + "."]
    refused = [r for r in records if r.reachable and r.routed.status == Status.REJECTED.value]
    stated = [(r, re.search(r"narrowest ([0-9.]+) m, chair needs ([0-9.]+) m", r.routed.reason)) for r in refused]
    contradictory = [r.seed for r, m in stated if m and float(m.group(1)) >= float(m.group(2))]
    if contradictory:
        lines.append(
            f"{len(contradictory)} of the {len(refused)} refusals of reachable scenes state in their own reason a "
            f"narrowest gap at least as wide as what the chair needs (seeds {', '.join(map(str, contradictory))}): "
            "the reason's figures do not explain the refusal.")
    passed = [r for r in records if r.reachable and r.routed.status == Status.ARRIVED.value]
    if refused and passed:
        widest_refused = max(2 * (R_W + r.bottleneck) for r in refused)
        narrowest_passed = min(2 * (R_W + r.bottleneck) for r in passed)
        lines.append(
            f"Reachable scenes refused had narrowest gaps of {min(2 * (R_W + r.bottleneck) for r in refused):.3f}–"
            f"{widest_refused:.3f} m by the ground truth (chair {2 * R_W:.3f} m; the router's own minimum with "
            f"its {TIGHT:.0%} margin is {2 * R_W * (1 + TIGHT):.3f} m); the narrowest gap a routed run got through "
            f"was {narrowest_passed:.3f} m.")
    return lines


def common_lines(records: list[Record]) -> list[str]:
    both = [r for r in records if r.reachable and r.plain.status == r.routed.status == Status.ARRIVED.value]
    if not both:
        return []
    def mid(values: Iterable[float]) -> float:
        return quantile(values, 0.5)

    return [f"On the {len(both)} scenes where both arrived: path ratio median plain "
            f"{mid(r.ratio(r.plain) for r in both):.4f} / routed {mid(r.ratio(r.routed) for r in both):.4f}; "
            f"time to arrive median plain {mid(r.plain.time_s for r in both):.1f} s / routed "
            f"{mid(r.routed.time_s for r in both):.1f} s; max wheel acceleration median plain "
            f"{mid(r.plain.max_wheel_accel for r in both):.3g} / routed "
            f"{mid(r.routed.max_wheel_accel for r in both):.3g} rad/s²."]


def failure_lines(records: list[Record]) -> list[str]:
    failing = routed_failures(records)
    if not failing:
        return ["None: routed LbCS arrived on every reachable scene, refused every unreachable one, "
                f"touched nothing and kept every path within {DETOUR}× the shortest."]
    lines = [table(["seed", "scene", "ground truth", "what went wrong", "routed status: reason", "plain status"],
                   [[str(r.seed), f"{r.family} / {r.variant}: {r.detail}", truth_note(r)
                     + (" (tight)" if r.tight else "") + (" (marginal)" if r.marginal else ""), why,
                     f"{r.routed.status}: {r.routed.reason}"
                     + (f" — router: {r.route_error}" if r.route_error and r.routed.status != "rejected" else ""),
                     r.plain.status] for r, why in failing])]
    lines.append("")
    lines.append("Reproduce: `.venv/bin/python benchmarks/bench_routing.py --seeds "
                 + ",".join(str(r.seed) for r, _ in failing) + " --plot`")
    return lines


def plain_failure_lines(records: list[Record]) -> list[str]:
    by: dict[str, list[int]] = {}
    for r in records:
        if r.reachable and r.plain.status != Status.ARRIVED.value:
            by.setdefault(f"reachable, {r.plain.status}", []).append(r.seed)
        if not r.reachable and r.plain.status != Status.REJECTED.value:
            by.setdefault(f"unreachable, {r.plain.status}", []).append(r.seed)
    return [f"- {k} ({len(v)}): {', '.join(map(str, v))}" for k, v in sorted(by.items())]


def truth_lines(records: list[Record], validation: dict[str, object] | None,
                resolution: dict[str, float] | None) -> list[str]:
    lines = []
    reach = [r for r in records if r.reachable]
    gains = [r.grid_shortest / r.shortest - 1 for r in reach if r.truth_verified]
    spreads = [r.truth_spread for r in reach]
    lines.append(
        f"- Grid {rt.CELL * 100:.0f} cm (r_w/{R_W / rt.CELL:.0f}); "
        f"{np.median([r.truth_cells for r in records]):,.0f} cells per scene (median), "
        f"{max(r.truth_cells for r in records):,} max; ground truth took "
        f"{np.median([r.truth_s for r in records]):.2f} s per scene (median), "
        f"{max(r.truth_s for r in records):.2f} s max.")
    unverified = [r.seed for r in reach if not r.truth_verified]
    lines.append(
        f"- Every refined shortest path re-checked segment by segment against the exact obstacles: "
        f"{len(reach) - len(unverified)}/{len(reach)} verified collision-free"
        + (f" (unverified, grid length used: seeds {', '.join(map(str, unverified))})." if unverified else "."))
    if gains:
        lines.append(
            f"- Refinement shortened the 16-connected grid path by {100 * np.median(gains):.2f} % (median), "
            f"{100 * max(gains):.2f} % (max): what an unrefined grid figure would have overstated.")
    if spreads:
        close = sum(s > 1e-3 for s in spreads)
        lines.append(
            f"- The three refined candidates (differently biased grids) agreed within 0.1 % on "
            f"{len(spreads) - close}/{len(spreads)} reachable scenes; where they differed (two ways of nearly the "
            f"same length), the shortest is kept (largest spread {100 * max(spreads):.2f} %).")
    lines.append(
        "- \"Narrowest gap\" is 2 × (r_w + the maximin clearance) on the widest way from start to goal, the start "
        f"and goal themselves included (each keeps ≥ {rs.GAP} m beyond r_w, so counts as a gap of at least "
        f"{2 * (R_W + rs.GAP):.2f} m). Every \"reachable\" is backed by its verified path; \"unreachable\" means no "
        f"chain of {rt.CELL * 100:.0f} cm cells with clearance > r_w joins start and goal.")
    tight = [r.seed for r in records if r.tight]
    marginal = [r.seed for r in records if r.marginal]
    lines.append(
        f"- Tight scenes (reachable, but the narrowest gap leaves less than {TIGHT:.0%} of r_w = "
        f"{100 * TIGHT * R_W:.1f} cm a side, the router's smallest margin): {len(tight)}"
        + (f" — seeds {', '.join(map(str, tight))}" if tight else "") + ".")
    lines.append(
        f"- Marginal scenes (narrowest gap within ±{100 * rt.CELL * math.sqrt(2):.1f} cm of the chair's width, "
        f"where a {rt.CELL * 100:.0f} cm grid can call it either way): {len(marginal)}"
        + (f" — seeds {', '.join(map(str, marginal))}" if marginal else "") + ".")
    if validation:
        errors = np.array(validation["errors"])  # type: ignore[arg-type]
        grid = np.array(validation["grid_errors"])  # type: ignore[arg-type]
        kinds: dict[str, list[float]] = validation["kinds"]  # type: ignore[assignment]
        lines.append(
            f"- Closed-form check ({len(errors)} cases: {len(kinds['disk'])} around a disk, "
            f"{len(kinds['wall end'])} around a wall's end, random sizes and orientations): refined estimate / "
            f"exact − 1 = {100 * np.median(errors):.4f} % median, {100 * errors.max():.4f} % max, "
            f"{100 * errors.min():.4f} % min (never below 0: it is a real path); the unrefined 16-connected grid "
            f"path was {100 * np.median(grid):.2f} % median, {100 * grid.max():.2f} % max too long.")
        door = validation["threshold"]  # type: ignore[assignment]
        cells = ", ".join(f"{100 * d:+.0f} cm → {'reachable' if ok else 'unreachable'}" for d, ok, _ in door)
        lines.append(
            f"- Threshold check, a closed room whose door is 2 r_w + δ wide: {cells}. The grid sees a gap through "
            f"its cell centres, so it may call a gap up to {100 * rt.CELL * math.sqrt(2):.1f} cm wider than the "
            "chair unreachable, never a narrower one reachable.")
    if resolution and resolution["scenes"]:
        lines.append(
            f"- Resolution check: the first {resolution['scenes']:.0f} reachable scenes again on a "
            f"{rt.CELL * 50:.0f} cm grid: {resolution['agree']:.0f} still reachable; shortest lengths differ by "
            f"at most {100 * resolution['length']:.4f} %, bottleneck clearances by at most "
            f"{100 * resolution['gap']:.2f} cm.")
    return lines


def render(records: list[Record], *, args: argparse.Namespace, quick: bool, wall_s: float, warm_s: float,
           validation: dict[str, object] | None, resolution: dict[str, float] | None, load_note: str,
           started_load: str, version: str) -> str:
    plain, routed = figures(records, "plain"), figures(records, "routed")
    seeds = f"seeds {records[0].seed}…{records[-1].seed}" if not args.seeds else f"seeds {args.seeds}"
    mode = "quick run (`--quick`)" if quick else "full run"
    fam = Counter(r.family for r in records)
    tight_excluded = [r for r in records if not r.tight]
    q_ex = figures(tight_excluded, "routed")
    lines = [
        "## Routing: plain vs routed LbCS on trap scenes (`benchmarks/bench_routing.py`)",
        "",
        machine_markdown([
            f"- Method: {mode}, {len(records)} scenes ({seeds}; "
            + ", ".join(f"{fam[f]} {f}" for f in rs.FAMILIES if fam[f]) + "), "
            f"{routed.reachable} reachable and {routed.unreachable} unreachable by the ground truth. "
            f"Chair ς {CHAIR.wheelbase}, r {CHAIR.wheel_radius}, η {CHAIR.eta}, v_max {CHAIR.max_wheel_speed} rad/s "
            f"(r_w {R_W:.4f} m, top speed {CHAIR.max_linear_speed:.3f} m/s); gains α {GAINS.alpha}, β {BETA}, "
            f"χ {GAINS.chi}; `sampled` mode, dt {DT}, default tolerance and time limit. Routed runs get "
            "`route=True` and one `Router(scene, r_w, extent)` per scene, its extent the scene's bounds "
            "grown to take in start and goal.",
            f"- Planner measured: {version}.",
            f"- Wall time {wall_s:.0f} s for the whole benchmark (numba warm-up {warm_s:.1f} s before it, excluded). "
            f"Load: {started_load} at the start; {load_note}.",
        ]),
        "",
        summary_table(plain, routed),
        "",
        f"Routed arrival excluding the {len(records) - len(tight_excluded)} tight scenes (gap leaves < "
        f"{TIGHT:.0%} r_w a side): {pct(q_ex.arrived, q_ex.reachable)}. "
        "Path ratio = the run's path length (arc length of the centre point) / the ground-truth shortest "
        "collision-free path. Time to arrive is simulated time. Max wheel acceleration is the run's largest "
        "change of a wheel's speed between ticks over the tick, over runs that moved. Planning time is timed "
        "here around `Router(...)` and `router.route(start, goal)`; `simulate` then queries the same router "
        "again.",
        "",
        *common_lines(records),
        "",
        "### By family",
        "",
        group_table(records, lambda r: r.family),
        "",
        "### By family and variant",
        "",
        group_table(records, lambda r: f"{r.family} / {r.variant.replace(', ', ' / ')}"),
        "",
        "### Routed LbCS by the narrowest gap on the way (reachable scenes)",
        "",
        gap_table(records),
        "",
        "### Failing scenes, routed LbCS",
        "",
        *pattern_lines(records),
        "",
        *failure_lines(records),
        "",
        "### Plain LbCS failures (expected: potential fields are trapped; listed for reproduction)",
        "",
        *plain_failure_lines(records),
        "",
        "### Ground truth",
        "",
        "Independent of the planner (`benchmarks/routing_truth.py`): the exact distance from every cell centre "
        f"of a {rt.CELL * 100:.0f} cm grid to the nearest obstacle surface (disks, and walls as capsules), numpy, "
        "obstacle by obstacle on the grid slice each can reach. Free = clearance > r_w. Reachability and the "
        "narrowest gap: a widest-path (maximin) search over 8-connected cells. Shortest path: A* over "
        "16-connected free cells (+2 mm), then refined in continuous space with exact segment distances "
        "(line-of-sight shortcutting, subdivision, relaxing each vertex towards its neighbours' midpoint while "
        "both segments keep clearance > r_w) — a verified collision-free path, so an upper bound of the true "
        "shortest. Three differently biased searches (16-connected, 8-connected, 16-connected on a grid "
        "turned by atan(1/2)/2) are refined and the shortest kept, so the grid's directional bias cannot "
        "pick the longer of two nearly equal ways.",
        "",
        *truth_lines(records, validation, resolution),
        "",
        "### Notes",
        "",
        "- Scenes: `benchmarks/routing_scenes.py` (family = seed mod 5, every scene turned by a random angle; "
        f"start and goal ≥ {rs.GAP} m beyond r_w from every obstacle and ≥ {rs.MIN_TRIP} m apart, else redrawn "
        f"— {sum(r.redraws for r in records)} draws discarded in all). Obstacles per scene: median "
        f"{np.median([r.obstacles for r in records]):.0f}, max {max(r.obstacles for r in records)}.",
        f"- Per-scene results: `benchmarks/.build/{RESULTS.name}`. A re-driven arc ended at most "
        f"{max((max(r.plain.arc_mismatch, r.routed.arc_mismatch) for r in records), default=0):.1e} m from the "
        "next trace point (the sub-step check integrates the same kinematics).",
    ]
    return "\n".join(lines)


# ----- reproduction and plots -----------------------------------------------------------------------


def describe(r: Record) -> str:
    out = [f"seed {r.seed}: {r.family} / {r.variant}: {r.detail}",
           f"  start {tuple(round(v, 3) for v in r.start)}, goal {tuple(round(v, 3) for v in r.goal)}, "
           f"{r.obstacles} obstacles",
           f"  ground truth: {truth_note(r)} (bottleneck {r.bottleneck:+.4f} m beyond r_w)"]
    for name in ("plain", "routed"):
        x: Run = getattr(r, name)
        ratio = r.ratio(x)
        out.append(f"  {name}: {x.status} — {x.reason}")
        out.append(f"    path {x.path_length:.2f} m" + (f" ({ratio:.3f}× shortest)" if math.isfinite(ratio) else "")
                   + f", time {x.time_s:.1f} s, min clearance {x.min_clearance:.4f} (trace {x.trace_clearance:.4f}, "
                   f"arcs {x.swept_clearance:.4f}), max accel {x.max_wheel_accel:.2f}, reroutes {x.reroutes}, "
                   f"targets {x.targets}")
    out.append(f"  router: build {ms(r.build_s)}, query {ms(r.query_s)}, "
               + (f"route {r.route_length:.2f} m" if math.isfinite(r.route_length) else f"NoRoute: {r.route_error}"))
    return "\n".join(out)


def plot(records: list[Record], path: Path) -> Path | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("bench_routing: matplotlib is not installed; no plot", file=sys.stderr)
        return None
    cols = min(4, len(records))
    rows = math.ceil(len(records) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 5 * rows), squeeze=False)
    for ax, r in zip(axes.ravel(), records, strict=False):
        sc = rs.make(r.seed)
        for x, y, rad in sc.disks:
            ax.add_patch(plt.Circle((x, y), rad, color="0.2"))
            ax.add_patch(plt.Circle((x, y), rad + R_W, color="tab:red", fill=False, lw=0.4, ls=":"))
        for x1, y1, x2, y2, t in sc.walls:
            ax.plot([x1, x2], [y1, y2], color="0.2", lw=max(1.0, t * 20), solid_capstyle="round")
        truth = rt.ground_truth(sc.disks, sc.walls, sc.start[:2], sc.goal, R_W)
        if truth.reachable:
            ax.plot(truth.path[:, 0], truth.path[:, 1], "k--", lw=0.8, label="shortest (ground truth)")
        for trace, style, name in ((r.plain_trace, "tab:orange", "plain"), (r.routed_trace, "tab:blue", "routed")):
            if trace:
                a = np.array(trace)
                ax.plot(a[:, 0], a[:, 1], color=style, lw=1.2, label=f"{name}: {getattr(r, name).status}")
        ax.plot(*sc.start[:2], "go")
        ax.plot(*sc.goal, "r*", ms=12)
        ax.set_aspect("equal")
        ax.set_title(f"seed {r.seed}: {r.family} / {r.variant}\n{truth_note(r)}", fontsize=8)
        ax.legend(fontsize=7, loc="best")
    for ax in axes.ravel()[len(records):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


# ----- main -----------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="40 scenes, fewer closed-form checks")
    parser.add_argument("--seed", type=int, default=1, help="first scene seed (default 1)")
    parser.add_argument("--count", type=int, default=None, help="number of scenes (default 200, quick 40)")
    parser.add_argument("--seeds", type=str, default="", help="comma-separated seeds to reproduce (implies --no-write)")
    parser.add_argument("--plot", action="store_true", help="draw the scenes (with --seeds) into benchmarks/.build/")
    parser.add_argument("--no-write", action="store_true", help="print the section instead of writing it")
    args = parser.parse_args(argv)

    started_load = load_average()
    watch = CpuWatch()
    version = planner_version()
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    if args.seeds:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    else:
        count = args.count if args.count is not None else (40 if args.quick else 200)
        seeds = list(range(args.seed, args.seed + count))
    reproducing = bool(args.seeds)
    print(f"bench_routing: {len(seeds)} scenes, seeds {seeds[0]}…{seeds[-1]}", flush=True)
    warm_s = warm_up()
    print(f"  warm-up {warm_s:.1f} s", flush=True)

    began = time.perf_counter()
    records: list[Record] = []
    for k, seed in enumerate(seeds):
        sc = rs.make(seed)
        rec = run_scene(sc, keep_traces=args.plot)
        records.append(rec)
        if reproducing:
            print(describe(rec), flush=True)
        elif (k + 1) % 20 == 0 or k + 1 == len(seeds):
            done = time.perf_counter() - began
            print(f"  {k + 1}/{len(seeds)} scenes, {done:.0f} s", flush=True)
    validation = None if reproducing else rt.validate(R_W, cases=8 if args.quick else 24)
    resolution = None if reproducing or args.quick else resolution_check(records, 12)
    wall_s = time.perf_counter() - began
    if planner_version() != version:
        version += " — **planner/ changed while the benchmark ran: rerun it**"
        print("bench_routing: planner/ changed while the benchmark ran; the figures mix two versions",
              file=sys.stderr)

    out = [asdict(r) for r in records]
    for item in out:
        item.pop("plain_trace")
        item.pop("routed_trace")
    results = RESULTS.with_name("routing_results_seeds.json") if reproducing else RESULTS
    results.write_text(json.dumps(out, indent=1, default=float), encoding="utf-8")
    if args.plot:
        path = plot(records, BUILD_DIR / f"routing_seeds_{'_'.join(map(str, seeds[:8]))}.png")
        if path:
            print(f"bench_routing: plot in {path}")
    if reproducing:
        return 0
    section = render(records, args=args, quick=args.quick, wall_s=wall_s, warm_s=warm_s,
                     validation=validation, resolution=resolution, load_note=watch.summary(),
                     started_load=started_load, version=version)
    if args.no_write:
        print(section)
    else:
        path = write_section(SECTION, section)
        print(section)
        print(f"\nbench_routing: wrote section '{SECTION}' of {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
