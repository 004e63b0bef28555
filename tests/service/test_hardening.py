"""Regression tests for issue 11's cases: bounded inputs, clear 4xx answers, nothing stored that should not be.

Each case here once crashed, exhausted or confused the service (a 500, a process growing to 11 GB, a 5 MB
echo, a trip routed 41 m out of the building); each must now be a 4xx naming the field, and leave the
stored data as it was.
"""

from __future__ import annotations

import json
from typing import Any

import pytest
from fastapi.testclient import TestClient

from floorplans import limits
from tests.service.conftest import CAREGIVER, CHAIR_PROFILE, corridor_plan

HUGE_ID = 2**63  # one past SQLite's and PostgreSQL's BIGINT


def _locations(response: Any) -> list[list[Any]]:
    return [entry["loc"] for entry in response.json()["detail"]]


@pytest.mark.parametrize("method, path", [
    ("GET", f"/trips/{HUGE_ID}"),
    ("GET", f"/chairs/{HUGE_ID}"),
    ("POST", f"/chairs/{HUGE_ID}/stop"),
    ("POST", f"/chairs/{HUGE_ID}/release"),
    ("GET", f"/floorplans/{HUGE_ID}"),
    ("GET", f"/floorplans/{HUGE_ID}/live"),
    ("GET", f"/trips/{HUGE_ID}/telemetry"),
    ("GET", f"/trips/{HUGE_ID}/report.svg"),
    ("GET", f"/trips?chair_id={HUGE_ID}"),
    ("GET", f"/trips?offset={HUGE_ID}"),
])
def test_ids_beyond_bigint_are_refused_not_overflowed(client: TestClient, method: str, path: str) -> None:
    response = client.request(method, path, headers=CAREGIVER)
    assert response.status_code in (404, 422), response.text
    if response.status_code == 422:
        assert any(loc[0] in ("path", "query") for loc in _locations(response))


def test_navigate_with_a_huge_chair_id_is_422(client: TestClient, chair: dict[str, Any]) -> None:
    response = client.post("/navigate", json={"chair_id": HUGE_ID, "destination": "Lounge"}, headers=CAREGIVER)
    assert response.status_code == 422
    assert ["body", "chair_id"] in _locations(response)


@pytest.mark.parametrize("target, field", [
    ({"x": 1e308, "y": 1e308}, "x"),
    ({"x": -5.0, "y": -3.0}, "x"),
    ({"x": 3.0, "y": 50.0}, "y"),
    ({"x": 50.0, "y": 50.0}, "x"),
])
def test_targets_off_the_floor_are_refused(client: TestClient, chair: dict[str, Any], target: dict[str, float],
                                           field: str) -> None:
    response = client.post("/navigate", json={"chair_id": chair["id"], **target}, headers=CAREGIVER)
    assert response.status_code == 422, response.text
    assert ["body", field] in _locations(response)
    # Nothing was queued: the chair is still idle and has no trip.
    assert client.get(f"/chairs/{chair['id']}", headers=CAREGIVER).json()["current_trip_id"] is None
    assert client.get("/trips", headers=CAREGIVER).json()["total"] == 0


def test_a_huge_destination_string_is_refused_and_not_echoed(client: TestClient, chair: dict[str, Any]) -> None:
    name = "x" * 5_000_000
    response = client.post("/navigate", json={"chair_id": chair["id"], "destination": name}, headers=CAREGIVER)
    assert response.status_code in (413, 422)
    assert len(response.content) < 10_000


def test_a_long_destination_is_refused_with_an_excerpt(client: TestClient, chair: dict[str, Any]) -> None:
    name = "y" * 50_000
    response = client.post("/navigate", json={"chair_id": chair["id"], "destination": name}, headers=CAREGIVER)
    assert response.status_code == 422
    assert ["body", "destination"] in _locations(response)
    assert len(response.content) < 2_000


