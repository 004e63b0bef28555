"""Shared helpers for the benchmark scripts: BENCHMARKS.md sections, machine description, statistics.

Each script owns one section of BENCHMARKS.md, delimited by HTML comments::

    <!-- begin: planner -->
    ...markdown written by bench_planner.py...
    <!-- end: planner -->

`write_section(name, markdown)` replaces only the text between its own markers (appending the section
if it is new) and keeps everything else in the file byte for byte, so scripts can run in any order,
alone or from run_all.py.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
ROOT = BENCH_DIR.parent
REPORT = ROOT / "BENCHMARKS.md"
BUILD_DIR = BENCH_DIR / ".build"  # gitignored: compiled yardsticks, lock file, scratch

_NAME = re.compile(r"^[a-z0-9][a-z0-9_.-]*$")

_HEADER = """# Benchmarks

Written by `make bench` (`.venv/bin/python benchmarks/run_all.py`, add `--quick` for a fast pass).
Each section below is rewritten only by the script that owns it, between its `<!-- begin: NAME -->` and
`<!-- end: NAME -->` markers; text outside the markers is kept. These machines are shared, so compare
ratios measured in the same run rather than absolute times across runs.
"""


def ensure_repo_on_path() -> None:
    """Make `import planner` (and the other top-level packages) resolve to this checkout.

    Scripts run as `python benchmarks/x.py`, so sys.path[0] is benchmarks/, not the repository root.
    """
    root = str(ROOT)
    if root not in sys.path:
        sys.path.insert(0, root)


def markers(name: str) -> tuple[str, str]:
    return f"<!-- begin: {name} -->", f"<!-- end: {name} -->"


@contextmanager
def _locked() -> Iterator[None]:
    """Serialise writers (a benchmark run alone while run_all.py runs another one)."""
    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    with open(BUILD_DIR / "report.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def replace_section(document: str, name: str, markdown: str) -> str:
    """`document` with section `name` set to `markdown` (appended at the end if absent)."""
    if not _NAME.match(name):
        raise ValueError(f"section name must match {_NAME.pattern}, got {name!r}")
    begin, end = markers(name)
    block = f"{begin}\n{markdown.strip()}\n{end}"
    starts, ends = document.count(begin), document.count(end)
    if starts == ends == 0:
        body = document.rstrip("\n")
        return f"{body}\n\n{block}\n" if body else f"{block}\n"
    if starts != 1 or ends != 1 or document.index(begin) > document.index(end):
        raise ValueError(
            f"BENCHMARKS.md: markers of section {name!r} are damaged "
            f"({starts} begin, {ends} end); fix the file by hand"
        )
    head, rest = document.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{block}{tail}"


def write_section(name: str, markdown: str, path: Path | str = REPORT) -> Path:
    """Rewrite section `name` of BENCHMARKS.md with `markdown`, preserving every other section."""
    path = Path(path)
    with _locked():
        document = path.read_text(encoding="utf-8") if path.exists() else _HEADER
        updated = replace_section(document, name, markdown)
        scratch = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        scratch.write_text(updated, encoding="utf-8")
        os.replace(scratch, path)
    return path


# ----- machine description --------------------------------------------------------------------------


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load_average() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def _version(module: str) -> str:
    try:
        return __import__(module).__version__
    except Exception:  # missing or broken: say so in the report rather than fail
        return "not installed"


def utc_now() -> str:
    try:
        return subprocess.run(["date", "-u"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return _dt.datetime.now(_dt.UTC).strftime("%a %b %d %H:%M:%S UTC %Y")


def machine_markdown(extra: Iterable[str] = ()) -> str:
    """A bullet list: date, machine, CPU, cores, Python/numpy/numba versions, load average, `extra`."""
    lines = [
        f"- Date: {utc_now()}",
        f"- Machine: {platform.machine()}, {cpu_model()}, {os.cpu_count()} cores "
        f"(load average {load_average()} when written)",
        f"- Python {platform.python_version()}, numpy {_version('numpy')}, numba {_version('numba')}",
        *extra,
    ]
    return "\n".join(lines)


class CpuWatch:
    """How busy the rest of the machine was while a benchmark ran (from /proc/stat and os.times).

    `summary()` says how many cores' worth of CPU other processes used on average, and the hypervisor's
    steal time, so a reader can tell a slow figure from a busy machine.
    """

    def __init__(self) -> None:
        self._start = self._sample()

    @staticmethod
    def _sample() -> tuple[float, float, float, float] | None:
        try:
            fields = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
        except (OSError, ValueError, IndexError):
            return None
        hz = os.sysconf("SC_CLK_TCK")
        user, nice, system, _idle, _iowait, irq, softirq, steal = (fields + [0] * 8)[:8]
        own = os.times()
        mine = own.user + own.system + own.children_user + own.children_system
        return (user + nice + system + irq + softirq) / hz, steal / hz, mine, time.monotonic()

    def others_cores(self) -> tuple[float, float] | None:
        """(cores used by other processes, cores stolen by the hypervisor), averaged since construction."""
        end = self._sample()
        if self._start is None or end is None:
            return None
        busy, steal, mine, now = (e - s for e, s in zip(end, self._start, strict=True))
        if now <= 0:
            return None
        return max(0.0, (busy - mine) / now), max(0.0, steal / now)

    def summary(self) -> str:
        usage = self.others_cores()
        if usage is None:
            return "other load: n/a"
        others, steal = usage
        return (
            f"other processes used {others:.2f} of the {os.cpu_count()} cores on average while this ran "
            f"(hypervisor steal {steal:.2f} cores)"
        )


# ----- statistics and formatting --------------------------------------------------------------------


def median(values: Iterable[float]) -> float:
    return float(statistics.median(list(values)))


def fmt_ns(ns: float) -> str:
    """A duration given in ns, in a readable unit."""
    if ns != ns:  # NaN
        return "n/a"
    if ns < 1e3:
        return f"{ns:.0f} ns"
    if ns < 1e6:
        return f"{ns / 1e3:.3g} µs"
    if ns < 1e9:
        return f"{ns / 1e6:.3g} ms"
    return f"{ns / 1e9:.3g} s"


def table(header: list[str], rows: Iterable[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines)
