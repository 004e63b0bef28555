"""HTTP routes of routines (``/routines``) and the day's agenda (``/agenda``); the logic is in ``service``."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request, Response, status
from sqlalchemy.orm import Session

from service.auth import authorize
from service.db import after_commit, utcnow
from service.deps import RunnerDep, SessionDep
from service.errors import InvalidInputError
from service.routines import service
from service.routines.eta import EtaEstimator
from service.routines.schedule import normalize_time, zone
from service.routines.schemas import (
    Agenda,
    RoutineCreate,
    RoutinePatch,
    RoutineRead,
    RunAccepted,
    SkipRead,
    SkipRequest,
)
from service.settings import Settings

router = APIRouter(prefix="/routines", tags=["routines"], dependencies=[Depends(authorize)])
agenda_router = APIRouter(tags=["routines"], dependencies=[Depends(authorize)])

_ROUTINE_ID_DOC = {404: {"description": "no routine with this id"}}
_VALIDATION_DOC = {
    422: {
        "description": "a bad time (25:00), time zone, cron string, an `at` in the past, an end before the start, "
        "an unknown chair or a destination not on the chair's floor plan; `loc` names the field"
    }
}


def _settings(request: Request) -> Settings:
    return request.app.state.settings


def _estimator(request: Request) -> EtaEstimator:
    estimator: EtaEstimator | None = getattr(request.app.state, "eta_estimator", None)
    if estimator is None:  # the app was built without its lifespan (e.g. a bare TestClient)
        estimator = request.app.state.eta_estimator = EtaEstimator(request.app.state.settings)
    return estimator


def _changed(request: Request, session: Session) -> None:
    """Once committed, tell this process's scheduler to look again (others notice on their next poll)."""
    scheduler = getattr(request.app.state, "scheduler", None)
    if scheduler is not None:
        after_commit(session, scheduler.notify)


def _read_one(session: Session, routine_id: int, settings: Settings) -> RoutineRead:
    return service.read_routines(session, [service.get_routine(session, routine_id)], settings)[0]


@router.post("", status_code=status.HTTP_201_CREATED, response_model=RoutineRead, responses=_VALIDATION_DOC)
def create_routine(data: RoutineCreate, session: SessionDep, request: Request, response: Response) -> RoutineRead:
    """Take `chair_id` to `destination` on `schedule`, in `timezone` (default: the TIMEZONE setting).

    With `mode` `arrive_by` (the default) the scheduled time is the arrival time: the chair sets off earlier
    by the pre-flight ETA from its latest pose plus ARRIVE_BY_MARGIN_S (`expected_departure`)."""
    settings = _settings(request)
    routine = service.create_routine(session, data, settings=settings, estimator=_estimator(request), now=utcnow())
    _changed(request, session)
    response.headers["Location"] = f"/routines/{routine.id}"
    return service.read_routines(session, [routine], settings)[0]


@router.get("", response_model=list[RoutineRead])
def list_routines(
    session: SessionDep,
    request: Request,
    chair_id: Annotated[int | None, Query(description="only routines of this chair")] = None,
    enabled: Annotated[bool | None, Query(description="only enabled (true) or disabled (false) routines")] = None,
) -> list[RoutineRead]:
    routines = service.list_routines(session, chair_id=chair_id, enabled=enabled)
    return service.read_routines(session, routines, _settings(request))


@router.get("/{routine_id}", response_model=RoutineRead, responses=_ROUTINE_ID_DOC)
def get_routine(routine_id: int, session: SessionDep, request: Request) -> RoutineRead:
    return _read_one(session, routine_id, _settings(request))


@router.patch("/{routine_id}", response_model=RoutineRead, responses={**_ROUTINE_ID_DOC, **_VALIDATION_DOC})
def update_routine(routine_id: int, patch: RoutinePatch, session: SessionDep, request: Request) -> RoutineRead:
    """Change any field; the new schedule (or `enabled`) applies at once. Disabling skips a waiting occurrence."""
    settings = _settings(request)
    service.update_routine(session, routine_id, patch, settings=settings, estimator=_estimator(request), now=utcnow())
    _changed(request, session)
    return _read_one(session, routine_id, settings)


