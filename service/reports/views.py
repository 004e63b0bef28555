"""``GET /trips/{id}/report.svg`` and ``.png``: the paper's Figs 7–10 for one stored trip.

The figure is the planner's own (``planner.plot.plot_run``), fed with the trip's telemetry samples, its
chair's profile and its floor plan's obstacles and walls; nothing here draws. matplotlib is slow (a
care-home plan with hundreds of disks takes one to three seconds) and holds the GIL while it works, which
would make the control ticks of running trips late. So the database read runs in the thread pool and the
drawing in a separate renderer process (one, started on the first report, reports queue for it), and
reports of finished trips are kept in a small cache.

Every drawing has a time and a memory budget derived from what it draws (``report_budget_s``,
``report_memory_bytes``: a base plus time and bytes per
obstacle, wall and telemetry sample), enforced in the renderer process. A trip whose report cannot be drawn
— a goal no floor plan holds (trips stored before the inputs were bounded may have one at 1e308), a drawing
that fails or runs past its budget — is answered 422 with the reason; a renderer with too many reports
queued, or one that stopped or stopped answering, 503 with Retry-After. Never a 500.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import multiprocessing
import os
import threading
from collections.abc import Hashable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import select
from sqlalchemy.orm import Session

from floorplans.limits import MAX_COORDINATE, excerpt
from floorplans.planning import plan_gains, plan_scene
from planner import Trace
from planner.plot import PlottingUnavailable
from service.budgets import MB, MemoryBudgetExceeded
from service.chairs.models import ChairRecord
from service.floorplans.models import FloorPlanRecord
from service.http.auth import authorize
from service.http.deps import SessionDep
from service.http.params import TripId
from service.lru import LruCache
from service.reports.render import (
    UNAVAILABLE,
    ImageFormat,
    RenderBudgetExceeded,
    ReportInputs,
    plotting_available,
    render_within,
    watch_parent,
)
from service.trips import service as trips_service
from service.trips.models import TelemetrySampleRecord, TripRecord

# Read-only: the trips router's dependency, so viewers may read reports and unknown keys get 401.
router = APIRouter(prefix="/trips", tags=["reports"], dependencies=[Depends(authorize)])

MEDIA_TYPES: dict[ImageFormat, str] = {"svg": "image/svg+xml", "png": "image/png"}
# More samples than this are down-sampled (one of every n ticks, the last always kept) before drawing.
MAX_POINTS = 5000
CACHE_ENTRIES = 16

#: A drawing's time budget: this much for any report, plus per obstacle or wall and per telemetry sample drawn.
#: A care home (about a hundred disks and walls) draws in one to three seconds; the largest plan the limits
#: allow (10,000 obstacles and 10,000 walls) in about a minute, within its 82 s.
REPORT_BUDGET_S = 20.0
REPORT_BUDGET_PER_ELEMENT_S = 0.003
REPORT_BUDGET_PER_SAMPLE_S = 0.0005
#: A drawing's memory budget (on top of what the renderer holds): this much for any report, plus per obstacle
#: or wall and per sample drawn (matplotlib keeps a few artists and paths per element).
REPORT_MEMORY_MB = 256.0
REPORT_MEMORY_PER_ELEMENT_BYTES = 20_000
REPORT_MEMORY_PER_SAMPLE_BYTES = 2_000
#: Reports waiting for (or being drawn by) the renderer at most; one more is answered 503 with Retry-After.
MAX_QUEUED_REPORTS = 4
#: Seconds a client is asked to wait when the renderer is busy or was restarted.
RENDER_RETRY_AFTER_S = 10
#: Past its budget, the renderer gets this much longer to answer before it is taken to hang and is replaced.
RENDER_GRACE_S = 10.0

_TRIP_REPORT_DOC: dict[int | str, dict[str, object]] = {
    404: {"description": "no trip with this id"},
    422: {
        "description": "this trip's report cannot be drawn (`detail` says why): a goal or pose no floor plan "
        "holds, or a drawing that failed or ran past its time or memory budget"
    },
    501: {"description": "matplotlib is not installed on the server"},
    503: {
        "description": "the report renderer is busy (too many reports queued) or stopped; try again after "
        "`Retry-After` seconds"
    },
}


def report_budget_s(inputs: ReportInputs) -> float:
    """Wall-clock seconds drawing ``inputs`` may take: ``REPORT_BUDGET_S`` plus time for every obstacle, wall and
    sample (the drawing's cost grows with each)."""
    elements = int(inputs.scene.x.size) + len(inputs.scene.walls)
    return REPORT_BUDGET_S + REPORT_BUDGET_PER_ELEMENT_S * elements + REPORT_BUDGET_PER_SAMPLE_S * len(inputs.trace)


def report_memory_bytes(inputs: ReportInputs) -> int:
    """Memory drawing ``inputs`` may take in the renderer process, bytes (see REPORT_MEMORY_MB)."""
    elements = int(inputs.scene.x.size) + len(inputs.scene.walls)
    return int(REPORT_MEMORY_MB * MB + REPORT_MEMORY_PER_ELEMENT_BYTES * elements
               + REPORT_MEMORY_PER_SAMPLE_BYTES * len(inputs.trace))


def cannot_draw(why: str) -> HTTPException:
    return HTTPException(
        status_code=status.HTTP_422_UNPROCESSABLE_CONTENT, detail=f"this trip's report cannot be drawn: {why}"
    )


def _drawable_problem(goal: tuple[float, float], trace: Trace) -> str | None:
    """Why the goal or the recorded path is no point on any floor plan, or None. Trips stored before inputs were
    bounded may hold a goal at 1e308 (matplotlib's limits overflow) or infinity (a figure of nothing)."""
    if not all(math.isfinite(v) and abs(v) <= MAX_COORDINATE for v in goal):
        return (
            f"its goal ({goal[0]:g}, {goal[1]:g}) is no point of any floor plan (|x|, |y| <= "
            f"{MAX_COORDINATE:g}); the trip was stored before targets were checked"
        )
    if len(trace) and not (np.all(np.isfinite(trace.x)) and np.all(np.isfinite(trace.y))):
        return "its telemetry holds a pose that is not a finite number"
    return None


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
    try:
        plan = plan_record.plan()
    except ValueError as error:  # a plan stored before plans were bounded, past today's limits
        raise cannot_draw(f"its floor plan is not valid under today's limits: {excerpt(str(error), 200)}") from None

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
    trace = _trace(rows)
    goal = (trip.goal_x, trip.goal_y)
    problem = _drawable_problem(goal, trace)
    if problem is not None:
        raise cannot_draw(problem)
    try:
        geometry = chair.size.geometry()
    except ValueError as error:  # a profile stored before profiles were bounded
        raise cannot_draw(f"its chair's profile is not valid: {excerpt(str(error), 200)}") from None
    return ReportInputs(
        trip_id=trip.id,
        title=f"Trip {trip.id}: {chair.name} to {destination} — {trip.status}",
        trace=trace,
        scene=plan_scene(plan, plan_gains(plan)),
        chair=geometry,
        goal=goal,
        finished=not trip.is_active,
        units=plan.units,
        period_s=_control_period(rows),
        status=trip.status,
        reason=trip.reason,
        pose=_trip_pose(trip),
        version=(trip.status, len(rows), last.seq if last else None, plan_record.updated_at, chair.updated_at),
    )


def _control_period(rows: list[TelemetrySampleRecord]) -> float | None:
    """The trip's control period in chair-clock s: the median time per tick between consecutive rows (rows
    may be every n-th tick, and the last one closer), so a few late ticks do not move it; None with fewer
    than two ticks apart in time (the report then takes the samples' own spacing)."""
    per_tick = [(b.t - a.t) / (b.seq - a.seq) for a, b in itertools.pairwise(rows)
                if b.seq > a.seq and b.t > a.t]
    return float(np.median(per_tick)) if per_tick else None


def _trip_pose(trip: TripRecord) -> tuple[float, float, float] | None:
    """Where the trip last knew its chair (x, y, θ), else where it started; None if it never knew, or knew a
    pose no floor plan holds (nothing to draw)."""
    for pose in ((trip.pose_x, trip.pose_y, trip.pose_theta), (trip.start_x, trip.start_y, trip.start_theta)):
        if all(v is not None and math.isfinite(v) and abs(v) <= MAX_COORDINATE for v in pose):
            return (float(pose[0]), float(pose[1]), float(pose[2]))  # type: ignore[arg-type]
    return None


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


def _discard_renderer(pool: ProcessPoolExecutor, kill: bool = False) -> None:
    """Forget ``pool`` (the next report starts a new renderer); ``kill``: end its process too (it hangs)."""
    global _renderer
    with _renderer_lock:
        if _renderer is pool:
            _renderer = None
    if kill:
        for process in list(getattr(pool, "_processes", {}).values()):
            with contextlib.suppress(Exception):  # already gone
                process.kill()
    pool.shutdown(wait=False, cancel_futures=True)


#: Budgets (s) of the reports submitted to the renderer and not answered yet, by request; shared by every app.
_queued: dict[int, float] = {}
_queued_lock = threading.Lock()


def _renderer_busy() -> HTTPException:
    return HTTPException(
        status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
        headers={"Retry-After": str(RENDER_RETRY_AFTER_S)},
        detail=f"the report renderer is busy with {MAX_QUEUED_REPORTS} reports; try again in {RENDER_RETRY_AFTER_S} s",
    )


async def _draw(inputs: ReportInputs, image_format: ImageFormat) -> bytes:
    """The report drawn by the renderer process within its budget; HTTPException 422/501/503 otherwise."""
    budget = report_budget_s(inputs)
    ticket = object()
    with _queued_lock:
        if len(_queued) >= MAX_QUEUED_REPORTS:
            raise _renderer_busy()
        ahead = sum(_queued.values())  # each report ahead ends within its own budget
        _queued[id(ticket)] = budget
    pool = _renderer_pool()
    try:
        future = pool.submit(render_within, inputs, image_format, budget, report_memory_bytes(inputs))
        try:
            return await asyncio.wait_for(asyncio.wrap_future(future), ahead + budget + RENDER_GRACE_S)
        except PlottingUnavailable:
            raise HTTPException(status_code=status.HTTP_501_NOT_IMPLEMENTED, detail=UNAVAILABLE) from None
        except (RenderBudgetExceeded, MemoryBudgetExceeded) as error:
            elements = f"{int(inputs.scene.x.size):,} obstacles, {len(inputs.scene.walls):,} walls"
            raise cannot_draw(f"{error} for {elements} and {len(inputs.trace):,} samples") from None
        except (BrokenProcessPool, TimeoutError) as error:
            # Stopped (BrokenProcessPool), or not answering long past every budget ahead of this one (hung in
            # native code the alarm cannot interrupt): replaced by a new one for the next report.
            _discard_renderer(pool, kill=isinstance(error, TimeoutError))
            raise HTTPException(
                status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
                headers={"Retry-After": str(RENDER_RETRY_AFTER_S)},
                detail="the report renderer stopped unexpectedly; try again",
            ) from None
        except Exception as error:  # the drawing failed on this trip's data: say why, never a 500
            raise cannot_draw(f"{type(error).__name__}: {excerpt(str(error), 200)}") from None
    finally:
        with _queued_lock:
            _queued.pop(id(ticket), None)


def _cache(request: Request) -> LruCache[Hashable, bytes]:
    """The last few reports of finished trips (they no longer change), keyed by trip, format and version."""
    state = request.app.state
    if getattr(state, "report_cache", None) is None:
        state.report_cache = LruCache(CACHE_ENTRIES)
    cache: LruCache[Hashable, bytes] = state.report_cache
    return cache


async def _report(request: Request, session: Session, trip_id: int, image_format: ImageFormat) -> Response:
    inputs = await run_in_threadpool(load_inputs, session, trip_id)  # 404 for an unknown trip
    if not plotting_available():
        raise HTTPException(status_code=status.HTTP_501_NOT_IMPLEMENTED, detail=UNAVAILABLE)
    cache = _cache(request)
    key = (inputs.trip_id, image_format, inputs.version)
    body = cache.get(key) if inputs.finished else None
    if body is None:
        body = await _draw(inputs, image_format)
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
    heading at intervals, L and dL/dt, wheel angular and linear velocities over chair-clock time, under the
    trip's status and reason and a one-line summary (length, time, top speed, closest approach, peak
    acceleration per control period, in the plan's units). The path is the SVG group with id `trip-path`.
    A running trip shows its telemetry so far; a trip without telemetry (a failed pre-flight) says so in
    each time panel."""
    return await _report(request, session, trip_id, "svg")


@router.get(
    "/{trip_id}/report.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}, "description": "the report as PNG"}, **_TRIP_REPORT_DOC},
)
async def trip_report_png(trip_id: TripId, request: Request, session: SessionDep) -> Response:
    """The same report as `report.svg`, as a PNG image (110 dpi)."""
    return await _report(request, session, trip_id, "png")
