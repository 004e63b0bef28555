"""Several chairs on one floor through the service: spots, 409 or a queue when they are all taken, what a
waiting trip says, no chair registered or sent onto another, and chairs that never touch."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from .conftest import CAREGIVER, CHAIR_PROFILE, VIEWER, navigate, wait_for_trip

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
R_W = math.hypot(CHAIR_PROFILE["wheelbase"] / 2, CHAIR_PROFILE["eta"] + CHAIR_PROFILE["wheel_radius"])


def two_rooms(**changes: Any) -> dict[str, Any]:
    """A 14 m × 8 m floor split by a wall with one door (1.5 m): two chairs cannot pass in it."""
    t = 0.2
    walls = [
        {"x1": 0, "y1": 0, "x2": 14, "y2": 0, "thickness": t, "label": "outer wall"},
        {"x1": 14, "y1": 0, "x2": 14, "y2": 8, "thickness": t, "label": "outer wall"},
        {"x1": 14, "y1": 8, "x2": 0, "y2": 8, "thickness": t, "label": "outer wall"},
        {"x1": 0, "y1": 8, "x2": 0, "y2": 0, "thickness": t, "label": "outer wall"},
        {"x1": 7, "y1": 0, "x2": 7, "y2": 3.2, "thickness": 0.12, "label": "middle wall"},
        {"x1": 7, "y1": 4.8, "x2": 7, "y2": 8, "thickness": 0.12, "label": "middle wall"},
    ]
    plan: dict[str, Any] = {
        "name": "Two rooms",
        "units": "m",
        "obstacles": [{"x": 11.0, "y": 6.5, "radius": 0.4, "label": "table"}],
        "walls": walls,
        "destinations": [
            {"name": "West room", "x": 2.5, "y": 4.0},
            {"name": "East room", "x": 11.0, "y": 4.0,
             "spots": [{"x": 11.0, "y": 5.2, "theta": math.pi / 2}, {"x": 12.4, "y": 2.0, "theta": 0.0}]},
        ],
        "chair": dict(CHAIR_PROFILE),
        "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0},
    }
    plan.update(changes)
    return plan


def setup(client: TestClient, poses: list[tuple[float, float, float]]) -> tuple[int, list[dict[str, Any]]]:
    plan = client.post("/floorplans", json=two_rooms(), headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    chairs = []
    for k, (x, y, theta) in enumerate(poses):
        body = {"name": f"chair-{k + 1}", "floorplan_id": plan.json()["id"], "pose": {"x": x, "y": y, "theta": theta}}
        created = client.post("/chairs", json=body, headers=CAREGIVER)
        assert created.status_code == 201, created.text
        chairs.append(created.json())
    return plan.json()["id"], chairs


def test_spots_are_taken_in_order_then_409_then_a_queue(client: TestClient) -> None:
    plan_id, (one, two, three) = setup(client, [(2.0, 1.5, 0.0), (1.2, 5.3, 0.0), (2.8, 6.6, 0.0)])
    first = navigate(client, one["id"], destination="east room")
    second = navigate(client, two["id"], destination="East room")
    trips = [client.get(f"/trips/{t['trip_id']}", headers=VIEWER).json() for t in (first, second)]
    assert [t["spot"]["index"] for t in trips] == [0, 1]
    assert (trips[0]["spot"]["x"], trips[0]["spot"]["y"]) == (11.0, 5.2)
    assert trips[0]["destination"] == {"name": "East room", "x": 11.0, "y": 5.2}

    full = client.post("/navigate", json={"chair_id": three["id"], "destination": "East room"}, headers=CAREGIVER)
    assert full.status_code == 409
    assert full.json()["detail"].startswith("all 2 spots at East room are taken")
    assert client.get(f"/chairs/{three['id']}", headers=VIEWER).json()["status"] == "idle"  # nothing changed

    states = client.get(f"/floorplans/{plan_id}/spots", headers=VIEWER).json()["spots"]
    east = [s for s in states if s["destination"] == "East room"]
    assert [(s["state"], s["chair_id"], s["trip_id"]) for s in east] == [
        ("claimed", one["id"], first["trip_id"]), ("claimed", two["id"], second["trip_id"])]
    west = [s for s in states if s["destination"] == "West room"]
    assert [(s["index"], s["x"], s["y"], s["state"]) for s in west] == [(0, 2.5, 4.0, "free")]

    queued = navigate(client, three["id"], destination="East room", wait=True)
    waiting = wait_for_trip(client, queued["trip_id"], {"queued"})
    assert waiting["spot"] is None
    assert waiting["waiting_for"].startswith("waiting for a free spot at East room")
    # The first chair gives its spot up: the queued trip takes it and goes.
    client.post(f"/trips/{first['trip_id']}/cancel", headers=CAREGIVER)
    running = wait_for_trip(client, queued["trip_id"], {"running"} | FINAL, timeout_s=20)
    assert running["status"] == "running", running
    assert running["spot"]["index"] == 0 and running["waiting_for"] is None
    for trip_id in (second["trip_id"], queued["trip_id"]):
        assert wait_for_trip(client, trip_id, FINAL, timeout_s=90)["status"] == "succeeded"
    chairs = {c["id"]: c for c in client.get("/chairs", headers=VIEWER).json()}
    at_spot = chairs[three["id"]]["pose"]
    assert math.hypot(at_spot["x"] - 11.0, at_spot["y"] - 5.2) < 0.1
    assert abs(math.remainder(at_spot["theta"] - math.pi / 2, 2 * math.pi)) <= math.radians(5)
    states = client.get(f"/floorplans/{plan_id}/spots", headers=VIEWER).json()["spots"]
    assert [s["state"] for s in states if s["destination"] == "East room"] == ["occupied", "occupied"]


def test_no_chair_is_registered_on_or_sent_to_another(client: TestClient) -> None:
    plan_id, (one, two) = setup(client, [(2.0, 2.0, 0.0), (2.5, 4.0, 0.0)])
    on_top = client.post("/chairs", json={"name": "late", "floorplan_id": plan_id, "pose": {"x": 2.4, "y": 2.3}},
                         headers=CAREGIVER)
    assert on_top.status_code == 422
    assert on_top.json()["detail"][0]["loc"] == ["body", "pose"]
    assert f"chair {one['id']}" in on_top.json()["detail"][0]["msg"]
    # The West room's one spot is where chair 2 stands.
    taken = client.post("/navigate", json={"chair_id": one["id"], "destination": "West room"}, headers=CAREGIVER)
    assert taken.status_code == 409 and "all 1 spot at West room are taken" in taken.json()["detail"]
    point = client.post("/navigate", json={"chair_id": one["id"], "x": 2.6, "y": 3.6}, headers=CAREGIVER)
    assert point.status_code == 409 and f"chair {two['id']} stands at" in point.json()["detail"]
    bound = navigate(client, two["id"], x=10.0, y=2.0)
    near = client.post("/navigate", json={"chair_id": one["id"], "x": 10.3, "y": 2.2}, headers=CAREGIVER)
    assert near.status_code == 409 and "is on its way to" in near.json()["detail"]
    client.post(f"/trips/{bound['trip_id']}/cancel", headers=CAREGIVER)


def test_a_chair_waiting_for_a_doorway_says_so_and_both_arrive(client: TestClient) -> None:
    _, (west, east) = setup(client, [(5.0, 4.0, 0.0), (9.0, 4.3, math.pi)])
    going_east = navigate(client, west["id"], x=11.5, y=3.5)
    going_west = navigate(client, east["id"], destination="West room")
    seen: set[str] = set()
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        trips = [client.get(f"/trips/{t['trip_id']}", headers=VIEWER).json() for t in (going_east, going_west)]
        seen.update(t["waiting_for"] for t in trips if t["waiting_for"])
        if all(t["status"] in FINAL for t in trips):
            break
        time.sleep(0.05)
    assert [t["status"] for t in trips] == ["succeeded", "succeeded"], trips
    assert any(text.startswith("waiting for chair") and "middle wall" in text for text in seen), seen
    assert max(t["waited_s"] for t in trips) > 0
    assert_never_touched(client, [t["id"] for t in trips], 2 * R_W)


def assert_never_touched(client: TestClient, trip_ids: list[int], needed: float) -> None:
    """The chairs' centres, interpolated on one clock from their telemetry, stay more than r_i + r_j apart."""
    tracks = []
    for trip_id in trip_ids:
        trip = client.get(f"/trips/{trip_id}", headers=VIEWER).json()
        samples = client.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"]
        started = np.datetime64(trip["started_at"].rstrip("Z")).astype("datetime64[us]").astype(float) / 1e6
        t = started + np.array([s["t"] for s in samples]) / 10.0  # telemetry t is chair-clock (time scale 10)
        tracks.append((t, np.array([s["x"] for s in samples]), np.array([s["y"] for s in samples])))
    clock = np.linspace(max(tr[0][0] for tr in tracks), min(tr[0][-1] for tr in tracks), 4000)
    a, b = ([np.interp(clock, tr[0], tr[k]) for k in (1, 2)] for tr in tracks)
    assert float(np.min(np.hypot(a[0] - b[0], a[1] - b[1]))) > needed


