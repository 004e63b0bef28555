"""The /routines API in-process (TestClient: real app, lifespan, scheduler and runner on a temporary SQLite)."""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.settings import Settings

from .conftest import CAREGIVER, VIEWER, corridor_plan, make_settings, navigate, wait_for_trip

pytestmark = pytest.mark.postgres

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
NEXT_YEAR = dt.datetime.now(dt.UTC).year + 1


@pytest.fixture
def settings(database_path: Path) -> Settings:
    """The shared settings, with a scheduler that looks often and retries a busy chair quickly."""
    return make_settings(database_path, time_scale=20.0, scheduler_poll_s=0.2, routine_retry_s=0.5)


def body(chair: int, **fields: Any) -> dict[str, Any]:
    return {"chair_id": chair, "destination": "Dining room", "schedule": {"times": ["12:00"]}, **fields}


def create(client: TestClient, chair_id: int, **fields: Any) -> dict[str, Any]:
    response = client.post("/routines", json=body(chair_id, **fields), headers=CAREGIVER)
    assert response.status_code == 201, response.text
    return response.json()


def soon(seconds: float) -> str:
    return (dt.datetime.now(dt.UTC) + dt.timedelta(seconds=seconds)).isoformat()


def routine_trips(client: TestClient, routine_id: int) -> list[dict[str, Any]]:
    return client.get("/trips", params={"routine_id": routine_id}, headers=VIEWER).json()["items"]


# ----- create and read --------------------------------------------------------------------------------


def test_create_reports_next_run_and_departure_with_the_local_offset(client: TestClient, chair: dict) -> None:
    response = client.post(
        "/routines",
        json=body(chair["id"], start_date=f"{NEXT_YEAR}-07-01", label="Lunch"),
        headers=CAREGIVER,
    )
    assert response.status_code == 201, response.text
    routine = response.json()
    assert response.headers["location"] == f"/routines/{routine['id']}"
    assert routine["next_run_at"] == f"{NEXT_YEAR}-07-01T12:00:00+01:00"  # BST
    assert (routine["mode"], routine["timezone"]) == ("arrive_by", "Europe/London")
    assert routine["destination"] == "Dining room"
    assert routine["eta_s"] > 0 and routine["eta_problem"] is None
    leaves = dt.datetime.fromisoformat(routine["expected_departure"])
    early = dt.datetime.fromisoformat(routine["next_run_at"]) - leaves
    assert early.total_seconds() == pytest.approx(routine["eta_s"] + routine["margin_s"], abs=1e-3)
    assert leaves.utcoffset() == dt.timedelta(hours=1)
    assert client.get(f"/routines/{routine['id']}", headers=VIEWER).json() == routine


def test_depart_at_sets_off_at_the_time_and_zones_are_honoured(client: TestClient, chair: dict) -> None:
    routine = create(
        client,
        chair["id"],
        mode="depart_at",
        timezone="America/New_York",
        schedule={"cron": "30 8 * * 1-5"},
        start_date=f"{NEXT_YEAR}-01-05",  # a Monday in most years; any weekday morning will do
    )
    planned = dt.datetime.fromisoformat(routine["next_run_at"])
    assert planned.strftime("%H:%M") == "08:30" and planned.weekday() < 5
    assert planned.utcoffset() == dt.timedelta(hours=-5)  # EST in January
    assert routine["expected_departure"] == routine["next_run_at"]
    assert routine["margin_s"] == 0 and routine["eta_s"] is None


