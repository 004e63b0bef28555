"""Appending to the event log (in the changing transaction) and reading it back in order."""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable
from typing import Any

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from service.chairs.models import ChairRecord
from service.db import utcnow
from service.events.models import EVENT_SEQUENCE, EventRecord, EventSequenceRecord, EventType
from service.events.schemas import ChairChange, StreamEvent, TripChange
from service.trips.models import TripRecord


def append(session: Session, event_type: EventType, data: dict[str, Any], *, alert_id: int | None = None) -> int:
    """Append one event to the log in ``session``'s transaction; returns its number. The counter's row stays
    locked until the transaction ends, so events commit in the order of their numbers."""
    table = EventSequenceRecord
    bumped = session.execute(update(table).where(table.name == EVENT_SEQUENCE).values(last=table.last + 1)
                             .execution_options(synchronize_session=False))
    if not bumped.rowcount:  # type: ignore[attr-defined]  # the migration seeds the row; be robust anyway
        session.add(EventSequenceRecord(name=EVENT_SEQUENCE, last=1))
        session.flush()
    number = int(session.scalar(select(table.last).where(table.name == EVENT_SEQUENCE)) or 0)
    session.add(EventRecord(id=number, type=event_type.value, alert_id=alert_id, created_at=utcnow(), data=data))
    session.flush()
    return number


def trips_changed(session: Session, trip_ids: Iterable[int]) -> None:
    """Append a ``trip.status`` event for each trip, as its row now is (call it after the status update)."""
    ids = sorted(set(trip_ids))
    if not ids:
        return
    table = TripRecord
    rows = session.execute(select(table.id, table.chair_id, table.floorplan_id, table.status, table.reason,
                                  table.source, table.routine_id, table.destination_name)
                           .where(table.id.in_(ids)).order_by(table.id)).all()
    for row in rows:
        change = TripChange(trip_id=row.id, chair_id=row.chair_id, floorplan_id=row.floorplan_id, status=row.status,
                            reason=row.reason, source=row.source, routine_id=row.routine_id,
                            destination=row.destination_name)
        append(session, EventType.TRIP_STATUS, change.model_dump(mode="json"))


def chairs_changed(session: Session, chair_ids: Iterable[int]) -> None:
    """Append a ``chair.status`` event for each chair, as its row now is (call it after the status update)."""
    ids = sorted(set(chair_ids))
    if not ids:
        return
    table = ChairRecord
    rows = session.execute(select(table.id, table.name, table.floorplan_id, table.status, table.status_reason)
                           .where(table.id.in_(ids)).order_by(table.id)).all()
    for row in rows:
        change = ChairChange(chair_id=row.id, name=row.name, floorplan_id=row.floorplan_id, status=row.status,
                             status_reason=row.status_reason)
        append(session, EventType.CHAIR_STATUS, change.model_dump(mode="json"))


def read_after(session: Session, after: int, limit: int) -> list[StreamEvent]:
    """Up to ``limit`` events numbered above ``after``, in order."""
    rows = session.scalars(select(EventRecord).where(EventRecord.id > after).order_by(EventRecord.id).limit(limit))
    return [StreamEvent(id=row.id, type=row.type, timestamp=row.created_at, data=row.data) for row in rows]


def last_number(session: Session) -> int:
    """The last event number given (0 before the first): one read of the counter's row."""
    last = session.scalar(select(EventSequenceRecord.last).where(EventSequenceRecord.name == EVENT_SEQUENCE))
    return int(last or 0)


def bounds(session: Session) -> tuple[int | None, int]:
    """The oldest event still kept (None when none is) and the last number given."""
    oldest = session.scalar(select(func.min(EventRecord.id)))
    return (None if oldest is None else int(oldest)), last_number(session)


def prune(session: Session, before: dt.datetime, *, keep_after: int | None = None) -> int:
    """Forget events stored before ``before`` — but none numbered above ``keep_after``; how many were deleted."""
    statement = delete(EventRecord).where(EventRecord.created_at < before)
    if keep_after is not None:
        statement = statement.where(EventRecord.id <= keep_after)
    result = session.execute(statement.execution_options(synchronize_session=False))
    return int(result.rowcount or 0)  # type: ignore[attr-defined]
