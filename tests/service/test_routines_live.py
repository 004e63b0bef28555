"""Routines end to end on the real server: uvicorn subprocesses on free loopback ports, one SQLite file.

Chairs run 20× real time; the scheduler's lease lasts 2 s and it polls 4× a second, so takeovers and
retries happen within a few seconds. Every wait has a deadline.
"""

from __future__ import annotations

import datetime as dt
import signal
import sqlite3
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY, corridor_plan
from .live_server import LiveServer
from .live_server import wait_for as _wait_for

pytestmark = pytest.mark.live

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}


def _env(grace_s: float) -> dict[str, str]:
    return {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_TIME_SCALE": "20",
        "WHEELCHAIR_NAV_CONTROL_HZ": "40",
        "WHEELCHAIR_NAV_TELEMETRY_FLUSH_S": "0.1",
        "WHEELCHAIR_NAV_SCHEDULER_LEASE_S": "2",
        "WHEELCHAIR_NAV_SCHEDULER_POLL_S": "0.25",
        "WHEELCHAIR_NAV_ROUTINE_RETRY_S": "0.5",
        "WHEELCHAIR_NAV_ROUTINE_GRACE_S": str(grace_s),
        "WHEELCHAIR_NAV_ARRIVE_BY_MARGIN_S": "0.5",
        # Fired at the departure, not ahead of it (ROUTINE_LEAD_S): these tests time the firing itself.
        "WHEELCHAIR_NAV_ROUTINE_LEAD_S": "0",
    }


@pytest.fixture
def start(tmp_path: Path) -> Iterator[Callable[..., LiveServer]]:
    started: list[LiveServer] = []

    def launch(grace_s: float = 30.0, name: str = "server") -> LiveServer:
        server = LiveServer(tmp_path / "live.db", _env(grace_s), tmp_path / f"{name}.log")
        started.append(server)
        return server.start()

    yield launch
    for server in started:
        server.kill()


