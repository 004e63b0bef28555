"""Real-time isolation under load (issue 10): the control loop and emergency stops while many clients use
the API, and 1,000 routines due in one minute. A benchmark, not a test.

    .venv/bin/python benchmarks/load_realtime.py                 # clients 10, 20, 50, 100 × chairs 20, 100
    .venv/bin/python benchmarks/load_realtime.py --quick         # clients 10, 50 × chairs 20, 20 s each
    .venv/bin/python benchmarks/load_realtime.py --routines 1000 # only the routines case
    .venv/bin/python benchmarks/load_realtime.py --database-url postgresql+psycopg://postgres@127.0.0.1/wn_load

Each run starts the real server (``wheelchair-nav serve``, TIME_SCALE 1, CONTROL_HZ 20) on a fresh SQLite
file, registers the chairs on a floor of parallel lanes and sends each down its lane, then for
``--duration`` s runs N client tasks in a separate process. Every client does what the dashboard does —
``GET /floorplans/{id}/live`` each second, a trip's telemetry one second in ten — and one cycle in twenty
``POST /navigate`` (a busy chair: 409). An
emergency-stop probe stops and releases an idle chair of its own every 2 s and times the stop. Reported:
per-kind API latency, errors (any 5xx but a 503 with Retry-After, and transport errors), tick lateness
from the server's ``/metrics`` against the machine floor (a bare 20 Hz asyncio loop in another process
at the same time), and the server's CPU.

The routines case: 1,000 chairs on ten floors of 100 lanes each and one routine per chair, their
departures spread over one minute; reported is how late each chair started moving after its scheduled
departure, how many trips failed or were left queued, and the ticks' lateness meanwhile.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import json
import math
import os
import random
import resource
import secrets
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import _report
import httpx
from load_service import (
    CHAIR,
    DATABASE_URL_ENV,
    LANE_SPACING_M,
    Server,
    cpu_seconds,
    histogram_delta,
    histogram_quantile,
    parse_metrics,
    percentile,
    start_jitter_probe,
)

#: Long enough that every chair still drives when a run's window ends: 78 s shaped (speed shaping is on by default
#: since 2026-12-23; at 20 m the shaped trips, 28 s, ended inside the 30 s window).
LANE_M = 60.0
#: The routines case's lanes: short trips (about 10 s shaped; 1 m took 11 s at the paper's speeds), so that 1,000 in a
#: minute keep about 150 chairs moving at once, what one process drives at 20 Hz on two cores (the chairs-and-clients
#: runs above measure that limit).
ROUTINE_LANE_M = 6.0
#: Lanes on one floor at most (3 m apart: a floor of 100 is 300 m wide, the plans' limit is 400 m).
FLOOR_CHAIRS = 100


def lanes(count: int, name: str, length: float = LANE_M) -> dict[str, Any]:
    destinations = []
    for lane in range(count):
        y = lane * LANE_SPACING_M
        destinations += [{"name": f"start-{lane}", "x": 0.0, "y": y}, {"name": f"end-{lane}", "x": length, "y": y}]
    return {"name": name, "units": "m", "obstacles": [], "destinations": destinations, "chair": CHAIR,
            "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0}}


def setup_floor(http: httpx.Client, count: int, name: str, offset: int = 0, length: float = LANE_M,
                probes: int = 0, plan_body: dict[str, Any] | None = None) -> tuple[int, list[int], list[int]]:
    """A lanes floor (``plan_body``, default ``lanes``) with `count` chairs at the lanes' starts and `probes`
    more (for emergency stops)."""
    plan = http.post("/floorplans", json=plan_body or lanes(count + probes, name, length))
    plan.raise_for_status()
    plan_id = plan.json()["id"]
    chairs = []
    for lane in range(count + probes):
        body = {"name": f"{name}-chair-{offset + lane}", "floorplan_id": plan_id,
                "pose": {"x": 0.0, "y": lane * LANE_SPACING_M, "theta": 0.0}}
        created = http.post("/chairs", json=body)
        created.raise_for_status()
        chairs.append(created.json()["id"])
    return plan_id, chairs[:count], chairs[count:]


class RawClient:
    """A keep-alive HTTP/1.1 connection that reads only the status line, the headers and the body's length:
    a load generator that costs far less CPU than the server it measures (httpx would not)."""

    def __init__(self, host: str, port: int, headers: dict[str, str]) -> None:
        self.host, self.port = host, port
        self.extra = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def request(self, method: str, path: str, body: bytes = b"") -> tuple[int, dict[str, str]]:
        for attempt in (0, 1):
            try:
                if self.writer is None:
                    self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
                assert self.reader is not None
                head = (f"{method} {path} HTTP/1.1\r\nHost: {self.host}\r\n{self.extra}"
                        f"Content-Length: {len(body)}\r\n")
                if body:
                    head += "Content-Type: application/json\r\n"
                self.writer.write(head.encode() + b"\r\n" + body)
                status_line = await self.reader.readline()
                if not status_line:
                    raise ConnectionError("closed")
                headers: dict[str, str] = {}
                while True:
                    line = await self.reader.readline()
                    if line in (b"\r\n", b""):
                        break
                    name, _, value = line.decode("latin-1").partition(":")
                    headers[name.strip().lower()] = value.strip()
                await self.reader.readexactly(int(headers.get("content-length", "0")))
                return int(status_line.split()[1]), headers
            except (ConnectionError, OSError, asyncio.IncompleteReadError):
                await self.close()
                if attempt:
                    raise
        raise AssertionError("unreachable")

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def _endpoint(url: str) -> tuple[str, int]:
    host, port = url.removeprefix("http://").split(":")
    return host, int(port)


async def client_loop(url: str, headers: dict[str, str], plan_id: int, trip_ids: list[int], chair_ids: list[int],
                      stop_at: float, seed: int, out: dict[str, list[float]], errors: list[str]) -> None:
    rng = random.Random(seed)
    host, port = _endpoint(url)
    # A browser keeps a few connections per page open; the dashboard asks its floor and a path at once.
    connections = [RawClient(host, port, headers) for _ in range(2)]
    cycle = 0
    await asyncio.sleep(rng.uniform(0, 1))

    async def call(connection: RawClient, kind: str, method: str, path: str, body: bytes = b"") -> None:
        began = time.perf_counter()
        try:
            status, response_headers = await connection.request(method, path, body)
            if status >= 500 and not (status == 503 and "retry-after" in response_headers):
                errors.append(f"{kind} {status}")
            elif status == 503:
                out.setdefault("503 with Retry-After", []).append(0.0)
        except (OSError, ConnectionError, asyncio.IncompleteReadError) as error:
            errors.append(f"{kind} {type(error).__name__}")
        out.setdefault(kind, []).append(time.perf_counter() - began)

    try:
        while time.perf_counter() < stop_at:
            due = time.perf_counter() + 1.0
            # The dashboard: the floor once a second; a trip's telemetry when it shows first (here: one
            # cycle in ten, a random trip); one cycle in twenty a caregiver sends a (busy) chair: 409.
            calls = [call(connections[0], "GET live", "GET", f"/floorplans/{plan_id}/live")]
            if cycle % 10 == seed % 10:
                calls.append(call(connections[1], "GET telemetry", "GET",
                                  f"/trips/{rng.choice(trip_ids)}/telemetry?every=20"))
            elif cycle % 20 == (seed + 5) % 20:
                body = json.dumps({"chair_id": rng.choice(chair_ids), "destination": "start-0"}).encode()
                calls.append(call(connections[1], "POST /navigate", "POST", "/navigate", body))
            await asyncio.gather(*calls)
            cycle += 1
            await asyncio.sleep(max(0.0, due - time.perf_counter()))
    finally:
        for connection in connections:
            await connection.close()


async def stop_probe(url: str, headers: dict[str, str], probe_ids: list[int], stop_at: float,
                     out: list[float], errors: list[str]) -> None:
    host, port = _endpoint(url)
    connection = RawClient(host, port, headers)
    k = 0
    try:
        while time.perf_counter() < stop_at:
            chair = probe_ids[k % len(probe_ids)]
            began = time.perf_counter()
            status, _ = await connection.request("POST", f"/chairs/{chair}/stop", b'{"reason": "load probe"}')
            out.append(time.perf_counter() - began)
            if status != 200:
                errors.append(f"stop {status}")
            await connection.request("POST", f"/chairs/{chair}/release")
            k += 1
            await asyncio.sleep(2.0)
    finally:
        await connection.close()


def run_clients(payload: dict[str, Any]) -> dict[str, Any]:
    """In a separate process (the clients must not share the server's CPU accounting)."""
    out: dict[str, list[float]] = {}
    stops: list[float] = []
    errors: list[str] = []
    stop_at = time.perf_counter() + payload["duration"]

    async def main() -> None:
        tasks = [client_loop(payload["url"], payload["headers"], payload["plan_id"], payload["trip_ids"],
                             payload["chair_ids"], stop_at, seed, out, errors) for seed in range(payload["clients"])]
        tasks.append(stop_probe(payload["url"], payload["headers"], payload["probe_ids"], stop_at, stops, errors))
        await asyncio.gather(*tasks)

    asyncio.run(main())
    return {"latencies": out, "stops": stops, "errors": errors}


_CLIENT_MAIN = """
import json, sys
sys.path.insert(0, sys.argv[1])
from load_realtime import run_clients
print(json.dumps(run_clients(json.loads(sys.stdin.read()))))
"""


def measure(server: Server, http: httpx.Client, payload: dict[str, Any], duration: float) -> dict[str, Any]:
    before = parse_metrics(http.get("/metrics").text)
    cpu_before, wall_before = cpu_seconds(server.process.pid), time.perf_counter()
    probe = start_jitter_probe(duration, 0)
    children_before = resource.getrusage(resource.RUSAGE_CHILDREN)
    clients = subprocess.run([sys.executable, "-c", _CLIENT_MAIN, str(Path(__file__).resolve().parent)],
                             input=json.dumps(payload), capture_output=True, text=True, timeout=duration + 120)
    if clients.returncode != 0:
        raise RuntimeError(clients.stderr[-2000:])
    result = json.loads(clients.stdout.strip().splitlines()[-1])
    children_after = resource.getrusage(resource.RUSAGE_CHILDREN)
    jitter = json.loads(probe.communicate(timeout=60)[0])
    result["client_cpu"] = (children_after.ru_utime + children_after.ru_stime
                            - children_before.ru_utime - children_before.ru_stime)
    window = time.perf_counter() - wall_before
    cpu = cpu_seconds(server.process.pid) - cpu_before
    after = parse_metrics(http.get("/metrics").text)
    ticks = after["wheelchair_nav_ticks_total"] - before["wheelchair_nav_ticks_total"]
    late = after["wheelchair_nav_ticks_late_total"] - before["wheelchair_nav_ticks_late_total"]
    lateness = histogram_delta(before, after, "wheelchair_nav_tick_lateness_seconds")
    result.update(window=window, cpu=cpu, ticks=ticks, late=late, jitter=jitter,
                  tick_p99_ms=histogram_quantile(lateness, 0.99) * 1000,
                  tick_max_ms=after["wheelchair_nav_tick_lateness_max_seconds"] * 1000,
                  tick_work_us=after.get("wheelchair_nav_tick_work_per_chair_seconds", math.nan) * 1e6,
                  capacity=after.get("wheelchair_nav_control_capacity_chairs", math.nan),
                  shed=after.get("wheelchair_nav_telemetry_samples_shed_total", 0.0))
    return result


def run_load(chairs: int, clients: int, duration: float) -> dict[str, Any]:
    key = secrets.token_urlsafe(16)
    headers = {"Authorization": f"Bearer {key}"}
    with tempfile.TemporaryDirectory(prefix="wcn-rt-") as tmp:
        server = Server(Path(tmp), f"caregiver:{key}", "warning")
        try:
            with httpx.Client(base_url=server.url, headers=headers, timeout=60.0) as http:
                # Floors of at most FLOOR_CHAIRS lanes (the plans' size limit); the clients watch the first.
                plan_id, chair_ids, probe_ids = setup_floor(http, min(chairs, FLOOR_CHAIRS), "load", probes=4)
                lanes_of = list(range(len(chair_ids)))
                for floor in range(1, math.ceil(chairs / FLOOR_CHAIRS)):
                    _, more, _ = setup_floor(http, min(FLOOR_CHAIRS, chairs - FLOOR_CHAIRS * floor), f"load-{floor}",
                                             offset=FLOOR_CHAIRS * floor)
                    chair_ids += more
                    lanes_of += range(len(more))
                trip_ids = []
                for lane, chair in zip(lanes_of, chair_ids, strict=True):
                    accepted = http.post("/navigate", json={"chair_id": chair, "destination": f"end-{lane}"})
                    accepted.raise_for_status()
                    trip_ids.append(accepted.json()["trip_id"])
                deadline = time.monotonic() + 120
                while any(http.get(f"/trips/{t}").json()["status"] != "running" for t in trip_ids):
                    if time.monotonic() > deadline:
                        raise RuntimeError("trips did not all start")
                    time.sleep(0.5)
                payload = {"url": server.url, "headers": headers, "plan_id": plan_id, "trip_ids": trip_ids,
                           "chair_ids": chair_ids, "probe_ids": probe_ids, "clients": clients, "duration": duration}
                result = measure(server, http, payload, duration)
                result["running_at_end"] = sum(http.get(f"/trips/{t}").json()["status"] == "running"
                                               for t in trip_ids)
        finally:
            server.stop()
    result.update(chairs=chairs, clients=clients)
    return result


#: How long before the burst's first departure the routines are stored: a fixed part, and per routine (about
#: what storing one takes, plus what the scheduler's spreading of a burst fires ahead of it).
ROUTINES_AHEAD_S = 45.0
ROUTINE_SETUP_S = 0.3


def run_routines(count: int, floors: int, spread_s: float) -> dict[str, Any]:
    """`count` chairs on `floors` lanes floors, one one-shot routine each, departures spread over `spread_s`."""
    key = secrets.token_urlsafe(16)
    headers = {"Authorization": f"Bearer {key}"}
    per_floor = math.ceil(count / floors)
    with tempfile.TemporaryDirectory(prefix="wcn-routines-") as tmp:
        server = Server(Path(tmp), f"caregiver:{key}", "warning")
        try:
            with httpx.Client(base_url=server.url, headers=headers, timeout=60.0) as http:
                chairs: list[tuple[int, int]] = []
                for floor in range(floors):
                    _, ids, _ = setup_floor(http, per_floor, f"floor-{floor}", floor * per_floor, length=ROUTINE_LANE_M)
                    chairs += [(chair, lane) for lane, chair in enumerate(ids)]
                chairs = chairs[:count]
                # The minute starts well after the routines are stored, as in a care home where they are
                # set days ahead: the scheduler may fire a burst early (ROUTINE_PREFLIGHT_S) so that the
                # pre-flights keep up, and needs the time to do so.
                first = dt.datetime.now(dt.UTC) + dt.timedelta(seconds=ROUTINES_AHEAD_S + count * ROUTINE_SETUP_S)
                routines = []
                for k, (chair, lane) in enumerate(chairs):
                    due = first + dt.timedelta(seconds=spread_s * k / max(1, count - 1))
                    body = {"chair_id": chair, "destination": f"end-{lane}", "mode": "depart_at",
                            "schedule": {"at": due.isoformat()}}
                    created = http.post("/routines", json=body)
                    created.raise_for_status()
                    routines.append((created.json()["id"], due))
                before = parse_metrics(http.get("/metrics").text)
                probe = start_jitter_probe((first - dt.datetime.now(dt.UTC)).total_seconds() + spread_s + 90, 0)
                end = first + dt.timedelta(seconds=spread_s + 90)
                while dt.datetime.now(dt.UTC) < end:
                    time.sleep(2.0)
                lateness, failed, queued, missing = [], 0, 0, 0
                fired_ahead: list[float] = []  # departure − when the trip was made, s
                events: list[tuple[float, int]] = []  # (time, +1 start / -1 end): how many chairs moved at once
                for routine_id, due in routines:
                    items = http.get("/trips", params={"routine_id": routine_id}).json()["items"]
                    if not items:
                        missing += 1
                        continue
                    trip = items[0]
                    made = dt.datetime.fromisoformat(trip["created_at"].replace("Z", "+00:00"))
                    fired_ahead.append((due - made).total_seconds())
                    if trip["status"] == "queued":
                        queued += 1
                    if trip["status"] == "failed":
                        failed += 1
                    if trip["started_at"]:
                        started = dt.datetime.fromisoformat(trip["started_at"].replace("Z", "+00:00"))
                        lateness.append((started - due).total_seconds())
                        events.append((started.timestamp(), 1))
                        if trip["finished_at"]:
                            finished = dt.datetime.fromisoformat(trip["finished_at"].replace("Z", "+00:00"))
                            events.append((finished.timestamp(), -1))
                after = parse_metrics(http.get("/metrics").text)
                jitter = json.loads(probe.communicate(timeout=300)[0])
        finally:
            server.stop()
    ticks = after["wheelchair_nav_ticks_total"] - before["wheelchair_nav_ticks_total"]
    late = after["wheelchair_nav_ticks_late_total"] - before["wheelchair_nav_ticks_late_total"]
    moving = peak = 0
    for _, change in sorted(events):
        moving += change
        peak = max(peak, moving)
    return {"count": count, "floors": floors, "spread_s": spread_s, "started": len(lateness), "failed": failed,
            "peak_moving": peak,
            "tick_work_us": after.get("wheelchair_nav_tick_work_per_chair_seconds", math.nan) * 1e6,
            "capacity": after.get("wheelchair_nav_control_capacity_chairs", math.nan),
            "queued": queued, "missing": missing, "start_lateness": lateness, "late_share": late / max(1, ticks),
            "jitter": jitter, "stages": stage_quantiles(before, after),
            "fired_ahead_s": {"min": min(fired_ahead, default=math.nan), "max": max(fired_ahead, default=math.nan),
                              "p50": percentile(fired_ahead, 0.5)}}


#: Where a trip's time goes before its chair moves, from the control plane's histograms.
STAGES = {
    "writer wait": "wheelchair_nav_writer_call_wait_seconds",
    "writer call": "wheelchair_nav_writer_call_seconds",
    "pre-flight": "wheelchair_nav_preflight_seconds",
    "pre-flight run": "wheelchair_nav_preflight_compute_seconds",
}


def stages_text(stages: dict[str, dict[str, float]]) -> str:
    """The stages' p50 / p99 as a clause (histogram bucket bounds: "≤")."""
    def bound(seconds: float, top: float) -> str:
        return f"> {top:g} s" if math.isinf(seconds) else f"≤{seconds:g} s"
    return "; ".join(f"{stage} p50 {bound(q['p50'], q['top'])}, p99 {bound(q['p99'], q['top'])}"
                     for stage, q in stages.items())


def stage_quantiles(before: dict[str, float], after: dict[str, float]) -> dict[str, dict[str, float]]:
    """p50 / p99 (seconds) of each stage in ``STAGES`` between two looks at /metrics."""
    out = {}
    for stage, name in STAGES.items():
        buckets = histogram_delta(before, after, name)
        out[stage] = {"p50": histogram_quantile(buckets, 0.5), "p99": histogram_quantile(buckets, 0.99),
                      "top": max((b for b, _ in buckets if math.isfinite(b)), default=math.nan),
                      "count": after.get(f"{name}_count", 0.0) - before.get(f"{name}_count", 0.0)}
    return out


def largest_plan(body_bytes: int = 5_000_000) -> dict[str, Any]:
    """The largest plan the limits allow in one body (floorplans.limits): 10,000 obstacles with 200-character
    labels and 10,000 walls, on a 400 m × 400 m floor, with 1,000 destinations; the walls' labels as long as
    leaves the body just under ``body_bytes`` (MAX_BODY_BYTES)."""
    from floorplans import limits

    side = 100
    obstacles = [{"x": 4.0 * (k % side) + 2.0, "y": 4.0 * (k // side) + 2.0, "radius": 0.3,
                  "label": f"{k:05d}" + "o" * (limits.MAX_LABEL - 5)} for k in range(limits.MAX_OBSTACLES)]
    walls = [{"x1": 4.0 * (k % side) + 0.5, "y1": 4.0 * (k // side) + 0.5, "x2": 4.0 * (k % side) + 1.0,
              "y2": 4.0 * (k // side) + 0.5, "thickness": 0.05, "label": ""} for k in range(limits.MAX_WALLS)]
    destinations = [{"name": f"d{k}", "x": 4.0 * (k % side) + 3.5, "y": 4.0 * (k // side) + 3.5}
                    for k in range(limits.MAX_DESTINATIONS)]
    plan = {"name": "largest", "units": "m", "obstacles": obstacles, "walls": walls, "destinations": destinations,
            "chair": CHAIR, "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0}}
    label = min(limits.MAX_LABEL, max(0, (body_bytes - 1_000 - len(json.dumps(plan))) // limits.MAX_WALLS))
    for k, wall in enumerate(walls):
        wall["label"] = (f"{k:05d}" + "w" * label)[:label]
    return plan


#: The worst-request case's lanes: long enough that every chair still drives when the last round is done
#: (0.85 m/s top speed: about 140 s), so the ticks counted are those of chairs really driving.
WORST_LANE_M = 120.0


def run_worst_request(chairs: int, rounds: int) -> dict[str, Any]:
    """`chairs` drive while one client sends the heaviest requests it can build: store the largest plan the limits
    allow (a body just under MAX_BODY_BYTES), read it back, list the plans, and a 6 MB body refused at the limit;
    tick lateness meanwhile.

    Every chair is driving when the rounds begin (the trips are `running`, not still queued for their pre-flight)
    and still driving when they end (else the run fails: the ticks would not be those of driving chairs). The
    server's ``wheelchair_nav_ticks_total`` counts one tick per floor, whatever its chairs — one lanes floor here,
    so about 20 a second — and each trip counts its own chair's ticks (``tick_stats``): those are summed."""
    key = secrets.token_urlsafe(16)
    headers = {"Authorization": f"Bearer {key}"}
    body = json.dumps(largest_plan()).encode()
    with tempfile.TemporaryDirectory(prefix="wcn-worst-") as tmp:
        server = Server(Path(tmp), f"caregiver:{key}", "warning")
        try:
            with httpx.Client(base_url=server.url, headers=headers, timeout=300.0) as http:
                _, chair_ids, _ = setup_floor(http, chairs, "load", length=WORST_LANE_M)
                trip_ids = []
                for lane, chair in enumerate(chair_ids):
                    accepted = http.post("/navigate", json={"chair_id": chair, "destination": f"end-{lane}"})
                    accepted.raise_for_status()
                    trip_ids.append(accepted.json()["trip_id"])
                deadline = time.monotonic() + 120
                while any(http.get(f"/trips/{t}").json()["status"] != "running" for t in trip_ids):
                    if time.monotonic() > deadline:
                        raise RuntimeError("trips did not all start")
                    time.sleep(0.5)
                time.sleep(1.0)  # every trip's tick count flushed once

                def chair_ticks() -> tuple[float, float]:
                    stats = [http.get(f"/trips/{t}").json()["tick_stats"] for t in trip_ids]
                    return sum(s["ticks"] for s in stats), sum(s["late_ticks"] for s in stats)

                before = parse_metrics(http.get("/metrics").text)
                ticks_before, late_before = chair_ticks()
                timings: dict[str, list[float]] = {}
                began = time.perf_counter()
                for round_ in range(rounds):
                    stored: dict[str, int] = {}

                    def post_largest(r: int = round_, into: dict[str, int] = stored) -> httpx.Response:
                        content = body.replace(b'"largest"', f'"largest {r}"'.encode(), 1)
                        response = http.post("/floorplans", content=content,
                                             headers={"Content-Type": "application/json"})
                        if response.status_code != 201:
                            raise RuntimeError(f"the largest plan was not stored: {response.status_code} "
                                               f"{response.text[:200]}")
                        into["id"] = response.json()["id"]
                        return response

                    for kind, call in (
                        ("POST /floorplans (largest plan)", post_largest),
                        ("GET /floorplans/{id} (largest)", lambda into=stored: http.get(f"/floorplans/{into['id']}")),
                        ("GET /floorplans", lambda: http.get("/floorplans")),
                        ("POST 6 MB body (413)", lambda: http.post(
                            "/floorplans", content=b" " * 6_000_000, headers={"Content-Type": "application/json"})),
                    ):
                        start = time.perf_counter()
                        response = call()
                        timings.setdefault(kind, []).append(time.perf_counter() - start)
                        if response.status_code >= 500:
                            raise RuntimeError(f"{kind}: {response.status_code} {response.text[:200]}")
                window = time.perf_counter() - began
                time.sleep(1.0)  # the last ticks' counts flushed
                after = parse_metrics(http.get("/metrics").text)
                ticks_after, late_after = chair_ticks()
                running = sum(http.get(f"/trips/{t}").json()["status"] == "running" for t in trip_ids)
                if running < chairs:
                    raise RuntimeError(f"only {running} of {chairs} chairs still drove after the worst requests: "
                                       "make the lanes longer, or see why their trips ended")
        finally:
            server.stop()
    floor_ticks = after["wheelchair_nav_ticks_total"] - before["wheelchair_nav_ticks_total"]
    lateness = histogram_delta(before, after, "wheelchair_nav_tick_lateness_seconds")
    return {"chairs": chairs, "rounds": rounds, "body_mb": len(body) / 1e6, "window": window,
            "floor_ticks": floor_ticks, "ticks": ticks_after - ticks_before, "late": late_after - late_before,
            "expected_ticks": chairs * 20.0 * window, "running": running,
            "tick_p99_ms": histogram_quantile(lateness, 0.99) * 1000,
            "tick_max_ms": after["wheelchair_nav_tick_lateness_max_seconds"] * 1000, "timings": timings}


def summarise_worst(worst: dict[str, Any]) -> str:
    slowest = "; ".join(f"{kind} {statistics.median(values):.2f} s" for kind, values in worst["timings"].items())
    return (f"Worst requests ({worst['rounds']} rounds while {worst['chairs']} chairs drove, {worst['running']} of "
            f"them still driving at the end; the largest plan is a {worst['body_mb']:.1f} MB body): median "
            f"{slowest}. Late ticks meanwhile {100 * worst['late'] / max(1, worst['ticks']):.2f} % of "
            f"{worst['ticks']:.0f} chair ticks ({worst['chairs']} chairs × 20 Hz × {worst['window']:.1f} s would be "
            f"{worst['expected_ticks']:.0f}; the floor's control loop ticked {worst['floor_ticks']:.0f} times), "
            f"lateness p99 ≤{worst['tick_p99_ms']:g} ms, max {worst['tick_max_ms']:.0f} ms (since start).\n")


def summarise(results: list[dict[str, Any]], routines: dict[str, Any] | None) -> str:
    rows = []
    for r in results:
        lat = r["latencies"]
        every = [v for kind, values in lat.items() if kind != "503 with Retry-After" for v in values]
        kinds = {k: v for k, v in lat.items() if k != "503 with Retry-After"}
        worst = max(kinds, key=lambda k: percentile(kinds[k], 0.99))
        late_pct = 100.0 * r["late"] / max(1.0, r["ticks"])
        rows.append([
            str(r["chairs"]), str(r["clients"]), str(len(every)), str(len(r["errors"])),
            str(len(lat.get("503 with Retry-After", []))),
            f"{1000 * statistics.median(every):.1f} / {1000 * percentile(every, 0.99):.1f} / "
            f"{1000 * max(every):.0f} ms",
            f"{worst} {1000 * percentile(kinds[worst], 0.99):.0f} ms",
            f"{1000 * percentile(r['stops'], 0.5):.1f} / {1000 * percentile(r['stops'], 0.99):.1f} ms",
            f"{late_pct:.2f} % (floor {r['jitter']['late_share_pct']:.2f} %)",
            f"≤{r['tick_p99_ms']:g} / {r['tick_max_ms']:.0f} ms (floor {r['jitter']['max_ms']:.0f})",
            f"{100 * r['cpu'] / r['window']:.0f} % (clients {100 * r['client_cpu'] / r['window']:.0f} %)",
            f"{r['tick_work_us']:.0f} µs ({r['capacity']:.0f})",
            f"{r['shed']:.0f}", f"{r['running_at_end']}/{r['chairs']}",
        ])
    header = ["chairs", "clients", "requests", "errors", "503 + Retry-After", "API p50 / p99 / max",
              "slowest kind (p99)", "e-stop p50 / p99", "late ticks", "tick lateness p99 / max",
              "server CPU (load generator)", "tick work per chair (capacity)",
              "samples shed", "trips running at end"]
    lines = [_report.table(header, rows), ""]
    if routines is not None:
        lateness = routines["start_lateness"]
        lines += [
            f"Routines: {routines['count']} one-shot routines on {routines['floors']} floors, departures spread over "
            f"{routines['spread_s']:.0f} s (at most {routines['peak_moving']} chairs moving at once): "
            f"{routines['started']} started, {routines['failed']} failed, "
            f"{routines['queued']} left queued, {routines['missing']} made no trip; start after the scheduled "
            f"departure p50 {statistics.median(lateness):.2f} s, p99 {percentile(lateness, 0.99):.2f} s, max "
            f"{max(lateness):.2f} s; late ticks {100 * routines['late_share']:.2f} % (machine floor "
            f"{routines['jitter']['late_share_pct']:.2f} %), tick work per chair {routines['tick_work_us']:.0f} µs "
            f"(capacity {routines['capacity']:.0f} chairs). Trips made {routines['fired_ahead_s']['min']:.0f}–"
            f"{routines['fired_ahead_s']['max']:.0f} s before their departure; {stages_text(routines['stages'])}."
            if lateness else
            f"Routines: none of {routines['count']} started.",
            "",
        ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clients", type=int, nargs="+", default=[10, 20, 50, 100])
    parser.add_argument("--chairs", type=int, nargs="+", default=[20, 100, 200])
    parser.add_argument("--duration", type=float, default=30.0, help="measurement window per run, s")
    parser.add_argument("--routines", type=int, default=1000, help="routines in the one-minute case (0: skip)")
    parser.add_argument("--routine-floors", type=int, default=10)
    parser.add_argument("--only-routines", action="store_true")
    parser.add_argument("--worst-rounds", type=int, default=3, help="rounds of the worst requests (0: skip)")
    parser.add_argument("--quick", action="store_true", help="clients 10 and 50, 20 chairs, 20 s; 200 routines")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--database-url", help="a PostgreSQL database (postgresql+psycopg://...) instead of SQLite; "
                        "it is dropped and created again before every run")
    args = parser.parse_args(argv)
    if args.database_url:
        os.environ[DATABASE_URL_ENV] = args.database_url
    if args.quick:
        args.clients, args.chairs, args.duration, args.routines = [10, 50], [20], 20.0, 200
    watch = _report.CpuWatch()
    results = []
    if not args.only_routines:
        for chairs in args.chairs:
            for clients in args.clients:
                print(f"{chairs} chairs, {clients} clients, {args.duration:g} s ...", file=sys.stderr, flush=True)
                results.append(run_load(chairs, clients, args.duration))
                print(json.dumps({k: v for k, v in results[-1].items() if k != "latencies"})[:600], file=sys.stderr)
    worst = None
    if args.worst_rounds and not args.only_routines:
        print("worst requests ...", file=sys.stderr, flush=True)
        worst = run_worst_request(20, args.worst_rounds)
    routines = None
    if args.routines:
        print(f"{args.routines} routines ...", file=sys.stderr, flush=True)
        routines = run_routines(args.routines, args.routine_floors, 60.0)
        print(json.dumps({k: v for k, v in routines.items() if k != "start_lateness"}), file=sys.stderr)
    database = "PostgreSQL" if args.database_url else "SQLite"
    section = "\n".join([
        "## Real-time isolation under load (`benchmarks/load_realtime.py`)" + (
            ", on PostgreSQL (`--database-url`)" if args.database_url else ""),
        "",
        _report.machine_markdown([f"- TIME_SCALE 1, CONTROL_HZ 20, {database}, {args.duration:g} s per run; "
                                  f"{watch.summary()}"]),
        "",
        "Goals (issue 10): 100 clients with 100 chairs at 20 Hz: no errors but 409 and 503 with Retry-After, API "
        "p99 ≤ 100 ms, late ticks ≤ the machine floor + 0.5 pp, no tick later than 100 ms, emergency stop p99 "
        "≤ 100 ms. 1,000 routines due in one minute: each chair moves by its departure + 2 s, none fails for want "
        "of CPU, none is left queued.",
        "",
        summarise(results, routines),
        summarise_worst(worst) if worst is not None else "",
        "Errors count every 5xx but a 503 with Retry-After, and transport errors; 409s (a busy chair) are answers. "
        "The machine floor is what a bare 20 Hz asyncio loop in another process saw at the same time.",
    ])
    print(section)
    if not args.no_write:
        _report.write_section("realtime-postgresql" if args.database_url else "realtime", section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
