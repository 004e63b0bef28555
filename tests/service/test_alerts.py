"""Alerts: each type raised by its cause happening on a real service (real SQLite, the control plane on a
thread of the test process, the alert monitor on its own thread), deduplicated, resolved when the cause
clears, acknowledged and escalated; the API's filters, pages and documented statuses."""

from __future__ import annotations

import datetime as dt
import math
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.alerts.monitor import AlertMonitor
from service.app import create_app
from service.settings import Settings

from .conftest import (
    CAREGIVER,
    VIEWER,
    corridor_plan,
    insert_trip,
    make_settings,
    navigate,
    run_sql,
    sqlite_only,
    wait_for_trip,
)
from .prometheus import sample
from .test_fleet_service import setup as two_rooms_setup

pytestmark = pytest.mark.postgres

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
#: The monitor looks this often in these tests (s).
POLL_S = 0.2


@pytest.fixture
def settings(database_path: Path) -> Settings:
    return make_settings(database_path, alert_poll_s=POLL_S)


def alerts(client: TestClient, query: str = "state=all") -> list[dict[str, Any]]:
    response = client.get(f"/alerts?{query}&limit=500", headers=VIEWER)
    assert response.status_code == 200, response.text
    return response.json()


def wait_for_alert(client: TestClient, match: Callable[[dict[str, Any]], bool], what: str,
                   timeout_s: float = 20.0) -> dict[str, Any]:
    """The first alert (any state) that `match`es; fail after `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while True:
        found = [alert for alert in alerts(client) if match(alert)]
        if found:
            return found[0]
        if time.monotonic() > deadline:
            raise AssertionError(f"no alert {what} after {timeout_s} s: {alerts(client)}")
        time.sleep(0.05)


def wait_for_resolution(client: TestClient, alert_id: int, timeout_s: float = 20.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        alert = client.get(f"/alerts/{alert_id}", headers=VIEWER).json()
        if alert["state"] == "resolved":
            return alert
        if time.monotonic() > deadline:
            raise AssertionError(f"alert {alert_id} not resolved after {timeout_s} s: {alert}")
        time.sleep(0.05)


def of_type(kind: str, **fields: Any) -> Callable[[dict[str, Any]], bool]:
    return lambda alert: alert["type"] == kind and all(alert[key] == value for key, value in fields.items())


def events(settings: Settings, alert_id: int) -> list[str]:
    """The event log's entries for the alert, in order."""
    from sqlalchemy import create_engine, text

    engine = create_engine(settings.database_url)
    try:
        with engine.connect() as connection:
            rows = connection.execute(text("SELECT type FROM events WHERE alert_id = :id ORDER BY id"),
                                      {"id": alert_id})
            return [row[0] for row in rows]
    finally:
        engine.dispose()


def named_chair(client: TestClient, plan_id: int, name: str, x: float, y: float, theta: float = 0.0
                ) -> dict[str, Any]:
    response = client.post("/chairs", json={"name": name, "floorplan_id": plan_id,
                                            "pose": {"x": x, "y": y, "theta": theta}}, headers=CAREGIVER)
    assert response.status_code == 201, response.text
    return response.json()


# ----- trips ----------------------------------------------------------------------------------------------


def test_a_trip_to_the_enclosed_garden_warns_that_the_chair_did_not_set_off(client: TestClient,
                                                                            plan_id: int) -> None:
    rose = named_chair(client, plan_id, "Rose", 0.0, 0.0)
    trip = wait_for_trip(client, navigate(client, rose["id"], destination="Garden")["trip_id"], {"failed"})
    alert = wait_for_alert(client, of_type("trip_failed", trip_id=trip["id"]), "for the failed pre-flight")
    # The chair never moved and stands where it stood, at rest: a warning, not a rider stranded in a corridor.
    assert alert["severity"] == "warning" and alert["state"] == "open"
    assert alert["chair_id"] == rose["id"] and alert["floorplan_id"] == plan_id
    assert alert["title"] == "Chair 'Rose' did not set off for Garden"
    assert "at Lounge on 'Test corridor'" in alert["message"] and "destination enclosed" in alert["message"]
    assert alert["details"]["moved"] is False and alert["details"]["trip_status"] == "failed"
    # Sent on elsewhere: the cause is over.
    navigate(client, rose["id"], destination="Dining room")
    resolved = wait_for_resolution(client, alert["id"])
    assert resolved["resolution"] == "chair 'Rose' was sent on another trip"
    assert events(client.app.state.settings, alert["id"]) == ["alert.raised", "alert.resolved"]  # type: ignore[attr-defined]


