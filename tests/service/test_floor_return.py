"""A floor that comes back to a process which drove it before: its chairs start from the stored poses, never
from what this process last had in memory (another process may have driven them meanwhile)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.app import create_app
from service.control.local import STRANDED_AFTER_S
from service.settings import Settings

from .conftest import CAREGIVER, VIEWER, corridor_plan, make_settings, navigate, run_sql, wait_for_trip


def test_a_simulated_chair_starts_from_its_stored_pose_after_another_process_moved_it(
        client: TestClient, chair: dict[str, Any], settings: Settings) -> None:
    first = wait_for_trip(client, navigate(client, chair["id"], destination="Dining room")["trip_id"], {"succeeded"})
    assert abs(first["pose"]["x"] - 6.0) < 0.1
    # Another process drove the chair back to the lounge end (its trip written, the chair stored there).
    run_sql(settings, "UPDATE chairs SET pose_x = 0.5, pose_y = 0.0, pose_theta = 3.1416 WHERE id = :id",
            {"id": chair["id"]})
    second = navigate(client, chair["id"], x=1.5, y=0.0)
    trip = wait_for_trip(client, second["trip_id"], {"succeeded", "failed"})
    samples = client.get(f"/trips/{trip['id']}/telemetry", headers=VIEWER).json()["samples"]
    # It left from where the database said (0.5, 0), not from (6, 0) where this process had last seen it.
    assert abs(samples[0]["x"] - 0.5) < 0.05 and abs(samples[0]["y"]) < 0.05, samples[0]
    assert trip["status"] == "succeeded", trip


def test_giving_a_floor_up_drops_its_chairs_drivers(client: TestClient, chair: dict[str, Any], app: FastAPI,
                                                     plan_id: int) -> None:
    wait_for_trip(client, navigate(client, chair["id"], destination="Dining room")["trip_id"], {"succeeded"})
    runner = app.state.control_plane
    assert runner.drivers.get(chair["id"]) is not None
    runner.drop_floor(plan_id, "test: another process took the floor")
    deadline = time.monotonic() + 5.0
    while runner.drivers.get(chair["id"]) is not None:
        assert time.monotonic() < deadline, "the dropped floor's driver was kept"
        time.sleep(0.02)
    # The next trip makes a driver anew, from the stored pose.
    trip = wait_for_trip(client, navigate(client, chair["id"], destination="Lounge")["trip_id"],
                         {"succeeded", "failed"})
    assert trip["status"] == "succeeded", trip
    assert client.get(f"/chairs/{chair['id']}", headers=CAREGIVER).json()["status"] == "idle"


def test_queued_trips_of_a_floor_given_up_and_kept_are_driven_on(tmp_path: Path) -> None:
    """A stall that cost the floor's deadline but not its lease: the floor is given up in memory, the lease is
    renewed after. The queued trips must be driven on, not failed as stranded by this process's supervisor."""
    app = create_app(make_settings(tmp_path / "stall.db", max_driving_chairs=1, supervisor_s=0.5))
    with TestClient(app, base_url="http://127.0.0.1") as client:
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        chairs = [client.post("/chairs", json={"name": f"c{k}", "floorplan_id": plan,
                                               "pose": {"x": 0.0, "y": y, "theta": 0.0}},
                              headers=CAREGIVER).json()["id"] for k, y in enumerate((0.0, 1.4, -1.4))]
        first = navigate(client, chairs[0], destination="Dining room")["trip_id"]
        wait_for_trip(client, first, {"running"})
        queued = [navigate(client, chair, x=4.5, y=y)["trip_id"] for chair, y in zip(chairs[1:], (1.4, -1.4),
                                                                                     strict=True)]
        time.sleep(0.5)
        assert [client.get(f"/trips/{t}", headers=VIEWER).json()["status"] for t in queued] == ["queued"] * 2
        app.state.control_plane.drop_floor(plan, "test: the floor's deadline passed during a stall")
        assert wait_for_trip(client, first, {"interrupted", "succeeded"})["status"] == "interrupted"
        # Past STRANDED_AFTER_S, with the supervisor looking every 0.5 s: driven on, one at a time.
        for trip_id in queued:
            trip = wait_for_trip(client, trip_id, {"succeeded", "failed", "cancelled", "interrupted"},
                                 timeout_s=STRANDED_AFTER_S + 40.0)
            assert trip["status"] == "succeeded", trip
