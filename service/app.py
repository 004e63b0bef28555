"""The application factory: ``create_app(settings)`` wires database, control_plane, auth and routers."""

from __future__ import annotations

import asyncio
import logging
import math
import re
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio.to_thread
from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

from floorplans import FloorPlanError
from floorplans.limits import MAX_EXCERPT, excerpt
from service import __version__
from service.alerts.monitor import AlertMonitor
from service.alerts.views import router as alerts_router
from service.chairs.views import router as chairs_router
from service.control.hosts import start_control_plane
from service.db import make_engine, make_session_factory, upgrade_database
from service.errors import install_error_handlers
from service.events.hub import EventHub
from service.events.views import router as events_router
from service.floorplans.service import location_of
from service.floorplans.views import router as floorplans_router
from service.http.auth import KeyRing
from service.http.dashboard import mount_dashboard
from service.http.health import public_router as health_public_router
from service.http.health import router as health_router
from service.http.live import router as live_router
from service.http.openapi import document_responses
from service.reports.views import router as reports_router
from service.routines.eta import EtaEstimator
from service.routines.scheduler import RoutineScheduler
from service.routines.views import agenda_router
from service.routines.views import router as routines_router
from service.settings import Settings
from service.trips.views import navigate_router
from service.trips.views import router as trips_router
from service.webhooks import service as webhook_service
from service.webhooks.deliverer import WebhookDeliverer
from service.webhooks.views import router as webhooks_router

log = logging.getLogger("service")

#: A request meeting SQLite's write lock waits this long, then is answered 503 + Retry-After.
REQUEST_BUSY_TIMEOUT_MS = 2000