def test_a_trip_cut_short_while_no_monitor_ran_is_critical_when_the_chair_stands_off_a_spot(
        settings: Settings, client: TestClient, plan_id: int) -> None:
    rose = named_chair(client, plan_id, "Rose", 0.0, 0.0)
    trip_id = navigate(client, rose["id"], destination="Dining room")["trip_id"]
    deadline = time.monotonic() + 20
    while client.get(f"/trips/{trip_id}", headers=VIEWER).json()["pose"] is None or \
            client.get(f"/chairs/{rose['id']}", headers=VIEWER).json()["pose"]["x"] < 1.5:
        assert time.monotonic() < deadline, "the chair did not get going"
        time.sleep(0.02)
    client.__exit__(None, None, None)  # the service stops under the moving chair (its monitor first)

    with TestClient(create_app(settings)) as again:
        trip = again.get(f"/trips/{trip_id}", headers=VIEWER).json()
        assert trip["status"] == "interrupted", trip
        alert = wait_for_alert(again, of_type("trip_interrupted", trip_id=trip_id), "for the interrupted trip")
        assert alert["severity"] == "critical", alert
        assert alert["title"].startswith("Chair 'Rose' stopped on 'Test corridor', "), alert["title"]
        assert "Someone must go to it" in alert["message"] and "release the chair" in alert["message"]
        assert alert["details"]["chair_status"] == "stopped" and alert["details"]["moved"] is True
        assert alert["occurred_at"] < alert["raised_at"]  # it ended while no monitor ran
        assert again.post(f"/chairs/{rose['id']}/release", headers=CAREGIVER).status_code == 200
        assert wait_for_resolution(again, alert["id"])["resolution"] == "chair 'Rose' was released"


@pytest.fixture
def traffic_settings(database_path: Path) -> Settings:
    # Traffic waits of 20 chair-seconds (2 s of wall time at the tests' time scale of 10); waiting alerts after
    # 0.6 s without advancing.
    return make_settings(database_path, alert_poll_s=POLL_S, traffic_wait_s=20.0, alert_wait_s=0.6)


def test_a_chair_kept_waiting_raises_waiting_then_its_timed_out_trip_is_critical(
        traffic_settings: Settings) -> None:
    with TestClient(create_app(traffic_settings)) as client:
        # Chair 1 stands in the only door, its own trip queued for the West room's one spot, which chair 3
        # stands on; chair 2 drives to the door and waits for chair 1 until the traffic wait limit.
        _, (in_door, sent, _on_spot) = two_rooms_setup(client, [(7.0, 4.0, 0.0), (11.0, 4.0, math.pi),
                                                               (2.5, 4.0, 0.0)])
        queued = navigate(client, in_door["id"], destination="West room", wait=True)["trip_id"]
        trip_id = navigate(client, sent["id"], x=3.0, y=6.5)["trip_id"]
        waiting = wait_for_alert(client, of_type("chair_waiting", trip_id=trip_id), "for the chair at the door")
        assert waiting["severity"] == "warning" and waiting["chair_id"] == sent["id"]
        assert waiting["title"].startswith("Chair 'chair-2' has been waiting for "), waiting["title"]
        assert f"waiting for chair {in_door['id']}" in waiting["details"]["waiting_for"], waiting
        assert "on 'Two rooms'" in waiting["message"]
        # The queued trip waits for its spot, without moving at all: a waiting alert too.
        spot = wait_for_alert(client, of_type("chair_waiting", trip_id=queued), "for the queued trip")
        assert "waiting for a free spot at West room" in spot["message"]

        trip = wait_for_trip(client, trip_id, FINAL, timeout_s=60)
        assert trip["status"] == "failed" and "traffic wait limit" in trip["reason"], trip
        assert wait_for_resolution(client, waiting["id"])["resolution"] == "the trip ended (failed)"
        timed_out = wait_for_alert(client, of_type("trip_timed_out", trip_id=trip_id), "for the timed-out trip")
        # It gave up by the door, in the middle of the floor: someone must go to it.
        assert timed_out["severity"] == "critical", timed_out
        assert timed_out["title"].startswith("Chair 'chair-2' stopped on 'Two rooms', "), timed_out["title"]
        assert "waited too long for other chairs" in timed_out["message"]

        assert client.post(f"/trips/{queued}/cancel", headers=CAREGIVER).status_code == 200
        assert wait_for_resolution(client, spot["id"])["resolution"] == "the trip ended (cancelled)"


