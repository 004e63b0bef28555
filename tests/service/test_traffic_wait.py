"""WHEELCHAIR_NAV_TRAFFIC_WAIT_S: a trip waits for other chairs at most this long in all, then fails
with that reason — never `stalled` because of a chair, never waiting for ever."""

from __future__ import annotations

import datetime as dt
import math
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from service.settings import Settings

from .conftest import CAREGIVER, TEST_TIME_SCALE, VIEWER, make_settings, navigate, wait_for_trip
from .test_fleet_service import FINAL, setup

#: Chair-clock seconds (the fleet's clock): 2 s of wall time at the tests' time scale of 10.
TRAFFIC_WAIT_S = 20.0


@pytest.fixture
def settings(database_path: Path) -> Settings:
    return make_settings(database_path, traffic_wait_s=TRAFFIC_WAIT_S)


def test_the_default_is_five_minutes_and_the_variable_is_read(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("WHEELCHAIR_NAV_TRAFFIC_WAIT_S", "wheelchair_nav_traffic_wait_s"):
        monkeypatch.delenv(name, raising=False)
    assert Settings().traffic_wait_s == 300.0
    monkeypatch.setenv("WHEELCHAIR_NAV_TRAFFIC_WAIT_S", "42.5")
    assert Settings().traffic_wait_s == 42.5
    monkeypatch.setenv("WHEELCHAIR_NAV_TRAFFIC_WAIT_S", "0")
    with pytest.raises(ValueError, match="traffic_wait_s"):
        Settings()


def test_a_chair_blocked_in_the_only_doorway_fails_the_trip_after_the_wait_limit(client: TestClient) -> None:
    # The two rooms' one door (1.5 m clear, at x = 7 about y = 4) has a chair standing in it: chair 1, whose
    # own trip queues for the West room's one spot, which chair 3 stands on. Chair 1 counts as leaving (it has a
    # trip), so chair 2's pre-flight passes; live, chair 2 drives to the door, finds chair 1 still there, has no
    # other way and waits for it — until the wait limit, when its trip fails with that reason.
    _, (in_door, sent, on_spot) = setup(client, [(7.0, 4.0, 0.0), (11.0, 4.0, math.pi), (2.5, 4.0, 0.0)])
    queued = navigate(client, in_door["id"], destination="West room", wait=True)
    assert wait_for_trip(client, queued["trip_id"], {"queued"})["waiting_for"].startswith(
        "waiting for a free spot at West room"
    )
    trip_id = navigate(client, sent["id"], x=3.0, y=6.5)["trip_id"]
    seen: set[str] = set()
    deadline = time.monotonic() + 60
    while True:
        trip = client.get(f"/trips/{trip_id}", headers=VIEWER).json()
        if trip["waiting_for"]:
            seen.add(trip["waiting_for"])
        if trip["status"] in FINAL:
            break
        assert time.monotonic() < deadline, trip
        time.sleep(0.05)
    assert trip["status"] == "failed", trip
    assert trip["preflight"]["status"] == "arrived"  # it failed live, not in the pre-flight
    reason = trip["reason"]
    assert f"longer than the traffic wait limit of {TRAFFIC_WAIT_S:.0f} s" in reason, reason
    assert f"chair {in_door['id']}" in reason and "to move out of the way" in reason, reason
    assert any(f"waiting for chair {in_door['id']}" in text for text in seen), seen
    assert trip["waited_s"] >= TRAFFIC_WAIT_S
    # It gave up within a few ticks of the limit, counted on the chairs' clock (the service runs ×10).
    started, ended = (dt.datetime.fromisoformat(trip[key]) for key in ("started_at", "finished_at"))
    assert (ended - started).total_seconds() < (TRAFFIC_WAIT_S + 60.0) / TEST_TIME_SCALE + 2.0
    chairs = {c["id"]: c for c in client.get("/chairs", headers=VIEWER).json()}
    assert chairs[sent["id"]]["status"] == "idle"
    assert math.hypot(chairs[in_door["id"]]["pose"]["x"] - 7.0, chairs[in_door["id"]]["pose"]["y"] - 4.0) < 1e-6
    assert chairs[on_spot["id"]]["status"] == "idle"
    client.post(f"/trips/{queued['trip_id']}/cancel", headers=CAREGIVER)
