"""Liveness, readiness, metrics, and who the presented key is."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse, PlainTextResponse
from pydantic import BaseModel, Field

from service.db import database_is_reachable
from service.http.auth import CurrentPrincipal, authorize
from service.http.deps import ControlPlaneDep
from service.metrics import CONTENT_TYPE
from service.settings import Role

public_router = APIRouter(tags=["health"])
router = APIRouter(tags=["health"], dependencies=[Depends(authorize)])


class Health(BaseModel):
    status: str = Field(description="'ok' while the process serves requests")


class Readiness(BaseModel):
    status: str = Field(description="'ready' when the database answers and takes writes, else 'unavailable'")
    database: bool = Field(description="whether a SELECT 1 on the database succeeded")
    writes: bool = Field(description="whether the control plane's last database write succeeded (a full "
                         "disk or a locked database makes it retry, and the service not ready)")
    detail: str | None = Field(default=None, description="what is wrong, when something is")


@public_router.get("/healthz", response_model=Health)
async def healthz() -> Health:
    """The process is up (no key needed, no database touched)."""
    return Health(status="ok")


@router.get("/readyz", response_model=Readiness, responses={503: {"model": Readiness}})
def readyz(request: Request) -> JSONResponse:
    """The database is reachable and the control plane can write to it (telemetry, trips' final status)."""
    reachable = database_is_reachable(request.app.state.engine)
    writes, error = request.app.state.control_plane.writer_health()
    ready = reachable and writes
    detail = None
    if not reachable:
        detail = "the database does not answer"
    elif not writes:
        detail = error
    body = Readiness(status="ready" if ready else "unavailable", database=reachable, writes=writes,
                     detail=detail)
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503,
                        headers=None if ready else {"Retry-After": "5"})


@router.get("/metrics", response_class=PlainTextResponse)
def metrics(control_plane: ControlPlaneDep, request: Request) -> PlainTextResponse:
    """Control-loop and telemetry metrics in the Prometheus text format (tick lateness, batches, CPU), and
    the open alerts by severity as of the alert monitor's last look."""
    text = control_plane.metrics_text()
    monitor = getattr(request.app.state, "alert_monitor", None)
    if monitor is not None:
        text += monitor.metrics_text()
    hub = getattr(request.app.state, "event_hub", None)
    if hub is not None:
        text += hub.metrics_text()
    deliverer = getattr(request.app.state, "webhook_deliverer", None)
    if deliverer is not None:
        text += deliverer.metrics_text()
    return PlainTextResponse(text, media_type=CONTENT_TYPE)


class WhoAmI(BaseModel):
    role: Role = Field(description="'caregiver' (may change state) or 'viewer' (may only read)")


@router.get("/auth/whoami", response_model=WhoAmI, tags=["auth"])
async def whoami(principal: CurrentPrincipal) -> WhoAmI:
    """The role of the presented key, so a client can show only what that key may do."""
    return WhoAmI(role=principal.role)
