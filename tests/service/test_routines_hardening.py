"""Routines hardened: bounded inputs, duplicates refused, DST gaps and overlaps stated, and
destinations no route reaches refused unless forced.

HTTP tests use the shared app and client (tests/service/conftest.py); the DST tests that fire the trigger
use the scheduler on a clock the test controls (the ``home`` fixture of test_routines_scheduler).
"""

from __future__ import annotations

import copy
import datetime as dt
import json
import re
from collections.abc import Callable
from typing import Any
from zoneinfo import ZoneInfo

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.exc import IntegrityError

from service.db import unit_of_work
from service.errors import _database_refused_response
from service.routines import service as routines
from service.routines.schedule import Occurrences, Schedule, dst_note, local_day_bounds
from service.routines.schemas import DuplicateRoutine, RoutineCreate

from .conftest import CAREGIVER, VIEWER, corridor_plan
from .test_routines_scheduler import Home, home  # noqa: F401  (the fixture)

UTC = dt.UTC
LONDON = ZoneInfo("Europe/London")
TOO_BIG = 2**63  # one past SQL BIGINT
NEXT_YEAR = dt.datetime.now(UTC).year + 1


def body(chair_id: int, **fields: Any) -> dict[str, Any]:
    return {"chair_id": chair_id, "destination": "Dining room", "schedule": {"times": ["12:00"]}, **fields}


def create(client: TestClient, chair_id: int, **fields: Any) -> dict[str, Any]:
    response = client.post("/routines", json=body(chair_id, **fields), headers=CAREGIVER)
    assert response.status_code == 201, response.text
    return response.json()


def send(client: TestClient, method: str, path: str, payload: Any) -> Any:
    """A request whose JSON is written with \\u escapes (any text can be sent, a lone surrogate too)."""
    headers = {**CAREGIVER, "Content-Type": "application/json"}
    return client.request(method, path, content=json.dumps(payload), headers=headers)


def problems(response: Any) -> list[tuple[list[Any], str, str]]:
    assert response.status_code == 422, response.text
    return [(p["loc"], p["type"], p["msg"]) for p in response.json()["detail"]]


def locs(response: Any) -> list[list[Any]]:
    return [loc for loc, _, _ in problems(response)]


def clock_changes(tz: ZoneInfo = LONDON) -> tuple[dt.date, dt.date]:
    """The next local dates, after today, on which clocks go forward and back in ``tz``."""
    day = dt.datetime.now(UTC).date() + dt.timedelta(days=1)
    forward = back = None

    def noon_offset(date: dt.date) -> dt.timedelta:
        return dt.datetime.combine(date, dt.time(12), tzinfo=tz).utcoffset() or dt.timedelta()

    while forward is None or back is None:
        before, after = noon_offset(day - dt.timedelta(days=1)), noon_offset(day)
        if after > before and forward is None:
            forward = day
        if after < before and back is None:
            back = day
        day += dt.timedelta(days=1)
    return forward, back


# ----- 1. bounded inputs ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("method", "path", "data", "loc"),
    [
        ("post", "/routines", "body", ["body", "chair_id"]),
        ("get", f"/routines/{TOO_BIG}", None, ["path", "routine_id"]),
        ("patch", f"/routines/{TOO_BIG}", {"enabled": False}, ["path", "routine_id"]),
        ("delete", f"/routines/{TOO_BIG}", None, ["path", "routine_id"]),
        ("post", f"/routines/{TOO_BIG}/skip", {"date": "2030-01-01"}, ["path", "routine_id"]),
        ("delete", f"/routines/{TOO_BIG}/skips/2030-01-01", None, ["path", "routine_id"]),
        ("post", f"/routines/{TOO_BIG}/run", None, ["path", "routine_id"]),
        ("get", f"/routines?chair_id={TOO_BIG}", None, ["query", "chair_id"]),
        ("get", "/routines?chair_id=0", None, ["query", "chair_id"]),
        ("get", f"/agenda?chair_id={TOO_BIG}", None, ["query", "chair_id"]),
    ],
)
def test_ids_beyond_bigint_are_422_naming_the_field(
    client: TestClient, chair: dict, method: str, path: str, data: Any, loc: list
) -> None:
    payload = body(TOO_BIG) if data == "body" else data
    response = client.request(method, path, json=payload, headers=CAREGIVER)
    assert loc in locs(response)


