"""Trip logic: accept a navigation request, list and read trips, cancel, read telemetry, recover."""

from __future__ import annotations

import datetime as dt
import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from floorplans import FloorPlanError
from service.chairs.models import ChairRecord, ChairStatus
from service.db import after_commit, utcnow
from service.errors import ConflictError, InvalidInputError, NotFoundError
from service.floorplans.models import FloorPlanRecord
from service.planning import position_clearance_problem
from service.trips.models import (
    ACTIVE_TRIP_STATUSES,
    TelemetrySampleRecord,
    TripRecord,
    TripSource,
    TripStatus,
)
from service.trips.schemas import NavigateRequest

if TYPE_CHECKING:
    from service.trips.runner import TripRunner

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Goal:
    name: str | None
    x: float
    y: float


def _resolve_goal(session: Session, chair: ChairRecord, request: NavigateRequest) -> Goal:
    plan_record = session.get(FloorPlanRecord, chair.floorplan_id)
    assert plan_record is not None  # foreign key
    plan = plan_record.plan()
    if request.destination is not None:
        try:
            destination = plan.destination(request.destination)
        except FloorPlanError as error:
            raise InvalidInputError.at(("body", "destination"), str(error)) from None
        return Goal(destination.name, destination.x, destination.y)
    assert request.x is not None and request.y is not None
    problem = position_clearance_problem(plan, chair.size.protective_radius, request.x, request.y)
    if problem:
        raise InvalidInputError.at(("body", "x"), f"the chair cannot stand at the target: {problem}")
    return Goal(None, request.x, request.y)


def _why_not_idle(session: Session, chair: ChairRecord) -> str:
    if chair.status == ChairStatus.BUSY:
        trip_id = session.scalar(
            select(TripRecord.id).where(TripRecord.chair_id == chair.id, TripRecord.status.in_(ACTIVE_TRIP_STATUSES))
        )
        return f"chair {chair.id} is busy on trip {trip_id}"
    if chair.status == ChairStatus.STOPPED:
        return f"chair {chair.id} is stopped ({chair.status_reason}); release it first"
    return f"chair {chair.id} is {chair.status} ({chair.status_reason or 'no reason given'})"


def navigate(
    session: Session,
    request: NavigateRequest,
    runner: TripRunner,
    source: TripSource = TripSource.ADHOC,
    routine_id: int | None = None,
) -> TripRecord:
    """Create a ``queued`` trip and hand it to the runner once committed; 409 unless the chair is idle."""
    chair = session.get(ChairRecord, request.chair_id)
    if chair is None:
        raise NotFoundError(f"chair {request.chair_id} not found")
    goal = _resolve_goal(session, chair, request)
    # Claim the chair with a conditional UPDATE: of two simultaneous requests exactly one wins.
    claimed = session.execute(
        update(ChairRecord)
        .where(ChairRecord.id == chair.id, ChairRecord.status == ChairStatus.IDLE.value)
        .values(status=ChairStatus.BUSY.value, status_reason=None, updated_at=utcnow())
        .execution_options(synchronize_session=False)
    )
    if claimed.rowcount != 1:  # type: ignore[attr-defined]
        session.refresh(chair)
        raise ConflictError(_why_not_idle(session, chair))
    trip = TripRecord(
        chair_id=chair.id,
        destination_name=goal.name,
        goal_x=goal.x,
        goal_y=goal.y,
        status=TripStatus.QUEUED.value,
        source=source.value,
        routine_id=routine_id,
    )
    session.add(trip)
    session.flush()
    trip_id, chair_id = trip.id, chair.id
    after_commit(session, lambda: runner.submit(trip_id, chair_id))
    return trip


def get_trip(session: Session, trip_id: int) -> TripRecord:
    trip = session.get(TripRecord, trip_id)
    if trip is None:
        raise NotFoundError(f"trip {trip_id} not found")
    return trip


