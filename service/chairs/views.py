"""HTTP routes of chairs."""

from __future__ import annotations

import json
import unicodedata
from typing import Any

from fastapi import APIRouter, Depends, Request, Response, status
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field, TypeAdapter
from sqlalchemy.orm import Session

from service.chairs import service
from service.chairs.models import ChairRecord, ChairStatus
from service.chairs.schemas import (
    BridgeRead,
    ChairCreate,
    ChairRead,
    ChairUpdate,
    LinkRead,
    Pose,
    StopRequest,
    masked_bridge_url,
)
from service.control.client import STOP_ANSWER_S, LinkState, StopPending
from service.db import clip_text
from service.errors import RETRY_AFTER_S, NotFoundError
from service.http.auth import authorize
from service.http.deps import ControlPlaneDep, ReadSessionDep, SessionDep
from service.http.params import ChairId
from service.http.responses import model_json, models_json

router = APIRouter(prefix="/chairs", tags=["chairs"], dependencies=[Depends(authorize)])

_CHAIR_ID_DOC: dict[int | str, dict[str, Any]] = {404: {"description": "no chair with this id"}}


def _link(state: LinkState | None) -> LinkRead | None:
    if state is None:
        return None
    return LinkRead(
        state=state.state,
        url=masked_bridge_url(state.url),
        pose_age_s=state.pose_age_s,
        latency_ms=None if state.latency_s is None else state.latency_s * 1000.0,
        latency_p99_ms=None if state.latency_p99_s is None else state.latency_p99_s * 1000.0,
        losses=state.losses,
        detail=state.detail,
    )


def to_read(chair: ChairRecord, current_trip_id: int | None, link: LinkState | None = None) -> ChairRead:
    return ChairRead(
        id=chair.id,
        name=chair.name,
        floorplan_id=chair.floorplan_id,
        driver=chair.driver,
        bridge=None if chair.bridge is None else BridgeRead.of(chair.bridge),
        link=_link(link),
        profile=service.profile_of(chair),
        protective_radius=chair.size.protective_radius,
        pose=Pose(x=chair.pose_x, y=chair.pose_y, theta=chair.pose_theta),
        status=ChairStatus(chair.status),
        status_reason=chair.status_reason,
        current_trip_id=current_trip_id,
        created_at=chair.created_at,
        updated_at=chair.updated_at,
    )


def _read_one(session: Session, chair: ChairRecord, control_plane: ControlPlaneDep) -> ChairRead:
    return to_read(chair, service.current_trip_ids(session, [chair.id]).get(chair.id),
                   service.link_states(session, control_plane, [chair])[chair.id])


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=ChairRead,
    responses={409: {"description": "a chair with this name exists"}},
)
def create_chair(data: ChairCreate, session: SessionDep, control_plane: ControlPlaneDep) -> ChairRead:
    """Register a chair on a floor plan; it must fit every destination and stand clear at `pose`, also of
    every other chair on the floor."""
    return to_read(service.create_chair(session, data, control_plane), None)


_CHAIR_LIST = TypeAdapter(list[ChairRead])


@router.get("", response_model=list[ChairRead])
def list_chairs(session: ReadSessionDep, control_plane: ControlPlaneDep) -> Response:
    chairs = service.list_chairs(session)
    trips = service.current_trip_ids(session, [chair.id for chair in chairs])
    links = service.link_states(session, control_plane, chairs)
    return models_json([to_read(chair, trips.get(chair.id), links[chair.id]) for chair in chairs], _CHAIR_LIST)


@router.get("/{chair_id}", response_model=ChairRead, responses=_CHAIR_ID_DOC)
def get_chair(chair_id: ChairId, session: ReadSessionDep, control_plane: ControlPlaneDep) -> Response:
    """The chair; a bridged chair's `link` says whether it is connected, how old its pose is and the
    command→pose round trip measured."""
    return model_json(_read_one(session, service.get_chair(session, chair_id), control_plane))


@router.patch(
    "/{chair_id}",
    response_model=ChairRead,
    responses={**_CHAIR_ID_DOC, 409: {"description": "the chair is on a trip"}},
)
def update_chair(chair_id: ChairId, data: ChairUpdate, session: SessionDep,
                 control_plane: ControlPlaneDep) -> ChairRead:
    """New rosbridge link settings of a bridged chair (not while it is on a trip); the old link is closed
    and the next trip opens the new one."""
    return _read_one(session, service.update_bridge(session, chair_id, data, control_plane), control_plane)


class StopAccepted(BaseModel):
    """An emergency stop answered before the database took its record: the wheels are halted."""

    chair_id: int = Field(description="the chair")
    halted: bool = Field(description="true: this process drives the chair, and its wheels were stopped")
    recorded: bool = Field(description="false: the chair's `stopped` status and its trip's ending are not stored "
                           "yet; they are written when the database answers")
    trip_id: int | None = Field(description="the trip the stop ends, as this process knows it")
    detail: str = Field(description="what happened, in words")


