"""The event hub: one per service process, it reads the event log while streams are open and hands every new
event to each of this process's streams.

**Why the log, polled.** Every change is appended to the ``events`` table in its own transaction, by
whichever process made it (the control plane driving a floor, the API taking a trip, the alert monitor), so
one indexed read — events numbered above the last one read — tells a process everything any process
committed, in order, without a second channel between processes that could lose or reorder what the table
keeps. The hub reads only while a stream is open (a process with no dashboard connected reads nothing; it only
forgets, every PRUNE_EVERY_S, events older than EVENTS_KEEP_S that no enabled webhook has still to queue) and
never from the control plane's loop: it has its own thread and its own two connections, so a database that
does not answer holds up no request, tick or stop; streams then get only keep-alive pings until it answers.

**Why a bounded buffer per stream.** A client that reads too slowly must not make the process keep events
for it without end: past ``STREAM_BUFFER`` unread events its stream is closed, and the client resumes with
``Last-Event-ID`` from the log, which keeps everything for ``EVENTS_KEEP_S``.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from prometheus_client import Counter, Gauge
from sqlalchemy.orm import Session, sessionmaker

from service.db import unit_of_work, utcnow
from service.events import log as event_log
from service.events.schemas import StreamEvent
from service.poller import PollingThread
from service.settings import Settings

log = logging.getLogger(__name__)

#: Events read from the log in one query.
READ_BATCH = 500
#: Unread events one stream may have waiting before it is closed (the client resumes from the log).
STREAM_BUFFER = 2000
#: How often a process forgets events older than EVENTS_KEEP_S, s.
PRUNE_EVERY_S = 600.0
#: How often a process with no stream open looks whether one has opened (``open`` wakes it at once), s.
IDLE_PERIOD_S = 1.0


class TooManyStreams(Exception):
    """EVENTS_MAX_STREAMS streams are open on this process."""


@dataclass(eq=False)
class Stream:
    """One open ``GET /events``: what the hub has handed it, on its event loop."""

    loop: asyncio.AbstractEventLoop
    queue: asyncio.Queue[list[StreamEvent] | None] = field(default_factory=lambda: asyncio.Queue())
    waiting: int = 0  # events handed over and not yet taken (on the stream's loop)
    closed: bool = False  # dropped by the hub (too far behind, or the hub stopped)
    overflowed: bool = False  # closed because its client fell STREAM_BUFFER events behind

    def hand(self, events: list[StreamEvent]) -> None:
        """On the stream's loop: queue the events, or close the stream once it is too far behind."""
        if self.closed:
            return
        if self.waiting + len(events) > STREAM_BUFFER:
            self.closed = self.overflowed = True
            self.queue.put_nowait(None)
            return
        self.waiting += len(events)
        self.queue.put_nowait(events)

    def end(self) -> None:
        if not self.closed:
            self.closed = True
            self.queue.put_nowait(None)

    async def next(self) -> list[StreamEvent] | None:
        """The next events handed over; None once the stream is closed."""
        events = await self.queue.get()
        if events is not None:
            self.waiting -= len(events)
        return events


@dataclass(frozen=True)
class Backlog:
    """What a stream resumed after event ``after`` must be sent first."""

    start: int  # the stream stands here before ``events``: the resume point, else the log's end
    events: list[StreamEvent]  # numbered above ``start``, in order
    resync: bool  # events after the resume point are no longer kept (or never existed): read the state afresh


