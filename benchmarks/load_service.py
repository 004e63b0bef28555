"""Load benchmark of the service (not a test): N simulated chairs on trips at 20 Hz while trips are polled.

For each N (default 10, 50, 100) this starts the real server (``wheelchair-nav serve``) on a fresh SQLite
file under a temporary directory, at TIME_SCALE 1 and CONTROL_HZ 20, registers N chairs on a floor of N
parallel lanes (two obstacles each), sends every chair down its lane (trips of ~75 s, longer than the
measurement), and once all are running measures for ``--duration`` seconds while one client thread reads
``GET /trips/{id}`` at ``--rate`` requests/s (round-robin over the trips, open loop on a fixed schedule).

Reported per N:
  * share of control ticks later than one period (50 ms) and the tick-lateness p99 — from the server's
    ``GET /metrics`` histogram, differenced over the window (p99 is the histogram bucket's upper bound);
  * API latency p50/p99/max of the poller's requests (client side, keep-alive connection);
  * server CPU: user + system time of the server process over the window, in % of one core.

Goal (issue 3): at N = 100, ≥ 99 % of ticks on time and API p99 ≤ 50 ms on this 2-core machine.

    .venv/bin/python benchmarks/load_service.py                  # N = 10, 50, 100; 30 s each
    .venv/bin/python benchmarks/load_service.py --chairs 100 --duration 60 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import _report
import httpx

LANE_SPACING_M = 3.0
LANE_LENGTH_M = 20.0
CHAIR = {"wheelbase": 0.56, "wheel_radius": 0.17, "eta": 0.30, "max_wheel_speed": 5.0}


@dataclass
class Result:
    chairs: int
    duration_s: float
    ticks: int
    ticks_expected: int
    late_share_pct: float
    tick_lateness_p50_ms: float
    tick_lateness_p99_ms: float
    tick_lateness_max_ms: float
    requests: int
    request_errors: int
    api_p50_ms: float
    api_p99_ms: float
    api_max_ms: float
    server_cpu_pct: float
    trips_running_at_end: int
    telemetry_batches: int
    telemetry_batch_p99_ms: float
    floor_late_share_pct: float
    floor_lateness_max_ms: float
    load_average_1m: float


def lanes_plan(count: int) -> dict[str, Any]:
    obstacles: list[dict[str, Any]] = []
    destinations: list[dict[str, Any]] = []
    for lane in range(count):
        y = lane * LANE_SPACING_M
        destinations.append({"name": f"start-{lane}", "x": 0.0, "y": y})
        destinations.append({"name": f"end-{lane}", "x": LANE_LENGTH_M, "y": y})
        # Two small obstacles slightly off the lane's centre line make the controller steer.
        obstacles.append({"x": 4.0, "y": y + 0.25, "radius": 0.3, "label": f"lane {lane} chair"})
        obstacles.append({"x": 9.0, "y": y - 0.25, "radius": 0.3, "label": f"lane {lane} table"})
    return {
        "name": f"load test, {count} lanes",
        "units": "m",
        "obstacles": obstacles,
        "destinations": destinations,
        "chair": CHAIR,
        "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0},
    }


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def cpu_seconds(pid: int) -> float:
    """user + system CPU seconds of a process and every live process under it (the control plane process,
    the pre-flight workers), from /proc."""
    parents: dict[int, int] = {}
    times: dict[int, float] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # it ended meanwhile
        child = int(stat.parent.name)
        parents[child] = int(fields[1])
        times[child] = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    tree, grew = {pid}, True
    while grew:
        found = {child for child, parent in parents.items() if parent in tree} - tree
        tree |= found
        grew = bool(found)
    return sum(times.get(member, 0.0) for member in tree)


def parse_metrics(text: str) -> dict[str, float]:
    values: dict[str, float] = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            name, value = line.rsplit(" ", 1)
            values[name] = float(value)
    return values


def histogram_delta(before: dict[str, float], after: dict[str, float], name: str) -> list[tuple[float, float]]:
    """(upper bound s, count in the window) per bucket, non-cumulative."""
    prefix = f'{name}_bucket{{le="'
    bounds = []
    for key in after:
        if key.startswith(prefix):
            le = key[len(prefix) : -2]
            bounds.append((float("inf") if le == "+Inf" else float(le), key))
    bounds.sort()
    result, previous = [], 0.0
    for bound, key in bounds:
        cumulative = after[key] - before.get(key, 0.0)
        result.append((bound, cumulative - previous))
        previous = cumulative
    return result


def histogram_quantile(buckets: list[tuple[float, float]], q: float) -> float:
    total = sum(count for _, count in buckets)
    if total == 0:
        return float("nan")
    running = 0.0
    for bound, count in buckets:
        running += count
        if running >= q * total:
            return bound
    return float("inf")


def percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


# The machine's own timer jitter, measured at the same time as the server: one bare asyncio task
# ticking at 20 Hz and doing nothing else. This VM stalls whole processes for 50-200 ms now and then
# (hypervisor scheduling; even SCHED_FIFO sees it), which makes every trip's tick late at once; the
# probe's late share is the floor no service on this machine can get under at that moment.
_JITTER_PROBE = """
import asyncio, json, sys
seconds, period = float(sys.argv[1]), 0.05
late = total = 0
worst = 0.0
async def tick():
    global late, total, worst
    loop = asyncio.get_running_loop()
    due = loop.time()
    end = due + seconds
    while loop.time() < end:
        now = loop.time()
        lateness = max(0.0, now - due)
        total += 1
        worst = max(worst, lateness)
        if lateness > period:
            late += 1
            due = now
        due += period
        await asyncio.sleep(max(0.0, due - loop.time()))