def test_one_shot_in_local_time(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"], schedule={"at": f"{NEXT_YEAR}-08-01T09:15"}, mode="depart_at")
    assert routine["schedule"]["at"] == f"{NEXT_YEAR}-08-01T09:15:00+01:00"
    assert routine["next_run_at"] == f"{NEXT_YEAR}-08-01T09:15:00+01:00"


def test_days_and_destination_are_normalised(client: TestClient, chair: dict) -> None:
    routine = create(
        client,
        chair["id"],
        destination="  dining ROOM ",
        schedule={"times": ["18:00", "8:00", "08:00"], "days": ["Friday", "mon", "fri"]},
    )
    assert routine["destination"] == "Dining room"
    assert routine["schedule"] == {"at": None, "times": ["08:00", "18:00"], "days": ["mon", "fri"], "cron": None}


@pytest.mark.parametrize(
    ("fields", "loc", "words"),
    [
        ({"schedule": {"times": ["25:00"]}}, ["body", "schedule", "times", 0], "25:00"),
        ({"schedule": {"times": ["12:00"], "days": ["funday"]}}, ["body", "schedule", "days", 0], "funday"),
        ({"timezone": "Mars/Olympus"}, ["body", "timezone"], "unknown time zone"),
        ({"schedule": {"cron": "0 25 * * *"}}, ["body", "schedule", "cron"], "rejected"),
        ({"schedule": {"cron": "every day at noon"}}, ["body", "schedule", "cron"], "5 fields"),
        ({"schedule": {"at": "2020-01-01T12:00:00Z"}}, ["body", "schedule", "at"], "in the past"),
        ({"start_date": "2030-05-02", "end_date": "2030-05-01"}, ["body", "end_date"], "before start_date"),
        ({"end_date": "2020-01-01"}, ["body", "end_date"], "no occurrence"),
        ({"destination": "Moon"}, ["body", "destination"], "unknown destination"),
        ({"chair_id": 9999}, ["body", "chair_id"], "no chair"),
        ({"schedule": {"times": ["12:00"], "cron": "0 12 * * *"}}, ["body", "schedule"], "exactly one"),
        ({"schedule": {"days": ["mon"]}}, ["body", "schedule"], "exactly one"),
        ({"mode": "whenever"}, ["body", "mode"], "arrive_by"),
    ],
)
def test_validation_names_the_field(client: TestClient, chair: dict, fields: dict, loc: list, words: str) -> None:
    response = client.post("/routines", json=body(chair["id"], **fields), headers=CAREGIVER)
    assert response.status_code == 422, response.text
    problems = response.json()["detail"]
    assert any(p["loc"] == loc and words in p["msg"] for p in problems), problems


def test_destination_must_be_on_the_chairs_own_plan(client: TestClient, chair: dict) -> None:
    other = corridor_plan(name="Other wing")
    other["destinations"].append({"name": "Tea room", "x": 6.0, "y": 1.5})
    assert client.post("/floorplans", json=other, headers=CAREGIVER).status_code == 201
    response = client.post("/routines", json=body(chair["id"], destination="Tea room"), headers=CAREGIVER)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "destination"]


# ----- edit, enable/disable, delete -------------------------------------------------------------------


def test_list_filters_and_patch(client: TestClient, make_chair: Callable[..., dict]) -> None:
    first, second = make_chair(), make_chair(y=1.5)
    a = create(client, first["id"], label="Lunch")
    b = create(client, second["id"], destination="Lounge", enabled=False)
    assert b["next_run_at"] is None
    assert [r["id"] for r in client.get("/routines", headers=VIEWER).json()] == [a["id"], b["id"]]
    assert [r["id"] for r in client.get("/routines", params={"chair_id": second["id"]}, headers=VIEWER).json()] == [
        b["id"]
    ]
    assert [r["id"] for r in client.get("/routines", params={"enabled": True}, headers=VIEWER).json()] == [a["id"]]

    patched = client.patch(
        f"/routines/{a['id']}",
        json={"schedule": {"times": ["13:15"]}, "mode": "depart_at", "label": None},
        headers=CAREGIVER,
    ).json()
    assert dt.datetime.fromisoformat(patched["next_run_at"]).strftime("%H:%M") == "13:15"
    assert patched["expected_departure"] == patched["next_run_at"]
    assert patched["label"] is None and patched["revision"] == a["revision"] + 1

    enabled = client.patch(f"/routines/{b['id']}", json={"enabled": True}, headers=CAREGIVER).json()
    assert enabled["next_run_at"] is not None
    disabled = client.patch(f"/routines/{b['id']}", json={"enabled": False}, headers=CAREGIVER).json()
    assert disabled["next_run_at"] is None and disabled["expected_departure"] is None


