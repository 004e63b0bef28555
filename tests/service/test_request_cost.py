"""What one caller can make the service compute is bounded: the agenda's window, a cron string's search, and
the pool that schedule work runs in, so that health checks and other callers are answered meanwhile.

A day of 20 every-minute routines holds 28,800 occurrences. Before these bounds a viewer's
``GET /agenda?offset=20000`` computed 20,000 of them (10.5 s on a busy machine; 16 at once held every request
thread, and ``/readyz`` timed out), and ``POST /routines`` with a cron string that never fires searched every
year up to 9999 before its 422. The timing bounds below are generous (a shared 2-core machine): they hold a
request that took seconds before to well under it, they do not benchmark it.
"""

from __future__ import annotations

import concurrent.futures
import datetime as dt
import threading
import time
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from service.routines.agenda import AGENDA_MAX_LIMIT, AGENDA_WINDOW
from service.routines.work import WorkGate, gate

from .conftest import CAREGIVER, VIEWER, corridor_plan

ROUTINES = 20
#: The test's bound on one request's answer, s (the costly ones took 0.5-10 s before).
ANSWER_BOUND_S = 2.0


def every_minute_routines(client: TestClient, count: int = ROUTINES) -> None:
    """``count`` chairs, each with a routine every minute of the day (a chair may have one in a minute)."""
    destinations = [{"name": "Lounge", "x": 0.0, "y": 0.0}, {"name": "Far corner", "x": 60.0, "y": 60.0}]
    plan = client.post("/floorplans", json=corridor_plan(destinations=destinations), headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    for n in range(count):
        pose = {"x": 20.0 + 5.0 * (n % 5), "y": 20.0 + 5.0 * (n // 5), "theta": 0.0}
        chair = client.post("/chairs", json={"name": f"chair-{n}", "floorplan_id": plan.json()["id"], "pose": pose},
                            headers=CAREGIVER)
        assert chair.status_code == 201, chair.text
        routine = client.post("/routines", json={"chair_id": chair.json()["id"], "destination": "Lounge",
                                                 "schedule": {"cron": "* * * * *"}, "mode": "depart_at",
                                                 "force": True}, headers=CAREGIVER)
        assert routine.status_code == 201, routine.text


def tomorrow() -> str:
    return (dt.datetime.now(dt.UTC).date() + dt.timedelta(days=2)).isoformat()


def timed(call: Any) -> tuple[Any, float]:
    start = time.perf_counter()
    result = call()
    return result, time.perf_counter() - start


def problem_locs(response: Any) -> list[list[Any]]:
    assert response.status_code == 422, response.text
    return [problem["loc"] for problem in response.json()["detail"]]


# ----- the agenda's window ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("params", "loc"),
    [
        ({"offset": 20_000}, ["query", "offset"]),
        ({"offset": 1_000_000}, ["query", "offset"]),
        ({"offset": AGENDA_WINDOW - 10, "limit": 100}, ["query", "offset"]),
        ({"limit": AGENDA_MAX_LIMIT + 1}, ["query", "limit"]),
    ],
)
def test_an_agenda_page_past_the_window_is_422_naming_the_field(
    client: TestClient, params: dict[str, int], loc: list[str]
) -> None:
    response = client.get("/agenda", params={"date": tomorrow(), **params}, headers=VIEWER)
    assert loc in problem_locs(response)


def test_the_window_is_in_the_openapi_description(client: TestClient) -> None:
    operation = client.get("/openapi.json").json()["paths"]["/agenda"]["get"]
    parameters = {parameter["name"]: parameter for parameter in operation["parameters"]}
    assert parameters["offset"]["schema"]["maximum"] == AGENDA_WINDOW - 1
    assert parameters["limit"]["schema"]["maximum"] == AGENDA_MAX_LIMIT
    assert f"{AGENDA_WINDOW:,}" in parameters["offset"]["description"]
    assert "503" in operation["responses"] and "Retry-After" in operation["responses"]["503"]["description"]


def test_the_deepest_agenda_page_allowed_is_answered_quickly_and_in_order(client: TestClient) -> None:
    every_minute_routines(client)
    limit = AGENDA_MAX_LIMIT
    offset = AGENDA_WINDOW - limit
    response, took = timed(lambda: client.get("/agenda", params={"date": tomorrow(), "offset": offset,
                                                                 "limit": limit}, headers=VIEWER))
    assert response.status_code == 200, response.text
    assert took < ANSWER_BOUND_S
    page = response.json()
    assert len(page["items"]) == limit and page["has_more"] is True and page["next_offset"] is None
    # Occurrence number k of the day is minute k // 20 (20 routines each minute), in routine id order.
    first = dt.datetime.fromisoformat(page["items"][0]["scheduled_at"])
    assert (first.hour * 60 + first.minute) == offset // ROUTINES
    times = [(item["scheduled_at"], item["routine_id"]) for item in page["items"]]
    assert times == sorted(times)


@pytest.mark.timing  # readyz's answer time under the load this test makes, on a machine doing nothing else
def test_costly_agenda_requests_at_once_leave_readyz_answering(client: TestClient) -> None:
    every_minute_routines(client)
    deep = {"date": tomorrow(), "offset": 20_000}
    widest = {"date": tomorrow(), "offset": AGENDA_WINDOW - AGENDA_MAX_LIMIT, "limit": AGENDA_MAX_LIMIT}
    stop = threading.Event()
    readyz: list[float] = []

    def probe() -> None:
        while not stop.is_set():
            response, took = timed(lambda: client.get("/readyz", headers=VIEWER))
            assert response.status_code == 200
            readyz.append(took)
            time.sleep(0.05)

    with concurrent.futures.ThreadPoolExecutor(17) as pool:
        prober = pool.submit(probe)
        answers = list(pool.map(lambda params: timed(lambda: client.get("/agenda", params=params, headers=VIEWER)),
                                [deep, widest] * 8))
        stop.set()
        prober.result()
    statuses = sorted({response.status_code for response, _ in answers})
    assert [response.status_code for response, _ in answers[::2]] == [422] * 8  # the deep ones
    assert set(statuses) <= {200, 422, 503}
    assert all(response.headers.get("Retry-After") for response, _ in answers if response.status_code == 503)
    assert readyz and max(readyz) < ANSWER_BOUND_S, readyz
    assert max(took for _, took in answers) < ANSWER_BOUND_S


# ----- the pool schedule work runs in -----------------------------------------------------------------


def small_gate(app: FastAPI, name: str, queue: int) -> WorkGate:
    """The app's gate ``name`` replaced by one of a single slot and ``queue`` places to wait."""
    replaced = WorkGate(what=name, slots=1, queue=queue, wait_s=5.0)
    setattr(app.state, f"work_gate_{name}", replaced)
    assert gate(app, name) is replaced
    return replaced


def test_schedule_work_past_its_pool_is_503_with_retry_after_and_others_are_answered(
    app: FastAPI, client: TestClient, chair: dict
) -> None:
    reads_gate = small_gate(app, "reads", queue=0)
    changes_gate = small_gate(app, "changes", queue=0)
    assert client.portal is not None
    client.portal.call(reads_gate.enter)
    client.portal.call(changes_gate.enter)
    try:
        busy = client.get("/agenda", params={"date": tomorrow()}, headers=VIEWER)
        assert busy.status_code == 503 and int(busy.headers["Retry-After"]) >= 1
        assert "busy with agenda and routine reads" in busy.json()["detail"]
        listed = client.get("/routines", headers=VIEWER)
        assert listed.status_code == 503 and listed.headers["Retry-After"]
        created = client.post("/routines", json={"chair_id": chair["id"], "destination": "Lounge",
                                                 "schedule": {"times": ["12:00"]}}, headers=CAREGIVER)
        assert created.status_code == 503 and created.headers["Retry-After"]
        assert client.get("/routines", params={"chair_id": chair["id"]}, headers=VIEWER).status_code == 503
        # What does not walk schedules is answered as ever.
        assert client.get("/healthz").status_code == 200
        assert client.get("/readyz", headers=VIEWER).status_code == 200
        assert client.get("/trips", headers=VIEWER).status_code == 200
        assert client.get(f"/chairs/{chair['id']}", headers=VIEWER).status_code == 200
    finally:
        client.portal.call(reads_gate.leave)
        client.portal.call(changes_gate.leave)
    assert client.get("/agenda", params={"date": tomorrow()}, headers=VIEWER).status_code == 200
    assert client.get("/routines", headers=VIEWER).json() == []  # the refused POST stored nothing


def test_a_request_waits_its_turn_in_the_queue(app: FastAPI, client: TestClient) -> None:
    reads_gate = small_gate(app, "reads", queue=1)
    assert client.portal is not None
    client.portal.call(reads_gate.enter)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        waiting = pool.submit(lambda: client.get("/agenda", params={"date": tomorrow()}, headers=VIEWER))
        time.sleep(0.3)
        assert not waiting.done()  # queued: it holds no request thread meanwhile
        # The queue is full: one more is refused at once.
        assert client.get("/agenda", params={"date": tomorrow()}, headers=VIEWER).status_code == 503
        client.portal.call(reads_gate.leave)
        assert waiting.result(timeout=10).status_code == 200


# ----- a cron string that never fires -----------------------------------------------------------------


@pytest.mark.parametrize(
    "cron", ["0 0 31 2,4,6,9,11 *", "0 0 30 2 *", "0 0 30-31 feb *", "*/5 * 31 4,6,9,11 *", "0 0 31 4-6/2 *"],
)
def test_a_cron_that_never_fires_is_refused_at_once_naming_it(client: TestClient, chair: dict, cron: str) -> None:
    body = {"chair_id": chair["id"], "destination": "Lounge", "schedule": {"cron": cron}, "force": True}
    response, took = timed(lambda: client.post("/routines", json=body, headers=CAREGIVER))
    assert ["body", "schedule", "cron"] in problem_locs(response)
    assert "never" in response.json()["detail"][0]["msg"]
    assert took < ANSWER_BOUND_S
    assert client.get("/routines", headers=VIEWER).json() == []


@pytest.mark.parametrize("cron", ["0 0 29 2 *", "0 0 31 * *", "0 0 31 2 1", "0 0 31 2,3 *", "0 0 last 2 *"])
def test_crons_that_fire_rarely_or_by_weekday_are_accepted(client: TestClient, make_chair: Any, cron: str) -> None:
    chair = make_chair()
    body = {"chair_id": chair["id"], "destination": "Lounge", "schedule": {"cron": cron}, "mode": "depart_at"}
    response = client.post("/routines", json=body, headers=CAREGIVER)
    assert response.status_code == 201, response.text
    assert response.json()["next_run_at"] is not None


def test_requests_that_fail_give_their_slot_back(app: FastAPI, client: TestClient, chair: dict) -> None:
    changes, reads = small_gate(app, "changes", queue=0), small_gate(app, "reads", queue=0)
    bad_cron = {"chair_id": chair["id"], "destination": "Lounge", "schedule": {"cron": "0 0 30 2 *"}}
    unknown = {"chair_id": chair["id"], "destination": "Attic", "schedule": {"times": ["12:00"]}}
    for _ in range(3):  # more than the one slot: each gave it back
        assert client.post("/routines", json=bad_cron, headers=CAREGIVER).status_code == 422  # the body
        assert client.post("/routines", json=unknown, headers=CAREGIVER).status_code == 422  # the handler
        assert client.patch("/routines/999", json={"enabled": False}, headers=CAREGIVER).status_code == 404
        assert client.get("/agenda", params={"date": tomorrow(), "offset": 1999, "limit": 2},
                          headers=VIEWER).status_code == 422
    good = {"chair_id": chair["id"], "destination": "Lounge", "schedule": {"times": ["12:00"]}}
    assert client.post("/routines", json=good, headers=CAREGIVER).status_code == 201
    assert client.get("/agenda", params={"date": tomorrow()}, headers=VIEWER).status_code == 200
    assert (changes.admitted, reads.admitted) == (0, 0)
