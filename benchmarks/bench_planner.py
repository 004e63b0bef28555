"""Planner speed beside the C yardstick (`../shared/bench/lbcs_ref.c`), measured in the same run.

    .venv/bin/python benchmarks/bench_planner.py            # full run, rewrites the `planner` section
    .venv/bin/python benchmarks/bench_planner.py --quick    # fewer repeats, 100 batched runs instead of 1,000
    .venv/bin/python benchmarks/bench_planner.py --no-write # print the section, leave BENCHMARKS.md alone

Measures (issue 2, "Speed"): (a) Example 1 in `paper` mode at dt = 0.01, one run, ns per step with and
without a trace; (b) 1,000 runs of Example 1 with θ0 = 0.001·i through `simulate_batch`, ns per
trajectory-step and the speed-up of numba's parallel loop; (c) Example 1 plus 999 far-away obstacles
(placed exactly as lbcs_ref places them), ns per step. Also `sampled` mode at dt = 0.05 on Example 1 and
on the care home, the per-tick cost of `Controller.command`, numba's first-call compile and cache-load
times (in child processes with a scratch NUMBA_CACHE_DIR) and the peak memory of a recorded run.

Numba compile time is excluded from every speed figure (warm-up first). Each figure is the median of
several repeats, with the planner and the C program interleaved so that load from other users of the
machine hits both alike; the ratio planner/C is what counts.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from _report import (
    BUILD_DIR,
    ROOT,
    CpuWatch,
    ensure_repo_on_path,
    fmt_ns,
    load_average,
    machine_markdown,
    median,
    table,
    write_section,
)

ensure_repo_on_path()

import numba  # noqa: E402

import planner  # noqa: E402
from planner import ChairGeometry, Controller, Gains, Scene, simulate, simulate_batch  # noqa: E402

SECTION = "planner"
C_SOURCE = ROOT.parent / "shared" / "bench" / "lbcs_ref.c"
C_BINARY = BUILD_DIR / "lbcs_ref"
GOAL_RATIO = 2.0

# Example 1 exactly as lbcs_ref.c integrates it (paper Table 1).
CHAIR = ChairGeometry(wheelbase=5.0, wheel_radius=2.0, eta=3.0, max_wheel_speed=1.0)
GAINS = Gains(alpha=2.0, beta=0.01, chi=1.0)
START = (10.0, 10.0, 0.0)
GOAL = (100.0, 100.0)
TOLERANCE = 0.1
MAX_TIME = 1000.0  # lbcs_ref's tmax

#: Real-chair defaults when a floor plan carries no chair (planner_api.md's example chair).
CARE_HOME_CHAIR = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.30, max_wheel_speed=5.0)
CONTROL_HZ = 20


def example1_scene(obstacles: int = 1) -> Scene:
    """Example 1's obstacle, plus obstacles − 1 far-away ones placed as lbcs_ref places them."""
    k = np.arange(1, obstacles, dtype=float)
    x = np.concatenate(([50.0], 1000.0 + 30.0 * k))
    y = np.concatenate(([50.0], np.full(k.size, -1000.0)))
    radius = np.concatenate(([10.0], np.ones(k.size)))
    return Scene.from_arrays(x, y, radius, np.full(obstacles, 0.01))


def batch_starts(runs: int) -> np.ndarray:
    return np.column_stack([np.full(runs, START[0]), np.full(runs, START[1]), 0.001 * np.arange(runs)])


# ----- the C yardstick ------------------------------------------------------------------------------


@dataclass(frozen=True)
class CRun:
    steps: int
    seconds: float
    ns_per_step: float


def build_c() -> tuple[Path | None, str]:
    """Compile lbcs_ref.c into benchmarks/.build/ (when stale); returns (binary or None, description)."""
    if not C_SOURCE.is_file():
        return None, f"absent ({C_SOURCE} not found), so no ratios"
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        return None, "not built (no gcc/cc on PATH), so no ratios"
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    if not C_BINARY.exists() or C_BINARY.stat().st_mtime < C_SOURCE.stat().st_mtime:
        built = subprocess.run(
            [compiler, "-O2", "-o", str(C_BINARY), str(C_SOURCE), "-lm"], capture_output=True, text=True
        )
        if built.returncode != 0:
            return None, f"failed to build ({built.stderr.strip()[:200]}), so no ratios"
    version = subprocess.run([compiler, "--version"], capture_output=True, text=True).stdout.splitlines()
    return C_BINARY, (
        f"`../shared/bench/lbcs_ref.c` built with `{Path(compiler).name} -O2 … -lm` "
        f"({version[0] if version else 'unknown version'}) into `benchmarks/.build/`"
    )


