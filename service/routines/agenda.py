"""The agenda: every routine's occurrences in a window, planned and recorded, in one order, paged."""

from __future__ import annotations

import datetime as dt
import heapq
import itertools
import logging
from collections.abc import Iterator
from typing import TYPE_CHECKING
from zoneinfo import ZoneInfo

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.errors import InvalidInputError
from service.routines.models import (
    OccurrenceReason,
    OccurrenceRecord,
    RoutineMode,
    RoutineRecord,
    RoutineSkipRecord,
)
from service.routines.schedule import (
    local_day_bounds,
    zone,
)
from service.routines.schemas import (
    OUTCOME_OF_STATUS,
    Agenda,
    AgendaItem,
)
from service.settings import Settings
from service.trips.models import TripRecord, TripStatus

if TYPE_CHECKING:
    pass

from service.routines.service import (
    departure_of,
    matching_skip,
    occurrences_of,
    skips_by_routine,
)

log = logging.getLogger(__name__)

#: Occurrences on one page of the agenda unless asked otherwise, and at most.
AGENDA_PAGE = 200
AGENDA_MAX_LIMIT = 1000
#: ``offset + limit`` of an agenda page is at most this: the occurrences one request may compute (each costs
#: a step of the schedule's trigger, ~20 µs; the widest page took about 0.05 s with 20 routines firing every
#: minute, 28,800 occurrences a day). A busier day is read a chair at a time.
AGENDA_WINDOW = 2000


def _planned_item(
    routine: RoutineRecord, planned: dt.datetime, skips: list[RoutineSkipRecord], tz: ZoneInfo, settings: Settings,
    now: dt.datetime,
) -> AgendaItem:
    """An occurrence still to come, as the agenda shows it: planned, pending (due now) or skipped."""
    leaves = departure_of(routine, planned, settings)
    skip_record = matching_skip(skips, planned, routine.timezone)
    if skip_record is not None:
        outcome, reason, detail = "skipped", OccurrenceReason.SKIPPED.value, skip_record.note
    else:
        outcome, reason, detail = ("pending" if leaves <= now else "planned"), None, None
    return AgendaItem(
        routine_id=routine.id,
        routine_name=routine.label or f"routine {routine.id}",
        label=routine.label,
        chair_id=routine.chair_id,
        destination=routine.destination,
        mode=RoutineMode(routine.mode),
        scheduled_at=planned.astimezone(tz),
        expected_departure=leaves.astimezone(tz),
        outcome=outcome,
        reason=reason,
        detail=detail,
        occurrence_id=None,
        manual=False,
        trip_id=None,
        trip_status=None,
        trip_reason=None,
        trip_started_at=None,
        trip_finished_at=None,
    )


def _recorded_item(occurrence: OccurrenceRecord, routine: RoutineRecord, trip: TripRecord | None,
                   tz: ZoneInfo) -> AgendaItem:
    return AgendaItem(
        routine_id=routine.id,
        routine_name=routine.label or f"routine {routine.id}",
        label=routine.label,
        chair_id=occurrence.chair_id,
        destination=occurrence.destination,
        mode=RoutineMode(routine.mode),
        scheduled_at=occurrence.planned_at.astimezone(tz),
        expected_departure=occurrence.due_at.astimezone(tz),
        outcome=OUTCOME_OF_STATUS[occurrence.status],
        reason=occurrence.reason,
        detail=occurrence.detail,
        occurrence_id=occurrence.id,
        manual=occurrence.manual,
        trip_id=occurrence.trip_id,
        trip_status=TripStatus(trip.status) if trip is not None else None,
        trip_reason=trip.reason if trip is not None else None,
        trip_started_at=trip.started_at if trip is not None else None,
        trip_finished_at=trip.finished_at if trip is not None else None,
    )


def check_agenda_window(limit: int, offset: int) -> None:
    """422 naming the parameter when a page reaches past the occurrences one request may compute."""
    if not 1 <= limit <= AGENDA_MAX_LIMIT:
        raise InvalidInputError.at(("query", "limit"), f"limit must be 1 to {AGENDA_MAX_LIMIT:,} occurrences")
    if offset < 0 or offset + limit > AGENDA_WINDOW:
        raise InvalidInputError.at(
            ("query", "offset"),
            f"offset + limit must be at most {AGENDA_WINDOW:,} (got {offset:,} + {limit:,}): one request "
            "computes at most that many of a day's occurrences; read a busier day a chair at a time (chair_id)",
        )


