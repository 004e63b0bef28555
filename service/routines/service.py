"""Routine logic: create/edit/skip/run routines, record and fire their occurrences, build the agenda.

Every function takes ``now`` (aware UTC) instead of reading the clock, so the scheduler — and the tests —
decide what time it is. Nothing here commits: the caller's unit of work does.

Creating or changing a routine refuses (422) a destination no route reaches from the chair's pose unless
forced, and (409, ``DuplicateRoutineError``) a routine that would run the chair in the same minute as
another of its enabled routines; ``schedule_note`` says what becomes of local times in a DST gap or overlap.

How an occurrence lives (``process_routine``, run by the scheduler holding the lease):

1. When the departure time of the routine's cursor (``next_planned_at``) has come, the occurrence is
   recorded (one row, unique per routine and scheduled time) and the cursor moves to the next one,
   in the same transaction. A skipped date is recorded ``skipped``; one whose grace period already
   ended (the service was down) ``missed`` with reason ``service down``.
2. A ``pending``/``waiting`` occurrence is tried: ``trips.service.navigate`` creates the trip
   (``source: routine``) and the occurrence becomes ``started`` with its ``trip_id``. A busy, stopped
   or offline chair makes it ``waiting`` (retried every ROUTINE_RETRY_S) until ROUTINE_GRACE_S after
   its departure time, then ``missed`` with that reason.
"""

from __future__ import annotations

import datetime as dt
import heapq
import itertools
import logging
from collections import defaultdict
from collections.abc import Iterable, Iterator
from typing import TYPE_CHECKING
from zoneinfo import ZoneInfo

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from floorplans import FloorPlanError
from service.chairs.models import ChairRecord, ChairStatus
from service.errors import ConflictError, InvalidInputError, NotFoundError, ServiceError
from service.floorplans.models import FloorPlanRecord
from service.routines.eta import Estimator, EtaEstimate, RouteCheck
from service.routines.models import (
    OPEN_OCCURRENCE_STATUSES,
    OccurrenceReason,
    OccurrenceRecord,
    OccurrenceStatus,
    RoutineMode,
    RoutineRecord,
    RoutineSkipRecord,
)
from service.routines.schedule import (
    MAX_OCCURRENCES,
    Occurrences,
    Schedule,
    cadence,
    departure,
    dst_note,
    first_clash,
    local_day_bounds,
    localize,
    spread_fire_times,
    zone,
)
from service.routines.schemas import (
    MAX_DATE,
    MIN_DATE,
    OUTCOME_OF_STATUS,
    Agenda,
    AgendaItem,
    RoutineCreate,
    RoutinePatch,
    RoutineRead,
    ScheduleIn,
    ScheduleOut,
    SkipRead,
    SkipRequest,
)
from service.settings import Settings
from service.trips.models import TripRecord, TripSource, TripStatus
from service.trips.schemas import NavigateRequest
from service.trips.service import navigate

if TYPE_CHECKING:
    from service.control.client import ControlPlane

log = logging.getLogger(__name__)

# A waiting occurrence found this long past its deadline was not tried in time (the scheduler was down).
LATE_SLACK_S = 5.0
#: Occurrences on one page of the agenda unless asked otherwise, and at most.
AGENDA_PAGE = 200
AGENDA_MAX_LIMIT = 1000
#: ``offset + limit`` of an agenda page is at most this: the occurrences one request may compute (each costs
#: a step of the schedule's trigger, ~20 µs; the widest page took about 0.05 s with 20 routines firing every
#: minute, 28,800 occurrences a day). A busier day is read a chair at a time.
AGENDA_WINDOW = 2000
_CHAIR_REASONS = {
    ChairStatus.BUSY.value: OccurrenceReason.CHAIR_BUSY,
    ChairStatus.STOPPED.value: OccurrenceReason.CHAIR_STOPPED,
    ChairStatus.OFFLINE.value: OccurrenceReason.CHAIR_OFFLINE,
}


# ----- small helpers ----------------------------------------------------------------------------------


def occurrences_of(routine: RoutineRecord) -> Occurrences:
    return Occurrences.of(Schedule.from_json(routine.schedule), routine.timezone, routine.start_date, routine.end_date)


def is_active(routine: RoutineRecord) -> bool:
    return routine.enabled and routine.deleted_at is None


def arrives_by(routine: RoutineRecord) -> bool:
    return routine.mode == RoutineMode.ARRIVE_BY.value


def departure_of(routine: RoutineRecord, planned: dt.datetime, settings: Settings) -> dt.datetime:
    return departure(planned, arrives_by(routine), routine.eta_s, settings.arrive_by_margin_s)


def _local(moment: dt.datetime | None, tz_name: str) -> dt.datetime | None:
    return None if moment is None else moment.astimezone(zone(tz_name))


def _apply_eta(routine: RoutineRecord, estimate: EtaEstimate, now: dt.datetime) -> None:
    routine.eta_s = estimate.seconds
    routine.eta_problem = estimate.problem
    routine.eta_key = estimate.key
    routine.eta_updated_at = now


def _skips_by_routine(session: Session, routine_ids: Iterable[int]) -> dict[int, list[RoutineSkipRecord]]:
    ids = list(routine_ids)
    found: dict[int, list[RoutineSkipRecord]] = defaultdict(list)
    if ids:
        for skip in session.scalars(select(RoutineSkipRecord).where(RoutineSkipRecord.routine_id.in_(ids))):
            found[skip.routine_id].append(skip)
    return found


def _matching_skip(skips: list[RoutineSkipRecord], planned: dt.datetime, tz_name: str) -> RoutineSkipRecord | None:
    local = planned.astimezone(zone(tz_name))
    hhmm = local.strftime("%H:%M")
    for skip in skips:
        if skip.date == local.date() and (skip.time is None or skip.time == hhmm):
            return skip
    return None