def run_c(binary: Path, dt: float, runs: int, obstacles: int) -> CRun:
    out = subprocess.run(
        [str(binary), f"{dt:g}", str(runs), str(obstacles)], capture_output=True, text=True, check=True
    ).stdout.split()
    fields = dict(zip(out[::2], out[1::2], strict=True))
    return CRun(int(fields["steps"]), float(fields["seconds"]), float(fields["ns_per_step"]))


# ----- measurements ---------------------------------------------------------------------------------


@dataclass
class Figure:
    """One benchmark: per-repeat planner and C figures (ns per step), plus step counts."""

    key: str  # short name for the step-count table
    label: str
    planner_ns: list[float]
    c_ns: list[float]
    planner_steps: int
    c_steps: int | None
    planner_wall_ns: list[float]
    c_wall_ns: list[float]
    goal: bool = True  # whether the ≤ 2× goal applies
    unit: str = "ns/step"
    cpu_per_wall: float | None = None
    extra: str = ""

    @property
    def planner(self) -> float:
        return median(self.planner_ns)

    @property
    def c(self) -> float | None:
        return median(self.c_ns) if self.c_ns else None

    @property
    def ratio(self) -> float | None:
        return self.planner / self.c if self.c else None

    @property
    def ratio_best(self) -> float | None:
        return min(self.planner_ns) / min(self.c_ns) if self.c_ns else None

    @property
    def met(self) -> bool | None:
        return None if self.ratio is None or not self.goal else self.ratio <= GOAL_RATIO


def interleaved(
    repeats: int, planner_once: Callable[[], tuple[float, int, float]], c_once: Callable[[], CRun] | None
) -> tuple[list[tuple[float, int, float]], list[CRun]]:
    """Alternate planner and C measurements (and which goes first) so drifting load hits both."""
    ours: list[tuple[float, int, float]] = []
    theirs: list[CRun] = []
    for i in range(repeats):
        order = [0, 1] if i % 2 == 0 else [1, 0]
        for which in order:
            if which == 0:
                ours.append(planner_once())
            elif c_once is not None:
                theirs.append(c_once())
    return ours, theirs


def timed(call: Callable[[], object]) -> tuple[object, float, float]:
    """(result, wall ns, process CPU s / wall s)."""
    cpu0 = time.process_time()
    t0 = time.perf_counter_ns()
    result = call()
    wall = time.perf_counter_ns() - t0
    cpu = time.process_time() - cpu0
    return result, float(wall), cpu / (wall * 1e-9) if wall else float("nan")


def simulate_once(scene: Scene, mode: str, dt: float, record: bool) -> tuple[float, int, float]:
    result, wall, cpu = timed(
        lambda: simulate(
            scene,
            CHAIR,
            GAINS,
            START,
            GOAL,
            mode=mode,
            dt=dt,
            tolerance=TOLERANCE,
            max_time=MAX_TIME,
            record=record,
        )
    )
    if result.status != "arrived":
        raise RuntimeError(f"Example 1 ({mode}, dt={dt}) did not arrive: {result.reason}")
    return wall, result.steps, cpu


def figure(
    key: str, label: str, ours: list[tuple[float, int, float]], theirs: list[CRun], **kwargs: object
) -> Figure:
    return Figure(
        key=key,
        label=label,
        planner_ns=[wall / steps for wall, steps, _ in ours],
        c_ns=[run.ns_per_step for run in theirs],
        planner_steps=ours[0][1],
        c_steps=theirs[0].steps if theirs else None,
        planner_wall_ns=[wall for wall, _, _ in ours],
        c_wall_ns=[run.seconds * 1e9 for run in theirs],
        cpu_per_wall=median(cpu for _, _, cpu in ours),
        **kwargs,
    )


