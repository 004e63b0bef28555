"""``/webhooks`` in the process: which URLs may be subscribed (WEBHOOK_HOSTS, never a link-local or metadata
address), who may do what, the secret shown once, and when a failing delivery is given up. Deliveries to a real
receiver are tested on the real server (test_webhooks_live)."""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.db import unit_of_work
from service.webhooks.deliverer import Attempt, WebhookDeliverer
from service.webhooks.models import DeliveryStatus, WebhookDeliveryRecord

from .conftest import CAREGIVER, VIEWER, corridor_plan, make_settings
from .webhook_receiver import Receiver

pytestmark = pytest.mark.postgres


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    settings = make_settings(tmp_path / "hooks.db", webhook_hosts="127.0.0.1,pager.home.lan:8443,169.254.169.254")
    with TestClient(create_app(settings)) as made:
        yield made


@pytest.mark.parametrize(("url", "says"), [
    ("http://example.org/hook", "not a host this service may call"),
    ("https://pager.home.lan/hook", "pager.home.lan:443 is not a host"),  # only its port 8443 is listed
    ("http://169.254.169.254/latest/meta-data", "metadata address"),  # listed, and refused all the same
    ("ftp://127.0.0.1/hook", "https://"),
    ("http://user:pass@127.0.0.1/hook", "credentials"),
    ("http://127.0.0.1/hook#frag", "fragment"),
    ("http://127.0.0.1/ hook", "spaces"),
    ("http://:80/hook", "must name a host"),
])
def test_a_url_the_service_may_not_call_is_refused_naming_the_field(client: TestClient, url: str, says: str) -> None:
    answer = client.post("/webhooks", json={"url": url}, headers=CAREGIVER)
    assert answer.status_code == 422, answer.text
    detail = answer.json()["detail"][0]
    assert detail["loc"][:2] == ["body", "url"] and says in detail["msg"], detail
    assert client.get("/webhooks", headers=VIEWER).json() == []  # nothing stored


def test_without_webhook_hosts_no_webhook_can_be_made(tmp_path: Path) -> None:
    with TestClient(create_app(make_settings(tmp_path / "none.db"))) as client:
        answer = client.post("/webhooks", json={"url": "http://127.0.0.1/hook"}, headers=CAREGIVER)
    assert answer.status_code == 422 and "WEBHOOK_HOSTS is empty" in answer.text


def test_caregivers_make_webhooks_viewers_read_them_and_the_secret_is_shown_once(client: TestClient) -> None:
    body = {"url": "https://pager.home.lan:8443/hook", "event_types": ["alert.raised", "alert.escalated"]}
    assert client.post("/webhooks", json=body, headers=VIEWER).status_code == 403
    made = client.post("/webhooks", json=body, headers=CAREGIVER)
    assert made.status_code == 201, made.text
    hook = made.json()
    assert hook["secret"].startswith("whsec_") and hook["enabled"] and hook["pending"] == 0
    for read in (client.get(f"/webhooks/{hook['id']}", headers=VIEWER).json(),
                 client.get("/webhooks", headers=VIEWER).json()[0]):
        assert "secret" not in read and read["event_types"] == ["alert.escalated", "alert.raised"]
    bad_type = client.patch(f"/webhooks/{hook['id']}", json={"event_types": ["trip.teleported"]}, headers=CAREGIVER)
    assert bad_type.status_code == 422 and bad_type.json()["detail"][0]["loc"][:2] == ["body", "event_types"]
    assert client.patch(f"/webhooks/{hook['id']}", json={"colour": "red"}, headers=CAREGIVER).status_code == 422
    off = client.patch(f"/webhooks/{hook['id']}", json={"enabled": False}, headers=CAREGIVER).json()
    assert not off["enabled"] and off["disabled_reason"]
    rotated = client.post(f"/webhooks/{hook['id']}/rotate-secret", headers=CAREGIVER).json()
    assert rotated["secret"] != hook["secret"] and rotated["secret_rotating_until"]
    assert client.delete(f"/webhooks/{hook['id']}", headers=VIEWER).status_code == 403
    assert client.delete(f"/webhooks/{hook['id']}", headers=CAREGIVER).status_code == 204
    assert client.get(f"/webhooks/{hook['id']}", headers=VIEWER).status_code == 404
    assert client.get(f"/webhooks/{hook['id']}/deliveries", headers=VIEWER).status_code == 404


