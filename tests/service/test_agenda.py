"""GET /agenda: a day's occurrences in time order, each a trip (and how it ended) or the reason there was none.

Most tests build the day with the scheduler on a clock they control (``service.routines.agenda.agenda``
with an explicit ``now``); the last ones go through HTTP.
"""

from __future__ import annotations

import datetime as dt
from typing import Any
from zoneinfo import ZoneInfo

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from service.chairs.models import ChairStatus
from service.db import unit_of_work
from service.errors import InvalidInputError
from service.routines import agenda as agendas
from service.routines import service as routines
from service.routines import skips
from service.routines.schemas import Agenda, SkipRequest
from service.trips.models import TripRecord, TripStatus

from .conftest import CAREGIVER, VIEWER
from .test_routines_scheduler import Home, home  # noqa: F401  (the fixture)

UTC = dt.UTC
LONDON = ZoneInfo("Europe/London")
DAY = dt.date(2026, 6, 1)  # a Monday, BST (UTC+1)


def london(hour: int, minute: int = 0, day: dt.date = DAY) -> dt.datetime:
    return dt.datetime.combine(day, dt.time(hour, minute), tzinfo=LONDON).astimezone(UTC)


def agenda_of(home: Home, now: dt.datetime, day: dt.date = DAY, **options: Any) -> Agenda:  # noqa: F811
    with home.sessions() as session:
        return agendas.agenda(
            session,
            day,
            tz_name=options.get("tz_name", "Europe/London"),
            chair_id=options.get("chair_id"),
            settings=home.settings,
            now=now,
        )


def rows(agenda: Agenda) -> list[tuple[str, str, str, str | None, str | None]]:
    return [
        (
            item.scheduled_at.strftime("%H:%M"),
            item.destination,
            item.outcome,
            item.reason,
            None if item.trip_status is None else item.trip_status.value,
        )
        for item in agenda.items
    ]


def test_a_day_of_trips_reasons_and_plans_in_time_order(home: Home) -> None:  # noqa: F811
    two = home.chair_ids[1]
    start = london(6)
    meals = home.routine(start, schedule={"times": ["08:00", "12:00", "18:00"]}, label="Meals")
    home.routine(start, chair_id=two, destination="Lounge", schedule={"times": ["09:00"]})
    walk = home.routine(start, destination="Lounge", schedule={"times": ["10:00", "15:00"]})
    with unit_of_work(home.sessions) as session:
        skips.skip(session, walk, SkipRequest(date=DAY, time="15:00", note="doctor"), now=start)
    home.set_chair(two, ChairStatus.STOPPED)
    scheduler = home.scheduler("A")

    moment = start
    while moment <= london(12, 5):
        scheduler.poll(moment)
        if moment == london(8, 30):  # the breakfast trip arrives
            home.finish_trips()  # (the 10:00 trip is still going at noon)
        moment += dt.timedelta(minutes=1)

    agenda = agenda_of(home, london(12, 5))
    assert rows(agenda) == [
        ("08:00", "Dining room", "trip", None, "succeeded"),
        ("09:00", "Lounge", "missed", "chair stopped", None),
        ("10:00", "Lounge", "trip", None, "queued"),
        ("12:00", "Dining room", "waiting", "chair busy", None),  # chair 1 still on the 10:00 trip
        ("15:00", "Lounge", "skipped", "skipped", None),
        ("18:00", "Dining room", "planned", None, None),
    ]
    items = agenda.items
    assert [item.routine_name for item in items][:1] == ["Meals"]
    assert items[0].routine_id == meals and items[0].occurrence_id is not None
    assert items[4].detail == "doctor" and items[4].occurrence_id is None
    assert all(item.scheduled_at.utcoffset() == dt.timedelta(hours=1) for item in items)
    # depart_at routines leave at their time
    assert all(item.expected_departure == item.scheduled_at for item in items)

    # The chair comes back before the grace period ends: the noon occurrence runs late, as a trip.
    home.finish_trips()
    scheduler.poll(london(12, 6))
    assert rows(agenda_of(home, london(12, 7)))[3] == ("12:00", "Dining room", "trip", None, "queued")
    assert [r[:3] for r in rows(agenda_of(home, london(12, 7), chair_id=two))] == [("09:00", "Lounge", "missed")]


