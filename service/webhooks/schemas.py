"""What ``/webhooks`` takes and answers."""

from __future__ import annotations

import datetime as dt
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, field_validator

from service.events.models import EventType

MAX_URL_LENGTH = 2000


def check_webhook_url(url: str) -> str:
    """``url`` if it is an http(s) URL naming a host, without credentials or a fragment; ValueError otherwise.
    Whether the host is one the service may call is checked against WEBHOOK_HOSTS where the settings are."""
    if any(ord(c) < 33 for c in url):
        raise ValueError("must not contain spaces or control characters")
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as error:
        raise ValueError(f"not a URL: {error}") from None
    if parts.scheme not in ("https", "http"):
        raise ValueError("must be an https:// URL (or http:// to a host of the home's own network)")
    if "@" in parts.netloc:
        raise ValueError("must not carry credentials (user:password@): receivers check the signature instead")
    if not parts.hostname:
        raise ValueError("must name a host, e.g. https://pager.example.org/hooks/wheelchairs")
    if port == 0:
        raise ValueError("port 0 is not a port")
    if "#" in url:
        raise ValueError("must not have a fragment ('#...')")
    return url


class _Types(BaseModel):
    event_types: list[EventType] | None = Field(
        default=None, max_length=len(EventType),
        description="the event types to deliver (as GET /events names them); empty or left out: every type")


class WebhookCreate(_Types):
    model_config = ConfigDict(extra="forbid")

    url: str = Field(max_length=MAX_URL_LENGTH, description="where to POST each event: https://, or http:// to a "
                     "host of the home's network; its host must be in WEBHOOK_HOSTS")
    description: str | None = Field(default=None, max_length=200, description="what it is for, e.g. 'night pager'")

    @field_validator("url")
    @classmethod
    def _url(cls, url: str) -> str:
        return check_webhook_url(url)


class WebhookUpdate(_Types):
    model_config = ConfigDict(extra="forbid")

    url: str | None = Field(default=None, max_length=MAX_URL_LENGTH, description="a new URL, checked as when made")
    description: str | None = Field(default=None, max_length=200, description="what it is for; null clears it")
    enabled: bool | None = Field(default=None, description="false: deliver nothing (events meanwhile are skipped); "
                                 "true: deliver again, e.g. after a receiver's 410 disabled it")

    @field_validator("url")
    @classmethod
    def _url(cls, url: str | None) -> str | None:
        return None if url is None else check_webhook_url(url)


class WebhookRead(BaseModel):
    id: int = Field(description="the subscription's id")
    url: str = Field(description="where each event is POSTed")
    description: str | None = Field(description="what it is for")
    event_types: list[str] = Field(description="empty: every type")
    enabled: bool = Field(description="false: nothing is delivered (a caregiver disabled it, or the receiver said 410)")
    disabled_reason: str | None = Field(description="why it stopped delivering (a 410 from the receiver, say)")
    secret_rotating_until: dt.datetime | None = Field(
        description="until when deliveries are signed with the previous secret too (UTC), after a rotation")
    created_at: dt.datetime = Field(description="when it was made (UTC)")
    pending: int = Field(description="deliveries not yet taken by the receiver")


class WebhookSecret(WebhookRead):
    """The subscription with its signing secret: shown once, when made or rotated, never again."""

    secret: str = Field(description="whsec_ + base64: the key receivers verify signatures with (Standard Webhooks)")


class DeliveryRead(BaseModel):
    id: int = Field(description="the delivery's id")
    event_id: int = Field(description="the event's number; sent as the webhook-id header 'msg_<number>'")
    event_type: str = Field(description="the event's type, e.g. alert.raised")
    status: str = Field(description="pending, delivered or failed (given up)")
    attempts: int = Field(description="requests made so far")
    next_attempt_at: dt.datetime | None = Field(description="when it is sent again, if pending (UTC)")
    last_attempt_at: dt.datetime | None = Field(description="when the last request was made (UTC)")
    last_status: int | None = Field(description="the receiver's HTTP status at the last attempt")
    last_error: str | None = Field(description="why the last attempt failed, if it did")
    delivered_at: dt.datetime | None = Field(description="when the receiver took it (UTC)")
    created_at: dt.datetime = Field(description="when its event happened (UTC)")