def test_many_chairs_through_the_api_each_get_their_own_place(client: TestClient,
                                                              make_chair: Callable[..., dict[str, Any]]) -> None:
    # The corridor plan's three destinations have one spot each: three chairs, three places.
    chairs = [make_chair(x=x, y=y) for x, y in ((1.5, 1.5), (1.5, -1.5), (4.5, 1.5))]
    sent = [navigate(client, chair["id"], destination=name)["trip_id"]
            for chair, name in zip(chairs, ("Lounge", "Dining room", "Garden"), strict=True)]
    results = [wait_for_trip(client, trip_id, FINAL, timeout_s=90) for trip_id in sent]
    assert [r["status"] for r in results[:2]] == ["succeeded", "succeeded"], results
    assert results[2]["status"] == "failed" and results[2]["preflight"]["status"] == "rejected"


def test_spots_spaced_for_the_plans_chair_are_not_both_given_to_bigger_chairs(client: TestClient) -> None:
    # The plan's spots are 1.2 m apart: room for two of its own chairs (2 r_w = 1.09 m), not for a chair of
    # r_w 0.74 m beside another. The second chair is refused the spot next to the first one's — or queued.
    spots = [{"x": 10.4, "y": 3.0, "theta": 0.0}, {"x": 11.6, "y": 3.0, "theta": 0.0}]
    plan = two_rooms(destinations=[{"name": "West room", "x": 2.5, "y": 4.0},
                                   {"name": "East room", "x": 11.0, "y": 3.0, "spots": spots}])
    created = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert created.status_code == 201, created.text
    big = {"wheelbase": 0.7, "wheel_radius": 0.2, "eta": 0.45, "max_wheel_speed": 5.0}
    chairs = []
    for k, (x, y, profile) in enumerate([(9.0, 6.0, big), (12.5, 6.0, None)]):
        body: dict[str, Any] = {"name": f"chair-{k + 1}", "floorplan_id": created.json()["id"],
                                "pose": {"x": x, "y": y, "theta": -math.pi / 2}}
        if profile is not None:
            body["profile"] = profile
        response = client.post("/chairs", json=body, headers=CAREGIVER)
        assert response.status_code == 201, response.text
        chairs.append(response.json())
    first = navigate(client, chairs[0]["id"], destination="East room")
    assert client.get(f"/trips/{first['trip_id']}", headers=VIEWER).json()["spot"]["index"] == 0
    second = client.post("/navigate", json={"chair_id": chairs[1]["id"], "destination": "East room"},
                         headers=CAREGIVER)
    assert second.status_code == 409, second.text
    assert second.json()["detail"].startswith("all 2 spots at East room are taken")
    # Neither may a point beside the big chair's spot be asked for by coordinates.
    beside = client.post("/navigate", json={"chair_id": chairs[1]["id"], "x": 11.6, "y": 3.0}, headers=CAREGIVER)
    assert beside.status_code == 409 and "is on its way to" in beside.json()["detail"]
    client.post(f"/trips/{first['trip_id']}/cancel", headers=CAREGIVER)
    wait_for_trip(client, first["trip_id"], FINAL)
