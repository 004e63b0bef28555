"""Floor-plan logic: store, replace and delete plans without ever leaving a chair in an impossible spot."""

from __future__ import annotations

import math
import re

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from floorplans import FloorPlan
from service.chairs.models import ChairRecord, ChairStatus
from service.errors import ConflictError, InvalidInputError, Location, NotFoundError
from service.floorplans.models import FloorPlanRecord
from service.floorplans.schemas import SpotState
from service.planning import position_clearance_problem
from service.trips.models import ACTIVE_TRIP_STATUSES, TripRecord
from service.trips.service import SPOT_MARGIN_M


def list_plans(session: Session) -> list[FloorPlanRecord]:
    return list(session.scalars(select(FloorPlanRecord).order_by(FloorPlanRecord.id)))


def get_plan(session: Session, floorplan_id: int) -> FloorPlanRecord:
    record = session.get(FloorPlanRecord, floorplan_id)
    if record is None:
        raise NotFoundError(f"floor plan {floorplan_id} not found")
    return record


def find_plan_by_name(session: Session, name: str) -> FloorPlanRecord | None:
    return session.scalar(select(FloorPlanRecord).where(FloorPlanRecord.name == name))


def _chairs_on(session: Session, floorplan_id: int) -> list[ChairRecord]:
    return list(session.scalars(select(ChairRecord).where(ChairRecord.floorplan_id == floorplan_id)))


def _largest_protective_radius(plan: FloorPlan, chairs: list[ChairRecord]) -> float:
    """r_w of the largest chair that may use the plan: its default chair and every chair registered on it."""
    radii = [chair.size.protective_radius for chair in chairs]
    if plan.chair is not None:
        radii.append(plan.chair.protective_radius)
    return max(radii, default=0.0)


def check_destinations_fit(plan: FloorPlan, protective_radius: float, location: Location) -> None:
    """422 when a chair of radius r_w could not stand on some destination of ``plan``."""
    problems = plan.clearance_problems(protective_radius)
    if problems:
        raise InvalidInputError([((*location, "destinations"), problem) for problem in problems])


def _ensure_name_free(session: Session, name: str, keep_id: int | None = None) -> None:
    existing = find_plan_by_name(session, name)
    if existing is not None and existing.id != keep_id:
        raise ConflictError(f"a floor plan named {name!r} already exists (id {existing.id})")


def create_plan(session: Session, plan: FloorPlan) -> FloorPlanRecord:
    _ensure_name_free(session, plan.name)
    check_destinations_fit(plan, _largest_protective_radius(plan, []), ("body",))
    record = FloorPlanRecord()
    record.store(plan)
    session.add(record)
    session.flush()
    return record


def replace_plan(session: Session, floorplan_id: int, plan: FloorPlan) -> FloorPlanRecord:
    record = get_plan(session, floorplan_id)
    _ensure_name_free(session, plan.name, keep_id=floorplan_id)
    chairs = _chairs_on(session, floorplan_id)
    moving = [chair.name for chair in chairs if chair.status == ChairStatus.BUSY]
    if moving:
        # A running controller holds the old obstacles; changing them under it would void its guarantee.
        raise ConflictError(f"floor plan {floorplan_id} is in use by chairs on a trip: {', '.join(moving)}")
    check_destinations_fit(plan, _largest_protective_radius(plan, chairs), ("body",))
    stranded = [
        (("body", "obstacles"), f"chair {chair.name!r} stands at {problem}")
        for chair in chairs
        if (problem := position_clearance_problem(plan, chair.size.protective_radius, chair.pose_x, chair.pose_y))
    ]
    if stranded:
        raise InvalidInputError(stranded)
    record.store(plan)
    session.flush()
    return record


def delete_plan(session: Session, floorplan_id: int) -> None:
    record = get_plan(session, floorplan_id)
    chair_count = session.scalar(
        select(func.count()).select_from(ChairRecord).where(ChairRecord.floorplan_id == floorplan_id)
    )
    if chair_count:
        raise ConflictError(f"floor plan {floorplan_id} is used by {chair_count} chair(s); move or remove them first")
    session.delete(record)
    session.flush()


_PATH_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def location_of(path: str) -> Location:
    """'obstacles[3].radius' → ('obstacles', 3, 'radius'), the shape FastAPI uses in 422 ``loc``."""
    parts: list[str | int] = []
    for name, index in _PATH_PART.findall(path):
        parts.append(int(index) if index else name)
    return tuple(parts)


def spot_states(session: Session, floorplan_id: int) -> list[SpotState]:
    """Every spot of the plan: free, occupied by a chair standing on it, or claimed by an active trip."""
    plan = get_plan(session, floorplan_id).plan()
    chairs = _chairs_on(session, floorplan_id)
    claims = {
        (trip.destination_name, trip.spot_index): trip
        for trip in session.scalars(
            select(TripRecord).where(
                TripRecord.floorplan_id == floorplan_id,
                TripRecord.status.in_(ACTIVE_TRIP_STATUSES),
                TripRecord.spot_index.is_not(None),
            )
        )
    }
    where = [(c, c.pose_x, c.pose_y, 2 * c.size.protective_radius + SPOT_MARGIN_M) for c in chairs]
    states = []
    for destination in plan.destinations:
        for index, (x, y, theta) in enumerate(destination.spot_poses()):
            trip = claims.get((destination.name, index))
            if trip is not None and trip.goal_pending:
                trip = None
            standing = next((c for c, cx, cy, reach in where if math.hypot(cx - x, cy - y) <= reach), None)
            if trip is not None:
                state, chair_id, trip_id = "claimed", trip.chair_id, trip.id
                if standing is not None and standing.id == trip.chair_id:
                    state = "occupied"
            elif standing is not None:
                state, chair_id, trip_id = "occupied", standing.id, None
            else:
                state, chair_id, trip_id = "free", None, None
            states.append(SpotState(destination=destination.name, index=index, x=x, y=y, theta=theta, state=state,
                                    chair_id=chair_id, trip_id=trip_id))
    return states