asyncio.run(tick())
print(json.dumps({"late_share_pct": 100.0 * late / total, "max_ms": worst * 1000.0}))
"""


def start_jitter_probe(seconds: float, nice: int) -> subprocess.Popen[str]:
    command = [*_nice_prefix(nice), sys.executable, "-c", _JITTER_PROBE, str(seconds)]
    return subprocess.Popen(command, stdout=subprocess.PIPE, text=True)


def _nice_prefix(nice: int) -> list[str]:
    return ["nice", "-n", str(nice)] if nice else []


#: A PostgreSQL database for the load scripts instead of a fresh SQLite file (``--database-url``); it is
#: emptied (dropped and created again) before each server start.
DATABASE_URL_ENV = "LOAD_DATABASE_URL"


def fresh_database(workdir: Path) -> str:
    """The URL the next server uses: a new SQLite file in ``workdir``, or the PostgreSQL database named by
    LOAD_DATABASE_URL, dropped and created again."""
    url = os.environ.get(DATABASE_URL_ENV)
    if not url:
        return f"sqlite:///{workdir / 'load.db'}"
    import psycopg
    from sqlalchemy.engine import make_url

    target = make_url(url)
    maintenance = target.set(drivername="postgresql", database="postgres").render_as_string(hide_password=False)
    with psycopg.connect(maintenance, autocommit=True) as connection:
        name = psycopg.sql.Identifier(target.database)
        connection.execute(psycopg.sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(name))
        connection.execute(psycopg.sql.SQL("CREATE DATABASE {}").format(name))
    return url


class Server:
    """``wheelchair-nav serve`` in a subprocess on a free loopback port, ready (``/healthz`` 200) when made.

    ``database_url``: the database (default: a fresh one of ``workdir``); ``extra_env``: more settings; ``name``:
    its log's name in ``workdir`` (appended to: a server started again there keeps the first one's log)."""

    def __init__(self, workdir: Path, keys: str, log_level: str, nice: int = 0, *,
                 database_url: str | None = None, extra_env: dict[str, str] | None = None, name: str = "server",
                 start_timeout_s: float = 60.0) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {
            **os.environ,
            "WHEELCHAIR_NAV_DATABASE_URL": database_url or fresh_database(workdir),
            "WHEELCHAIR_NAV_API_KEYS": keys,
            "WHEELCHAIR_NAV_TIME_SCALE": "1",
            "WHEELCHAIR_NAV_CONTROL_HZ": "20",
            "WHEELCHAIR_NAV_ACCESS_LOG": "false",
            "WHEELCHAIR_NAV_LOG_LEVEL": log_level,
            **(extra_env or {}),
        }
        self.log = (workdir / f"{name}.log").open("ab")
        self.process = subprocess.Popen(
            [
                *_nice_prefix(nice),
                sys.executable,
                "-m",
                "service.cli",
                "serve",
                "--host",
                "127.0.0.1",
                "--port",
                str(self.port),
            ],
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + start_timeout_s
        while True:
            if self.process.poll() is not None:
                raise RuntimeError(f"server exited with {self.process.returncode}; see {self.log.name}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"server did not start within {start_timeout_s:g} s")
            time.sleep(0.1)

    def kill(self) -> None:
        """SIGKILL: nothing of a shutdown runs."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait()
        self.log.close()

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.log.close()