@pytest.mark.parametrize(
    ("patch", "loc"),
    [
        ({"destination": "Moon"}, ["body", "destination"]),
        ({"end_date": "2020-01-01", "start_date": "2021-01-01"}, ["body", "end_date"]),
        ({"schedule": {"times": ["24:00"]}}, ["body", "schedule", "times", 0]),
        ({"timezone": "Nowhere/Town"}, ["body", "timezone"]),
        ({"chair_id": None}, ["body", "chair_id"]),
        ({"colour": "red"}, ["body", "colour"]),
    ],
)
def test_patch_validation(client: TestClient, chair: dict, patch: dict, loc: list) -> None:
    routine = create(client, chair["id"])
    response = client.patch(f"/routines/{routine['id']}", json=patch, headers=CAREGIVER)
    assert response.status_code == 422, response.text
    assert any(p["loc"] == loc for p in response.json()["detail"]), response.json()


def test_delete(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"])
    assert client.delete(f"/routines/{routine['id']}", headers=CAREGIVER).status_code == 204
    assert client.get(f"/routines/{routine['id']}", headers=VIEWER).status_code == 404
    assert client.delete(f"/routines/{routine['id']}", headers=CAREGIVER).status_code == 404
    assert client.get("/routines", headers=VIEWER).json() == []
    assert client.patch("/routines/999", json={"enabled": False}, headers=CAREGIVER).status_code == 404


# ----- skip and run now -------------------------------------------------------------------------------


def test_skip_moves_the_next_run_and_can_be_undone(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"], start_date=f"{NEXT_YEAR}-03-01", mode="depart_at")
    assert routine["next_run_at"].startswith(f"{NEXT_YEAR}-03-01T12:00")
    skipped = client.post(
        f"/routines/{routine['id']}/skip", json={"date": f"{NEXT_YEAR}-03-01", "note": "outing"}, headers=CAREGIVER
    )
    assert skipped.status_code == 200, skipped.text
    assert skipped.json()["skipped"] == [routine["next_run_at"]]
    assert (
        client.get(f"/routines/{routine['id']}", headers=VIEWER)
        .json()["next_run_at"]
        .startswith(f"{NEXT_YEAR}-03-02T12:00")
    )
    agenda = client.get("/agenda", params={"date": f"{NEXT_YEAR}-03-01"}, headers=VIEWER).json()
    assert [(i["outcome"], i["reason"], i["detail"]) for i in agenda["items"]] == [("skipped", "skipped", "outing")]

    assert client.delete(f"/routines/{routine['id']}/skips/{NEXT_YEAR}-03-01", headers=CAREGIVER).status_code == 204
    assert client.get(f"/routines/{routine['id']}", headers=VIEWER).json()["next_run_at"] == routine["next_run_at"]
    assert client.delete(f"/routines/{routine['id']}/skips/{NEXT_YEAR}-03-01", headers=CAREGIVER).status_code == 404


def test_skip_needs_an_occurrence_that_day(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"], schedule={"times": ["12:00"], "days": ["mon"]})
    tuesday = dt.date(NEXT_YEAR, 1, 1)
    while tuesday.weekday() != 1:
        tuesday += dt.timedelta(days=1)
    response = client.post(f"/routines/{routine['id']}/skip", json={"date": tuesday.isoformat()}, headers=CAREGIVER)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "date"]
    monday = tuesday - dt.timedelta(days=1)
    wrong_time = client.post(
        f"/routines/{routine['id']}/skip", json={"date": monday.isoformat(), "time": "13:00"}, headers=CAREGIVER
    )
    assert wrong_time.status_code == 422
    right_time = client.post(
        f"/routines/{routine['id']}/skip", json={"date": monday.isoformat(), "time": "12:00"}, headers=CAREGIVER
    )
    assert right_time.status_code == 200, right_time.text


def test_run_now_starts_the_trip_and_409_while_the_chair_is_busy(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"], start_date=f"{NEXT_YEAR}-01-01")
    run = client.post(f"/routines/{routine['id']}/run", headers=CAREGIVER)
    assert run.status_code == 202, run.text
    again = client.post(f"/routines/{routine['id']}/run", headers=CAREGIVER)
    assert again.status_code == 409 and "busy" in again.json()["detail"]
    trip = wait_for_trip(client, run.json()["trip_id"], FINAL)
    assert (trip["status"], trip["source"], trip["routine_id"]) == ("succeeded", "routine", routine["id"])
    today = dt.datetime.now(dt.UTC).astimezone(dt.UTC).date()
    agenda = client.get("/agenda", params={"date": today.isoformat(), "timezone": "UTC"}, headers=VIEWER).json()
    [item] = [i for i in agenda["items"] if i["manual"]]
    assert (item["outcome"], item["trip_id"], item["trip_status"]) == ("trip", trip["id"], "succeeded")


# ----- firing in process ------------------------------------------------------------------------------


def test_a_one_shot_fires_once_in_process(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"], schedule={"at": soon(1.5)}, mode="depart_at")
    deadline = time.monotonic() + 20
    while not routine_trips(client, routine["id"]):
        assert time.monotonic() < deadline, "the routine did not fire"
        time.sleep(0.1)
    [trip] = routine_trips(client, routine["id"])
    assert wait_for_trip(client, trip["id"], FINAL)["status"] == "succeeded"
    time.sleep(1.5)  # a few more scheduler polls
    assert len(routine_trips(client, routine["id"])) == 1
    assert client.get(f"/routines/{routine['id']}", headers=VIEWER).json()["next_run_at"] is None


def test_disabling_applies_at_once(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"], schedule={"at": soon(1.5)}, mode="depart_at")
    assert client.patch(f"/routines/{routine['id']}", json={"enabled": False}, headers=CAREGIVER).status_code == 200
    time.sleep(3.0)
    assert routine_trips(client, routine["id"]) == []


def test_an_adhoc_trip_keeps_a_routine_waiting(client: TestClient, chair: dict) -> None:
    adhoc = navigate(client, chair["id"], destination="Dining room")
    routine = create(client, chair["id"], schedule={"at": soon(0.5)}, mode="depart_at", destination="Lounge")
    deadline = time.monotonic() + 30
    while True:
        items = client.get("/agenda", params={"chair_id": chair["id"], "timezone": "UTC"}, headers=VIEWER).json()
        states = [(i["outcome"], i["reason"]) for i in items["items"] if i["routine_id"] == routine["id"]]
        if states == [("trip", None)]:
            break
        assert states in ([("waiting", "chair busy")], [("planned", None)], [("pending", None)]), states
        assert time.monotonic() < deadline, states
        time.sleep(0.1)
    assert wait_for_trip(client, adhoc["trip_id"], FINAL)["status"] == "succeeded"
    [trip] = routine_trips(client, routine["id"])
    assert wait_for_trip(client, trip["id"], FINAL)["status"] == "succeeded"


# ----- auth -------------------------------------------------------------------------------------------

ROUTES = [
    ("post", "/routines"),
    ("get", "/routines"),
    ("get", "/routines/1"),
    ("patch", "/routines/1"),
    ("delete", "/routines/1"),
    ("post", "/routines/1/skip"),
    ("delete", "/routines/1/skips/2030-01-01"),
    ("post", "/routines/1/run"),
    ("get", "/agenda"),
]


@pytest.mark.parametrize(("method", "path"), ROUTES)
def test_every_route_needs_a_key(client: TestClient, method: str, path: str) -> None:
    assert client.request(method, path).status_code == 401
    assert client.request(method, path, headers={"Authorization": "Bearer nope"}).status_code == 401


@pytest.mark.parametrize(("method", "path"), [r for r in ROUTES if r[0] != "get"])
def test_viewers_may_not_change_routines(client: TestClient, chair: dict, method: str, path: str) -> None:
    create(client, chair["id"])
    response = client.request(method, path, json={"date": "2030-01-01", "enabled": False}, headers=VIEWER)
    assert response.status_code == 403


def test_viewers_may_read(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"])
    assert client.get("/routines", headers=VIEWER).status_code == 200
    assert client.get(f"/routines/{routine['id']}", headers=VIEWER).status_code == 200
    assert client.get("/agenda", headers=VIEWER).status_code == 200


def test_openapi_describes_every_routine_field(client: TestClient) -> None:
    schemas = client.get("/openapi.json").json()["components"]["schemas"]
    for name in ("RoutineCreate", "RoutineRead", "AgendaItem", "ScheduleIn", "SkipRequest"):
        for field_name, spec in schemas[name]["properties"].items():
            assert spec.get("description"), f"{name}.{field_name} has no description"
