"""Requests that race for the same floor: the checks that keep chairs apart (and clear of the plan's
obstacles) and the write they guard are one step, so concurrent requests cannot both pass them."""

from __future__ import annotations

import threading
from collections.abc import Callable
from functools import partial
from typing import Any

import httpx
from fastapi.testclient import TestClient

from service.app import create_app

from .conftest import CAREGIVER, VIEWER, corridor_plan

RACES = 5
RACERS = 5
# Where each race's chairs stand on the corridor plan: clear of its obstacles, and more than two chairs'
# radii apart, so that the winners of different races do not overlap.
PLACES = [(0.8, -1.2), (0.8, 1.2), (5.0, -1.2), (5.0, 1.2), (6.6, 0.0)]


def _all_at_once(calls: list[Callable[[], httpx.Response]]) -> list[httpx.Response]:
    """Run ``calls`` on threads of their own, released together; their answers in the same order."""
    start = threading.Barrier(len(calls))
    answers: list[httpx.Response | None] = [None] * len(calls)

    def run(index: int) -> None:
        start.wait()
        answers[index] = calls[index]()

    threads = [threading.Thread(target=run, args=(index,)) for index in range(len(calls))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=60)
    assert all(answer is not None for answer in answers), "a request did not finish"
    return [answer for answer in answers if answer is not None]


def _chair(plan_id: int, name: str, x: float, y: float) -> dict[str, Any]:
    return {"name": name, "floorplan_id": plan_id, "pose": {"x": x, "y": y, "theta": 0.0}}


def test_concurrent_registrations_of_overlapping_chairs_accept_at_most_one(client: TestClient,
                                                                           plan_id: int) -> None:
    for race, (x0, y) in enumerate(PLACES[:RACES]):
        # Chairs 5 cm apart (r_w ≈ 0.55 m each): any two of them overlap.
        answers = _all_at_once([
            partial(client.post, "/chairs", json=_chair(plan_id, f"r{race}-{k}", x0 + 0.05 * k, y), headers=CAREGIVER)
            for k in range(RACERS)
        ])
        codes = sorted(answer.status_code for answer in answers)
        assert codes == [201] + [422] * (RACERS - 1), [answer.text for answer in answers]
        refused = [answer.json()["detail"][0] for answer in answers if answer.status_code == 422]
        assert all(d["loc"] == ["body", "pose"] and "would overlap" in d["msg"] for d in refused), refused
    chairs = client.get("/chairs", headers=VIEWER).json()
    assert len(chairs) == RACES


def test_a_registration_racing_a_plan_that_puts_an_obstacle_there_does_not_leave_both(client: TestClient,
                                                                                      plan_id: int) -> None:
    for race, (x, y) in enumerate(PLACES[:RACES]):
        plan = corridor_plan()
        plan["obstacles"].append({"x": x, "y": y, "radius": 0.3, "label": f"trolley {race}"})
        answers = _all_at_once([
            partial(client.post, "/chairs", json=_chair(plan_id, f"r{race}", x, y), headers=CAREGIVER),
            partial(client.put, f"/floorplans/{plan_id}", json=plan, headers=CAREGIVER),
        ])
        registered, replaced = answers
        assert (registered.status_code, replaced.status_code) in ((201, 422), (422, 200)), \
            [answer.text for answer in answers]
        # Back to the plan without the obstacle (and no chair there) for the next race.
        if replaced.status_code == 200:
            assert client.put(f"/floorplans/{plan_id}", json=corridor_plan(), headers=CAREGIVER).status_code == 200


def test_two_service_processes_on_one_database_accept_at_most_one_of_overlapping_chairs(client: TestClient,
                                                                                        plan_id: int) -> None:
    # A second app on the same database has engines and connections of its own, as another process would
    # (on PostgreSQL the service may run as several): a lock inside one process would not keep them apart.
    settings = client.app.state.settings  # type: ignore[attr-defined]
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as other:
        for race, (x0, y) in enumerate(PLACES[:RACES]):
            answers = _all_at_once([
                partial((client, other)[k % 2].post, "/chairs", json=_chair(plan_id, f"r{race}-{k}", x0 + 0.05 * k, y),
                        headers=CAREGIVER)
                for k in range(RACERS)
            ])
            codes = sorted(answer.status_code for answer in answers)
            assert codes == [201] + [422] * (RACERS - 1), [answer.text for answer in answers]
    assert len(client.get("/chairs", headers=VIEWER).json()) == RACES


def test_concurrent_trips_of_different_chairs_to_one_point_accept_at_most_one(client: TestClient,
                                                                              plan_id: int) -> None:
    # Chairs spread along y = ±1.3; each race sends all of them to one free point at once (no "wait").
    chairs = [client.post("/chairs", json=_chair(plan_id, f"n{k}", 0.0 + 1.3 * (k // 2), 1.3 if k % 2 else -1.3),
                          headers=CAREGIVER).json()["id"] for k in range(4)]
    for race, point in enumerate(((5.0, -1.2), (5.0, 1.2), (6.6, 0.0))):
        answers = _all_at_once([
            partial(client.post, "/navigate", json={"chair_id": chair, "x": point[0], "y": point[1]},
                    headers=CAREGIVER)
            for chair in chairs
        ])
        codes = sorted(answer.status_code for answer in answers)
        assert codes == [202] + [409] * (len(chairs) - 1), (race, [answer.text for answer in answers])
        won = next(answer.json()["trip_id"] for answer in answers if answer.status_code == 202)
        client.post(f"/trips/{won}/cancel", headers=CAREGIVER)
        deadline = threading.Event()
        for _ in range(100):
            if client.get(f"/trips/{won}", headers=VIEWER).json()["status"] not in ("queued", "running"):
                break
            deadline.wait(0.05)
        for chair in chairs:  # a cancelled trip leaves its chair idle; a chair that had moved is released
            if client.get(f"/chairs/{chair}", headers=VIEWER).json()["status"] == "stopped":
                client.post(f"/chairs/{chair}/release", headers=CAREGIVER)