def poll_trips(
    url: str, headers: dict[str, str], trip_ids: list[int], rate: float, stop_at: float
) -> tuple[list[float], int]:
    """GET /trips/{id} at ``rate``/s on a fixed schedule until ``stop_at``; latencies (s) and error count."""
    latencies: list[float] = []
    errors = 0
    interval = 1.0 / rate
    next_send = time.perf_counter()
    index = 0
    with httpx.Client(base_url=url, headers=headers, timeout=10.0) as http:
        while next_send < stop_at:
            delay = next_send - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            started = time.perf_counter()
            try:
                response = http.get(f"/trips/{trip_ids[index % len(trip_ids)]}")
                if response.status_code != 200:
                    errors += 1
            except httpx.HTTPError:
                errors += 1
            latencies.append(time.perf_counter() - started)
            index += 1
            next_send += interval
    return latencies, errors


def run_one(chairs: int, duration_s: float, rate: float, log_level: str, nice: int) -> Result:
    caregiver = secrets.token_urlsafe(16)
    headers = {"Authorization": f"Bearer {caregiver}"}
    with tempfile.TemporaryDirectory(prefix="wcn-load-") as tmp:
        server = Server(Path(tmp), f"caregiver:{caregiver}", log_level, nice)
        try:
            with httpx.Client(base_url=server.url, headers=headers, timeout=30.0) as http:
                plan = http.post("/floorplans", json=lanes_plan(chairs))
                plan.raise_for_status()
                plan_id = plan.json()["id"]
                trip_ids = []
                for lane in range(chairs):
                    chair = http.post(
                        "/chairs",
                        json={
                            "name": f"chair-{lane}",
                            "floorplan_id": plan_id,
                            "pose": {"x": 0.0, "y": lane * LANE_SPACING_M, "theta": 0.0},
                        },
                    )
                    chair.raise_for_status()
                    accepted = http.post(
                        "/navigate", json={"chair_id": chair.json()["id"], "destination": f"end-{lane}"}
                    )
                    accepted.raise_for_status()
                    trip_ids.append(accepted.json()["trip_id"])
                deadline = time.monotonic() + 60
                while True:
                    statuses = [http.get(f"/trips/{trip_id}").json()["status"] for trip_id in trip_ids]
                    if all(status == "running" for status in statuses):
                        break
                    if any(status not in ("queued", "running") for status in statuses) or time.monotonic() > deadline:
                        raise RuntimeError(f"trips did not all start: {statuses}")
                    time.sleep(0.2)
                time.sleep(1.0)  # let the first batches settle

                before = parse_metrics(http.get("/metrics").text)
                cpu_before, wall_before = cpu_seconds(server.process.pid), time.perf_counter()
                stop_at = wall_before + duration_s
                outcome: dict[str, Any] = {}

                def poller() -> None:
                    outcome["latencies"], outcome["errors"] = poll_trips(server.url, headers, trip_ids, rate, stop_at)

                probe = start_jitter_probe(duration_s, nice)
                thread = threading.Thread(target=poller, name="poller")
                thread.start()
                thread.join(duration_s + 30)
                jitter = json.loads(probe.communicate(timeout=30)[0])
                load_average = os.getloadavg()[0]
                cpu_after, wall_after = cpu_seconds(server.process.pid), time.perf_counter()
                after = parse_metrics(http.get("/metrics").text)
                trips = [http.get(f"/trips/{trip_id}").json() for trip_id in trip_ids]
        finally:
            server.stop()

    window = wall_after - wall_before
    ticks = int(after["wheelchair_nav_ticks_total"] - before["wheelchair_nav_ticks_total"])
    late = after["wheelchair_nav_ticks_late_total"] - before["wheelchair_nav_ticks_late_total"]
    lateness = histogram_delta(before, after, "wheelchair_nav_tick_lateness_seconds")
    batches = histogram_delta(before, after, "wheelchair_nav_telemetry_batch_seconds")
    latencies = outcome.get("latencies", [])
    return Result(
        chairs=chairs,
        duration_s=round(window, 1),
        ticks=ticks,
        ticks_expected=int(chairs * 20 * window),
        late_share_pct=round(100.0 * late / ticks, 3) if ticks else float("nan"),
        tick_lateness_p50_ms=histogram_quantile(lateness, 0.50) * 1000,
        tick_lateness_p99_ms=histogram_quantile(lateness, 0.99) * 1000,
        tick_lateness_max_ms=round(max((t["tick_stats"]["max_lateness_ms"] or 0.0) for t in trips), 1),
        requests=len(latencies),
        request_errors=int(outcome.get("errors", 0)),
        api_p50_ms=round(statistics.median(latencies) * 1000, 2) if latencies else float("nan"),
        api_p99_ms=round(percentile(latencies, 0.99) * 1000, 2),
        api_max_ms=round(max(latencies) * 1000, 2) if latencies else float("nan"),
        server_cpu_pct=round(100.0 * (cpu_after - cpu_before) / window, 1),
        trips_running_at_end=sum(t["status"] == "running" for t in trips),
        telemetry_batches=int(sum(count for _, count in batches)),
        telemetry_batch_p99_ms=histogram_quantile(batches, 0.99) * 1000,
        floor_late_share_pct=round(jitter["late_share_pct"], 3),
        floor_lateness_max_ms=round(jitter["max_ms"], 1),
        load_average_1m=round(load_average, 2),
    )


