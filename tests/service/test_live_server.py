"""End to end over real HTTP: uvicorn in a subprocess on 127.0.0.1, trips to the end, kill -9 and restart."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY, corridor_plan
from .live_server import LiveServer

pytestmark = pytest.mark.live

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}


def _env(time_scale: float) -> dict[str, str]:
    return {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_TIME_SCALE": str(time_scale),
        "WHEELCHAIR_NAV_CONTROL_HZ": "40",
        "WHEELCHAIR_NAV_TELEMETRY_FLUSH_S": "0.1",
    }


@pytest.fixture
def servers(tmp_path: Path) -> Iterator[list[LiveServer]]:
    started: list[LiveServer] = []
    yield started
    for server in started:
        server.kill()


def _start(servers: list[LiveServer], tmp_path: Path, time_scale: float) -> LiveServer:
    server = LiveServer(tmp_path / "live.db", _env(time_scale), tmp_path / "server.log")
    servers.append(server)
    return server.start()


def _wait(http: httpx.Client, trip_id: int, statuses: set[str], timeout_s: float = 30.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        trip = http.get(f"/trips/{trip_id}", headers=VIEWER).json()
        if trip["status"] in statuses:
            return trip
        assert time.monotonic() < deadline, f"trip still {trip['status']}: {trip}"
        time.sleep(0.1)


def _setup(http: httpx.Client) -> tuple[int, int]:
    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    chair = http.post(
        "/chairs",
        json={
            "name": "chair-1",
            "floorplan_id": plan.json()["id"],
            "pose": {"x": 0.0, "y": 0.0, "theta": 0.0},
        },
        headers=CAREGIVER,
    )
    assert chair.status_code == 201, chair.text
    return plan.json()["id"], chair.json()["id"]


def test_trip_over_http_from_creation_to_success(servers: list[LiveServer], tmp_path: Path) -> None:
    server = _start(servers, tmp_path, time_scale=10)
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        assert http.get("/readyz", headers=VIEWER).json()["status"] == "ready"
        _, chair_id = _setup(http)
        accepted = http.post("/navigate", json={"chair_id": chair_id, "destination": "Dining room"}, headers=CAREGIVER)
        assert accepted.status_code == 202, accepted.text
        assert accepted.headers["location"] == f"/trips/{accepted.json()['trip_id']}"
        trip = _wait(http, accepted.json()["trip_id"], FINAL)
        assert trip["status"] == "succeeded", trip
        telemetry = http.get(f"/trips/{trip['id']}/telemetry", headers=VIEWER).json()
        assert len(telemetry["samples"]) == trip["tick_stats"]["ticks"]
        last = telemetry["samples"][-1]
        assert (last["x"], last["y"]) == pytest.approx((trip["pose"]["x"], trip["pose"]["y"]))
        csv_text = http.get(f"/trips/{trip['id']}/telemetry?every=5", headers={**VIEWER, "Accept": "text/csv"}).text
        assert csv_text.splitlines()[0] == "t,x,y,theta,v_right,v_left,L,L_dot,waypoint,phase"
        assert len(csv_text.splitlines()) == 1 + len(telemetry["samples"][::5])
        assert http.get(f"/chairs/{chair_id}", headers=VIEWER).json()["status"] == "idle"
    assert server.terminate()


def test_kill_mid_trip_then_restart_marks_it_interrupted(servers: list[LiveServer], tmp_path: Path) -> None:
    # Slow enough that the trip is surely still running when the process is killed.
    server = _start(servers, tmp_path, time_scale=2)
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        plan_id, chair_id = _setup(http)
        other = http.post(
            "/chairs",
            json={"name": "chair-2", "floorplan_id": plan_id, "pose": {"x": 0.0, "y": -2.0, "theta": 0.0}},
            headers=CAREGIVER,
        ).json()
        trip_id = http.post(
            "/navigate", json={"chair_id": chair_id, "destination": "Dining room"}, headers=CAREGIVER
        ).json()["trip_id"]
        _wait(http, trip_id, {"running"})
        time.sleep(1.5)  # a few telemetry batches
        before = http.get(f"/trips/{trip_id}", headers=VIEWER).json()
        assert before["status"] == "running" and before["progress"] > 0
        plan_before = http.get(f"/floorplans/{plan_id}", headers=VIEWER).json()
    server.kill()

    stored = sqlite3.connect(server.database)
    samples_at_kill = stored.execute("SELECT count(*) FROM telemetry_samples WHERE trip_id = ?", (trip_id,)).fetchone()[
        0
    ]
    pose_at_kill = stored.execute("SELECT pose_x, pose_y FROM chairs WHERE id = ?", (chair_id,)).fetchone()
    stored.close()
    assert samples_at_kill > 0 and pose_at_kill[0] > 0

    restarted = _start(servers, tmp_path, time_scale=2)
    with httpx.Client(base_url=restarted.url, timeout=10.0) as http:
        trip = http.get(f"/trips/{trip_id}", headers=VIEWER).json()
        assert trip["status"] == "interrupted"
        assert "process driving it" in trip["reason"] and "stopped while the trip was running" in trip["reason"]
        assert "no longer exists on this host" in trip["reason"]  # not waited out: its process is gone
        assert trip["finished_at"] is not None and trip["progress"] >= before["progress"]
        chair = http.get(f"/chairs/{chair_id}", headers=VIEWER).json()
        assert chair["status"] == "stopped" and "stopped during a trip" in chair["status_reason"]
        assert (chair["pose"]["x"], chair["pose"]["y"]) == pytest.approx(pose_at_kill)  # where it last was
        # Nothing else lost or changed.
        assert http.get(f"/floorplans/{plan_id}", headers=VIEWER).json() == plan_before
        assert http.get(f"/chairs/{other['id']}", headers=VIEWER).json()["status"] == "idle"
        samples = http.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"]
        assert len(samples) == samples_at_kill
        # The stopped chair needs a release; then it drives on from where it stood.
        refused = http.post("/navigate", json={"chair_id": chair_id, "destination": "Lounge"}, headers=CAREGIVER)
        assert refused.status_code == 409
        assert http.post(f"/chairs/{chair_id}/release", headers=CAREGIVER).json()["status"] == "idle"
        again = http.post("/navigate", json={"chair_id": chair_id, "destination": "Lounge"}, headers=CAREGIVER).json()[
            "trip_id"
        ]
        running = _wait(http, again, {"running"} | FINAL)
        assert running["status"] == "running"
        assert running["start_pose"]["x"] == pytest.approx(pose_at_kill[0])
    assert restarted.terminate()
    # A clean shutdown mid-trip also leaves nothing running.
    stored = sqlite3.connect(server.database)
    status = stored.execute("SELECT status FROM trips WHERE id = ?", (again,)).fetchone()[0]
    chair_status = stored.execute("SELECT status FROM chairs WHERE id = ?", (chair_id,)).fetchone()[0]
    stored.close()
    assert (status, chair_status) == ("interrupted", "stopped")
