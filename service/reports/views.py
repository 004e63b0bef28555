"""``GET /trips/{id}/report.svg`` and ``.png``: the paper's Figs 7–10 for one stored trip.

The figure is the planner's own (``planner.plot.plot_run``), fed with the trip's telemetry samples, its
chair's profile and its floor plan's obstacles and walls; nothing here draws. matplotlib is slow (a
care-home plan with hundreds of disks takes one to three seconds) and holds the GIL while it works, which
would make the control ticks of running trips late. So the database read runs in the thread pool and the
drawing in a separate renderer process (one, started on the first report, reports queue for it), and
reports of finished trips are kept in a small cache.
"""

from __future__ import annotations

import asyncio
import math
import multiprocessing
import os
import threading
from collections import OrderedDict
from collections.abc import Hashable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select
from sqlalchemy.orm import Session

from floorplans.planning import plan_gains, plan_scene
from planner import Trace
from planner.plot import PlottingUnavailable
from service.auth import authorize
from service.chairs.models import ChairRecord
from service.deps import SessionDep
from service.floorplans.models import FloorPlanRecord
from service.params import TripId
from service.reports.render import (
    UNAVAILABLE,
    ImageFormat,
    ReportInputs,
    plotting_available,
    render,
    watch_parent,
)
from service.trips import service as trips_service
from service.trips.models import TelemetrySampleRecord

# Read-only: the trips router's dependency, so viewers may read reports and unknown keys get 401.
router = APIRouter(prefix="/trips", tags=["reports"], dependencies=[Depends(authorize)])

MEDIA_TYPES: dict[ImageFormat, str] = {"svg": "image/svg+xml", "png": "image/png"}
# More samples than this are down-sampled (one of every n ticks, the last always kept) before drawing.
MAX_POINTS = 5000
CACHE_ENTRIES = 16

_TRIP_REPORT_DOC: dict[int | str, dict[str, object]] = {
    404: {"description": "no trip with this id"},
    501: {"description": "matplotlib is not installed on the server"},
    503: {"description": "the report renderer process stopped; try again"},
}


def load_inputs(session: Session, trip_id: int) -> ReportInputs:
    """The trip, its chair, its floor plan and its telemetry (down-sampled to ``MAX_POINTS``); 404 unknown.

    The obstacles are those of the chair's floor plan as stored now (a plan replaced after the trip
    draws the new plan).
    """
    trip = trips_service.get_trip(session, trip_id)  # NotFoundError → 404
    chair = session.get(ChairRecord, trip.chair_id)
    assert chair is not None  # foreign key
    plan_record = session.get(FloorPlanRecord, chair.floorplan_id)
    assert plan_record is not None  # foreign key
    plan = plan_record.plan()

    every = max(1, math.ceil(trip.ticks / MAX_POINTS))
    rows = trips_service.telemetry(session, trip_id, every)
    last = session.scalars(
        select(TelemetrySampleRecord)
        .where(TelemetrySampleRecord.trip_id == trip_id)
        .order_by(TelemetrySampleRecord.seq.desc())
        .limit(1)
    ).first()
    if last is not None and (not rows or rows[-1].seq != last.seq):
        rows.append(last)  # the path ends where the chair ended

    destination = trip.destination_name or f"({trip.goal_x:g}, {trip.goal_y:g})"
    return ReportInputs(
        trip_id=trip.id,
        title=f"Trip {trip.id}: {chair.name} to {destination} — {trip.status}",
        trace=_trace(rows),
        scene=plan_scene(plan, plan_gains(plan)),
        chair=chair.size.geometry(),
        goal=(trip.goal_x, trip.goal_y),
        finished=not trip.is_active,
        version=(trip.status, len(rows), last.seq if last else None, plan_record.updated_at, chair.updated_at),
    )


def _trace(rows: list[TelemetrySampleRecord]) -> Trace:
    def column(name: str) -> np.ndarray:
        return np.fromiter((getattr(row, name) for row in rows), dtype=np.float64, count=len(rows))

    return Trace(
        t=column("t"),
        x=column("x"),
        y=column("y"),
        theta=column("theta"),
        v_right=column("v_right"),
        v_left=column("v_left"),
        L=column("lyapunov"),
        L_dot=column("lyapunov_rate"),
        waypoint=np.zeros(len(rows), dtype=np.int64),  # the service does not store route waypoints
    )