DESCRIPTION = """
Drives autonomous wheelchairs around a care home with the Lyapunov-based control scheme of Kumar,
Vanualailai & Prasad (PeerJ CS 2021). Lengths are metres, angles radians, wheel speeds rad/s, times
seconds (UTC for timestamps). Every endpoint except `/healthz` needs `Authorization: Bearer <key>`;
viewer keys may only read.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    # Request handlers share one bounded pool; the control plane and the scheduler have their own small
    # ones, so no burst of requests can make a trip's final status or a routine wait for a connection.
    engine = make_engine(settings, busy_timeout_ms=REQUEST_BUSY_TIMEOUT_MS)
    session_factory = make_session_factory(engine)
    scheduler_engine = make_engine(settings, pool_size=2, pool_timeout_s=30.0,
                                   statement_timeout_s=settings.db_control_statement_timeout_s)
    engines = [engine, scheduler_engine]

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        upgrade_database(engine)
        if not settings.parsed_api_keys:
            log.warning("no API keys configured (WHEELCHAIR_NAV_API_KEYS): every request will get 401")
        # As many request threads as pooled connections: a handler never waits on its own pool's neighbours.
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.db_pool_size
        # The chairs are driven in a process of their own (the default) or on a thread here; floor leases
        # included (service.control). Ready once its first look at the floor leases is done.
        control_plane = await start_control_plane(settings)
        app.state.control_plane = control_plane
        # ----- routines scheduler: fires routines while this process holds the lease -----
        app.state.eta_estimator = EtaEstimator(settings, control_plane.routers)
        scheduler = None
        if settings.scheduler_enabled:
            scheduler = RoutineScheduler(settings, make_session_factory(scheduler_engine), control_plane,
                                         app.state.eta_estimator)
            scheduler.start()
        app.state.scheduler = scheduler
        # ----- end routines scheduler -----
        alert_monitor = AlertMonitor(settings, control_plane)  # alerts, from the stored state (service.alerts)
        alert_monitor.start()
        app.state.alert_monitor = alert_monitor
        # GET /events: the event log, read while streams are open; pruned, but not past a webhook's cursor
        event_hub = EventHub(settings, keep_after=webhook_service.lowest_cursor)
        event_hub.start()
        app.state.event_hub = event_hub
        deliverer = WebhookDeliverer(settings)  # one process at a time delivers (its lease)
        deliverer.start()
        app.state.webhook_deliverer = deliverer
        try:
            yield
        finally:
            await asyncio.to_thread(deliverer.stop)
            await asyncio.to_thread(event_hub.stop)
            await asyncio.to_thread(alert_monitor.stop)
            if scheduler is not None:  # stop firing routines before the chairs stop
                await asyncio.to_thread(scheduler.shutdown)
            await control_plane.shutdown()  # hands back the trips whose chairs have not moved, then the floors
            for each in engines:
                each.dispose()

    app = FastAPI(
        title="wheelchair-nav",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        max_body_size=settings.max_body_bytes,  # 413 past it, before the body is read
    )
    app.state.settings = settings
    app.state.engine = engine
    app.state.session_factory = session_factory
    app.state.key_ring = KeyRing(settings.parsed_api_keys)

    install_error_handlers(app)
    app.add_exception_handler(RequestValidationError, _validation_error_response)
    app.add_exception_handler(StarletteHTTPException, _http_error_response)
    app.include_router(health_public_router)
    app.include_router(health_router)
    app.include_router(floorplans_router)
    app.include_router(live_router)
    app.include_router(chairs_router)
    app.include_router(navigate_router)
    app.include_router(trips_router)
    app.include_router(reports_router)
    app.include_router(routines_router)
    app.include_router(agenda_router)
    app.include_router(alerts_router)
    app.include_router(events_router)
    app.include_router(webhooks_router)
    mount_dashboard(app)
    document_responses(app)
    return app


async def _http_error_response(request: Request, error: Exception) -> Response:
    """FastAPI's own answer, except its 400 for a body it could not decode (not UTF-8, say): that is invalid
    input like any other, a 422 naming the body."""
    assert isinstance(error, StarletteHTTPException)
    if error.status_code == 400 and error.detail == "There was an error parsing the body":
        cause = error.__cause__
        why = f"{type(cause).__name__}: {excerpt(str(cause))}" if cause is not None else "unreadable"
        return JSONResponse(status_code=422, content={"detail": [
            {"type": "body_unreadable", "loc": ["body"], "msg": f"the body could not be read as JSON ({why})"}]})
    if error.status_code == 405:
        # Starlette's Allow names the first route matching the path only; a path has a route per method.
        return JSONResponse(status_code=405, content={"detail": "Method Not Allowed"},
                            headers={"Allow": ", ".join(allowed_methods(request))})
    return await http_exception_handler(request, error)


def allowed_methods(request: Request) -> list[str]:
    """Every method the API answers at the request's path, read off its OpenAPI description (routers
    included in the app are not plain routes to match), with HEAD beside GET as Starlette serves it."""
    methods: set[str] = set()
    for pattern, path_methods in _path_patterns(request.app):
        if pattern.fullmatch(request.url.path):
            methods |= path_methods
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


def _path_patterns(app: FastAPI) -> list[tuple[re.Pattern[str], set[str]]]:
    patterns: list[tuple[re.Pattern[str], set[str]]] | None = getattr(app.state, "path_patterns", None)
    if patterns is None:
        patterns = []
        for template, operations in app.openapi().get("paths", {}).items():
            regex = re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template))
            patterns.append((re.compile(regex), {method.upper() for method in operations}))
        app.state.path_patterns = patterns
    return patterns


async def _validation_error_response(request: Request, error: Exception) -> JSONResponse:
    """FastAPI's 422, with the floor-plan package's cross-field problems split into one entry per field, and
    the offending values quoted back only as short excerpts (a 5 MB name is not echoed whole)."""
    assert isinstance(error, RequestValidationError)
    details: list[dict[str, object]] = []
    for detail in error.errors():
        cause = (detail.get("ctx") or {}).get("error")
        if isinstance(cause, FloorPlanError):
            for path, message in cause.issues:
                details.append({"type": "value_error", "loc": [*detail["loc"], *location_of(path)],
                                "msg": _json_text(message)})
            continue
        entry = {key: value for key, value in detail.items() if key not in ("ctx", "input")} | _ctx_text(detail)
        entry["msg"] = _json_text(str(entry.get("msg", "")))  # ours: whole, but valid JSON text
        if "input" in detail:
            entry["input"] = _json_safe(detail["input"])
        details.append(entry)
    if len(details) > MAX_DETAILS:
        extra = len(details) - MAX_DETAILS
        details = [*details[:MAX_DETAILS], {"type": "too_many_errors", "loc": [], "msg": f"... and {extra} more"}]
    return JSONResponse(status_code=422, content=jsonable_encoder({"detail": details}))


def _json_text(text: str) -> str:
    return text.encode("utf-8", "backslashreplace").decode("utf-8")  # a lone surrogate is not JSON text


def _json_safe(value: object) -> object:
    """An offending value as a 422 may quote it: NaN and ±Infinity (accepted by Python's JSON parser) as
    strings, lone surrogates escaped, long strings cut to an excerpt, long lists and objects cut short."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, str):
        value = _json_text(value)
        return value if len(value) <= MAX_EXCERPT else excerpt(value)
    if isinstance(value, dict):
        items = list(value.items())
        kept = {str(_json_safe(key)): _json_safe(item) for key, item in items[:MAX_ECHOED_ITEMS]}
        if len(items) > MAX_ECHOED_ITEMS:
            kept["..."] = f"{len(items) - MAX_ECHOED_ITEMS} more keys"
        return kept
    if isinstance(value, list | tuple):
        kept_list = [_json_safe(item) for item in value[:MAX_ECHOED_ITEMS]]
        if len(value) > MAX_ECHOED_ITEMS:
            kept_list.append(f"... {len(value) - MAX_ECHOED_ITEMS} more")
        return kept_list
    return value


#: Problems listed in one 422 at most.
MAX_DETAILS = 50
#: Items of an offending list that a 422 quotes back.
MAX_ECHOED_ITEMS = 5


def _ctx_text(detail: dict[str, object]) -> dict[str, object]:
    ctx = detail.get("ctx")
    if not isinstance(ctx, dict):
        return {}
    return {"ctx": {key: _json_safe(str(value) if isinstance(value, Exception) else value)
                    for key, value in ctx.items()}}
