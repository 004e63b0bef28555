"""A chair parked in the only door to a room: a trip into that room fails its pre-flight at once, naming the
parked chair (it does not move by itself), instead of running out the pre-flight's budget."""

from __future__ import annotations

import time

from fastapi.testclient import TestClient

from .conftest import CAREGIVER, CHAIR_PROFILE, navigate, wait_for_trip

# A 12 x 8 m floor split by a wall at x = 6 whose only door is y 3.2-4.8.
ROOMS = {
    "name": "Two rooms",
    "units": "m",
    "obstacles": [],
    "walls": [
        {"x1": 0, "y1": 0, "x2": 12, "y2": 0, "thickness": 0.2},
        {"x1": 12, "y1": 0, "x2": 12, "y2": 8, "thickness": 0.2},
        {"x1": 12, "y1": 8, "x2": 0, "y2": 8, "thickness": 0.2},
        {"x1": 0, "y1": 8, "x2": 0, "y2": 0, "thickness": 0.2},
        {"x1": 6, "y1": 0, "x2": 6, "y2": 3.2, "thickness": 0.12, "label": "dining wall"},
        {"x1": 6, "y1": 4.8, "x2": 6, "y2": 8, "thickness": 0.12, "label": "dining wall"},
    ],
    "destinations": [{"name": "Lounge", "x": 2.0, "y": 4.0}, {"name": "Dining room", "x": 10.0, "y": 4.0}],
    "chair": dict(CHAIR_PROFILE),
    "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0},
}


def test_a_trip_through_a_door_a_parked_chair_blocks_fails_at_once_naming_it(client: TestClient) -> None:
    plan = client.post("/floorplans", json=ROOMS, headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    chairs = []
    for name, pose in (("in-the-door", {"x": 6.0, "y": 4.0, "theta": 1.5708}),
                       ("rider", {"x": 2.0, "y": 4.0, "theta": 0.0})):
        created = client.post("/chairs", json={"name": name, "floorplan_id": plan.json()["id"], "pose": pose},
                              headers=CAREGIVER)
        assert created.status_code == 201, created.text
        chairs.append(created.json()["id"])
    blocker, rider = chairs
    asked = time.monotonic()
    trip = wait_for_trip(client, navigate(client, rider, destination="Dining room")["trip_id"],
                         {"failed", "succeeded", "cancelled"}, timeout_s=60.0)
    took = time.monotonic() - asked
    assert trip["status"] == "failed", trip
    assert trip["reason"].startswith("pre-flight rejected: no way to the goal: "), trip
    assert f"chair {blocker}, parked at (6.0, 4.0)" in trip["reason"], trip
    assert took < 15.0, took  # before: the pre-flight ran out its 20 s budget ("pre-flight timeout")
    # The chair never moved: it stands where it was, idle.
    rider_now = client.get(f"/chairs/{rider}", headers=CAREGIVER).json()
    assert rider_now["status"] == "idle" and abs(rider_now["pose"]["x"] - 2.0) < 1e-6, rider_now
