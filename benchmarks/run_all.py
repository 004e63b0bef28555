"""Run every benchmark script (`benchmarks/bench_*.py`, then `benchmarks/load_*.py`), one after another.

    .venv/bin/python benchmarks/run_all.py            # what `make bench` does
    .venv/bin/python benchmarks/run_all.py --quick    # fewer repeats / smaller sizes, passed to each script
                                                      # that has a --quick option
    .venv/bin/python benchmarks/run_all.py planner    # only scripts whose name contains "planner"

Each script writes its own section of BENCHMARKS.md (see benchmarks/_report.py). Scripts run in
separate processes, sequentially, so they do not compete for the CPU with each other. The exit code is
non-zero if any script failed; the others still run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
ROOT = BENCH_DIR.parent


def discover(patterns: list[str]) -> list[Path]:
    scripts = sorted(BENCH_DIR.glob("bench_*.py")) + sorted(BENCH_DIR.glob("load_*.py"))
    if patterns:
        scripts = [s for s in scripts if any(p in s.stem for p in patterns)]
    return scripts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="pass --quick to every script")
    parser.add_argument("--list", action="store_true", help="list the scripts and exit")
    parser.add_argument("--timeout", type=float, default=None, help="seconds allowed per script")
    parser.add_argument("only", nargs="*", help="run only scripts whose name contains one of these")
    args = parser.parse_args(argv)

    scripts = discover(args.only)
    if args.list:
        print("\n".join(str(s.relative_to(ROOT)) for s in scripts))
        return 0
    if not scripts:
        print("run_all: no benchmark scripts found", file=sys.stderr)
        return 1

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    results: list[tuple[str, str, float]] = []
    for script in scripts:
        quick = args.quick and "--quick" in script.read_text(encoding="utf-8")
        if args.quick and not quick:
            print(f"run_all: {script.name} has no --quick option; running it in full", flush=True)
        command = [sys.executable, str(script)] + (["--quick"] if quick else [])
        print(f"==> {' '.join([Path(command[0]).name, *command[1:]])}", flush=True)
        began = time.perf_counter()
        try:
            code = subprocess.run(command, cwd=ROOT, env=env, timeout=args.timeout).returncode
            outcome = "ok" if code == 0 else f"failed (exit {code})"
        except subprocess.TimeoutExpired:
            outcome = f"timed out after {args.timeout:g} s"
        results.append((script.name, outcome, time.perf_counter() - began))

    print("\nrun_all summary:")
    for name, outcome, seconds in results:
        print(f"  {name:<28} {outcome:<24} {seconds:7.1f} s")
    print(f"BENCHMARKS.md: {ROOT / 'BENCHMARKS.md'}")
    return 0 if all(outcome == "ok" for _, outcome, _ in results) else 1


if __name__ == "__main__":
    sys.exit(main())