def test_a_patch_to_a_chair_id_beyond_bigint_is_422(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"])
    response = client.patch(f"/routines/{routine['id']}", json={"chair_id": TOO_BIG}, headers=CAREGIVER)
    assert ["body", "chair_id"] in locs(response)


def test_dates_must_be_written_out(client: TestClient, chair: dict) -> None:
    # pydantic alone reads 0 as 1970-01-01.
    agenda = client.get("/agenda", params={"date": "0"}, headers=VIEWER)
    assert ["query", "date"] in locs(agenda)
    start = client.post("/routines", json=body(chair["id"], start_date=0), headers=CAREGIVER)
    assert any(loc == ["body", "start_date"] and "YYYY-MM-DD" in msg for loc, _, msg in problems(start))
    routine = create(client, chair["id"])
    skip = client.post(f"/routines/{routine['id']}/skip", json={"date": 0}, headers=CAREGIVER)
    assert any(loc == ["body", "date"] and "YYYY-MM-DD" in msg for loc, _, msg in problems(skip))
    unskip = client.delete(f"/routines/{routine['id']}/skips/0", headers=CAREGIVER)
    assert ["path", "date"] in locs(unskip)
    at = client.post("/routines", json=body(chair["id"], schedule={"at": 4102444800}), headers=CAREGIVER)
    assert ["body", "schedule", "at"] in locs(at)


@pytest.mark.parametrize(
    ("method", "path", "fields", "loc"),
    [
        ("post", "/routines", {"start_date": "0001-01-01", "timezone": "Asia/Tokyo"}, ["body", "start_date"]),
        ("post", "/routines", {"end_date": "9999-12-31"}, ["body", "end_date"]),
        ("post", "/routines", {"schedule": {"at": "9999-12-31T23:59:59-23:59"}}, ["body", "schedule", "at"]),
        ("get", "/agenda?date=9999-12-31", None, ["query", "date"]),
        ("get", "/agenda?date=0001-01-01&timezone=Asia/Tokyo", None, ["query", "date"]),
    ],
)
def test_dates_at_the_ends_of_the_calendar_are_422_not_an_overflow(
    client: TestClient, chair: dict, method: str, path: str, fields: dict | None, loc: list
) -> None:
    payload = None if fields is None else body(chair["id"], **fields)
    [(where, _, msg)] = problems(client.request(method, path, json=payload, headers=CAREGIVER))
    assert (where, msg) == (loc, "Value error, must be between 1970-01-01 and 9998-12-31")


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("from", "9999-12-31T23:59:59-00:01"),
        ("to", "9999-12-31T23:59:59-23:59"),
        ("from", "0001-01-01T00:00:00+00:01"),
        ("to", "0001-01-01T00:00:00+23:59"),
    ],
)
def test_query_times_outside_the_calendar_in_utc_are_422_naming_the_parameter(
    client: TestClient, name: str, value: str
) -> None:
    # They were a 500: the OverflowError of converting them to UTC to compare.
    [(where, _, msg)] = problems(client.get("/trips", params={name: value}, headers=VIEWER))
    assert where == ["query", name] and "outside the calendar in UTC" in msg


@pytest.mark.parametrize(
    "params",
    [{"from": "9999-12-31T23:59:59Z"}, {"from": "0001-01-01T00:00:00+00:00"}, {"to": "9999-12-31T23:59:59+23:59"},
     {"from": "0001-01-01T00:00:00-23:59"}, {"to": "9999-12-31T23:59:59"}],
)
def test_query_times_at_the_ends_of_the_calendar_in_utc_are_answered(client: TestClient, params: dict) -> None:
    response = client.get("/trips", params=params, headers=VIEWER)
    assert response.status_code == 200, response.text