_STOP_ACCEPTED_DOC: dict[int | str, dict[str, Any]] = {
    202: {"model": StopAccepted, "description": "the wheels are halted, but the database did not take the stop's "
          f"record within {STOP_ANSWER_S:g} s (it is away or slow): the chair `stopped` and its trip's ending are "
          "written when it answers"},
    503: {"description": "this process does not drive the chair, and the database, through which the stop reaches the "
          "process that does, did not answer in time; send the stop again (to any process)",
          "content": {"application/json": {"schema": {"type": "object", "properties": {"detail": {}}}}}},
}


@router.post(
    "/{chair_id}/stop",
    response_model=ChairRead,
    responses={**_CHAIR_ID_DOC, **_STOP_ACCEPTED_DOC},
    # Exempt from MAX_BODY_BYTES: a stop with any body stops the chair; it reads at most STOP_BODY_LIMIT bytes.
    max_body_size=2**62,
    openapi_extra={
        "requestBody": {
            "required": False,
            "content": {"application/json": {"schema": StopRequest.model_json_schema()}},
            "description": "optional; any body is accepted — a reason that is not a short text is replaced",
        }
    },
)
async def emergency_stop(chair_id: ChairId, request: Request,
                         control_plane: ControlPlaneDep) -> ChairRead | JSONResponse:
    """Emergency stop: the wheels stop at once — before the request's body is even read — the trip (if
    any) ends `cancelled` with the reason, and the chair stays `stopped` until `POST /chairs/{id}/release`.
    Always allowed, also when already stopped. The body is optional (`{"reason": "..."}`); a missing,
    malformed, over-long or undecodable reason is replaced, never a cause to keep driving.

    The answer comes within a second whatever the database does: 200 with the chair once the stop is stored;
    202 when the wheels are halted but the database has not taken the record yet (it is written when the
    database answers); 503 when the chair is driven by another process and the database, the way to it, does
    not answer."""
    control_plane.halt_now(chair_id)  # first: nothing below may delay it
    try:
        reason = stop_reason(await _read_at_most(request, STOP_BODY_LIMIT))
    except Exception:  # the client went away mid-body, or its framing broke: the stop goes on all the same
        reason = UNREADABLE_REASON
    # One text for the chair and its trip, within the chair's 500 characters.
    why = clip_text(f"emergency stop: {reason}", REASON_LENGTH) if reason else "emergency stop"
    stored = await control_plane.emergency_stop_async(chair_id, why)
    if isinstance(stored, StopPending):
        return _stop_pending(stored)
    if stored is None:
        raise NotFoundError(f"chair {chair_id} not found")
    chair, trip_id = stored
    return to_read(chair, trip_id)


def _stop_pending(pending: StopPending) -> JSONResponse:
    """The answer to a stop whose record the database has not taken: what this process knows without it."""
    waited = f"{pending.waited_s:.1f} s"
    if pending.halted:
        trip = f", and its trip {pending.trip_id} `cancelled`," if pending.trip_id is not None else ""
        body = StopAccepted(
            chair_id=pending.chair_id, halted=True, recorded=False, trip_id=pending.trip_id,
            detail=f"the chair's wheels are stopped; the database did not answer within {waited}, so the chair is "
                   f"recorded `stopped`{trip} when it does")
        return JSONResponse(status_code=202, content=body.model_dump())
    return JSONResponse(status_code=503, headers={"Retry-After": str(RETRY_AFTER_S)}, content={"detail": (
        f"this process does not drive the chair, and the database — which knows the process that does, and "
        f"passes the stop on to it — did not answer within {waited}: the stop was not passed on, and is not later; "
        "send it again (to any process). A process that loses the database stops its chairs by itself within "
        "three quarters of the floor lease")})


#: Bytes of an emergency stop's body that are read; the rest is ignored.
STOP_BODY_LIMIT = 4096
#: Characters of a stop's recorded reason (the chair's status_reason column).
REASON_LENGTH = 500
#: What a stop records when its request's body could not be read or parsed.
UNREADABLE_REASON = "(the request's reason could not be read)"


async def _read_at_most(request: Request, limit: int) -> bytes:
    body = bytearray()
    async for chunk in request.stream():
        body += chunk[: limit - len(body)]
        if len(body) >= limit:
            break
    return bytes(body)


def stop_reason(body: bytes) -> str | None:
    """The reason of an emergency stop's body, if it is a short readable text; else a note saying so."""
    if not body.strip():
        return None
    try:
        data = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):  # RecursionError: JSON nested too deep to parse
        return UNREADABLE_REASON
    reason = data.get("reason") if isinstance(data, dict) else None
    if reason is None:
        return None
    if not isinstance(reason, str):
        return "(the request's reason was not text)"
    cleaned = "".join(ch for ch in unicodedata.normalize("NFC", reason.encode("utf-8", "replace").decode())
                      if ch.isprintable() or ch == " ").strip()
    if not cleaned:
        return None
    return cleaned if len(cleaned) <= 500 else cleaned[:497] + "..."


@router.post(
    "/{chair_id}/release",
    response_model=ChairRead,
    responses={**_CHAIR_ID_DOC, 409: {"description": "the chair is not stopped, or its driver is unhealthy"}},
)
def release(chair_id: ChairId, session: SessionDep, control_plane: ControlPlaneDep) -> ChairRead:
    """Make a stopped chair `idle` again (after a person checked it and its rider)."""
    return _read_one(session, service.release(session, chair_id, control_plane), control_plane)
