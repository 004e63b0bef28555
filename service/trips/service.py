"""Trip logic: accept a navigation request, list and read trips, cancel, read telemetry, recover."""

from __future__ import annotations

import datetime as dt
import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sqlalchemy import func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from floorplans import Destination, FloorPlanError
from service.chairs.models import ChairRecord, ChairStatus
from service.cluster import leases
from service.db import after_commit, utcnow
from service.errors import ConflictError, InvalidInputError, NotFoundError, UnavailableError
from service.events import log as events
from service.floorplans.locks import lock_floor
from service.floorplans.models import FloorPlanRecord
from service.planning import outside_floor_problem, position_clearance_problem
from service.trips.models import (
    ACTIVE_TRIP_STATUSES,
    TelemetrySampleRecord,
    TripRecord,
    TripSource,
    TripStatus,
)
from service.trips.places import active_trips_on, free_spot, place_taken, waiting_text
from service.trips.schemas import NavigateRequest

if TYPE_CHECKING:
    from service.control.client import ControlPlane

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class Goal:
    name: str | None
    x: float
    y: float
    theta: float | None = None
    spot: int | None = None  # index into the destination's spots; None: a point, or none free yet


def _check_target(session: Session, chair: ChairRecord, request: NavigateRequest) -> Destination | None:
    """The destination asked for (None: a point), once the target is known to be one the chair could be sent
    to at all — a destination of its floor plan, or a point inside the plan where a chair of its size can
    stand; 422 naming the field otherwise. Whether the place is free now is ``_resolve_goal``'s business."""
    plan_record = session.get(FloorPlanRecord, chair.floorplan_id)
    assert plan_record is not None  # foreign key
    plan = plan_record.plan()
    if request.destination is not None:
        try:
            return plan.destination(request.destination)
        except FloorPlanError as error:
            raise InvalidInputError.at(("body", "destination"), str(error)) from None
    assert request.x is not None and request.y is not None
    outside = outside_floor_problem(plan, request.x, request.y)
    if outside:
        raise InvalidInputError.at(("body", outside[0]), outside[1])
    problem = position_clearance_problem(plan, chair.size.protective_radius, request.x, request.y)
    if problem:
        raise InvalidInputError.at(("body", "x"), f"the chair cannot stand at the target: {problem}")
    return None