OTHER_NODE = "other-node:4242:abcd1234"


def _lease(settings: Settings, plan_id: int, holder: str, renewed: dt.datetime, lease_s: float) -> None:
    """A floor lease row as another process leaves it (naive UTC, as the service stores times)."""
    naive = renewed.astimezone(dt.UTC).replace(tzinfo=None)
    run_sql(settings, "DELETE FROM floor_leases WHERE floorplan_id = :f", {"f": plan_id})
    run_sql(settings, "INSERT INTO floor_leases (floorplan_id, holder, acquired_at, renewed_at, expires_at, handovers)"
            " VALUES (:f, :h, :r, :r, :e, 0)",
            {"f": plan_id, "h": holder, "r": naive, "e": naive + dt.timedelta(seconds=lease_s)})


def test_a_chair_inching_on_does_not_raise_waiting_one_that_stops_does(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "inch.db", alert_poll_s=POLL_S, alert_wait_s=1.0)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        chair = named_chair(client, plan_id, "Rose", 0.0, 1.6)
        # A trip another process drives (its floor's live owner): it writes the trip's progress as its chair
        # inches through a door, 0.15 m every 0.4 s, saying all along what it waits for.
        _lease(settings, plan_id, OTHER_NODE, dt.datetime.now(dt.UTC), 3600.0)
        insert_trip(settings, chair["id"], plan_id, "running", OTHER_NODE, dt.datetime.now(dt.UTC))
        trip_id = run_sql(settings, "SELECT max(id) FROM trips")
        to_go = 6.0
        for _ in range(10):  # 4 s, four times ALERT_WAIT_S
            run_sql(settings, "UPDATE trips SET waiting_for = 'following chair 9 through the door', "
                    "distance_remaining = :d WHERE id = :id", {"d": to_go, "id": trip_id})
            to_go -= 0.15
            time.sleep(0.4)
        assert not [a for a in alerts(client) if a["type"] == "chair_waiting"], alerts(client)
        # Now it stands still: after ALERT_WAIT_S it is waiting.
        alert = wait_for_alert(client, of_type("chair_waiting", trip_id=trip_id), "for the chair standing still")
        assert alert["details"]["waiting_for"] == "following chair 9 through the door"
        assert len([a for a in alerts(client) if a["type"] == "chair_waiting"]) == 1
        run_sql(settings, "UPDATE trips SET distance_remaining = :d WHERE id = :id", {"d": to_go - 0.2, "id": trip_id})
        assert wait_for_resolution(client, alert["id"])["resolution"] == "the chair moved on"


# ----- emergency stops, dedup, escalation, acknowledgement ---------------------------------------------------


def _stopped_on_a_trip(client: TestClient, chair: dict[str, Any]) -> tuple[int, dict[str, Any]]:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, trip_id, {"running"})
    stopped = client.post(f"/chairs/{chair['id']}/stop", json={"reason": "rider unwell"}, headers=CAREGIVER)
    assert stopped.status_code == 200, stopped.text
    alert = wait_for_alert(client, of_type("emergency_stop", chair_id=chair["id"]), "for the emergency stop")
    return trip_id, alert


def test_an_emergency_stop_is_critical_and_resolved_when_the_chair_is_released(client: TestClient,
                                                                              plan_id: int) -> None:
    rose = named_chair(client, plan_id, "Rose", 0.0, 0.0)
    trip_id, alert = _stopped_on_a_trip(client, rose)
    assert alert["severity"] == "critical" and alert["trip_id"] == trip_id and alert["floorplan_id"] == plan_id
    assert alert["title"] == "Chair 'Rose' was emergency-stopped"
    assert "on 'Test corridor'" in alert["message"] and "(reason given: rider unwell)" in alert["message"]
    assert "release the chair" in alert["message"]
    # The trip it cancelled raises no alert of its own: the stop's is the one to act on.
    time.sleep(5 * POLL_S)
    assert [a["type"] for a in alerts(client)] == ["emergency_stop"]
    metrics = client.get("/metrics", headers=VIEWER).text
    assert sample(metrics, "wheelchair_nav_alerts_open", severity="critical", state="open") == 1
    assert client.post(f"/chairs/{rose['id']}/release", headers=CAREGIVER).status_code == 200
    assert wait_for_resolution(client, alert["id"])["resolution"] == "chair 'Rose' was released"
    time.sleep(3 * POLL_S)
    assert sample(client.get("/metrics", headers=VIEWER).text, "wheelchair_nav_alerts_open", severity="critical",
                  state="open") == 0
    # Stopped again after its release: a new alert for the new stop.
    client.post(f"/chairs/{rose['id']}/stop", headers=CAREGIVER)
    again = wait_for_alert(client, lambda a: a["type"] == "emergency_stop" and a["id"] != alert["id"], "again")
    assert again["trip_id"] is None and again["state"] == "open"


