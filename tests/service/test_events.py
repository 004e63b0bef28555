"""The event log behind ``GET /events`` (service.events), in the process: what changes append, in one order
without gaps; what a resumed stream is sent first; what is forgotten; and a stream that falls too far behind
is closed rather than kept without end. The stream itself is tested on the real server (test_events_live)."""

from __future__ import annotations

import asyncio
import datetime as dt
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from service.app import create_app
from service.db import unit_of_work
from service.events.hub import STREAM_BUFFER, EventHub, Stream
from service.events.models import EventRecord, EventType
from service.events.schemas import StreamEvent
from service.webhooks.models import WebhookRecord

from .conftest import CAREGIVER, CHAIR_PROFILE, corridor_plan, make_settings, wait_for_trip

pytestmark = pytest.mark.postgres

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}


def _events(hub: EventHub, after: int = 0) -> list[StreamEvent]:
    backlog = hub.backlog(after)
    assert not backlog.resync
    return backlog.events


def test_a_cancelled_trip_appends_its_changes_and_its_chairs_in_commit_order(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "log.db", max_driving_chairs=1)
    with TestClient(create_app(settings)) as client:
        hub: EventHub = client.app.state.event_hub
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
        chairs = [client.post("/chairs", json={"name": f"c{k}", "floorplan_id": plan["id"], "profile": CHAIR_PROFILE,
                                               "pose": {"x": 0.0, "y": -1.8 + 1.2 * k, "theta": 0.0}},
                              headers=CAREGIVER).json()["id"] for k in range(2)]
        first = client.post("/navigate", json={"chair_id": chairs[0], "x": 6.0, "y": -1.8},
                            headers=CAREGIVER).json()["trip_id"]
        wait_for_trip(client, first, {"running"})
        second = client.post("/navigate", json={"chair_id": chairs[1], "x": 1.0, "y": -0.6},
                             headers=CAREGIVER).json()["trip_id"]  # waits for control capacity
        assert client.post(f"/trips/{second}/cancel", headers=CAREGIVER).status_code == 200
        wait_for_trip(client, first, FINAL)
        events = _events(hub)
    assert [e.id for e in events] == list(range(1, len(events) + 1))  # no gaps, in order
    trip_changes = {trip: [e.data["status"] for e in events if e.type == EventType.TRIP_STATUS
                           and e.data["trip_id"] == trip] for trip in (first, second)}
    assert trip_changes == {first: ["queued", "running", "succeeded"], second: ["queued", "cancelled"]}
    chair_changes = [e.data["status"] for e in events if e.type == EventType.CHAIR_STATUS
                     and e.data["chair_id"] == chairs[1]]
    assert chair_changes == ["idle", "busy", "idle"]
    assert all(e.data.get("reason") is None for e in events if e.type == EventType.TRIP_STATUS
               and e.data["status"] in ("queued", "running"))


def test_a_stream_resumed_after_what_was_forgotten_is_told_to_resync(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "keep.db")
    with TestClient(create_app(settings)) as client:
        hub: EventHub = client.app.state.event_hub
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
        for k in range(3):
            client.post("/chairs", json={"name": f"c{k}", "floorplan_id": plan["id"], "profile": CHAIR_PROFILE,
                                         "pose": {"x": 0.0, "y": -1.8 + 1.2 * k, "theta": 0.0}}, headers=CAREGIVER)
        assert [e.id for e in _events(hub)] == [1, 2, 3]
        assert hub.backlog(1).events[0].id == 2 and hub.backlog(3).events == []
        assert hub.backlog(None).start == 3 and hub.backlog(None).events == []  # a new client: from now on
        assert hub.backlog(4).resync  # after an event never given (another database's)
        # Two forgotten: a client that saw event 1 missed event 2, which is gone; one that saw 2 missed nothing.
        with unit_of_work(client.app.state.session_factory) as session:
            for event_id in (1, 2):
                record = session.get(EventRecord, event_id)
                assert record is not None
                record.created_at = dt.datetime.now(dt.UTC) - dt.timedelta(seconds=settings.events_keep_s + 60)
        assert hub.prune() == 2
        assert hub.backlog(1).resync and hub.backlog(0).resync
        assert not hub.backlog(2).resync and [e.id for e in hub.backlog(2).events] == [3]


def test_the_log_is_pruned_with_no_stream_open_but_not_past_what_a_webhook_has_still_to_queue(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The deliverer looks only at its start here: the subscription's cursor stays where it is put.
    settings = make_settings(tmp_path / "prune.db", webhook_hosts="127.0.0.1", webhook_poll_s=60.0)
    with TestClient(create_app(settings)) as client:
        hub: EventHub = client.app.state.event_hub
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
        hook = client.post("/webhooks", json={"url": "http://127.0.0.1:9/hook"}, headers=CAREGIVER).json()
        for k in range(4):
            client.post("/chairs", json={"name": f"c{k}", "floorplan_id": plan["id"], "profile": CHAIR_PROFILE,
                                         "pose": {"x": 0.0, "y": -1.8 + 1.2 * k, "theta": 0.0}}, headers=CAREGIVER)
        old = dt.datetime.now(dt.UTC) - dt.timedelta(seconds=settings.events_keep_s + 60)
        with unit_of_work(client.app.state.session_factory) as session:
            session.execute(update(EventRecord).values(created_at=old))
            session.execute(update(WebhookRecord).where(WebhookRecord.id == hook["id"]).values(cursor=2))
        assert hub.open_streams == 0
        monkeypatch.setattr("service.events.hub.PRUNE_EVERY_S", 0.0)
        hub.poll()  # what the hub's thread does, stream or none
        assert [e.id for e in _events(hub, 2)] == [3, 4]  # 1 and 2 forgotten; the webhook has 3 and 4 to queue
        assert hub.backlog(0).resync
        client.patch(f"/webhooks/{hook['id']}", json={"enabled": False}, headers=CAREGIVER)
        assert hub.prune() == 2  # a disabled one starts afresh when enabled again: nothing kept for it


def test_a_stream_that_falls_too_far_behind_is_closed_not_kept() -> None:
    async def fill() -> Stream:
        stream = Stream(asyncio.get_running_loop())
        event = StreamEvent(id=1, type="chair.status", timestamp=dt.datetime.now(dt.UTC), data={})
        stream.hand([event] * (STREAM_BUFFER // 2))
        stream.hand([event] * (STREAM_BUFFER // 2))
        assert not stream.closed
        stream.hand([event])  # one more than it may keep unread
        assert stream.closed and stream.overflowed
        assert len(await stream.next() or []) == STREAM_BUFFER // 2  # what it had, then the end
        assert len(await stream.next() or []) == STREAM_BUFFER // 2
        assert await stream.next() is None
        return stream

    assert asyncio.run(fill()).waiting == 0
