"""The scheduler's side of routines: ETAs, fire and wake-up times, and ``process_routine``, which records
a routine's due occurrences and starts their trips (run by the process holding the scheduler's lease; see the
life of an occurrence in ``service.routines.service``)."""

from __future__ import annotations

import datetime as dt
import logging
from typing import TYPE_CHECKING

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.chairs.models import ChairRecord, ChairStatus
from service.errors import ConflictError, ServiceError
from service.floorplans.models import FloorPlanRecord
from service.routines.eta import Estimator
from service.routines.models import (
    OPEN_OCCURRENCE_STATUSES,
    OccurrenceReason,
    OccurrenceRecord,
    OccurrenceStatus,
    RoutineMode,
    RoutineRecord,
)
from service.routines.schedule import (
    MAX_OCCURRENCES,
    spread_fire_times,
)
from service.settings import Settings
from service.trips.models import TripSource
from service.trips.schemas import NavigateRequest
from service.trips.service import navigate

if TYPE_CHECKING:
    from service.control.client import ControlPlane

from service.routines.service import (
    apply_eta,
    arrives_by,
    departure_of,
    is_active,
    local_time,
    matching_skip,
    occurrences_of,
    open_occurrences,
    settle,
    skips_by_routine,
)

log = logging.getLogger(__name__)

# A waiting occurrence found this long past its deadline was not tried in time (the scheduler was down).
LATE_SLACK_S = 5.0
_CHAIR_REASONS = {
    ChairStatus.BUSY.value: OccurrenceReason.CHAIR_BUSY,
    ChairStatus.STOPPED.value: OccurrenceReason.CHAIR_STOPPED,
    ChairStatus.OFFLINE.value: OccurrenceReason.CHAIR_OFFLINE,
}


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
        apply_eta(routine, estimate, now)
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
    for occurrence in open_occurrences(session, routine.id):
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
    skips = skips_by_routine(session, [routine.id]).get(routine.id, [])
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
            skip_record = matching_skip(skips, cursor, routine.timezone)
            if skip_record is not None:
                settle(occurrence, OccurrenceStatus.SKIPPED, OccurrenceReason.SKIPPED, skip_record.note, now)
            elif now > occurrence.deadline_at:
                tz_name = routine.timezone
                settle(
                    occurrence,
                    OccurrenceStatus.MISSED,
                    OccurrenceReason.SERVICE_DOWN,
                    f"no scheduler was running between its departure time {local_time(due, tz_name):%H:%M:%S} and "
                    f"the end of its grace period {local_time(occurrence.deadline_at, tz_name):%H:%M:%S} "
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
        settle(occurrence, OccurrenceStatus.SKIPPED, reason, f"{reason.value} before it could run", now)
        return True
    if now > occurrence.deadline_at + dt.timedelta(seconds=LATE_SLACK_S):
        if occurrence.status == OccurrenceStatus.WAITING and occurrence.reason:
            reason = OccurrenceReason(occurrence.reason)
            detail = f"{occurrence.detail or reason.value}; the grace period ended while the service was down"
        else:
            reason = OccurrenceReason.SERVICE_DOWN
            detail = "the grace period ended before the scheduler could try it: the service was down"
        settle(occurrence, OccurrenceStatus.MISSED, reason, detail, now)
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
            settle(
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
        settle(occurrence, OccurrenceStatus.MISSED, OccurrenceReason.CANNOT_RUN, error.message, now)
        log.warning("routine %s: occurrence %s cannot run: %s", routine.id, occurrence.planned_at, error.message)
        return True
    waited = f"started after {occurrence.attempts} attempts" if occurrence.attempts > 1 else None
    occurrence.trip_id = trip.id
    settle(occurrence, OccurrenceStatus.STARTED, None, waited, now)
    log.info("routine %s: occurrence %s started trip %s", routine.id, occurrence.planned_at.isoformat(), trip.id)
    return True


