"""HTTP routes of floor plans (thin: parse, call the service, shape the answer)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Response, status

from floorplans.limits import MAX_ID
from service.floorplans import service
from service.floorplans.models import FloorPlanRecord
from service.floorplans.schemas import DestinationList, FloorPlanRead, FloorPlanSummary, FloorPlanWrite, SpotList
from service.http.auth import authorize
from service.http.deps import ReadSessionDep, SessionDep
from service.http.params import FloorPlanId
from service.http.responses import model_json

router = APIRouter(prefix="/floorplans", tags=["floor plans"], dependencies=[Depends(authorize)])

_PLAN_ID_DOC: dict[int | str, dict[str, Any]] = {404: {"description": "no floor plan with this id"}}


def to_read(record: FloorPlanRecord) -> FloorPlanRead:
    # Built from the plan as validated, not validated again: a POST or PUT answers inside its write transaction
    # (SQLite's write lock held), and validating the largest plan the limits allow takes about a second.
    plan = record.plan()
    return FloorPlanRead.model_construct(
        **dict(plan), id=record.id, warnings=record.warnings(), created_at=record.created_at,
        updated_at=record.updated_at,
    )


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=FloorPlanRead,
    responses={409: {"description": "a plan with this name exists"}},
)
def create_floorplan(plan: FloorPlanWrite, session: SessionDep) -> FloorPlanRead:
    """Store a floor plan (the floor-plan JSON format); answers the plan with its new `id`."""
    return to_read(service.create_plan(session, plan))


#: The response header with the number of stored plans (the body is one page of them).
TOTAL_HEADER = "X-Total-Count"


@router.get(
    "",
    response_model=list[FloorPlanSummary],
    responses={200: {"description": "one page of plans, oldest first", "headers": {TOTAL_HEADER: {
        "description": "number of stored floor plans (all pages)", "schema": {"type": "integer"}}}}},
)
def list_floorplans(
    session: ReadSessionDep,
    response: Response,
    limit: Annotated[int, Query(ge=1, le=service.MAX_PLAN_PAGE, description="page size")] = service.DEFAULT_PLAN_PAGE,
    offset: Annotated[int, Query(ge=0, le=MAX_ID, description="plans to skip")] = 0,
) -> list[FloorPlanSummary]:
    """Stored floor plans, oldest first, a page at a time (`limit`/`offset`, as `GET /trips`); the
    `X-Total-Count` header says how many there are in all. The body stays a plain list."""
    summaries, total = service.list_plan_summaries(session, limit=limit, offset=offset)
    response.headers[TOTAL_HEADER] = str(total)
    return summaries


@router.get("/{floorplan_id}", response_model=FloorPlanRead, responses=_PLAN_ID_DOC)
def get_floorplan(floorplan_id: FloorPlanId, session: SessionDep) -> FloorPlanRead:
    return to_read(service.get_plan(session, floorplan_id))


@router.get("/{floorplan_id}/destinations", response_model=DestinationList, responses=_PLAN_ID_DOC)
def list_destinations(floorplan_id: FloorPlanId, session: SessionDep) -> DestinationList:
    """The named points chairs on this floor can be sent to (`POST /navigate` with `destination`)."""
    plan = service.get_plan(session, floorplan_id).plan()
    return DestinationList(floorplan_id=floorplan_id, destinations=list(plan.destinations))


@router.get("/{floorplan_id}/spots", response_model=SpotList, responses=_PLAN_ID_DOC)
def list_spots(floorplan_id: FloorPlanId, session: ReadSessionDep) -> Response:
    """Every parking spot of every destination and whether it is free, occupied by a chair standing on it,
    or claimed by a trip on its way there (a destination without spots has its own point as its one spot)."""
    return model_json(SpotList(floorplan_id=floorplan_id, spots=service.spot_states(session, floorplan_id)))


@router.put(
    "/{floorplan_id}",
    response_model=FloorPlanRead,
    responses={**_PLAN_ID_DOC, 409: {"description": "name taken, a chair on this plan is on a trip, or the new "
                                     "plan drops a destination that enabled routines go to (they are named)"}},
)
def replace_floorplan(floorplan_id: FloorPlanId, plan: FloorPlanWrite, session: SessionDep) -> FloorPlanRead:
    """Replace the whole plan; refused while a chair on it is moving, when a chair would be stranded, and
    (409, naming them) when enabled routines go to a destination the new plan no longer has — keep it, or
    change, disable or delete those routines first. A destination's name is matched as trips match it
    (case and surrounding blanks ignored), so a rename counts as a removal."""
    return to_read(service.replace_plan(session, floorplan_id, plan))


@router.delete(
    "/{floorplan_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses={**_PLAN_ID_DOC, 409: {"description": "a chair uses this plan"}},
)
def delete_floorplan(floorplan_id: FloorPlanId, session: SessionDep) -> Response:
    service.delete_plan(session, floorplan_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