def bench_single(c_binary: Path | None, repeats: int) -> list[Figure]:
    scene = example1_scene(1)
    c_once = (lambda: run_c(c_binary, 0.01, 1, 1)) if c_binary else None
    figures = []
    for record in (False, True):
        print(f"  (a) Example 1, paper, dt=0.01, record={record}", flush=True)
        ours, theirs = interleaved(
            5 * repeats, lambda r=record: simulate_once(scene, "paper", 0.01, r), c_once
        )
        figures.append(
            figure(
                f"(a) record={record}",
                f"(a) Example 1, `paper`, dt = 0.01, one run, record={record}",
                ours,
                theirs,
            )
        )
    return figures


def bench_batch(c_binary: Path | None, runs: int, repeats: int) -> tuple[Figure, Figure, dict]:
    scene = example1_scene(1)
    starts = batch_starts(runs)
    threads = numba.get_num_threads()

    def once(n_threads: int) -> tuple[float, int, float]:
        numba.set_num_threads(n_threads)
        try:
            result, wall, cpu = timed(
                lambda: simulate_batch(
                    scene,
                    CHAIR,
                    GAINS,
                    starts,
                    np.array(GOAL),
                    mode="paper",
                    dt=0.01,
                    tolerance=TOLERANCE,
                    max_time=MAX_TIME,
                )
            )
        finally:
            numba.set_num_threads(threads)
        statuses = set(result.status.tolist())
        if statuses != {"arrived"}:
            raise RuntimeError(f"batched Example 1 runs did not all arrive: {sorted(statuses)}")
        return wall, int(result.steps.sum()), cpu

    c_once = (lambda: run_c(c_binary, 0.01, runs, 1)) if c_binary else None
    print(f"  (b) {runs} batched runs, {threads} threads", flush=True)
    ours, theirs = interleaved(repeats, lambda: once(threads), c_once)
    parallel = figure(
        f"(b) {threads} threads",
        f"(b) {runs:,} runs of Example 1 batched, {threads} threads, per trajectory-step",
        ours,
        theirs,
    )
    print(f"  (b) {runs} batched runs, 1 thread", flush=True)
    serial_repeats = max(1, (repeats + 1) // 2)
    ours1, _ = interleaved(serial_repeats, lambda: once(1), None)
    # The single-thread row is for the speed-up; its C figure is the same run's (b) C figure.
    serial = figure(
        "(b) 1 thread", "(b) same, 1 thread (for the speed-up; no goal)", ours1, theirs, goal=False
    )
    info = {
        "threads": threads,
        "layer": _threading_layer(),
        "speedup": median(serial.planner_wall_ns) / median(parallel.planner_wall_ns),
        "cpu_parallel": parallel.cpu_per_wall,
        "cpu_serial": serial.cpu_per_wall,
    }
    return parallel, serial, info


def _threading_layer() -> str:
    try:
        return numba.threading_layer()
    except ValueError:
        return "not initialised"


def bench_many_obstacles(c_binary: Path | None, repeats: int, obstacles: int = 1000) -> Figure:
    scene = example1_scene(obstacles)
    print(f"  (c) Example 1 + {obstacles - 1} far obstacles", flush=True)
    c_once = (lambda: run_c(c_binary, 0.01, 1, obstacles)) if c_binary else None
    ours, theirs = interleaved(repeats, lambda: simulate_once(scene, "paper", 0.01, False), c_once)
    return figure(
        f"(c) {obstacles:,} obstacles",
        f"(c) Example 1 + {obstacles - 1:,} far obstacles ({obstacles:,} in all), `paper`, dt = 0.01",
        ours,
        theirs,
    )


def bench_sampled_example1(c_binary: Path | None, repeats: int) -> Figure:
    scene = example1_scene(1)
    print("  sampled Example 1, dt=0.05", flush=True)
    c_once = (lambda: run_c(c_binary, 0.05, 1, 1)) if c_binary else None
    ours, theirs = interleaved(5 * repeats, lambda: simulate_once(scene, "sampled", 0.05, False), c_once)
    return figure(
        "sampled Example 1",
        "`sampled`, dt = 0.05, Example 1 (C: its RK4 step at dt = 0.05, context only)",
        ours,
        theirs,
        goal=False,
        unit="ns/tick",
    )


@dataclass
class CareHome:
    scene: Scene
    chair: ChairGeometry
    gains: Gains
    start: tuple[float, float, float]
    start_name: str
    trips: list[tuple[str, tuple[float, float]]]


def load_care_home(name: str = "care_home") -> tuple[CareHome | None, str]:
    try:
        from floorplans import load_plan

        plan = load_plan(name)
    except Exception as error:  # not shipped yet, or invalid: skip with a note
        return None, f"care home skipped: `load_plan('care_home')` failed ({type(error).__name__}: {error})"
    try:
        from floorplans.planning import plan_chair, plan_gains, plan_scene

        chair = plan_chair(plan) or CARE_HOME_CHAIR
        gains = plan_gains(plan)
        scene = plan_scene(plan, gains)  # disks and walls
        names = plan.destination_names
        start_name = next((n for n in names if "entrance" in n.lower()), names[0])
        start_point = plan.destination(start_name)
        start = (float(start_point.x), float(start_point.y), 0.0)
        trips = [
            (n, (float(plan.destination(n).x), float(plan.destination(n).y)))
            for n in names
            if n != start_name
        ]
    except Exception as error:
        return (
            None,
            f"care home skipped: could not turn the plan into a scene ({type(error).__name__}: {error})",
        )
    return CareHome(scene, chair, gains, start, start_name, trips), ""


def bench_care_home(home: CareHome, repeats: int) -> tuple[Figure, str]:
    print(f"  sampled care home: {len(home.trips)} trips from {home.start_name!r}", flush=True)
    statuses: dict[str, int] = {}

    def once() -> tuple[float, int, float]:
        wall = 0.0
        ticks = 0
        cpu_total = 0.0
        statuses.clear()
        for _, goal in home.trips:
            result, ns, cpu = timed(
                lambda g=goal: simulate(
                    home.scene, home.chair, home.gains, home.start, g, mode="sampled", dt=0.05, record=False
                )
            )
            wall += ns
            ticks += max(result.steps, 0)
            cpu_total += cpu * ns
            statuses[str(result.status)] = statuses.get(str(result.status), 0) + 1
        return wall, max(ticks, 1), cpu_total / wall if wall else float("nan")

    once()  # warm-up (types differ from Example 1's only if the plan's numbers do; cheap either way)
    ours, _ = interleaved(repeats, once, None)
    outcome = ", ".join(f"{count} {status}" for status, count in sorted(statuses.items()))
    label = (
        f"`sampled`, dt = 0.05, care home ({home.scene.count} obstacles; {len(home.trips)} trips from "
        f"{home.start_name!r}: {outcome})"
    )
    return figure("sampled care home", label, ours, [], goal=False, unit="ns/tick"), outcome


def bench_controller(
    scenes: list[tuple[str, Scene, ChairGeometry, Gains, tuple, tuple]], repeats: int
) -> list[tuple[str, float, float, int]]:
    """Per-call cost of Controller.command over the poses of a recorded sampled run.

    Returns rows (label, ns per call of the method, ns per call of its three kernel calls alone, poses).
    """
    rows = []
    for label, scene, chair, gains, start, goal in scenes:
        print(f"  Controller.command: {label}", flush=True)
        trace = simulate(scene, chair, gains, start, goal, mode="sampled", dt=0.05, record=True).trace
        poses = list(zip(trace.x.tolist(), trace.y.tolist(), trace.theta.tolist(), strict=True))[:5000]
        if len(poses) < 2:
            print(f"  Controller.command: {label}: no recorded poses, skipped", flush=True)
            continue
        per_call, per_kernel = _time_controller(
            Controller(scene, chair, gains, goal=goal, dt=0.05), poses, repeats
        )
        rows.append((label, per_call, per_kernel, len(poses)))
    return rows


def _time_controller(
    ctl: Controller, poses: list[tuple[float, float, float]], repeats: int
) -> tuple[float, float]:
    from planner import kernels

    ctl.command(*poses[0])

    def whole() -> None:
        for x, y, th in poses:
            ctl.command(x, y, th)

    per_call = median(timed(whole)[1] / len(poses) for _ in range(repeats))
    # The kernels' own arguments (private attributes): the split between numba work and Python wrapper.
    ob, params = getattr(ctl, "_inflated", None), getattr(ctl, "_params", None)
    if ob is None or params is None:
        return per_call, float("nan")
    a, b = ctl.goal
    args = ob.args()

    def kernels_only() -> None:
        for x, y, th in poses:
            kernels.clearance(x, y, ob.ox, ob.oy, ob.R)
            L, f, g, _, _ = kernels.evaluate(x, y, a, b, params[kernels.P_ALPHA], *args, 0.0)
            kernels.sampled_tick(x, y, th, a, b, L, f, g, 0.05, params, *args)

    try:
        kernels_only()
    except Exception:  # the planner's internals changed: report n/a rather than fail the benchmark
        return per_call, float("nan")
    return per_call, median(timed(kernels_only)[1] / len(poses) for _ in range(repeats))


# ----- child processes: compile time and memory -----------------------------------------------------


def child_compile(import_s: float) -> dict:
    """First calls in a fresh interpreter (the parent chooses NUMBA_CACHE_DIR); see in_child."""
    import planner as fresh

    t1 = time.perf_counter()
    scene = example1_scene(1)
    fresh.simulate(
        scene,
        CHAIR,
        GAINS,
        START,
        GOAL,
        mode="paper",
        dt=0.01,
        tolerance=TOLERANCE,
        max_time=0.05,
        record=False,
    )
    t2 = time.perf_counter()
    fresh.simulate_batch(
        scene,
        CHAIR,
        GAINS,
        batch_starts(2),
        np.array(GOAL),
        mode="paper",
        dt=0.01,
        tolerance=TOLERANCE,
        max_time=0.05,
    )
    t3 = time.perf_counter()
    fresh.Controller(scene, CHAIR, GAINS, GOAL).command(*START)
    t4 = time.perf_counter()
    return {"import": import_s, "simulate": t2 - t1, "batch": t3 - t2, "controller": t4 - t3}


def _maxrss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux reports KiB


def child_memory() -> dict:
    """Peak memory of recorded Example 1 runs: RSS high-water mark growth and tracemalloc's peak."""
    scene = example1_scene(1)

    def run(dt: float, max_time: float = MAX_TIME):
        return simulate(
            scene,
            CHAIR,
            GAINS,
            START,
            GOAL,
            mode="paper",
            dt=dt,
            tolerance=TOLERANCE,
            max_time=max_time,
            record=True,
        )

    run(0.01, max_time=1.0)  # warm-up: compile/cache load and numpy's first allocations
    out: dict[str, dict] = {}
    baseline = _maxrss_bytes()
    for dt in (0.01, 0.001):  # smaller first: the high-water mark only grows
        result = run(dt)
        high = _maxrss_bytes()
        out[f"{dt:g}"] = {
            "steps": result.steps,
            "rows": len(result.trace),
            "rss_growth": high - baseline,
            "rss_peak": high,
            "trace_bytes": result.trace.as_array().nbytes,
        }
        baseline = high
    for dt in (0.01, 0.001):
        tracemalloc.start()
        result = run(dt)
        out[f"{dt:g}"]["traced_peak"] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        del result
    return out


def in_child(kind: str, cache_dir: str | None = None) -> dict | None:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    # `import planner` is timed first thing in the child, before this module (and numba) is imported.
    code = (
        "import time, json, sys; t0 = time.perf_counter(); import planner; t1 = time.perf_counter(); "
        f"sys.path.insert(0, {str(Path(__file__).resolve().parent)!r}); import bench_planner as b; "
        f"print(json.dumps(b.child_compile(t1 - t0) if {kind!r} == 'compile' else b.child_memory()))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT)
    if done.returncode != 0:
        print(f"  child {kind} failed:\n{done.stderr[-2000:]}", file=sys.stderr)
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])