class EventHub(PollingThread):
    thread_name = "event-hub"
    failures_metric = ("wheelchair_nav_event_read_failures_total", "reads of the event log that failed")

    def __init__(self, settings: Settings, *, session_factory: sessionmaker[Session] | None = None,
                 keep_after: Callable[[Session], int | None] = lambda session: None) -> None:
        """``keep_after``: the lowest event number someone still has to read (a webhook's cursor), or None;
        pruning keeps every event above it, however old."""
        super().__init__(settings, session_factory)
        self._keep_after = keep_after
        self._streams: set[Stream] = set()
        self._lock = threading.Lock()
        self._cursor: int | None = None  # the last event number read (None: read the log's end first)
        self.closing = False  # the service is shutting down: no new stream
        self._last_prune = -PRUNE_EVERY_S
        Gauge("wheelchair_nav_event_streams", "open GET /events streams on this process",
              registry=self.metrics).set_function(lambda: self.open_streams)
        self.events_read = Counter("wheelchair_nav_events_read_total",
                                   "events this process read from the event log for its streams", registry=self.metrics)
        self.streams_dropped = Counter("wheelchair_nav_event_streams_dropped_total",
                                       f"streams closed because their client fell {STREAM_BUFFER} events behind",
                                       registry=self.metrics)

    # ----- life cycle -------------------------------------------------------------------------------------

    def stop(self, timeout_s: float = 10.0) -> None:
        super().stop(timeout_s)
        self.end_streams()
        self.dispose()

    def end_streams(self) -> None:
        """End every open stream and open no more (the service is shutting down); safe from any thread."""
        with self._lock:
            self.closing = True
            streams, self._streams = list(self._streams), set()
        for stream in streams:
            _call_soon(stream.loop, stream.end)

    # ----- streams ----------------------------------------------------------------------------------------

    @property
    def open_streams(self) -> int:
        return len(self._streams)

    def open(self, after: int) -> Stream:
        """A new stream on the calling event loop that has sent everything up to event ``after``: from now on
        it is handed every event the hub reads. Whatever was committed before the hub's next read and not yet
        sent, the stream reads itself (``backlog``) once it is open."""
        stream = Stream(asyncio.get_running_loop())
        with self._lock:
            if self.closing:
                raise TooManyStreams("the service process is shutting down")
            if len(self._streams) >= self.settings.events_max_streams:
                raise TooManyStreams(f"{len(self._streams)} event streams are open on this process, its limit "
                                     "(EVENTS_MAX_STREAMS)")
            self._streams.add(stream)
            if self._cursor is None:
                self._cursor = after  # the hub was idle: its reads start where this stream stands
        self.wake()
        return stream

    def close(self, stream: Stream) -> None:
        with self._lock:
            self._streams.discard(stream)
        if stream.overflowed:
            self.streams_dropped.inc()

    def backlog(self, after: int | None) -> Backlog:
        """What a stream opened now sends first (blocking: run it on a thread). ``after``: the client's
        Last-Event-ID, or None for a new client (nothing to replay: it starts at the log's end)."""
        with unit_of_work(self._session_factory) as session:
            oldest, last = event_log.bounds(session)
            if after is None:
                return Backlog(last, [], False)
            kept_from = last + 1 if oldest is None else oldest
            if after > last or after < kept_from - 1:
                return Backlog(last, [], True)  # what it missed is gone, or it saw another database's events
            events: list[StreamEvent] = []
            cursor = after
            while len(events) < STREAM_BUFFER:
                batch = event_log.read_after(session, cursor, READ_BATCH)
                events.extend(batch)
                if len(batch) < READ_BATCH:
                    break
                cursor = batch[-1].id
            if len(events) >= STREAM_BUFFER:
                return Backlog(last, [], True)  # too much to replay: read the state afresh
            return Backlog(after, events, False)

    # ----- the reader thread ------------------------------------------------------------------------------

    def period_s(self) -> float:
        return self.settings.events_poll_s if self._streams else IDLE_PERIOD_S

    def failure_message(self) -> str:
        return (f"the event hub could not read or prune the event log; it tries again every {self.period_s():g} s "
                "(counted in wheelchair_nav_event_read_failures_total)")

    def poll(self) -> None:
        now = time.monotonic()
        if now - self._last_prune >= PRUNE_EVERY_S:  # with or without streams: the log must not grow for ever
            self._last_prune = now
            self.prune()
        with self._lock:
            idle = not self._streams
            if idle:
                self._cursor = None  # nobody listens: the next stream to open says where to start
        if not idle:
            self.read_once()

    def read_once(self) -> int:
        """Read what was committed since the last read and hand it to every stream; how many events."""
        with self._lock:
            cursor = self._cursor
        events: list[StreamEvent] = []
        with unit_of_work(self._session_factory) as session:
            if cursor is None:
                cursor = event_log.bounds(session)[1]
            while True:
                batch = event_log.read_after(session, cursor, READ_BATCH)
                events.extend(batch)
                if batch:
                    cursor = batch[-1].id
                if len(batch) < READ_BATCH:
                    break
        with self._lock:
            if self._streams:
                self._cursor = cursor
        if events:
            self.events_read.inc(len(events))
            with self._lock:
                streams = list(self._streams)
            for stream in streams:
                _call_soon(stream.loop, stream.hand, events)
        return len(events)

    def prune(self, now: dt.datetime | None = None) -> int:
        """Forget the events older than EVENTS_KEEP_S that nobody still has to read; how many."""
        before = (now or utcnow()) - dt.timedelta(seconds=self.settings.events_keep_s)
        with unit_of_work(self._session_factory) as session:
            return event_log.prune(session, before, keep_after=self._keep_after(session))


def _call_soon(loop: asyncio.AbstractEventLoop, callback: Callable[..., object], *args: object) -> None:
    with contextlib.suppress(RuntimeError):  # the stream's loop has closed (the server is shutting down)
        loop.call_soon_threadsafe(callback, *args)