class _ReportCache:
    """The last few reports of finished trips (they no longer change), keyed by trip, format and version.

    Only touched from the event loop, so it needs no lock.
    """

    def __init__(self, entries: int) -> None:
        self.entries = entries
        self._items: OrderedDict[Hashable, bytes] = OrderedDict()

    def get(self, key: Hashable) -> bytes | None:
        body = self._items.get(key)
        if body is not None:
            self._items.move_to_end(key)
        return body

    def put(self, key: Hashable, body: bytes) -> None:
        self._items[key] = body
        self._items.move_to_end(key)
        while len(self._items) > self.entries:
            self._items.popitem(last=False)


_renderer: ProcessPoolExecutor | None = None
_renderer_lock = threading.Lock()


def _renderer_pool() -> ProcessPoolExecutor:
    """The renderer process (spawned, not forked: this process runs threads), shared by every app."""
    global _renderer
    with _renderer_lock:
        if _renderer is None:
            _renderer = ProcessPoolExecutor(
                max_workers=1,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=watch_parent,
                initargs=(os.getpid(),),
            )
        return _renderer


def _discard_renderer(pool: ProcessPoolExecutor) -> None:
    global _renderer
    with _renderer_lock:
        if _renderer is pool:
            _renderer = None
    pool.shutdown(wait=False, cancel_futures=True)


def _cache(request: Request) -> _ReportCache:
    state = request.app.state
    if getattr(state, "report_cache", None) is None:
        state.report_cache = _ReportCache(CACHE_ENTRIES)
    return state.report_cache


async def _report(request: Request, session: Session, trip_id: int, image_format: ImageFormat) -> Response:
    inputs = await run_in_threadpool(load_inputs, session, trip_id)  # 404 for an unknown trip
    if not plotting_available():
        raise HTTPException(status_code=status.HTTP_501_NOT_IMPLEMENTED, detail=UNAVAILABLE)
    cache = _cache(request)
    key = (inputs.trip_id, image_format, inputs.version)
    body = cache.get(key) if inputs.finished else None
    if body is None:
        pool = _renderer_pool()
        try:
            body = await asyncio.wrap_future(pool.submit(render, inputs, image_format))
        except PlottingUnavailable:
            raise HTTPException(status_code=status.HTTP_501_NOT_IMPLEMENTED, detail=UNAVAILABLE) from None
        except BrokenProcessPool:
            _discard_renderer(pool)  # the next report starts a new one
            raise HTTPException(
                status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
                detail="the report renderer stopped unexpectedly; try again",
            ) from None
        if inputs.finished:
            cache.put(key, body)
    return Response(
        content=body,
        media_type=MEDIA_TYPES[image_format],
        headers={
            "Content-Disposition": f'inline; filename="trip-{inputs.trip_id}-report.{image_format}"',
            "Cache-Control": "private, no-cache",
        },
    )


@router.get(
    "/{trip_id}/report.svg",
    response_class=Response,
    responses={200: {"content": {"image/svg+xml": {}}, "description": "the report as SVG"}, **_TRIP_REPORT_DOC},
)
async def trip_report_svg(trip_id: TripId, request: Request, session: SessionDep) -> Response:
    """The paper's Figs 7–10 for this trip as SVG: the path on the floor plan with the chair's disk and
    heading at intervals, L and dL/dt, wheel angular and linear velocities over chair-clock time.
    The path is the SVG group with id `trip-path`. A running trip shows its telemetry so far."""
    return await _report(request, session, trip_id, "svg")


@router.get(
    "/{trip_id}/report.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}, "description": "the report as PNG"}, **_TRIP_REPORT_DOC},
)
async def trip_report_png(trip_id: TripId, request: Request, session: SessionDep) -> Response:
    """The same report as `report.svg`, as a PNG image (110 dpi)."""
    return await _report(request, session, trip_id, "png")
