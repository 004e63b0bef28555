"""ORM models of alerts.

An alert is about one *cause* (``cause``: a key such as ``trip:12`` or ``emergency-stop:chair:3``); a unique
index over the unresolved alerts' causes keeps exactly one open alert per cause, however many processes look
at the database at once. Every change of an alert — raised, acknowledged, escalated, resolved — is appended
to the event log (``service.events``) in the same transaction.
"""

from __future__ import annotations

import datetime as dt
from enum import StrEnum
from typing import Any

from sqlalchemy import JSON, Boolean, Index, Integer, String, text
from sqlalchemy.orm import Mapped, mapped_column

from service.db import Base, ClippedString, UTCDateTime, utcnow


class Severity(StrEnum):
    INFO = "info"
    WARNING = "warning"
    CRITICAL = "critical"


class AlertType(StrEnum):
    TRIP_FAILED = "trip_failed"
    TRIP_STALLED = "trip_stalled"
    TRIP_TIMED_OUT = "trip_timed_out"
    TRIP_INTERRUPTED = "trip_interrupted"
    EMERGENCY_STOP = "emergency_stop"
    LINK_LOST = "link_lost"
    CHAIR_WAITING = "chair_waiting"
    ROUTINE_MISSED = "routine_missed"
    ROUTINE_REFUSED = "routine_refused"
    DATABASE_WRITES_FAILING = "database_writes_failing"
    FLOOR_UNOWNED = "floor_unowned"
    CONTROL_PLANE_RESTARTED = "control_plane_restarted"


class AlertState(StrEnum):
    OPEN = "open"  # raised, nobody has acknowledged it, its cause has not cleared
    ACKNOWLEDGED = "acknowledged"  # a caregiver has acknowledged it; its cause has not cleared yet
    RESOLVED = "resolved"  # its cause cleared (acknowledged or not)


_UNRESOLVED = "resolved_at IS NULL"


class AlertRecord(Base):
    __tablename__ = "alerts"
    __table_args__ = (
        Index("ix_alerts_open_cause", "cause", unique=True, sqlite_where=text(_UNRESOLVED),
              postgresql_where=text(_UNRESOLVED)),
        Index("ix_alerts_cause", "cause"),
        Index("ix_alerts_state", "resolved_at", "acknowledged_at"),
        Index("ix_alerts_chair_id", "chair_id"),
        Index("ix_alerts_floorplan_id", "floorplan_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    cause: Mapped[str] = mapped_column(
        String(200), comment="what the alert is about, e.g. 'trip:12'; one open per cause")
    type: Mapped[str] = mapped_column(String(40), comment="service.alerts.models.AlertType")
    severity: Mapped[str] = mapped_column(String(10), comment="info, warning or critical")
    title: Mapped[str] = mapped_column(ClippedString(200))
    message: Mapped[str] = mapped_column(ClippedString(1000))
    # Plain numbers, not references: an alert outlives what it is about (a floor plan deleted later).
    chair_id: Mapped[int | None] = mapped_column(Integer, default=None)
    trip_id: Mapped[int | None] = mapped_column(Integer, default=None)
    routine_id: Mapped[int | None] = mapped_column(Integer, default=None)
    floorplan_id: Mapped[int | None] = mapped_column(Integer, default=None)
    details: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None, comment="facts about the cause")
    occurred_at: Mapped[dt.datetime | None] = mapped_column(
        UTCDateTime, default=None, comment="when the cause began, as the stored state tells (UTC)")
    raised_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    acknowledged_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    acknowledged_by: Mapped[str | None] = mapped_column(String(40), default=None, comment="role of the key")
    acknowledgement_note: Mapped[str | None] = mapped_column(String(500), default=None)
    escalated: Mapped[bool] = mapped_column(Boolean, default=False)
    escalated_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    resolved_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    resolution: Mapped[str | None] = mapped_column(ClippedString(500), default=None, comment="why it was resolved")

    @property
    def state(self) -> AlertState:
        if self.resolved_at is not None:
            return AlertState.RESOLVED
        return AlertState.OPEN if self.acknowledged_at is None else AlertState.ACKNOWLEDGED

