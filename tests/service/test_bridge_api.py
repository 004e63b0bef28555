"""Registering and editing bridged chairs: link settings validated, naming the field; allowed hosts only;
a bridged chair only where chairs run in real time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.app import create_app

from .conftest import CAREGIVER, VIEWER, corridor_plan, make_settings


@pytest.fixture
def real_time(database_path: Path) -> TestClient:
    # Bridged chairs drive in real time: this service is not sped up.
    with TestClient(create_app(make_settings(database_path, time_scale=1.0, control_hz=20.0)),
                    base_url="http://127.0.0.1") as client:
        yield client


def _plan(client: TestClient) -> int:
    response = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _chair(plan: int, name: str = "rosie", **fields: Any) -> dict[str, Any]:
    return {"name": name, "floorplan_id": plan, "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}, **fields}


def _fields(response: Any) -> list[tuple[str, ...]]:
    return [tuple(str(part) for part in problem["loc"]) for problem in response.json()["detail"]]


def test_a_bridged_chair_is_registered_with_its_link_settings(real_time: TestClient) -> None:
    plan = _plan(real_time)
    created = real_time.post("/chairs", json=_chair(plan, driver="rosbridge", bridge={"url": "ws://127.0.0.1:9090"}),
                             headers=CAREGIVER)
    assert created.status_code == 201, created.text
    chair = created.json()
    assert chair["driver"] == "rosbridge"
    assert chair["bridge"] == {"url": "ws://127.0.0.1:9090", "cmd_vel_topic": "/cmd_vel", "stamped": False,
                               "pose_topic": "/odom", "pose_type": "nav_msgs/Odometry", "frame": "map"}
    assert chair["link"] is None  # no link opened before its first trip
    again = real_time.get(f"/chairs/{chair['id']}", headers=VIEWER).json()
    assert again["bridge"] == chair["bridge"]

    # Editable while it is not on a trip; the whole settings object is replaced.
    changed = real_time.patch(f"/chairs/{chair['id']}", json={"bridge": {
        "url": "ws://127.0.0.1:9091", "stamped": True, "pose_topic": "/amcl_pose",
        "pose_type": "geometry_msgs/PoseWithCovarianceStamped"}}, headers=CAREGIVER)
    assert changed.status_code == 200, changed.text
    assert changed.json()["bridge"]["url"] == "ws://127.0.0.1:9091"
    assert real_time.get(f"/chairs/{chair['id']}", headers=VIEWER).json()["bridge"]["pose_topic"] == "/amcl_pose"
    # A viewer may not.
    assert real_time.patch(f"/chairs/{chair['id']}", json={"bridge": {"url": "ws://127.0.0.1:1"}},
                           headers=VIEWER).status_code == 403


@pytest.mark.parametrize(("fields", "where"), [
    ({"driver": "rosbridge"}, ("body",)),
    ({"driver": "sim", "bridge": {"url": "ws://127.0.0.1:9090"}}, ("body",)),
    ({"driver": "rosbridge", "bridge": {"url": "http://127.0.0.1:9090"}}, ("body", "bridge", "url")),
    ({"driver": "rosbridge", "bridge": {"url": "ws://:9090"}}, ("body", "bridge", "url")),
    ({"driver": "rosbridge", "bridge": {"url": "ws://127.0.0.1:99999"}}, ("body", "bridge", "url")),
    ({"driver": "rosbridge", "bridge": {"url": "ws://127.0.0.1:9090/ x"}}, ("body", "bridge", "url")),
    ({"driver": "rosbridge", "bridge": {"url": "ws://127.0.0.1", "cmd_vel_topic": "/9cmd"}},
     ("body", "bridge", "cmd_vel_topic")),
    ({"driver": "rosbridge", "bridge": {"url": "ws://127.0.0.1", "pose_type": "nav_msgs/Path"}},
     ("body", "bridge", "pose_type")),
    ({"driver": "rosbridge", "bridge": {"url": "ws://127.0.0.1", "frame": "/map"}}, ("body", "bridge", "frame")),
    ({"driver": "rosbridge", "bridge": {"url": "ws://127.0.0.1", "speed": 3}}, ("body", "bridge", "speed")),
    ({"driver": "rosbridge", "bridge": {"url": "ws://chair-3.example:9090"}}, ("body", "bridge", "url")),
    ({"driver": "ros"}, ("body", "driver")),
])
def test_bad_link_settings_are_refused_naming_the_field(real_time: TestClient, fields: dict[str, Any],
                                                       where: tuple[str, ...]) -> None:
    plan = _plan(real_time)
    response = real_time.post("/chairs", json=_chair(plan, **fields), headers=CAREGIVER)
    assert response.status_code == 422, response.text
    assert any(loc[: len(where)] == where for loc in _fields(response)), response.json()
    assert real_time.get("/chairs", headers=VIEWER).json() == []  # nothing stored


def test_a_host_outside_the_allowed_list_is_named(real_time: TestClient) -> None:
    plan = _plan(real_time)
    response = real_time.post("/chairs", json=_chair(plan, driver="rosbridge",
                                                      bridge={"url": "ws://chair-3.example:9090"}), headers=CAREGIVER)
    assert response.status_code == 422
    assert "'chair-3.example' is not one this service may connect to" in response.text


def test_a_bridged_chair_is_refused_where_chairs_run_sped_up(client: TestClient) -> None:
    plan = _plan(client)  # the test settings run simulated chairs ten times faster than real time
    response = client.post("/chairs", json=_chair(plan, driver="rosbridge", bridge={"url": "ws://127.0.0.1:9090"}),
                           headers=CAREGIVER)
    assert response.status_code == 422
    assert _fields(response) == [("body", "driver")]
    assert "real time" in response.text


def test_only_a_bridged_chair_has_link_settings_to_edit(real_time: TestClient) -> None:
    plan = _plan(real_time)
    sim = real_time.post("/chairs", json=_chair(plan), headers=CAREGIVER).json()
    response = real_time.patch(f"/chairs/{sim['id']}", json={"bridge": {"url": "ws://127.0.0.1:9090"}},
                               headers=CAREGIVER)
    assert response.status_code == 422 and _fields(response) == [("body", "bridge")]
    assert real_time.patch("/chairs/999", json={"bridge": {"url": "ws://127.0.0.1:9090"}},
                           headers=CAREGIVER).status_code == 404