def test_failed_and_cancelled_trips_show_how_they_ended(home: Home) -> None:  # noqa: F811
    home.routine(london(6), schedule={"times": ["08:00", "09:00"]})
    scheduler = home.scheduler("A")
    scheduler.poll(london(8))
    with unit_of_work(home.sessions) as session:
        session.execute(update(TripRecord).values(status=TripStatus.FAILED.value, reason="pre-flight stalled"))
    home.set_chair(home.chair_ids[0], ChairStatus.IDLE)
    scheduler.poll(london(9))
    [first, second] = agenda_of(home, london(10)).items
    assert (first.outcome, first.trip_status, first.trip_reason) == ("trip", TripStatus.FAILED, "pre-flight stalled")
    assert (second.outcome, second.trip_status) == ("trip", TripStatus.QUEUED)


def test_arrive_by_items_show_the_expected_departure(home: Home) -> None:  # noqa: F811
    home.routine(london(6), mode="arrive_by", schedule={"times": ["12:00"]})
    [item] = agenda_of(home, london(7)).items
    assert item.outcome == "planned"
    assert item.scheduled_at == london(12)
    assert item.expected_departure == london(12) - dt.timedelta(seconds=300 + 120)
    home.scheduler("A").poll(london(11, 53))
    [item] = agenda_of(home, london(11, 54)).items
    assert (item.outcome, item.expected_departure) == ("trip", london(11, 53))


def test_downtime_occurrences_appear_as_missed(home: Home) -> None:  # noqa: F811
    home.routine(london(6), schedule={"times": ["08:00"]})
    # No scheduler ran all morning; one starts at 10:00 (the 08:00 grace ended at 08:10).
    before = agenda_of(home, london(9, 59))
    assert [(item.outcome) for item in before.items] == ["pending"]
    home.scheduler("A").poll(london(10))
    [item] = agenda_of(home, london(10)).items
    assert (item.outcome, item.reason) == ("missed", "service down")
    assert "service was down" in (item.detail or "")


def test_a_deleted_routine_keeps_its_past_and_loses_its_future(home: Home) -> None:  # noqa: F811
    routine_id = home.routine(london(6), schedule={"times": ["08:00", "12:00"]})
    home.scheduler("A").poll(london(8))
    with unit_of_work(home.sessions) as session:
        routines.delete_routine(session, routine_id, now=london(9))
    assert rows(agenda_of(home, london(13))) == [("08:00", "Dining room", "trip", None, "queued")]


def test_the_day_follows_the_time_zone(home: Home) -> None:  # noqa: F811
    the_day_before = london(6, day=DAY - dt.timedelta(days=1))
    home.routine(the_day_before, schedule={"times": ["00:30", "23:30"]}, timezone="Europe/London")
    london_day = agenda_of(home, london(6), day=DAY)
    assert [item.scheduled_at.strftime("%H:%M") for item in london_day.items] == ["00:30", "23:30"]
    # In UTC, 00:30 BST on 2 June is 23:30 UTC on 1 June: that day has 23:30 BST (22:30Z) and 00:30 BST of the 2nd.
    utc_day = agenda_of(home, london(6), day=DAY, tz_name="UTC")
    assert [item.scheduled_at.isoformat() for item in utc_day.items] == [
        "2026-06-01T22:30:00+00:00",
        "2026-06-01T23:30:00+00:00",
    ]


def test_a_dst_day_lists_each_local_time_once(home: Home) -> None:  # noqa: F811
    fall_back = dt.date(2026, 10, 25)
    home.routine(london(6), schedule={"cron": "0 * * * *"})
    items = agenda_of(home, london(6), day=fall_back).items
    hours = [item.scheduled_at.strftime("%H:%M") for item in items]
    assert hours == [f"{hour:02d}:00" for hour in range(24)]  # a 25-hour day, 01:00 only once


