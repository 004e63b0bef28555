"""Trips: pre-flight, running to success, telemetry, cancel, emergency stop and release, 409s and 422s."""

from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

from .conftest import CAREGIVER, TEST_CONTROL_HZ, TEST_TIME_SCALE, VIEWER, navigate, wait_for_trip
from .prometheus import sample

pytestmark = pytest.mark.postgres

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}


def test_trip_runs_to_success_and_the_pose_persists(client: TestClient, chair: dict[str, Any]) -> None:
    accepted = navigate(client, chair["id"], destination="dining ROOM")
    assert accepted["status"] == "queued"
    assert accepted["destination"] == {"name": "Dining room", "x": 6.0, "y": 0.0}
    trip_id = accepted["trip_id"]

    running = wait_for_trip(client, trip_id, {"running"} | FINAL)
    assert running["status"] == "running", running
    assert running["preflight"]["path_length"] > 6.0 and running["eta_s"] > 0
    busy = client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()
    assert busy["status"] == "busy" and busy["current_trip_id"] == trip_id

    # Progress moves while it runs.
    time.sleep(1.0)
    midway = client.get(f"/trips/{trip_id}", headers=VIEWER).json()
    assert midway["status"] == "running"
    assert 0 < midway["progress"] < 1 and 0 < midway["distance_remaining"] < running["distance_remaining"]
    assert midway["pose"]["x"] > 0

    done = wait_for_trip(client, trip_id, FINAL)
    assert done["status"] == "succeeded", done
    assert done["progress"] == 1.0 and done["distance_remaining"] == 0.0 and done["eta_s"] == 0.0
    assert math.hypot(done["pose"]["x"] - 6.0, done["pose"]["y"]) < 0.05
    assert done["started_at"] and done["finished_at"] and done["reason"] is None
    assert done["source"] == "adhoc" and done["routine_id"] is None
    assert done["tick_stats"]["ticks"] > 50

    idle = client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()
    assert idle["status"] == "idle" and idle["current_trip_id"] is None
    assert idle["pose"]["x"] == pytest.approx(done["pose"]["x"])

    # The next trip starts where the last one ended.
    back = navigate(client, chair["id"], x=0.0, y=-1.0)
    running_back = wait_for_trip(client, back["trip_id"], {"running"} | FINAL)
    assert running_back["start_pose"]["x"] == pytest.approx(done["pose"]["x"])
    assert running_back["destination"] == {"name": None, "x": 0.0, "y": -1.0}
    client.post(f"/trips/{back['trip_id']}/cancel", headers=CAREGIVER)


def test_telemetry_json_csv_and_every(client: TestClient, chair: dict[str, Any]) -> None:
    store = client.app.state.control_plane.store
    mark_running = store.mark_running
    writes: list[float] = []

    def timed_mark_running(*args: Any, **kwargs: Any) -> bool:
        began = time.monotonic()
        try:
            return bool(mark_running(*args, **kwargs))
        finally:
            writes.append(time.monotonic() - began)

    store.mark_running = timed_mark_running
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, trip_id, FINAL)
    telemetry = client.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()
    samples = telemetry["samples"]
    assert telemetry["trip_id"] == trip_id and telemetry["every"] == 1
    assert set(samples[0]) == {"t", "x", "y", "theta", "v_right", "v_left", "L", "L_dot", "waypoint", "phase"}
    assert {s["phase"] for s in samples} == {"driving"}
    assert [s["waypoint"] for s in samples] == sorted(s["waypoint"] for s in samples)
    # t counts from started_at, taken just before the start is written; the chair stands while it is written, and
    # the floor's first tick comes within one period after that.
    period = TEST_TIME_SCALE / TEST_CONTROL_HZ  # chair-clock s
    [write_s] = writes
    assert samples[0]["x"] == pytest.approx(0.0)
    assert 0.0 <= samples[0]["t"] <= write_s * TEST_TIME_SCALE + period + 0.05, (samples[0]["t"], write_s)
    assert [s["t"] for s in samples] == sorted(s["t"] for s in samples)
    assert samples[-1]["v_right"] == 0.0 and samples[-1]["v_left"] == 0.0
    assert all(abs(s["v_right"]) <= 5.0 + 1e-9 and abs(s["v_left"]) <= 5.0 + 1e-9 for s in samples)
    assert all(s["L_dot"] <= 1e-9 for s in samples)
    assert samples[-1]["L"] < samples[0]["L"]

    every = client.get(f"/trips/{trip_id}/telemetry", params={"every": 10}, headers=VIEWER).json()
    assert every["samples"] == samples[::10]

    response = client.get(f"/trips/{trip_id}/telemetry", headers={**VIEWER, "Accept": "text/csv"})
    assert response.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert len(rows) == len(samples)
    assert list(rows[0]) == ["t", "x", "y", "theta", "v_right", "v_left", "L", "L_dot", "waypoint", "phase"]
    assert float(rows[5]["x"]) == samples[5]["x"]

    assert client.get(f"/trips/{trip_id}/telemetry", params={"every": 0}, headers=VIEWER).status_code == 422
    assert client.get("/trips/999/telemetry", headers=VIEWER).status_code == 404


