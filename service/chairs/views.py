"""HTTP routes of chairs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Depends, status
from sqlalchemy.orm import Session

from service.auth import authorize
from service.chairs import service
from service.chairs.models import ChairRecord, ChairStatus
from service.chairs.schemas import ChairCreate, ChairRead, Pose, StopRequest
from service.deps import ReadSessionDep, RunnerDep, SessionDep

router = APIRouter(prefix="/chairs", tags=["chairs"], dependencies=[Depends(authorize)])

_CHAIR_ID_DOC = {404: {"description": "no chair with this id"}}


def to_read(chair: ChairRecord, current_trip_id: int | None) -> ChairRead:
    return ChairRead(
        id=chair.id,
        name=chair.name,
        floorplan_id=chair.floorplan_id,
        driver=chair.driver,
        profile=service.profile_of(chair),
        protective_radius=chair.size.protective_radius,
        pose=Pose(x=chair.pose_x, y=chair.pose_y, theta=chair.pose_theta),
        status=ChairStatus(chair.status),
        status_reason=chair.status_reason,
        current_trip_id=current_trip_id,
        created_at=chair.created_at,
        updated_at=chair.updated_at,
    )


def _read_one(session: Session, chair: ChairRecord) -> ChairRead:
    return to_read(chair, service.current_trip_ids(session, [chair.id]).get(chair.id))


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=ChairRead,
    responses={409: {"description": "a chair with this name exists"}},
)
def create_chair(data: ChairCreate, session: SessionDep, runner: RunnerDep) -> ChairRead:
    """Register a chair on a floor plan; it must fit every destination and stand clear at `pose`, also of
    every other chair on the floor."""
    return to_read(service.create_chair(session, data, runner), None)


@router.get("", response_model=list[ChairRead])
async def list_chairs(session: ReadSessionDep) -> list[ChairRead]:
    chairs = service.list_chairs(session)
    trips = service.current_trip_ids(session, [chair.id for chair in chairs])
    return [to_read(chair, trips.get(chair.id)) for chair in chairs]


@router.get("/{chair_id}", response_model=ChairRead, responses=_CHAIR_ID_DOC)
async def get_chair(chair_id: int, session: ReadSessionDep) -> ChairRead:
    return _read_one(session, service.get_chair(session, chair_id))


@router.post("/{chair_id}/stop", response_model=ChairRead, responses=_CHAIR_ID_DOC)
def emergency_stop(
    chair_id: int,
    session: SessionDep,
    runner: RunnerDep,
    request: Annotated[StopRequest | None, Body()] = None,
) -> ChairRead:
    """Emergency stop: the wheels stop at once, the trip (if any) ends `cancelled` with the reason, and the
    chair stays `stopped` until `POST /chairs/{id}/release`. Always allowed, also when already stopped."""
    reason = request.reason if request else None
    return _read_one(session, service.emergency_stop(session, chair_id, runner, reason))


@router.post(
    "/{chair_id}/release",
    response_model=ChairRead,
    responses={**_CHAIR_ID_DOC, 409: {"description": "the chair is not stopped, or its driver is unhealthy"}},
)
def release(chair_id: int, session: SessionDep, runner: RunnerDep) -> ChairRead:
    """Make a stopped chair `idle` again (after a person checked it and its rider)."""
    return _read_one(session, service.release(session, chair_id, runner))