def _settle(
    occurrence: OccurrenceRecord,
    status: OccurrenceStatus,
    reason: OccurrenceReason | None,
    detail: str | None,
    now: dt.datetime,
) -> None:
    occurrence.status = status.value
    occurrence.reason = None if reason is None else reason.value
    occurrence.detail = None if detail is None else detail[:1000]
    occurrence.settled_at = now
    occurrence.next_attempt_at = None


def _open_occurrences(session: Session, routine_id: int) -> list[OccurrenceRecord]:
    return list(
        session.scalars(
            select(OccurrenceRecord)
            .where(OccurrenceRecord.routine_id == routine_id, OccurrenceRecord.status.in_(OPEN_OCCURRENCE_STATUSES))
            .order_by(OccurrenceRecord.planned_at, OccurrenceRecord.id)
        )
    )


def _close_open_occurrences(
    session: Session, routine: RoutineRecord, reason: OccurrenceReason, now: dt.datetime
) -> None:
    for occurrence in _open_occurrences(session, routine.id):
        _settle(occurrence, OccurrenceStatus.SKIPPED, reason, f"{reason.value} before it could run", now)


def _last_recorded(session: Session, routine_id: int) -> dt.datetime | None:
    return session.scalar(
        select(func.max(OccurrenceRecord.planned_at)).where(
            OccurrenceRecord.routine_id == routine_id, OccurrenceRecord.manual.is_(False)
        )
    )


def _first_from(routine: RoutineRecord, session: Session, now: dt.datetime) -> dt.datetime | None:
    """The first occurrence from ``now`` on that is not recorded yet."""
    start = now
    last = _last_recorded(session, routine.id) if routine.id is not None else None
    if last is not None and last >= start:
        start = last + dt.timedelta(microseconds=1)
    return occurrences_of(routine).first_at_or_after(start)


# ----- validation -------------------------------------------------------------------------------------


def _resolve_chair_and_destination(
    session: Session, chair_id: int, destination: str, *, destination_given: bool = True
) -> tuple[ChairRecord, FloorPlanRecord, str]:
    chair = session.get(ChairRecord, chair_id)
    if chair is None:
        raise InvalidInputError.at(("body", "chair_id"), f"no chair with id {chair_id}")
    plan_record = session.get(FloorPlanRecord, chair.floorplan_id)
    assert plan_record is not None  # foreign key
    try:
        name = plan_record.plan().destination(destination).name
    except FloorPlanError as error:
        where = "" if destination_given else f" (chair {chair_id}'s floor plan {plan_record.name!r})"
        raise InvalidInputError.at(("body", "destination"), f"{error}{where}") from None
    return chair, plan_record, name


def _check_at_in_calendar(at: dt.datetime, tz_name: str, where: tuple[str, ...]) -> None:
    """422 at ``where`` when a one-shot falls outside the routine dates (MIN_DATE..MAX_DATE) in the zone it is
    stored and shown in: a UTC offset written with it can move it there by up to a day."""
    local = at.astimezone(zone(tz_name))
    if not MIN_DATE <= local.date() <= MAX_DATE:
        raise InvalidInputError.at(
            where,
            f"{at.isoformat()} is {local.isoformat()} in {tz_name}: a routine's date must be between "
            f"{MIN_DATE.isoformat()} and {MAX_DATE.isoformat()} in its time zone",
        )


def _schedule_of(data: ScheduleIn, tz_name: str, now: dt.datetime) -> Schedule:
    if data.at is not None:
        at = localize(data.at, zone(tz_name))
        if at <= now:
            local_now = now.astimezone(zone(tz_name)).isoformat(timespec="seconds")
            raise InvalidInputError.at(("body", "schedule", "at"), f"{at.isoformat()} is in the past (now {local_now})")
        _check_at_in_calendar(at, tz_name, ("body", "schedule", "at"))
        return Schedule(at=at.astimezone(zone(tz_name)))
    if data.cron is not None:
        return Schedule(cron=data.cron)
    assert data.times is not None
    return Schedule(times=tuple(data.times), days=tuple(data.days or ()))


def _check_dates(start_date: dt.date | None, end_date: dt.date | None) -> None:
    if start_date is not None and end_date is not None and end_date < start_date:
        raise InvalidInputError.at(
            ("body", "end_date"), f"end_date {end_date.isoformat()} is before start_date {start_date.isoformat()}"
        )


def _never_runs(routine: RoutineRecord) -> InvalidInputError:
    where = ("body", "end_date") if routine.end_date is not None else ("body", "schedule")
    return InvalidInputError.at(where, "the schedule has no occurrence from now on within start_date..end_date")


def _check_reachable(routes: RouteCheck, chair: ChairRecord, plan_record: FloorPlanRecord, destination: str) -> None:
    """422 when no route leads from the chair's pose to the destination: every trip there would fail."""
    problem = routes.route_problem(chair, plan_record, destination)
    if problem is not None:
        raise InvalidInputError.at(
            ("body", "destination"),
            f"no route from chair {chair.id}'s pose to {destination!r}: {problem}; "
            'give "force": true to store the routine anyway',
        )


class DuplicateRoutineError(ConflictError):
    """The chair already has an enabled routine with an occurrence in the same minute (``routine_id``)."""

    def __init__(self, message: str, routine_id: int) -> None:
        super().__init__(message)
        self.routine_id = routine_id


