"""HTTP routes of trips: navigate, list, read, cancel, telemetry."""

from __future__ import annotations

import csv
import datetime as dt
import io
import math
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response, status
from fastapi.responses import JSONResponse

from floorplans.limits import MAX_ID
from service.chairs.schemas import Pose
from service.http.auth import authorize
from service.http.deps import ControlPlaneDep, ReadSessionDep, SessionDep
from service.http.params import IsoDateTime, TripId
from service.http.responses import model_json
from service.trips import service
from service.trips.models import TelemetrySampleRecord, TripRecord, TripSource, TripStatus
from service.trips.schemas import (
    TELEMETRY_CSV_COLUMNS,
    NavigateAccepted,
    NavigateRequest,
    PreflightSummary,
    Telemetry,
    TelemetrySample,
    TickStats,
    TripDestination,
    TripPage,
    TripRead,
    TripSpot,
)

navigate_router = APIRouter(tags=["trips"], dependencies=[Depends(authorize)])
router = APIRouter(prefix="/trips", tags=["trips"], dependencies=[Depends(authorize)])

_TRIP_ID_DOC: dict[int | str, dict[str, Any]] = {404: {"description": "no trip with this id"}}


def _pose(x: float | None, y: float | None, theta: float | None) -> Pose | None:
    if x is None or y is None or theta is None:
        return None
    return Pose(x=x, y=y, theta=theta)


def to_read(trip: TripRecord) -> TripRead:
    preflight = None
    if trip.preflight_time_s is not None or trip.preflight_status is not None:
        preflight = PreflightSummary(
            status=trip.preflight_status,
            time_s=trip.preflight_time_s,
            path_length=trip.preflight_path_length,
            min_clearance=trip.preflight_min_clearance,
            eta_s=trip.preflight_eta_s,
        )
    spot = None
    if trip.spot_index is not None:
        spot = TripSpot(index=trip.spot_index, x=trip.goal_x, y=trip.goal_y, theta=trip.goal_theta)
    return TripRead(
        id=trip.id,
        chair_id=trip.chair_id,
        destination=TripDestination(name=trip.destination_name, x=trip.goal_x, y=trip.goal_y),
        status=TripStatus(trip.status),
        reason=trip.reason,
        progress=trip.progress,
        distance_remaining=trip.distance_remaining,
        eta_s=trip.eta_s,
        pose=_pose(trip.pose_x, trip.pose_y, trip.pose_theta),
        start_pose=_pose(trip.start_x, trip.start_y, trip.start_theta),
        created_at=trip.created_at,
        started_at=trip.started_at,
        finished_at=trip.finished_at,
        source=TripSource(trip.source),
        routine_id=trip.routine_id,
        preflight=preflight,
        tick_stats=TickStats(ticks=trip.ticks, late_ticks=trip.late_ticks, max_lateness_ms=trip.max_tick_lateness_ms,
                             samples_shed=trip.telemetry_shed or 0),
        spot=spot,
        waiting_for=trip.waiting_for,
        waited_s=trip.waited_s or 0.0,
    )


@navigate_router.post(
    "/navigate",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=NavigateAccepted,
    responses={
        404: {"description": "no chair with this id"},
        409: {"description": "the chair is busy, stopped or offline; every spot at the destination is taken "
              "(unless `wait`); or another chair stands at, or is bound for, the point"},
        422: {"description": "unknown destination, or a target the chair cannot stand on"},
    },
)
def navigate(request: NavigateRequest, session: SessionDep, control_plane: ControlPlaneDep,
             response: Response) -> NavigateAccepted:
    """Send an idle chair to a destination of its floor plan or to (x, y).

    A destination with parking spots gives the trip the first free one (`spot` on the trip); when all are
    taken the answer is 409, or with `"wait": true` the trip queues for the next free spot. The trip
    starts `queued`: the planner first simulates the whole trip from the chair's pose among the floor's
    other chairs, and only if that run arrives does the chair move (`running`); otherwise the trip is
    `failed` with the reason. While it waits for another chair, `waiting_for` says for what.
    """
    trip = service.navigate(session, request, control_plane)
    response.headers["Location"] = f"/trips/{trip.id}"
    return NavigateAccepted(
        trip_id=trip.id,
        status=TripStatus(trip.status),
        chair_id=trip.chair_id,
        destination=TripDestination(name=trip.destination_name, x=trip.goal_x, y=trip.goal_y),
        trip_url=f"/trips/{trip.id}",
        telemetry_url=f"/trips/{trip.id}/telemetry",
    )