# ----- report ---------------------------------------------------------------------------------------


def _ratio(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}×"


def _met(fig: Figure) -> str:
    if not fig.goal:
        return "—"
    if fig.met is None:
        return "n/a (no C)"
    return "yes" if fig.met else "**no**"


def _mib(n: float) -> str:
    return f"{n / 2**20:.1f} MiB"


def render(
    *,
    quick: bool,
    repeats: int,
    c_note: str,
    c_ok: bool,
    goals: list[Figure],
    context: list[Figure],
    batch_info: dict,
    care_note: str,
    controller: list,
    compile_cold: dict | None,
    compile_warm: dict | None,
    first_call_s: float,
    memory: dict | None,
    load_note: str,
    started_load: str,
) -> str:
    mode = "quick run (`--quick`: fewer repeats, fewer batched runs)" if quick else "full run"
    out = [
        "## Planner (`benchmarks/bench_planner.py`)",
        "",
        machine_markdown(
            [
                f"- numba threads: {batch_info.get('threads')} (threading layer {batch_info.get('layer')})",
                f"- C yardstick: {c_note}",
                f"- Method: {mode}; medians over repeats (counts in the step table), planner and C "
                "interleaved; numba compile excluded (warmed up first); Example 1 = start (10, 10, θ0 = 0), "
                "target (100, 100), obstacle (50, 50) r 10 β 0.01, ς 5, r 2, η 3, vmax 1, χ 1, α 2, "
                "tolerance 0.1, time limit 1000.",
                f"- Load: load average {started_load} at the start; {load_note}.",
            ]
        ),
        "",
    ]
    if not c_ok:
        out += [f"**C yardstick {c_note}.** Planner figures only.", ""]
    rows = []
    for fig in goals + context:
        rows.append(
            [
                fig.label,
                f"{fig.planner:,.0f} {fig.unit}",
                "n/a" if fig.c is None else f"{fig.c:,.0f} ns/step",
                _ratio(fig.ratio),
                f"≤ {GOAL_RATIO:g}× C" if fig.goal else "—",
                _met(fig),
                _ratio(fig.ratio_best),
            ]
        )
    out += [
        table(["Benchmark", "planner", "C lbcs_ref", "ratio", "goal", "met?", "ratio of best repeats"], rows),
        "",
        "Figures are medians; ratio = planner median / C median. The last column divides the fastest "
        "planner repeat by the fastest C repeat, which is less sensitive to other load on a shared machine.",
        "",
    ]

    out += ["### Step counts and wall times (medians)", ""]
    step_rows = []
    for fig in goals + context:
        step_rows.append(
            [
                fig.key,
                f"{fig.planner_steps:,}",
                "n/a" if fig.c_steps is None else f"{fig.c_steps:,}",
                fmt_ns(median(fig.planner_wall_ns)),
                fmt_ns(median(fig.c_wall_ns)) if fig.c_wall_ns else "n/a",
                f"{fig.cpu_per_wall:.2f}" if fig.cpu_per_wall is not None else "n/a",
                f"{len(fig.planner_ns)} / {len(fig.c_ns) if fig.c_ns else '—'}",
            ]
        )
    out += [
        table(
            [
                "run",
                "planner steps",
                "C steps",
                "planner wall",
                "C wall",
                "planner CPU/wall",
                "repeats planner / C",
            ],
            step_rows,
        ),
        "",
        "Planner steps count every accepted RK4 step, including steps refined (halved) near the obstacle; "
        "C steps are lbcs_ref's fixed steps. CPU/wall is the benchmark process's CPU time over wall time "
        "(≈ 1 for one busy thread; below 1 means other work on the machine took the core).",
        "",
    ]

    out += [
        "### Batch parallelism (b)",
        "",
        f"- numba `prange` over {batch_info.get('threads')} threads vs 1 thread: speed-up "
        f"{batch_info.get('speedup', float('nan')):.2f}× in wall time "
        f"(CPU/wall {batch_info.get('cpu_parallel', float('nan')):.2f} with all threads, "
        f"{batch_info.get('cpu_serial', float('nan')):.2f} with one: the cores this process actually got).",
        "",
    ]

    out += [f"### `Controller.command` (one live tick; the service calls it {CONTROL_HZ}×/s per chair)", ""]
    ctl_rows = []
    for label, per_call, per_kernel, n in controller:
        share = per_call * 1e-9 * CONTROL_HZ
        ctl_rows.append(
            [
                label,
                fmt_ns(per_call),
                fmt_ns(per_kernel),
                f"{share * 100:.3f} %",
                f"{1 / share:,.0f}",
                f"{n:,}",
            ]
        )
    out += [
        table(
            [
                "scene",
                "per call",
                "its kernels alone",
                f"one core's share at {CONTROL_HZ} Hz",
                "chairs per core",
                "poses timed",
            ],
            ctl_rows,
        ),
        "",
        'Poses are those of a recorded `sampled` run (dt = 0.05) of the same scene; "its kernels alone" '
        "calls the three numba kernels `command` uses (clearance, evaluate, sampled_tick) directly, so the "
        "difference is the Python wrapper (argument handling, the Command dataclass).",
        "",
    ]

    out += ["### Compile and cache-load time (first calls in a fresh process)", ""]
    if compile_cold or compile_warm:
        names = [
            ("import", "`import planner`"),
            ("simulate", "first `simulate`"),
            ("batch", "first `simulate_batch` (parallel kernel)"),
            ("controller", "first `Controller.command`"),
        ]
        comp_rows = [
            [
                title,
                f"{compile_cold[key]:.2f} s" if compile_cold else "not measured (`--quick`)",
                f"{compile_warm[key]:.3f} s" if compile_warm else "n/a",
            ]
            for key, title in names
        ]
        out += [
            table(
                ["call", "cold: empty cache, numba compiles", "warm: loaded from numba's cache"], comp_rows
            ),
            "",
        ]
    out += [
        f"In this benchmark process the first `simulate` call took {first_call_s:.3f} s (the project's "
        "own numba cache in `planner/__pycache__`). These times are excluded from every figure above. "
        "Calls are made in the order listed, so a later call finds the kernels an earlier one compiled "
        "(`Controller.command` runs the same `evaluate`/`sampled_tick` kernels that `simulate` compiled).",
        "",
    ]

    out += ["### Peak memory of a recorded run (Example 1, `paper`, record=True)", ""]
    if memory:
        mem_rows = []
        for dt, m in memory.items():
            mem_rows.append(
                [
                    dt,
                    f"{m['steps']:,}",
                    _mib(m["trace_bytes"]),
                    _mib(m["traced_peak"]),
                    _mib(m["rss_growth"]),
                    _mib(m["rss_peak"]),
                    f"{m['traced_peak'] / max(m['rows'], 1):.0f} B",
                ]
            )
        out += [
            table(
                [
                    "dt",
                    "steps",
                    "Trace arrays",
                    "tracemalloc peak",
                    "RSS high-water growth",
                    "process max RSS",
                    "peak per step",
                ],
                mem_rows,
            ),
            "",
            "The trace is 8 float64 columns (64 B per step); the peak is about 2¼ times that because the "
            "kernel grows its buffer by doubling, copies the used rows out, and `Trace.from_array` copies "
            "them again into contiguous columns. RSS high-water growth is measured after a warm-up, smaller "
            "run first; it can be 0 when a run fits in memory the process had already touched.",
            "",
        ]
    else:
        out += ["Not measured (child process failed).", ""]

    notes = _notes(goals, context, batch_info, care_note, c_ok)
    out += ["### Notes", "", *notes]
    return "\n".join(out)