def test_a_failing_delivery_is_retried_with_growing_waits_then_given_up(client: TestClient) -> None:
    hook = client.post("/webhooks", json={"url": "http://127.0.0.1:9/hook"}, headers=CAREGIVER).json()
    settings = client.app.state.settings
    factory = client.app.state.session_factory
    # In the future: the app's own deliverer (a thread of it) leaves the delivery alone, as not due yet.
    made = dt.datetime.now(dt.UTC).replace(microsecond=0) + dt.timedelta(days=30)
    with unit_of_work(factory) as session:
        delivery = WebhookDeliveryRecord(webhook_id=hook["id"], event_id=7, event_type="chair.status", body="{}",
                                         status=DeliveryStatus.PENDING.value, attempts=0, next_attempt_at=made,
                                         created_at=made)
        session.add(delivery)
        session.flush()
        delivery_id = delivery.id
    clock = [made]
    deliverer = WebhookDeliverer(settings, session_factory=factory, clock=lambda: clock[0])
    waits = []
    for attempt in range(4):
        deliverer._record(Attempt(delivery_id, hook["id"], 7, made, attempt, hook["url"], "{}", ("whsec_AAAA",)),
                          503, "answered 503")
        with unit_of_work(factory) as session:
            row = session.get(WebhookDeliveryRecord, delivery_id)
            assert row is not None and row.status == DeliveryStatus.PENDING.value and row.attempts == attempt + 1
            assert row.next_attempt_at is not None
            waits.append((row.next_attempt_at - clock[0]).total_seconds())
    base = settings.webhook_retry_base_s
    for attempt, wait in enumerate(waits):  # doubling, with ±50 % jitter
        assert 0.5 * base * 2**attempt <= wait <= 1.5 * base * 2**attempt, waits
    clock[0] = made + dt.timedelta(seconds=settings.webhook_retry_for_s)  # a day after its event
    deliverer._record(Attempt(delivery_id, hook["id"], 7, made, 4, hook["url"], "{}", ("whsec_AAAA",)), None,
                      "ConnectError")
    with unit_of_work(factory) as session:
        row = session.get(WebhookDeliveryRecord, delivery_id)
        assert row is not None and row.status == DeliveryStatus.FAILED.value and row.next_attempt_at is None
    assert deliverer.outcomes == {"delivered": 0, "retried": 4, "failed": 1}


def test_shutting_down_is_not_held_up_by_a_receiver_that_never_answers(tmp_path: Path) -> None:
    # The lifespan stops the deliverer before the control plane hands its floors over.
    settings = make_settings(tmp_path / "hang.db", webhook_hosts="127.0.0.1", webhook_poll_s=0.1,
                             webhook_timeout_s=30.0)
    with Receiver(delay_s=20.0) as receiver, TestClient(create_app(settings)) as client:
        client.post("/webhooks", json={"url": receiver.url}, headers=CAREGIVER)
        client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)  # an event: a delivery to make
        client.post("/chairs", json={"name": "c", "floorplan_id": 1, "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}},
                    headers=CAREGIVER)
        receiver.wait_for("the hanging request", lambda requests: requests, 10.0)
        began = time.monotonic()
        client.app.state.webhook_deliverer.stop()
        assert time.monotonic() - began < 3.0


def test_a_bad_webhook_hosts_entry_is_refused_at_start_naming_that_setting(tmp_path: Path) -> None:
    # WEBHOOK_HOSTS has BRIDGE_HOSTS' form and parser; its refusal named BRIDGE_HOSTS.
    with pytest.raises(ValueError, match=r"WEBHOOK_HOSTS entry 2 \('pager:99999'\)"):
        make_settings(tmp_path / "bad.db", webhook_hosts="127.0.0.1,pager:99999")