def _lock_chair(session: Session, chair_id: int) -> None:
    """Serialise changes to one chair's routines until the transaction ends.

    A write to the chair's row that changes nothing takes SQLite's write lock (a row lock elsewhere), so
    two requests cannot both find no duplicate and both store one. Taken only after the slow checks
    (route, ETA), which must not hold up the writers of every running trip.
    """
    session.execute(
        update(ChairRecord)
        .where(ChairRecord.id == chair_id)
        .values(updated_at=ChairRecord.updated_at)  # set: so its onupdate does not fire either
        .execution_options(synchronize_session=False)
    )


def _check_duplicates(session: Session, routine: RoutineRecord, now: dt.datetime) -> None:
    """409 when another enabled routine of the chair runs in the same minute as one of this one's occurrences
    (within ``schedule.CLASH_HORIZON``): the chair cannot be in two places, whatever the destinations."""
    _lock_chair(session, routine.chair_id)
    query = select(RoutineRecord).where(
        RoutineRecord.chair_id == routine.chair_id,
        RoutineRecord.deleted_at.is_(None),
        RoutineRecord.enabled.is_(True),
        RoutineRecord.next_planned_at.is_not(None),
    )
    if routine.id is not None:
        query = query.where(RoutineRecord.id != routine.id)
    mine = occurrences_of(routine)
    for other in session.scalars(query.order_by(RoutineRecord.id)):
        clash = first_clash(mine, occurrences_of(other), now)
        if clash is None:
            continue
        local = clash.astimezone(zone(other.timezone))
        hhmm = local.strftime("%H:%M")
        label = f" ({other.label!r})" if other.label else ""
        raise DuplicateRoutineError(
            f"chair {routine.chair_id} already has routine {other.id}{label} at {hhmm} "
            f"{cadence(Schedule.from_json(other.schedule))} ({other.timezone}): both would run on "
            f"{local.date().isoformat()} at {hhmm}; edit or delete routine {other.id} instead",
            other.id,
        )


def schedule_note(routine: RoutineRecord, given: ScheduleIn | None, now: dt.datetime) -> str | None:
    """What happens to the routine's local times that fall in a DST gap or overlap (``schedule.dst_note``).

    ``given``: the schedule as sent, when it was; a one-shot sent without an offset is described from it
    (once stored, the time asked for is gone: only the instant it became is kept).
    """
    asked = given.at if given is not None else None
    schedule = Schedule.from_json(routine.schedule)
    return dst_note(schedule, routine.timezone, routine.start_date, routine.end_date, now, asked_at=asked)


# ----- create, read, edit, delete ---------------------------------------------------------------------


def get_routine(session: Session, routine_id: int) -> RoutineRecord:
    routine = session.get(RoutineRecord, routine_id)
    if routine is None or routine.deleted_at is not None:
        raise NotFoundError(f"routine {routine_id} not found")
    return routine


def _locked_routine(session: Session, routine_id: int) -> RoutineRecord:
    """The routine, for a change: its revision is bumped first, by a write.

    That write takes SQLite's write lock (a row lock elsewhere) for the rest of the request's transaction,
    so what is read next is current and the scheduler cannot record an occurrence of it meanwhile.
    """
    result = session.execute(
        update(RoutineRecord)
        .where(RoutineRecord.id == routine_id, RoutineRecord.deleted_at.is_(None))
        .values(revision=RoutineRecord.revision + 1)
        .execution_options(synchronize_session=False)
    )
    if result.rowcount != 1:  # type: ignore[attr-defined]
        raise NotFoundError(f"routine {routine_id} not found")
    routine = session.get(RoutineRecord, routine_id, populate_existing=True)
    assert routine is not None
    return routine


def list_routines(session: Session, *, chair_id: int | None = None, enabled: bool | None = None) -> list[RoutineRecord]:
    query = select(RoutineRecord).where(RoutineRecord.deleted_at.is_(None))
    if chair_id is not None:
        query = query.where(RoutineRecord.chair_id == chair_id)
    if enabled is not None:
        query = query.where(RoutineRecord.enabled.is_(enabled))
    return list(session.scalars(query.order_by(RoutineRecord.id)))


def create_routine(
    session: Session,
    data: RoutineCreate,
    *,
    settings: Settings,
    estimator: Estimator,
    now: dt.datetime,
    routes: RouteCheck | None = None,
) -> RoutineRecord:
    """Store a routine: 422 for bad input or (unless ``data.force``) a destination ``routes`` finds no route
    to — None skips that check, for callers without a planner; 409 (``DuplicateRoutineError``) when the
    chair already has an enabled routine in one of the same minutes."""
    tz_name = data.timezone or settings.timezone
    chair, plan_record, destination = _resolve_chair_and_destination(session, data.chair_id, data.destination)
    _check_dates(data.start_date, data.end_date)
    schedule = _schedule_of(data.schedule, tz_name, now)
    routine = RoutineRecord(
        chair_id=chair.id,
        destination=destination,
        schedule=schedule.to_json(),
        timezone=tz_name,
        mode=data.mode.value,
        enabled=data.enabled,
        start_date=data.start_date,
        end_date=data.end_date,
        label=data.label,
        revision=1,
        created_at=now,
        updated_at=now,
    )
    first = occurrences_of(routine).first_at_or_after(now)
    if first is None:
        raise _never_runs(routine)
    if routes is not None and not data.force:
        _check_reachable(routes, chair, plan_record, destination)
    routine.next_planned_at = first if data.enabled else None
    if arrives_by(routine):
        _apply_eta(routine, estimator.estimate(chair, plan_record, destination), now)
    if data.enabled:
        _check_duplicates(session, routine, now)
    session.add(routine)
    session.flush()
    log.info("routine %s created: chair %s to %r, %s", routine.id, chair.id, destination, routine.schedule)
    return routine


