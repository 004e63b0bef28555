"""Alerts: reading and acknowledging them (the API), and the writes the monitor makes (raise, resolve,
escalate), each appending its event in the same transaction."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.alerts.models import AlertRecord, AlertType, Severity
from service.alerts.schemas import AlertRead
from service.errors import NotFoundError
from service.events.log import append
from service.events.models import EventType

MAX_ALERT_PAGE = 500
DEFAULT_ALERT_PAGE = 100


class StateFilter(StrEnum):
    OPEN = "open"
    ACKNOWLEDGED = "acknowledged"
    UNRESOLVED = "unresolved"
    RESOLVED = "resolved"
    ALL = "all"


@dataclass(frozen=True)
class Cause:
    """Something the stored state says a caregiver must be told about, as an alert to raise."""

    key: str
    type: AlertType
    severity: Severity
    title: str
    message: str
    chair_id: int | None = None
    trip_id: int | None = None
    routine_id: int | None = None
    floorplan_id: int | None = None
    details: dict[str, Any] = field(default_factory=dict)
    occurred_at: dt.datetime | None = None
    #: Raised once per key, ever (a trip's ending, a missed occurrence); otherwise raised again whenever the
    #: condition holds and no alert for it is open (a chair stopped again after its release).
    once: bool = False
    #: Raised already resolved, with this reason: a cause that cleared before its alert could be stored.
    resolved_why: str | None = None


def append_event(session: Session, event_type: EventType, alert: AlertRecord) -> int:
    """Append the alert as it now is to the event log (``service.events.log.append``)."""
    session.flush()
    return append(session, event_type, AlertRead.of(alert).model_dump(mode="json"), alert_id=alert.id)


# ----- the API ----------------------------------------------------------------------------------------------


def list_alerts(
    session: Session, *, state: StateFilter, severity: Severity | None, alert_type: AlertType | None,
    chair_id: int | None, trip_id: int | None, floorplan_id: int | None, limit: int, offset: int,
) -> tuple[list[AlertRecord], int]:
    """One page of the matching alerts, newest first, and how many match in all."""
    table = AlertRecord
    conditions: list[Any] = []
    if state is StateFilter.OPEN:
        conditions += [table.resolved_at.is_(None), table.acknowledged_at.is_(None)]
    elif state is StateFilter.ACKNOWLEDGED:
        conditions += [table.resolved_at.is_(None), table.acknowledged_at.is_not(None)]
    elif state is StateFilter.UNRESOLVED:
        conditions.append(table.resolved_at.is_(None))
    elif state is StateFilter.RESOLVED:
        conditions.append(table.resolved_at.is_not(None))
    if severity is not None:
        conditions.append(table.severity == severity.value)
    if alert_type is not None:
        conditions.append(table.type == alert_type.value)
    if chair_id is not None:
        conditions.append(table.chair_id == chair_id)
    if trip_id is not None:
        conditions.append(table.trip_id == trip_id)
    if floorplan_id is not None:
        conditions.append(table.floorplan_id == floorplan_id)
    total = session.scalar(select(func.count()).select_from(table).where(*conditions)) or 0
    rows = session.scalars(select(table).where(*conditions).order_by(table.raised_at.desc(), table.id.desc())
                           .limit(limit).offset(offset))
    return list(rows), total


def get_alert(session: Session, alert_id: int) -> AlertRecord:
    alert = session.get(AlertRecord, alert_id)
    if alert is None:
        raise NotFoundError(f"alert {alert_id} not found")
    return alert


def acknowledge(session: Session, alert_id: int, *, by: str, note: str | None, now: dt.datetime) -> AlertRecord:
    """Record the first acknowledgement (who, when, the note); acknowledging again changes nothing. A
    resolved alert can be acknowledged too (someone saw it, after the fact)."""
    alert = get_alert(session, alert_id)
    table = AlertRecord
    done = session.execute(update(table).where(table.id == alert_id, table.acknowledged_at.is_(None))
                           .values(acknowledged_at=now, acknowledged_by=by, acknowledgement_note=note)
                           .execution_options(synchronize_session=False))
    session.refresh(alert)
    if done.rowcount == 1:  # type: ignore[attr-defined]  # not when another request acknowledged it first
        append_event(session, EventType.ALERT_ACKNOWLEDGED, alert)
    return alert


# ----- the monitor's writes ---------------------------------------------------------------------------------


def raise_alert(session: Session, cause: Cause, now: dt.datetime) -> AlertRecord | None:
    """Store the cause's alert and its event; None when an alert for the cause is open already (another
    process raised it a moment ago: the unique index over open causes refuses a second)."""
    alert = AlertRecord(
        cause=cause.key, type=cause.type.value, severity=cause.severity.value, title=cause.title,
        message=cause.message, chair_id=cause.chair_id, trip_id=cause.trip_id, routine_id=cause.routine_id,
        floorplan_id=cause.floorplan_id, details=cause.details, occurred_at=cause.occurred_at, raised_at=now,
        escalated=False,
    )
    try:
        # A savepoint: on PostgreSQL a refused insert would otherwise spoil the rest of the transaction.
        with session.begin_nested():
            session.add(alert)
            session.flush()
            append_event(session, EventType.ALERT_RAISED, alert)
    except IntegrityError:
        return None
    if cause.resolved_why is not None:
        resolve_alert(session, alert.id, cause.resolved_why, now)
    return alert


def resolve_alert(session: Session, alert_id: int, why: str, now: dt.datetime) -> bool:
    """Resolve the alert if it is still unresolved; True when this call did (its event appended)."""
    table = AlertRecord
    done = session.execute(update(table).where(table.id == alert_id, table.resolved_at.is_(None))
                           .values(resolved_at=now, resolution=why).execution_options(synchronize_session=False))
    if done.rowcount != 1:  # type: ignore[attr-defined]
        return False
    alert = session.get(AlertRecord, alert_id, populate_existing=True)
    assert alert is not None
    append_event(session, EventType.ALERT_RESOLVED, alert)
    return True


def escalate(session: Session, alert_id: int, now: dt.datetime) -> bool:
    """Mark a critical alert nobody acknowledged as escalated (once); True when this call did."""
    table = AlertRecord
    done = session.execute(update(table).where(
        table.id == alert_id, table.escalated.is_(False), table.acknowledged_at.is_(None),
        table.resolved_at.is_(None)).values(escalated=True, escalated_at=now)
        .execution_options(synchronize_session=False))
    if done.rowcount != 1:  # type: ignore[attr-defined]
        return False
    alert = session.get(AlertRecord, alert_id, populate_existing=True)
    assert alert is not None
    append_event(session, EventType.ALERT_ESCALATED, alert)
    return True


def unresolved_alerts(session: Session) -> list[AlertRecord]:
    return list(session.scalars(select(AlertRecord).where(AlertRecord.resolved_at.is_(None))))


def causes_seen(session: Session, keys: list[str]) -> set[str]:
    """Which of ``keys`` have had an alert, open or resolved."""
    seen: set[str] = set()
    for start in range(0, len(keys), 500):  # bounded IN lists
        seen.update(session.scalars(select(AlertRecord.cause).where(AlertRecord.cause.in_(keys[start:start + 500]))))
    return seen


def causes_resolved_since(session: Session, since: dt.datetime) -> set[str]:
    return set(session.scalars(select(AlertRecord.cause).where(AlertRecord.resolved_at >= since)))
