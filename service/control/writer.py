"""The control plane's one way to the database: a writer thread with its own connection pool.

The control loop never waits for the database. It hands work over and goes on ticking:

* **Urgent work** (load a trip, mark it running, its final status, a spot claim, the supervisor's
  look at the trips) goes first, in the order asked, and the caller awaits its result. Work a chair
  waits on to move or to be recorded stopped (``first=True``: a departure, an emergency stop) goes
  ahead of the other urgent work, so a burst of trips being loaded does not make a chair leave late.
* **Telemetry and progress** are handed over without waiting (``submit_telemetry``) and written in
  batches when no urgent work is pending. If the database falls behind, samples beyond
  ``max_pending_samples`` are shed, oldest first, with a counter per trip and in ``/metrics``: the
  trip still knows where its chair is; only the record of that stretch is thinner.
* A write that fails for a passing reason (the database is locked or full, the connection dropped) is
  retried with backoff, never dropped; meanwhile ``healthy`` is False, which ``/readyz`` reports.

A trip's final status is written in one transaction with the samples still pending for it, so its last
telemetry always lands before (never after) it ends.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, TypeVar, cast

from sqlalchemy.exc import DBAPIError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError

from service.control.metrics import ControlPlaneMetrics
from service.db_guard import public_text, unavailable_reason

log = logging.getLogger(__name__)

T = TypeVar("T")

#: Samples kept waiting for the database before the oldest are shed (about 10 s of 100 chairs at 20 Hz).
MAX_PENDING_SAMPLES = 20_000
#: Telemetry samples written per transaction at most (whole trips' worth): short enough that an urgent write
#: queued behind a batch waits milliseconds, not a long backlog's transaction.
BATCH_SAMPLES = 400
RETRY_FIRST_S = 0.05
RETRY_MAX_S = 2.0


#: Words of a database error that passes by itself (SQLite's and PostgreSQL's wording).
TRANSIENT_WORDS = ("locked", "busy", "full", "disk i/o", "timeout", "timed out", "connection", "could not connect",
                   "server closed", "terminating", "deadlock", "could not serialize")


def is_transient(error: BaseException) -> bool:
    """A database error worth retrying: locked, busy, full, a lost connection, an exhausted pool — not a
    mistake that would fail the same way forever (a missing table, a broken constraint)."""
    if isinstance(error, PoolTimeoutError):
        return True
    if isinstance(error, DBAPIError) and error.connection_invalidated:
        return True
    if unavailable_reason(error) is not None:
        return True
    if isinstance(error, OperationalError):
        text = str(error.orig if error.orig is not None else error).lower()
        return any(word in text for word in TRANSIENT_WORDS)
    return False


@dataclass
class _Urgent:
    function: Callable[..., Any]
    args: tuple[Any, ...]
    future: Future[Any] = field(default_factory=Future)
    queued_at: float = field(default_factory=time.monotonic)


class DatabaseWriter:
    def __init__(self, metrics: ControlPlaneMetrics, write_batch: Callable[[dict[int, list[Any]], list[Any]], None],
                 max_pending_samples: int = MAX_PENDING_SAMPLES) -> None:
        self._metrics = metrics
        self._write_batch = write_batch
        self._max_pending = max_pending_samples
        self._urgent: deque[_Urgent] = deque()
        self._first: deque[_Urgent] = deque()  # urgent work a chair waits on: ahead of the rest
        self._samples: dict[int, list[Any]] = {}  # trip id → samples not yet written, oldest first
        self._progress: dict[int, Any] = {}  # trip id → its latest progress
        self._pending = 0
        self.shed_by_trip: dict[int, int] = {}
        self._wake = threading.Condition()
        self._closing = False
        self._deadline = float("inf")
        self.healthy = True
        self.last_error: str | None = None
        self.failing_since: float | None = None
        self._thread = threading.Thread(target=self._run, name="db-writer", daemon=True)
        self._thread.start()

    # ----- from the control loop (never blocks on the database) ----------------------------------

    async def call(self, function: Callable[..., T], *args: object, first: bool = False) -> T:
        """Run ``function(*args)`` on the writer thread ahead of any telemetry (and, ``first``, ahead of the
        other urgent work too); await its result."""
        job = _Urgent(function, args)
        with self._wake:
            if self._closing:
                raise RuntimeError("the database writer is closed")
            (self._first if first else self._urgent).append(job)
            self._wake.notify()
        return cast(T, await asyncio.wrap_future(job.future))

    def submit_telemetry(self, samples: dict[int, list[Any]], progress: list[Any]) -> None:
        """Queue samples and progress for the next batch; shed the oldest samples if too many wait."""
        with self._wake:
            for trip_id, rows in samples.items():
                self._samples.setdefault(trip_id, []).extend(rows)
                self._pending += len(rows)
            for entry in progress:
                self._progress[entry.trip_id] = entry
            if self._pending > self._max_pending:
                self._shed(self._pending - self._max_pending)
            self._metrics.writer_pending_samples.set(self._pending)
            self._wake.notify()

    def take_trip(self, trip_id: int) -> tuple[list[Any], Any]:
        """Samples and progress still pending for one trip (its final write takes them along)."""
        with self._wake:
            rows = self._samples.pop(trip_id, [])
            self._pending -= len(rows)
            return rows, self._progress.pop(trip_id, None)

    def shed_for(self, trip_id: int) -> int:
        with self._wake:
            return self.shed_by_trip.get(trip_id, 0)

    def _shed(self, count: int) -> None:
        # From the trips with the most pending first: a long backlog loses its oldest stretch.
        while count > 0 and self._samples:
            trip_id = max(self._samples, key=lambda t: len(self._samples[t]))
            rows = self._samples[trip_id]
            drop = min(count, len(rows))
            del rows[:drop]
            if not rows:
                del self._samples[trip_id]
            self._pending -= drop
            count -= drop
            self.shed_by_trip[trip_id] = self.shed_by_trip.get(trip_id, 0) + drop
            self._metrics.telemetry_samples_shed.inc(drop)

    # ----- the writer thread ------------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            try:
                if not self._step():
                    return
            except Exception:  # never let one bad job take the writer (and every awaiting caller) down
                log.exception("the database writer hit an unexpected error; it goes on")

    def _step(self) -> bool:
        """One job or one batch; False when closed and drained."""
        with self._wake:
            while not self.pending_urgent and not self._pending and not self._progress and not self._closing:
                self._wake.wait()
            if self._closing and not self.pending_urgent and not self._pending and not self._progress:
                return False
            job = self._first.popleft() if self._first else self._urgent.popleft() if self._urgent else None
            if job is None:
                samples = self._take_samples(BATCH_SAMPLES)
                progress, self._progress = list(self._progress.values()), {}
        if job is not None:
            self._run_urgent(job)
        else:
            self._run_batch(samples, progress)
        return True

    def _take_samples(self, limit: int) -> dict[int, list[Any]]:
        """Pending samples of whole trips, about ``limit`` in all (at least one trip's): a long backlog is
        written in several short transactions, so an urgent write (an emergency stop, a final status) never
        waits behind one long one."""
        taken: dict[int, list[Any]] = {}
        count = 0
        for trip_id in list(self._samples):
            if taken and count + len(self._samples[trip_id]) > limit:
                break
            rows = self._samples.pop(trip_id)
            taken[trip_id] = rows
            count += len(rows)
        self._pending -= count
        return taken

    def _retrying(self, work: Callable[[], T], what: str) -> T:
        delay = RETRY_FIRST_S
        while True:
            try:
                result = work()
            except Exception as error:
                if not is_transient(error) or self._closing_hard():
                    raise
                self._failed(error, what)
                time.sleep(delay)
                delay = min(RETRY_MAX_S, 2 * delay)
                continue
            self._succeeded()
            return result

    def _run_urgent(self, job: _Urgent) -> None:
        # From here on the caller can no longer cancel it (a cancelled caller just ignores the result).
        if not job.future.set_running_or_notify_cancel():
            return
        began = time.monotonic()
        try:
            result = self._retrying(lambda: job.function(*job.args), getattr(job.function, "__name__", "write"))
        except BaseException as error:  # handed to the awaiting caller
            job.future.set_exception(error)
        else:
            job.future.set_result(result)
        finally:
            self._metrics.observe_writer_call(began - job.queued_at, time.monotonic() - began)

    def _run_batch(self, samples: dict[int, list[Any]], progress: list[Any]) -> None:
        try:
            self._retrying(lambda: self._write_batch(samples, progress), "telemetry batch")
        except Exception:
            log.exception("telemetry batch could not be written; its %d samples are shed",
                          sum(len(rows) for rows in samples.values()))
            with self._wake:
                for trip_id, rows in samples.items():
                    self.shed_by_trip[trip_id] = self.shed_by_trip.get(trip_id, 0) + len(rows)
                    self._metrics.telemetry_samples_shed.inc(len(rows))

    def _failed(self, error: BaseException, what: str) -> None:
        self._metrics.db_write_failures.inc()
        if self.healthy:
            log.warning("database write failed (%s), retrying: %s", what, error)
        self.healthy = False
        # Shown by /readyz: in the service's own words (a database's message names its host, port and user).
        self.last_error = f"{what}: {public_text(error)}"
        if self.failing_since is None:
            self.failing_since = time.monotonic()

    def _succeeded(self) -> None:
        if not self.healthy:
            log.warning("database writes succeed again")
        self.healthy = True
        self.failing_since = None

    # ----- shutdown ---------------------------------------------------------------------------------

    def _closing_hard(self) -> bool:
        return self._closing and time.monotonic() > self._deadline

    def close(self, timeout_s: float = 8.0) -> None:
        """Write what is pending (retrying for up to ``timeout_s``), then stop the thread."""
        with self._wake:
            self._closing = True
            self._deadline = time.monotonic() + timeout_s
            self._wake.notify()
        self._thread.join(timeout_s + 2.0)
        if self._thread.is_alive():
            log.error("the database writer did not finish within %.0f s; pending work is lost", timeout_s)

    @property
    def pending_urgent(self) -> int:
        return len(self._first) + len(self._urgent)
