"""Webhook subscriptions: made, changed, rotated and removed, with their URLs checked against WEBHOOK_HOSTS."""

from __future__ import annotations

import base64
import datetime as dt
import ipaddress
import secrets
import socket
from urllib.parse import urlsplit

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.errors import InvalidInputError, NotFoundError
from service.events import log as event_log
from service.settings import Settings, listed_hosts
from service.webhooks.models import DeliveryStatus, WebhookDeliveryRecord, WebhookRecord
from service.webhooks.schemas import WebhookCreate, WebhookRead, WebhookSecret, WebhookUpdate

MAX_WEBHOOKS = 50
MAX_DELIVERY_PAGE = 500
#: Never called, whatever WEBHOOK_HOSTS says: the cloud metadata services (AWS, GCP, Azure, Alibaba) and every
#: link-local address, where such services and a host's own management interfaces answer.
_REFUSED_NETWORKS = [ipaddress.ip_network(n) for n in (
    "169.254.0.0/16", "fe80::/10", "100.100.100.200/32", "fd00:ec2::254/128", "0.0.0.0/8", "::/128")]


def new_secret() -> str:
    return "whsec_" + base64.b64encode(secrets.token_bytes(32)).decode()


def check_host(url: str, settings: Settings, where: tuple[str, ...] = ("body", "url")) -> None:
    """422 unless the URL's host (and port, where WEBHOOK_HOSTS names ports) is allowed and no address it names
    or resolves to is a refused one."""
    allowed = settings.webhook_allow_list
    parts = urlsplit(url)
    host = (parts.hostname or "").lower()
    port = parts.port or (443 if parts.scheme == "https" else 80)
    if not allowed:
        raise InvalidInputError.at(where, "this service makes no webhook calls: WHEELCHAIR_NAV_WEBHOOK_HOSTS is empty "
                                   "(list the hosts webhooks may call there)")
    listed = listed_hosts(settings.webhook_hosts)
    if host not in allowed or (allowed[host] is not None and port not in (allowed[host] or ())):
        raise InvalidInputError.at(where, f"{host}:{port} is not a host this service may call "
                                   f"(WHEELCHAIR_NAV_WEBHOOK_HOSTS: {listed})")
    problem = refused_address(host)
    if problem:
        raise InvalidInputError.at(where, problem)


def refused_address(host: str) -> str | None:
    """Why ``host`` may not be called (a refused address, or a name resolving to one), else None. A name that
    does not resolve now is not refused here: the delivery fails and is retried, checked again each time."""
    try:
        addresses = {ipaddress.ip_address(host)}
    except ValueError:
        try:
            addresses = {ipaddress.ip_address(str(info[4][0]).split("%")[0]) for info in socket.getaddrinfo(host, None)}
        except (OSError, UnicodeError):
            return None
    for address in addresses:
        if any(address in network for network in _REFUSED_NETWORKS if network.version == address.version):
            return f"{host} is (or resolves to) {address}, a link-local or metadata address that is never called"
    return None


def to_read(session: Session, hook: WebhookRecord, now: dt.datetime, secret: bool = False) -> WebhookRead:
    pending = session.scalar(select(func.count()).select_from(WebhookDeliveryRecord).where(
        WebhookDeliveryRecord.webhook_id == hook.id, WebhookDeliveryRecord.status == DeliveryStatus.PENDING.value))
    rotating = hook.previous_secret_until if hook.previous_secret and hook.previous_secret_until \
        and hook.previous_secret_until > now else None
    fields = dict(id=hook.id, url=hook.url, description=hook.description, event_types=list(hook.event_types or []),
                  enabled=hook.enabled, disabled_reason=hook.disabled_reason, secret_rotating_until=rotating,
                  created_at=hook.created_at, pending=int(pending or 0))
    return WebhookSecret(**fields, secret=hook.secret) if secret else WebhookRead(**fields)


def create(session: Session, data: WebhookCreate, settings: Settings) -> WebhookRecord:
    check_host(data.url, settings)
    if (session.scalar(select(func.count()).select_from(WebhookRecord)) or 0) >= MAX_WEBHOOKS:
        raise InvalidInputError.at(("body",), f"at most {MAX_WEBHOOKS} webhooks; delete one first")
    hook = WebhookRecord(url=data.url, description=data.description,
                         event_types=sorted({t.value for t in data.event_types or []}), secret=new_secret(),
                         enabled=True, cursor=event_log.bounds(session)[1])  # from now on, not the past
    session.add(hook)
    session.flush()
    return hook


def get(session: Session, webhook_id: int) -> WebhookRecord:
    hook = session.get(WebhookRecord, webhook_id)
    if hook is None:
        raise NotFoundError(f"webhook {webhook_id} not found")
    return hook


def update(session: Session, webhook_id: int, data: WebhookUpdate, settings: Settings) -> WebhookRecord:
    hook = get(session, webhook_id)
    if data.url is not None:
        check_host(data.url, settings)
        hook.url = data.url
    if "description" in data.model_fields_set:
        hook.description = data.description
    if data.event_types is not None:
        hook.event_types = sorted({t.value for t in data.event_types})
    if data.enabled is not None and data.enabled != hook.enabled:
        hook.enabled = data.enabled
        hook.disabled_reason = None if data.enabled else "disabled by a caregiver"
        if data.enabled:
            hook.cursor = event_log.bounds(session)[1]  # what happened while it was off is not sent late
    session.flush()
    return hook


def rotate(session: Session, webhook_id: int, settings: Settings, now: dt.datetime) -> WebhookRecord:
    """A new secret; the old one signs too (a second signature) for WEBHOOK_ROTATION_S."""
    hook = get(session, webhook_id)
    hook.previous_secret, hook.secret = hook.secret, new_secret()
    hook.previous_secret_until = now + dt.timedelta(seconds=settings.webhook_rotation_s)
    session.flush()
    return hook


def delete(session: Session, webhook_id: int) -> None:
    session.delete(get(session, webhook_id))
    session.flush()


def deliveries(session: Session, webhook_id: int, status: DeliveryStatus | None, limit: int,
               offset: int) -> tuple[list[WebhookDeliveryRecord], int]:
    get(session, webhook_id)
    table = WebhookDeliveryRecord
    conditions = [table.webhook_id == webhook_id]
    if status is not None:
        conditions.append(table.status == status.value)
    total = session.scalar(select(func.count()).select_from(table).where(*conditions)) or 0
    rows = session.scalars(select(table).where(*conditions).order_by(table.id.desc()).limit(limit).offset(offset))
    return list(rows), int(total)


def lowest_cursor(session: Session) -> int | None:
    """The oldest event an enabled subscription has still to queue (its cursor), or None without one: the
    event log keeps everything above it (a disabled one starts from the log's end when enabled again)."""
    lowest = session.scalar(select(func.min(WebhookRecord.cursor)).where(WebhookRecord.enabled.is_(True)))
    return None if lowest is None else int(lowest)
