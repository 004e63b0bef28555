"""Several service processes on one PostgreSQL database, against one process on SQLite (issue 14). A benchmark,
not a test.

    .venv/bin/python benchmarks/load_cluster.py            # 10 floors × 10 chairs, 60 s of load, 20 fail-overs
    .venv/bin/python benchmarks/load_cluster.py --quick    # 20 s of load, 6 fail-overs, 40 routines

Two processes (``wheelchair-nav serve``, TIME_SCALE 1, CONTROL_HZ 20, default leases) on a PostgreSQL database of
their own (created on 127.0.0.1:5432 and dropped afterwards), ten lanes floors of ten chairs each; a keeper sends
every idle chair down its lane again (so all 100 keep driving), alternating the process it asks. For the
measurement window a client process sends 100 requests/s spread evenly over both processes, what dashboards do:
a floor's live view, a trip, a chair, a trip's telemetry one request in ten. Reported:

- API latency (p50 / p99) over every request of the window, and errors (5xx but a 503 with Retry-After);
- late ticks (both processes' ``/metrics``) against the machine floor (a bare 20 Hz asyncio loop meanwhile);
- pick-up: a trip asked of the process that does not drive its floor, from the request to its floor's owner
  taking it (the trip row's ``owner`` set; read off the database every 5 ms), and the same asked of the owner;
- fail-over, repeated: kill -9 of a floor's owner, at once a new trip on that floor asked of the survivor, and
  the time from the kill to that trip running (its chair's first tick); the killed process is started again
  (as a standby) before the next round;
- routines: one-shot routines due while the fail-overs happen; each must have exactly one occurrence,
  started or missed with a reason (none doubled, none lost), and at most one trip.

The same load then runs on one process with SQLite; its "fail-over" is a restart after kill -9 (what systemd does),
with the restart's own time counted.

    .venv/bin/python benchmarks/load_cluster.py --only outage   # the database outages alone

Database outages (``--only outage``, and after the others in a full run): two processes on PostgreSQL reach it
through a TCP proxy (``tests/service/db_proxy.py``) that, for ``--outage-s`` each, refuses connections, then
accepts them and forwards nothing (a silent database), with recovery between; chairs keep driving their lanes
meanwhile and the clients keep asking 100 requests/s. Counted over each outage and the 5 s after it: answers by
kind, 5xx other than 503 with Retry-After, requests unanswered after 5 s, the latency of those answered; emergency
stops sent during the outage (answer time and code); and over the whole run, pose jumps (a trip that started
more than 5 cm from where its chair's previous trip left it) and queued trips failed "stranded".
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime as dt
import json
import math
import os
import random
import secrets
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import _report
import httpx
from load_realtime import RawClient, _endpoint, setup_floor
from load_service import CHAIR, LANE_SPACING_M, free_port, parse_metrics, percentile, start_jitter_probe
from sqlalchemy import create_engine, text
from sqlalchemy.engine import Engine

PG_ADMIN_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
FLOORS = 10
CHAIRS_PER_FLOOR = 10
#: Extra chairs per floor for the pick-up and fail-over probes (on their own short lanes).
PROBES_PER_FLOOR = 3
#: Lanes long enough that every chair drives through the whole load window on its first trip (about 100 s),
#: with a mark every MARK_M: after a fail-over a released chair goes on to the next mark only (a short trip,
#: a cheap pre-flight), so fifty chairs sent again do not keep the pre-flight workers busy for a minute.
LANE_M = 80.0
MARK_M = 10.0
#: A chair a fail-over left stopped is released this long after (a caregiver checks the rider first): released
#: at once, fifty chairs' pre-flights would queue ahead of the trip the fail-over is timed by.
RELEASE_AFTER_S = 5.0
RATE_PER_S = 100.0
#: Floors of chairs that only run the routines (one routine each, on 1 m lanes).
ROUTINE_FLOORS = 2


class Process:
    """One service process on ``database_url``."""

    def __init__(self, workdir: Path, name: str, database_url: str, keys: str) -> None:
        self.workdir, self.name, self.database_url, self.keys = workdir, name, database_url, keys
        self.process: subprocess.Popen[bytes] | None = None
        self.lives = 0

    def start(self) -> float:
        """Start it and wait until /healthz answers; seconds that took."""
        began = time.monotonic()
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "WHEELCHAIR_NAV_DATABASE_URL": self.database_url, "WHEELCHAIR_NAV_API_KEYS": self.keys,
               "WHEELCHAIR_NAV_TIME_SCALE": "1", "WHEELCHAIR_NAV_CONTROL_HZ": "20",
               "WHEELCHAIR_NAV_ACCESS_LOG": "false", "WHEELCHAIR_NAV_LOG_LEVEL": "warning",
               # Each process a node of its own, as on two machines: a survivor must wait the dead one's lease
               # out (on one node it would see the pid gone and take the floor at once).
               "WHEELCHAIR_NAV_NODE_NAME": self.name}
        self.lives += 1
        log = (self.workdir / f"{self.name}-{self.lives}.log").open("wb")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--host", "127.0.0.1", "--port", str(self.port)],
            env=env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        while True:
            if self.process.poll() is not None:
                raise RuntimeError(f"{self.name} exited with {self.process.returncode}; see {log.name}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return time.monotonic() - began
            if time.monotonic() - began > 90:
                raise RuntimeError(f"{self.name} did not start within 90 s")
            time.sleep(0.05)

    @property
    def pid(self) -> int:
        assert self.process is not None
        return self.process.pid

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()


@contextlib.contextmanager
def postgres_database() -> Iterator[str]:
    """A database of its own on the local server, dropped afterwards."""
    name = f"wcn_bench_{secrets.token_hex(4)}"
    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield PG_ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"
    finally:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


class Keeper(threading.Thread):
    """Sends every idle driving chair down its lane again (the other end each time), asking the processes in
    turn, and releases chairs a fail-over left stopped; records each request's latency."""

    def __init__(self, engine: Engine, processes: list[Process], headers: dict[str, str],
                 lanes: dict[int, tuple[int, int]], release_only: list[int]) -> None:
        super().__init__(name="keeper", daemon=True)
        self.engine, self.processes, self.headers, self.lanes = engine, processes, headers, lanes
        self.release_only = set(release_only)  # the probes: released after a fail-over, never sent
        self.done = threading.Event()
        self.short_trips = threading.Event()  # set: each chair only to the next mark (after fail-overs)
        self.resend = threading.Event()  # set: idle chairs are sent down their lanes again
        self.resend.set()
        self.latencies: list[float] = []
        self.errors: list[str] = []
        self.turn = 0

    def _client(self) -> httpx.Client | None:
        alive = [p for p in self.processes if p.process is not None and p.process.poll() is None]
        if not alive:
            return None  # the one process is being restarted
        self.turn += 1
        return httpx.Client(base_url=alive[self.turn % len(alive)].url, headers=self.headers, timeout=10.0)

    def run(self) -> None:
        stopped_since: dict[int, float] = {}
        while not self.done.is_set():
            with self.engine.connect() as connection:
                rows = connection.execute(text(
                    "SELECT id, status, pose_x FROM chairs WHERE status IN ('idle', 'stopped') AND id IN :ids"
                ).bindparams(_expanding()), {"ids": [*self.lanes, *self.release_only]}).all()
            poses = {chair_id: x for chair_id, _, x in rows}
            for chair_id, chair_status, _ in rows:
                if self.done.is_set():
                    break
                if chair_status != "stopped" and (chair_id in self.release_only or not self.resend.is_set()):
                    continue
                if chair_status == "stopped":
                    since = stopped_since.setdefault(chair_id, time.monotonic())
                    if time.monotonic() - since < RELEASE_AFTER_S:
                        continue
                    del stopped_since[chair_id]
                client = self._client()
                if client is None:
                    break
                try:
                    with client as http:
                        began = time.perf_counter()
                        if chair_status == "stopped":
                            response = http.post(f"/chairs/{chair_id}/release")
                        else:
                            lane, _ = self.lanes[chair_id]
                            mark = _mark(poses[chair_id], self.short_trips.is_set())
                            response = http.post("/navigate", json={"chair_id": chair_id,
                                                                    "destination": f"at-{lane}-{mark}"})
                        self.latencies.append(time.perf_counter() - began)
                        if response.status_code >= 500 and "retry-after" not in response.headers:
                            self.errors.append(f"keeper {response.status_code}")
                except httpx.HTTPError as error:
                    self.errors.append(f"keeper {type(error).__name__}")
            self.done.wait(0.5)