def test_preflight_failure_fails_the_trip_and_the_chair_never_moves(
    client: TestClient, make_chair: Callable[..., dict[str, Any]]
) -> None:
    chair = make_chair(x=6.0, y=0.0)
    trip_id = navigate(client, chair["id"], destination="Garden")["trip_id"]  # walled in
    trip = wait_for_trip(client, trip_id, FINAL)
    assert trip["status"] == "failed"
    assert trip["reason"].startswith("pre-flight rejected: destination enclosed"), trip["reason"]
    assert trip["preflight"]["status"] == "rejected"
    assert trip["started_at"] is None and trip["pose"] is None
    assert client.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"] == []
    after = client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()
    assert after["status"] == "idle" and after["pose"] == chair["pose"]


def test_cancel_stops_the_chair(client: TestClient, chair: dict[str, Any]) -> None:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, trip_id, {"running"})
    time.sleep(0.5)
    response = client.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)
    assert response.status_code == 200, response.text
    cancelled = response.json()
    assert cancelled["status"] == "cancelled" and cancelled["reason"] == "cancelled by a caregiver"
    assert 0 < cancelled["progress"] < 1 and cancelled["eta_s"] is None
    chair_now = client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()
    assert chair_now["status"] == "idle"
    assert chair_now["pose"] == cancelled["pose"]
    # It does not move after the cancel.
    time.sleep(0.3)
    assert client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()["pose"] == chair_now["pose"]
    assert client.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER).status_code == 409
    assert client.post("/trips/999/cancel", headers=CAREGIVER).status_code == 404


def test_emergency_stop_cancels_the_trip_until_release(client: TestClient, chair: dict[str, Any]) -> None:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, trip_id, {"running"})
    time.sleep(0.3)
    stopped = client.post(f"/chairs/{chair['id']}/stop", json={"reason": "rider unwell"}, headers=CAREGIVER)
    assert stopped.status_code == 200
    assert stopped.json()["status"] == "stopped" and stopped.json()["current_trip_id"] is None
    trip = client.get(f"/trips/{trip_id}", headers=VIEWER).json()
    assert trip["status"] == "cancelled" and trip["reason"] == "emergency stop: rider unwell"
    samples_then = len(client.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"])

    refused = client.post("/navigate", json={"chair_id": chair["id"], "destination": "Lounge"}, headers=CAREGIVER)
    assert refused.status_code == 409 and "stopped" in refused.json()["detail"]
    time.sleep(0.3)
    pose = client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()["pose"]
    assert pose == stopped.json()["pose"] == trip["pose"]
    assert len(client.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"]) == samples_then

    assert client.post(f"/chairs/{chair['id']}/release", headers=CAREGIVER).json()["status"] == "idle"
    again = navigate(client, chair["id"], destination="Lounge")["trip_id"]
    assert wait_for_trip(client, again, {"running"} | FINAL)["status"] == "running"
    client.post(f"/trips/{again}/cancel", headers=CAREGIVER)


def test_busy_chair_is_409(client: TestClient, chair: dict[str, Any]) -> None:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    response = client.post("/navigate", json={"chair_id": chair["id"], "destination": "Lounge"}, headers=CAREGIVER)
    assert response.status_code == 409
    assert f"busy on trip {trip_id}" in response.json()["detail"]
    client.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)


def test_plan_in_use_by_a_moving_chair_cannot_be_replaced(
    client: TestClient, plan_id: int, chair: dict[str, Any]
) -> None:
    from .conftest import corridor_plan

    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    assert client.put(f"/floorplans/{plan_id}", json=corridor_plan(), headers=CAREGIVER).status_code == 409
    client.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)
    assert client.put(f"/floorplans/{plan_id}", json=corridor_plan(), headers=CAREGIVER).status_code == 200


