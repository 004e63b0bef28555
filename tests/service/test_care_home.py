"""A routed trip through the shipped care home: walls and furniture are never touched, limits never passed."""

from __future__ import annotations

import math
from pathlib import Path

from fastapi.testclient import TestClient

from floorplans import load_plan
from service.app import create_app
from service.planning import ChairSize, position_clearance_problem

from .conftest import CAREGIVER, VIEWER, make_settings, navigate, wait_for_trip


def test_bedroom_to_dining_room_keeps_clear_of_every_obstacle(tmp_path: Path) -> None:
    plan = load_plan("care_home")
    assert plan.chair is not None
    bedroom, dining = plan.destination("bedroom 1"), plan.destination("dining room")
    with TestClient(create_app(make_settings(tmp_path / "care.db", time_scale=20.0))) as client:
        plan_id = client.post("/floorplans", json=plan.to_dict(), headers=CAREGIVER).json()["id"]
        chair = client.post(
            "/chairs",
            json={"name": "rosewood-1", "floorplan_id": plan_id, "pose": {"x": bedroom.x, "y": bedroom.y}},
            headers=CAREGIVER,
        ).json()
        trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
        trip = wait_for_trip(client, trip_id, {"succeeded", "failed", "cancelled"}, timeout_s=60)
        assert trip["status"] == "succeeded", trip
        # It took the dining room's first spot (a table's far side) and faces the table there.
        spot = trip["spot"]
        first = dining.spot_poses()[0]
        assert (spot["index"], spot["x"], spot["y"], spot["theta"]) == (0, *first)
        assert math.hypot(trip["pose"]["x"] - spot["x"], trip["pose"]["y"] - spot["y"]) < 0.1
        assert abs(math.remainder(trip["pose"]["theta"] - spot["theta"], 2 * math.pi)) <= math.radians(5)
        samples = client.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"]

    size = ChairSize(**plan.chair.model_dump())
    # The straight line crosses walls; the chair went round them.
    assert trip["preflight"]["path_length"] > 1.2 * math.hypot(dining.x - bedroom.x, dining.y - bedroom.y)
    touching = [s for s in samples if position_clearance_problem(plan, size.protective_radius, s["x"], s["y"])]
    assert touching == []
    limit = plan.chair.max_wheel_speed + 1e-9
    assert all(abs(s["v_right"]) <= limit and abs(s["v_left"]) <= limit for s in samples)