def _expanding() -> Any:
    from sqlalchemy import bindparam

    return bindparam("ids", expanding=True)


async def _client_task(urls: list[str], headers: dict[str, str], rate: float, stop_at: float, seed: int,
                       plan_ids: list[int], chair_ids: list[int], trip_ids: list[int], out: dict[str, list[float]],
                       errors: list[str], events: list[tuple[float, str, int, float]] | None = None,
                       stop_path: str | None = None) -> None:
    """One of the clients: ``rate`` requests/s, each awaited at most UNANSWERED_S, until ``stop_at`` or until the
    file ``stop_path`` exists; ``events`` (when given) gets (wall time asked, kind, status — 0 unanswered, -1 no
    connection, minus a 5xx that is not 503 + Retry-After —, seconds) of every request."""

    rng = random.Random(seed)
    connections = [RawClient(*_endpoint(url), headers) for url in urls]
    period = 1.0 / rate
    due = time.perf_counter() + rng.uniform(0, period)
    k = seed
    stop_file = Path(stop_path) if stop_path else None
    try:
        while True:
            await asyncio_sleep_until(due)
            if time.perf_counter() >= stop_at or (stop_file is not None and stop_file.exists()):
                break
            connection = connections[k % len(connections)]  # every other request to the other process
            choice = k % 10
            if choice == 0:
                kind, path = "GET telemetry", f"/trips/{rng.choice(trip_ids)}/telemetry?every=20"
            elif choice in (1, 2, 3):
                kind, path = "GET trip", f"/trips/{rng.choice(trip_ids)}"
            elif choice in (4, 5):
                kind, path = "GET chair", f"/chairs/{rng.choice(chair_ids)}"
            else:
                kind, path = "GET live", f"/floorplans/{rng.choice(plan_ids)}/live"
            began = time.perf_counter()
            at = time.time()
            code = -1
            try:
                status, response_headers = await asyncio.wait_for(connection.request("GET", path), UNANSWERED_S)
                code = status
                if status >= 500 and not (status == 503 and "retry-after" in response_headers):
                    errors.append(f"{kind} {status}")
                    code = -status  # a 5xx that is not 503 + Retry-After
            except TimeoutError:
                errors.append(f"{kind} unanswered after {UNANSWERED_S:g} s")
                code = 0
                await connection.close()
            except (OSError, ConnectionError) as error:
                errors.append(f"{kind} {type(error).__name__}")
            took = time.perf_counter() - began
            out.setdefault(kind, []).append(took)
            if events is not None:
                events.append((at, kind, code, took))
            k += 1
            due += period
    finally:
        for connection in connections:
            await connection.close()


#: A request not answered this long counts as unanswered (and its connection is dropped), s.
UNANSWERED_S = 5.0


async def asyncio_sleep_until(when: float) -> None:
    import asyncio

    delay = when - time.perf_counter()
    if delay > 0:
        await asyncio.sleep(delay)


def run_clients(payload: dict[str, Any]) -> dict[str, Any]:
    """In a separate process: ``payload["tasks"]`` tasks sharing ``payload["rate"]`` requests/s."""
    import asyncio

    out: dict[str, list[float]] = {}
    errors: list[str] = []
    events: list[tuple[float, str, int, float]] | None = [] if payload.get("events") else None
    stop_at = time.perf_counter() + payload["duration"]
    tasks = payload["tasks"]

    async def main() -> None:
        await asyncio.gather(*(
            _client_task(payload["urls"], payload["headers"], payload["rate"] / tasks, stop_at, seed,
                         payload["plan_ids"], payload["chair_ids"], payload["trip_ids"], out, errors, events,
                         payload.get("stop_file"))
            for seed in range(tasks)))

    asyncio.run(main())
    return {"latencies": out, "errors": errors, "events": events}


