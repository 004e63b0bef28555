"""What the event stream and the event log carry, as the API documents it."""

from __future__ import annotations

import datetime as dt
from typing import Any

from pydantic import BaseModel, Field


class TripChange(BaseModel):
    """A trip's status as it is after the change (``trip.status`` events)."""

    trip_id: int
    chair_id: int
    floorplan_id: int | None = Field(description="the chair's floor when the trip was made")
    status: str = Field(description="queued, running, succeeded, failed, cancelled or interrupted")
    reason: str | None = Field(description="why it ended (or was handed back), in the service's words")
    source: str = Field(description="'adhoc' (POST /navigate) or 'routine'")
    routine_id: int | None
    destination: str | None = Field(description="the destination's name, if it was sent to one")


class ChairChange(BaseModel):
    """A chair's status as it is after the change (``chair.status`` events)."""

    chair_id: int
    name: str
    floorplan_id: int
    status: str = Field(description="idle, busy, stopped or offline")
    status_reason: str | None = Field(description="why it is stopped or offline")


class StreamEvent(BaseModel):
    """One event of ``GET /events``: its SSE ``id`` is ``id``, its SSE ``event`` is ``type``, and its ``data``
    this object as JSON. The same body as a webhook delivery (Standard Webhooks: type, timestamp, data)."""

    id: int = Field(description="the event's number: increasing, without gaps, in commit order")
    type: str = Field(description="alert.raised, alert.acknowledged, alert.escalated, alert.resolved, "
                                  "trip.status or chair.status")
    timestamp: dt.datetime = Field(description="when the change was stored (UTC)")
    data: dict[str, Any] = Field(description="the alert (as GET /alerts/{id}), the trip (TripChange) or the "
                                             "chair (ChairChange) after the change")

    def webhook_body(self) -> str:
        """The body of its webhook delivery, byte for byte what is signed: the stream's object without the id
        (Standard Webhooks' {type, timestamp, data}; the id travels in the webhook-id header)."""
        return self.model_dump_json(exclude={"id"})