@pytest.mark.parametrize(
    "fields",
    [
        {"schedule": {"at": "9998-12-31T23:59-23:59"}},  # 9999-01-01T23:58 in Europe/London
        {"schedule": {"at": "9998-12-31T12:00:00Z"}, "timezone": "Pacific/Kiritimati"},  # 9999-01-01T02:00+14:00
    ],
)
def test_a_one_shot_past_the_last_date_in_its_zone_is_422_and_not_stored(
    client: TestClient, chair: dict, fields: dict
) -> None:
    [(where, _, msg)] = problems(client.post("/routines", json=body(chair["id"], **fields), headers=CAREGIVER))
    assert where == ["body", "schedule", "at"] and "between 1970-01-01 and 9998-12-31" in msg
    assert client.get("/routines", headers=VIEWER).json() == []


def test_a_time_zone_that_moves_a_one_shot_past_the_last_date_is_422(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"], schedule={"at": "9998-12-31T12:00:00Z"})
    assert routine["schedule"]["at"] == "9998-12-31T12:00:00Z"
    moved = client.patch(f"/routines/{routine['id']}", json={"timezone": "Pacific/Kiritimati"}, headers=CAREGIVER)
    [(where, _, msg)] = problems(moved)
    assert where == ["body", "timezone"] and "9999-01-01T02:00:00+14:00" in msg
    stored = client.get(f"/routines/{routine['id']}", headers=VIEWER).json()
    assert (stored["timezone"], stored["revision"]) == ("Europe/London", routine["revision"])
    west = client.patch(f"/routines/{routine['id']}", json={"timezone": "America/New_York"}, headers=CAREGIVER)
    assert west.status_code == 200 and west.json()["schedule"]["at"] == "9998-12-31T07:00:00-05:00"


@pytest.mark.parametrize("text", ["\x00", "tea\x1b[2J", "line\nbreak"])
def test_text_fields_refuse_control_characters(
    client: TestClient, chair: dict, text: str
) -> None:
    for fields, loc in (({"label": text}, ["body", "label"]), ({"destination": text}, ["body", "destination"])):
        assert loc in locs(send(client, "POST", "/routines", body(chair["id"], **fields)))
    routine = create(client, chair["id"])
    assert ["body", "label"] in locs(send(client, "PATCH", f"/routines/{routine['id']}", {"label": text}))
    skip = {"date": f"{NEXT_YEAR}-01-05", "note": text}
    assert ["body", "note"] in locs(send(client, "POST", f"/routines/{routine['id']}/skip", skip))
    assert client.get(f"/routines/{routine['id']}", headers=VIEWER).json()["label"] is None


def test_a_label_with_a_lone_surrogate_is_422_naming_it(client: TestClient, chair: dict) -> None:
    # Not text at all (and not storable as UTF-8): once a 500 from the fuzz run. Sent as a \ud800 escape.
    for label in ("\ud800", "Lunch \udfff"):
        [(loc, _, msg)] = problems(send(client, "POST", "/routines", body(chair["id"], label=label)))
        assert loc == ["body", "label"] and "lone surrogate" in msg
    assert client.get("/routines", headers=VIEWER).json() == []
    routine = create(client, chair["id"], label="Lunch")
    [(loc, _, msg)] = problems(send(client, "PATCH", f"/routines/{routine['id']}", {"label": "\ud800"}))
    assert loc == ["body", "label"] and "lone surrogate U+D800" in msg
    assert client.get(f"/routines/{routine['id']}", headers=VIEWER).json()["label"] == "Lunch"


def test_text_is_stored_in_nfc(client: TestClient, chair: dict) -> None:
    routine = create(client, chair["id"], label="Cafe\u0301 at noon")  # e + combining accent
    assert routine["label"] == "Caf\u00e9 at noon"


def test_lengths_are_bounded_before_anything_is_looked_up(client: TestClient, chair: dict) -> None:
    long_name = client.post("/routines", json=body(chair["id"], destination="x" * 101), headers=CAREGIVER)
    assert (["body", "destination"], "string_too_long") in [(loc, kind) for loc, kind, _ in problems(long_name)]
    long_time = client.post("/routines", json=body(chair["id"], schedule={"times": ["1" * 5000]}), headers=CAREGIVER)
    assert (["body", "schedule", "times", 0], "string_too_long") in [
        (loc, kind) for loc, kind, _ in problems(long_time)
    ]
    # A zone name too long for a file name once made ZoneInfo raise OSError: a 500.
    zone = client.get("/agenda", params={"timezone": "A" * 5000}, headers=VIEWER)
    assert ["query", "timezone"] in locs(zone)
    assert all(len(msg) < 300 for _, _, msg in problems(zone))


# ----- 2. duplicates ----------------------------------------------------------------------------------


def test_a_second_routine_of_the_chair_in_the_same_minute_is_409_with_the_existing_id(
    client: TestClient, chair: dict
) -> None:
    lunch = create(client, chair["id"], label="Lunch")
    # Other times and another destination, but 12:00 again: the chair cannot be in two places.
    response = client.post(
        "/routines", json=body(chair["id"], destination="Lounge", schedule={"times": ["08:00", "12:00"]}),
        headers=CAREGIVER,
    )
    assert response.status_code == 409, response.text
    first = dt.datetime.fromisoformat(lunch["next_run_at"]).date()
    assert response.json() == {
        "detail": f"chair {chair['id']} already has routine {lunch['id']} ('Lunch') at 12:00 every day "
        f"(Europe/London): both would run on {first.isoformat()} at 12:00; edit or delete routine {lunch['id']} "
        "instead",
        "routine_id": lunch["id"],
    }
    assert [r["id"] for r in client.get("/routines", headers=VIEWER).json()] == [lunch["id"]]
    # "force" is for unreachable destinations only: a duplicate is always refused.
    forced = client.post("/routines", json=body(chair["id"], force=True), headers=CAREGIVER)
    assert forced.status_code == 409 and forced.json()["routine_id"] == lunch["id"]


def test_duplicates_are_found_by_occurrence_not_by_schedule_text(
    client: TestClient, make_chair: Callable[..., dict]
) -> None:
    one, other = make_chair(), make_chair(y=1.5)
    weekdays = create(client, one["id"], schedule={"cron": "0 12 * * 1-5"}, start_date=f"{NEXT_YEAR}-07-01")
    # Weekends at noon never meet weekdays at noon.
    create(client, one["id"], schedule={"times": ["12:00"], "days": ["sat", "sun"]})
    # The same chair, the same instant written differently: Mondays at noon, 13:00 in Paris, a one-shot.
    weekday = dt.date(NEXT_YEAR, 7, 1)
    while weekday.weekday() >= 5:
        weekday += dt.timedelta(days=1)
    for schedule, timezone in (
        ({"times": ["12:00"], "days": ["mon"]}, None),
        ({"times": ["13:00"]}, "Europe/Paris"),
        ({"at": f"{weekday.isoformat()}T12:00"}, None),
    ):
        fields = {"schedule": schedule} | ({"timezone": timezone} if timezone else {})
        response = client.post("/routines", json=body(one["id"], **fields), headers=CAREGIVER)
        assert response.status_code == 409, (schedule, response.text)
        assert response.json()["routine_id"] == weekdays["id"]
        assert "by cron '0 12 * * 1-5'" in response.json()["detail"]
    # Another chair at the same time is fine.
    create(client, other["id"], schedule={"cron": "0 12 * * 1-5"})


def test_patching_or_enabling_into_a_duplicate_is_409_and_changes_nothing(client: TestClient, chair: dict) -> None:
    lunch = create(client, chair["id"])
    tea = create(client, chair["id"], schedule={"times": ["16:00"]}, destination="Lounge")
    moved = client.patch(f"/routines/{tea['id']}", json={"schedule": {"times": ["12:00"]}}, headers=CAREGIVER)
    assert moved.status_code == 409 and moved.json()["routine_id"] == lunch["id"]
    after = client.get(f"/routines/{tea['id']}", headers=VIEWER).json()
    assert (after["schedule"]["times"], after["revision"]) == (["16:00"], tea["revision"])  # rolled back

    spare = create(client, chair["id"], enabled=False)  # a disabled routine never runs: no clash yet
    enabled = client.patch(f"/routines/{spare['id']}", json={"enabled": True}, headers=CAREGIVER)
    assert enabled.status_code == 409 and enabled.json()["routine_id"] == lunch["id"]
    assert client.get(f"/routines/{spare['id']}", headers=VIEWER).json()["enabled"] is False
    # A change that does not touch the timing is not blocked, and a deleted routine no longer counts.
    assert client.patch(f"/routines/{spare['id']}", json={"label": "spare"}, headers=CAREGIVER).status_code == 200
    assert client.delete(f"/routines/{lunch['id']}", headers=CAREGIVER).status_code == 204
    assert client.patch(f"/routines/{spare['id']}", json={"enabled": True}, headers=CAREGIVER).status_code == 200


def test_routines_starting_later_are_compared_where_both_run(client: TestClient, chair: dict) -> None:
    summer = create(client, chair["id"], start_date=f"{NEXT_YEAR}-07-01")
    later = client.post("/routines", json=body(chair["id"], start_date=f"{NEXT_YEAR}-07-20"), headers=CAREGIVER)
    assert later.status_code == 409 and later.json()["routine_id"] == summer["id"]
    assert f"both would run on {NEXT_YEAR}-07-20 at 12:00" in later.json()["detail"]
    ended = client.post(
        "/routines", json=body(chair["id"], start_date=f"{NEXT_YEAR}-06-01", end_date=f"{NEXT_YEAR}-06-30"),
        headers=CAREGIVER,
    )
    assert ended.status_code == 201, ended.text  # over before the other starts


def test_openapi_documents_the_409_and_the_new_fields(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    for method in ("post", "patch"):
        path = "/routines" if method == "post" else "/routines/{routine_id}"
        conflict = spec["paths"][path][method]["responses"]["409"]
        assert conflict["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/DuplicateRoutine"}
    schemas = spec["components"]["schemas"]
    # routine_id names the duplicate; a conflict with a change made at the same moment (the database's own
    # 409, from any route) has none, and must still be what the description promises.
    assert set(schemas["DuplicateRoutine"]["required"]) == {"detail"}
    raced = _database_refused_response(None, IntegrityError("INSERT", {}, Exception("UNIQUE constraint failed")))
    assert raced.status_code == 409
    assert DuplicateRoutine.model_validate_json(raced.body).routine_id is None
    assert schemas["RoutineCreate"]["properties"]["force"]["description"]
    assert schemas["RoutineRead"]["properties"]["note"]["description"]


# ----- 3. DST gaps and overlaps -----------------------------------------------------------------------

GAP_NOTE = "01:30 does not exist on 2027-03-28 in Europe/London; it will run at 02:30"
OVERLAP_NOTE = (
    "01:30 happens twice on 2027-10-31 in Europe/London (BST, then GMT); it will run once, at the first (01:30 BST)"
)


def _created_with_note(home: Home, now: dt.datetime, **fields: Any) -> tuple[int, str | None]:  # noqa: F811
    data = RoutineCreate.model_validate(
        {"chair_id": home.chair_ids[0], "destination": "Dining room", "mode": "depart_at", **fields}
    )
    with unit_of_work(home.sessions) as session:
        routine = routines.create_routine(session, data, settings=home.settings, estimator=home.eta, now=now)
        return routine.id, routines.schedule_note(routine, data.schedule, now)


def _fired_on(home: Home, routine_id: int, day: dt.date) -> list[str]:  # noqa: F811
    """Poll the scheduler every 5 minutes through the local ``day``; the recorded times, local wall clock."""
    scheduler = home.scheduler("A")
    start, end = local_day_bounds(day, LONDON)
    moment = start - dt.timedelta(hours=1)
    while moment <= end:
        scheduler.poll(moment)
        home.finish_trips()
        moment += dt.timedelta(minutes=5)
    return [
        o.planned_at.astimezone(LONDON).strftime("%H:%M %Z")
        for o in home.occurrences(routine_id)
        if start <= o.planned_at < end
    ]


def test_a_daily_time_in_the_spring_gap_runs_when_the_note_says(home: Home) -> None:  # noqa: F811
    now = dt.datetime(2027, 3, 27, 12, 0, tzinfo=UTC)
    routine_id, note = _created_with_note(home, now, schedule={"times": ["01:30"]})
    assert note == f"{GAP_NOTE}. {OVERLAP_NOTE}"
    assert _fired_on(home, routine_id, dt.date(2027, 3, 28)) == ["02:30 BST"]  # the scheduler agrees


def test_a_daily_time_in_the_autumn_overlap_runs_once_at_the_first(home: Home) -> None:  # noqa: F811
    now = dt.datetime(2027, 10, 30, 12, 0, tzinfo=UTC)
    routine_id, note = _created_with_note(home, now, schedule={"times": ["01:30"]})
    assert note is not None and note.startswith(OVERLAP_NOTE)  # then next year's spring gap
    assert _fired_on(home, routine_id, dt.date(2027, 10, 31)) == ["01:30 BST"]


def test_a_one_shot_without_an_offset_in_the_gap_or_overlap(home: Home) -> None:  # noqa: F811
    now = dt.datetime(2027, 3, 1, 12, 0, tzinfo=UTC)
    gap_id, gap_note = _created_with_note(home, now, schedule={"at": "2027-03-28T01:30"})
    assert gap_note == GAP_NOTE
    assert _fired_on(home, gap_id, dt.date(2027, 3, 28)) == ["02:30 BST"]
    overlap_id, overlap_note = _created_with_note(home, now, schedule={"at": "2027-10-31T01:30"})
    assert overlap_note == OVERLAP_NOTE
    assert _fired_on(home, overlap_id, dt.date(2027, 10, 31)) == ["01:30 BST"]
    # With an offset the instant is explicit: nothing to say.
    assert _created_with_note(home, now, schedule={"at": "2027-03-28T01:45:00Z"})[1] is None


def test_times_that_run_normally_get_no_note(home: Home) -> None:  # noqa: F811
    now = dt.datetime(2027, 3, 1, 12, 0, tzinfo=UTC)
    assert _created_with_note(home, now, schedule={"times": ["12:00", "03:00", "00:30"]})[1] is None
    # 01:30 on Mondays only: neither change (both on Sundays) touches it.
    assert _created_with_note(home, now, schedule={"times": ["01:30"], "days": ["mon"]})[1] is None


def _walk_day(schedule: Schedule, tz_name: str, day: dt.date, now: dt.datetime) -> list[str]:
    """The scheduler's occurrences on the local ``day``, walked from ``now`` as it walks them."""
    tz = ZoneInfo(tz_name)
    occurrences = Occurrences.of(schedule, tz_name)
    start, end = local_day_bounds(day, tz)
    found, moment = [], occurrences.first_at_or_after(now)
    while moment is not None and moment < end:
        if moment >= start:
            found.append(moment.astimezone(tz).strftime("%H:%M"))
        moment = occurrences.next_after(moment)
    return found


@pytest.mark.parametrize(
    ("schedule", "tz_name", "day", "expected_note", "expected_runs"),
    [
        (Schedule(times=("02:30",)), "America/New_York", dt.date(2027, 3, 14),
         "02:30 does not exist on 2027-03-14 in America/New_York; it will run at 03:30", ["03:30"]),
        (Schedule(times=("02:15",)), "Australia/Lord_Howe", dt.date(2027, 10, 3),  # a half-hour change
         "02:15 does not exist on 2027-10-03 in Australia/Lord_Howe; it will run at 02:45", ["02:45"]),
        # APScheduler runs only the first time of the skipped hour; the note says so rather than guess.
        (Schedule(cron="*/15 1 * * *"), "Europe/London", dt.date(2027, 3, 28),
         "01:00, 01:15, 01:30 and 01:45 do not exist on 2027-03-28 in Europe/London; instead it will run once, "
         "at 02:00", ["02:00"]),
        (Schedule(times=("01:30", "02:30")), "Europe/London", dt.date(2027, 3, 28),
         "01:30 does not exist on 2027-03-28 in Europe/London; it will not run that day (the next run is at 02:30)",
         ["02:30"]),
        (Schedule(times=("01:00", "01:15")), "Europe/London", dt.date(2027, 10, 31),
         "01:00 and 01:15 happen twice on 2027-10-31 in Europe/London (BST, then GMT); they will run once, at the "
         "first (BST)", ["01:00", "01:15"]),
    ],
)
def test_the_note_states_what_the_trigger_does(
    schedule: Schedule, tz_name: str, day: dt.date, expected_note: str, expected_runs: list[str]
) -> None:
    now = dt.datetime.combine(day - dt.timedelta(days=1), dt.time(12), tzinfo=UTC)
    note = dst_note(schedule, tz_name, None, None, now)
    assert note is not None and note.split(". ")[0] == expected_note
    assert [run for run in _walk_day(schedule, tz_name, day, now) if run < "04:00"] == expected_runs


def test_times_in_the_repeated_hour_each_run_at_the_first_instance() -> None:
    # APScheduler's OrTrigger took 01:00 GMT (a repeat, dropped) for earlier than 01:15 BST: 01:15 was lost.
    now = dt.datetime(2027, 10, 30, 12, 0, tzinfo=UTC)
    runs = _walk_day(Schedule(times=("01:00", "01:15", "01:30")), "Europe/London", dt.date(2027, 10, 31), now)
    assert runs == ["01:00", "01:15", "01:30"]


def test_a_frequent_cron_keeps_running_after_the_repeated_hour() -> None:
    # More than eight repeated instances in the hour once ended the walk: the routine never ran again.
    now = dt.datetime(2027, 10, 30, 12, 0, tzinfo=UTC)
    schedule = Schedule(cron="*/5 1 * * *")
    assert len(_walk_day(schedule, "Europe/London", dt.date(2027, 10, 31), now)) == 12
    assert len(_walk_day(schedule, "Europe/London", dt.date(2027, 11, 1), now)) == 12


def test_the_note_is_in_the_post_and_patch_answers(client: TestClient, make_chair: Callable[..., dict]) -> None:
    forward, back = clock_changes()
    chair, other = make_chair(), make_chair(y=1.5)
    gap = f"01:30 does not exist on {forward.isoformat()} in Europe/London; it will run at 02:30"
    overlap = (f"01:30 happens twice on {back.isoformat()} in Europe/London (BST, then GMT); it will run once, at "
               "the first (01:30 BST)")
    expected = f"{gap}. {overlap}" if forward < back else f"{overlap}. {gap}"
    nightly = create(client, chair["id"], schedule={"times": ["01:30"]}, mode="depart_at")
    assert nightly["note"] == expected
    assert client.get(f"/routines/{nightly['id']}", headers=VIEWER).json()["note"] is None
    assert client.patch(f"/routines/{nightly['id']}", json={"label": "night"}, headers=CAREGIVER).json()["note"] is None

    once = create(client, other["id"], schedule={"at": f"{forward.isoformat()}T01:30"}, mode="depart_at")
    assert once["note"] == gap
    assert once["next_run_at"] == f"{forward.isoformat()}T02:30:00+01:00"
    patched = client.patch(
        f"/routines/{once['id']}", json={"schedule": {"at": f"{back.isoformat()}T01:30"}}, headers=CAREGIVER
    )
    assert patched.status_code == 200, patched.text
    assert patched.json()["note"] == overlap
    assert patched.json()["next_run_at"] == f"{back.isoformat()}T01:30:00+01:00"  # the first: BST


# ----- 4. destinations no route reaches ---------------------------------------------------------------


def test_a_walled_in_destination_is_refused_with_the_routers_reason(client: TestClient, chair: dict) -> None:
    for mode in ("arrive_by", "depart_at"):
        response = client.post("/routines", json=body(chair["id"], destination="garden", mode=mode),
                               headers=CAREGIVER)
        assert problems(response) == [(
            ["body", "destination"],
            "value_error",
            f"no route from chair {chair['id']}'s pose to 'Garden': destination enclosed: no way leads there from "
            'the start, whatever the chair\'s size; give "force": true to store the routine anyway',
        )]
    assert client.get("/routines", headers=VIEWER).json() == []


def test_a_gap_narrower_than_the_chair_is_refused(client: TestClient) -> None:
    plan = corridor_plan(name="Narrow gate")
    west = next(w for w in plan["walls"] if w["x1"] == 10.0 and w["x2"] == 10.0)
    plan["walls"].remove(west)  # the garden's west fence, with a 0.4 m gate in it
    plan["walls"] += [dict(west, y1=2.0, y2=0.3), dict(copy.deepcopy(west), y1=-0.3, y2=-2.0)]
    stored = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert stored.status_code == 201, stored.text
    plan_id = stored.json()["id"]
    chair = client.post(
        "/chairs", json={"name": "narrow", "floorplan_id": plan_id, "pose": {"x": 0, "y": 0, "theta": 0}},
        headers=CAREGIVER,
    ).json()
    [(loc, _, msg)] = problems(client.post("/routines", json=body(chair["id"], destination="Garden"),
                                           headers=CAREGIVER))
    assert loc == ["body", "destination"]
    assert re.fullmatch(
        rf"no route from chair {chair['id']}'s pose to 'Garden': no gap wide enough for this chair: narrowest "
        r"[\d.]+ m, chair needs [\d.]+ m; give \"force\": true to store the routine anyway",
        msg,
    ), msg


def test_force_stores_it_with_the_eta_problem(client: TestClient, chair: dict) -> None:
    forced = create(client, chair["id"], destination="Garden", force=True)
    assert forced["destination"] == "Garden"
    assert forced["eta_problem"].startswith("no route from the chair's pose")
    assert forced["next_run_at"] is not None
    # Later changes that keep the trip are not re-checked; a new unreachable trip is, unless forced again.
    assert client.patch(f"/routines/{forced['id']}", json={"label": "x"}, headers=CAREGIVER).status_code == 200
    lounge = create(client, chair["id"], destination="Lounge", schedule={"times": ["15:00"]})
    moved = client.patch(f"/routines/{lounge['id']}", json={"destination": "Garden"}, headers=CAREGIVER)
    assert ["body", "destination"] in locs(moved)
    assert client.get(f"/routines/{lounge['id']}", headers=VIEWER).json()["destination"] == "Lounge"
    again = client.patch(f"/routines/{lounge['id']}", json={"destination": "Garden", "force": True},
                         headers=CAREGIVER)
    assert again.status_code == 200 and again.json()["destination"] == "Garden"


# ----- 5. the ETA's pre-flight has a wall-clock budget -----------------------------------------------------


def test_an_eta_past_its_budget_is_stored_as_the_eta_problem(
    tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The estimate runs in the request thread: past the pre-flight's budget for the plan it stops, and the
    # routine is stored as any routine whose ETA cannot be computed is (accepted, with `eta_problem`).
    from service.app import create_app
    from service.control import preflight

    from .conftest import make_settings

    monkeypatch.setattr(preflight, "BUDGET_PER_ELEMENT_S", 0.0)
    with TestClient(create_app(make_settings(tmp_path / "eta.db", preflight_budget_s=1e-6))) as client:
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
        chair = client.post("/chairs", json={"name": "c", "floorplan_id": plan["id"], "pose": {"x": 0, "y": 0}},
                            headers=CAREGIVER).json()
        routine = create(client, chair["id"])
        assert routine["eta_s"] is None
        assert routine["eta_problem"] == (
            "the ETA's pre-flight ran past its budget of 1e-06 s for a plan of 12 obstacles and 4 walls")
        patched = client.patch(f"/routines/{routine['id']}", json={"destination": "Lounge"},
                               headers=CAREGIVER)
        assert patched.status_code == 200 and patched.json()["eta_problem"].startswith("the ETA's pre-flight ran")


def test_the_eta_simulation_stops_within_its_budget() -> None:
    import math
    import time

    import numpy as np

    from floorplans import load_plan
    from floorplans.planning import plan_chair, plan_gains, plan_scene
    from service.routines.eta import EtaEstimator

    plan = load_plan("care_home")
    geometry = plan_chair(plan)
    assert geometry is not None
    scene, gains = plan_scene(plan, plan_gains(plan)), plan_gains(plan)
    # Entrance hall to bedroom 6 straight at the goal, at 1 kHz: thousands of steps, then a stall or arrival.
    start, goal = (16.5, 1.6, math.pi / 2), plan.destination("bedroom 6").spot_poses()[0][:2]

    def within(budget_s: float) -> tuple[object, float]:
        began = time.monotonic()
        result = EtaEstimator._simulate_within(began + budget_s, scene, geometry, gains, start, goal, 0.001,
                                               np.empty((0, 2)))
        return result, time.monotonic() - began

    full, full_s = within(600.0)
    assert full is not None and full.steps > 2_000
    cut, cut_s = within(full_s / 8)
    assert cut is None  # the budget ran out before the run could end
    assert cut_s < full_s / 2, (cut_s, full_s)
    again, _ = within(600.0)
    assert again is not None and (again.status, again.time_s) == (full.status, full.time_s)  # deterministic