@router.delete("/{routine_id}", status_code=status.HTTP_204_NO_CONTENT, responses=_ROUTINE_ID_DOC)
def delete_routine(routine_id: int, session: SessionDep, request: Request) -> Response:
    """It never runs again; its past occurrences stay in the agenda."""
    service.delete_routine(session, routine_id, now=utcnow())
    _changed(request, session)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post(
    "/{routine_id}/skip",
    response_model=SkipRead,
    responses={
        **_ROUTINE_ID_DOC,
        409: {"description": "that occurrence has already run"},
        422: {"description": "the routine has no occurrence on that date (and time)"},
    },
)
def skip(routine_id: int, body: SkipRequest, session: SessionDep, request: Request) -> SkipRead:
    """Skip the occurrence on a local `date` (only the one at `time`, when given); it shows as skipped."""
    result = service.skip(session, routine_id, body, now=utcnow())
    _changed(request, session)
    return result


@router.delete(
    "/{routine_id}/skips/{date}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses={404: {"description": "no such routine, or no skip on that date"}},
)
def unskip(
    routine_id: int,
    date: dt.date,
    session: SessionDep,
    request: Request,
    time: Annotated[str | None, Query(description="only the skip of this local time 'HH:MM'")] = None,
) -> Response:
    """Undo a skip that has not been applied yet."""
    try:
        hhmm = normalize_time(time) if time else None
    except ValueError as error:
        raise InvalidInputError.at(("query", "time"), str(error)) from None
    service.unskip(session, routine_id, date, hhmm)
    _changed(request, session)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post(
    "/{routine_id}/run",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=RunAccepted,
    responses={**_ROUTINE_ID_DOC, 409: {"description": "the chair is busy, stopped or offline"}},
)
def run_now(routine_id: int, session: SessionDep, runner: RunnerDep, request: Request) -> RunAccepted:
    """Start the routine's trip now (recorded in the agenda as a manual occurrence); the schedule is unchanged."""
    occurrence, trip = service.run_now(session, routine_id, runner, settings=_settings(request), now=utcnow())
    return RunAccepted(
        routine_id=routine_id, occurrence_id=occurrence.id, trip_id=trip.id, trip_url=f"/trips/{trip.id}"
    )


def _zone_name(timezone: str | None, settings: Settings) -> str:
    name = timezone or settings.timezone
    zone(name)  # ValueError → 422 via the handler below
    return name


@agenda_router.get("/agenda", response_model=Agenda, responses={422: {"description": "bad date or time zone"}})
def get_agenda(
    session: SessionDep,
    request: Request,
    date: Annotated[dt.date | None, Query(description="local day YYYY-MM-DD; default today")] = None,
    chair_id: Annotated[int | None, Query(description="only this chair's occurrences")] = None,
    timezone: Annotated[
        str | None, Query(description="IANA time zone the day is read in; default the TIMEZONE setting")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000, description="page size")] = service.AGENDA_PAGE,
    offset: Annotated[int, Query(ge=0, le=1_000_000, description="occurrences to skip")] = 0,
) -> Agenda:
    """The day's occurrences of every routine in time order: what is planned, and for the past ones the trip
    each made and how it ended — or why there was none (skipped, missed: chair busy, chair stopped, ...)."""
    settings = _settings(request)
    try:
        tz_name = _zone_name(timezone, settings)
    except ValueError as error:
        raise InvalidInputError.at(("query", "timezone"), str(error)) from None
    now = utcnow()
    day = date or now.astimezone(zone(tz_name)).date()
    return service.agenda(session, day, tz_name=tz_name, chair_id=chair_id, settings=settings, now=now, limit=limit,
                          offset=offset)
