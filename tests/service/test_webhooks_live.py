"""Webhooks end to end: the real service (uvicorn) on 127.0.0.1 delivering to a receiver on 127.0.0.1 that
checks every signature with the ``standardwebhooks`` package's own verifier — deliveries made at least once,
retried with the same id until taken, a 410 ending the subscription, a rotated secret signing beside the old
one, and the outbox surviving a kill -9 of the service."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from standardwebhooks import Webhook

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY, corridor_plan
from .live_server import LiveServer, wait_for
from .webhook_receiver import Receiver, Request

pytestmark = pytest.mark.live

ENV = {
    "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
    "WHEELCHAIR_NAV_TIME_SCALE": "10",
    "WHEELCHAIR_NAV_CONTROL_HZ": "40",
    "WHEELCHAIR_NAV_WEBHOOK_HOSTS": "127.0.0.1",
    "WHEELCHAIR_NAV_WEBHOOK_POLL_S": "0.2",
    "WHEELCHAIR_NAV_WEBHOOK_RETRY_BASE_S": "0.3",
    "WHEELCHAIR_NAV_ALERT_POLL_S": "0.5",
}


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    live = LiveServer(tmp_path / "hooks.db", ENV, tmp_path / "server.log").start()
    try:
        yield live
    finally:
        live.kill()


@pytest.fixture
def http(server: LiveServer) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=10.0) as client:
        yield client


def _chair(http: httpx.Client, name: str = "Rose") -> int:
    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    chair = http.post("/chairs", json={"name": name, "floorplan_id": plan.json()["id"],
                                       "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER)
    assert chair.status_code == 201, chair.text
    return int(chair.json()["id"])


def _subscribe(http: httpx.Client, url: str, types: list[str] | None = None) -> dict[str, Any]:
    made = http.post("/webhooks", json={"url": url, "event_types": types, "description": "night pager"},
                     headers=CAREGIVER)
    assert made.status_code == 201, made.text
    return made.json()


def _stop(http: httpx.Client, chair: int) -> None:
    stopped = http.post(f"/chairs/{chair}/stop", json={"reason": "rider unwell"}, headers=CAREGIVER)
    assert stopped.status_code in (200, 202), stopped.text


def _verified(request: Request, secret: str) -> dict[str, Any]:
    payload = Webhook(secret).verify(request.body, request.headers)  # raises if no signature matches
    assert isinstance(payload, dict)
    return payload


def test_events_are_delivered_signed_and_the_receiver_verifies_them(http: httpx.Client) -> None:
    with Receiver() as receiver:
        hook = _subscribe(http, receiver.url, ["alert.raised", "chair.status"])
        secret = hook["secret"]
        assert secret.startswith("whsec_")
        shown = http.get(f"/webhooks/{hook['id']}", headers=VIEWER).json()
        assert "secret" not in shown and shown["event_types"] == ["alert.raised", "chair.status"]
        chair = _chair(http)
        _stop(http, chair)
        got = receiver.wait_for("the stop's alert", lambda requests: [
            r for r in requests if json.loads(r.body)["type"] == "alert.raised"])
        # Sent four at a time: the alert may come before an earlier event's delivery is made; the receiver stays
        # up until every one is (closed, it would fail them and leave them to be retried).
        wait_for("every delivery made", lambda: {d["status"] for d in http.get(
            f"/webhooks/{hook['id']}/deliveries", headers=VIEWER).json()} == {"delivered"})
    # Sent four at a time, they may arrive in any order: the event's number (in webhook-id) gives it.
    in_order = sorted(receiver.requests, key=lambda r: int(r.headers["webhook-id"].removeprefix("msg_")))
    payloads = [_verified(request, secret) for request in in_order]
    kinds = [(p["type"], p["data"].get("status") or p["data"].get("type")) for p in payloads]
    assert kinds[:3] == [("chair.status", "idle"), ("chair.status", "stopped"), ("alert.raised", "emergency_stop")]
    alert = json.loads(got[0].body)
    assert alert["data"]["chair_id"] == chair and alert["data"]["severity"] == "critical"
    assert alert["timestamp"].endswith("Z")
    ids = [r.headers["webhook-id"] for r in receiver.requests]
    assert len(set(ids)) == len(ids) and all(i.startswith("msg_") for i in ids)
    with pytest.raises(Exception, match="signature"):  # a body changed on the way does not verify
        Webhook(secret).verify(receiver.requests[0].body + b" ", receiver.requests[0].headers)
    log = http.get(f"/webhooks/{hook['id']}/deliveries", headers=VIEWER)
    assert log.status_code == 200 and int(log.headers["X-Total-Count"]) >= 3
    assert {d["status"] for d in log.json()} == {"delivered"}


def test_a_failed_delivery_is_retried_with_the_same_id_until_the_receiver_takes_it(http: httpx.Client) -> None:
    with Receiver(answers=[500, 503]) as receiver:
        hook = _subscribe(http, receiver.url, ["chair.status"])
        _chair(http)
        receiver.wait_for("the delivery taken", lambda requests: any(r.status == 200 for r in requests))
    first_three = receiver.requests[:3]
    assert [r.status for r in first_three] == [500, 503, 200]
    assert len({r.headers["webhook-id"] for r in first_three}) == 1  # the idempotency key
    assert len({r.body for r in first_three}) == 1
    for request in first_three:
        _verified(request, hook["secret"])  # each attempt signed afresh, with its own timestamp
    assert first_three[1].at - first_three[0].at >= 0.1  # backed off
    delivery = http.get(f"/webhooks/{hook['id']}/deliveries", headers=VIEWER).json()[-1]
    assert delivery["status"] == "delivered" and delivery["attempts"] == 3 and delivery["last_status"] == 200


def test_a_410_ends_the_subscription_until_a_caregiver_enables_it(http: httpx.Client) -> None:
    with Receiver(answers=[410]) as receiver:
        hook = _subscribe(http, receiver.url, ["chair.status"])
        chair = _chair(http)
        disabled = wait_for("the webhook disabled", lambda: not (h := http.get(
            f"/webhooks/{hook['id']}", headers=VIEWER).json())["enabled"] and h)
        assert "410" in disabled["disabled_reason"]
        _stop(http, chair)  # not delivered: the receiver asked for no more
        assert http.patch(f"/webhooks/{hook['id']}", json={"enabled": True}, headers=CAREGIVER).status_code == 200
        assert http.post(f"/chairs/{chair}/release", headers=CAREGIVER).status_code == 200
        receiver.wait_for("the release delivered", lambda requests: any(
            json.loads(r.body)["data"].get("status") == "idle" and r.status == 200 for r in requests))
    statuses = [json.loads(r.body)["data"]["status"] for r in receiver.requests]
    assert statuses == ["idle", "idle"], statuses  # the stop, made while it was disabled, was not sent late


def test_a_rotated_secret_signs_beside_the_old_one(http: httpx.Client) -> None:
    with Receiver() as receiver:
        hook = _subscribe(http, receiver.url, ["chair.status"])
        rotated = http.post(f"/webhooks/{hook['id']}/rotate-secret", headers=CAREGIVER)
        assert rotated.status_code == 200, rotated.text
        new_secret = rotated.json()["secret"]
        assert new_secret != hook["secret"] and rotated.json()["secret_rotating_until"]
        _chair(http)
        receiver.wait_for("a delivery", lambda requests: requests)
    request = receiver.requests[0]
    assert len(request.headers["webhook-signature"].split(" ")) == 2
    assert _verified(request, new_secret) == _verified(request, hook["secret"])


def test_the_outbox_survives_a_kill_9_and_nothing_is_lost(tmp_path: Path) -> None:
    database = tmp_path / "outbox.db"
    first = LiveServer(database, ENV, tmp_path / "first.log").start()
    with httpx.Client(base_url=first.url, timeout=10.0) as http, Receiver(answer=lambda n: 503) as down:
        hook = _subscribe(http, down.url, ["chair.status"])
        plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
        for k, (x, y) in enumerate([(0.0, -1.8), (0.0, -0.6), (0.0, 0.6), (0.0, 1.8), (1.5, -1.8)]):
            made = http.post("/chairs", json={"name": f"chair-{k}", "floorplan_id": plan["id"],
                                              "pose": {"x": x, "y": y, "theta": 0.0}}, headers=CAREGIVER)
            assert made.status_code == 201, made.text
        down.wait_for("attempts", lambda requests: len({r.headers["webhook-id"] for r in requests}) >= 3)
        first.kill()  # SIGKILL mid-retry: what is to be sent is in the database
    with Receiver() as up:
        # The receiver is back where it was (a new port: point the subscription at it) and the service restarts.
        second = LiveServer(database, ENV, tmp_path / "second.log").start()
        try:
            with httpx.Client(base_url=second.url, timeout=10.0) as http:
                assert http.patch(f"/webhooks/{hook['id']}", json={"url": up.url},
                                  headers=CAREGIVER).status_code == 200
                up.wait_for("every delivery", lambda requests: len({r.headers["webhook-id"] for r in requests})
                            >= 5, 40.0)  # the dead process's lease lapses first
                def recorded() -> list[dict[str, Any]] | None:
                    got = http.get(f"/webhooks/{hook['id']}/deliveries", headers=VIEWER).json()
                    return got if len(got) == 5 and all(d["status"] == "delivered" for d in got) else None

                log = wait_for("the deliveries recorded", recorded)
        finally:
            second.kill()
    ids = [r.headers["webhook-id"] for r in up.requests]
    assert len(ids) == len(set(ids)) == 5  # none lost, none twice
    assert sorted(d["status"] for d in log) == ["delivered"] * 5
    # Those tried before the kill (whether or not their attempt was recorded) came again with the same ids.
    assert {r.headers["webhook-id"] for r in down.requests} <= set(ids)
    assert sorted(json.loads(r.body)["data"]["name"] for r in up.requests) == [f"chair-{k}" for k in range(5)]
