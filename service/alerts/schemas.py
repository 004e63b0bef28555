"""REST schemas of alerts."""

from __future__ import annotations

import datetime as dt
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from floorplans.limits import Reason
from service.alerts.models import AlertRecord, AlertState, AlertType, Severity

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)


class AlertRead(BaseModel):
    id: int = Field(description="alert id")
    type: AlertType = Field(description="what happened (the README's catalogue: when each is raised and resolved)")
    severity: Severity = Field(description="info, warning, or critical (a person may need help now)")
    state: AlertState = Field(description="open (nobody has acknowledged it), acknowledged (its cause has not "
                              "cleared yet), or resolved (its cause cleared, acknowledged or not)")
    cause: str = Field(description="what the alert is about as a key ('trip:12', 'emergency-stop:chair:3'): at "
                       "most one unresolved alert per cause")
    title: str = Field(description="one line for a caregiver, naming the chair and the floor")
    message: str = Field(description="what happened, where, and what to do, in plain language")
    chair_id: int | None = Field(description="the chair it is about, if any")
    trip_id: int | None = Field(description="the trip it is about, if any")
    routine_id: int | None = Field(description="the routine it is about, if any")
    floorplan_id: int | None = Field(description="the floor it is about, if any")
    details: dict[str, Any] = Field(description="facts about the cause by type (the trip's reason, the chair's "
                                    "pose in metres, how long it waited in seconds, ...)")
    occurred_at: dt.datetime | None = Field(description="when the cause began as the stored state tells (UTC); "
                                            "earlier than raised_at when no monitor was running then")
    raised_at: dt.datetime = Field(description="when the alert was raised (UTC)")
    acknowledged_at: dt.datetime | None = Field(description="when it was first acknowledged (UTC), else null")
    acknowledged_by: str | None = Field(description="the role of the key that acknowledged it ('caregiver')")
    acknowledgement_note: str | None = Field(description="the note given with the acknowledgement, if any")
    escalated: bool = Field(description="a critical alert left unacknowledged for ALERT_ESCALATE_S seconds")
    escalated_at: dt.datetime | None = Field(description="when it was escalated (UTC), else null")
    resolved_at: dt.datetime | None = Field(description="when its cause cleared (UTC), else null")
    resolution: str | None = Field(description="why it was resolved ('chair 'Rose' was released'), else null")

    @classmethod
    def of(cls, record: AlertRecord) -> AlertRead:
        return cls(
            id=record.id, type=AlertType(record.type), severity=Severity(record.severity), state=record.state,
            cause=record.cause, title=record.title, message=record.message, chair_id=record.chair_id,
            trip_id=record.trip_id, routine_id=record.routine_id, floorplan_id=record.floorplan_id,
            details=dict(record.details or {}), occurred_at=record.occurred_at, raised_at=record.raised_at,
            acknowledged_at=record.acknowledged_at, acknowledged_by=record.acknowledged_by,
            acknowledgement_note=record.acknowledgement_note, escalated=bool(record.escalated),
            escalated_at=record.escalated_at, resolved_at=record.resolved_at, resolution=record.resolution,
        )


class AcknowledgeRequest(BaseModel):
    """An optional note with the acknowledgement."""

    model_config = _STRICT

    note: Reason | None = Field(default=None, description="what was done or seen, at most 500 characters "
                                "(after NFC normalisation); no control characters")
