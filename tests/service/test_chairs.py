"""Chairs over REST: registration checks, listing, emergency stop and release."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

from floorplans.model import Comfort

from .conftest import CAREGIVER, CHAIR_PROFILE, VIEWER

pytestmark = pytest.mark.postgres

DEFAULT_COMFORT = Comfort().model_dump()


def _chair_body(plan_id: int, **changes: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "name": "chair-a",
        "floorplan_id": plan_id,
        "pose": {"x": 0.0, "y": 0.0, "theta": 0.5},
    }
    body.update(changes)
    return body


def test_register_and_read(client: TestClient, plan_id: int) -> None:
    response = client.post("/chairs", json=_chair_body(plan_id, profile=CHAIR_PROFILE, driver="sim"), headers=CAREGIVER)
    assert response.status_code == 201, response.text
    chair = response.json()
    assert chair["status"] == "idle" and chair["current_trip_id"] is None
    assert chair["pose"] == {"x": 0.0, "y": 0.0, "theta": 0.5}
    assert chair["profile"] == {**CHAIR_PROFILE, "comfort": DEFAULT_COMFORT}
    assert chair["protective_radius"] == pytest.approx(0.5467, abs=1e-3)
    assert client.get(f"/chairs/{chair['id']}", headers=VIEWER).json() == chair
    assert client.get("/chairs", headers=VIEWER).json() == [chair]


def test_profile_defaults_to_the_plans_chair(client: TestClient, plan_id: int) -> None:
    chair = client.post("/chairs", json=_chair_body(plan_id), headers=CAREGIVER).json()
    assert chair["profile"] == {**CHAIR_PROFILE, "comfort": DEFAULT_COMFORT} and chair["driver"] == "sim"


def test_a_chair_keeps_its_own_comfort_limits_and_bad_ones_are_refused_by_field(client: TestClient,
                                                                              plan_id: int) -> None:
    gentle = {**DEFAULT_COMFORT, "cruise_speed": 0.5, "max_accel": 0.3}
    chair = client.post("/chairs", json=_chair_body(plan_id, name="gentle", profile={**CHAIR_PROFILE,
                                                                                     "comfort": gentle}),
                        headers=CAREGIVER).json()
    assert chair["profile"]["comfort"] == gentle
    assert client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()["profile"]["comfort"] == gentle
    for bad, field in (({"max_jerk": 0}, "max_jerk"), ({"cruise_speed": 0.2}, "comfort"),
                       ({"lookahead": "far"}, "lookahead"), ({"top_speed": 1.0}, "top_speed")):
        response = client.post("/chairs", json=_chair_body(plan_id, name="bad", profile={
            **CHAIR_PROFILE, "comfort": {**DEFAULT_COMFORT, **bad}}), headers=CAREGIVER)
        assert response.status_code == 422, response.text
        assert field in response.text
    assert [c["name"] for c in client.get("/chairs", headers=VIEWER).json()] == ["gentle"]


@pytest.mark.parametrize(
    ("changes", "loc"),
    [
        ({"pose": {"x": 3.0, "y": 0.6, "theta": 0.0}}, ["body", "pose"]),  # overlaps the armchair
        ({"floorplan_id": 999}, ["body", "floorplan_id"]),
        ({"driver": "bridge"}, ["body", "driver"]),
        ({"profile": {**CHAIR_PROFILE, "wheelbase": -0.5}}, ["body", "profile", "wheelbase"]),
        ({"profile": {**CHAIR_PROFILE, "eta": 0}}, ["body", "profile", "eta"]),
        ({"profile": {**CHAIR_PROFILE, "wheel_radius": "big"}}, ["body", "profile", "wheel_radius"]),
        ({"pose": {"x": "Infinity", "y": 0.0}}, ["body", "pose", "x"]),
        ({"name": ""}, ["body", "name"]),
        ({"colour": "red"}, ["body", "colour"]),
    ],
)
def test_invalid_registration_is_422(client: TestClient, plan_id: int, changes: dict[str, Any], loc: list[Any]) -> None:
    # Raw text so that non-finite numbers (which Python's JSON parser accepts) reach the server.
    text = json.dumps(_chair_body(plan_id, **changes)).replace('"Infinity"', "Infinity")
    response = client.post("/chairs", content=text, headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422, response.text
    assert loc in [detail["loc"] for detail in response.json()["detail"]]
    assert client.get("/chairs", headers=VIEWER).json() == []


def test_chair_too_large_for_the_plans_destinations_is_422(client: TestClient, plan_id: int) -> None:
    huge = {"wheelbase": 2.0, "wheel_radius": 0.5, "eta": 2.0, "max_wheel_speed": 2.0}  # r_w ≈ 2.7 m
    response = client.post(
        "/chairs", json=_chair_body(plan_id, profile=huge, pose={"x": 0.0, "y": -5.0}), headers=CAREGIVER
    )
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "profile"]
    assert "too large" in response.json()["detail"][0]["msg"]


def test_duplicate_name_is_409(client: TestClient, plan_id: int) -> None:
    assert client.post("/chairs", json=_chair_body(plan_id), headers=CAREGIVER).status_code == 201
    assert client.post("/chairs", json=_chair_body(plan_id), headers=CAREGIVER).status_code == 409


def test_unknown_chair_is_404(client: TestClient) -> None:
    assert client.get("/chairs/42", headers=VIEWER).status_code == 404
    assert client.post("/chairs/42/stop", headers=CAREGIVER).status_code == 404
    assert client.post("/chairs/42/release", headers=CAREGIVER).status_code == 404


def test_stop_and_release_an_idle_chair(client: TestClient, chair: dict[str, Any]) -> None:
    stopped = client.post(f"/chairs/{chair['id']}/stop", json={"reason": "spill in the hall"}, headers=CAREGIVER)
    assert stopped.status_code == 200
    assert stopped.json()["status"] == "stopped"
    assert stopped.json()["status_reason"] == "emergency stop: spill in the hall"
    # Stopping again is allowed (an emergency button must always work).
    assert client.post(f"/chairs/{chair['id']}/stop", headers=CAREGIVER).status_code == 200
    released = client.post(f"/chairs/{chair['id']}/release", headers=CAREGIVER)
    assert released.status_code == 200 and released.json()["status"] == "idle"
    assert released.json()["status_reason"] is None
    assert client.post(f"/chairs/{chair['id']}/release", headers=CAREGIVER).status_code == 409


def test_pose_must_be_clear_for_this_chairs_size(
    client: TestClient, plan_id: int, make_chair: Callable[..., dict[str, Any]]
) -> None:
    # 1.1 m from the armchair's centre: clear for a 0.55 m chair, not for a 0.8 m one.
    make_chair(x=3.0, y=1.3)
    big = {"wheelbase": 0.8, "wheel_radius": 0.2, "eta": 0.5, "max_wheel_speed": 4.0}
    response = client.post(
        "/chairs",
        json=_chair_body(plan_id, name="big", profile=big, pose={"x": 3.0, "y": 1.3}),
        headers=CAREGIVER,
    )
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "pose"]