_CLIENT_MAIN = """
import json, sys
sys.path.insert(0, sys.argv[1])
from load_cluster import run_clients
print(json.dumps(run_clients(json.loads(sys.stdin.read()))))
"""


def _metrics(processes: list[Process], headers: dict[str, str]) -> list[dict[str, float]]:
    return [parse_metrics(httpx.get(f"{p.url}/metrics", headers=headers, timeout=10).text) for p in processes]


def _owner_of(engine: Engine, processes: list[Process], floorplan_id: int) -> Process | None:
    with engine.connect() as connection:
        holder = connection.execute(text("SELECT holder FROM floor_leases WHERE floorplan_id = :id"),
                                    {"id": floorplan_id}).scalar()
    if not holder:
        return None
    pid = int(holder.split(":")[1])
    return next((p for p in processes if p.process is not None and p.pid == pid and p.process.poll() is None), None)


def _idle_probe(engine: Engine, probes: list[int]) -> int | None:
    with engine.connect() as connection:
        rows = connection.execute(text("SELECT id FROM chairs WHERE status = 'idle' AND id IN :ids")
                                  .bindparams(_expanding()), {"ids": probes}).scalars().all()
    return random.choice(rows) if rows else None


def _probe_trip(engine: Engine, process: Process, headers: dict[str, str], chair_id: int, lane: int,
                until: str, timeout_s: float = 60.0) -> tuple[float, int] | None:
    """Ask ``process`` for a trip of probe ``chair_id`` and time, from just before the request, until the trip
    row shows ``until``: "owner" (its floor's owner took it) or "running" (its chair's first tick)."""
    with engine.connect() as connection:
        x = connection.execute(text("SELECT pose_x FROM chairs WHERE id = :id"), {"id": chair_id}).scalar()
    mark = _mark(float(x or 0.0), ahead=True)  # a short trip: its pre-flight is quick
    began = time.perf_counter()
    try:
        response = httpx.post(f"{process.url}/navigate", json={"chair_id": chair_id,
                                                                "destination": f"at-{lane}-{mark}"},
                              headers=headers, timeout=30.0)
    except httpx.HTTPError:
        return None
    if response.status_code != 202:
        return None
    global _answered_at
    _answered_at = time.perf_counter()
    trip_id = response.json()["trip_id"]
    global _milestones
    _milestones = {"answered": _answered_at}
    while time.perf_counter() - began < timeout_s:
        with engine.connect() as connection:
            owner, status, floor_holder = connection.execute(text(
                "SELECT t.owner, t.status, l.holder FROM trips t LEFT JOIN floor_leases l "
                "ON l.floorplan_id = t.floorplan_id WHERE t.id = :id"), {"id": trip_id}).one()
        now = time.perf_counter()
        if _holder_before is not None and floor_holder != _holder_before:
            _milestones.setdefault("floor", now)
        if owner is not None:
            _milestones.setdefault("owner", now)
        if status in ("running", "succeeded"):
            _milestones.setdefault("running", now)
        if (until == "owner" and owner is not None) or (until == "running" and "running" in _milestones):
            return now, trip_id
        time.sleep(0.005)
    return None


#: When the last probe's request was answered (202): the trip is queued in the database from then on.
_answered_at = 0.0
#: The last probe's milestones (perf_counter s): answered, floor (its lease changed hands), owner, running.
_milestones: dict[str, float] = {}
#: The floor's lease holder before a fail-over (None: pick-up probes, where it does not change).
_holder_before: str | None = None


def _free_probe(process: Process, headers: dict[str, str], trip_id: int, chair_id: int) -> None:
    """Cancel a pick-up probe's trip and release its chair, so it is idle for the next probe."""
    with contextlib.suppress(httpx.HTTPError), httpx.Client(base_url=process.url, headers=headers,
                                                            timeout=10.0) as http:
        http.post(f"/trips/{trip_id}/cancel")
        for _ in range(50):
            state = http.get(f"/chairs/{chair_id}").json().get("status")
            if state == "stopped":
                http.post(f"/chairs/{chair_id}/release")
            if state in ("idle", "stopped"):
                return
            time.sleep(0.1)


