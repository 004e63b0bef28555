"""Skipping a routine's occurrences (a date, or a date and time) and running a routine now."""

from __future__ import annotations

import datetime as dt
import logging
from typing import TYPE_CHECKING

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.errors import ConflictError, InvalidInputError, NotFoundError
from service.routines.models import (
    OPEN_OCCURRENCE_STATUSES,
    OccurrenceReason,
    OccurrenceRecord,
    OccurrenceStatus,
    RoutineSkipRecord,
)
from service.routines.schedule import (
    local_day_bounds,
    zone,
)
from service.routines.schemas import (
    SkipRead,
    SkipRequest,
)
from service.settings import Settings
from service.trips.models import TripRecord, TripSource
from service.trips.schemas import NavigateRequest
from service.trips.service import navigate

if TYPE_CHECKING:
    from service.control.client import ControlPlane

from service.routines.service import get_routine, is_active, locked_routine, occurrences_of, settle

log = logging.getLogger(__name__)


def skip(session: Session, routine_id: int, request: SkipRequest, *, now: dt.datetime) -> SkipRead:
    """Skip the occurrence(s) on a local date (and time); 422 when there is none, 409 when it already ran."""
    routine = locked_routine(session, routine_id)
    tz = zone(routine.timezone)
    start, end = local_day_bounds(request.date, tz)

    def wanted(planned: dt.datetime) -> bool:
        return request.time is None or planned.astimezone(tz).strftime("%H:%M") == request.time

    recorded = [
        occurrence
        for occurrence in session.scalars(
            select(OccurrenceRecord).where(
                OccurrenceRecord.routine_id == routine.id,
                OccurrenceRecord.manual.is_(False),
                OccurrenceRecord.planned_at >= start,
                OccurrenceRecord.planned_at < end,
            )
        )
        if wanted(occurrence.planned_at)
    ]
    recorded_times = {occurrence.planned_at for occurrence in recorded}
    upcoming: list[dt.datetime] = []
    if is_active(routine) and routine.next_planned_at is not None:
        upcoming = [
            planned
            for planned in occurrences_of(routine).between(max(start, routine.next_planned_at), end)
            if wanted(planned) and planned not in recorded_times
        ]
    what = f"{request.date.isoformat()}" + (f" at {request.time}" if request.time else "")
    if not recorded and not upcoming:
        raise InvalidInputError.at(("body", "date"), f"routine {routine.id} has no occurrence on {what} ({tz.key})")

    skipped = list(upcoming)
    already_ran: list[str] = []
    for occurrence in recorded:
        if occurrence.status in OPEN_OCCURRENCE_STATUSES:
            settle(occurrence, OccurrenceStatus.SKIPPED, OccurrenceReason.SKIPPED, request.note, now)
            skipped.append(occurrence.planned_at)
        elif occurrence.status == OccurrenceStatus.SKIPPED:
            skipped.append(occurrence.planned_at)
        elif occurrence.status == OccurrenceStatus.STARTED:
            already_ran.append(f"trip {occurrence.trip_id}")
        else:
            already_ran.append(f"{occurrence.status} ({occurrence.reason})")
    if not skipped:
        ran = ", ".join(already_ran)
        raise ConflictError(f"the occurrence of routine {routine.id} on {what} has already run: {ran}")

    existing = session.scalar(
        select(RoutineSkipRecord).where(
            RoutineSkipRecord.routine_id == routine.id,
            RoutineSkipRecord.date == request.date,
            RoutineSkipRecord.time.is_(None) if request.time is None else RoutineSkipRecord.time == request.time,
        )
    )
    if existing is None:
        session.add(
            RoutineSkipRecord(
                routine_id=routine.id, date=request.date, time=request.time, note=request.note, created_at=now
            )
        )
    elif request.note:
        existing.note = request.note
    session.flush()
    return SkipRead(
        routine_id=routine.id,
        date=request.date,
        time=request.time,
        note=request.note,
        skipped=[moment.astimezone(tz) for moment in sorted(skipped)],
    )


def unskip(session: Session, routine_id: int, date: dt.date, time: str | None) -> None:
    """Forget a skip (occurrences already recorded as skipped stay so); 404 when there is none."""
    routine = locked_routine(session, routine_id)
    query = select(RoutineSkipRecord).where(RoutineSkipRecord.routine_id == routine.id, RoutineSkipRecord.date == date)
    if time is not None:
        query = query.where(RoutineSkipRecord.time == time)
    found = list(session.scalars(query))
    if not found:
        raise NotFoundError(f"routine {routine.id} has no skip on {date.isoformat()}" + (f" at {time}" if time else ""))
    for record in found:
        session.delete(record)
    session.flush()


def run_now(
    session: Session, routine_id: int, control_plane: ControlPlane, *, settings: Settings, now: dt.datetime
) -> tuple[OccurrenceRecord, TripRecord]:
    """Start the routine's trip at once (also when disabled); 409 when the chair is not idle."""
    routine = get_routine(session, routine_id)
    trip = navigate(
        session,
        NavigateRequest(chair_id=routine.chair_id, destination=routine.destination, wait=True),
        control_plane,
        source=TripSource.ROUTINE,
        routine_id=routine.id,
        spot_deadline=now + dt.timedelta(seconds=settings.routine_grace_s),
    )
    occurrence = OccurrenceRecord(
        routine_id=routine.id,
        chair_id=routine.chair_id,
        destination=routine.destination,
        planned_at=now,
        due_at=now,
        deadline_at=now,
        manual=True,
        attempts=1,
        trip_id=trip.id,
        created_at=now,
    )
    settle(occurrence, OccurrenceStatus.STARTED, None, "run now (POST /routines/{id}/run)", now)
    session.add(occurrence)
    session.flush()
    return occurrence, trip


