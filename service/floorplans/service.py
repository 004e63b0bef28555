"""Floor-plan logic: store, replace and delete plans without ever leaving a chair in an impossible spot."""

from __future__ import annotations

import datetime as dt
import math
import re

from sqlalchemy import func, or_, select
from sqlalchemy.orm import Session

from floorplans import FloorPlan, FloorPlanError
from floorplans.planning import parking_problems, plan_chair
from service.chairs.models import ChairRecord, ChairStatus
from service.errors import ConflictError, InvalidInputError, Location, NotFoundError
from service.floorplans.locks import lock_floor
from service.floorplans.models import FloorPlanRecord, prepare
from service.floorplans.schemas import FloorPlanSummary, SpotState
from service.lru import LruCache
from service.planning import position_clearance_problem
from service.routines.models import OPEN_OCCURRENCE_STATUSES, OccurrenceRecord, RoutineRecord
from service.trips.models import ACTIVE_TRIP_STATUSES, TripRecord
from service.trips.places import SPOT_MARGIN_M

#: Largest page of GET /floorplans, and its default.
MAX_PLAN_PAGE = 500
DEFAULT_PLAN_PAGE = 100
#: Summaries of stored plans by (id, updated_at) — a plan's version, since every replace moves updated_at: listing
#: plans parses only those not seen in this version (the dashboard lists them every few seconds, and parsing a
#: large plan takes seconds). Two full pages are kept.
_summaries: LruCache[tuple[int, dt.datetime], FloorPlanSummary] = LruCache(2 * MAX_PLAN_PAGE)


def summary_of(record: FloorPlanRecord) -> FloorPlanSummary:
    plan = record.plan()
    return FloorPlanSummary(id=record.id, name=plan.name, units=plan.units, obstacle_count=len(plan.obstacles),
                            destinations=plan.destination_names, warnings=record.warnings(),
                            updated_at=record.updated_at)


def list_plan_summaries(session: Session, *, limit: int, offset: int) -> tuple[list[FloorPlanSummary], int]:
    """One page of plan summaries, oldest first, and how many plans there are. Only the ids and versions are
    read for the page; a plan's document is read and parsed only when its version has no summary yet."""
    total = session.scalar(select(func.count()).select_from(FloorPlanRecord)) or 0
    page = session.execute(
        select(FloorPlanRecord.id, FloorPlanRecord.updated_at).order_by(FloorPlanRecord.id).limit(limit).offset(offset)
    ).all()
    found = {(plan_id, updated): _summaries.get((plan_id, updated)) for plan_id, updated in page}
    missing = [plan_id for (plan_id, _), summary in found.items() if summary is None]
    if missing:
        for record in session.scalars(select(FloorPlanRecord).where(FloorPlanRecord.id.in_(missing))):
            summary = summary_of(record)
            _summaries.put((record.id, record.updated_at), summary)
            found[(record.id, record.updated_at)] = summary
    # A plan replaced between the two reads is listed as it is now.
    by_id = {key[0]: summary for key, summary in found.items() if summary is not None}
    return [by_id[plan_id] for plan_id, _ in page if plan_id in by_id], total


def get_plan(session: Session, floorplan_id: int) -> FloorPlanRecord:
    record = session.get(FloorPlanRecord, floorplan_id)
    if record is None:
        raise NotFoundError(f"floor plan {floorplan_id} not found")
    return record


def find_plan_by_name(session: Session, name: str) -> FloorPlanRecord | None:
    return session.scalar(select(FloorPlanRecord).where(FloorPlanRecord.name == name))


def _chairs_on(session: Session, floorplan_id: int, *, fresh: bool = False) -> list[ChairRecord]:
    """The chairs registered on the floor, by id; ``fresh``: as the database has them now, also those this
    session read before (a read in the same session otherwise keeps the values it first loaded)."""
    query = select(ChairRecord).where(ChairRecord.floorplan_id == floorplan_id).order_by(ChairRecord.id)
    if fresh:
        query = query.execution_options(populate_existing=True)
    return list(session.scalars(query))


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


def check_spots_parkable(plan: FloorPlan, chairs: list[ChairRecord], location: Location) -> None:
    """422 naming every spot that the plan's chair or a chair on the floor could not end on facing its heading."""
    sizes = [chair.size.geometry() for chair in chairs]
    own = plan_chair(plan)
    if own is not None:
        sizes.insert(0, own)
    problems = parking_problems(plan, sizes)
    if problems:
        raise InvalidInputError([((*location, *location_of(path)), problem) for path, problem in problems])


def _ensure_name_free(session: Session, name: str, keep_id: int | None = None) -> None:
    existing = find_plan_by_name(session, name)
    if existing is not None and existing.id != keep_id:
        raise ConflictError(f"a floor plan named {name!r} already exists (id {existing.id})")


def create_plan(session: Session, plan: FloorPlan) -> FloorPlanRecord:
    _ensure_name_free(session, plan.name)
    check_destinations_fit(plan, _largest_protective_radius(plan, []), ("body",))
    check_spots_parkable(plan, [], ("body",))
    record = FloorPlanRecord()
    record.store(plan)
    session.add(record)
    session.flush()
    return record