def _resolve_goal(session: Session, chair: ChairRecord, request: NavigateRequest,
                  destination: Destination | None) -> tuple[Goal, str | None]:
    """Where the chair goes: a free spot of ``destination``, or the point asked for; and, when that place
    is taken (every spot, or the point), why — 409 for the caller unless the request says ``wait``."""
    if destination is not None:
        poses = destination.spot_poses()
        spot = free_spot(session, chair, destination)
        if spot is None:
            pending = sum(1 for t in active_trips_on(session, chair.floorplan_id, chair.id)
                          if t.destination_name == destination.name and t.goal_pending)
            queue = f"; {pending} trip(s) already waiting for one" if pending else ""
            why = f"all {len(poses)} spot{'s' if len(poses) != 1 else ''} at {destination.name} are taken{queue}"
            x, y, theta = poses[0]
            return Goal(destination.name, x, y, theta, None), why
        x, y, theta = poses[spot]
        return Goal(destination.name, x, y, theta, spot), None
    assert request.x is not None and request.y is not None
    return Goal(None, request.x, request.y, request.theta, None), place_taken(session, chair, request.x, request.y)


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
    control_plane: ControlPlane,
    source: TripSource = TripSource.ADHOC,
    routine_id: int | None = None,
    spot_deadline: dt.datetime | None = None,
    depart_at: dt.datetime | None = None,
) -> TripRecord:
    """Create a ``queued`` trip and hand it to the control plane once committed; 409 unless the chair is idle.

    The request is judged before the chair's state: a target that could never be reached (an unknown
    destination, a point off the plan or inside an obstacle) is 422 whether or not the chair is free now, so
    a caller is not told to wait for a chair when the request itself must change.

    ``spot_deadline``: how long a trip with ``wait`` may queue for a spot (routines: their grace period;
    otherwise TRAFFIC_WAIT_S). ``depart_at``: the chair does not move before then (a routine made ahead
    of its departure, so that its pre-flight is done in time).
    """
    chair = session.get(ChairRecord, request.chair_id)
    if chair is None:
        raise NotFoundError(f"chair {request.chair_id} not found")
    destination = _check_target(session, chair, request)
    if chair.status != ChairStatus.IDLE:
        raise ConflictError(_why_not_idle(session, chair))
    # Whether the place is free and the trip that takes it are one step: two chairs sent to one point at once
    # cannot both find it free (a named spot has its unique index too). Other floors are not held up.
    lock_floor(session, chair.floorplan_id)
    goal, taken = _resolve_goal(session, chair, request, destination)
    if taken and not request.wait:
        raise ConflictError(f"{taken}; send \"wait\": true to queue until it is free")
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
        floorplan_id=chair.floorplan_id,
        destination_name=goal.name,
        goal_x=goal.x,
        goal_y=goal.y,
        goal_theta=goal.theta,
        spot_index=goal.spot,
        wait_for_spot=bool(request.wait),
        spot_deadline=spot_deadline,
        goal_pending=taken is not None,
        depart_at=depart_at,
        waiting_for=None if taken is None else waiting_text(goal.name, goal.x, goal.y, taken),
        status=TripStatus.QUEUED.value,
        source=source.value,
        routine_id=routine_id,
    )
    session.add(trip)
    try:
        session.flush()
    except IntegrityError:
        # Another request claimed the same spot between our read and this write (the unique index).
        raise ConflictError(f"the spot at {goal.name} was just taken by another trip; try again") from None
    trip_id, chair_id, floorplan_id = trip.id, chair.id, chair.floorplan_id
    events.trips_changed(session, [trip_id])
    events.chairs_changed(session, [chair_id])
    leases.notify(session, f"trip {floorplan_id}")  # the floor's owner, if another process (PostgreSQL)
    after_commit(session, lambda: control_plane.submit(trip_id, chair_id, floorplan_id))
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


def cancel_trip(session: Session, trip_id: int, control_plane: ControlPlane) -> TripRecord:
    """Stop the chair and end the trip ``cancelled``; 409 once the trip has ended."""
    trip = get_trip(session, trip_id)
    if not trip.is_active:
        raise ConflictError(f"trip {trip_id} has already ended ({trip.status})")
    reason = "cancelled by a caregiver"
    driven_elsewhere = trip.owner is not None and trip.owner != control_plane.owner
    if control_plane.cancel_trip(trip_id, reason):
        pass  # driven here: stopped and ended
    elif driven_elsewhere and trip.floorplan_id is not None:
        # Asked through the database; that process ends the trip (or its floor's next owner does, if it died).
        if not control_plane.cancel_remote_trip(trip_id, trip.floorplan_id, reason):
            raise UnavailableError(f"trip {trip_id} is driven by another service process that has not answered "
                                   "yet; try again")
    else:
        # Not taken by any process yet (or it ended this instant): settle it here.
        ended = session.execute(
            update(TripRecord)
            .where(TripRecord.id == trip_id, TripRecord.status.in_(ACTIVE_TRIP_STATUSES),
                   or_(TripRecord.owner.is_(None), TripRecord.owner == control_plane.owner))
            .values(status=TripStatus.CANCELLED.value, reason=reason, finished_at=utcnow(), eta_s=None)
            .execution_options(synchronize_session=False)
        )
        freed = session.execute(
            update(ChairRecord)
            .where(ChairRecord.id == trip.chair_id, ChairRecord.status == ChairStatus.BUSY.value)
            .values(status=ChairStatus.IDLE.value)
            .execution_options(synchronize_session=False)
        )
        if ended.rowcount:  # type: ignore[attr-defined]
            events.trips_changed(session, [trip_id])
        if freed.rowcount:  # type: ignore[attr-defined]
            events.chairs_changed(session, [trip.chair_id])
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