def test_pages_of_recorded_and_planned_occurrences_join_up_to_the_whole_day(home: Home) -> None:  # noqa: F811
    two = home.chair_ids[1]
    home.routine(london(6), schedule={"times": ["08:00", "12:00", "18:00"]}, label="Meals")
    home.routine(london(6), chair_id=two, destination="Lounge", schedule={"cron": "30 */2 * * *"})
    home.scheduler("A").poll(london(8))  # 06:30 and 08:00 are recorded, the rest still to come
    whole = agenda_of(home, london(8, 1))
    assert len(whole.items) == 3 + 9 and not whole.has_more

    def page(offset: int) -> Agenda:
        with home.sessions() as session:
            return agendas.agenda(session, DAY, tz_name="Europe/London", chair_id=None, settings=home.settings,
                                   now=london(8, 1), limit=4, offset=offset)

    pages, offset = [], 0
    while True:
        found = page(offset)
        pages.append(found)
        if found.next_offset is None:
            break
        offset = found.next_offset
    assert [item for found in pages for item in found.items] == whole.items
    assert [found.has_more for found in pages] == [True, True, False]
    assert any(item.occurrence_id is not None for item in whole.items)  # recorded ones among them


def test_a_page_past_the_window_is_refused_before_any_walk(home: Home) -> None:  # noqa: F811
    for chair_id in home.chair_ids:  # 2,880 occurrences that day
        home.routine(london(0, day=DAY - dt.timedelta(days=1)), chair_id=chair_id, schedule={"cron": "* * * * *"})
    with home.sessions() as session, pytest.raises(InvalidInputError) as refused:
        agendas.agenda(session, DAY, tz_name="Europe/London", chair_id=None, settings=home.settings,
                        now=london(6), limit=agendas.AGENDA_MAX_LIMIT, offset=agendas.AGENDA_WINDOW)
    [(where, message)] = refused.value.problems
    assert where == ("query", "offset") and f"{agendas.AGENDA_WINDOW:,}" in message
    # The deepest page that fits: full, more follows, but no next offset past the window.
    with home.sessions() as session:
        last = agendas.agenda(session, DAY, tz_name="Europe/London", chair_id=None, settings=home.settings,
                               now=london(6), limit=100, offset=agendas.AGENDA_WINDOW - 100)
    assert len(last.items) == 100 and last.has_more and last.next_offset is None


# ----- over HTTP --------------------------------------------------------------------------------------


def test_agenda_over_http(client: TestClient, chair: dict) -> None:
    next_year = dt.datetime.now(UTC).year + 1
    created = client.post(
        "/routines",
        json={
            "chair_id": chair["id"],
            "destination": "Lounge",
            "schedule": {"times": ["09:00", "17:00"]},
            "mode": "depart_at",
            "label": "Walk",
        },
        headers=CAREGIVER,
    )
    assert created.status_code == 201, created.text
    response = client.get("/agenda", params={"date": f"{next_year}-07-01"}, headers=VIEWER)
    assert response.status_code == 200
    agenda = response.json()
    assert (agenda["date"], agenda["timezone"]) == (f"{next_year}-07-01", "Europe/London")
    assert [(i["scheduled_at"], i["outcome"], i["routine_name"]) for i in agenda["items"]] == [
        (f"{next_year}-07-01T09:00:00+01:00", "planned", "Walk"),
        (f"{next_year}-07-01T17:00:00+01:00", "planned", "Walk"),
    ]
    other = client.get("/agenda", params={"date": f"{next_year}-07-01", "chair_id": chair["id"] + 1}, headers=VIEWER)
    assert other.json()["items"] == []
    assert client.get("/agenda", headers=VIEWER).status_code == 200  # default: today
    assert client.get("/agenda", params={"date": "2026-13-01"}, headers=VIEWER).status_code == 422
    bad_zone = client.get("/agenda", params={"timezone": "Mars/Olympus"}, headers=VIEWER)
    assert bad_zone.status_code == 422 and bad_zone.json()["detail"][0]["loc"] == ["query", "timezone"]
    assert client.get("/agenda").status_code == 401
