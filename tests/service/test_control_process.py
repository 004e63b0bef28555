"""The control plane in a process of its own (the default): the real service over HTTP, its child process
killed, the service killed and stopped. Issue 10: nothing in the service process can hold up a tick."""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.settings import ControlPlaneMode, Settings

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY, corridor_plan
from .live_server import LiveServer, wait_for
from .prometheus import sample

pytestmark = pytest.mark.live

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
STARTED = re.compile(r"control plane process (\S+) started \(pid (\d+)\)")


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    env = {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_TIME_SCALE": "1",  # slow: the trip is surely under way when it is disturbed
        "WHEELCHAIR_NAV_TELEMETRY_FLUSH_S": "0.1",
    }
    started = LiveServer(tmp_path / "live.db", env, tmp_path / "server.log").start()
    yield started
    started.kill()


def control_planes(server: LiveServer) -> list[tuple[str, int]]:
    """Every control plane process the service started, oldest first: (identity, pid)."""
    return [(owner, int(pid)) for owner, pid in STARTED.findall(server.log_path.read_text())]


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (dead, not yet reaped by its parent) counts as gone.
    with open(f"/proc/{pid}/stat") as stat:
        return stat.read().split(") ")[-1][0] != "Z"


def start_trip(http: httpx.Client) -> tuple[int, int]:
    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    chair = http.post("/chairs", json={"name": "chair-1", "floorplan_id": plan.json()["id"],
                                       "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER)
    assert chair.status_code == 201, chair.text
    chair_id = chair.json()["id"]
    accepted = http.post("/navigate", json={"chair_id": chair_id, "destination": "Dining room"}, headers=CAREGIVER)
    assert accepted.status_code == 202, accepted.text
    trip_id = accepted.json()["trip_id"]
    wait_for("the trip to run", lambda: trip(http, trip_id)["status"] == "running")
    wait_for("the chair to move", lambda: trip(http, trip_id)["pose"]["x"] > 0.1)
    return chair_id, trip_id


def stored_owner(server: LiveServer, trip_id: int) -> str | None:
    stored = sqlite3.connect(server.database)
    try:
        return stored.execute("SELECT owner FROM trips WHERE id = ?", (trip_id,)).fetchone()[0]
    finally:
        stored.close()


def trip(http: httpx.Client, trip_id: int) -> dict[str, Any]:
    return http.get(f"/trips/{trip_id}", headers=VIEWER).json()


def test_the_chairs_are_driven_by_a_process_of_their_own(server: LiveServer) -> None:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        chair_id, trip_id = start_trip(http)
        [(owner, pid)] = control_planes(server)
        assert server.process is not None and pid != server.process.pid and alive(pid)
        assert stored_owner(server, trip_id) == owner  # the child drives the trip, under its own identity
        # An emergency stop with a body no handler could parse: the chair stops all the same.
        stop = http.post(f"/chairs/{chair_id}/stop", content=b"\xff\xfe not json",
                         headers={**CAREGIVER, "Content-Type": "text/plain"})
        assert stop.status_code == 200, stop.text
        assert stop.json()["status"] == "stopped"
        ended = wait_for("the trip to end", lambda: (t := trip(http, trip_id))["status"] in FINAL and t)
        assert ended["status"] == "cancelled" and "emergency stop" in ended["reason"]
        x = http.get(f"/chairs/{chair_id}", headers=VIEWER).json()["pose"]["x"]
        time.sleep(1.0)
        assert http.get(f"/chairs/{chair_id}", headers=VIEWER).json()["pose"]["x"] == pytest.approx(x, abs=1e-6)
        metrics = http.get("/metrics", headers=VIEWER)
        assert metrics.status_code == 200 and sample(metrics.text, "wheelchair_nav_emergency_stops_total") == 1
        assert http.get("/readyz", headers=VIEWER).json()["status"] == "ready"
    # SIGTERM: the service stops its control plane before it exits.
    assert server.terminate()
    assert not alive(pid)


def test_a_control_plane_that_dies_is_started_again(server: LiveServer) -> None:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        chair_id, trip_id = start_trip(http)
        [(owner, pid)] = control_planes(server)
        os.kill(pid, signal.SIGKILL)
        # Not ready while there is no control plane to write trips' endings (RESTART_DELAY_S gives a second).
        down = wait_for("/readyz to say so", lambda: (r := http.get("/readyz", headers=VIEWER)).status_code == 503
                        and r, timeout_s=5.0, every_s=0.05)
        assert down.headers["retry-after"] and "control plane" in down.json()["detail"]
        # Meanwhile the service answers; what needs the control plane says 503 + Retry-After, not a hang.
        stop = http.post(f"/chairs/{chair_id}/stop", headers=CAREGIVER)
        assert stop.status_code in (200, 503), stop.text
        if stop.status_code == 503:
            assert stop.headers["retry-after"]
        wait_for("a new control plane", lambda: len(control_planes(server)) == 2, timeout_s=60.0)
        (new_owner, new_pid) = control_planes(server)[1]
        assert new_pid != pid and new_owner != owner and not alive(pid)
        # The new one takes the floor (its holder is dead) and ends the trip the old one left.
        ended = wait_for("the trip to end", lambda: (t := trip(http, trip_id))["status"] in FINAL and t,
                         timeout_s=30.0)
        assert ended["status"] in ("interrupted", "cancelled"), ended
        wait_for("ready again", lambda: http.get("/readyz", headers=VIEWER).json()["status"] == "ready")
        # The chair drives again after a caregiver released it.
        chair = http.get(f"/chairs/{chair_id}", headers=VIEWER).json()
        if chair["status"] == "stopped":
            assert http.post(f"/chairs/{chair_id}/release", headers=CAREGIVER).status_code == 200
        again = http.post("/navigate", json={"chair_id": chair_id, "destination": "Lounge"}, headers=CAREGIVER)
        assert again.status_code == 202, again.text
        wait_for("the new trip to run", lambda: trip(http, again.json()["trip_id"])["status"] in {"running",
                                                                                                  "succeeded"})
        assert stored_owner(server, again.json()["trip_id"]) == new_owner
        # Someone is told: one alert for the death, open until a caregiver has acknowledged it.
        [alert] = wait_for("the restart's alert", lambda: http.get(
            "/alerts", params={"type": "control_plane_restarted"}, headers=VIEWER).json(), timeout_s=15.0)
        assert alert["severity"] == "warning" and alert["details"]["pid"] == pid, alert
        assert "started again" in alert["message"]
        acknowledged = http.post(f"/alerts/{alert['id']}/acknowledge", headers=CAREGIVER)
        assert acknowledged.status_code == 200, acknowledged.text
        wait_for("it to be resolved", lambda: http.get(f"/alerts/{alert['id']}", headers=VIEWER).json()["state"]
                 == "resolved", timeout_s=15.0)
        assert http.get("/alerts", params={"type": "control_plane_restarted", "state": "all"},
                        headers=VIEWER).json()[0]["id"] == alert["id"]  # raised once


def test_kill_9_of_the_service_takes_its_control_plane_with_it(server: LiveServer) -> None:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        _, trip_id = start_trip(http)
    [(_, pid)] = control_planes(server)
    server.kill()
    # No chair is left driven by an orphan: the child gets SIGKILL with its parent.
    wait_for("the control plane to die", lambda: not alive(pid), timeout_s=5.0)
    stored = sqlite3.connect(server.database)
    status = stored.execute("SELECT status FROM trips WHERE id = ?", (trip_id,)).fetchone()[0]
    stored.close()
    assert status == "running"  # nobody wrote an ending: the next start finds it and says so


def test_the_control_plane_is_a_process_unless_set_otherwise(monkeypatch: pytest.MonkeyPatch) -> None:
    assert Settings().control_plane == ControlPlaneMode.PROCESS
    monkeypatch.setenv("WHEELCHAIR_NAV_CONTROL_PLANE", "thread")
    assert Settings().control_plane == ControlPlaneMode.THREAD
    monkeypatch.setenv("WHEELCHAIR_NAV_CONTROL_PLANE", "fork")
    with pytest.raises(ValueError, match="control_plane"):
        Settings()
