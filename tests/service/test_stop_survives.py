"""An emergency stop ends the trip and leaves the chair ``stopped`` whatever happens to its request after the
halt: a body the reason parser chokes on, a client that goes away mid-body, broken chunked framing.

The real server (uvicorn, the control plane in its own process) on a loopback port; one chair driven to and
fro, each stop sent while its trip runs.
"""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given
from hypothesis import settings as hypothesis_settings
from hypothesis import strategies as st

from service.control.local import STOP_FOLLOW_UP_S, STOP_REQUEST_LOST

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY, corridor_plan, navigate, wait_for_trip
from .live_server import LiveServer

pytestmark = pytest.mark.live

ACTIVE = {"queued", "running"}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    folder = tmp_path_factory.mktemp("stop")
    live = LiveServer(folder / "stop.db", {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        # Real time: a trip lasts half a minute, so every stop lands while it runs.
        "WHEELCHAIR_NAV_TIME_SCALE": "1",
        "WHEELCHAIR_NAV_CONTROL_HZ": "20",
    }, folder / "server.log").start()
    yield live
    live.kill()


@pytest.fixture(scope="module")
def chair_id(server: LiveServer) -> int:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
        assert plan.status_code == 201, plan.text
        chair = http.post("/chairs", json={"name": "chair-1", "floorplan_id": plan.json()["id"],
                                           "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER)
        assert chair.status_code == 201, chair.text
        return int(chair.json()["id"])


def _start_trip(http: httpx.Client, chair_id: int) -> int:
    """Release the chair if a stop left it stopped, send it to whichever end it is not at, and wait until its
    trip is running."""
    chair = http.get(f"/chairs/{chair_id}", headers=VIEWER).json()
    if chair["status"] == "stopped":
        assert http.post(f"/chairs/{chair_id}/release", headers=CAREGIVER).status_code == 200
    destination = "Lounge" if chair["pose"]["x"] > 3.0 else "Dining room"
    accepted = http.post("/navigate", json={"chair_id": chair_id, "destination": destination}, headers=CAREGIVER)
    assert accepted.status_code == 202, accepted.text
    trip_id = int(accepted.json()["trip_id"])
    deadline = time.monotonic() + 30.0
    while http.get(f"/trips/{trip_id}", headers=VIEWER).json()["status"] != "running":
        assert time.monotonic() < deadline, "the trip did not start"
        time.sleep(0.05)
    return trip_id


def _ended_by_the_stop(http: httpx.Client, chair_id: int, trip_id: int, timeout_s: float = 10.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        trip = http.get(f"/trips/{trip_id}", headers=VIEWER).json()
        if trip["status"] not in ACTIVE:
            break
        assert time.monotonic() < deadline, f"the stop left the trip {trip['status']}: {trip}"
        time.sleep(0.05)
    assert trip["status"] == "cancelled", trip
    assert trip["reason"].startswith("emergency stop"), trip
    chair = http.get(f"/chairs/{chair_id}", headers=VIEWER).json()
    assert chair["status"] == "stopped", chair
    assert chair["status_reason"].startswith("emergency stop"), chair
    return trip


@pytest.mark.parametrize("body", [
    "[" * 1500 + "]" * 1500,
    "[" * 4096,
    '{"":' * 1024,
    '{"reason": ' + "[" * 2000 + "]" * 2000 + "}",
], ids=["nested-arrays", "open-arrays", "nested-objects", "nested-reason"])
def test_a_stop_with_deeply_nested_json_stops_and_ends_the_trip(server: LiveServer, chair_id: int,
                                                                 body: str) -> None:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        trip_id = _start_trip(http, chair_id)
        response = http.post(f"/chairs/{chair_id}/stop", content=body,
                             headers={**CAREGIVER, "Content-Type": "application/json"})
        assert response.status_code == 200, response.text
        assert response.json()["status"] == "stopped"
        trip = _ended_by_the_stop(http, chair_id, trip_id)
        assert "could not be read" in trip["reason"], trip


def _send_raw(server: LiveServer, head: str, body: bytes) -> None:
    """One request written straight to the socket, then the connection closed without waiting."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=5.0) as raw:
        raw.sendall(head.encode("latin-1") + body)
        time.sleep(0.2)


def _head(chair_id: int, framing: str) -> str:
    return (f"POST /chairs/{chair_id}/stop HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            f"Authorization: {CAREGIVER['Authorization']}\r\nContent-Type: application/json\r\n{framing}\r\n")


def test_a_stop_whose_client_leaves_mid_body_still_ends_the_trip(server: LiveServer, chair_id: int) -> None:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        trip_id = _start_trip(http, chair_id)
        _send_raw(server, _head(chair_id, "Content-Length: 1000\r\n"), b'{"reason": "fell asl')
        trip = _ended_by_the_stop(http, chair_id, trip_id)
        assert "could not be read" in trip["reason"], trip


def test_a_stop_with_broken_chunked_framing_still_ends_the_trip(server: LiveServer, chair_id: int) -> None:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        trip_id = _start_trip(http, chair_id)
        _send_raw(server, _head(chair_id, "Transfer-Encoding: chunked\r\n"), b"zz\r\nnot a chunk\r\n")
        trip = _ended_by_the_stop(http, chair_id, trip_id)
        assert "could not be read" in trip["reason"], trip


def test_a_stop_with_a_reason_keeps_it(server: LiveServer, chair_id: int) -> None:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        trip_id = _start_trip(http, chair_id)
        response = http.post(f"/chairs/{chair_id}/stop", json={"reason": "rider unwell"}, headers=CAREGIVER)
        assert response.status_code == 200, response.text
        trip = _ended_by_the_stop(http, chair_id, trip_id)
        assert trip["reason"] == "emergency stop: rider unwell", trip


def test_a_halt_whose_request_never_follows_ends_the_trip_itself(client: TestClient, chair: dict[str, Any],
                                                                  app: FastAPI) -> None:
    """The runner's own follow-up: the wheels halted, and no request ever asks for the trip's ending (the
    handler died between the two): the trip still ends and the chair is ``stopped``."""
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, trip_id, {"running"})
    app.state.control_plane.halt_now(chair["id"])
    trip = wait_for_trip(client, trip_id, {"cancelled", "failed", "succeeded", "interrupted"},
                         timeout_s=STOP_FOLLOW_UP_S + 5.0)
    assert (trip["status"], trip["reason"]) == ("cancelled", STOP_REQUEST_LOST), trip
    stored = client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()
    assert (stored["status"], stored["status_reason"]) == ("stopped", STOP_REQUEST_LOST), stored


def test_a_halt_followed_by_its_request_is_ended_once_with_the_requests_reason(
        client: TestClient, chair: dict[str, Any], app: FastAPI) -> None:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, trip_id, {"running"})
    assert client.post(f"/chairs/{chair['id']}/stop", json={"reason": "spilt tea"},
                       headers=CAREGIVER).status_code == 200
    time.sleep(STOP_FOLLOW_UP_S + 0.5)  # past the follow-up: it must not overwrite the request's reason
    trip = client.get(f"/trips/{trip_id}", headers=VIEWER).json()
    assert (trip["status"], trip["reason"]) == ("cancelled", "emergency stop: spilt tea"), trip
    stored = client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()
    assert stored["status_reason"] == "emergency stop: spilt tea", stored


_JSON = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=50),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=30,
)


def _nested(depth: int, opener: str, closer: str) -> bytes:
    return (opener * depth + closer * depth).encode()


_BODIES = st.one_of(
    st.binary(max_size=6000),
    _JSON.map(lambda value: json.dumps({"reason": value}).encode()),
    _JSON.map(lambda value: json.dumps(value).encode()),
    st.integers(1, 100_000).map(lambda depth: _nested(depth, "[", "]")),
    st.integers(1, 5000).map(lambda depth: ('{"a":' * depth).encode()),
    st.text(max_size=3000).map(lambda text: text.encode("utf-8", "surrogatepass")),
)


@hypothesis_settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(body=_BODIES)
def test_any_stop_body_stops_the_chair_and_answers_200(client: TestClient, chair: dict[str, Any],
                                                      body: bytes) -> None:
    response = client.post(f"/chairs/{chair['id']}/stop", content=body,
                           headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 200, response.text[:300]
    stored = response.json()
    assert stored["status"] == "stopped" and stored["status_reason"].startswith("emergency stop"), stored
    assert len(stored["status_reason"]) <= 500
    assert client.post(f"/chairs/{chair['id']}/release", headers=CAREGIVER).status_code == 200
