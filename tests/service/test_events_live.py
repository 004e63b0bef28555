"""``GET /events`` end to end: the real service (uvicorn) on 127.0.0.1, streams read as a browser would read
them — trips' and chairs' changes and alerts as they happen, in order and without gaps, resumed with
Last-Event-ID, told to resync when what they missed is gone, and bounded per process."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from floorplans import load_plan

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY
from .live_server import LiveServer, wait_for
from .sse import EventReader, Received

pytestmark = pytest.mark.live

PLAN = load_plan("care_home")
MAX_STREAMS = 6


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    folder = tmp_path_factory.mktemp("events")
    env = {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_TIME_SCALE": "10",
        "WHEELCHAIR_NAV_CONTROL_HZ": "40",
        "WHEELCHAIR_NAV_EVENTS_MAX_STREAMS": str(MAX_STREAMS),
    }
    live = LiveServer(folder / "events.db", env, folder / "server.log")
    live.start()
    yield live
    live.kill()


@pytest.fixture(scope="module")
def floor(server: LiveServer) -> int:
    created = httpx.post(f"{server.url}/floorplans", json=PLAN.to_dict(), headers=CAREGIVER)
    assert created.status_code == 201, created.text
    return int(created.json()["id"])


def _chair(server: LiveServer, floor: int, name: str, x: float, y: float) -> int:
    body = {"name": name, "floorplan_id": floor, "pose": {"x": x, "y": y, "theta": 1.5708}}
    created = httpx.post(f"{server.url}/chairs", json=body, headers=CAREGIVER)
    assert created.status_code == 201, created.text
    return int(created.json()["id"])


def _streams_open(server: LiveServer) -> int:
    text = httpx.get(f"{server.url}/metrics", headers=VIEWER).text
    line = next(line for line in text.splitlines() if line.startswith("wheelchair_nav_event_streams "))
    return int(float(line.split()[1]))


def _about(event: Received, key: str, value: int) -> bool:
    return isinstance(event.data, dict) and event.data.get("data", {}).get(key) == value


def test_a_trip_and_its_chair_are_streamed_as_they_change_in_order_without_gaps(server: LiveServer,
                                                                                 floor: int) -> None:
    with EventReader(server.url, VIEWER) as reader:
        assert reader.status == 200
        assert reader.response_headers["content-type"].startswith("text/event-stream")
        ready = reader.wait_for("the ready event", lambda e: e.event == "ready")
        chair = _chair(server, floor, "willow", 16.5, 3.0)
        sent = httpx.post(f"{server.url}/navigate", json={"chair_id": chair, "destination": "nurse station"},
                          headers=CAREGIVER)
        assert sent.status_code == 202, sent.text
        trip = sent.json()["trip_id"]
        reader.wait_for("the trip's success", lambda e: e.event == "trip.status" and _about(e, "trip_id", trip)
                        and e.data["data"]["status"] == "succeeded", 60.0)
        reader.wait_for("the chair idle again", lambda e: e.event == "chair.status" and _about(e, "chair_id", chair)
                        and e.data["data"]["status"] == "idle" and e.id != reader.events[1].id)
    changes = [e for e in reader.events if e.event in ("trip.status", "chair.status")
               and (_about(e, "trip_id", trip) or (e.event == "chair.status" and _about(e, "chair_id", chair)))]
    seen = [(e.event, e.data["data"]["status"]) for e in changes]
    assert seen == [("chair.status", "idle"), ("trip.status", "queued"), ("chair.status", "busy"),
                    ("trip.status", "running"), ("trip.status", "succeeded"), ("chair.status", "idle")], seen
    numbered = [e for e in reader.events if e.event not in ("ready", "resync")]
    ids = [int(e.id or 0) for e in numbered]
    assert ids == list(range(int(ready.id or 0) + 1, int(ready.id or 0) + 1 + len(ids))), ids  # no gaps
    for event in numbered:  # the SSE fields and the body agree
        assert event.data["id"] == int(event.id or 0) and event.data["type"] == event.event
        assert event.data["timestamp"].endswith("Z")


def test_a_stream_resumed_with_last_event_id_gets_what_it_missed_first(server: LiveServer, floor: int) -> None:
    with EventReader(server.url, VIEWER) as first:
        first.wait_for("the ready event", lambda e: e.event == "ready")
        chair = _chair(server, floor, "hazel", 20.0, 7.0)
        released = httpx.post(f"{server.url}/chairs/{chair}/stop", json={"reason": "test"}, headers=CAREGIVER)
        assert released.status_code in (200, 202), released.text
        assert httpx.post(f"{server.url}/chairs/{chair}/release", headers=CAREGIVER).status_code == 200
        first.wait_for("the release", lambda e: e.event == "chair.status" and _about(e, "chair_id", chair)
                       and e.data["data"]["status"] == "idle" and len(first.of("chair.status")) >= 3)
    missed_from = first.of("chair.status")[0]  # created; the client saw this one and then lost the stream
    later = [e for e in first.events
             if e.event not in ("ready", "resync") and int(e.id or 0) > int(missed_from.id or 0)]
    with EventReader(server.url, {**VIEWER, "Last-Event-ID": str(missed_from.id)}) as second:
        second.wait_for("the replay", lambda e: len([x for x in second.events if x.event != "ready"]) >= len(later))
    assert second.events[0].event == "ready" and second.events[0].id == missed_from.id
    replayed = second.events[1:1 + len(later)]
    assert [(e.id, e.event, e.data) for e in replayed] == [(e.id, e.event, e.data) for e in later]


@pytest.mark.parametrize("last_event_id", ["999999999", "not-ours", "-3"])
def test_a_stream_resumed_after_an_event_it_cannot_replay_is_told_to_resync(server: LiveServer,
                                                                            last_event_id: str) -> None:
    with EventReader(server.url, {**VIEWER, "Last-Event-ID": last_event_id}) as reader:
        first = reader.wait_for("the first event", lambda e: True)
    assert first.event == "resync"
    assert int(first.id or 0) == first.data["last_event_id"] < 999999999


def test_an_emergency_stop_reaches_an_open_stream_as_a_critical_alert(server: LiveServer, floor: int) -> None:
    chair = _chair(server, floor, "rowan", 17.5, 9.5)
    with EventReader(server.url, VIEWER) as reader:
        reader.wait_for("the ready event", lambda e: e.event == "ready")
        pressed = time.monotonic()
        stopped = httpx.post(f"{server.url}/chairs/{chair}/stop", json={"reason": "rider unwell"}, headers=CAREGIVER)
        assert stopped.status_code in (200, 202), stopped.text
        alert = reader.wait_for("the emergency stop's alert", lambda e: e.event == "alert.raised"
                                and _about(e, "chair_id", chair), 15.0)
    body = alert.data["data"]
    assert body["type"] == "emergency_stop" and body["severity"] == "critical", body
    # The monitor looks every ALERT_POLL_S (1 s) and the hub reads every EVENTS_POLL_S (0.25 s).
    assert alert.at - pressed < 5.0
    assert httpx.post(f"{server.url}/chairs/{chair}/release", headers=CAREGIVER).status_code == 200


def test_a_stream_needs_a_key_and_a_process_serves_a_bounded_number(server: LiveServer) -> None:
    assert httpx.get(f"{server.url}/events", timeout=5.0).status_code == 401
    for after in ("-1", "abc", str(2**63)):  # refused before any stream starts, naming the parameter
        refused = httpx.get(f"{server.url}/events", params={"after": after}, headers=VIEWER, timeout=5.0)
        assert refused.status_code == 422 and refused.json()["detail"][0]["loc"] == ["query", "after"], refused.text
    assert httpx.get(f"{server.url}/events", headers={"Authorization": "Bearer nope"}, timeout=5.0).status_code == 401
    wait_for("earlier streams to close", lambda: _streams_open(server) == 0, 20.0)
    readers = [EventReader(server.url, VIEWER) for _ in range(MAX_STREAMS)]
    try:
        for reader in readers:
            reader.__enter__()
            assert reader.status == 200
        wait_for("every stream open", lambda: _streams_open(server) == MAX_STREAMS, 10.0)
        refused = httpx.get(f"{server.url}/events", headers=VIEWER, timeout=5.0)
        assert refused.status_code == 503 and refused.headers["Retry-After"], refused.text
        assert "EVENTS_MAX_STREAMS" in refused.json()["detail"]
        assert httpx.get(f"{server.url}/healthz", timeout=5.0).status_code == 200  # the rest goes on
    finally:
        for reader in readers:
            reader.__exit__()
    # A client that goes away frees its place at once (the server listens for the disconnect).
    wait_for("the streams to close", lambda: _streams_open(server) == 0, 10.0)


def test_a_sigterm_ends_open_streams_at_once_and_the_service_shuts_down_cleanly(tmp_path: Path) -> None:
    # A stream never ends by itself: without ending them, the graceful shutdown waited for them (5 s) before
    # the control plane handed its floors over.
    env = {"WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}"}
    live = LiveServer(tmp_path / "term.db", env, tmp_path / "server.log").start()
    try:
        readers = [EventReader(live.url, VIEWER) for _ in range(3)]
        for reader in readers:
            reader.__enter__()
            reader.wait_for("the ready event", lambda e: e.event == "ready")
        asked = time.monotonic()
        assert live.terminate(timeout_s=15.0)
        took = time.monotonic() - asked
        assert all(reader.ended.wait(1.0) for reader in readers)
        assert took < 4.5, f"shutdown took {took:.1f} s"  # not the graceful shutdown's 5 s timeout
        for reader in readers:
            reader.__exit__()
    finally:
        live.kill()
