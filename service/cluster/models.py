"""ORM models of floor ownership: the lease a process holds on a floor plan, and requests for its holder."""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import JSON, ForeignKey, Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from service.db import Base, ClippedString, UTCDateTime, utcnow


class FloorLeaseRecord(Base):
    """Which service process drives a floor's chairs: the holder until ``expires_at``; it renews the lease,
    and another process takes the floor once it has lapsed."""

    __tablename__ = "floor_leases"

    floorplan_id: Mapped[int] = mapped_column(ForeignKey("floorplans.id", ondelete="CASCADE"), primary_key=True)
    holder: Mapped[str | None] = mapped_column(
        String(200), default=None, comment="host:pid:token of the process driving the floor; null: nobody"
    )
    acquired_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    renewed_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    expires_at: Mapped[dt.datetime | None] = mapped_column(
        UTCDateTime, default=None, comment="the holder's lease lapses then (UTC) unless renewed"
    )
    handovers: Mapped[int] = mapped_column(Integer, default=0, comment="times the floor changed hands")
    links: Mapped[dict[str, Any] | None] = mapped_column(
        JSON, default=None, comment="bridged chairs' links as the holder last saw them, by chair id"
    )


class ControlRequestRecord(Base):
    """A request for a floor's owner from a process that does not drive the floor (it read the request off
    the API): stop a chair, cancel a trip, keep clear of a chair just registered, reopen a chair's link."""

    __tablename__ = "control_requests"
    __table_args__ = (
        Index("ix_control_requests_floor_id", "floorplan_id", "id"),
        Index("ix_control_requests_created", "created_at"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    floorplan_id: Mapped[int] = mapped_column(ForeignKey("floorplans.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(20), comment="'stop', 'cancel', 'place' or 'link'")
    chair_id: Mapped[int | None] = mapped_column(Integer, default=None)
    trip_id: Mapped[int | None] = mapped_column(Integer, default=None)
    reason: Mapped[str | None] = mapped_column(ClippedString(500), default=None)
    sender: Mapped[str] = mapped_column(String(200), comment="host:pid:token of the process that asked")
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class ClusterMemberRecord(Base):
    """A live service process, seen with every lease renewal (also one that drives no floor yet): floors
    nobody holds are spread over the members."""

    __tablename__ = "cluster_members"

    holder: Mapped[str] = mapped_column(String(200), primary_key=True, comment="host:pid:token of the process")
    started_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    seen_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow, comment="its last renewal (UTC)")


class ServiceLeaseRecord(Base):
    """Who does a job one process at a time may do (``name``: routines, webhooks): the holder until
    ``expires_at``; it renews, others take over once it lapses (``service.cluster.service_leases``)."""

    __tablename__ = "scheduler_lease"

    name: Mapped[str] = mapped_column(String(50), primary_key=True)
    holder: Mapped[str | None] = mapped_column(String(200), default=None, comment="host:pid:random of the process")
    acquired_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    renewed_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    expires_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
