"""Several chairs on the shipped care home, end to end: the real service (uvicorn) in a subprocess on
127.0.0.1, chairs sent at the same moment; their telemetry, put on one clock, must never bring two
protective disks together (the measured 0.074 m head-on of the issue), and waits must say why."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from floorplans import load_plan

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY
from .live_server import LiveServer

pytestmark = pytest.mark.live

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
TIME_SCALE = 10.0
PLAN = load_plan("care_home")
assert PLAN.chair is not None
R_W = PLAN.chair.protective_radius


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    env = {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_TIME_SCALE": str(TIME_SCALE),
        "WHEELCHAIR_NAV_CONTROL_HZ": "40",
        "WHEELCHAIR_NAV_TELEMETRY_FLUSH_S": "0.1",
    }
    live = LiveServer(tmp_path / "fleet.db", env, tmp_path / "server.log")
    live.start()
    yield live
    live.kill()


def _chairs(http: httpx.Client, poses: list[tuple[float, float, float]]) -> list[int]:
    plan = http.post("/floorplans", json=PLAN.to_dict(), headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    ids = []
    for k, (x, y, theta) in enumerate(poses):
        pose = {"x": x, "y": y, "theta": theta}
        body = {"name": f"rosewood-{k + 1}", "floorplan_id": plan.json()["id"], "pose": pose}
        created = http.post("/chairs", json=body, headers=CAREGIVER)
        assert created.status_code == 201, created.text
        ids.append(created.json()["id"])
    return ids


def _send_all(http: httpx.Client, targets: list[tuple[int, dict[str, Any]]]) -> list[int]:
    trip_ids = []
    for chair_id, target in targets:
        accepted = http.post("/navigate", json={"chair_id": chair_id, **target}, headers=CAREGIVER)
        assert accepted.status_code == 202, accepted.text
        trip_ids.append(accepted.json()["trip_id"])
    return trip_ids


def _follow(http: httpx.Client, trip_ids: list[int], timeout_s: float = 150.0) -> tuple[list[dict[str, Any]], set[str]]:
    """Poll the trips until all ended; returns them and every `waiting_for` seen on the way."""
    seen: set[str] = set()
    deadline = time.monotonic() + timeout_s
    while True:
        trips = [http.get(f"/trips/{trip_id}", headers=VIEWER).json() for trip_id in trip_ids]
        seen.update(t["waiting_for"] for t in trips if t["waiting_for"])
        if all(t["status"] in FINAL for t in trips):
            return trips, seen
        assert time.monotonic() < deadline, [t["status"] for t in trips]
        time.sleep(0.1)


def _closest_approach(http: httpx.Client, trips: list[dict[str, Any]]) -> float:
    """Least centre distance between any two chairs over the trips, from their telemetry on one wall clock
    (a chair that has not left yet, or has arrived, stands where its first or last sample says)."""
    tracks = []
    for trip in trips:
        samples = http.get(f"/trips/{trip['id']}/telemetry", headers=VIEWER).json()["samples"]
        assert samples, trip
        started = np.datetime64(trip["started_at"].rstrip("Z"), "us").astype(float) / 1e6
        wall = started + np.array([s["t"] for s in samples]) / TIME_SCALE
        tracks.append((wall, np.array([s["x"] for s in samples]), np.array([s["y"] for s in samples])))
    clock = np.linspace(min(t[0][0] for t in tracks), max(t[0][-1] for t in tracks), 6000)
    positions = [np.stack([np.interp(clock, t[0], t[1]), np.interp(clock, t[0], t[2])]) for t in tracks]
    best = math.inf
    for i in range(len(positions)):
        for j in range(i + 1, len(positions)):
            best = min(best, float(np.min(np.hypot(*(positions[i] - positions[j])))))
    return best


def test_two_chairs_swapping_places_through_the_hall_never_touch(server: LiveServer) -> None:
    entrance, nurse = PLAN.destination("entrance"), PLAN.destination("nurse station")
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        one, two = _chairs(http, [(entrance.x, entrance.y, math.pi / 2), (nurse.x, nurse.y, math.pi)])
        # Each is sent to where the other stands: the first must queue ("wait") until the other is on
        # its way; the second is then accepted at once, and the fleet lets them pass each other.
        refused = http.post("/navigate", json={"chair_id": one, "x": nurse.x, "y": nurse.y}, headers=CAREGIVER)
        assert refused.status_code == 409 and "stands at" in refused.json()["detail"]
        trip_ids = _send_all(http, [(one, {"x": nurse.x, "y": nurse.y, "wait": True}),
                                    (two, {"x": entrance.x, "y": entrance.y})])
        trips, _ = _follow(http, trip_ids)
        assert [t["status"] for t in trips] == ["succeeded", "succeeded"], [t["reason"] for t in trips]
        assert _closest_approach(http, trips) > 2 * R_W  # the issue measured 0.074 m between the centres


def test_head_on_in_the_bedroom_corridor_one_waits_with_a_reason(server: LiveServer) -> None:
    # Bedroom 1 and bedroom 4 face each other along the corridor, which is one chair wide.
    first, fourth = PLAN.destination("bedroom 1"), PLAN.destination("bedroom 4")
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        one, two = _chairs(http, [(first.x, first.y, -math.pi / 2), (fourth.x, fourth.y, -math.pi / 2)])
        trip_ids = _send_all(http, [(one, {"destination": "bedroom 4", "wait": True}),
                                    (two, {"destination": "bedroom 1"})])
        trips, seen = _follow(http, trip_ids, timeout_s=200)
        assert [t["status"] for t in trips] == ["succeeded", "succeeded"], [t["reason"] for t in trips]
        assert any("waiting for chair" in text for text in seen), seen
        assert max(t["waited_s"] for t in trips) > 0
        assert _closest_approach(http, trips) > 2 * R_W
        for trip in trips:
            assert trip["spot"]["index"] == 0
            assert abs(math.remainder(trip["pose"]["theta"] - trip["spot"]["theta"], 2 * math.pi)) <= math.radians(5)


@pytest.mark.timing  # it must see the wait in the trips' state, which it reads every fraction of a second
def test_two_chairs_through_the_dining_room_door_in_opposite_directions(server: LiveServer) -> None:
    # The double door between the dining room and the hall (1.8 m at x = 14) is too narrow for two chairs side by
    # side: one chair leaves the dining room through it while the other comes in from the hall.
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        one, two = _chairs(http, [(12.0, 6.0, 0.0), (16.5, 6.3, math.pi)])
        trip_ids = _send_all(http, [(one, {"x": 17.8, "y": 6.0}), (two, {"x": 10.8, "y": 6.3})])
        trips, seen = _follow(http, trip_ids)
        assert [t["status"] for t in trips] == ["succeeded", "succeeded"], [t["reason"] for t in trips]
        assert any(text.startswith("waiting for chair") and "dining room wall" in text for text in seen), seen
        assert max(t["waited_s"] for t in trips) > 0
        assert _closest_approach(http, trips) > 2 * R_W
        for trip, (x, y) in zip(trips, ((17.8, 6.0), (10.8, 6.3)), strict=True):
            assert math.hypot(trip["pose"]["x"] - x, trip["pose"]["y"] - y) < 0.35


def test_eight_chairs_from_the_park_to_the_dining_room_at_once(server: LiveServer) -> None:
    park = PLAN.destination("chair park").spot_poses()
    dining = PLAN.destination("dining room").spot_poses()
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        ids = _chairs(http, [(x, y, theta or 0.0) for x, y, theta in park[:8]])
        trips, _ = _follow(http, _send_all(http, [(chair, {"destination": "dining room"}) for chair in ids]),
                           timeout_s=240)
        assert [t["status"] for t in trips] == ["succeeded"] * 8, [t["reason"] for t in trips]
        assert sorted(t["spot"]["index"] for t in trips) == list(range(8))  # each its own spot
        for trip in trips:
            x, y, theta = dining[trip["spot"]["index"]]
            assert math.hypot(trip["pose"]["x"] - x, trip["pose"]["y"] - y) < 0.35
            assert abs(math.remainder(trip["pose"]["theta"] - theta, 2 * math.pi)) <= math.radians(5)
        assert _closest_approach(http, trips) > 2 * R_W
        # The dining room is full now: the next request is refused, or queues with "wait".
        late = http.post("/chairs", json={"name": "late", "floorplan_id": 1, "pose": {"x": 16.5, "y": 6.0}},
                         headers=CAREGIVER).json()["id"]
        full = http.post("/navigate", json={"chair_id": late, "destination": "dining room"}, headers=CAREGIVER)
        assert full.status_code == 409 and "all 8 spots at dining room are taken" in full.json()["detail"]


def test_four_way_crossing_in_the_hall_and_a_spot_taken_by_a_parked_chair(server: LiveServer) -> None:
    lounge = PLAN.destination("lounge").spot_poses()
    half = math.pi / 2
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        # Four chairs crossing the central hall, and a fifth parked on the lounge's first spot.
        ids = _chairs(http, [(16.5, 2.5, half), (16.5, 11.0, -half), (12.5, 6.0, 0.0), (21.0, 8.5, math.pi),
                             (*lounge[0][:2], lounge[0][2] or 0.0)])
        # Two pairs swap places: the first of each pair queues ("wait") until the other is on its way.
        targets = [{"x": 16.5, "y": 11.0, "wait": True}, {"x": 16.5, "y": 2.5}, {"destination": "lounge"},
                   {"x": 12.5, "y": 6.0}]
        trips, _ = _follow(http, _send_all(http, list(zip(ids[:4], targets, strict=True))), timeout_s=200)
        assert [t["status"] for t in trips] == ["succeeded"] * 4, [t["reason"] for t in trips]
        assert trips[2]["spot"]["index"] == 1  # spot 0 has a chair parked on it
        assert _closest_approach(http, trips) > 2 * R_W


def test_a_chair_parked_in_the_corridor_is_driven_round_or_waited_for(server: LiveServer) -> None:
    # The bedroom corridor is one chair wide: a chair parked in it blocks it. The home has another way
    # (through the dining room and the hall): the chair takes it, or waits and says why.
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        mover, parked = _chairs(http, [(2.0, 16.5, -math.pi / 2), (10.0, 13.5, 0.0)])
        trip_id = _send_all(http, [(mover, {"destination": "bedroom 4"})])[0]
        seen: set[str] = set()
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            trip = http.get(f"/trips/{trip_id}", headers=VIEWER).json()
            if trip["waiting_for"]:
                seen.add(trip["waiting_for"])
            if trip["status"] in FINAL or any(f"chair {parked}" in text for text in seen):
                break
            time.sleep(0.1)
        if trip["status"] not in FINAL:
            # It waits for the parked chair, saying so; a caregiver moves it out of the way (into bedroom 3).
            assert any(f"chair {parked}" in text and "parked" in text for text in seen), seen
            moved = _send_all(http, [(parked, {"destination": "bedroom 3"})])
            trips, _ = _follow(http, [trip_id, *moved], timeout_s=200)
            assert [t["status"] for t in trips] == ["succeeded", "succeeded"], [t["reason"] for t in trips]
            return
        assert trip["status"] == "succeeded", trip
        samples = http.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"]
        closest = min(math.hypot(s["x"] - 10.0, s["y"] - 13.5) for s in samples)
        assert closest > 2 * R_W  # it went round, not through
        assert trip["preflight"]["path_length"] > 14.0  # the corridor alone is about 12.5 m