def update_routine(
    session: Session,
    routine_id: int,
    patch: RoutinePatch,
    *,
    settings: Settings,
    estimator: Estimator,
    now: dt.datetime,
    routes: RouteCheck | None = None,
) -> RoutineRecord:
    """Change a routine; the same checks as ``create_routine`` for what the patch changes: reachability when
    the chair or destination changes, duplicates when its timing or chair changes or it is enabled.

    The slow checks (route, ETA: a pre-flight, seconds on a large plan) run on the routine as read before it
    is locked: its lock is a write, which on SQLite holds every other writer (the floor leases' renewals, the
    trips' telemetry) until the request commits. A routine changed by another request meanwhile is 409."""
    seen = session.get(RoutineRecord, routine_id)
    if seen is None or seen.deleted_at is not None:
        raise NotFoundError(f"routine {routine_id} not found")
    seen_revision = seen.revision
    given = patch.model_fields_set
    for name in ("chair_id", "destination", "schedule", "timezone", "mode", "enabled"):
        if name in given and getattr(patch, name) is None:
            raise InvalidInputError.at(("body", name), "may not be null")

    routine = seen
    chair_id = patch.chair_id if "chair_id" in given and patch.chair_id is not None else routine.chair_id
    destination = patch.destination if "destination" in given and patch.destination else routine.destination
    chair, plan_record, destination = _resolve_chair_and_destination(
        session, chair_id, destination, destination_given="destination" in given
    )
    tz_name = patch.timezone if "timezone" in given and patch.timezone else routine.timezone
    start_date = patch.start_date if "start_date" in given else routine.start_date
    end_date = patch.end_date if "end_date" in given else routine.end_date
    _check_dates(start_date, end_date)
    # A stored one-shot keeps its instant when only the time zone changes (it was stored with its offset).
    if "schedule" in given and patch.schedule is not None:
        schedule_json = _schedule_of(patch.schedule, tz_name, now).to_json()
    else:
        schedule_json = routine.schedule
        stored_at = Schedule.from_json(schedule_json).at
        if stored_at is not None and tz_name != routine.timezone:
            _check_at_in_calendar(stored_at, tz_name, ("body", "timezone"))

    timing_changed = (
        schedule_json != routine.schedule
        or tz_name != routine.timezone
        or start_date != routine.start_date
        or end_date != routine.end_date
    )
    chair_changed = chair.id != routine.chair_id
    trip_changed = chair_changed or destination != routine.destination
    if trip_changed and routes is not None and not patch.force:
        _check_reachable(routes, chair, plan_record, destination)
    mode = patch.mode.value if "mode" in given and patch.mode is not None else routine.mode
    estimate = None
    if mode == RoutineMode.ARRIVE_BY.value and (trip_changed or routine.eta_key is None or "mode" in given):
        estimate = estimator.estimate(chair, plan_record, destination)

    routine = _locked_routine(session, routine_id)
    if routine.revision != seen_revision + 1:
        raise ConflictError(f"routine {routine_id} was changed by another request at the same moment; read it "
                            "and try again")
    was_enabled = routine.enabled
    enabled = patch.enabled if "enabled" in given and patch.enabled is not None else routine.enabled

    routine.chair_id = chair.id
    routine.destination = destination
    routine.schedule = schedule_json
    routine.timezone = tz_name
    routine.start_date = start_date
    routine.end_date = end_date
    routine.mode = mode
    if "label" in given:
        routine.label = patch.label
    routine.enabled = enabled

    if not enabled:
        routine.next_planned_at = None
        if was_enabled:
            _close_open_occurrences(session, routine, OccurrenceReason.DISABLED, now)
    elif timing_changed or not was_enabled:
        first = _first_from(routine, session, now)
        if first is None and timing_changed:
            raise _never_runs(routine)
        routine.next_planned_at = first
    if estimate is not None:
        _apply_eta(routine, estimate, now)
    if enabled and (timing_changed or chair_changed or not was_enabled):
        _check_duplicates(session, routine, now)
    routine.updated_at = now
    session.flush()
    return routine


def delete_routine(session: Session, routine_id: int, *, now: dt.datetime) -> None:
    """Soft delete: it never runs again, but its past occurrences stay in the agenda."""
    routine = _locked_routine(session, routine_id)
    routine.deleted_at = now
    routine.enabled = False
    routine.next_planned_at = None
    _close_open_occurrences(session, routine, OccurrenceReason.DELETED, now)
    routine.updated_at = now
    session.flush()


def next_occurrence(
    routine: RoutineRecord, skips: list[RoutineSkipRecord], settings: Settings
) -> tuple[dt.datetime | None, dt.datetime | None]:
    """(scheduled time, expected departure) of the next occurrence not recorded and not skipped."""
    if not is_active(routine) or routine.next_planned_at is None:
        return None, None
    walk = occurrences_of(routine)
    planned: dt.datetime | None = routine.next_planned_at
    for _ in range(MAX_OCCURRENCES):
        if planned is None:
            return None, None
        if _matching_skip(skips, planned, routine.timezone) is None:
            return planned, departure_of(routine, planned, settings)
        planned = walk.next_after(planned)
    return None, None


def to_read(routine: RoutineRecord, skips: list[RoutineSkipRecord], settings: Settings) -> RoutineRead:
    schedule = Schedule.from_json(routine.schedule)
    planned, leaves = next_occurrence(routine, skips, settings)
    return RoutineRead(
        id=routine.id,
        chair_id=routine.chair_id,
        destination=routine.destination,
        schedule=ScheduleOut(
            at=_local(schedule.at, routine.timezone),
            times=list(schedule.times) or None,
            days=list(schedule.days) or None,
            cron=schedule.cron,
        ),
        timezone=routine.timezone,
        mode=RoutineMode(routine.mode),
        enabled=routine.enabled,
        start_date=routine.start_date,
        end_date=routine.end_date,
        label=routine.label,
        next_run_at=_local(planned, routine.timezone),
        expected_departure=_local(leaves, routine.timezone),
        eta_s=routine.eta_s if arrives_by(routine) else None,
        eta_problem=routine.eta_problem if arrives_by(routine) else None,
        margin_s=settings.arrive_by_margin_s if arrives_by(routine) else 0.0,
        revision=routine.revision,
        created_at=routine.created_at,
        updated_at=routine.updated_at,
    )


