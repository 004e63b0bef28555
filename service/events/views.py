"""``GET /events``: the event log as Server-Sent Events, live and resumable."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.sse import EventSourceResponse, ServerSentEvent

from service.errors import UnavailableError
from service.events.hub import Backlog, EventHub, TooManyStreams
from service.events.schemas import StreamEvent
from service.http.auth import authorize

router = APIRouter(tags=["events"], dependencies=[Depends(authorize)])

#: How long opening a stream may wait for the log's first read before it is answered 503, s.
OPEN_TIMEOUT_S = 5.0
#: Reconnection delay a client is told (the SSE ``retry`` field), ms.
RETRY_MS = 3000
MAX_EVENT_ID = 2**62


@dataclass(frozen=True)
class Opening:
    hub: EventHub
    backlog: Backlog


def _resume_point(last_event_id: str | None, after: int | None) -> int | None:
    """The event a client last saw: its Last-Event-ID header (what a reconnecting client sends), else ``after``.
    An id this service never gave (not a number) counts as too old: the stream says resync."""
    if last_event_id is not None and last_event_id.strip():
        text = last_event_id.strip()
        return int(text) if text.isdigit() and int(text) <= MAX_EVENT_ID else -1
    return after


async def _open(
    request: Request,
    last_event_id: Annotated[str | None, Header(
        alias="Last-Event-ID", description="the id of the last event received: the stream resumes after it")] = None,
    after: Annotated[int | None, Query(
        ge=0, le=MAX_EVENT_ID, description="resume after this event id (for clients that cannot set "
        "Last-Event-ID); the header wins when both are sent")] = None,
) -> Opening:
    """Checked and read before the response starts, so that a full process or an unreachable database is a
    503 the client can retry, not a stream that ends at once."""
    hub: EventHub = request.app.state.event_hub
    if hub.closing:
        raise UnavailableError("this service process is shutting down; connect again (to another, if there is one)")
    if hub.open_streams >= hub.settings.events_max_streams:
        raise UnavailableError(str(TooManyStreams(f"{hub.open_streams} event streams are open on this process, its "
                                                  "limit (EVENTS_MAX_STREAMS); try again later")))
    resume = _resume_point(last_event_id, after)
    try:
        backlog = await asyncio.wait_for(asyncio.to_thread(hub.backlog, resume), OPEN_TIMEOUT_S)
    except Exception as error:
        raise UnavailableError(f"the event log cannot be read just now ({type(error).__name__}); try again") from None
    return Opening(hub, backlog)


@router.get(
    "/events",
    response_class=EventSourceResponse,
    responses={
        200: {"description": "a text/event-stream of StreamEvent objects (see the schema of StreamEvent): first a "
                             "'ready' event (or 'resync'), then every change as it is committed, and a ': ping' "
                             "comment every 15 s while nothing happens"},
        503: {"description": "too many streams are open on this process, or the event log cannot be read; "
                             "try again after Retry-After"},
    },
)
async def stream_events(opening: Annotated[Opening, Depends(_open)]) -> AsyncIterator[ServerSentEvent]:
    """Alerts raised, acknowledged, escalated and resolved, and trips' and chairs' status changes, as Server-Sent
    Events, each with an increasing `id`. A client that reconnects with `Last-Event-ID` (or `?after=`) gets what
    it missed first, if the service still keeps it (`EVENTS_KEEP_S`); otherwise a `resync` event says to read
    the state afresh. Authenticated like every endpoint, with the `Authorization` header (read the stream with
    `fetch`: a key in a URL would end up in logs and browser history)."""
    hub, backlog = opening.hub, opening.backlog
    try:
        stream = hub.open(backlog.events[-1].id if backlog.events else backlog.start)
    except TooManyStreams:
        return  # filled up since the check before the response: the client retries
    try:
        sent = backlog.start
        first = "resync" if backlog.resync else "ready"
        yield ServerSentEvent(event=first, id=str(sent), retry=RETRY_MS, data={"last_event_id": sent})
        for event in backlog.events:
            sent = event.id
            yield _sse(event)
        # Registered only now: what was committed between the backlog's read and then is read once more.
        caught_up = await asyncio.to_thread(hub.backlog, sent)
        if caught_up.resync:
            sent = caught_up.start
            yield ServerSentEvent(event="resync", id=str(sent), data={"last_event_id": sent})
        for event in caught_up.events:
            if event.id > sent:
                sent = event.id
                yield _sse(event)
        while True:
            events = await stream.next()
            if events is None:
                return  # too far behind, or the service is stopping: the client resumes with Last-Event-ID
            for event in events:
                if event.id > sent:
                    sent = event.id
                    yield _sse(event)
    finally:
        hub.close(stream)


def _sse(event: StreamEvent) -> ServerSentEvent:
    return ServerSentEvent(event=event.type, id=str(event.id), data=event)