#: One entry of the agenda's merge: (scheduled instant, routine id, occurrence id or 0, what it is). A recorded
#: occurrence comes as its item; one still to come as its routine, made an item only if it is on the page.
_Entry = tuple[dt.datetime, int, int, AgendaItem | RoutineRecord]


def _entry_order(entry: _Entry) -> tuple[dt.datetime, int, int]:
    return entry[0], entry[1], entry[2]


def agenda(
    session: Session,
    day: dt.date,
    *,
    tz_name: str,
    chair_id: int | None,
    settings: Settings,
    now: dt.datetime,
    limit: int = AGENDA_PAGE,
    offset: int = 0,
) -> Agenda:
    """The local day ``day``'s occurrences of every routine in time order, ``limit`` of them from ``offset``:
    recorded ones with their outcome, and the ones still to come (``planned``, or ``skipped`` when a skip
    covers them). Only what the page needs is computed: the recorded rows are read in time order and
    every routine's schedule is walked lazily, merged, and stopped once the page is full — at most
    ``offset + limit + 1`` occurrences, plus each routine's first of the day (422 when ``offset + limit`` is
    past AGENDA_WINDOW). Only the page's occurrences are made into items."""
    check_agenda_window(limit, offset)
    tz = zone(tz_name)
    start, end = local_day_bounds(day, tz)
    wanted = offset + limit + 1  # one more than the page: is there a next one?

    # Cursors first, recorded rows second: an occurrence recorded in between then shows up in both (and is
    # taken from the rows), never in neither. (Reads here are not one snapshot.)
    routines_query = select(RoutineRecord).where(
        RoutineRecord.deleted_at.is_(None),
        RoutineRecord.enabled.is_(True),
        RoutineRecord.next_planned_at.is_not(None),
        RoutineRecord.next_planned_at < end,
    )
    if chair_id is not None:
        routines_query = routines_query.where(RoutineRecord.chair_id == chair_id)
    routines = list(session.scalars(routines_query))
    skips = skips_by_routine(session, (routine.id for routine in routines))
    query = (
        select(OccurrenceRecord, RoutineRecord, TripRecord)
        .join(RoutineRecord, RoutineRecord.id == OccurrenceRecord.routine_id)
        .outerjoin(TripRecord, TripRecord.id == OccurrenceRecord.trip_id)
        .where(OccurrenceRecord.planned_at >= start, OccurrenceRecord.planned_at < end)
        .order_by(OccurrenceRecord.planned_at, OccurrenceRecord.routine_id, OccurrenceRecord.id)
        .limit(wanted)
    )
    if chair_id is not None:
        query = query.where(OccurrenceRecord.chair_id == chair_id)
    recorded_entries: list[_Entry] = []
    recorded: set[tuple[int, dt.datetime]] = set()
    for occurrence, routine, trip in session.execute(query):
        if not occurrence.manual:
            recorded.add((routine.id, occurrence.planned_at))
        recorded_entries.append((occurrence.planned_at, routine.id, occurrence.id,
                                 _recorded_item(occurrence, routine, trip, tz)))

    def planned_entries(routine: RoutineRecord) -> Iterator[_Entry]:
        assert routine.next_planned_at is not None
        for planned in occurrences_of(routine).between(max(start, routine.next_planned_at), end):
            if (routine.id, planned) not in recorded:
                yield planned, routine.id, 0, routine

    merged = heapq.merge(recorded_entries, *(planned_entries(r) for r in routines), key=_entry_order)
    page = list(itertools.islice(merged, offset, wanted))
    has_more = len(page) > limit
    items = [
        what if isinstance(what, AgendaItem)
        else _planned_item(what, planned, skips.get(what.id, []), tz, settings, now)
        for planned, _, _, what in page[:limit]
    ]
    following = offset + limit
    return Agenda(date=day, timezone=tz_name, items=items, limit=limit, offset=offset, has_more=has_more,
                  next_offset=following if has_more and following < AGENDA_WINDOW else None)