def read_routines(session: Session, routines: list[RoutineRecord], settings: Settings) -> list[RoutineRead]:
    skips = _skips_by_routine(session, (routine.id for routine in routines))
    return [to_read(routine, skips.get(routine.id, []), settings) for routine in routines]


# ----- skip and run now -------------------------------------------------------------------------------


def skip(session: Session, routine_id: int, request: SkipRequest, *, now: dt.datetime) -> SkipRead:
    """Skip the occurrence(s) on a local date (and time); 422 when there is none, 409 when it already ran."""
    routine = _locked_routine(session, routine_id)
    tz = zone(routine.timezone)
    start, end = local_day_bounds(request.date, tz)

    def wanted(planned: dt.datetime) -> bool:
        return request.time is None or planned.astimezone(tz).strftime("%H:%M") == request.time

    recorded = [
        occurrence
        for occurrence in session.scalars(
            select(OccurrenceRecord).where(
                OccurrenceRecord.routine_id == routine.id,
                OccurrenceRecord.manual.is_(False),
                OccurrenceRecord.planned_at >= start,
                OccurrenceRecord.planned_at < end,
            )
        )
        if wanted(occurrence.planned_at)
    ]
    recorded_times = {occurrence.planned_at for occurrence in recorded}
    upcoming: list[dt.datetime] = []
    if is_active(routine) and routine.next_planned_at is not None:
        upcoming = [
            planned
            for planned in occurrences_of(routine).between(max(start, routine.next_planned_at), end)
            if wanted(planned) and planned not in recorded_times
        ]
    what = f"{request.date.isoformat()}" + (f" at {request.time}" if request.time else "")
    if not recorded and not upcoming:
        raise InvalidInputError.at(("body", "date"), f"routine {routine.id} has no occurrence on {what} ({tz.key})")

    skipped = list(upcoming)
    already_ran: list[str] = []
    for occurrence in recorded:
        if occurrence.status in OPEN_OCCURRENCE_STATUSES:
            _settle(occurrence, OccurrenceStatus.SKIPPED, OccurrenceReason.SKIPPED, request.note, now)
            skipped.append(occurrence.planned_at)
        elif occurrence.status == OccurrenceStatus.SKIPPED:
            skipped.append(occurrence.planned_at)
        elif occurrence.status == OccurrenceStatus.STARTED:
            already_ran.append(f"trip {occurrence.trip_id}")
        else:
            already_ran.append(f"{occurrence.status} ({occurrence.reason})")
    if not skipped:
        ran = ", ".join(already_ran)
        raise ConflictError(f"the occurrence of routine {routine.id} on {what} has already run: {ran}")

    existing = session.scalar(
        select(RoutineSkipRecord).where(
            RoutineSkipRecord.routine_id == routine.id,
            RoutineSkipRecord.date == request.date,
            RoutineSkipRecord.time.is_(None) if request.time is None else RoutineSkipRecord.time == request.time,
        )
    )
    if existing is None:
        session.add(
            RoutineSkipRecord(
                routine_id=routine.id, date=request.date, time=request.time, note=request.note, created_at=now
            )
        )
    elif request.note:
        existing.note = request.note
    session.flush()
    return SkipRead(
        routine_id=routine.id,
        date=request.date,
        time=request.time,
        note=request.note,
        skipped=[moment.astimezone(tz) for moment in sorted(skipped)],
    )


def unskip(session: Session, routine_id: int, date: dt.date, time: str | None) -> None:
    """Forget a skip (occurrences already recorded as skipped stay so); 404 when there is none."""
    routine = _locked_routine(session, routine_id)
    query = select(RoutineSkipRecord).where(RoutineSkipRecord.routine_id == routine.id, RoutineSkipRecord.date == date)
    if time is not None:
        query = query.where(RoutineSkipRecord.time == time)
    found = list(session.scalars(query))
    if not found:
        raise NotFoundError(f"routine {routine.id} has no skip on {date.isoformat()}" + (f" at {time}" if time else ""))
    for record in found:
        session.delete(record)
    session.flush()


def run_now(
    session: Session, routine_id: int, control_plane: ControlPlane, *, settings: Settings, now: dt.datetime
) -> tuple[OccurrenceRecord, TripRecord]:
    """Start the routine's trip at once (also when disabled); 409 when the chair is not idle."""
    routine = get_routine(session, routine_id)
    trip = navigate(
        session,
        NavigateRequest(chair_id=routine.chair_id, destination=routine.destination, wait=True),
        control_plane,
        source=TripSource.ROUTINE,
        routine_id=routine.id,
        spot_deadline=now + dt.timedelta(seconds=settings.routine_grace_s),
    )
    occurrence = OccurrenceRecord(
        routine_id=routine.id,
        chair_id=routine.chair_id,
        destination=routine.destination,
        planned_at=now,
        due_at=now,
        deadline_at=now,
        manual=True,
        attempts=1,
        trip_id=trip.id,
        created_at=now,
    )
    _settle(occurrence, OccurrenceStatus.STARTED, None, "run now (POST /routines/{id}/run)", now)
    session.add(occurrence)
    session.flush()
    return occurrence, trip