@pytest.mark.parametrize(
    ("body", "loc"),
    [
        ({"destination": "Kitchen"}, ["body", "destination"]),
        ({"x": 3.0, "y": 0.2}, ["body", "x"]),  # inside the armchair
        ({"x": 1.0}, ["body"]),
        ({"destination": "Lounge", "x": 1.0, "y": 1.0}, ["body"]),
        ({}, ["body"]),
        ({"destination": "Lounge", "speed": 3}, ["body", "speed"]),
    ],
)
def test_bad_navigate_requests_are_422(
    client: TestClient, chair: dict[str, Any], body: dict[str, Any], loc: list[Any]
) -> None:
    response = client.post("/navigate", json={"chair_id": chair["id"], **body}, headers=CAREGIVER)
    assert response.status_code == 422, response.text
    assert loc in [detail["loc"] for detail in response.json()["detail"]]
    assert client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()["status"] == "idle"
    assert client.get("/trips", headers=VIEWER).json()["total"] == 0


def test_unknown_destination_lists_the_known_ones(client: TestClient, chair: dict[str, Any]) -> None:
    response = client.post("/navigate", json={"chair_id": chair["id"], "destination": "Kitchen"}, headers=CAREGIVER)
    assert "Lounge" in response.json()["detail"][0]["msg"]


def test_unknown_chair_is_404(client: TestClient, plan_id: int) -> None:
    response = client.post("/navigate", json={"chair_id": 7, "destination": "Lounge"}, headers=CAREGIVER)
    assert response.status_code == 404
    assert client.get("/trips/7", headers=VIEWER).status_code == 404


def test_list_trips_filters_and_pages(client: TestClient, make_chair: Callable[..., dict[str, Any]]) -> None:
    first, second = make_chair(x=0.0, y=0.0), make_chair(x=6.0, y=1.5)  # clear of the Dining room's spot
    failed = navigate(client, second["id"], destination="Garden")["trip_id"]
    wait_for_trip(client, failed, FINAL)
    ids = []
    for _ in range(3):
        trip_id = navigate(client, first["id"], destination="Dining room")["trip_id"]
        wait_for_trip(client, trip_id, {"running"} | FINAL)
        client.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)
        ids.append(trip_id)

    page = client.get("/trips", headers=VIEWER).json()
    assert [t["id"] for t in page["items"]] == [*reversed(ids), failed] and page["total"] == 4
    page = client.get("/trips", params={"limit": 2, "offset": 1}, headers=VIEWER).json()
    assert [t["id"] for t in page["items"]] == [ids[1], ids[0]] and page["total"] == 4
    by_chair = client.get("/trips", params={"chair_id": second["id"]}, headers=VIEWER).json()
    assert [t["id"] for t in by_chair["items"]] == [failed]
    by_status = client.get("/trips", params={"status": "cancelled"}, headers=VIEWER).json()
    assert by_status["total"] == 3
    assert client.get("/trips", params={"routine_id": 1}, headers=VIEWER).json()["total"] == 0
    created = page["items"][0]["created_at"]
    assert client.get("/trips", params={"from": created}, headers=VIEWER).json()["total"] >= 2
    assert client.get("/trips", params={"to": "2000-01-01T00:00:00Z"}, headers=VIEWER).json()["total"] == 0
    assert client.get("/trips", params={"status": "flying"}, headers=VIEWER).status_code == 422
    assert client.get("/trips", params={"limit": 0}, headers=VIEWER).status_code == 422
    assert client.get("/trips", params={"from": "yesterday"}, headers=VIEWER).status_code == 422


def test_metrics_report_tick_lateness(client: TestClient, chair: dict[str, Any]) -> None:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, trip_id, {"running"})
    time.sleep(0.5)
    client.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)
    text = client.get("/metrics", headers=VIEWER).text
    ticks = sample(text, "wheelchair_nav_ticks_total")
    assert ticks > 10
    assert sample(text, "wheelchair_nav_tick_lateness_seconds_bucket", le="+Inf") == ticks
    assert sample(text, "wheelchair_nav_trips_finished_total", status="cancelled") == 1
    assert sample(text, "wheelchair_nav_telemetry_batches_total") >= 1