@pytest.mark.parametrize("text", ["\ud800", "bad\x00name", "esc\x1b[31m", "line\nbreak"])
def test_control_characters_and_lone_surrogates_are_refused(client: TestClient, plan_id: int, text: str) -> None:
    body = json.dumps({"name": text, "floorplan_id": plan_id, "pose": {"x": 0.0, "y": 0.0}})
    response = client.post("/chairs", content=body, headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422, response.text
    assert ["body", "name"] in _locations(response)
    assert client.get("/chairs", headers=CAREGIVER).json() == []
    # A floor plan's destination name is held to the same rule.
    plan = corridor_plan("Another")
    plan["destinations"][0]["name"] = text
    response = client.post("/floorplans", content=json.dumps(plan),
                           headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422
    assert any(loc[:3] == ["body", "destinations", 0] for loc in _locations(response))


def test_nfc_and_nfd_spellings_are_one_destination(client: TestClient) -> None:
    plan = corridor_plan("Café floor")
    plan["destinations"][0]["name"] = "caf\u00e9"  # NFC: é precomposed
    plan["destinations"][1]["name"] = "cafe\u0301"  # NFD: e + combining acute
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422
    assert "duplicate destination name" in response.text
    plan["destinations"][1]["name"] = "Dining room"
    stored = client.post("/floorplans", json=plan, headers=CAREGIVER).json()
    assert stored["destinations"][0]["name"] == "caf\u00e9"


@pytest.mark.parametrize("change, field", [
    (lambda p: p["obstacles"][0].update(radius=1e-300), ["obstacles", 0, "radius"]),
    (lambda p: p["obstacles"][0].update(x=1e308), ["obstacles", 0, "x"]),
    (lambda p: p["chair"].update(max_wheel_speed=1e300), ["chair", "max_wheel_speed"]),
    (lambda p: p["obstacles"][0].update(label="z" * 50_000), ["obstacles", 0, "label"]),
    (lambda p: p.update(obstacles=[{"x": 5.0, "y": 5.0 + k * 1e-3, "radius": 0.1}
                                   for k in range(limits.MAX_OBSTACLES + 1)]), ["obstacles"]),
    (lambda p: p["destinations"].append({"name": "far", "x": 600.0, "y": 0.0}), []),
])
def test_absurd_floor_plans_are_refused(client: TestClient, change: Any, field: list[Any]) -> None:
    plan = corridor_plan("Absurd")
    change(plan)
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422, response.text[:300]
    assert any(loc[1:1 + len(field)] == field for loc in _locations(response)), _locations(response)
    assert client.get("/floorplans", headers=CAREGIVER).json() == []


def test_a_body_over_the_limit_is_413_before_it_is_read(client: TestClient, app: Any) -> None:
    limit = app.state.settings.max_body_bytes
    response = client.post("/floorplans", content=b"{" + b" " * limit + b"}",
                           headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 413


def test_an_emergency_stop_with_a_huge_body_still_stops(client: TestClient, app: Any,
                                                        chair: dict[str, Any]) -> None:
    limit = app.state.settings.max_body_bytes
    response = client.post(f"/chairs/{chair['id']}/stop", content=b"x" * (limit + 10),
                           headers={**CAREGIVER, "Content-Type": "text/plain"})
    assert response.status_code == 200
    assert response.json()["status"] == "stopped"


def test_a_body_that_is_not_utf8_is_422_naming_the_body(client: TestClient, chair: dict[str, Any]) -> None:
    response = client.post("/navigate", content=b'{"chair_id": 1, "destination": "\xff\xfe"}',
                           headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422
    assert ["body"] in _locations(response) or any(loc[0] == "body" for loc in _locations(response))


@pytest.mark.parametrize("query", ["from=0", "to=0.5", "from=yesterday"])
def test_trip_time_filters_must_be_iso_8601(client: TestClient, query: str) -> None:
    response = client.get(f"/trips?{query}", headers=CAREGIVER)
    assert response.status_code == 422
    assert any(loc[0] == "query" for loc in _locations(response))


def test_chair_pose_off_the_floor_is_refused(client: TestClient, plan_id: int) -> None:
    body = {"name": "far", "floorplan_id": plan_id, "profile": CHAIR_PROFILE, "pose": {"x": 0.0, "y": 900.0}}
    response = client.post("/chairs", json=body, headers=CAREGIVER)
    assert response.status_code == 422
    assert ["body", "pose", "y"] in _locations(response)


def test_an_unreachable_destination_is_a_warning_on_the_plan(client: TestClient, plan_id: int) -> None:
    stored = client.get(f"/floorplans/{plan_id}", headers=CAREGIVER).json()
    assert len(stored["warnings"]) == 1
    assert "'Garden' cannot be reached" in stored["warnings"][0]
    listed = client.get("/floorplans", headers=CAREGIVER).json()
    assert listed[0]["warnings"] == stored["warnings"]


def test_every_status_a_route_answers_is_documented(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            codes = set(operation["responses"])
            if path != "/healthz":
                assert "401" in codes and "503" in codes, (method, path)
            if method != "get" and path != "/healthz":
                assert "403" in codes, (method, path)
            if "requestBody" in operation:
                assert {"413", "422"} <= codes, (method, path)