# ----- the scheduler's side ---------------------------------------------------------------------------


def refresh_etas(session: Session, estimator: Estimator, now: dt.datetime) -> bool:
    """Re-estimate the trip of every active arrive_by routine whose idle chair moved; True when any changed."""
    routines = list(
        session.scalars(
            select(RoutineRecord).where(
                RoutineRecord.deleted_at.is_(None),
                RoutineRecord.enabled.is_(True),
                RoutineRecord.mode == RoutineMode.ARRIVE_BY.value,
                RoutineRecord.next_planned_at.is_not(None),
            )
        )
    )
    changed = False
    for routine in routines:
        chair = session.get(ChairRecord, routine.chair_id)
        if chair is None or chair.status != ChairStatus.IDLE.value:
            continue  # a moving chair's pose changes every batch; estimate from where it stops
        plan_record = session.get(FloorPlanRecord, chair.floorplan_id)
        assert plan_record is not None
        if estimator.key(chair, plan_record, routine.destination) == routine.eta_key:
            continue
        estimate = estimator.estimate(chair, plan_record, routine.destination)
        if (estimate.seconds, estimate.problem) != (routine.eta_s, routine.eta_problem):
            changed = True
        _apply_eta(routine, estimate, now)
    session.flush()
    return changed


def fire_times(departures: dict[int, dt.datetime], settings: Settings) -> dict[int, dt.datetime]:
    """When each routine's next trip is made (routine id → its departure given), by the settings."""
    workers = max(1, settings.preflight_processes)
    return spread_fire_times(departures, dt.timedelta(seconds=settings.routine_lead_s),
                             dt.timedelta(seconds=settings.routine_preflight_s / workers),
                             dt.timedelta(seconds=settings.routine_max_lead_s))


def next_fire_times(session: Session, settings: Settings) -> dict[int, dt.datetime]:
    """routine id → when its next occurrence is made due: ``ROUTINE_LEAD_S`` before its departure, further
    ahead in a burst (``fire_times``), so that the trip is pre-flighted by then and the chair leaves on time."""
    routines = session.scalars(
        select(RoutineRecord).where(
            RoutineRecord.deleted_at.is_(None),
            RoutineRecord.enabled.is_(True),
            RoutineRecord.next_planned_at.is_not(None),
        )
    )
    departures = {}
    for routine in routines:
        assert routine.next_planned_at is not None
        departures[routine.id] = departure_of(routine, routine.next_planned_at, settings)
    return fire_times(departures, settings)


def wake_times(session: Session, settings: Settings, fires: dict[int, dt.datetime]) -> dict[int, dt.datetime]:
    """routine id → when the scheduler must next look at it: its next occurrence's fire time (``fires``,
    from ``next_fire_times``), or an open occurrence's next retry or departure if earlier."""
    wakes = dict(fires)
    rows = session.execute(
        select(OccurrenceRecord.routine_id, OccurrenceRecord.next_attempt_at, OccurrenceRecord.due_at).where(
            OccurrenceRecord.status.in_(OPEN_OCCURRENCE_STATUSES)
        )
    )
    for routine_id, next_attempt_at, due_at in rows:
        moment = next_attempt_at or due_at
        if routine_id not in wakes or moment < wakes[routine_id]:
            wakes[routine_id] = moment
    return wakes


def process_routine(
    session: Session, routine_id: int, control_plane: ControlPlane, *, settings: Settings, now: dt.datetime,
    fire_at: dt.datetime | None = None,
) -> list[OccurrenceRecord]:
    """Record the routine's occurrences that are due at ``now`` and try the open ones; returns those touched.

    Must run in a transaction that holds the scheduler lease (see ``service.routines.scheduler``).
    """
    routine = session.get(RoutineRecord, routine_id, populate_existing=True)
    if routine is None:
        return []
    touched: list[OccurrenceRecord] = []
    if is_active(routine) and routine.next_planned_at is not None:
        touched.extend(_record_due(session, routine, settings=settings, now=now, fire_at=fire_at))
    for occurrence in _open_occurrences(session, routine.id):
        if _attempt(session, routine, occurrence, control_plane, settings=settings, now=now):
            touched.append(occurrence)
    session.flush()
    return touched


def _record_due(
    session: Session, routine: RoutineRecord, *, settings: Settings, now: dt.datetime,
    fire_at: dt.datetime | None = None,
) -> list[OccurrenceRecord]:
    """``fire_at``: when the scheduler made the routine's next occurrence due (``next_fire_times``; earlier than
    ``ROUTINE_LEAD_S`` before its departure in a burst)."""
    walk = occurrences_of(routine)
    skips = _skips_by_routine(session, [routine.id]).get(routine.id, [])
    grace = dt.timedelta(seconds=settings.routine_grace_s)
    recorded: list[OccurrenceRecord] = []
    cursor = routine.next_planned_at
    lead = dt.timedelta(seconds=settings.routine_lead_s)
    while cursor is not None and len(recorded) < MAX_OCCURRENCES:
        due = departure_of(routine, cursor, settings)
        fired_early = cursor == routine.next_planned_at and fire_at is not None and fire_at <= now
        if due - lead > now and not fired_early:
            break
        exists = session.scalar(
            select(OccurrenceRecord.id).where(
                OccurrenceRecord.routine_id == routine.id,
                OccurrenceRecord.planned_at == cursor,
                OccurrenceRecord.manual.is_(False),
            )
        )
        if exists is None:
            occurrence = OccurrenceRecord(
                routine_id=routine.id,
                chair_id=routine.chair_id,
                destination=routine.destination,
                planned_at=cursor,
                due_at=due,
                deadline_at=due + grace,
                eta_s=routine.eta_s if arrives_by(routine) else None,
                manual=False,
                status=OccurrenceStatus.PENDING.value,
                attempts=0,
                created_at=now,
            )
            skip_record = _matching_skip(skips, cursor, routine.timezone)
            if skip_record is not None:
                _settle(occurrence, OccurrenceStatus.SKIPPED, OccurrenceReason.SKIPPED, skip_record.note, now)
            elif now > occurrence.deadline_at:
                tz_name = routine.timezone
                _settle(
                    occurrence,
                    OccurrenceStatus.MISSED,
                    OccurrenceReason.SERVICE_DOWN,
                    f"no scheduler was running between its departure time {_local(due, tz_name):%H:%M:%S} and "
                    f"the end of its grace period {_local(occurrence.deadline_at, tz_name):%H:%M:%S} "
                    f"({tz_name}): the service was down",
                    now,
                )
                log.warning("routine %s: occurrence %s missed (service down)", routine.id, cursor.isoformat())
            session.add(occurrence)
            recorded.append(occurrence)
        cursor = walk.next_after(cursor)
    routine.next_planned_at = cursor
    session.flush()
    return recorded


