"""Alerts and events under load: how fast a change reaches 200 open ``GET /events`` streams while 20 chairs drive,
whether the real-time goals hold meanwhile, and 1,000 webhook deliveries to a receiver that fails half its
requests and answers slowly, across a kill -9 of the delivering service. A benchmark, not a test.

    .venv/bin/python benchmarks/load_events.py            # 200 streams, 60 s; 1,000 deliveries
    .venv/bin/python benchmarks/load_events.py --quick    # 200 streams, 20 s; 300 deliveries
    .venv/bin/python benchmarks/load_events.py --postgres # two processes on PostgreSQL (127.0.0.1:5432)

**Streams.** The real server (``wheelchair-nav serve``, TIME_SCALE 1, CONTROL_HZ 20, SQLite) with 20 chairs
driving down lanes; a separate process holds 200 streams open and notes when each event arrives. A probe presses
an emergency stop on an idle chair of its own every 2 s and releases it: the latency is from the stop's answer
(its record committed) to the chair's ``chair.status`` event at each stream, and to the stop's ``alert.raised``
(the alert monitor looks once the event log has moved). With ``--postgres`` two processes share a database of
their own: the chairs are driven and stopped through one, the streams read from the other. Reported beside it,
as in load_realtime: the stop's own latency, the control ticks' lateness from ``/metrics``.

**Webhooks.** A subscription to ``chair.status`` on a receiver (127.0.0.1) that answers 500 to half its
requests (at random) and takes 50 ms; stop/release cycles make the events. Half-way the service is killed
(SIGKILL) and started again on the same database (``--postgres``: of two processes, the one delivering is
killed and the other takes over). Every request's signature is checked with ``standardwebhooks``' own
verifier. Reported: events made, distinct events delivered, deliveries taken twice (an attempt sent but not
recorded when the service died: at least once), requests with a bad signature, and the time to deliver them.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import datetime as dt
import json
import multiprocessing
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import _report
import httpx

_report.ensure_repo_on_path()

from load_cluster import postgres_database  # noqa: E402
from load_service import CHAIR, Server, parse_metrics, percentile  # noqa: E402
from standardwebhooks import Webhook  # noqa: E402

from tests.service.webhook_receiver import Receiver  # noqa: E402

CAREGIVER_KEY = "bench-caregiver-key-0123456789abcdef"
VIEWER_KEY = "bench-viewer-key-0123456789abcdef"
CAREGIVER = {"Authorization": f"Bearer {CAREGIVER_KEY}"}
VIEWER = {"Authorization": f"Bearer {VIEWER_KEY}"}
LANE_M = 60.0
LANE_SPACING = 3.0


def start_service(workdir: Path, extra: dict[str, str], name: str = "server", database_url: str | None = None
                  ) -> Server:
    """The real service in a subprocess, on ``database_url`` or a SQLite file of ``workdir`` (events.db)."""
    return Server(workdir, f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}", "warning",
                  database_url=database_url or f"sqlite:///{workdir / 'events.db'}", extra_env=extra, name=name,
                  start_timeout_s=120.0)


def lanes(count: int) -> dict[str, Any]:
    destinations = []
    for lane in range(count):
        destinations += [{"name": f"start-{lane}", "x": 0.0, "y": lane * LANE_SPACING},
                         {"name": f"end-{lane}", "x": LANE_M, "y": lane * LANE_SPACING}]
    return {"name": "lanes", "units": "m", "obstacles": [], "destinations": destinations, "chair": CHAIR,
            "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0}}


def setup(http: httpx.Client, drivers: int, probes: int) -> tuple[list[int], list[int]]:
    plan = http.post("/floorplans", json=lanes(drivers + probes), headers=CAREGIVER)
    plan.raise_for_status()
    chairs = []
    for lane in range(drivers + probes):
        made = http.post("/chairs", json={"name": f"chair-{lane}", "floorplan_id": plan.json()["id"],
                                          "pose": {"x": 0.0, "y": lane * LANE_SPACING, "theta": 0.0}},
                         headers=CAREGIVER)
        made.raise_for_status()
        chairs.append(made.json()["id"])
    return chairs[:drivers], chairs[drivers:]


# ----- the streams' process ---------------------------------------------------------------------------


def _streams(url: str, count: int, seconds: float, out: Any) -> None:
    """Hold ``count`` streams open for ``seconds``; put {(stream, event id): (type, data, arrival)} on ``out``."""

    async def one(index: int, client: httpx.AsyncClient, seen: dict[str, Any], deadline: float) -> None:
        try:
            async with client.stream("GET", f"{url}/events", headers=VIEWER) as response:
                fields: dict[str, str] = {}
                async for line in response.aiter_lines():
                    if time.time() > deadline:
                        return
                    if line == "":
                        if fields.get("event") in ("chair.status", "alert.raised"):
                            event = json.loads(fields["data"])
                            data = {**event["data"], "_made": dt.datetime.fromisoformat(event["timestamp"]).timestamp()}
                            seen[f"{index}:{fields['id']}"] = (fields["event"], data, time.time())
                        fields = {}
                    elif not line.startswith(":"):
                        name, _, value = line.partition(":")
                        fields[name] = value.lstrip(" ")
        except asyncio.CancelledError:
            pass  # the run's end
        except httpx.HTTPError:
            seen[f"{index}:error"] = ("error", {}, time.time())

    async def run() -> dict[str, Any]:
        seen: dict[str, Any] = {}
        deadline = time.time() + seconds
        limits = httpx.Limits(max_connections=count + 10, max_keepalive_connections=0)
        async with httpx.AsyncClient(timeout=httpx.Timeout(10.0, read=30.0), limits=limits) as client:
            tasks = [asyncio.create_task(one(k, client, seen, deadline)) for k in range(count)]
            await asyncio.sleep(seconds)
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        return seen

    out.put(asyncio.run(run()))


def streams_case(workdir: Path, streams: int, seconds: float, database_url: str | None) -> dict[str, Any]:
    """On SQLite one process; on PostgreSQL two: the chairs driven and stopped through the first, the streams
    on the second, so every event crosses from one process to the other through the database."""
    extra = {"WHEELCHAIR_NAV_EVENTS_MAX_STREAMS": str(streams + 50)}
    service = start_service(workdir, extra, "server", database_url)
    listening = start_service(workdir, extra, "listener", database_url) if database_url else service
    try:
        with httpx.Client(base_url=service.url, timeout=10.0) as http, \
                httpx.Client(base_url=listening.url, timeout=10.0) as listener:
            drivers, probes = setup(http, 20, 1)
            clients = [http] if listening is service else [http, listener]
            before = _summed_metrics(clients)
            out: Any = multiprocessing.get_context("spawn").Queue()
            reader = multiprocessing.get_context("spawn").Process(target=_streams,
                                                                  args=(listening.url, streams, seconds + 5, out))
            reader.start()
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                metrics = parse_metrics(listener.get("/metrics", headers=VIEWER).text)
                if metrics.get("wheelchair_nav_event_streams", 0) >= streams:
                    break
                time.sleep(0.2)
            metrics = parse_metrics(listener.get("/metrics", headers=VIEWER).text)
            opened = int(metrics.get("wheelchair_nav_event_streams", 0))
            for lane, chair in enumerate(drivers):
                http.post("/navigate", json={"chair_id": chair, "destination": f"end-{lane}"},
                          headers=CAREGIVER).raise_for_status()
            stops: list[tuple[float, float]] = []  # (answered at, stop latency)
            ends = time.monotonic() + seconds
            while time.monotonic() < ends:
                asked = time.time()
                answer = http.post(f"/chairs/{probes[0]}/stop", json={"reason": "bench"}, headers=CAREGIVER)
                answered = time.time()
                if answer.status_code in (200, 202):
                    stops.append((answered, answered - asked))
                time.sleep(1.0)
                http.post(f"/chairs/{probes[0]}/release", headers=CAREGIVER)
                time.sleep(1.0)
            after = _summed_metrics(clients)
            seen = out.get(timeout=60)
            reader.join(30)
    finally:
        service.stop()
        if listening is not service:
            listening.stop()
    # Match each stop to its chair.status "stopped" and alert.raised events at every stream.
    status_lat: list[float] = []
    alert_lat: list[float] = []
    by_stream: dict[str, list[tuple[str, dict[str, Any], float]]] = {}
    for key, value in seen.items():
        by_stream.setdefault(key.split(":")[0], []).append(value)
    # From the event's own timestamp (taken in the transaction that made it) to its arrival: the hub and the
    # stream's share of the latency, without the stop's write.
    made_lat = [at - data["_made"] for events in by_stream.values() for kind, data, at in events
                if kind == "chair.status" and data.get("status") == "stopped"]
    # Per event: the first and the last stream to get it (a late first: the server was late; a late last only:
    # the streams' own process).
    spread: dict[str, list[float]] = {}
    for key, (kind, data, at) in seen.items():
        if kind == "chair.status" and data.get("status") == "stopped":
            spread.setdefault(key.split(":")[1], []).append(at - data["_made"])
    worst = sorted(((round(min(v), 3), round(max(v), 3)) for v in spread.values()), key=lambda pair: -pair[1])[:5]
    for events in by_stream.values():
        stopped = sorted(at for kind, data, at in events if kind == "chair.status" and data.get("status") == "stopped")
        alerts = sorted(at for kind, data, at in events
                        if kind == "alert.raised" and data.get("type") == "emergency_stop")
        for answered, _ in stops:
            later = [at for at in stopped if at >= answered - 0.05]
            if later:
                status_lat.append(max(0.0, later[0] - answered))
            later_alerts = [at for at in alerts if at >= answered - 0.05]
            if later_alerts:
                alert_lat.append(max(0.0, later_alerts[0] - answered))
    late = after.get("wheelchair_nav_ticks_late_total", 0) - before.get("wheelchair_nav_ticks_late_total", 0)
    ticks = after.get("wheelchair_nav_ticks_total", 0) - before.get("wheelchair_nav_ticks_total", 0)
    return {"streams": opened, "stops": len(stops), "errors": sum(1 for k in seen if k.endswith(":error")),
            "status_p50": percentile(status_lat, 0.5), "status_p99": percentile(status_lat, 0.99),
            "alert_p50": percentile(alert_lat, 0.5), "alert_p99": percentile(alert_lat, 0.99),
            "made_p50": percentile(made_lat, 0.5), "made_p99": percentile(made_lat, 0.99), "worst_events": worst,
            "missed": len(stops) * opened - len(status_lat),
            "stop_p99_ms": 1000 * percentile([s for _, s in stops], 0.99),
            "late_ticks": late, "ticks": ticks}


# ----- webhooks ---------------------------------------------------------------------------------------


def webhooks_case(workdir: Path, deliveries: int, database_url: str | None) -> dict[str, Any]:
    """On SQLite one process, killed and started again; on PostgreSQL two, and the one that holds the
    deliverer's lease is killed (the other takes the deliveries over once the lease lapses)."""

    env = {"WHEELCHAIR_NAV_WEBHOOK_HOSTS": "127.0.0.1", "WHEELCHAIR_NAV_WEBHOOK_POLL_S": "0.2",
           "WHEELCHAIR_NAV_WEBHOOK_RETRY_BASE_S": "0.1"}
    # Half its requests answered 500 (a seeded coin: a strict every-other-one lines up with the retries of a
    # few deliveries and fails them every time), 50 ms late; every signature checked with standardwebhooks' own
    # verifier on receipt (checked later, it refuses a timestamp more than five minutes old).
    coin = random.Random(35)
    secret: list[str] = []  # the subscription's, once it is made
    receiver = Receiver(answer=lambda _: 500 if coin.random() < 0.5 else 200, delay_s=0.05,
                        check=lambda body, headers: Webhook(secret[0]).verify(body, headers))
    receiver.__enter__()
    service = start_service(workdir, env, "webhooks", database_url)
    other = start_service(workdir, env, "webhooks-2", database_url) if database_url else None
    http = httpx.Client(base_url=service.url, timeout=10.0)
    made = http.post("/webhooks", json={"url": receiver.url, "event_types": ["chair.status"]}, headers=CAREGIVER)
    made.raise_for_status()
    secret.append(made.json()["secret"])
    _, chairs = setup(http, 0, 5)
    started = time.monotonic()
    events = 0
    killed = False
    while events < deliveries:
        for chair in chairs:
            if events >= deliveries:
                break
            http.post(f"/chairs/{chair}/stop", json={"reason": "bench"}, headers=CAREGIVER).raise_for_status()
            http.post(f"/chairs/{chair}/release", headers=CAREGIVER).raise_for_status()
            events += 2
        if not killed and events >= deliveries // 2:
            killed = True
            if other is None:
                service.kill()  # SIGKILL mid-delivery; the outbox is in the database
                service = start_service(workdir, env, "webhooks")
                http = httpx.Client(base_url=service.url, timeout=10.0)
            else:
                holder = _delivering([service, other])
                holder.kill()
                service = other if holder is service else service
                http = httpx.Client(base_url=service.url, timeout=10.0)
    # What there is to deliver is what the outbox holds: a restart may add a chair's change of its own.
    from sqlalchemy import create_engine, text

    engine = create_engine(database_url or f"sqlite:///{workdir / 'events.db'}")

    def outbox() -> tuple[int, int]:
        with engine.connect() as connection:
            row = connection.execute(text("SELECT count(*), sum(CASE WHEN status = 'pending' THEN 1 ELSE 0 END) "
                                          "FROM webhook_deliveries")).one()
        return int(row[0]), int(row[1] or 0)

    # A receiver that fails half its requests fails a few deliveries ten times or more in a row, and each
    # retry waits twice as long as the last: the last of 1,000 may take many minutes.
    deadline = time.monotonic() + 1800
    while time.monotonic() < deadline:
        logged, pending = outbox()
        if logged >= events and pending == 0 and len({r.headers["webhook-id"] for r in receiver.taken()}) >= logged:
            break
        time.sleep(0.5)
    took = time.monotonic() - started
    service.stop()
    if other is not None:
        other.stop()
    receiver.__exit__()
    logged, _ = outbox()
    with engine.connect() as connection:
        most_attempts = int(connection.execute(text("SELECT max(attempts) FROM webhook_deliveries")).scalar() or 0)
    engine.dispose()
    bad = receiver.refused
    taken_ids = [request.headers["webhook-id"] for request in receiver.taken()]
    bodies: dict[str, set[bytes]] = {}
    for request in receiver.requests:
        bodies.setdefault(request.headers.get("webhook-id", ""), set()).add(request.body)
    return {"events": events, "queued": logged, "delivered": len(set(taken_ids)), "most_attempts": most_attempts,
            "taken_twice": len(taken_ids) - len(set(taken_ids)),
            "requests": len(receiver.requests), "bad_signatures": bad,
            "ids_with_two_bodies": sum(1 for b in bodies.values() if len(b) > 1), "seconds": took}


