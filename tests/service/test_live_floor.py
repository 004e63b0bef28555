"""``GET /floorplans/{id}/live``: one answer per floor, shared, rebuilt in the background so no poll waits."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.http import live

from .conftest import CAREGIVER, VIEWER, corridor_plan


def names(answer: dict[str, Any]) -> set[str]:
    return {chair["name"] for chair in answer["chairs"]}


def test_the_live_answer_holds_the_floors_chairs_trips_and_spots(
        client: TestClient, plan_id: int, make_chair: Callable[..., dict[str, Any]]) -> None:
    make_chair(0.0, 0.0)
    answer = client.get(f"/floorplans/{plan_id}/live", headers=VIEWER)
    assert answer.status_code == 200, answer.text
    body = answer.json()
    assert body["floorplan_id"] == plan_id and names(body) == {"chair-1"}
    assert body["trips"] == [] and {spot["destination"] for spot in body["spots"]} >= {"Lounge", "Dining room"}
    assert client.get("/floorplans/999/live", headers=VIEWER).status_code == 404


def test_a_stale_answer_is_served_at_once_while_a_new_one_is_built(
        client: TestClient, plan_id: int, make_chair: Callable[..., dict[str, Any]],
        monkeypatch: pytest.MonkeyPatch) -> None:
    make_chair(0.0, 0.0)
    first = client.get(f"/floorplans/{plan_id}/live", headers=VIEWER).json()
    make_chair(0.0, 1.5)
    released = threading.Event()
    building = threading.Event()
    real_build = live.live_floor

    def slow_build(*args: Any) -> live.LiveFloor:
        building.set()
        assert released.wait(10.0)  # held until the test has its answer
        return real_build(*args)

    monkeypatch.setattr(live, "live_floor", slow_build)
    time.sleep(live.LIVE_CACHE_S)
    stale = client.get(f"/floorplans/{plan_id}/live", headers=VIEWER).json()
    # Answered while the rebuild it started is still held: the old answer, not a wait for the new one.
    assert building.wait(5.0) and not released.is_set()
    assert stale == first and names(stale) == {"chair-1"}
    again = client.get(f"/floorplans/{plan_id}/live", headers=VIEWER).json()
    assert again == first  # one rebuild at a time: the second poll does not start another
    released.set()

    def rebuilt() -> bool:
        return names(client.get(f"/floorplans/{plan_id}/live", headers=VIEWER).json()) == {"chair-1", "chair-2"}

    deadline = time.monotonic() + 10.0
    while not rebuilt():
        assert time.monotonic() < deadline, "the background rebuild never showed the new chair"
        time.sleep(0.05)


def test_an_answer_nobody_asked_for_in_a_while_is_not_served(
        client: TestClient, plan_id: int, make_chair: Callable[..., dict[str, Any]],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(live, "LIVE_MAX_STALE_S", 0.3)
    make_chair(0.0, 0.0)
    client.get(f"/floorplans/{plan_id}/live", headers=VIEWER)
    make_chair(0.0, 1.5)
    time.sleep(0.35)
    assert names(client.get(f"/floorplans/{plan_id}/live", headers=VIEWER).json()) == {"chair-1", "chair-2"}


def test_a_deleted_floor_is_not_served_from_the_cache(client: TestClient) -> None:
    plan = client.post("/floorplans", json=corridor_plan("Short-lived"), headers=CAREGIVER).json()
    assert client.get(f"/floorplans/{plan['id']}/live", headers=VIEWER).status_code == 200
    assert client.delete(f"/floorplans/{plan['id']}", headers=CAREGIVER).status_code == 204
    time.sleep(live.LIVE_CACHE_S)
    deadline = time.monotonic() + 5.0
    while client.get(f"/floorplans/{plan['id']}/live", headers=VIEWER).status_code != 404:
        assert time.monotonic() < deadline, "a deleted floor is still answered"
        time.sleep(0.05)