def _attempt(
    session: Session,
    routine: RoutineRecord,
    occurrence: OccurrenceRecord,
    control_plane: ControlPlane,
    *,
    settings: Settings,
    now: dt.datetime,
) -> bool:
    """Try to start an open occurrence's trip; True when its state changed."""
    if occurrence.next_attempt_at is not None and occurrence.next_attempt_at > now:
        return False
    if not is_active(routine):
        reason = OccurrenceReason.DELETED if routine.deleted_at is not None else OccurrenceReason.DISABLED
        _settle(occurrence, OccurrenceStatus.SKIPPED, reason, f"{reason.value} before it could run", now)
        return True
    if now > occurrence.deadline_at + dt.timedelta(seconds=LATE_SLACK_S):
        if occurrence.status == OccurrenceStatus.WAITING and occurrence.reason:
            reason = OccurrenceReason(occurrence.reason)
            detail = f"{occurrence.detail or reason.value}; the grace period ended while the service was down"
        else:
            reason = OccurrenceReason.SERVICE_DOWN
            detail = "the grace period ended before the scheduler could try it: the service was down"
        _settle(occurrence, OccurrenceStatus.MISSED, reason, detail, now)
        return True
    occurrence.attempts += 1
    try:
        # A routine queues for a spot within its grace period (first come first served) rather than fail.
        trip = navigate(
            session,
            NavigateRequest(chair_id=occurrence.chair_id, destination=occurrence.destination, wait=True),
            control_plane,
            source=TripSource.ROUTINE,
            routine_id=routine.id,
            spot_deadline=occurrence.deadline_at,
            depart_at=occurrence.due_at if occurrence.due_at > now else None,
        )
    except ConflictError as error:
        chair = session.get(ChairRecord, occurrence.chair_id)
        reason = _CHAIR_REASONS.get(chair.status if chair else "", OccurrenceReason.CHAIR_BUSY)
        if now >= occurrence.deadline_at:
            grace_min = settings.routine_grace_s / 60
            _settle(
                occurrence,
                OccurrenceStatus.MISSED,
                reason,
                f"{error.message}; still so {grace_min:g} min after its departure time",
                now,
            )
            log.warning("routine %s: occurrence %s missed: %s", routine.id, occurrence.planned_at, reason.value)
        else:
            occurrence.status = OccurrenceStatus.WAITING.value
            occurrence.reason = reason.value
            occurrence.detail = error.message[:1000]
            retry_at = now + dt.timedelta(seconds=settings.routine_retry_s)
            occurrence.next_attempt_at = min(retry_at, occurrence.deadline_at)
        return True
    except ServiceError as error:  # unknown chair or destination: it can never run as it stands
        _settle(occurrence, OccurrenceStatus.MISSED, OccurrenceReason.CANNOT_RUN, error.message, now)
        log.warning("routine %s: occurrence %s cannot run: %s", routine.id, occurrence.planned_at, error.message)
        return True
    waited = f"started after {occurrence.attempts} attempts" if occurrence.attempts > 1 else None
    occurrence.trip_id = trip.id
    _settle(occurrence, OccurrenceStatus.STARTED, None, waited, now)
    log.info("routine %s: occurrence %s started trip %s", routine.id, occurrence.planned_at.isoformat(), trip.id)
    return True


# ----- agenda -----------------------------------------------------------------------------------------


def _planned_item(
    routine: RoutineRecord, planned: dt.datetime, skips: list[RoutineSkipRecord], tz: ZoneInfo, settings: Settings,
    now: dt.datetime,
) -> AgendaItem:
    """An occurrence still to come, as the agenda shows it: planned, pending (due now) or skipped."""
    leaves = departure_of(routine, planned, settings)
    skip_record = _matching_skip(skips, planned, routine.timezone)
    if skip_record is not None:
        outcome, reason, detail = "skipped", OccurrenceReason.SKIPPED.value, skip_record.note
    else:
        outcome, reason, detail = ("pending" if leaves <= now else "planned"), None, None
    return AgendaItem(
        routine_id=routine.id,
        routine_name=routine.label or f"routine {routine.id}",
        label=routine.label,
        chair_id=routine.chair_id,
        destination=routine.destination,
        mode=RoutineMode(routine.mode),
        scheduled_at=planned.astimezone(tz),
        expected_departure=leaves.astimezone(tz),
        outcome=outcome,
        reason=reason,
        detail=detail,
        occurrence_id=None,
        manual=False,
        trip_id=None,
        trip_status=None,
        trip_reason=None,
        trip_started_at=None,
        trip_finished_at=None,
    )


