"""ORM models of webhook subscriptions and their deliveries (the outbox)."""

from __future__ import annotations

import datetime as dt
from enum import StrEnum

from sqlalchemy import JSON, BigInteger, Boolean, ForeignKey, Index, Integer, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from service.db import Base, ClippedString, UTCDateTime, utcnow


class DeliveryStatus(StrEnum):
    PENDING = "pending"  # to be sent (again) at next_attempt_at
    DELIVERED = "delivered"  # the receiver answered 2xx
    FAILED = "failed"  # given up: WEBHOOK_RETRY_FOR_S passed, or the receiver said 410 Gone


class WebhookRecord(Base):
    __tablename__ = "webhooks"

    id: Mapped[int] = mapped_column(primary_key=True)
    url: Mapped[str] = mapped_column(String(2000))
    description: Mapped[str | None] = mapped_column(String(200), default=None)
    event_types: Mapped[list[str]] = mapped_column(JSON, comment="event types delivered; empty: every type")
    secret: Mapped[str] = mapped_column(String(100), comment="whsec_ + base64 of the HMAC key")
    previous_secret: Mapped[str | None] = mapped_column(
        String(100), default=None, comment="the secret before the last rotation, still signing until the time below")
    previous_secret_until: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    enabled: Mapped[bool] = mapped_column(Boolean, default=True)
    disabled_reason: Mapped[str | None] = mapped_column(ClippedString(500), default=None)
    cursor: Mapped[int] = mapped_column(BigInteger, default=0, comment="the last event turned into deliveries")
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow, onupdate=utcnow)


class WebhookDeliveryRecord(Base):
    """One event for one subscription: sent until the receiver takes it or the service gives up."""

    __tablename__ = "webhook_deliveries"
    __table_args__ = (
        UniqueConstraint("webhook_id", "event_id", name="uq_webhook_deliveries_event"),
        Index("ix_webhook_deliveries_due", "status", "next_attempt_at"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    webhook_id: Mapped[int] = mapped_column(ForeignKey("webhooks.id", ondelete="CASCADE"), index=True)
    event_id: Mapped[int] = mapped_column(BigInteger, comment="the event's number: the webhook-id header's")
    event_type: Mapped[str] = mapped_column(String(40))
    body: Mapped[str] = mapped_column(Text, comment="the JSON sent, byte for byte what is signed")
    status: Mapped[str] = mapped_column(String(20), default=DeliveryStatus.PENDING.value)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=utcnow)
    last_attempt_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    last_status: Mapped[int | None] = mapped_column(Integer, default=None, comment="the receiver's HTTP status")
    last_error: Mapped[str | None] = mapped_column(ClippedString(500), default=None)
    delivered_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime, default=None)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
