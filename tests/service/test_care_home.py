"""A routed trip through the shipped care home: walls and furniture are never touched, limits never passed."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from floorplans import load_plan
from service.app import create_app
from service.planning import ChairSize, position_clearance_problem
from service.tools.demo import DEMO_CHAIRS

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

    size = ChairSize.of(**plan.chair.model_dump(exclude={"comfort"}), comfort=plan.chair.comfort)
    # The straight line crosses walls; the chair went round them.
    assert trip["preflight"]["path_length"] > 1.2 * math.hypot(dining.x - bedroom.x, dining.y - bedroom.y)
    touching = [s for s in samples if position_clearance_problem(plan, size.protective_radius, s["x"], s["y"])]
    assert touching == []
    limit = plan.chair.max_wheel_speed + 1e-9
    assert all(abs(s["v_right"]) <= limit and abs(s["v_left"]) <= limit for s in samples)


def test_the_shipped_care_home_has_spots_for_its_tables_rooms_and_chairs() -> None:
    # Issue 9: at least 8 places at the dining-room tables, 6 in the lounge, exactly 1 per bedroom, and a parking
    # area by the nurse station with a place for every chair the home ships with (the demo's).
    plan = load_plan("care_home")
    assert plan.chair is not None
    r_w = plan.chair.protective_radius

    def spots(name: str) -> list[tuple[float, float, float | None]]:
        destination = plan.destination(name)
        assert destination.spots is not None, name  # listed, not just the destination's point
        return destination.spot_poses()

    dining = spots("dining room")
    assert len(dining) >= 8
    tables = [
        o
        for o in plan.obstacles
        if o.label is not None and o.label.startswith("dining table") and not o.label.endswith("chair")
    ]
    assert len(tables) == 4
    for x, y, theta in dining:  # each at a table, facing it
        table = min(tables, key=lambda o: math.dist((o.x, o.y), (x, y)))
        assert math.dist((table.x, table.y), (x, y)) < table.radius + r_w + 0.6, (x, y)
        assert theta is not None
        assert abs(math.remainder(math.atan2(table.y - y, table.x - x) - theta, 2 * math.pi)) < math.radians(10)
    assert len(spots("lounge")) == 6
    bedrooms = [d for d in plan.destinations if d.name.startswith("bedroom ")]
    assert len(bedrooms) == 6
    assert [len(spots(d.name)) for d in bedrooms] == [1] * 6
    park = spots("chair park")
    assert len(park) >= len(DEMO_CHAIRS)
    # Near the nurse station: in the bay beyond its east wall, within a few metres of its desk.
    nurse = plan.destination("nurse station")
    [east_wall] = [w for w in plan.walls if w.label == "nurse station wall" and w.x1 == w.x2]
    assert east_wall.x1 > nurse.x
    for x, y, _ in park:
        assert x > east_wall.x1 and min(east_wall.y1, east_wall.y2) < y < max(east_wall.y1, east_wall.y2), (x, y)
        assert math.dist((x, y), (nurse.x, nurse.y)) < 9.0


@pytest.mark.timing  # the live trip's driving time within 5 % of its pre-flight's
def test_speed_shaping_setting_drives_the_chairs_comfort_limits(tmp_path: Path) -> None:
    """WHEELCHAIR_NAV_SPEED_SHAPING on (the default): the pre-flight and the live trip follow the chair's comfort
    limits (a trip quicker, never above its cruise speed, no wheel backwards but in a turn in place); off: the
    paper's speeds."""
    plan = load_plan("care_home")
    assert plan.chair is not None
    entrance = plan.destination("entrance")
    results = {}
    for shaping in (False, True):
        settings = make_settings(tmp_path / f"shaping-{shaping}.db", time_scale=20.0, speed_shaping=shaping)
        with TestClient(create_app(settings)) as client:
            plan_id = client.post("/floorplans", json=plan.to_dict(), headers=CAREGIVER).json()["id"]
            chair = client.post("/chairs", json={"name": "rosewood-1", "floorplan_id": plan_id,
                                                 "pose": {"x": entrance.x, "y": entrance.y, "theta": 1.5708}},
                                headers=CAREGIVER).json()
            trip_id = navigate(client, chair["id"], destination="Lounge")["trip_id"]
            trip = wait_for_trip(client, trip_id, {"succeeded", "failed", "cancelled"}, timeout_s=60)
            assert trip["status"] == "succeeded", trip
            samples = client.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"]
            results[shaping] = (trip["preflight"]["time_s"], samples)
    plain_time, _ = results[False]
    shaped_time, samples = results[True]
    assert shaped_time < 0.8 * plain_time  # the turn to the spot and the lounge door take their time
    # The pre-flight's time is the live trip's (within 5 %), shaped or not: the same coordinator drives both, on the
    # chair clock; live 0-3 % longer (the first command a tick after the start). Driving time is from the first
    # sample: t counts from started_at, and the chair stands while its start is written (at time scale 20 a
    # 0.28 s write on a busy machine is 5.6 chair-s).
    for preflight_time, driven in results.values():
        driving = driven[-1]["t"] - driven[0]["t"]
        assert abs(driving - preflight_time) <= 0.05 * preflight_time, (driving, driven[0]["t"], preflight_time)
    limits = plan.chair.comfort
    r, s, eta = plan.chair.wheel_radius, plan.chair.wheelbase, plan.chair.eta
    for sample in samples:
        v = 0.5 * r * (sample["v_right"] + sample["v_left"])
        omega = r * (sample["v_right"] - sample["v_left"]) / s
        assert math.hypot(v, eta * omega) <= limits.cruise_speed + 1e-6
        turning_in_place = abs(sample["v_right"] + sample["v_left"]) <= 1e-9 * max(1.0, abs(sample["v_right"]))
        assert turning_in_place or min(sample["v_right"], sample["v_left"]) >= 0.0
