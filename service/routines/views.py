"""HTTP routes of routines (``/routines``) and the day's agenda (``/agenda``); the logic is in ``service``."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response, status
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session

from floorplans.limits import MAX_ID
from service.db import after_commit, utcnow
from service.errors import InvalidInputError
from service.http.auth import authorize
from service.http.deps import ControlPlaneDep, ReadSessionDep, SessionDep
from service.http.params import RoutineId
from service.routines import agenda, service, skips
from service.routines.eta import EtaEstimator
from service.routines.schedule import CLASH_HORIZON, normalize_time, zone
from service.routines.schemas import (
    Agenda,
    DuplicateRoutine,
    RoutineCreate,
    RoutineDate,
    RoutinePatch,
    RoutineRead,
    RunAccepted,
    SkipRead,
    SkipRequest,
)
from service.routines.work import GATE_SIZES, through
from service.settings import Settings

router = APIRouter(prefix="/routines", tags=["routines"], dependencies=[Depends(authorize)])
agenda_router = APIRouter(tags=["routines"], dependencies=[Depends(authorize)])

_ROUTINE_ID_DOC: dict[int | str, dict[str, Any]] = {404: {"description": "no routine with this id"}}
_VALIDATION_DOC: dict[int | str, dict[str, Any]] = {
    422: {
        "description": "a bad time (25:00), time zone, cron string, an `at` in the past, an end before the start, "
        "an id out of range, text too long or holding control characters, an unknown chair, a destination not "
        "on the chair's floor plan, or one no route leads to from the chair's pose (unless `force`); `loc` "
        "names the field"
    }
}


def _busy_doc(name: str, what: str) -> dict[int | str, dict[str, Any]]:
    size = GATE_SIZES[name]
    return {
        503: {
            "description": f"{what} run {size.slots} at a time, {size.queue} more waiting at most "
            f"{size.wait_s:g} s for their turn: past that the service is busy; or the database is busy. Try "
            "again after `Retry-After` seconds"
        }
    }


#: Requests that walk schedules run through small pools of their own (``service.routines.work``).
_READS = Depends(through("reads"), scope="function")
_CHANGES = Depends(through("changes"), scope="function")
_READS_DOC = _busy_doc("reads", "agenda and routine-list reads")
_CHANGES_DOC = _busy_doc("changes", "routine changes (with their schedule checks and ETA)")
_DUPLICATE_DOC: dict[int | str, dict[str, Any]] = {
    409: {
        "model": DuplicateRoutine,
        "description": "the chair already has an enabled routine with an occurrence in the same minute (compared "
        f"over {CLASH_HORIZON.days} days from when both run); `routine_id` is that routine: edit or delete it "
        "instead. `force` does not override it",
    }
}


def _settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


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


def _duplicate(session: Session, error: service.DuplicateRoutineError) -> JSONResponse:
    """The 409 of a duplicate, with the existing routine's id (the shared handler of service errors has no
    place for it). Answered, not raised, so what the request wrote so far is rolled back here, first."""
    session.rollback()
    body = DuplicateRoutine(detail=error.message, routine_id=error.routine_id)
    return JSONResponse(status_code=status.HTTP_409_CONFLICT, content=body.model_dump())


def _read_one(session: Session, routine_id: int, settings: Settings) -> RoutineRead:
    return service.read_routines(session, [service.get_routine(session, routine_id)], settings)[0]


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=RoutineRead,
    responses={**_VALIDATION_DOC, **_DUPLICATE_DOC, **_CHANGES_DOC},
    dependencies=[_CHANGES],
)
def create_routine(
    data: RoutineCreate, session: SessionDep, request: Request, response: Response
) -> RoutineRead | JSONResponse:
    """Take `chair_id` to `destination` on `schedule`, in `timezone` (default: the TIMEZONE setting).

    With `mode` `arrive_by` (the default) the scheduled time is the arrival time: the chair sets off earlier
    by the pre-flight ETA from its latest pose plus ARRIVE_BY_MARGIN_S (`expected_departure`). A destination
    no route reaches from the chair's pose is refused unless `force`; a local time in a DST gap or overlap is
    accepted and `note` says when it will run."""
    settings, estimator, now = _settings(request), _estimator(request), utcnow()
    try:
        routine = service.create_routine(
            session, data, settings=settings, estimator=estimator, now=now, routes=estimator
        )
    except service.DuplicateRoutineError as error:
        return _duplicate(session, error)
    _changed(request, session)
    response.headers["Location"] = f"/routines/{routine.id}"
    read = service.read_routines(session, [routine], settings)[0]
    read.note = service.schedule_note(routine, data.schedule, now)
    return read


@router.get("", response_model=list[RoutineRead], responses=_READS_DOC, dependencies=[_READS])
def list_routines(
    session: ReadSessionDep,
    request: Request,
    chair_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="only routines of this chair")] = None,
    enabled: Annotated[bool | None, Query(description="only enabled (true) or disabled (false) routines")] = None,
) -> list[RoutineRead]:
    routines = service.list_routines(session, chair_id=chair_id, enabled=enabled)
    return service.read_routines(session, routines, _settings(request))


@router.get("/{routine_id}", response_model=RoutineRead, responses=_ROUTINE_ID_DOC)
def get_routine(routine_id: RoutineId, session: SessionDep, request: Request) -> RoutineRead:
    return _read_one(session, routine_id, _settings(request))


#: A PATCH giving any of these gets the DST `note` of the schedule that results.
_TIMING_FIELDS = frozenset({"schedule", "timezone", "start_date", "end_date"})


@router.patch(
    "/{routine_id}",
    response_model=RoutineRead,
    responses={**_ROUTINE_ID_DOC, **_VALIDATION_DOC, **_DUPLICATE_DOC, **_CHANGES_DOC},
    dependencies=[_CHANGES],
)
def update_routine(
    routine_id: RoutineId, patch: RoutinePatch, session: SessionDep, request: Request
) -> RoutineRead | JSONResponse:
    """Change any field; the new schedule (or `enabled`) applies at once. Disabling skips a waiting occurrence.

    A new chair or destination is refused when no route reaches it (unless `force`); a new schedule, chair or
    enabling that would run the chair in the same minute as another of its routines is a 409."""
    settings, estimator, now = _settings(request), _estimator(request), utcnow()
    try:
        routine = service.update_routine(
            session, routine_id, patch, settings=settings, estimator=estimator, now=now, routes=estimator
        )
    except service.DuplicateRoutineError as error:
        return _duplicate(session, error)
    _changed(request, session)
    read = _read_one(session, routine_id, settings)
    if _TIMING_FIELDS & patch.model_fields_set:
        read.note = service.schedule_note(routine, patch.schedule, now)
    return read


@router.delete("/{routine_id}", status_code=status.HTTP_204_NO_CONTENT, responses=_ROUTINE_ID_DOC)
def delete_routine(routine_id: RoutineId, session: SessionDep, request: Request) -> Response:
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
        **_CHANGES_DOC,
    },
    dependencies=[_CHANGES],
)
def skip(routine_id: RoutineId, body: SkipRequest, session: SessionDep, request: Request) -> SkipRead:
    """Skip the occurrence on a local `date` (only the one at `time`, when given); it shows as skipped."""
    result = skips.skip(session, routine_id, body, now=utcnow())
    _changed(request, session)
    return result


@router.delete(
    "/{routine_id}/skips/{date}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses={404: {"description": "no such routine, or no skip on that date"}},
)
def unskip(
    routine_id: RoutineId,
    date: RoutineDate,
    session: SessionDep,
    request: Request,
    time: Annotated[str | None, Query(max_length=16, description="only the skip of this local time 'HH:MM'")] = None,
) -> Response:
    """Undo a skip that has not been applied yet."""
    try:
        hhmm = normalize_time(time) if time else None
    except ValueError as error:
        raise InvalidInputError.at(("query", "time"), str(error)) from None
    skips.unskip(session, routine_id, date, hhmm)
    _changed(request, session)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post(
    "/{routine_id}/run",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=RunAccepted,
    responses={**_ROUTINE_ID_DOC, 409: {"description": "the chair is busy, stopped or offline"}},
)
def run_now(routine_id: RoutineId, session: SessionDep, control_plane: ControlPlaneDep,
            request: Request) -> RunAccepted:
    """Start the routine's trip now (recorded in the agenda as a manual occurrence); the schedule is unchanged."""
    occurrence, trip = skips.run_now(session, routine_id, control_plane, settings=_settings(request), now=utcnow())
    return RunAccepted(
        routine_id=routine_id, occurrence_id=occurrence.id, trip_id=trip.id, trip_url=f"/trips/{trip.id}"
    )


