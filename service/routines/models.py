"""ORM models of routines, their occurrences, skipped dates and the scheduler's lease.

The ``routines`` table is the source of truth: the scheduler's jobs are rebuilt from it. Each routine
keeps a cursor, ``next_planned_at``: the first occurrence not recorded yet. When an occurrence comes due
the scheduler records it as one ``routine_occurrences`` row (unique per routine and time) and advances
the cursor in the same transaction, so an occurrence is recorded — and its trip created — exactly once.
"""

from __future__ import annotations

import datetime as dt
from enum import StrEnum

from sqlalchemy import Boolean, Date, Float, ForeignKey, Index, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from service.db import Base, ClippedString, UTCDateTime, utcnow


class RoutineMode(StrEnum):
    ARRIVE_BY = "arrive_by"  # the scheduled time is when the rider should be there
    DEPART_AT = "depart_at"  # the scheduled time is when the chair sets off


class OccurrenceStatus(StrEnum):
    PENDING = "pending"  # due, not tried yet
    WAITING = "waiting"  # tried; the chair was busy, stopped or offline: retried until the grace period ends
    STARTED = "started"  # made a trip (``trip_id``); how it ended is the trip's status
    SKIPPED = "skipped"  # skipped by a caregiver, or the routine was disabled or deleted before it ran
    MISSED = "missed"  # could not run within the grace period (``reason`` says why)


OPEN_OCCURRENCE_STATUSES = (OccurrenceStatus.PENDING.value, OccurrenceStatus.WAITING.value)


class OccurrenceReason(StrEnum):
    SKIPPED = "skipped"
    DISABLED = "routine disabled"
    DELETED = "routine deleted"
    CHAIR_BUSY = "chair busy"
    CHAIR_STOPPED = "chair stopped"
    CHAIR_OFFLINE = "chair offline"
    SERVICE_DOWN = "service down"  # no scheduler ran between its departure time and the end of its grace
    CANNOT_RUN = "cannot run"  # e.g. the destination was removed from the floor plan


class RoutineRecord(Base):
    __tablename__ = "routines"

    id: Mapped[int] = mapped_column(primary_key=True)
    chair_id: Mapped[int] = mapped_column(ForeignKey("chairs.id", ondelete="RESTRICT"), index=True)
    destination: Mapped[str] = mapped_column(String(200), comment="destination name on the chair's floor plan")
    schedule: Mapped[str] = mapped_column(Text, comment="schedule JSON: {at} | {times, days} | {cron}")
    timezone: Mapped[str] = mapped_column(String(64), comment="IANA time zone the schedule is read in")
    mode: Mapped[str] = mapped_column(String(20), default=RoutineMode.ARRIVE_BY.value)
    enabled: Mapped[bool] = mapped_column(Boolean, default=True)
    start_date: Mapped[dt.date | None] = mapped_column(Date, default=None, comment="first local date, inclusive")
    end_date: Mapped[dt.date | None] = mapped_column(Date, default=None, comment="last local date, inclusive")
    label: Mapped[str | None] = mapped_column(String(200), default=None)
    # The first occurrence (scheduled time, UTC) not recorded yet; null when none is left or disabled.
    next_planned_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    # Pre-flight estimate of the trip from the chair's latest idle pose (arrive_by departs this much early).
    eta_s: Mapped[float | None] = mapped_column(Float, default=None, comment="wall-clock s")
    eta_problem: Mapped[str | None] = mapped_column(ClippedString(1000), default=None)
    eta_key: Mapped[str | None] = mapped_column(String(200), default=None, comment="inputs the estimate is for")
    eta_updated_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    # Bumped on every change made through the API: other processes' schedulers notice changes by it.
    revision: Mapped[int] = mapped_column(Integer, default=1)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    deleted_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)


class OccurrenceRecord(Base):
    """One occurrence of a routine and how it ended: a trip, or the reason there was none."""

    __tablename__ = "routine_occurrences"
    __table_args__ = (
        Index("ix_occurrences_routine_planned", "routine_id", "planned_at", "manual", unique=True),
        Index("ix_occurrences_planned_at", "planned_at"),
        Index("ix_occurrences_status", "status"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    routine_id: Mapped[int] = mapped_column(ForeignKey("routines.id", ondelete="CASCADE"))
    # The chair and destination at the time (a routine may be edited later).
    chair_id: Mapped[int] = mapped_column(ForeignKey("chairs.id", ondelete="RESTRICT"), index=True)
    destination: Mapped[str] = mapped_column(String(200))
    planned_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, comment="scheduled time (arrival for arrive_by)")
    due_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, comment="planned departure")
    deadline_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, comment="due_at + grace: missed after this")
    eta_s: Mapped[float | None] = mapped_column(Float, default=None, comment="wall-clock s used for due_at")
    manual: Mapped[bool] = mapped_column(Boolean, default=False, comment="POST /routines/{id}/run")
    status: Mapped[str] = mapped_column(String(20), default=OccurrenceStatus.PENDING.value)
    reason: Mapped[str | None] = mapped_column(String(40), default=None)
    detail: Mapped[str | None] = mapped_column(ClippedString(1000), default=None)
    trip_id: Mapped[int | None] = mapped_column(ForeignKey("trips.id", ondelete="SET NULL"), default=None, index=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    settled_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)


class RoutineSkipRecord(Base):
    """A local date (optionally one time on it) on which a routine does not run."""

    __tablename__ = "routine_skips"
    __table_args__ = (Index("ix_routine_skips_routine_date", "routine_id", "date"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    routine_id: Mapped[int] = mapped_column(ForeignKey("routines.id", ondelete="CASCADE"))
    date: Mapped[dt.date] = mapped_column(Date, comment="local date in the routine's time zone")
    time: Mapped[str | None] = mapped_column(String(5), default=None, comment="HH:MM, or null: the whole day")
    note: Mapped[str | None] = mapped_column(String(500), default=None)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
