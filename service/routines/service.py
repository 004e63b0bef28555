"""Routines: create, read, edit and delete them, and the rules every part of routines shares. Skipping and
running now are in ``skips``, firing occurrences in ``firing`` (the scheduler's side), the agenda in ``agenda``.

Every function takes ``now`` (aware UTC) instead of reading the clock, so the scheduler — and the tests —
decide what time it is. Nothing here commits: the caller's unit of work does.

Creating or changing a routine refuses (422) a destination no route reaches from the chair's pose unless
forced, and (409, ``DuplicateRoutineError``) a routine that would run the chair in the same minute as
another of its enabled routines; ``schedule_note`` says what becomes of local times in a DST gap or overlap.

How an occurrence lives (``firing.process_routine``, run by the scheduler holding the lease):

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
import logging
from collections import defaultdict
from collections.abc import Iterable
from typing import TYPE_CHECKING

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from floorplans import FloorPlanError
from service.chairs.models import ChairRecord
from service.errors import ConflictError, InvalidInputError, NotFoundError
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
    localize,
    zone,
)
from service.routines.schemas import (
    MAX_DATE,
    MIN_DATE,
    RoutineCreate,
    RoutinePatch,
    RoutineRead,
    ScheduleIn,
    ScheduleOut,
)
from service.settings import Settings

if TYPE_CHECKING:
    pass

log = logging.getLogger(__name__)



# ----- small helpers ----------------------------------------------------------------------------------


def occurrences_of(routine: RoutineRecord) -> Occurrences:
    return Occurrences.of(Schedule.from_json(routine.schedule), routine.timezone, routine.start_date, routine.end_date)


def is_active(routine: RoutineRecord) -> bool:
    return routine.enabled and routine.deleted_at is None


def arrives_by(routine: RoutineRecord) -> bool:
    return routine.mode == RoutineMode.ARRIVE_BY.value


def departure_of(routine: RoutineRecord, planned: dt.datetime, settings: Settings) -> dt.datetime:
    return departure(planned, arrives_by(routine), routine.eta_s, settings.arrive_by_margin_s)


def local_time(moment: dt.datetime | None, tz_name: str) -> dt.datetime | None:
    return None if moment is None else moment.astimezone(zone(tz_name))


def apply_eta(routine: RoutineRecord, estimate: EtaEstimate, now: dt.datetime) -> None:
    routine.eta_s = estimate.seconds
    routine.eta_problem = estimate.problem
    routine.eta_key = estimate.key
    routine.eta_updated_at = now


def skips_by_routine(session: Session, routine_ids: Iterable[int]) -> dict[int, list[RoutineSkipRecord]]:
    ids = list(routine_ids)
    found: dict[int, list[RoutineSkipRecord]] = defaultdict(list)
    if ids:
        for skip in session.scalars(select(RoutineSkipRecord).where(RoutineSkipRecord.routine_id.in_(ids))):
            found[skip.routine_id].append(skip)
    return found


def matching_skip(skips: list[RoutineSkipRecord], planned: dt.datetime, tz_name: str) -> RoutineSkipRecord | None:
    local = planned.astimezone(zone(tz_name))
    hhmm = local.strftime("%H:%M")
    for skip in skips:
        if skip.date == local.date() and (skip.time is None or skip.time == hhmm):
            return skip
    return None


def settle(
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


def open_occurrences(session: Session, routine_id: int) -> list[OccurrenceRecord]:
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
    for occurrence in open_occurrences(session, routine.id):
        settle(occurrence, OccurrenceStatus.SKIPPED, reason, f"{reason.value} before it could run", now)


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


def locked_routine(session: Session, routine_id: int) -> RoutineRecord:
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
        apply_eta(routine, estimator.estimate(chair, plan_record, destination), now)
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

    routine = locked_routine(session, routine_id)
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
        apply_eta(routine, estimate, now)
    if enabled and (timing_changed or chair_changed or not was_enabled):
        _check_duplicates(session, routine, now)
    routine.updated_at = now
    session.flush()
    return routine


def delete_routine(session: Session, routine_id: int, *, now: dt.datetime) -> None:
    """Soft delete: it never runs again, but its past occurrences stay in the agenda."""
    routine = locked_routine(session, routine_id)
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
        if matching_skip(skips, planned, routine.timezone) is None:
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
            at=local_time(schedule.at, routine.timezone),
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
        next_run_at=local_time(planned, routine.timezone),
        expected_departure=local_time(leaves, routine.timezone),
        eta_s=routine.eta_s if arrives_by(routine) else None,
        eta_problem=routine.eta_problem if arrives_by(routine) else None,
        margin_s=settings.arrive_by_margin_s if arrives_by(routine) else 0.0,
        revision=routine.revision,
        created_at=routine.created_at,
        updated_at=routine.updated_at,
    )


def read_routines(session: Session, routines: list[RoutineRecord], settings: Settings) -> list[RoutineRead]:
    skips = skips_by_routine(session, (routine.id for routine in routines))
    return [to_read(routine, skips.get(routine.id, []), settings) for routine in routines]