def _notes(
    goals: list[Figure], context: list[Figure], batch_info: dict, care_note: str, c_ok: bool
) -> list[str]:
    notes = []
    missed = [fig for fig in goals if fig.met is False]
    for fig in missed:
        notes.append(
            f"- **Goal missed**: {fig.label} — planner {fig.planner:,.0f} ns/step vs C {fig.c:,.0f} "
            f"({fig.ratio:.2f}×, goal ≤ {GOAL_RATIO:g}×)."
        )
    if c_ok and not missed:
        notes.append(f"- Every goal (≤ {GOAL_RATIO:g}× C) is met in this run.")
    spread = [
        fig
        for fig in goals
        if len(fig.planner_ns) > 1 and (max(fig.planner_ns) - min(fig.planner_ns)) > 0.25 * fig.planner
    ]
    if spread:
        notes.append(
            "- Noisy repeats (range > 25 % of the median) for: "
            + "; ".join(f"{fig.key} {min(fig.planner_ns):,.0f}–{max(fig.planner_ns):,.0f}" for fig in spread)
            + " ns/step — the machine is shared."
        )
    speedup = batch_info.get("speedup", float("nan"))
    threads = batch_info.get("threads", 1)
    if threads > 1 and speedup < 0.8 * threads:
        notes.append(
            f"- The parallel batch reached only {speedup:.2f}× on {threads} threads: the process got "
            f"{batch_info.get('cpu_parallel', float('nan')):.2f} cores' worth of CPU on average, so "
            "other load on this shared machine, not the kernel, limits the speed-up."
        )
    notes.append(
        "- (b) compares the batch's wall time per trajectory-step, on all numba threads, with the C "
        "program's single-threaded time per step; the 1-thread row is the like-for-like comparison."
    )
    for fig in context:
        if fig.key == "sampled Example 1" and fig.c_steps:
            notes.append(
                f"- `sampled` Example 1 took {fig.planner_steps:,} ticks at dt = 0.05 (lbcs_ref's RK4 "
                f"takes {fig.c_steps:,} steps at that dt); a tick evaluates the controller once (plus "
                "any safety re-checks), an RK4 step four times, so the C ratio is context only."
            )
    if care_note:
        notes.append(f"- {care_note}.")
    return notes


