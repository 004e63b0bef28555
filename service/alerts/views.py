"""HTTP routes of alerts (``/alerts``): read them, acknowledge them; the monitor raises and resolves them."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Path, Query, Response

from floorplans.limits import MAX_ID
from service.alerts import service
from service.alerts.models import AlertType, Severity
from service.alerts.schemas import AcknowledgeRequest, AlertRead
from service.alerts.service import StateFilter
from service.db import utcnow
from service.http.auth import CurrentPrincipal, authorize
from service.http.deps import ReadSessionDep, SessionDep

router = APIRouter(prefix="/alerts", tags=["alerts"], dependencies=[Depends(authorize)])

AlertId = Annotated[int, Path(ge=1, le=MAX_ID, description="alert id")]
_ALERT_ID_DOC: dict[int | str, dict[str, Any]] = {404: {"description": "no alert with this id"}}
#: The response header with the number of matching alerts (the body is one page of them).
TOTAL_HEADER = "X-Total-Count"


@router.get(
    "",
    response_model=list[AlertRead],
    responses={200: {"description": "one page of the matching alerts, newest first", "headers": {TOTAL_HEADER: {
        "description": "number of matching alerts (all pages)", "schema": {"type": "integer"}}}}},
)
def list_alerts(
    session: ReadSessionDep,
    response: Response,
    state: Annotated[StateFilter, Query(
        description="open (not acknowledged, cause not cleared; the default), acknowledged (cause not cleared "
        "yet), unresolved (both), resolved, or all")] = StateFilter.OPEN,
    severity: Annotated[Severity | None, Query(description="only alerts of this severity")] = None,
    alert_type: Annotated[AlertType | None, Query(alias="type", description="only alerts of this type")] = None,
    chair_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="only alerts about this chair")] = None,
    trip_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="only alerts about this trip")] = None,
    floorplan_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="only alerts about this floor")] = None,
    limit: Annotated[int, Query(ge=1, le=service.MAX_ALERT_PAGE, description="page size, alerts")] = (
        service.DEFAULT_ALERT_PAGE),
    offset: Annotated[int, Query(ge=0, le=MAX_ID, description="matching alerts to skip")] = 0,
) -> list[AlertRead]:
    """Alerts, newest first, a page at a time (`limit`/`offset`; `X-Total-Count` says how many match): by
    default the open ones, which nobody has acknowledged yet and whose cause has not cleared. An alert is
    raised by the service within ALERT_POLL_S of its cause appearing in the stored state and resolved by itself
    when the cause clears (the README's "Alerts" lists when, for each type)."""
    alerts, total = service.list_alerts(session, state=state, severity=severity, alert_type=alert_type,
                                        chair_id=chair_id, trip_id=trip_id, floorplan_id=floorplan_id, limit=limit,
                                        offset=offset)
    response.headers[TOTAL_HEADER] = str(total)
    return [AlertRead.of(alert) for alert in alerts]


@router.get("/{alert_id}", response_model=AlertRead, responses=_ALERT_ID_DOC)
def get_alert(alert_id: AlertId, session: ReadSessionDep) -> AlertRead:
    return AlertRead.of(service.get_alert(session, alert_id))


@router.post("/{alert_id}/acknowledge", response_model=AlertRead, responses=_ALERT_ID_DOC)
def acknowledge_alert(
    alert_id: AlertId,
    session: SessionDep,
    principal: CurrentPrincipal,
    body: Annotated[AcknowledgeRequest | None, Body(description="optional: a note")] = None,
) -> AlertRead:
    """Say that someone has seen the alert and is dealing with it (a caregiver key; viewers may only read).
    The first acknowledgement is kept — who (the key's role), when and its note; acknowledging again changes
    nothing. A resolved alert can be acknowledged too. A critical alert acknowledged in time is not escalated."""
    note = body.note if body is not None else None
    return AlertRead.of(service.acknowledge(session, alert_id, by=principal.role.value, note=note, now=utcnow()))