def _recorded_item(occurrence: OccurrenceRecord, routine: RoutineRecord, trip: TripRecord | None,
                   tz: ZoneInfo) -> AgendaItem:
    return AgendaItem(
        routine_id=routine.id,
        routine_name=routine.label or f"routine {routine.id}",
        label=routine.label,
        chair_id=occurrence.chair_id,
        destination=occurrence.destination,
        mode=RoutineMode(routine.mode),
        scheduled_at=occurrence.planned_at.astimezone(tz),
        expected_departure=occurrence.due_at.astimezone(tz),
        outcome=OUTCOME_OF_STATUS[occurrence.status],
        reason=occurrence.reason,
        detail=occurrence.detail,
        occurrence_id=occurrence.id,
        manual=occurrence.manual,
        trip_id=occurrence.trip_id,
        trip_status=TripStatus(trip.status) if trip is not None else None,
        trip_reason=trip.reason if trip is not None else None,
        trip_started_at=trip.started_at if trip is not None else None,
        trip_finished_at=trip.finished_at if trip is not None else None,
    )


def check_agenda_window(limit: int, offset: int) -> None:
    """422 naming the parameter when a page reaches past the occurrences one request may compute."""
    if not 1 <= limit <= AGENDA_MAX_LIMIT:
        raise InvalidInputError.at(("query", "limit"), f"limit must be 1 to {AGENDA_MAX_LIMIT:,} occurrences")
    if offset < 0 or offset + limit > AGENDA_WINDOW:
        raise InvalidInputError.at(
            ("query", "offset"),
            f"offset + limit must be at most {AGENDA_WINDOW:,} (got {offset:,} + {limit:,}): one request "
            "computes at most that many of a day's occurrences; read a busier day a chair at a time (chair_id)",
        )


#: One entry of the agenda's merge: (scheduled instant, routine id, occurrence id or 0, what it is). A recorded
#: occurrence comes as its item; one still to come as its routine, made an item only if it is on the page.
_Entry = tuple[dt.datetime, int, int, AgendaItem | RoutineRecord]


def _entry_order(entry: _Entry) -> tuple[dt.datetime, int, int]:
    return entry[0], entry[1], entry[2]


def agenda(
    session: Session,
    day: dt.date,
    *,
    tz_name: str,
    chair_id: int | None,
    settings: Settings,
    now: dt.datetime,
    limit: int = AGENDA_PAGE,
    offset: int = 0,
) -> Agenda:
    """The local day ``day``'s occurrences of every routine in time order, ``limit`` of them from ``offset``:
    recorded ones with their outcome, and the ones still to come (``planned``, or ``skipped`` when a skip
    covers them). Only what the page needs is computed: the recorded rows are read in time order and
    every routine's schedule is walked lazily, merged, and stopped once the page is full — at most
    ``offset + limit + 1`` occurrences, plus each routine's first of the day (422 when ``offset + limit`` is
    past AGENDA_WINDOW). Only the page's occurrences are made into items."""
    check_agenda_window(limit, offset)
    tz = zone(tz_name)
    start, end = local_day_bounds(day, tz)
    wanted = offset + limit + 1  # one more than the page: is there a next one?

    # Cursors first, recorded rows second: an occurrence recorded in between then shows up in both (and is
    # taken from the rows), never in neither. (Reads here are not one snapshot.)
    routines_query = select(RoutineRecord).where(
        RoutineRecord.deleted_at.is_(None),
        RoutineRecord.enabled.is_(True),
        RoutineRecord.next_planned_at.is_not(None),
        RoutineRecord.next_planned_at < end,
    )
    if chair_id is not None:
        routines_query = routines_query.where(RoutineRecord.chair_id == chair_id)
    routines = list(session.scalars(routines_query))
    skips = _skips_by_routine(session, (routine.id for routine in routines))
    query = (
        select(OccurrenceRecord, RoutineRecord, TripRecord)
        .join(RoutineRecord, RoutineRecord.id == OccurrenceRecord.routine_id)
        .outerjoin(TripRecord, TripRecord.id == OccurrenceRecord.trip_id)
        .where(OccurrenceRecord.planned_at >= start, OccurrenceRecord.planned_at < end)
        .order_by(OccurrenceRecord.planned_at, OccurrenceRecord.routine_id, OccurrenceRecord.id)
        .limit(wanted)
    )
    if chair_id is not None:
        query = query.where(OccurrenceRecord.chair_id == chair_id)
    recorded_entries: list[_Entry] = []
    recorded: set[tuple[int, dt.datetime]] = set()
    for occurrence, routine, trip in session.execute(query):
        if not occurrence.manual:
            recorded.add((routine.id, occurrence.planned_at))
        recorded_entries.append((occurrence.planned_at, routine.id, occurrence.id,
                                 _recorded_item(occurrence, routine, trip, tz)))

    def planned_entries(routine: RoutineRecord) -> Iterator[_Entry]:
        assert routine.next_planned_at is not None
        for planned in occurrences_of(routine).between(max(start, routine.next_planned_at), end):
            if (routine.id, planned) not in recorded:
                yield planned, routine.id, 0, routine

    merged = heapq.merge(recorded_entries, *(planned_entries(r) for r in routines), key=_entry_order)
    page = list(itertools.islice(merged, offset, wanted))
    has_more = len(page) > limit
    items = [
        what if isinstance(what, AgendaItem)
        else _planned_item(what, planned, skips.get(what.id, []), tz, settings, now)
        for planned, _, _, what in page[:limit]
    ]
    following = offset + limit
    return Agenda(date=day, timezone=tz_name, items=items, limit=limit, offset=offset, has_more=has_more,
                  next_offset=following if has_more and following < AGENDA_WINDOW else None)