# ----- main -----------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--quick", action="store_true", help="fewer repeats, 100 batched runs, no cold compile"
    )
    parser.add_argument("--repeats", type=int, default=None, help="repeats per figure (default 7, quick 3)")
    parser.add_argument("--no-write", action="store_true", help="print the section instead of writing it")
    args = parser.parse_args(argv)

    started_load = load_average()
    watch = CpuWatch()
    repeats = args.repeats or (3 if args.quick else 7)
    runs = 100 if args.quick else 1000
    print(
        f"bench_planner: {'quick' if args.quick else 'full'} run, {repeats} repeats, planner from "
        f"{Path(planner.__file__).parent}",
        flush=True,
    )

    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    c_binary, c_note = build_c()
    print(f"  C yardstick: {c_note}", flush=True)

    # Compile/cache-load times in fresh processes with a scratch cache (cold, then warm).
    compile_cold = compile_warm = None
    with tempfile.TemporaryDirectory(prefix="numba-cache-", dir=BUILD_DIR) as tmp:
        if not args.quick:
            print("  numba cold compile (fresh cache) ...", flush=True)
            compile_cold = in_child("compile", tmp)
        else:
            in_child("compile", tmp)  # fill the scratch cache so the warm figure is a cache load
        print("  numba cache load ...", flush=True)
        compile_warm = in_child("compile", tmp)

    # Warm up in this process; the first call's time is reported, not counted.
    t0 = time.perf_counter()
    simulate(
        example1_scene(1),
        CHAIR,
        GAINS,
        START,
        GOAL,
        mode="paper",
        dt=0.01,
        tolerance=TOLERANCE,
        max_time=0.05,
        record=False,
    )
    first_call_s = time.perf_counter() - t0
    simulate_batch(
        example1_scene(1),
        CHAIR,
        GAINS,
        batch_starts(4),
        np.array(GOAL),
        mode="paper",
        dt=0.01,
        tolerance=TOLERANCE,
        max_time=0.05,
    )
    for record in (False, True):
        simulate(
            example1_scene(1),
            CHAIR,
            GAINS,
            START,
            GOAL,
            mode="paper",
            dt=0.01,
            tolerance=TOLERANCE,
            max_time=MAX_TIME,
            record=record,
        )
    if c_binary:
        run_c(c_binary, 0.01, 1, 1)

    goals = bench_single(c_binary, repeats)
    parallel, serial, batch_info = bench_batch(c_binary, runs, repeats if args.quick else 5)
    goals.append(parallel)
    goals.append(bench_many_obstacles(c_binary, repeats))
    context = [serial, bench_sampled_example1(c_binary, repeats)]

    home, care_note = load_care_home()
    controller_scenes = [
        ("Example 1 (1 obstacle)", example1_scene(1), CHAIR, GAINS, START, GOAL),
        ("Example 1 + 999 far obstacles", example1_scene(1000), CHAIR, GAINS, START, GOAL),
    ]
    if home is not None:
        care_fig, _ = bench_care_home(home, repeats)
        context.append(care_fig)
        controller_scenes.append(
            (
                f"care home ({home.scene.count} obstacles)",
                home.scene,
                home.chair,
                home.gains,
                home.start,
                home.trips[0][1],
            )
        )
    else:
        print(f"  {care_note}", flush=True)
    controller = bench_controller(controller_scenes, repeats)

    print("  memory (child process) ...", flush=True)
    memory = in_child("memory")

    section = render(
        quick=args.quick,
        repeats=repeats,
        c_note=c_note,
        c_ok=c_binary is not None,
        goals=goals,
        context=context,
        batch_info=batch_info,
        care_note=care_note,
        controller=controller,
        compile_cold=compile_cold,
        compile_warm=compile_warm,
        first_call_s=first_call_s,
        memory=memory,
        load_note=watch.summary(),
        started_load=started_load,
    )
    if args.no_write:
        print(section)
    else:
        path = write_section(SECTION, section)
        print(section)
        print(f"\nbench_planner: wrote section '{SECTION}' of {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