def _zone_name(timezone: str | None, settings: Settings) -> str:
    name = timezone or settings.timezone
    zone(name)  # ValueError → 422 via the handler below
    return name


@agenda_router.get(
    "/agenda",
    response_model=Agenda,
    responses={
        422: {"description": "bad date or time zone, or a page past the window (`offset` + `limit` more than "
              f"{agenda.AGENDA_WINDOW:,}); `loc` names the parameter"},
        **_READS_DOC,
    },
    dependencies=[_READS],
)
def get_agenda(
    session: ReadSessionDep,
    request: Request,
    date: Annotated[RoutineDate | None, Query(description="local day YYYY-MM-DD; default today")] = None,
    chair_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="only this chair's occurrences")] = None,
    timezone: Annotated[
        str | None,
        Query(max_length=64, description="IANA time zone the day is read in; default the TIMEZONE setting"),
    ] = None,
    limit: Annotated[
        int,
        Query(ge=1, le=agenda.AGENDA_MAX_LIMIT,
              description=f"page size, occurrences (at most {agenda.AGENDA_MAX_LIMIT:,})"),
    ] = agenda.AGENDA_PAGE,
    offset: Annotated[
        int,
        Query(ge=0, le=agenda.AGENDA_WINDOW - 1,
              description=f"occurrences to skip; `offset` + `limit` at most {agenda.AGENDA_WINDOW:,}, the "
              "occurrences one request computes (else 422 naming `offset`): read a busier day a chair at a "
              "time (`chair_id`)"),
    ] = 0,
) -> Agenda:
    """The day's occurrences of every routine in time order: what is planned, and for the past ones the trip
    each made and how it ended — or why there was none (skipped, missed: chair busy, chair stopped, ...).

    One request computes at most `offset` + `limit` occurrences (AGENDA_WINDOW) besides each routine's first
    of the day; agenda reads run a few at a time (503 with `Retry-After` when too many wait)."""
    settings = _settings(request)
    try:
        tz_name = _zone_name(timezone, settings)
    except ValueError as error:
        raise InvalidInputError.at(("query", "timezone"), str(error)) from None
    now = utcnow()
    day = date or now.astimezone(zone(tz_name)).date()
    return agenda.agenda(session, day, tz_name=tz_name, chair_id=chair_id, settings=settings, now=now, limit=limit,
                          offset=offset)