def _setup(http: httpx.Client) -> list[int]:
    body = corridor_plan()
    # A third place to go: each destination has one spot, and a chair standing on one keeps it taken.
    body["destinations"].append({"name": "Porch", "x": 3.0, "y": 1.8})
    plan = http.post("/floorplans", json=body, headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    chair_ids = []
    for name, y in (("chair-1", 0.0), ("chair-2", 1.5)):
        chair = http.post(
            "/chairs",
            json={"name": name, "floorplan_id": plan.json()["id"], "pose": {"x": 0.0, "y": y, "theta": 0.0}},
            headers=CAREGIVER,
        )
        assert chair.status_code == 201, chair.text
        chair_ids.append(chair.json()["id"])
    return chair_ids


def _in(seconds: float) -> dt.datetime:
    return dt.datetime.now(dt.UTC) + dt.timedelta(seconds=seconds)


def _routine(http: httpx.Client, chair_id: int, when: dt.datetime, **fields: Any) -> dict[str, Any]:
    body = {"chair_id": chair_id, "destination": "Dining room", "schedule": {"at": when.isoformat()}, **fields}
    response = http.post("/routines", json=body, headers=CAREGIVER)
    assert response.status_code == 201, response.text
    return response.json()


def _trips(http: httpx.Client, routine_id: int) -> list[dict[str, Any]]:
    response = http.get("/trips", params={"routine_id": routine_id}, headers=VIEWER)
    assert response.status_code == 200, response.text
    return response.json()["items"]


def _finished_trip(http: httpx.Client, routine_id: int, timeout_s: float = 30.0) -> dict[str, Any]:
    def done() -> dict[str, Any] | None:
        trips = _trips(http, routine_id)
        return trips[0] if trips and trips[0]["status"] in FINAL else None

    return _wait_for(f"a finished trip of routine {routine_id}", done, timeout_s)


def _agenda_item(http: httpx.Client, routine_id: int) -> dict[str, Any] | None:
    items = http.get("/agenda", params={"timezone": "UTC"}, headers=VIEWER).json()["items"]
    mine = [item for item in items if item["routine_id"] == routine_id]
    assert len(mine) <= 1, mine
    return mine[0] if mine else None


def _lease_holder_pid(database: Path) -> int | None:
    connection = sqlite3.connect(database)
    try:
        row = connection.execute("SELECT holder, expires_at FROM scheduler_lease WHERE name = 'routines'").fetchone()
    finally:
        connection.close()
    return None if row is None or row[0] is None else int(row[0].split(":")[1])


def test_a_one_shot_makes_exactly_one_trip_and_a_stopped_chair_is_missed(start: Callable[..., LiveServer]) -> None:
    server = start(grace_s=3.0)
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        chair_one, chair_two = _setup(http)
        assert http.post(f"/chairs/{chair_two}/stop", json={"reason": "wheel check"}, headers=CAREGIVER).is_success

        arrive = _in(5.0)
        lunch = _routine(http, chair_one, arrive, label="Lunch")  # arrive_by (the default)
        stopped = _routine(http, chair_two, _in(1.0), destination="Lounge", mode="depart_at")
        leaves = dt.datetime.fromisoformat(lunch["expected_departure"])
        assert lunch["eta_s"] > 0
        assert (arrive - leaves).total_seconds() == pytest.approx(lunch["eta_s"] + 0.5, abs=0.01)

        trip = _finished_trip(http, lunch["id"])
        assert trip["status"] == "succeeded", trip
        assert (trip["source"], trip["routine_id"]) == ("routine", lunch["id"])
        assert trip["destination"]["name"] == "Dining room"
        # Made (and pre-flighted) ahead of its departure (ROUTINE_LEAD_S), the chair set off on time.
        created = dt.datetime.fromisoformat(trip["created_at"])
        started = dt.datetime.fromisoformat(trip["started_at"])
        assert created <= leaves + dt.timedelta(seconds=0.5), (created, leaves)
        assert -0.3 < (started - leaves).total_seconds() < 1.0, (started, leaves)
        assert dt.datetime.fromisoformat(trip["finished_at"]) < arrive + dt.timedelta(seconds=1.5)  # there by then

        missed = _wait_for(
            "the stopped chair's occurrence to be missed",
            lambda: (item := _agenda_item(http, stopped["id"])) and item["outcome"] == "missed" and item,
        )
        assert missed["reason"] == "chair stopped" and "wheel check" in missed["detail"]
        time.sleep(1.0)  # several more polls: still one trip, none for the stopped chair
        assert len(_trips(http, lunch["id"])) == 1
        assert _trips(http, stopped["id"]) == []
        item = _agenda_item(http, lunch["id"])
        assert item is not None and (item["outcome"], item["trip_id"], item["trip_status"]) == (
            "trip",
            trip["id"],
            "succeeded",
        )


def test_two_servers_on_one_database_make_one_trip_per_occurrence(
    start: Callable[..., LiveServer], tmp_path: Path
) -> None:
    first = start(name="first")
    second = start(name="second")
    with (
        httpx.Client(base_url=first.url, timeout=10.0) as one,
        httpx.Client(base_url=second.url, timeout=10.0) as two,
    ):
        chair_one, chair_two = _setup(one)
        # Far enough ahead for both requests to be in before it (each routine's ETA is a pre-flight; on a loaded
        # CI machine, soon after start-up, the second came in after 3 s: 422 "in the past", 2026-12-21).
        when = _in(8.0)
        # Each server is asked for one routine; only the lease holder fires, for both.
        a = _routine(two, chair_one, when, mode="depart_at")
        b = _routine(one, chair_two, when, mode="depart_at", destination="Lounge")
        for routine in (a, b):
            assert _finished_trip(one, routine["id"])["status"] == "succeeded"
        time.sleep(1.0)
        assert [len(_trips(one, a["id"])), len(_trips(two, b["id"]))] == [1, 1]
        assert [(_agenda_item(two, r["id"]) or {}).get("outcome") for r in (a, b)] == ["trip", "trip"]

        # The lease holder dies; the other takes over when the lease lapses and fires the next one.
        holder_pid = _lease_holder_pid(tmp_path / "live.db")
        leader, survivor = (first, two) if holder_pid == first.process.pid else (second, one)  # type: ignore[union-attr]
        assert holder_pid == leader.process.pid  # type: ignore[union-attr]
        leader.kill()
        c = _routine(survivor, chair_one, _in(1.0), mode="depart_at", destination="Porch")
        assert _finished_trip(survivor, c["id"])["status"] == "succeeded"
        assert len(_trips(survivor, c["id"])) == 1
        assert _lease_holder_pid(tmp_path / "live.db") != holder_pid


def test_a_routine_created_before_kill_9_fires_after_the_restart(start: Callable[..., LiveServer]) -> None:
    server = start(grace_s=5.0, name="before")
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        chair_one, chair_two = _setup(http)
        killed_at = _in(0.0)
        lost = _routine(http, chair_two, _in(0.8), mode="depart_at", destination="Lounge")  # falls in the downtime
        # Due well after the restart begins (6.5 s): the occurrence must still be within its grace (5 s) when the
        # new scheduler first looks, so this is how long a restart may take. A start-up took 8 s here on an idle
        # machine, and 16 s in a loaded CI run (2026-12-21; due at 12 s, it was missed).
        kept = _routine(http, chair_one, _in(20.0), mode="depart_at")
        server.kill()  # kill -9 before either is due
    assert server.process is not None and server.process.returncode == -signal.SIGKILL

    time.sleep(max(0.0, (killed_at + dt.timedelta(seconds=6.5) - dt.datetime.now(dt.UTC)).total_seconds()))
    restarted = start(grace_s=5.0, name="after")
    with httpx.Client(base_url=restarted.url, timeout=10.0) as http:
        trip = _finished_trip(http, kept["id"])
        assert trip["status"] == "succeeded", trip
        assert len(_trips(http, kept["id"])) == 1

        item = _wait_for("the lost occurrence in the agenda", lambda: _agenda_item(http, lost["id"]))
        assert (item["outcome"], item["reason"]) == ("missed", "service down"), item
        assert _trips(http, lost["id"]) == []