def list_trips(
    session: Session,
    *,
    chair_id: int | None,
    status: TripStatus | None,
    routine_id: int | None,
    created_from: dt.datetime | None,
    created_to: dt.datetime | None,
    limit: int,
    offset: int,
) -> tuple[list[TripRecord], int]:
    conditions = []
    if chair_id is not None:
        conditions.append(TripRecord.chair_id == chair_id)
    if status is not None:
        conditions.append(TripRecord.status == status.value)
    if routine_id is not None:
        conditions.append(TripRecord.routine_id == routine_id)
    if created_from is not None:
        conditions.append(TripRecord.created_at >= created_from)
    if created_to is not None:
        conditions.append(TripRecord.created_at < created_to)
    total = session.scalar(select(func.count()).select_from(TripRecord).where(*conditions)) or 0
    trips = session.scalars(
        select(TripRecord)
        .where(*conditions)
        .order_by(TripRecord.created_at.desc(), TripRecord.id.desc())
        .limit(limit)
        .offset(offset)
    )
    return list(trips), total


def cancel_trip(session: Session, trip_id: int, runner: TripRunner) -> TripRecord:
    """Stop the chair and end the trip ``cancelled``; 409 once the trip has ended."""
    trip = get_trip(session, trip_id)
    if not trip.is_active:
        raise ConflictError(f"trip {trip_id} has already ended ({trip.status})")
    reason = "cancelled by a caregiver"
    if not runner.cancel_trip(trip_id, reason):
        # Not in the runner (it ended this instant, or was never handed over): settle it here.
        session.execute(
            update(TripRecord)
            .where(TripRecord.id == trip_id, TripRecord.status.in_(ACTIVE_TRIP_STATUSES))
            .values(status=TripStatus.CANCELLED.value, reason=reason, finished_at=utcnow(), eta_s=None)
            .execution_options(synchronize_session=False)
        )
        session.execute(
            update(ChairRecord)
            .where(ChairRecord.id == trip.chair_id, ChairRecord.status == ChairStatus.BUSY.value)
            .values(status=ChairStatus.IDLE.value)
            .execution_options(synchronize_session=False)
        )
    session.refresh(trip)
    if trip.status != TripStatus.CANCELLED:
        raise ConflictError(f"trip {trip_id} has already ended ({trip.status})")
    return trip


def telemetry(session: Session, trip_id: int, every: int) -> list[TelemetrySampleRecord]:
    get_trip(session, trip_id)
    query = select(TelemetrySampleRecord).where(TelemetrySampleRecord.trip_id == trip_id)
    if every > 1:
        query = query.where(TelemetrySampleRecord.seq % every == 0)
    return list(session.scalars(query.order_by(TelemetrySampleRecord.seq)))


def recover_interrupted_trips(session: Session) -> list[int]:
    """At start-up: trips left ``queued``/``running`` by a dead process become ``interrupted``.

    Their chairs are set ``stopped``: nobody knows what happened to the rider since, so a caregiver
    must look and release the chair. Returns the ids of the trips changed.
    """
    stale = list(session.scalars(select(TripRecord).where(TripRecord.status.in_(ACTIVE_TRIP_STATUSES))))
    now = utcnow()
    for trip in stale:
        trip.reason = f"the service stopped while the trip was {trip.status}; found at start-up"
        trip.status = TripStatus.INTERRUPTED.value
        trip.finished_at = now
        trip.eta_s = None
    chair_ids = {trip.chair_id for trip in stale}
    # A chair claimed ("busy") by a trip that never got written is stranded the same way.
    chair_ids.update(session.scalars(select(ChairRecord.id).where(ChairRecord.status == ChairStatus.BUSY.value)))
    if chair_ids:
        session.execute(
            update(ChairRecord)
            .where(ChairRecord.id.in_(chair_ids))
            .values(
                status=ChairStatus.STOPPED.value,
                status_reason="the service restarted during a trip; check the rider, then release the chair",
                updated_at=now,
            )
            .execution_options(synchronize_session=False)
        )
    session.flush()
    if stale:
        log.warning("marked %d trip(s) interrupted at start-up: %s", len(stale), [t.id for t in stale])
    return [trip.id for trip in stale]