def markdown(results: list[Result]) -> str:
    lines = [
        "| chairs | ticks (expected) | late ticks | tick lateness p50 / p99 / max | API p50 / p99 / max "
        "| requests (errors) | server CPU | batches (p99 write) | machine floor: probe late / max | load avg |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        lines.append(
            f"| {r.chairs} | {r.ticks} ({r.ticks_expected}) | {r.late_share_pct:.3f} % "
            f"| ≤{r.tick_lateness_p50_ms:g} / ≤{r.tick_lateness_p99_ms:g} / {r.tick_lateness_max_ms:g} ms "
            f"| {r.api_p50_ms:.1f} / {r.api_p99_ms:.1f} / {r.api_max_ms:.1f} ms "
            f"| {r.requests} ({r.request_errors}) | {r.server_cpu_pct:.0f} % of a core "
            f"| {r.telemetry_batches} (≤{r.telemetry_batch_p99_ms:g} ms) "
            f"| {r.floor_late_share_pct:.3f} % / {r.floor_lateness_max_ms:.0f} ms "
            f"| {r.load_average_1m:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--chairs", type=int, nargs="+", default=[10, 50, 100], help="numbers of chairs to run")
    parser.add_argument("--duration", type=float, default=30.0, help="measurement window per run, seconds")
    parser.add_argument("--rate", type=float, default=100.0, help="GET /trips/{id} requests per second")
    parser.add_argument("--json", type=Path, help="also write the results as JSON here")
    parser.add_argument("--log-level", default="warning", help="server log level")
    parser.add_argument("--repeat", type=int, default=1, help="runs per number of chairs (this VM is noisy)")
    parser.add_argument("--nice", type=int, default=0, help="run the server (and the jitter probe) at this niceness")
    parser.add_argument("--quick", action="store_true", help="10 and 50 chairs for 10 s each: a smoke run")
    parser.add_argument("--no-write", action="store_true", help="print the section instead of writing BENCHMARKS.md")
    arguments = parser.parse_args(argv)
    if arguments.quick:
        arguments.chairs, arguments.duration = [10, 50], 10.0
    results = []
    for chairs in arguments.chairs:
        for _ in range(arguments.repeat):
            print(f"running {chairs} chairs for {arguments.duration:g} s ...", file=sys.stderr, flush=True)
            result = run_one(chairs, arguments.duration, arguments.rate, arguments.log_level, arguments.nice)
            print(json.dumps(asdict(result)), file=sys.stderr, flush=True)
            results.append(result)
    settings_line = (f"- Settings: TIME_SCALE 1, CONTROL_HZ 20, poller {arguments.rate:g} req/s on "
                     f"`GET /trips/{{id}}`, {arguments.duration:g} s window per run, server niceness {arguments.nice}")
    verdicts = []
    for goal in (r for r in results if r.chairs >= 100):
        met = goal.late_share_pct <= 1.0 and goal.api_p99_ms <= 50.0 and goal.trips_running_at_end == goal.chairs
        verdicts.append(
            f"- Goal at {goal.chairs} chairs (≥ 99 % ticks on time, API p99 ≤ 50 ms): **{'met' if met else 'not met'}**"
            f" — late {goal.late_share_pct:.2f} % against a machine floor of {goal.floor_late_share_pct:.2f} %"
            f" (a bare 20 Hz asyncio loop run alongside), API p99 {goal.api_p99_ms:.1f} ms"
        )
    section = "\n".join([
        "## Service under load (`benchmarks/load_service.py`)",
        "",
        _report.machine_markdown([settings_line]),
        "",
        markdown(results),
        "",
        "A tick is late when it starts more than one control period (50 ms) after its due time; lateness comes",
        "from the server's `/metrics` histogram (p50/p99 are bucket bounds), API latency is measured by the",
        "client. The machine floor is what a process doing nothing but tick sees on this VM at the same time.",
        "",
        *verdicts,
    ])
    print(section)
    if not arguments.no_write:
        _report.write_section("load", section)
    if arguments.json:
        arguments.json.write_text(json.dumps([asdict(r) for r in results], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
