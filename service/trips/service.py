"""Trip logic: accept a navigation request, list and read trips, cancel, read telemetry, recover."""

from __future__ import annotations

import datetime as dt
import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from sqlalchemy import func, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from floorplans import Destination, FloorPlanError
from planner import choose_spot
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
from service.trips.schemas import NavigateRequest

if TYPE_CHECKING:
    from service.trips.runner import Runner

log = logging.getLogger(__name__)

#: Metres kept between two chairs' protective disks when deciding whether a spot or a point is taken.
SPOT_MARGIN_M = 0.05


@dataclass(frozen=True)
class Goal:
    name: str | None
    x: float
    y: float
    theta: float | None = None
    spot: int | None = None  # index into the destination's spots; None: a point, or none free yet


def parked_on(session: Session, floorplan_id: int, except_chair: int) -> list[tuple[int, float, float, float]]:
    """The chairs standing on a floor without a trip of their own: (id, x, y, r_w) where the database last
    saw them. A chair on a trip is on its way out of where it stands; the fleet waits for it to go."""
    others = session.scalars(
        select(ChairRecord).where(
            ChairRecord.floorplan_id == floorplan_id,
            ChairRecord.id != except_chair,
            ChairRecord.status != ChairStatus.BUSY.value,
        )
    )
    return [(c.id, c.pose_x, c.pose_y, c.size.protective_radius) for c in others]


def active_trips_on(session: Session, floorplan_id: int, except_chair: int) -> list[TripRecord]:
    return list(
        session.scalars(
            select(TripRecord).where(
                TripRecord.floorplan_id == floorplan_id,
                TripRecord.status.in_(ACTIVE_TRIP_STATUSES),
                TripRecord.chair_id != except_chair,
            )
        )
    )


def place_taken(session: Session, chair: ChairRecord, x: float, y: float,
                parked: list[tuple[int, float, float, float]] | None = None) -> str | None:
    """Why a chair of this size may not be sent to (x, y) now — a parked chair stands there, or another
    trip is bound for it — or None when it may."""
    radius = chair.size.protective_radius
    parked = parked_on(session, chair.floorplan_id, chair.id) if parked is None else parked
    for other_id, px, py, r in parked:
        if math.hypot(px - x, py - y) <= r + radius + SPOT_MARGIN_M:
            return f"chair {other_id} stands at ({px:.3g}, {py:.3g}), within reach of ({x:.3g}, {y:.3g})"
    for trip, r in bound_for(session, chair.floorplan_id, chair.id):
        if math.hypot(trip.goal_x - x, trip.goal_y - y) <= r + radius + SPOT_MARGIN_M:
            return (f"chair {trip.chair_id} is on its way to ({trip.goal_x:.3g}, {trip.goal_y:.3g}) (trip {trip.id}), "
                    f"within reach of ({x:.3g}, {y:.3g})")
    return None


def bound_for(session: Session, floorplan_id: int, except_chair: int) -> list[tuple[TripRecord, float]]:
    """The other active trips on a floor that have a goal, each with its chair's r_w (m): where those
    chairs will stand, each as big as it is (a plan's spots are spaced for its default chair only)."""
    rows = session.execute(
        select(TripRecord, ChairRecord)
        .join(ChairRecord, ChairRecord.id == TripRecord.chair_id)
        .where(
            TripRecord.floorplan_id == floorplan_id,
            TripRecord.status.in_(ACTIVE_TRIP_STATUSES),
            TripRecord.chair_id != except_chair,
            TripRecord.goal_pending.is_(False),
        )
    )
    return [(trip, other.size.protective_radius) for trip, other in rows]


def free_spot(session: Session, chair: ChairRecord, destination: Destination,
              parked: list[tuple[int, float, float, float]] | None = None) -> int | None:
    """The first spot of ``destination`` (in the plan's order) no parked chair stands on and no other
    trip has claimed; the spot the chair stands on already counts as free for it."""
    poses = destination.spot_poses()
    # The other trips bound somewhere on the floor (a trip still waiting for its spot has none yet).
    bound = bound_for(session, chair.floorplan_id, chair.id)
    claimed = [t.spot_index for t, _ in bound if t.destination_name == destination.name and t.spot_index is not None]
    here = [k for k, (x, y, _) in enumerate(poses) if math.hypot(x - chair.pose_x, y - chair.pose_y) <= 1e-6]
    if here and here[0] not in claimed:
        return here[0]
    parked = parked_on(session, chair.floorplan_id, chair.id) if parked is None else parked
    # Where other chairs stand and where those on trips will stand: a spot beside one is taken too when
    # the two chairs would not fit side by side (bigger chairs than the plan's spacing was checked for).
    disks = np.array([(x, y, r) for _, x, y, r in parked] + [(t.goal_x, t.goal_y, r) for t, r in bound]).reshape(-1, 3)
    return choose_spot(poses, chair.size.protective_radius, disks, claimed, margin=SPOT_MARGIN_M)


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


def waiting_text(destination: str | None, x: float, y: float, taken: str) -> str:
    """What a trip queued for its place says it waits for."""
    if destination is not None:
        return f"waiting for a free spot at {destination} ({taken})"
    return f"waiting for ({x:.3g}, {y:.3g}) to be free: {taken}"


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
    runner: Runner,
    source: TripSource = TripSource.ADHOC,
    routine_id: int | None = None,
    spot_deadline: dt.datetime | None = None,
    depart_at: dt.datetime | None = None,
) -> TripRecord:
    """Create a ``queued`` trip and hand it to the runner once committed; 409 unless the chair is idle.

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
    after_commit(session, lambda: runner.submit(trip_id, chair_id, floorplan_id))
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


def cancel_trip(session: Session, trip_id: int, runner: Runner) -> TripRecord:
    """Stop the chair and end the trip ``cancelled``; 409 once the trip has ended."""
    trip = get_trip(session, trip_id)
    if not trip.is_active:
        raise ConflictError(f"trip {trip_id} has already ended ({trip.status})")
    reason = "cancelled by a caregiver"
    driven_elsewhere = trip.owner is not None and trip.owner != runner.owner
    if runner.cancel_trip(trip_id, reason):
        pass  # driven here: stopped and ended
    elif driven_elsewhere:
        # Asked through the database; that process ends the trip (or its floor's next owner does, if it died).
        if not runner.cancel_remote_trip(trip_id, trip.floorplan_id, reason):
            raise UnavailableError(f"trip {trip_id} is driven by another service process that has not answered "
                                   "yet; try again")
    else:
        # Not taken by any process yet (or it ended this instant): settle it here.
        ended = session.execute(
            update(TripRecord)
            .where(TripRecord.id == trip_id, TripRecord.status.in_(ACTIVE_TRIP_STATUSES),
                   or_(TripRecord.owner.is_(None), TripRecord.owner == runner.owner))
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
