"""``GET /floorplans/{id}/live``: one floor as the dashboard draws it — every chair, the trips on the floor
(active, and the last ones that ended), every spot — in one answer, cached for a moment.

Tablets in every room poll this once a second. One combined answer instead of four requests, built at most
once per ``LIVE_CACHE_S`` however many clients ask, keeps that load off the process that also drives the
chairs (its request threads share one GIL with the control plane).
"""

from __future__ import annotations

import datetime as dt
import threading
import time
from collections.abc import Callable

from fastapi import APIRouter, Depends, Response
from pydantic import BaseModel, Field
from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from service.auth import authorize
from service.chairs import service as chairs
from service.chairs.schemas import ChairRead
from service.chairs.views import to_read as chair_read
from service.deps import ReadSessionDep
from service.floorplans import service as floorplans
from service.floorplans.schemas import SpotState
from service.params import FloorPlanId
from service.trips.models import ACTIVE_TRIP_STATUSES, TripRecord
from service.trips.schemas import TripRead
from service.trips.views import to_read as trip_read

router = APIRouter(prefix="/floorplans", tags=["floor plans"], dependencies=[Depends(authorize)])

#: Seconds one built answer is served for (the dashboard polls every second).
LIVE_CACHE_S = 0.25
#: Finished trips on the floor included, newest first.
RECENT_TRIPS = 20


class LiveFloor(BaseModel):
    floorplan_id: int = Field(description="floor plan id")
    plan_updated_at: dt.datetime = Field(description="when the plan was last replaced (UTC): fetch it again when "
                                         "this changes")
    chairs: list[ChairRead] = Field(description="every chair on the floor")
    trips: list[TripRead] = Field(description=f"the floor's queued and running trips, then the last {RECENT_TRIPS} "
                                  "that ended, newest first")
    spots: list[SpotState] = Field(description="every spot of every destination and whether it is taken")
    built_at: float = Field(description="server time this answer was built (s, monotonic): answers are shared "
                            f"for up to {LIVE_CACHE_S} s")


def live_floor(session: Session, floorplan_id: int) -> LiveFloor:
    record = floorplans.get_plan(session, floorplan_id)  # 404 first
    on_floor = [c for c in chairs.list_chairs(session) if c.floorplan_id == floorplan_id]
    current = chairs.current_trip_ids(session, [c.id for c in on_floor])
    recent = session.scalars(
        select(TripRecord)
        .where(TripRecord.floorplan_id == floorplan_id,
               or_(TripRecord.status.in_(ACTIVE_TRIP_STATUSES), TripRecord.id.in_(
                   select(TripRecord.id).where(TripRecord.floorplan_id == floorplan_id)
                   .order_by(TripRecord.id.desc()).limit(RECENT_TRIPS).scalar_subquery())))
        .order_by(TripRecord.id.desc())
    )
    return LiveFloor(
        floorplan_id=floorplan_id,
        plan_updated_at=record.updated_at,
        chairs=[chair_read(c, current.get(c.id)) for c in on_floor],
        trips=[trip_read(t) for t in recent],
        spots=floorplans.spot_states(session, floorplan_id),
        built_at=time.monotonic(),
    )


class _Cache:
    """Answers by floor, rebuilt at most every LIVE_CACHE_S. While one request rebuilds an answer, the
    others get the previous one (at most a few hundred milliseconds old) instead of waiting for it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._answers: dict[int, tuple[float, bytes]] = {}
        self._building: set[int] = set()

    def get(self, floorplan_id: int, build: Callable[[], LiveFloor]) -> bytes:
        with self._lock:
            found = self._answers.get(floorplan_id)
            fresh = found is not None and time.monotonic() - found[0] < LIVE_CACHE_S
            if fresh or (found is not None and floorplan_id in self._building):
                return found[1]  # type: ignore[index]
            self._building.add(floorplan_id)
        try:
            body = build().model_dump_json().encode()
            with self._lock:
                self._answers[floorplan_id] = (time.monotonic(), body)
            return body
        finally:
            with self._lock:
                self._building.discard(floorplan_id)


_CACHE = _Cache()


@router.get("/{floorplan_id}/live", response_model=LiveFloor, responses={404: {"description": "no such floor plan"}})
def get_live_floor(floorplan_id: FloorPlanId, session: ReadSessionDep) -> Response:
    """The floor as the dashboard draws it, in one answer: its chairs, its trips, its spots (shared by every
    client for up to 0.25 s)."""
    return Response(content=_CACHE.get(floorplan_id, lambda: live_floor(session, floorplan_id)),
                    media_type="application/json")