def _summed_metrics(clients: list[httpx.Client]) -> dict[str, float]:
    """Each metric summed over the processes (whichever drives the floor counts its ticks)."""
    total: dict[str, float] = {}
    for client in clients:
        for name, value in parse_metrics(client.get("/metrics", headers=VIEWER).text).items():
            total[name] = total.get(name, 0.0) + value
    return total


def _delivering(processes: list[Server]) -> Server:
    """The process whose deliverer holds the lease (as its /metrics says)."""
    for _ in range(100):
        for process in processes:
            with httpx.Client(base_url=process.url, timeout=10.0) as client:
                metrics = parse_metrics(client.get("/metrics", headers=VIEWER).text)
            if metrics.get("wheelchair_nav_webhook_delivering", 0) >= 1:
                return process
        time.sleep(0.2)
    raise RuntimeError("no process holds the webhook lease")


def markdown(streams: dict[str, Any], hooks: dict[str, Any], seconds: float, backend: str) -> str:
    title = "## Alerts and events under load (`benchmarks/load_events.py`)"
    if backend != "SQLite":
        title = "## Alerts and events under load, two processes on PostgreSQL (`benchmarks/load_events.py --postgres`)"
    where = ("SQLite, one process" if backend == "SQLite" else
             "PostgreSQL, two processes: chairs driven and stopped through one, the streams on the other")
    killed = ("the service killed (SIGKILL) half-way and started again" if backend == "SQLite" else
              "the process holding the deliverer's lease killed (SIGKILL) half-way, the other taking over")
    return "\n".join([
        title,
        "",
        _report.machine_markdown(),
        "",
        f"**Streams.** {streams['streams']} `GET /events` streams open in another process while 20 chairs drive "
        f"(TIME_SCALE 1, 20 Hz, {where}) for {seconds:g} s; an emergency stop pressed every 2 s "
        f"({streams['stops']} stops). Latency from the stop's answer to the event at each stream:",
        "",
        "| event | p50 | p99 | missed |",
        "| --- | --- | --- | --- |",
        f"| `chair.status` stopped | {1000 * streams['status_p50']:.0f} ms | {1000 * streams['status_p99']:.0f} ms | "
        f"{streams['missed']} |",
        f"| the same, from the event's own timestamp (its transaction) | {1000 * streams['made_p50']:.0f} ms | "
        f"{1000 * streams['made_p99']:.0f} ms | |",
        f"| `alert.raised` emergency_stop | {1000 * streams['alert_p50']:.0f} ms | "
        f"{1000 * streams['alert_p99']:.0f} ms | |",
        "",
        f"Meanwhile: the stop's own answer p99 {streams['stop_p99_ms']:.0f} ms; late control ticks "
        f"{streams['late_ticks']:.0f} of {streams['ticks']:.0f}; streams that broke: {streams['errors']}.",
        "",
        f"**Webhooks.** {hooks['events']} `chair.status` events made ({hooks['queued']} in the outbox: a restart "
        "may add a change of its own) to a receiver that answers 500 to half its requests at random, "
        f"50 ms late; {killed}. Delivered: {hooks['delivered']} "
        f"distinct events in {hooks['seconds']:.0f} s ({hooks['requests']} requests; the unluckiest took "
        f"{hooks['most_attempts']} attempts); taken twice (sent, not recorded "
        f"when it died): {hooks['taken_twice']}; an id with two different bodies: {hooks['ids_with_two_bodies']}; bad "
        f"signatures (standardwebhooks' verifier): {hooks['bad_signatures']}.",
        "",
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--streams", type=int, default=200)
    parser.add_argument("--postgres", action="store_true",
                        help="two processes on a PostgreSQL database of their own on 127.0.0.1:5432 (created, "
                        "then dropped) instead of one on SQLite")
    parser.add_argument("--streams-from", type=Path, help="the streams' figures from an earlier run's printed JSON "
                        "(its first object) instead of running them again")
    parser.add_argument("--no-write", action="store_true", help="print, do not write BENCHMARKS.md")
    args = parser.parse_args(argv)
    seconds = 20.0 if args.quick else 60.0
    deliveries = 300 if args.quick else 1000
    with tempfile.TemporaryDirectory() as folder, contextlib.ExitStack() as stack:
        streams_url = stack.enter_context(postgres_database()) if args.postgres and not args.streams_from else None
        if args.streams_from is not None:
            streams = json.JSONDecoder().raw_decode(args.streams_from.read_text())[0]
        else:
            streams = streams_case(_mkdir(Path(folder), "streams"), args.streams, seconds, streams_url)
        print(json.dumps(streams, indent=1), flush=True)
        hooks_url = stack.enter_context(postgres_database()) if args.postgres else None
        hooks = webhooks_case(_mkdir(Path(folder), "hooks"), deliveries, hooks_url)
        print(json.dumps(hooks, indent=1), flush=True)
    backend = "PostgreSQL" if args.postgres else "SQLite"
    text = markdown(streams, hooks, seconds, backend)
    print(text)
    if not args.no_write:
        _report.write_section("events-postgres" if args.postgres else "events", text)
    ok = (hooks["delivered"] == hooks["queued"] >= hooks["events"] and hooks["bad_signatures"] == 0
          and hooks["ids_with_two_bodies"] == 0)
    return 0 if ok else 1


def _mkdir(base: Path, name: str) -> Path:
    path = base / name
    path.mkdir()
    return path


if __name__ == "__main__":
    sys.exit(main())
