"""ORM models of trips and their telemetry."""

from __future__ import annotations

import datetime as dt
from enum import StrEnum

from sqlalchemy import Boolean, Float, ForeignKey, Index, Integer, String, text
from sqlalchemy.orm import Mapped, mapped_column

from service.db import Base, ClippedString, UTCDateTime, utcnow


class TripStatus(StrEnum):
    QUEUED = "queued"  # accepted; pre-flight not finished yet
    RUNNING = "running"  # pre-flight arrived; the chair is moving
    SUCCEEDED = "succeeded"
    FAILED = "failed"  # pre-flight did not arrive, blocked, too slow, or a driver fault
    CANCELLED = "cancelled"  # cancelled or emergency-stopped
    INTERRUPTED = "interrupted"  # the service stopped while the trip was queued or running


ACTIVE_TRIP_STATUSES = (TripStatus.QUEUED.value, TripStatus.RUNNING.value)


class TripSource(StrEnum):
    ADHOC = "adhoc"
    ROUTINE = "routine"


class TripRecord(Base):
    __tablename__ = "trips"
    __table_args__ = (
        Index("ix_trips_chair_status", "chair_id", "status"),
        Index("ix_trips_status", "status"),
        Index("ix_trips_created_at", "created_at"),
        Index("ix_trips_floor_id", "floorplan_id", "id"),
        Index("ix_trips_floor_status", "floorplan_id", "status"),
        Index(
            "ix_trips_active_spot",
            "floorplan_id",
            "destination_name",
            "spot_index",
            unique=True,
            sqlite_where=text("status IN ('queued', 'running') AND spot_index IS NOT NULL"),
            postgresql_where=text("status IN ('queued', 'running') AND spot_index IS NOT NULL"),
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    chair_id: Mapped[int] = mapped_column(ForeignKey("chairs.id", ondelete="RESTRICT"))
    destination_name: Mapped[str | None] = mapped_column(String(200), default=None)
    goal_x: Mapped[float] = mapped_column(Float, comment="m")
    goal_y: Mapped[float] = mapped_column(Float, comment="m")
    status: Mapped[str] = mapped_column(String(20), default=TripStatus.QUEUED.value)
    reason: Mapped[str | None] = mapped_column(ClippedString(1000), default=None)
    source: Mapped[str] = mapped_column(String(20), default=TripSource.ADHOC.value)
    # Routines arrive with the scheduler; until then this is a plain nullable number.
    routine_id: Mapped[int | None] = mapped_column(Integer, default=None, index=True)
    floorplan_id: Mapped[int | None] = mapped_column(Integer, default=None, comment="the chair's floor then")
    spot_index: Mapped[int | None] = mapped_column(
        Integer, default=None, comment="index in the destination's spots, null: a point or none yet"
    )
    goal_theta: Mapped[float | None] = mapped_column(Float, default=None, comment="final heading, rad")
    wait_for_spot: Mapped[bool] = mapped_column(
        Boolean, default=False, comment="queue for a spot or a free goal instead of 409"
    )
    spot_deadline: Mapped[dt.datetime | None] = mapped_column(
        UTCDateTime, default=None, comment="give up waiting for a spot after this (UTC)"
    )
    goal_pending: Mapped[bool] = mapped_column(Boolean, default=False, comment="queued until its spot or point is free")
    waiting_for: Mapped[str | None] = mapped_column(ClippedString(500), default=None)
    waited_s: Mapped[float] = mapped_column(Float, default=0.0, comment="chair-clock s spent waiting for other chairs")
    preflight_status: Mapped[str | None] = mapped_column(
        String(20), default=None, comment="planner status of the pre-flight: arrived, stalled, timeout, rejected"
    )
    preflight_eta_s: Mapped[float | None] = mapped_column(
        Float, default=None, comment="chair-clock s the pre-flight with the other chairs took"
    )
    telemetry_shed: Mapped[int] = mapped_column(
        Integer, default=0, comment="samples not stored because the database fell behind"
    )
    depart_at: Mapped[dt.datetime | None] = mapped_column(
        UTCDateTime, default=None, comment="the chair does not move before this (UTC); null: at once"
    )
    owner: Mapped[str | None] = mapped_column(
        String(100), default=None, comment="the service process driving the trip (host:pid:token)"
    )

    start_x: Mapped[float | None] = mapped_column(Float, default=None)
    start_y: Mapped[float | None] = mapped_column(Float, default=None)
    start_theta: Mapped[float | None] = mapped_column(Float, default=None)
    pose_x: Mapped[float | None] = mapped_column(Float, default=None)
    pose_y: Mapped[float | None] = mapped_column(Float, default=None)
    pose_theta: Mapped[float | None] = mapped_column(Float, default=None)

    progress: Mapped[float] = mapped_column(Float, default=0.0, comment="0..1")
    distance_travelled: Mapped[float] = mapped_column(Float, default=0.0, comment="m")
    distance_remaining: Mapped[float | None] = mapped_column(Float, default=None, comment="m")
    eta_s: Mapped[float | None] = mapped_column(Float, default=None, comment="wall-clock s")

    preflight_time_s: Mapped[float | None] = mapped_column(Float, default=None, comment="chair-clock s")
    preflight_path_length: Mapped[float | None] = mapped_column(Float, default=None, comment="m")
    preflight_min_clearance: Mapped[float | None] = mapped_column(Float, default=None, comment="m")

    ticks: Mapped[int] = mapped_column(Integer, default=0)
    late_ticks: Mapped[int] = mapped_column(Integer, default=0, comment="ticks later than one period")
    max_tick_lateness_ms: Mapped[float | None] = mapped_column(Float, default=None)

    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    finished_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)

    @property
    def is_active(self) -> bool:
        return self.status in ACTIVE_TRIP_STATUSES


class TelemetrySampleRecord(Base):
    """One control tick: the pose read, the wheel speeds commanded from it and the Lyapunov values."""

    __tablename__ = "telemetry_samples"
    __table_args__ = (Index("ix_telemetry_trip_seq", "trip_id", "seq", unique=True),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trip_id: Mapped[int] = mapped_column(ForeignKey("trips.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(Integer, comment="tick number within the trip, from 0")
    t: Mapped[float] = mapped_column(Float, comment="chair-clock s since the trip started")
    x: Mapped[float] = mapped_column(Float)
    y: Mapped[float] = mapped_column(Float)
    theta: Mapped[float] = mapped_column(Float)
    v_right: Mapped[float] = mapped_column(Float, comment="rad/s")
    v_left: Mapped[float] = mapped_column(Float, comment="rad/s")
    lyapunov: Mapped[float] = mapped_column(Float, comment="L")
    lyapunov_rate: Mapped[float] = mapped_column(Float, comment="dL/dt")
    waypoint: Mapped[int] = mapped_column(Integer, default=0, comment="index of the route target L was built on")
    phase: Mapped[str] = mapped_column(String(10), default="driving", comment="driving, waiting or turning")
