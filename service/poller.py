"""A thread of the service process that looks at the database now and then, with connections of its own.

The alert monitor, the event hub and the webhook deliverer all have this shape: a daemon thread calls
``poll`` again and again, a failing poll is counted and logged at most once a minute (a database that is
down for an hour must not write an hour of tracebacks) and the next one tries again, and the thread's
two connections are its own, so it never waits behind requests nor they behind it.
"""

from __future__ import annotations

import logging
import threading
import time

from prometheus_client import Counter
from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from service.db import make_engine, make_session_factory
from service.metrics import new_registry, render
from service.settings import Settings

#: A failing poll is logged at most this often, s (each failure is counted).
FAILURE_LOG_EVERY_S = 60.0


class PollingThread:
    """Subclasses set ``thread_name`` and ``failures_metric``, implement ``poll`` and ``period_s``, add their
    metrics to ``self.metrics``, and may extend ``stop``."""

    thread_name = "poller"
    #: Name and help of the counter of failed polls.
    failures_metric = ("wheelchair_nav_poll_failures_total", "polls of the database that failed")

    def __init__(self, settings: Settings, session_factory: sessionmaker[Session] | None) -> None:
        self.settings = settings
        self._engine: Engine | None = None
        if session_factory is None:
            self._engine = make_engine(settings, pool_size=2, pool_timeout_s=5.0)
            session_factory = make_session_factory(self._engine)
        self._session_factory = session_factory
        self._stopping = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_failure_log = -FAILURE_LOG_EVERY_S
        self.metrics = new_registry()
        self.poll_failures = Counter(*self.failures_metric, registry=self.metrics)

    def poll(self) -> None:
        raise NotImplementedError

    def period_s(self) -> float:
        """Seconds from the start of one poll to the start of the next (unless woken)."""
        raise NotImplementedError

    def metrics_text(self) -> str:
        """This thread's metrics in the Prometheus text format."""
        return render(self.metrics)

    def failure_message(self) -> str:
        return f"{self.thread_name}: a poll of the database failed; it tries again every {self.period_s():g} s"

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
        self._thread.start()

    def wake(self) -> None:
        """Poll now rather than at the end of the period; safe from any thread."""
        self._wake.set()

    def stop(self, timeout_s: float = 10.0) -> None:
        self._stopping.set()
        self._wake.set()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout_s)

    def dispose(self) -> None:
        """Close the thread's own connections (after ``stop``)."""
        if self._engine is not None:
            self._engine.dispose()

    def _run(self) -> None:
        while not self._stopping.is_set():
            started = time.monotonic()
            self._wake.clear()  # a wake() during this poll cuts the wait after it
            try:
                self.poll()
            except Exception:
                self.poll_failures.inc()
                if started - self._last_failure_log >= FAILURE_LOG_EVERY_S:
                    self._last_failure_log = started
                    logging.getLogger(type(self).__module__).exception(self.failure_message())
            self._wake.wait(max(0.0, self.period_s() - (time.monotonic() - started)))
