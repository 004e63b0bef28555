"""``GET /floorplans/{id}/live``: one floor as the dashboard draws it — every chair, the trips on the floor
(active, and the last ones that ended), every spot — in one answer, cached for a moment.

Tablets in every room poll this once a second. One combined answer instead of four requests, built at most
once per ``LIVE_CACHE_S`` however many clients ask — in the background, so that no poll waits for a build —
keeps the database and the request threads free for everything else.
"""

from __future__ import annotations

import datetime as dt
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from fastapi import APIRouter, Depends, FastAPI, Request, Response
from pydantic import BaseModel, Field
from sqlalchemy import or_, select
from sqlalchemy.orm import Session, sessionmaker

from service.chairs import service as chairs
from service.chairs.schemas import ChairRead
from service.chairs.views import to_read as chair_read
from service.errors import NotFoundError
from service.floorplans import service as floorplans
from service.floorplans.schemas import SpotState
from service.http.auth import authorize
from service.http.params import FloorPlanId
from service.trips.models import ACTIVE_TRIP_STATUSES, TripRecord
from service.trips.schemas import TripRead
from service.trips.views import to_read as trip_read

log = logging.getLogger(__name__)

router = APIRouter(prefix="/floorplans", tags=["floor plans"], dependencies=[Depends(authorize)])

#: Seconds after which an answer is rebuilt (in the background; the dashboard polls every second).
LIVE_CACHE_S = 0.25
#: An answer older than this is not served; the request builds a new one, s. A lone dashboard (one poll a
#: second) so still sees the floor as of its poll; with many polls, none waits.
LIVE_MAX_STALE_S = 0.75
#: Threads that rebuild answers in the background.
LIVE_BUILDERS = 2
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
    built_at: float = Field(description="server time this answer was built (s, monotonic): answers are shared, "
                            f"and rebuilt in the background once older than {LIVE_CACHE_S} s")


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
    """Answers by floor. A request gets the floor's last answer at once; when that is older than
    LIVE_CACHE_S, one rebuild starts in the background (at most one per floor at a time), so no request
    waits for a build except the first for a floor, or one after nobody asked for LIVE_MAX_STALE_S."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._answers: dict[int, tuple[float, bytes]] = {}
        self._building: set[int] = set()

    def get(self, floorplan_id: int, build: Callable[[], LiveFloor]) -> bytes:
        with self._lock:
            found = self._answers.get(floorplan_id)
            age = math.inf if found is None else time.monotonic() - found[0]
            refresh = LIVE_CACHE_S <= age < LIVE_MAX_STALE_S and floorplan_id not in self._building
            if refresh:
                self._building.add(floorplan_id)
        if found is not None and age < LIVE_MAX_STALE_S:
            if refresh:
                _BUILDERS.submit(self._refresh, floorplan_id, build)
            return found[1]
        body = build().model_dump_json().encode()  # first ask (a missing floor raises its 404 here)
        with self._lock:
            self._answers[floorplan_id] = (time.monotonic(), body)
        return body

    def _refresh(self, floorplan_id: int, build: Callable[[], LiveFloor]) -> None:
        try:
            body = build().model_dump_json().encode()
        except NotFoundError:
            with self._lock:  # deleted: the next request builds it itself, and answers 404
                self._answers.pop(floorplan_id, None)
            return
        except Exception as error:
            # The database busy, say: the last answer stays until LIVE_MAX_STALE_S, then a request builds it.
            log.warning("live answer for floor %s not rebuilt: %s", floorplan_id, error)
            return
        finally:
            with self._lock:
                self._building.discard(floorplan_id)
        with self._lock:
            self._answers[floorplan_id] = (time.monotonic(), body)


# Shared by every app in the process (the tests make many); each app has its own answers.
_BUILDERS = ThreadPoolExecutor(LIVE_BUILDERS, thread_name_prefix="live-builder")
_CACHES_LOCK = threading.Lock()


def _cache_of(app: FastAPI) -> _Cache:
    with _CACHES_LOCK:
        cache = getattr(app.state, "live_cache", None)
        if cache is None:
            cache = app.state.live_cache = _Cache()
        return cache


def _build(session_factory: sessionmaker[Session], floorplan_id: int) -> LiveFloor:
    with session_factory() as session:
        return live_floor(session, floorplan_id)


@router.get("/{floorplan_id}/live", response_model=LiveFloor, responses={404: {"description": "no such floor plan"}})
def get_live_floor(floorplan_id: FloorPlanId, request: Request) -> Response:
    """The floor as the dashboard draws it, in one answer: its chairs, its trips, its spots (shared by every
    client; rebuilt in the background at most every 0.25 s while clients poll it)."""
    session_factory = request.app.state.session_factory
    body = _cache_of(request.app).get(floorplan_id, lambda: _build(session_factory, floorplan_id))
    return Response(content=body, media_type="application/json")