def test_an_emergency_stop_is_raised_when_the_event_log_moves_not_a_full_period_later(tmp_path: Path) -> None:
    # A full look only every 30 s: the alert comes from the look the stop's event sets off.
    settings = make_settings(tmp_path / "prompt.db", alert_poll_s=30.0)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        rose = named_chair(client, plan_id, "Rose", 0.0, 0.0)
        time.sleep(1.0)  # the looks the chair's own events set off are over
        monitor: AlertMonitor = client.app.state.alert_monitor  # type: ignore[attr-defined]
        looks_before = monitor.looks_total
        stopped_at = time.monotonic()
        assert client.post(f"/chairs/{rose['id']}/stop", headers=CAREGIVER).status_code == 200
        wait_for_alert(client, of_type("emergency_stop", chair_id=rose["id"]), "for the stop", timeout_s=25.0)
        took = time.monotonic() - stopped_at
        assert took < settings.alert_poll_s / 2, f"raised {took:.1f} s after the stop: the full period's look"
        # Nothing moved the log since: no look but the full one (here none, within a second).
        looks = monitor.looks_total
        time.sleep(1.0)
        assert monitor.looks_total - looks <= 1 and looks > looks_before


def test_one_alert_per_cause_however_many_looks_and_monitors(client: TestClient, plan_id: int,
                                                            settings: Settings) -> None:
    rose = named_chair(client, plan_id, "Rose", 0.0, 0.0)
    _, alert = _stopped_on_a_trip(client, rose)
    monitor: AlertMonitor = client.app.state.alert_monitor  # type: ignore[attr-defined]
    # A second service process's monitor on the same database, both looking as fast as they can at once.
    other = AlertMonitor(settings, client.app.state.control_plane)  # type: ignore[attr-defined]
    try:
        def looks(each: AlertMonitor) -> None:
            for _ in range(25):
                each.look()

        threads = [threading.Thread(target=looks, args=(each,)) for each in (monitor, other, other)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(60)
    finally:
        other.stop()
    assert [a["id"] for a in alerts(client)] == [alert["id"]]
    assert events(settings, alert["id"]) == ["alert.raised"]
    assert run_sql(settings, "SELECT count(*) FROM alerts WHERE cause = :c", {"c": alert["cause"]}) == 1


def test_a_critical_alert_nobody_acknowledges_is_escalated_once(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "escalate.db", alert_poll_s=POLL_S, alert_escalate_s=2.0)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        rose = named_chair(client, plan_id, "Rose", 0.0, 0.0)
        iris = named_chair(client, plan_id, "Iris", 0.0, 1.6)
        client.post(f"/chairs/{rose['id']}/stop", headers=CAREGIVER)
        client.post(f"/chairs/{iris['id']}/stop", headers=CAREGIVER)
        left = wait_for_alert(client, of_type("emergency_stop", chair_id=rose["id"]), "for Rose")
        seen = wait_for_alert(client, of_type("emergency_stop", chair_id=iris["id"]), "for Iris")
        assert client.post(f"/alerts/{seen['id']}/acknowledge", headers=CAREGIVER).status_code == 200
        deadline = time.monotonic() + 10
        while not client.get(f"/alerts/{left['id']}", headers=VIEWER).json()["escalated"]:
            assert time.monotonic() < deadline, "not escalated"
            time.sleep(0.05)
        escalated = client.get(f"/alerts/{left['id']}", headers=VIEWER).json()
        assert escalated["state"] == "open" and escalated["escalated_at"] is not None
        time.sleep(5 * POLL_S)
        assert events(settings, left["id"]) == ["alert.raised", "alert.escalated"]
        # Acknowledged in time: never escalated.
        assert client.get(f"/alerts/{seen['id']}", headers=VIEWER).json()["escalated"] is False
        assert events(settings, seen["id"]) == ["alert.raised", "alert.acknowledged"]
        assert sample(client.get("/metrics", headers=VIEWER).text, "wheelchair_nav_alerts_escalated") == 1


def test_acknowledging_an_alert(client: TestClient, plan_id: int, settings: Settings) -> None:
    rose = named_chair(client, plan_id, "Rose", 0.0, 0.0)
    client.post(f"/chairs/{rose['id']}/stop", headers=CAREGIVER)
    alert = wait_for_alert(client, of_type("emergency_stop"), "for the stop")
    path = f"/alerts/{alert['id']}/acknowledge"
    assert client.post(path, headers=VIEWER).status_code == 403
    assert client.post(path).status_code == 401
    assert client.post("/alerts/999999/acknowledge", headers=CAREGIVER).status_code == 404
    assert client.get("/alerts/999999", headers=VIEWER).status_code == 404
    too_long = client.post(path, json={"note": "x" * 501}, headers=CAREGIVER)
    assert too_long.status_code == 422 and too_long.json()["detail"][0]["loc"] == ["body", "note"]
    extra = client.post(path, json={"note": "ok", "by": "Ann"}, headers=CAREGIVER)
    assert extra.status_code == 422 and extra.json()["detail"][0]["loc"] == ["body", "by"]
    assert client.post(path, json={"note": "bad\x07bell"}, headers=CAREGIVER).status_code == 422

    done = client.post(path, json={"note": "Ann is with the rider"}, headers=CAREGIVER)
    assert done.status_code == 200, done.text
    body = done.json()
    assert body["state"] == "acknowledged" and body["acknowledged_by"] == "caregiver"
    assert body["acknowledgement_note"] == "Ann is with the rider" and body["acknowledged_at"] is not None
    # Twice: the first acknowledgement stands, nothing else is recorded.
    twice = client.post(path, headers=CAREGIVER)
    assert twice.status_code == 200 and twice.json() == body
    assert events(settings, alert["id"]) == ["alert.raised", "alert.acknowledged"]
    assert [a["id"] for a in alerts(client, "state=acknowledged")] == [alert["id"]]
    assert alerts(client, "state=open") == []  # the default list is what nobody has taken on yet
    assert client.get("/alerts", headers=VIEWER).json() == []

    # A resolved alert can still be acknowledged.
    client.post(f"/chairs/{rose['id']}/release", headers=CAREGIVER)
    wait_for_resolution(client, alert["id"])
    client.post(f"/chairs/{rose['id']}/stop", headers=CAREGIVER)
    second = wait_for_alert(client, lambda a: a["type"] == "emergency_stop" and a["id"] != alert["id"], "again")
    client.post(f"/chairs/{rose['id']}/release", headers=CAREGIVER)
    wait_for_resolution(client, second["id"])
    late = client.post(f"/alerts/{second['id']}/acknowledge", json={}, headers=CAREGIVER)
    assert late.status_code == 200 and late.json()["state"] == "resolved"
    assert late.json()["acknowledged_at"] is not None and late.json()["acknowledgement_note"] is None


# ----- the list: filters, pages, the description ---------------------------------------------------------------


def test_alerts_are_filtered_and_paginated(client: TestClient, plan_id: int) -> None:
    other_plan = client.post("/floorplans", json=corridor_plan("Upstairs"), headers=CAREGIVER).json()["id"]
    places = [(0.0, 0.0), (0.0, 1.6), (1.5, -1.6)]
    chairs = [named_chair(client, plan_id, f"Chair {k}", x, y) for k, (x, y) in enumerate(places)]
    upstairs = named_chair(client, other_plan, "Iris", 0.0, 0.0)
    for chair in [*chairs, upstairs]:  # warnings: none of them sets off (one at a time: the Garden has one spot)
        wait_for_trip(client, navigate(client, chair["id"], destination="Garden")["trip_id"], {"failed"})
    client.post(f"/chairs/{chairs[0]['id']}/stop", headers=CAREGIVER)  # and a critical one
    deadline = time.monotonic() + 20
    while len(alerts(client)) < 5:
        assert time.monotonic() < deadline, alerts(client)
        time.sleep(0.05)

    page = client.get("/alerts?limit=2", headers=VIEWER)
    assert page.status_code == 200 and page.headers["x-total-count"] == "5" and len(page.json()) == 2
    rest = client.get("/alerts?limit=2&offset=2", headers=VIEWER).json()
    last = client.get("/alerts?limit=2&offset=4", headers=VIEWER).json()
    ids = [a["id"] for a in page.json() + rest + last]
    assert len(set(ids)) == 5 and ids == sorted(ids, reverse=True)  # newest first, no overlap
    critical = alerts(client, "severity=critical")
    assert [(a["type"], a["chair_id"]) for a in critical] == [("emergency_stop", chairs[0]["id"])]
    assert {a["chair_id"] for a in alerts(client, f"chair_id={chairs[0]['id']}")} == {chairs[0]["id"]}
    assert len(alerts(client, f"chair_id={chairs[0]['id']}")) == 2
    assert [a["chair_id"] for a in alerts(client, f"floorplan_id={other_plan}")] == [upstairs["id"]]
    assert len(alerts(client, "type=trip_failed")) == 4
    assert alerts(client, "state=resolved") == [] and len(alerts(client, "state=unresolved")) == 5
    for bad, field in (("state=closed", "state"), ("severity=high", "severity"), ("limit=0", "limit"),
                       ("limit=501", "limit"), ("offset=-1", "offset"), ("chair_id=0", "chair_id"),
                       (f"floorplan_id={2**63}", "floorplan_id"), ("type=fire", "type")):
        refused = client.get(f"/alerts?{bad}", headers=VIEWER)
        assert refused.status_code == 422 and refused.json()["detail"][0]["loc"] == ["query", field], bad
    assert client.get(f"/alerts/{2**63}", headers=VIEWER).status_code == 422


def test_the_description_documents_every_status_of_the_alert_routes(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    listing = spec["paths"]["/alerts"]["get"]["responses"]
    assert {"200", "401", "422", "503"} <= set(listing) and "X-Total-Count" in listing["200"]["headers"]
    assert {"200", "401", "404", "422", "503"} <= set(spec["paths"]["/alerts/{alert_id}"]["get"]["responses"])
    ack = spec["paths"]["/alerts/{alert_id}/acknowledge"]["post"]
    assert {"200", "401", "403", "404", "413", "422", "503"} <= set(ack["responses"])
    assert ack["requestBody"].get("required") is not True  # the note is optional
    schema = spec["components"]["schemas"]["AlertRead"]["properties"]
    assert {"id", "type", "severity", "state", "title", "message", "chair_id", "trip_id", "routine_id",
            "floorplan_id", "raised_at", "acknowledged_at", "acknowledged_by", "resolved_at", "resolution",
            "escalated"} <= set(schema)


# ----- routines ---------------------------------------------------------------------------------------------


@pytest.fixture
def routine_client(database_path: Path) -> Iterator[TestClient]:
    settings = make_settings(database_path, alert_poll_s=POLL_S, routine_grace_s=1.0, routine_retry_s=0.2,
                             scheduler_poll_s=0.2)
    with TestClient(create_app(settings)) as client:
        yield client


def _routine_in(client: TestClient, chair_id: int, seconds: float) -> int:
    at = (dt.datetime.now(dt.UTC) + dt.timedelta(seconds=seconds)).isoformat()
    created = client.post("/routines", json={"chair_id": chair_id, "destination": "Dining room", "mode": "depart_at",
                                             "schedule": {"at": at}, "label": "Lunch", "force": True},
                          headers=CAREGIVER)
    assert created.status_code == 201, created.text
    return created.json()["id"]


def test_a_routine_missed_because_its_chair_was_busy_warns_until_the_routine_is_deleted(
        routine_client: TestClient) -> None:
    client = routine_client
    plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
    rose = named_chair(client, plan_id, "Rose", 0.0, 1.6)
    named_chair(client, plan_id, "Iris", 6.0, 0.0)  # on the dining room's one spot
    # Rose is busy all along: her trip queues for the spot Iris stands on.
    busy = navigate(client, rose["id"], destination="Dining room", wait=True)["trip_id"]
    routine_id = _routine_in(client, rose["id"], 2.0)
    alert = wait_for_alert(client, of_type("routine_missed", routine_id=routine_id), "for the missed routine",
                           timeout_s=30)
    assert alert["severity"] == "warning" and alert["chair_id"] == rose["id"]
    assert alert["title"] == "Routine 'Lunch' did not run"
    assert "chair 'Rose' to Dining room" in alert["message"] and "on 'Test corridor'" in alert["message"]
    assert alert["details"]["reason"] == "chair busy"
    client.post(f"/trips/{busy}/cancel", headers=CAREGIVER)
    assert client.delete(f"/routines/{routine_id}", headers=CAREGIVER).status_code == 204
    assert wait_for_resolution(client, alert["id"])["resolution"] == "the routine was deleted"


def test_a_routine_refused_at_firing_warns(routine_client: TestClient) -> None:
    client = routine_client
    settings: Settings = client.app.state.settings  # type: ignore[attr-defined]
    plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
    rose = named_chair(client, plan_id, "Rose", 0.0, 1.6)
    routine_id = _routine_in(client, rose["id"], 2.0)
    # Its destination is gone from the floor by the time it fires (a routine stored before its plan changed).
    run_sql(settings, "UPDATE routines SET destination = 'Old wing' WHERE id = :id", {"id": routine_id})
    alert = wait_for_alert(client, of_type("routine_refused", routine_id=routine_id), "for the refused routine",
                           timeout_s=30)
    assert alert["severity"] == "warning" and alert["title"] == "Routine 'Lunch' could not be started"
    assert "Old wing" in alert["message"] and "Check the routine" in alert["message"]
    assert alert["details"]["reason"] == "cannot run"


# ----- floors, the database -----------------------------------------------------------------------------------


def test_a_floor_whose_owner_is_gone_and_not_taken_over_is_critical(tmp_path: Path) -> None:
    lease_s = 1.0
    settings = make_settings(tmp_path / "floors.db", alert_poll_s=POLL_S, floor_lease_s=lease_s)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        rose = named_chair(client, plan_id, "Rose", 0.0, 1.6)
        # This process stops taking floors (as if it were one that cannot); the floor's owner, another node,
        # died an hour ago in the middle of Rose's trip.
        client.app.state.control_plane.ownership.stop()  # type: ignore[attr-defined]
        an_hour_ago = dt.datetime.now(dt.UTC) - dt.timedelta(hours=1)
        _lease(settings, plan_id, OTHER_NODE, an_hour_ago, lease_s)
        insert_trip(settings, rose["id"], plan_id, "running", OTHER_NODE, an_hour_ago)
        alert = wait_for_alert(client, of_type("floor_unowned", floorplan_id=plan_id), "for the floor")
        assert alert["severity"] == "critical" and alert["title"] == "Nobody is driving floor 'Test corridor'"
        assert OTHER_NODE in alert["message"] and "1 trip there" in alert["message"]
        assert alert["details"]["holder"] == OTHER_NODE
        # Another process takes the floor.
        _lease(settings, plan_id, "third-node:7:feedbeef", dt.datetime.now(dt.UTC), 3600.0)
        resolved = wait_for_resolution(client, alert["id"])
        assert resolved["resolution"] == "the service process third-node:7:feedbeef drives the floor again"


@sqlite_only
def test_database_writes_failing_is_critical_and_resolved_when_they_succeed(tmp_path: Path) -> None:
    database = tmp_path / "full.sqlite"
    settings = make_settings(database, alert_poll_s=POLL_S, sqlite_max_mb=0.5, alert_write_failure_s=1.0)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        rose = named_chair(client, plan_id, "Rose", 0.0, 0.0)
        trip_id = navigate(client, rose["id"], destination="Dining room")["trip_id"]
        wait_for_trip(client, trip_id, {"running"})
        with sqlite3.connect(database) as db:  # the disk fills up (from outside: the service keeps its cap)
            db.execute("PRAGMA max_page_count = 2147483646")
            db.execute("CREATE TABLE ballast (x BLOB)")
            db.execute("INSERT INTO ballast VALUES (zeroblob(600000))")
        deadline = time.monotonic() + 20
        while client.get("/readyz", headers=VIEWER).status_code == 200:
            assert time.monotonic() < deadline, "writes never failed"
            time.sleep(0.1)
        time.sleep(3.0)  # past ALERT_WRITE_FAILURE_S
        with sqlite3.connect(database) as db:
            db.execute("DROP TABLE ballast")
        alert = wait_for_alert(client, of_type("database_writes_failing"), "for the failing writes", timeout_s=30)
        assert alert["severity"] == "critical" and alert["title"] == "The service cannot save to its database"
        assert "full" in alert["message"], alert["message"]
        resolved = wait_for_resolution(client, alert["id"], timeout_s=30)
        assert resolved["resolution"].startswith("database writes succeed again"), resolved
        assert dt.datetime.fromisoformat(resolved["occurred_at"]) < dt.datetime.fromisoformat(resolved["resolved_at"])


# ----- a bridged chair's link ---------------------------------------------------------------------------------


def test_a_bridged_chair_losing_its_link_raises_link_lost_and_a_critical_trip_alert(tmp_path: Path) -> None:
    from .chair_sim_process import ChairSimProcess
    from .test_bridge_live import ETA, ROOM, START

    # Real time (a bridged chair's clock is the wall's); the floor's owner publishes the links every 0.5 s.
    settings = make_settings(tmp_path / "link.db", alert_poll_s=POLL_S, time_scale=1.0, link_timeout_s=0.5,
                             floor_lease_s=2.0)
    # The link drops 4 s into the chair's motion (about a metre on), for 3 s.
    sim = ChairSimProcess.for_centre_point(tmp_path / "sim.jsonl", START, ETA, "--disconnect-after", "4",
                                           "--down-for", "3", "--faults-from-motion").start()
    try:
        with TestClient(create_app(settings)) as client:
            plan_id = client.post("/floorplans", json=ROOM, headers=CAREGIVER).json()["id"]
            created = client.post("/chairs", json={
                "name": "Rose", "floorplan_id": plan_id, "driver": "rosbridge", "bridge": {"url": sim.url},
                "pose": dict(zip(("x", "y", "theta"), START, strict=True))}, headers=CAREGIVER)
            assert created.status_code == 201, created.text
            rose = created.json()["id"]
            trip = wait_for_trip(client, navigate(client, rose, destination="window")["trip_id"], FINAL, timeout_s=60)
            assert trip["status"] == "failed" and trip["reason"].startswith("lost contact"), trip

            lost = wait_for_alert(client, of_type("link_lost", chair_id=rose), "for the lost link")
            assert lost["severity"] == "warning" and lost["title"] == "Lost contact with chair 'Rose'"
            assert "on 'bridge test room'" in lost["message"] and "go to it" in lost["message"]
            failed = wait_for_alert(client, of_type("trip_failed", trip_id=trip["id"]), "for the failed trip")
            assert failed["severity"] == "critical", failed  # stopped a metre out into the room, rider in it
            assert failed["title"].startswith("Chair 'Rose' stopped on 'bridge test room', "), failed["title"]
            assert "lost contact with it" in failed["message"] and "Someone must go to it" in failed["message"]
            # The link comes back by itself: that alert resolves; the rider still needs a caregiver.
            restored = wait_for_resolution(client, lost["id"], timeout_s=40)
            assert restored["resolution"] == "contact with chair 'Rose' was restored"
            assert client.get(f"/alerts/{failed['id']}", headers=VIEWER).json()["state"] == "open"
            released = client.post(f"/chairs/{rose}/release", headers=CAREGIVER)
            assert released.status_code == 200, released.text
            assert wait_for_resolution(client, failed["id"])["resolution"] == "chair 'Rose' was released"
    finally:
        sim.kill()


def test_a_stalled_trip_ended_by_another_process_is_critical(client: TestClient, plan_id: int,
                                                             settings: Settings) -> None:
    # The planner's live stalls are rare by design (routes keep clear of local minima; a chair in the way is
    # waited for, then timed out): here the floor's owner, another process, ended a trip so, and stored it
    # as its control plane does — the trip failed "blocked: stalled ...", the chair idle where it stopped.
    rose = named_chair(client, plan_id, "Rose", 0.0, 1.6)
    started = dt.datetime.now(dt.UTC) - dt.timedelta(seconds=30)
    insert_trip(settings, rose["id"], plan_id, "running", OTHER_NODE, started)
    trip_id = run_sql(settings, "SELECT max(id) FROM trips")
    now = dt.datetime.now(dt.UTC).replace(tzinfo=None)
    run_sql(settings, "UPDATE trips SET status = 'failed', reason = 'blocked: stalled at (0, 1.6): no progress for "
            "20 s', started_at = :s, finished_at = :f, destination_name = 'Dining room' WHERE id = :id",
            {"s": started.replace(tzinfo=None), "f": now, "id": trip_id})
    run_sql(settings, "UPDATE chairs SET status = 'idle' WHERE id = :id", {"id": rose["id"]})
    alert = wait_for_alert(client, of_type("trip_stalled", trip_id=trip_id), "for the stalled trip")
    assert alert["severity"] == "critical" and alert["title"] == "Chair 'Rose' stopped on 'Test corridor', 1.6 m " \
        "from Lounge"
    assert "it got stuck and could not find a way on" in alert["message"]
    assert "on its way to Dining room" in alert["message"] and "release" not in alert["message"]
    # Sent on: resolved (there is nothing to release: the chair is idle).
    navigate(client, rose["id"], destination="Lounge")
    assert wait_for_resolution(client, alert["id"])["resolution"] == "chair 'Rose' was sent on another trip"
