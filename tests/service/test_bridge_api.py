"""Registering and editing bridged chairs: link settings validated, naming the field; allowed hosts only;
a bridged chair only where chairs run in real time."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from service.app import create_app

from .conftest import CAREGIVER, VIEWER, corridor_plan, make_settings, run_sql

pytestmark = pytest.mark.postgres


@pytest.fixture
def real_time(database_path: Path) -> TestClient:
    # Bridged chairs drive in real time: this service is not sped up.
    with TestClient(create_app(make_settings(database_path, time_scale=1.0, control_hz=20.0)),
                    base_url="http://127.0.0.1") as client:
        yield client


# URLs the chair's WebSocket client cannot take as written, or that carry a secret.
REFUSED_URLS = [
    "ws://127.0.0.1:9090/#frag",  # the client refuses a fragment: every trip would fail
    "ws://127.0.0.1:9090/#",
    "ws://user:secret@127.0.0.1:9090/",
    "ws://user@127.0.0.1:9090/",
    "ws://:secret@127.0.0.1/",
    "ws://chair-3.example\\@127.0.0.1/",  # a user name that reads like a host
    "ws://unix:/var/run/rosbridge.sock",  # a Unix socket to the client
    "ws://127.0.0.1:9090/ws;x=1",  # the client drops ';...'
]
# URLs it takes as written (a query string goes to the bridge with the request).
ACCEPTED_URLS = ["ws://127.0.0.1:9090", "ws://127.0.0.1:9090/?token=abc", "ws://127.0.0.1:9090?x=1",
                 "wss://127.0.0.1/rosbridge", "ws://[::1]:9090/"]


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
    *(({"driver": "rosbridge", "bridge": {"url": url}}, ("body", "bridge", "url")) for url in REFUSED_URLS),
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


@pytest.mark.parametrize("url", ACCEPTED_URLS)
def test_a_url_the_client_takes_is_accepted_as_written(database_path: Path, url: str) -> None:
    from autobahn.websocket.util import parse_url

    parse_url(url)  # what roslibpy's WebSocket client parses the URL with: it takes this one
    settings = make_settings(database_path, time_scale=1.0, control_hz=20.0, bridge_hosts="127.0.0.1,::1")
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        response = client.post("/chairs", json=_chair(_plan(client), driver="rosbridge", bridge={"url": url}),
                               headers=CAREGIVER)
        assert response.status_code == 201, response.text
        assert response.json()["bridge"]["url"] == url


def test_the_client_refuses_what_registration_refuses() -> None:
    from autobahn.websocket.util import parse_url

    with pytest.raises(ValueError, match="fragment"):
        parse_url(REFUSED_URLS[0])


@pytest.mark.parametrize("url", REFUSED_URLS)
def test_a_refused_url_names_the_field_and_leaves_the_stored_one(real_time: TestClient, url: str) -> None:
    plan = _plan(real_time)
    chair = real_time.post("/chairs", json=_chair(plan, driver="rosbridge", bridge={"url": "ws://127.0.0.1:9090"}),
                           headers=CAREGIVER).json()
    response = real_time.patch(f"/chairs/{chair['id']}", json={"bridge": {"url": url}}, headers=CAREGIVER)
    assert response.status_code == 422, response.text
    assert _fields(response) == [("body", "bridge", "url")]
    assert real_time.get(f"/chairs/{chair['id']}", headers=VIEWER).json()["bridge"]["url"] == "ws://127.0.0.1:9090"


def test_credentials_in_a_url_are_refused_saying_why(real_time: TestClient) -> None:
    plan = _plan(real_time)
    response = real_time.post("/chairs", json=_chair(plan, driver="rosbridge",
                                                      bridge={"url": "ws://user:secret@127.0.0.1:9090/"}),
                              headers=CAREGIVER)
    assert response.status_code == 422
    [problem] = response.json()["detail"]
    assert problem["loc"] == ["body", "bridge", "url"]
    assert "must not carry credentials" in problem["msg"] and "secret" not in problem["msg"]
    assert real_time.get("/chairs", headers=VIEWER).json() == []


def test_credentials_stored_before_they_were_refused_are_not_shown(real_time: TestClient) -> None:
    plan = _plan(real_time)
    chair = real_time.post("/chairs", json=_chair(plan, driver="rosbridge", bridge={"url": "ws://127.0.0.1:9090"}),
                           headers=CAREGIVER).json()
    settings = real_time.app.state.settings  # type: ignore[attr-defined]
    # As a row written before URLs with credentials or a fragment were refused.
    run_sql(settings, "UPDATE chairs SET bridge = :bridge WHERE id = :id", {"id": chair["id"], "bridge": json.dumps(
        {"url": "ws://user:secret@127.0.0.1:9090/#frag", "cmd_vel_topic": "/cmd_vel"})})
    for client_key in (VIEWER, CAREGIVER):
        shown = real_time.get(f"/chairs/{chair['id']}", headers=client_key)
        assert shown.status_code == 200, shown.text
        assert shown.json()["bridge"]["url"] == "ws://***@127.0.0.1:9090/#frag"
        assert "secret" not in real_time.get("/chairs", headers=client_key).text
    # The chair's settings can be mended.
    mended = real_time.patch(f"/chairs/{chair['id']}", json={"bridge": {"url": "ws://127.0.0.1:9090"}},
                             headers=CAREGIVER)
    assert mended.status_code == 200 and mended.json()["bridge"]["url"] == "ws://127.0.0.1:9090"


@pytest.fixture
def ported(database_path: Path) -> TestClient:
    settings = make_settings(database_path, time_scale=1.0, control_hz=20.0,
                             bridge_hosts="127.0.0.1:9090, 127.0.0.1:9091,[::1]:9090,localhost")
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        yield client


@pytest.mark.parametrize(("url", "allowed"), [
    ("ws://127.0.0.1:9090", True),
    ("ws://127.0.0.1:9091/", True),
    ("ws://127.0.0.1:5432/", False),
    ("ws://127.0.0.1/", False),  # port 80
    ("wss://127.0.0.1/", False),  # port 443
    ("ws://[::1]:9090", True),
    ("ws://[::1]:5432", False),
    ("ws://LOCALHOST:5432", True),  # a bare host: any port
])
def test_host_port_entries_allow_that_port_only(ported: TestClient, url: str, allowed: bool) -> None:
    plan = _plan(ported)
    response = ported.post("/chairs", json=_chair(plan, driver="rosbridge", bridge={"url": url}), headers=CAREGIVER)
    if allowed:
        assert response.status_code == 201, response.text
        return
    assert response.status_code == 422, response.text
    [problem] = response.json()["detail"]
    assert problem["loc"] == ["body", "bridge", "url"] and "is not one this service may connect to" in problem["msg"]
    assert problem["msg"].startswith("port ")


def test_the_allow_list_is_parsed_and_bad_entries_refused_at_start(database_path: Path) -> None:
    from service.settings import parse_bridge_hosts

    assert parse_bridge_hosts("") == {}
    assert parse_bridge_hosts(" Chair-3.local:9090, chair-3.local:9091 ,10.0.0.7,,[fd00::7]:9090,fd00::8") == {
        "chair-3.local": frozenset({9090, 9091}), "10.0.0.7": None, "fd00::7": frozenset({9090}), "fd00::8": None}
    assert parse_bridge_hosts("h:9090,h") == {"h": None} == parse_bridge_hosts("h,h:9090")
    for bad in ("h:0", "h:99999", "h:x", ":9090", "[fd00::7", "[fd00::7]:", "user@h", "ws://h"):
        with pytest.raises(ValidationError, match="BRIDGE_HOSTS entry 1"):
            make_settings(database_path, bridge_hosts=bad)
