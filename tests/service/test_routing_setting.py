"""The ROUTING setting: on (default) the pre-flight plans a route round obstacles; off, the paper's plain
controller drives straight at the goal and is trapped behind the hedge, so the trip fails before moving."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from service.app import create_app

from .conftest import CAREGIVER, VIEWER, corridor_plan, make_settings, navigate, wait_for_trip

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
BEHIND_THE_HEDGE = {"x": 9.0, "y": 0.0}  # the hedge of disks across the corridor at x = 8 m


def _trip_behind_the_hedge(database: Path, routing: bool) -> tuple[dict, dict]:
    with TestClient(create_app(make_settings(database, routing=routing)), base_url="http://127.0.0.1") as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        body = {"name": "chair-1", "floorplan_id": plan_id, "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}
        chair = client.post("/chairs", json=body, headers=CAREGIVER).json()
        trip = wait_for_trip(client, navigate(client, chair["id"], **BEHIND_THE_HEDGE)["trip_id"], FINAL, 60.0)
        return trip, client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()


def test_routing_on_goes_round_the_hedge(tmp_path: Path) -> None:
    trip, chair = _trip_behind_the_hedge(tmp_path / "on.db", routing=True)
    assert trip["status"] == "succeeded", trip
    assert abs(chair["pose"]["x"] - 9.0) < 0.05


def test_routing_off_fails_in_pre_flight_and_the_chair_stays_put(tmp_path: Path) -> None:
    trip, chair = _trip_behind_the_hedge(tmp_path / "off.db", routing=False)
    assert trip["status"] == "failed", trip
    assert "stalled" in trip["reason"]
    assert chair["pose"] == {"x": 0.0, "y": 0.0, "theta": 0.0}
