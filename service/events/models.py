"""ORM models of the event log.

The log (``events``) gets one row per change worth telling — an alert raised, acknowledged, escalated or
resolved; a trip's or a chair's status changed — numbered from a counter row updated in the same transaction
as the change: the counter's row lock makes the numbers follow the order of the commits, so a reader that has
seen event N has seen every event below N (what a stream's ``Last-Event-ID`` and a webhook outbox read), and
the numbers have no gaps (a rolled-back change rolls its number back too).
"""

from __future__ import annotations

import datetime as dt
from enum import StrEnum
from typing import Any

from sqlalchemy import JSON, BigInteger, Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from service.db import Base, UTCDateTime, utcnow


class EventType(StrEnum):
    ALERT_RAISED = "alert.raised"
    ALERT_ACKNOWLEDGED = "alert.acknowledged"
    ALERT_ESCALATED = "alert.escalated"
    ALERT_RESOLVED = "alert.resolved"
    TRIP_STATUS = "trip.status"  # a trip was queued, started, ended or handed back
    CHAIR_STATUS = "chair.status"  # a chair became idle, busy, stopped or offline


#: The counter row that numbers the events.
EVENT_SEQUENCE = "events"


class EventRecord(Base):
    """One change, in commit order (``id`` from the counter row ``event_sequence['events']``)."""

    __tablename__ = "events"
    __table_args__ = (Index("ix_events_created_at", "created_at"), Index("ix_events_alert_id", "alert_id"))

    id: Mapped[int] = mapped_column(BigInteger, primary_key=True, autoincrement=False)
    type: Mapped[str] = mapped_column(String(40), comment="e.g. 'alert.raised'")
    alert_id: Mapped[int | None] = mapped_column(Integer, default=None)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    data: Mapped[dict[str, Any]] = mapped_column(
        JSON, comment="the thing changed as the API shows it, after the change")


class EventSequenceRecord(Base):
    """The last number given to an event; updating it takes the row lock that orders the appends."""

    __tablename__ = "event_sequence"

    name: Mapped[str] = mapped_column(String(20), primary_key=True)
    last: Mapped[int] = mapped_column(BigInteger, default=0)