@router.get("", response_model=TripPage)
def list_trips(
    session: ReadSessionDep,
    chair_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="only trips of this chair")] = None,
    trip_status: Annotated[TripStatus | None, Query(alias="status", description="only trips in this status")] = None,
    routine_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="only trips created by this routine")] = None,
    created_from: Annotated[
        IsoDateTime | None, Query(alias="from", description="created at or after this time (ISO 8601)")
    ] = None,
    created_to: Annotated[
        IsoDateTime | None, Query(alias="to", description="created before this time (ISO 8601)")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=500, description="page size")] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_ID, description="matching trips to skip")] = 0,
) -> Response:
    """Trips, newest first, filtered and paginated (`limit`/`offset`)."""
    trips, total = service.list_trips(
        session,
        chair_id=chair_id,
        status=trip_status,
        routine_id=routine_id,
        created_from=_as_utc(created_from),
        created_to=_as_utc(created_to),
        limit=limit,
        offset=offset,
    )
    return model_json(TripPage(items=[to_read(trip) for trip in trips], total=total, limit=limit, offset=offset))


def _as_utc(moment: dt.datetime | None) -> dt.datetime | None:
    if moment is None:
        return None
    return moment.replace(tzinfo=dt.UTC) if moment.tzinfo is None else moment


@router.get("/{trip_id}", response_model=TripRead, responses=_TRIP_ID_DOC)
def get_trip(trip_id: TripId, session: ReadSessionDep) -> Response:
    return model_json(to_read(service.get_trip(session, trip_id)))


@router.post(
    "/{trip_id}/cancel",
    response_model=TripRead,
    responses={**_TRIP_ID_DOC, 409: {"description": "the trip has already ended"}},
)
def cancel_trip(trip_id: TripId, session: SessionDep, control_plane: ControlPlaneDep) -> TripRead:
    """Stop the chair where it is and end the trip `cancelled`; the chair becomes `idle`."""
    return to_read(service.cancel_trip(session, trip_id, control_plane))


@router.get(
    "/{trip_id}/telemetry",
    response_model=Telemetry,
    responses={
        **_TRIP_ID_DOC,
        200: {
            "content": {"text/csv": {"schema": {"type": "string"}}},
            "description": "JSON, or CSV when asked",
        },
    },
)
def get_telemetry(
    trip_id: TripId,
    session: SessionDep,
    request: Request,
    every: Annotated[int, Query(ge=1, le=100_000, description="keep one sample of every `every` ticks")] = 1,
) -> Response:
    """One sample per control tick (written in batches, so the newest half second may not be there yet).

    Send `Accept: text/csv` for CSV with the columns t,x,y,theta,v_right,v_left,L,L_dot,waypoint,phase."""
    rows = service.telemetry(session, trip_id, every)
    if _wants_csv(request.headers.get("accept", "")):
        return Response(content=_csv(rows), media_type="text/csv; charset=utf-8")
    body = Telemetry(trip_id=trip_id, every=every, samples=[_sample(row) for row in rows])
    return JSONResponse(body.model_dump(mode="json"))


def _sample(row: TelemetrySampleRecord) -> TelemetrySample:
    return TelemetrySample(
        t=row.t,
        x=row.x,
        y=row.y,
        theta=row.theta,
        v_right=row.v_right,
        v_left=row.v_left,
        L=row.lyapunov if math.isfinite(row.lyapunov) else None,
        L_dot=row.lyapunov_rate,
        waypoint=row.waypoint,
        phase=row.phase,
    )


def _wants_csv(accept: str) -> bool:
    types = [part.split(";", 1)[0].strip().lower() for part in accept.split(",")]
    return "text/csv" in types and "application/json" not in types[: types.index("text/csv")]


def _csv(rows: list[TelemetrySampleRecord]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(TELEMETRY_CSV_COLUMNS)
    for r in rows:
        writer.writerow([*(repr(v) for v in (r.t, r.x, r.y, r.theta, r.v_right, r.v_left, r.lyapunov, r.lyapunov_rate)),
                         r.waypoint, r.phase])
    return out.getvalue()
