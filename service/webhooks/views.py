"""HTTP routes of webhooks (``/webhooks``): subscriptions and their delivery logs. Caregivers make and change
them; viewers read them (never the secret, which is shown once, when made or rotated)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Path, Query, Request, Response, status
from sqlalchemy import select

from floorplans.limits import MAX_ID
from service.db import utcnow
from service.http.auth import authorize
from service.http.deps import ReadSessionDep, SessionDep
from service.settings import Settings
from service.webhooks import service
from service.webhooks.models import DeliveryStatus, WebhookRecord
from service.webhooks.schemas import DeliveryRead, WebhookCreate, WebhookRead, WebhookSecret, WebhookUpdate

router = APIRouter(prefix="/webhooks", tags=["webhooks"], dependencies=[Depends(authorize)])

WebhookId = Annotated[int, Path(ge=1, le=MAX_ID, description="webhook id")]
_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"description": "no webhook with this id"}}
TOTAL_HEADER = "X-Total-Count"


def _settings(request: Request) -> Settings:
    return request.app.state.settings  # type: ignore[no-any-return]


@router.post("", status_code=status.HTTP_201_CREATED, response_model=WebhookSecret,
             responses={422: {"description": "a bad URL, a host not in WEBHOOK_HOSTS, or a refused address"}})
def create_webhook(session: SessionDep, request: Request, data: Annotated[WebhookCreate, Body()]) -> WebhookSecret:
    """Deliver the events of the chosen types (every type if none) to `url`, from now on. The answer carries the
    signing `secret` (`whsec_...`): keep it; it is not shown again."""
    hook = service.create(session, data, _settings(request))
    answer = service.to_read(session, hook, utcnow(), secret=True)
    assert isinstance(answer, WebhookSecret)
    return answer


@router.get("", response_model=list[WebhookRead])
def list_webhooks(session: ReadSessionDep) -> list[WebhookRead]:
    now = utcnow()
    return [service.to_read(session, hook, now) for hook in session.scalars(select(WebhookRecord)
                                                                           .order_by(WebhookRecord.id))]


@router.get("/{webhook_id}", response_model=WebhookRead, responses=_NOT_FOUND)
def get_webhook(webhook_id: WebhookId, session: ReadSessionDep) -> WebhookRead:
    return service.to_read(session, service.get(session, webhook_id), utcnow())


@router.patch("/{webhook_id}", response_model=WebhookRead, responses=_NOT_FOUND)
def update_webhook(webhook_id: WebhookId, session: SessionDep, request: Request,
                   data: Annotated[WebhookUpdate, Body()]) -> WebhookRead:
    """Change its URL, types or description, or disable and enable it (enabled again, it delivers the events from
    then on)."""
    return service.to_read(session, service.update(session, webhook_id, data, _settings(request)), utcnow())


@router.post("/{webhook_id}/rotate-secret", response_model=WebhookSecret, responses=_NOT_FOUND)
def rotate_secret(webhook_id: WebhookId, session: SessionDep, request: Request) -> WebhookSecret:
    """A new signing secret, shown once; deliveries carry a signature with the previous one as well for
    WEBHOOK_ROTATION_S, so the receiver can switch without missing one."""
    now = utcnow()
    answer = service.to_read(session, service.rotate(session, webhook_id, _settings(request), now), now, secret=True)
    assert isinstance(answer, WebhookSecret)
    return answer


@router.delete("/{webhook_id}", status_code=status.HTTP_204_NO_CONTENT, responses=_NOT_FOUND)
def delete_webhook(webhook_id: WebhookId, session: SessionDep) -> Response:
    """Stop delivering and forget the subscription and its delivery log."""
    service.delete(session, webhook_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{webhook_id}/deliveries", response_model=list[DeliveryRead], responses=_NOT_FOUND)
def list_deliveries(
    webhook_id: WebhookId,
    session: ReadSessionDep,
    response: Response,
    delivery_status: Annotated[DeliveryStatus | None, Query(alias="status", description="only these")] = None,
    limit: Annotated[int, Query(ge=1, le=service.MAX_DELIVERY_PAGE)] = 100,
    offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
) -> list[DeliveryRead]:
    """The subscription's deliveries, newest first, with every attempt's outcome; the total in X-Total-Count."""
    rows, total = service.deliveries(session, webhook_id, delivery_status, limit, offset)
    response.headers[TOTAL_HEADER] = str(total)
    return [DeliveryRead.model_validate(row, from_attributes=True) for row in rows]