def _replacement_problems(plan: FloorPlan, chairs: list[ChairRecord]) -> None:
    """422 when a chair on the floor would not fit some destination of ``plan``, or would stand in one of its
    obstacles."""
    check_destinations_fit(plan, _largest_protective_radius(plan, chairs), ("body",))
    check_spots_parkable(plan, chairs, ("body",))
    stranded = [
        (("body", "obstacles"), f"chair {chair.name!r} stands at {problem}")
        for chair in chairs
        if (problem := position_clearance_problem(plan, chair.size.protective_radius, chair.pose_x, chair.pose_y))
    ]
    if stranded:
        raise InvalidInputError(stranded)


def _chair_places(chairs: list[ChairRecord]) -> list[tuple[int, str, float, float, float]]:
    """What the replacement checks read of the floor's chairs: id, status, where each stands and how big."""
    return [(c.id, c.status, c.pose_x, c.pose_y, c.size.protective_radius) for c in chairs]


def _routines_needing(session: Session, floorplan_id: int, plan: FloorPlan) -> dict[str, list[RoutineRecord]]:
    """The enabled routines of the floor's chairs that still have an occurrence to run (one to come, or one
    due and not settled) and go to a destination ``plan`` does not have, by that destination."""
    open_occurrence = (
        select(OccurrenceRecord.id)
        .where(OccurrenceRecord.routine_id == RoutineRecord.id, OccurrenceRecord.status.in_(OPEN_OCCURRENCE_STATUSES))
        .exists()
    )
    routines = session.scalars(
        select(RoutineRecord)
        .join(ChairRecord, ChairRecord.id == RoutineRecord.chair_id)
        .where(
            ChairRecord.floorplan_id == floorplan_id,
            RoutineRecord.enabled.is_(True),
            RoutineRecord.deleted_at.is_(None),
            or_(RoutineRecord.next_planned_at.is_not(None), open_occurrence),
        )
        .order_by(RoutineRecord.id)
    )
    missing: dict[str, list[RoutineRecord]] = {}
    for routine in routines:
        try:
            plan.destination(routine.destination)  # as trips find it: case and surrounding blanks ignored
        except FloorPlanError:
            missing.setdefault(routine.destination, []).append(routine)
    return missing


#: Routines named per destination in that refusal (the rest are counted).
NAMED_ROUTINES = 10


def _check_routines_keep_destinations(session: Session, floorplan_id: int, plan: FloorPlan) -> None:
    """409 when ``plan`` drops (or renames) a destination that enabled routines are still to go to: every one
    of their trips would fail "unknown destination" when it came due."""
    missing = _routines_needing(session, floorplan_id, plan)
    if not missing:
        return
    parts = []
    for destination, routines in missing.items():
        named = ", ".join(f"{r.id} {r.label!r} of chair {r.chair_id}" if r.label else f"{r.id} of chair {r.chair_id}"
                          for r in routines[:NAMED_ROUTINES])
        if len(routines) > NAMED_ROUTINES:
            named += f" and {len(routines) - NAMED_ROUTINES} more"
        parts.append(f"{destination!r} (routine{'s' if len(routines) > 1 else ''} {named})")
    raise ConflictError(
        f"floor plan {floorplan_id}: enabled routines go to destinations the new plan does not have: "
        f"{'; '.join(parts)}. Keep those destinations (a renamed one counts as removed), or change, disable or "
        "delete the routines first"
    )


def replace_plan(session: Session, floorplan_id: int, plan: FloorPlan) -> FloorPlanRecord:
    record = get_plan(session, floorplan_id)
    _ensure_name_free(session, plan.name, keep_id=floorplan_id)
    chairs = _chairs_on(session, floorplan_id)
    # The slow checks first, before the floor is locked (on SQLite that lock is the whole database's).
    _check_not_moving(floorplan_id, chairs)
    _replacement_problems(plan, chairs)
    document = prepare(plan)
    # Then the floor is held, and what the checks read is read again: a chair registered (or one whose state
    # changed) meanwhile is checked against the new plan too, before the plan is written.
    lock_floor(session, floorplan_id)
    now = _chairs_on(session, floorplan_id, fresh=True)
    if _chair_places(now) != _chair_places(chairs):
        _check_not_moving(floorplan_id, now)
        _replacement_problems(plan, now)
    _check_routines_keep_destinations(session, floorplan_id, plan)
    record.store(plan, document)
    session.flush()
    return record


def _check_not_moving(floorplan_id: int, chairs: list[ChairRecord]) -> None:
    moving = [chair.name for chair in chairs if chair.status == ChairStatus.BUSY]
    if moving:
        # A running controller holds the old obstacles; changing them under it would void its guarantee.
        raise ConflictError(f"floor plan {floorplan_id} is in use by chairs on a trip: {', '.join(moving)}")


def delete_plan(session: Session, floorplan_id: int) -> None:
    record = get_plan(session, floorplan_id)
    lock_floor(session, floorplan_id)  # no chair registered on it between the count and the delete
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
