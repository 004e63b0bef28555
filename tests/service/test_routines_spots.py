"""A routine whose destination is full queues for a spot within its grace period: its trip waits,
saying for what, starts as soon as a spot is free, and fails with the reason once the grace period is over.
In process (TestClient: real app, scheduler and runner on a temporary SQLite), on the corridor plan, whose
Dining room has one spot (its point)."""

from __future__ import annotations

import datetime as dt
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.settings import Settings

from .conftest import CAREGIVER, VIEWER, make_settings, navigate, wait_for_trip

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
GRACE_S = 6.0  # wall-clock seconds after its departure a routine's trip may still wait for a spot


@pytest.fixture
def settings(database_path: Path) -> Settings:
    """A scheduler that looks often, and a short grace period."""
    return make_settings(
        database_path, time_scale=20.0, scheduler_poll_s=0.2, routine_retry_s=0.5, routine_grace_s=GRACE_S
    )


def fire_soon(client: TestClient, chair_id: int, seconds: float = 1.0) -> int:
    """A one-shot routine of the chair to the Dining room, leaving in ``seconds``; its id."""
    at = (dt.datetime.now(dt.UTC) + dt.timedelta(seconds=seconds)).isoformat()
    body = {"chair_id": chair_id, "destination": "Dining room", "schedule": {"at": at}, "mode": "depart_at"}
    response = client.post("/routines", json=body, headers=CAREGIVER)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def routine_trip(client: TestClient, routine_id: int, timeout_s: float = 20.0) -> dict[str, Any]:
    """The trip the routine made, once it fired."""
    deadline = time.monotonic() + timeout_s
    while True:
        items = client.get("/trips", params={"routine_id": routine_id}, headers=VIEWER).json()["items"]
        if items:
            [trip] = items
            return trip
        assert time.monotonic() < deadline, "the routine did not fire"
        time.sleep(0.1)


def test_a_routine_to_a_full_destination_waits_for_a_spot_then_goes_or_fails_after_the_grace(
    client: TestClient, make_chair: Callable[..., dict[str, Any]]
) -> None:
    sitter = make_chair(x=6.0, y=0.0)  # on the Dining room's one spot
    resident = make_chair(x=1.5, y=1.5)
    queued = routine_trip(client, fire_soon(client, resident["id"]))
    waiting = wait_for_trip(client, queued["id"], {"queued"})
    assert waiting["source"] == "routine" and waiting["spot"] is None
    assert waiting["waiting_for"].startswith("waiting for a free spot at Dining room"), waiting
    assert "all 1 spot at Dining room are taken" in waiting["waiting_for"]
    time.sleep(1.0)  # a few of the runner's looks: the spot is still taken, the trip still waits
    still = client.get(f"/trips/{queued['id']}", headers=VIEWER).json()
    assert (still["status"], still["waiting_for"]) == ("queued", waiting["waiting_for"])

    # The chair on the spot leaves: the routine's trip takes the spot and goes, well within its grace period.
    leaving = navigate(client, sitter["id"], destination="Lounge")
    started = wait_for_trip(client, queued["id"], {"running"} | FINAL, timeout_s=GRACE_S)
    assert started["status"] == "running", started
    assert started["spot"]["index"] == 0 and started["waiting_for"] is None
    assert wait_for_trip(client, queued["id"], FINAL, timeout_s=90)["status"] == "succeeded"
    assert wait_for_trip(client, leaving["trip_id"], FINAL, timeout_s=90)["status"] == "succeeded"
    pose = client.get(f"/chairs/{resident['id']}", headers=VIEWER).json()["pose"]
    assert math.hypot(pose["x"] - 6.0, pose["y"]) < 0.1

    # Now the resident sits on the spot, and stays: the next routine's trip waits out its grace period, then fails.
    late = make_chair(x=4.5, y=1.5)
    fired_at = time.monotonic()
    queued = routine_trip(client, fire_soon(client, late["id"]))
    assert wait_for_trip(client, queued["id"], {"queued"})["waiting_for"].startswith(
        "waiting for a free spot at Dining room"
    )
    failed = wait_for_trip(client, queued["id"], FINAL, timeout_s=GRACE_S + 15)
    assert failed["status"] == "failed", failed
    assert failed["reason"].startswith("its place did not become free in time: waiting for a free spot at Dining room")
    assert failed["started_at"] is None and failed["spot"] is None  # it never moved
    assert time.monotonic() - fired_at >= GRACE_S  # not before its grace period was over
    chair = client.get(f"/chairs/{late['id']}", headers=VIEWER).json()
    assert chair["status"] == "idle" and (chair["pose"]["x"], chair["pose"]["y"]) == (4.5, 1.5)