def lanes_plan(count: int, name: str) -> dict[str, Any]:
    """``count`` parallel lanes of LANE_M, each with a destination every MARK_M: ``at-{lane}-{k}``."""
    destinations = []
    marks = int(LANE_M // MARK_M)
    for lane in range(count):
        y = lane * LANE_SPACING_M
        destinations += [{"name": f"at-{lane}-{k}", "x": k * MARK_M, "y": y} for k in range(marks + 1)]
    return {"name": name, "units": "m", "obstacles": [], "destinations": destinations, "chair": CHAIR,
            "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0}}


def _mark(x: float, ahead: bool) -> int:
    """The lane mark a chair at ``x`` goes to: the far end (a long trip), or the next mark on its way."""
    marks = int(LANE_M // MARK_M)
    if not ahead:
        return marks if x < LANE_M / 2 else 0
    k = round(x / MARK_M)
    return k + 1 if k < marks else k - 1


def _settle(engine: Engine, chairs: list[int], timeout_s: float) -> None:
    """Until no driving chair is stopped (the keeper released them) and no trip waits for its pre-flight."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with engine.connect() as connection:
            stopped = connection.execute(text("SELECT count(*) FROM chairs WHERE status = 'stopped' AND id IN :ids")
                                         .bindparams(_expanding()), {"ids": chairs}).scalar()
            queued = connection.execute(text("SELECT count(*) FROM trips WHERE status = 'queued'")).scalar()
        if not stopped and not queued:
            return
        time.sleep(0.5)


def run_setup(backend: str, database_url: str, workdir: Path, args: argparse.Namespace) -> dict[str, Any]:
    key = secrets.token_urlsafe(16)
    headers = {"Authorization": f"Bearer {key}"}
    keys = f"caregiver:{key}"
    count = 2 if backend == "postgresql" else 1
    processes = [Process(workdir, f"{backend}-{k}", database_url, keys) for k in range(count)]
    engine = create_engine(database_url)
    result: dict[str, Any] = {"backend": backend, "processes": count}
    try:
        processes[0].start()
        for process in processes[1:]:
            process.start()
        with httpx.Client(base_url=processes[0].url, headers=headers, timeout=60.0) as http:
            plan_ids, lanes, probes, probe_lanes = [], {}, {}, {}
            for floor in range(FLOORS):
                name = f"floor-{floor}"
                plan_id, chairs, extra = setup_floor(http, CHAIRS_PER_FLOOR, name, probes=PROBES_PER_FLOOR,
                                                     plan_body=lanes_plan(CHAIRS_PER_FLOOR + PROBES_PER_FLOOR, name))
                plan_ids.append(plan_id)
                lanes.update({c: (lane, plan_id) for lane, c in enumerate(chairs)})
                probes[plan_id] = extra
                probe_lanes.update({c: CHAIRS_PER_FLOOR + k for k, c in enumerate(extra)})
            routine_chairs: list[tuple[int, int]] = []
            for floor in range(ROUTINE_FLOORS):
                per_floor = args.routines // ROUTINE_FLOORS
                _, chairs, _ = setup_floor(http, per_floor, f"routines-{floor}", 10_000 + floor * 1000, length=1.0)
                routine_chairs += [(c, lane) for lane, c in enumerate(chairs)]
        keeper = Keeper(engine, processes, headers, lanes, list(probe_lanes))
        keeper.start()
        time.sleep(5.0)
        _settle(engine, list(lanes), 300.0)  # every chair driving (the first pre-flights done), every floor taken
        time.sleep(2.0)
        with engine.connect() as connection:
            trip_ids = list(connection.execute(text("SELECT id FROM trips ORDER BY id DESC LIMIT 200")).scalars())
            owners = connection.execute(text("SELECT holder, count(*) FROM floor_leases GROUP BY holder")).all()
        result["floors_per_process"] = sorted(n for _, n in owners)

        # --- the load window ---
        before = _metrics(processes, headers)
        probe = start_jitter_probe(args.duration, 0)
        payload = {"urls": [p.url for p in processes], "headers": headers, "rate": RATE_PER_S, "tasks": 10,
                   "duration": args.duration, "plan_ids": plan_ids, "chair_ids": list(lanes), "trip_ids": trip_ids}
        payload_file = workdir / f"clients-{backend}.json"
        payload_file.write_text(json.dumps(payload))
        clients = subprocess.Popen([sys.executable, "-c", _CLIENT_MAIN, str(Path(__file__).resolve().parent)],
                                   stdin=payload_file.open(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True)
        # Meanwhile, pick-ups: a probe trip asked of a process that does not drive its floor (or of the owner).
        pickups: dict[str, list[float]] = {"other": [], "owner": [], "other queued": [], "owner queued": []}
        window_end = time.monotonic() + args.duration
        k = 0
        while time.monotonic() < window_end - 3.0:
            plan_id = plan_ids[k % len(plan_ids)]
            owner = _owner_of(engine, processes, plan_id)
            chair = _idle_probe(engine, probes[plan_id])
            if owner is not None and chair is not None:
                kind = "other" if count > 1 and k % 2 == 0 else "owner"
                asked = owner if kind == "owner" else next(p for p in processes if p is not owner)
                began = time.perf_counter()
                timed = _probe_trip(engine, asked, headers, chair, probe_lanes[chair], "owner", timeout_s=10.0)
                if timed is not None:
                    pickups[kind].append(timed[0] - began)
                    pickups[f"{kind} queued"].append(timed[0] - _answered_at)
                    _free_probe(owner, headers, timed[1], chair)
            k += 1
            time.sleep(0.5)
        out, err = clients.communicate(timeout=args.duration + 120)
        if clients.returncode != 0:
            raise RuntimeError(err[-2000:])
        load = json.loads(out.strip().splitlines()[-1])
        after = _metrics(processes, headers)
        jitter = json.loads(probe.communicate(timeout=60)[0])
        ticks = sum(a["wheelchair_nav_ticks_total"] - b["wheelchair_nav_ticks_total"]
                    for a, b in zip(after, before, strict=True))
        late = sum(a["wheelchair_nav_ticks_late_total"] - b["wheelchair_nav_ticks_late_total"]
                   for a, b in zip(after, before, strict=True))
        result.update(latencies=load["latencies"], errors=load["errors"] + keeper.errors, ticks=ticks, late=late,
                      jitter=jitter, pickups=pickups, keeper_latencies=list(keeper.latencies))

        # --- fail-overs, with routines due meanwhile ---
        # The chairs a fail-over stops are released (a caregiver checks the riders) but not sent again: sent
        # again at once, a hundred pre-flights queued ahead of the trip each fail-over is timed by.
        keeper.short_trips.set()
        keeper.resend.clear()
        first = dt.datetime.now(dt.UTC) + dt.timedelta(seconds=70)  # routines are made 30 s ahead (ROUTINE_LEAD_S)
        spread = args.failovers * 12.0  # about one fail-over round each (kill, restart, settle)
        routine_ids = []
        with httpx.Client(base_url=processes[0].url, headers=headers, timeout=60.0) as http:
            for n, (chair, lane) in enumerate(routine_chairs):
                due = first + dt.timedelta(seconds=spread * n / max(1, len(routine_chairs) - 1))
                created = http.post("/routines", json={"chair_id": chair, "destination": f"end-{lane}",
                                                       "mode": "depart_at", "schedule": {"at": due.isoformat()}})
                created.raise_for_status()
                routine_ids.append(created.json()["id"])
        while dt.datetime.now(dt.UTC) < first - dt.timedelta(seconds=5):
            time.sleep(0.5)
        failovers: list[float] = []
        restarts: list[float] = []
        steps: list[dict[str, float]] = []
        rep = attempts = 0
        while rep < args.failovers and attempts < 10 * args.failovers:
            attempts += 1
            # A floor a live process drives (a floor whose dead owner had no work left stays in its name until
            # work comes), with an idle probe chair.
            plan_id = plan_ids[attempts % len(plan_ids)]
            owner = _owner_of(engine, processes, plan_id)
            chair = _idle_probe(engine, probes[plan_id])
            if owner is None or chair is None:
                time.sleep(0.2)
                continue
            rep += 1
            global _holder_before
            with engine.connect() as connection:
                _holder_before = connection.execute(text("SELECT holder FROM floor_leases WHERE floorplan_id = :id"),
                                                    {"id": plan_id}).scalar()
            killed_at = time.perf_counter()
            owner.kill()
            if count > 1:
                survivor = next(p for p in processes if p is not owner)
                timed = _probe_trip(engine, survivor, headers, chair, probe_lanes[chair], "running")
                restarts.append(owner.start())
            else:
                restarts.append(owner.start())  # the supervisor starts it again at once
                timed = _probe_trip(engine, owner, headers, chair, probe_lanes[chair], "running")
            if timed is not None:
                failovers.append(timed[0] - killed_at)
                steps.append({k: v - killed_at for k, v in _milestones.items()})
            _holder_before = None
            _settle(engine, list(lanes), 60.0)  # the next kill from a steady state: the chairs released
        keeper.done.set()
        keeper.join(timeout=30)
        last_due = first + dt.timedelta(seconds=spread)
        while dt.datetime.now(dt.UTC) < last_due + dt.timedelta(seconds=40):
            time.sleep(1.0)
        with engine.connect() as connection:
            occurrences = connection.execute(text(
                "SELECT routine_id, status, reason FROM routine_occurrences WHERE routine_id IN :ids")
                .bindparams(_expanding()), {"ids": routine_ids}).all()
            trips = connection.execute(text(
                "SELECT routine_id, count(*) FROM trips WHERE routine_id IN :ids GROUP BY routine_id")
                .bindparams(_expanding()), {"ids": routine_ids}).all()
        per_routine: dict[int, list[tuple[str, str | None]]] = {}
        for routine_id, status, reason in occurrences:
            per_routine.setdefault(routine_id, []).append((status, reason))
        result.update(
            failovers=failovers, restarts=restarts, steps=steps, routines=len(routine_ids),
            doubled=sum(1 for v in per_routine.values() if len(v) > 1) + sum(1 for _, n in trips if n > 1),
            lost=sum(1 for r in routine_ids if r not in per_routine)
            + sum(1 for v in per_routine.values() if v[0][0] in ("pending", "waiting")),
            missed=sum(1 for v in per_routine.values() if v[0][0] == "missed"),
            missed_without_reason=sum(1 for v in per_routine.values() if v[0][0] == "missed" and not v[0][1]),
            started=sum(1 for v in per_routine.values() if v[0][0] == "started"))
    finally:
        for process in processes:
            process.stop()
        engine.dispose()
    return result


def _ms(values: list[float], q: float) -> str:
    return f"{1000 * percentile(values, q):.0f}" if values else "–"


def _pickup(pickups: dict[str, list[float]], kind: str) -> str:
    whole, queued = pickups[kind], pickups[f"{kind} queued"]
    return (f"{_ms(queued, 0.5)} / {_ms(queued, 0.99)} ms after the 202 ({_ms(whole, 0.5)} / {_ms(whole, 0.99)} "
            f"from the request; {len(whole)})")


def _slowest(latencies: dict[str, list[float]]) -> str:
    kind = max(latencies, key=lambda k: percentile(latencies[k], 0.99))
    return f"{kind} {1000 * percentile(latencies[kind], 0.99):.0f} ms"


def summarise(results: list[dict[str, Any]], args: argparse.Namespace) -> str:
    rows = []
    for r in results:
        every = [v for values in r["latencies"].values() for v in values]
        rows.append([
            f"{r['processes']} × {r['backend']}", " + ".join(map(str, r["floors_per_process"])),
            f"{len(every) / args.duration:.0f}/s", str(len(r["errors"])),
            f"{1000 * statistics.median(every):.1f} / {1000 * percentile(every, 0.99):.1f} ms",
            _slowest(r["latencies"]),
            f"{100 * r['late'] / max(1, r['ticks']):.2f} % (floor {r['jitter']['late_share_pct']:.2f} %)",
            _pickup(r["pickups"], "other") if r["processes"] > 1 else "–",
            _pickup(r["pickups"], "owner"),
            f"{percentile(r['failovers'], 0.5):.2f} / {percentile(r['failovers'], 0.99):.2f} / "
            f"{max(r['failovers']):.2f} s ({len(r['failovers'])})" if r["failovers"] else "–",
            f"{r['routines']}: {r['started']} started, {r['missed']} missed ({r['missed_without_reason']} without a "
            f"reason), {r['doubled']} doubled, {r['lost']} lost",
        ])
    notes = []
    for r in results:
        steps = r.get("steps") or []
        if not steps:
            continue
        def part(name: str, steps: list[dict[str, float]] = steps) -> str:
            values = [step[name] for step in steps if name in step]
            return (f"p50 {percentile(values, 0.5):.2f} s, p99 {percentile(values, 0.99):.2f} s"
                    if values else "–")
        what = ("the floor's lease taken by the survivor" if r["processes"] > 1
                else "the floor taken by the restarted process")
        notes.append(f"- {r['processes']} × {r['backend']}, fail-over in steps after the kill: {what} {part('floor')}; "
                     f"the new trip taken by it {part('owner')}; running {part('running')} (the rest is its "
                     f"pre-flight); the killed process back (restart) p50 {percentile(r['restarts'], 0.5):.1f} s.")
    header = ["processes", "floors held", "API load", "errors", "API p50 / p99", "slowest kind (p99)", "late ticks",
              "pick-up, other process p50 / p99", "pick-up, owner p50 / p99", "fail-over p50 / p99 / max",
              "routines"]
    return _report.table(header, rows) + ("\n\n" + "\n".join(notes) if notes else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=60.0, help="load window, s")
    parser.add_argument("--failovers", type=int, default=20)
    parser.add_argument("--routines", type=int, default=100)
    parser.add_argument("--quick", action="store_true", help="20 s of load, 6 fail-overs, 40 routines")
    parser.add_argument("--only", choices=["postgresql", "sqlite", "outage"])
    parser.add_argument("--outage-s", type=float, default=10.0, help="length of each database outage, s")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    if args.quick:
        args.duration, args.failovers, args.routines = 20.0, 6, 40
    watch = _report.CpuWatch()
    results = []
    outages: dict[str, Any] | None = None
    with tempfile.TemporaryDirectory(prefix="wcn-cluster-") as tmp:
        if args.only in (None, "postgresql"):
            print("two processes on PostgreSQL ...", file=sys.stderr, flush=True)
            with postgres_database() as url:
                results.append(run_setup("postgresql", url, Path(tmp), args))
            print(json.dumps({k: v for k, v in results[-1].items() if k != "latencies"})[:1500], file=sys.stderr)
            print("fail-over steps", json.dumps(results[-1]["steps"]), file=sys.stderr)
        if args.only in (None, "sqlite"):
            print("one process on SQLite ...", file=sys.stderr, flush=True)
            results.append(run_setup("sqlite", f"sqlite:///{Path(tmp) / 'single.db'}", Path(tmp), args))
            print(json.dumps({k: v for k, v in results[-1].items() if k != "latencies"})[:1500], file=sys.stderr)
        if args.only in (None, "outage"):
            print("database outages, two processes on PostgreSQL through a proxy ...", file=sys.stderr, flush=True)
            with postgres_database() as url:
                outages = run_outages(url, Path(tmp), args)
            print(json.dumps({k: v for k, v in outages.items() if k != "events"})[:3000], file=sys.stderr)
    kept_main, kept_outages = _kept_parts()
    main_part = kept_main
    if results:
        main_part = "\n".join([
            "## Several processes on one database (`benchmarks/load_cluster.py`)",
            "",
            _report.machine_markdown([
                f"- TIME_SCALE 1, CONTROL_HZ 20, default leases (3 s PostgreSQL, 10 s SQLite); {FLOORS} floors × "
                f"{CHAIRS_PER_FLOOR} chairs driving, {RATE_PER_S:.0f} requests/s for {args.duration:g} s; "
                f"{watch.summary()}"]),
            "",
            "Goals (issue 14): API p99 ≤ 50 ms; late ticks ≤ floor + 0.5 pp; a trip asked of any process taken by its "
            "floor's owner within 100 ms; fail-over p99 ≤ lease + 1 s; 0 routine occurrences doubled or lost.",
            "",
            summarise(results, args),
            "",
            "Pick-up: from the request to the floor's owner taking the trip (the row's `owner`, read every 5 ms); the "
            "pre-flight follows. Fail-over: from kill -9 of a floor's owner to a new trip on that floor running (its "
            "first tick), the trip asked of the survivor just after the kill; on SQLite (one process) from kill -9 "
            "to the same trip running on the process started again at once. Late ticks: both processes' ticks, "
            "against a bare 20 Hz loop in another process meanwhile (the machine floor).",
        ])
    outage_part = kept_outages if outages is None else summarise_outages(outages, args, watch)
    section = "\n\n".join(part for part in (main_part, outage_part) if part)
    print(section)
    if not args.no_write:
        _report.write_section("cluster", section)
    return 0


#: Where the outages' part of the cluster section begins.
OUTAGE_HEADING = "### Database outages"


def _kept_parts() -> tuple[str, str]:
    """The cluster section's two parts as BENCHMARKS.md has them now (a run of one part keeps the other)."""
    try:
        document = _report.REPORT.read_text(encoding="utf-8")
    except OSError:
        return "", ""
    begin, end = _report.markers("cluster")
    if begin not in document or end not in document:
        return "", ""
    body = document.split(begin, 1)[1].split(end, 1)[0].strip()
    main_part, _, outage_part = body.partition(OUTAGE_HEADING)
    return main_part.strip(), (OUTAGE_HEADING + outage_part).strip() if outage_part else ""


# ----- database outages -------------------------------------------------------------------------------------

OUTAGE_FLOORS = 4
OUTAGE_CHAIRS = 6
#: Chairs per floor sent on a trip before each outage and stopped (POST /chairs/{id}/stop) during it.
OUTAGE_PROBES = 2
#: Seconds of load before the first outage, and of recovery after each.
OUTAGE_WARM_S = 10.0
OUTAGE_RECOVER_S = 20.0
#: The stops are sent this long into an outage (the chairs still driving: the floors' leases last 3 s), s.
STOP_AFTER_S = 1.0
#: A trip that starts farther than this from where its chair's last trip left it has jumped, m.
JUMP_M = 0.05


def run_outages(database_url: str, workdir: Path, args: argparse.Namespace) -> dict[str, Any]:
    """Two processes through a proxy; a refusing, then a silent database, each ``args.outage_s`` long."""
    _report.ensure_repo_on_path()
    from tests.service.db_proxy import DatabaseProxy

    key = secrets.token_urlsafe(16)
    headers = {"Authorization": f"Bearer {key}"}
    port = int(database_url.split("@127.0.0.1:", 1)[1].split("/", 1)[0])
    proxy = DatabaseProxy(port, lifetime_s=3600.0).start()
    proxied = proxy.url(database_url)
    processes = [Process(workdir, f"outage-{k}", proxied, f"caregiver:{key}") for k in range(2)]
    engine = create_engine(database_url)  # the harness reads the database past the proxy
    result: dict[str, Any] = {"outage_s": args.outage_s, "cases": []}
    try:
        for process in processes:
            process.start()
        lanes: dict[int, tuple[int, int]] = {}
        probes: list[tuple[int, int]] = []  # (chair, lane)
        plan_ids = []
        with httpx.Client(base_url=processes[0].url, headers=headers, timeout=60.0) as http:
            for floor in range(OUTAGE_FLOORS):
                name = f"outage-floor-{floor}"
                plan_id, chairs, extra = setup_floor(http, OUTAGE_CHAIRS, name, probes=OUTAGE_PROBES,
                                                     plan_body=lanes_plan(OUTAGE_CHAIRS + OUTAGE_PROBES, name))
                plan_ids.append(plan_id)
                lanes.update({c: (lane, plan_id) for lane, c in enumerate(chairs)})
                probes += [(c, OUTAGE_CHAIRS + k) for k, c in enumerate(extra)]
        keeper = Keeper(engine, processes, headers, lanes, [c for c, _ in probes])
        keeper.start()
        time.sleep(5.0)
        _settle(engine, list(lanes), 300.0)
        with engine.connect() as connection:
            trip_ids = list(connection.execute(text("SELECT id FROM trips ORDER BY id DESC LIMIT 100")).scalars())
        modes = ("refuse", "freeze")
        duration = 3600.0  # until told to stop (the stop file), after the last outage's recovery
        stop_file = workdir / "clients-outage.stop"
        payload = {"urls": [p.url for p in processes], "headers": headers, "rate": RATE_PER_S, "tasks": 10,
                   "duration": duration, "plan_ids": plan_ids, "chair_ids": list(lanes), "trip_ids": trip_ids,
                   "events": True, "stop_file": str(stop_file)}
        payload_file = workdir / "clients-outage.json"
        payload_file.write_text(json.dumps(payload))
        clients = subprocess.Popen([sys.executable, "-c", _CLIENT_MAIN, str(Path(__file__).resolve().parent)],
                                   stdin=payload_file.open(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True)
        time.sleep(OUTAGE_WARM_S)
        for mode in modes:
            # The stopped chairs of the last outage are released by the keeper (5 s after); sent again meanwhile.
            stop_trips = _send_probes(engine, processes, headers, probes)
            began = time.time()
            getattr(proxy, mode)()
            time.sleep(STOP_AFTER_S)
            stops = _stop_probes(processes, headers, stop_trips)
            time.sleep(max(0.0, began + args.outage_s - time.time()))
            proxy.forward(resume=mode == "freeze")  # a silent path that comes back delivers what it held
            ended = time.time()
            result["cases"].append({"mode": mode, "began": began, "ended": ended, "stops": stops,
                                    "stop_trips": [trip for _, trip in stop_trips]})
            time.sleep(OUTAGE_RECOVER_S)
        stop_file.touch()
        out, err = clients.communicate(timeout=120)
        if clients.returncode != 0:
            raise RuntimeError(err[-2000:])
        load = json.loads(out.strip().splitlines()[-1])
        keeper.done.set()
        keeper.join(timeout=30)
        result["events"] = load["events"]
        result["keeper_errors"] = list(keeper.errors)
        result.update(_trips_after(engine, result["cases"]))
    finally:
        for process in processes:
            process.stop()
        proxy.close()
        engine.dispose()
    return result


def _send_probes(engine: Engine, processes: list[Process], headers: dict[str, str],
                 probes: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Each idle probe chair down its lane (asked of the processes in turn); (chair, trip) of those running."""
    sent = []
    with engine.connect() as connection:
        rows = dict(connection.execute(text("SELECT id, pose_x FROM chairs WHERE status = 'idle' AND id IN :ids")
                                       .bindparams(_expanding()), {"ids": [c for c, _ in probes]}).all())
    for k, (chair, lane) in enumerate(probes):
        if chair not in rows:
            continue
        plan_lane = f"at-{lane}-{_mark(float(rows[chair] or 0.0), ahead=False)}"
        with contextlib.suppress(httpx.HTTPError):
            answer = httpx.post(f"{processes[k % 2].url}/navigate", json={"chair_id": chair, "destination": plan_lane},
                                headers=headers, timeout=10.0)
            if answer.status_code == 202:
                sent.append((chair, answer.json()["trip_id"]))
    deadline = time.monotonic() + 60.0
    running: list[tuple[int, int]] = []
    while time.monotonic() < deadline:
        with engine.connect() as connection:
            statuses = dict(connection.execute(text("SELECT id, status FROM trips WHERE id IN :ids")
                                               .bindparams(_expanding()), {"ids": [t for _, t in sent] or [0]}).all())
        running = [(c, t) for c, t in sent if statuses.get(t) == "running"]
        if len(running) == len(sent) or any(statuses.get(t) not in ("queued", "running") for _, t in sent):
            break
        time.sleep(0.2)
    return running


def _stop_probes(processes: list[Process], headers: dict[str, str],
                 trips: list[tuple[int, int]]) -> list[dict[str, Any]]:
    """An emergency stop of each probe, asked of the processes in turn, all at once; code and seconds of each."""
    answers: list[dict[str, Any]] = []

    def stop(k: int, chair: int) -> None:
        began = time.perf_counter()
        try:
            answer = httpx.post(f"{processes[k % 2].url}/chairs/{chair}/stop", json={"reason": "outage drill"},
                                headers=headers, timeout=10.0)
            code, halted = answer.status_code, answer.json().get("halted") if answer.status_code == 202 else None
        except httpx.HTTPError as error:
            code, halted = type(error).__name__, None
        answers.append({"chair": chair, "code": code, "halted": halted, "s": time.perf_counter() - began})

    threads = [threading.Thread(target=stop, args=(k, chair)) for k, (chair, _) in enumerate(trips)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(15.0)
    return answers


def _trips_after(engine: Engine, cases: list[dict[str, Any]]) -> dict[str, Any]:
    """Over every trip of the run: pose jumps, queued trips failed "stranded", the outages' trips' endings."""
    with engine.connect() as connection:
        trips = connection.execute(text(
            "SELECT id, chair_id, start_x, start_y, status, reason FROM trips ORDER BY chair_id, id")).all()
        last = {row[0]: (row[1], row[2]) for row in connection.execute(text(
            "SELECT DISTINCT ON (trip_id) trip_id, x, y FROM telemetry_samples ORDER BY trip_id, seq DESC"))}
    jumps: list[dict[str, Any]] = []
    left_at: dict[int, tuple[float, float]] = {}  # chair → where its last trip left it
    for trip_id, chair_id, x, y, _, _ in trips:
        if x is not None and y is not None:
            where = left_at.get(chair_id)
            off = math.inf if where is None else math.hypot(x - where[0], y - where[1])
            if where is not None and off > JUMP_M:
                jumps.append({"trip": trip_id, "chair": chair_id, "m": round(off, 3)})
            left_at[chair_id] = last.get(trip_id, (x, y))
    endings: dict[str, int] = {}
    for _, _, _, _, status, reason in trips:
        if status in ("interrupted", "failed"):
            words = (reason or "").split(" (")[0][:90]
            endings[f"{status}: {words}"] = endings.get(f"{status}: {words}", 0) + 1
    stop_endings = {}
    stopped = [trip for case in cases for trip in case["stop_trips"]]
    for trip_id, _, _, _, status, reason in trips:
        if trip_id in stopped:
            stop_endings[trip_id] = f"{status}: {(reason or '')[:60]}"
    return {"trips": len(trips), "jumps": jumps,
            "stranded": sum(1 for *_, reason in trips if reason and "stranded" in reason),
            "endings": dict(sorted(endings.items(), key=lambda item: -item[1])[:6]), "stop_endings": stop_endings}


def summarise_outages(result: dict[str, Any], args: argparse.Namespace, watch: _report.CpuWatch) -> str:
    rows = []
    for case in result["cases"]:
        window = [e for e in result["events"] if case["began"] <= e[0] < case["ended"] + UNANSWERED_S]
        answered = [e[3] for e in window if e[2] > 0]
        ok = sum(1 for e in window if 200 <= e[2] < 300)
        busy = sum(1 for e in window if e[2] == 503)
        other = sum(1 for e in window if e[2] < -1 or (e[2] >= 500 and e[2] != 503))
        unanswered = sum(1 for e in window if e[2] == 0)
        failed = sum(1 for e in window if e[2] == -1)
        stops = case["stops"]
        codes: dict[str, int] = {}
        for stop in stops:
            label = f"{stop['code']}" + (" halted" if stop["halted"] else "")
            codes[label] = codes.get(label, 0) + 1
        slowest = max((stop["s"] for stop in stops), default=float("nan"))
        back = min((e[0] for e in result["events"] if e[0] >= case["ended"] and 200 <= e[2] < 300), default=None)
        rows.append([
            {"refuse": "refuses connections", "freeze": "accepts, never answers"}[case["mode"]],
            f"{len(window)}", f"{ok}", f"{busy}", f"{other}", f"{unanswered}", f"{failed}",
            f"{_ms(answered, 0.5)} / {_ms(answered, 0.99)} / {1000 * max(answered, default=0):.0f} ms",
            "–" if back is None else f"{back - case['ended']:.2f} s",
            f"{len(stops)}: " + ", ".join(f"{n} × {label}" for label, n in sorted(codes.items()))
            + f"; slowest {slowest:.2f} s",
        ])
    header = ["database", "requests (outage + 5 s)", "2xx", "503 + Retry-After", "other 5xx", "unanswered > 5 s",
              "no connection", "answer p50 / p99 / max", "back (first 2xx asked after)", "emergency stops during it"]
    jumps = result["jumps"]
    endings = "; ".join(f"{n} × {words}" for words, n in result["endings"].items()) or "none"
    stop_endings = sorted(set(result["stop_endings"].values()))
    return "\n".join([
        OUTAGE_HEADING,
        "",
        _report.machine_markdown([
            f"- Two processes on PostgreSQL, reaching it through a TCP proxy (`tests/service/db_proxy.py`); "
            f"{OUTAGE_FLOORS} floors × {OUTAGE_CHAIRS} chairs driving their lanes (TIME_SCALE 1, CONTROL_HZ 20, "
            f"leases 3 s) and {OUTAGE_PROBES} more per floor for the stops; {RATE_PER_S:.0f} requests/s over both "
            f"processes throughout; each outage {result['outage_s']:g} s, {OUTAGE_RECOVER_S:g} s apart; "
            f"{watch.summary()}"]),
        "",
        "Goals (issue 32): 0 × 5xx other than 503 + Retry-After; no request unanswered after 5 s; an emergency stop "
        "answered within 1 s; no pose jump; no queued trip failed by a stall.",
        "",
        _report.table(header, rows),
        "",
        f"- Over the run ({result['trips']} trips): {len(jumps)} pose jumps (a trip starting more than "
        f"{100 * JUMP_M:.0f} cm from where its chair's last trip left it)"
        + (f": {jumps[:5]}" if jumps else "") + f"; {result['stranded']} trips failed \"stranded\".",
        f"- Trips the outages ended (most frequent first): {endings}.",
        f"- The stopped chairs' trips, once the database was back: {'; '.join(stop_endings) or 'none'}.",
        f"- The keeper (sends chairs, releases stopped ones): {len(result['keeper_errors'])} errors other than 503 "
        "+ Retry-After.",
        "",
        "Requests: every one the clients sent from the outage's start to 5 s after its end (what a dashboard sees, "
        "and the 5 s it takes the service to be back), each awaited at most 5 s. A stop asked of the process that "
        "drives the chair is 202 (wheels halted, the record written when the database is back); of the other, 503 "
        "(only the database knows who drives it). While the database is away no floor's lease can be renewed: each "
        "process stops its chairs 2.25 s in, and their trips end `interrupted` saying so. Answers slower than a few "
        "ms are the first requests of an outage — a pooled connection's ping cut after 1 s when the database is "
        "silent — and the one request every 0.5 s that tries a new connection while it is away (up to the 2 s "
        "connect timeout); the others are held back and answered 503 at once.",
    ])


if __name__ == "__main__":
    sys.exit(main())
