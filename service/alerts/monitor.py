"""The alert monitor: a thread of the service process that looks at the stored state every ALERT_POLL_S, and
as soon as the event log moves, and keeps the alerts in step with it (``service.alerts.causes`` says what
raises and resolves each type).

**Why from the stored state.** Every cause is something the control plane or the scheduler has already
written (a trip's ending, a chair's status, the links a floor's owner publishes, a missed occurrence, a floor
lease): an alert is raised whichever process — or which control plane, since restarted — caused it, it
survives a crash of that process, and a cause that arose while no monitor ran is found by the next one to
start. Nothing is added to the control plane's loop, and no request waits for a look: the monitor has its own
thread and its own pool of two connections, and a look that finds nothing new writes nothing.

**Why every process looks.** The unique index over the open alerts' causes keeps one open alert per cause
when two processes raise it at once (the second insert is refused and skipped), and resolving or escalating
is a conditional UPDATE that only one process's call carries out, so several monitors need no lease between
them: alerts go on being raised while any process runs, including one that does not hold the routine
scheduler's lease (or has no scheduler). A cause cleared by one process a moment after another read it is not
raised again by the latter: a cause resolved since the look began is skipped until the next look.
"""

from __future__ import annotations

import datetime as dt
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from prometheus_client import Counter, Gauge
from sqlalchemy.orm import Session, sessionmaker

from service.alerts.causes import Catalogue, Findings
from service.alerts.models import AlertRecord, AlertState, AlertType, Severity
from service.alerts.service import (
    Cause,
    causes_resolved_since,
    causes_seen,
    escalate,
    raise_alert,
    resolve_alert,
    unresolved_alerts,
)
from service.db import unit_of_work, utcnow
from service.events import log as event_log
from service.metrics import sample_value
from service.poller import PollingThread
from service.settings import Settings

if TYPE_CHECKING:
    from service.control.client import ControlPlane

log = logging.getLogger(__name__)

class AlertMonitor(PollingThread):
    thread_name = "alert-monitor"
    failures_metric = ("wheelchair_nav_alert_look_failures_total",
                       "looks that failed (the database did not answer or refused the writes); the next look tries "
                       "again")

    def __init__(self, settings: Settings, control_plane: ControlPlane, *,
                 session_factory: sessionmaker[Session] | None = None,
                 clock: Callable[[], dt.datetime] = utcnow) -> None:
        super().__init__(settings, session_factory)
        self.control_plane = control_plane
        self.clock = clock
        self._catalogue = Catalogue(settings)
        self._lock = threading.Lock()  # one look at a time (the thread's, or a test's)
        self._seen_event: int | None = None  # the event log's last number at the last look
        self._last_look = -math.inf  # time.monotonic() of the last look
        # Metrics, as of the last look.
        self.open_alerts = Gauge("wheelchair_nav_alerts_open",
                                 "unresolved alerts by severity and state (open: nobody has acknowledged it; "
                                 "acknowledged: someone has, its cause has not cleared)",
                                 ["severity", "state"], registry=self.metrics)
        self.escalated_open = Gauge("wheelchair_nav_alerts_escalated",
                                    "critical alerts unacknowledged past ALERT_ESCALATE_S", registry=self.metrics)
        self.raised = Counter("wheelchair_nav_alerts_raised_total", "alerts this process raised, by type", ["type"],
                              registry=self.metrics)
        self.looks = Counter("wheelchair_nav_alert_looks_total", "the alert monitor's looks at the stored state",
                             registry=self.metrics)
        self.look_seconds = Gauge("wheelchair_nav_alert_look_seconds", "how long the last look took",
                                  registry=self.metrics)
        for kind in AlertType:
            self.raised.labels(type=kind.value)
        self._set_open({}, 0)

    # ----- life cycle -------------------------------------------------------------------------------------

    def start(self) -> None:
        super().start()
        log.info("alert monitor started (a look every %g s, and when the event log moves)",
                 self.settings.alert_poll_s)

    def stop(self, timeout_s: float = 10.0) -> None:
        super().stop(timeout_s)
        self.dispose()

    @property
    def looks_total(self) -> int:
        return int(sample_value(self.metrics, "wheelchair_nav_alert_looks_total"))

    def period_s(self) -> float:
        return min(self.settings.alert_poll_s, self.settings.events_poll_s)

    def failure_message(self) -> str:
        return (f"the alert monitor's look failed; it looks again every {self.settings.alert_poll_s:g} s "
                "(failures are counted in wheelchair_nav_alert_look_failures_total)")

    def poll(self) -> None:
        """A full look every ALERT_POLL_S, and sooner — within EVENTS_POLL_S — once the event log has moved:
        a trip's ending, a chair stopping, any change another process committed appends an event, so its
        alert need not wait out the rest of the period. Between looks, one read of one row."""
        if time.monotonic() - self._last_look < self.settings.alert_poll_s:
            with self._session_factory() as session:
                last = event_log.last_number(session)
            if last == self._seen_event:
                return
        self.look()

    # ----- one look ---------------------------------------------------------------------------------------

    def look(self, now: dt.datetime | None = None) -> Findings:
        """Read the stored state, then raise, resolve and escalate what it calls for (in one transaction,
        only when there is something to write)."""
        with self._lock:
            started = time.perf_counter()
            self._last_look = time.monotonic()
            now = now or self.clock()
            with self._session_factory() as session:
                self._seen_event = event_log.last_number(session)
                unresolved = unresolved_alerts(session)
                found = self._catalogue.evaluate(session, now, unresolved, writer=self.control_plane.writer_health(),
                                                 process=self.control_plane.owner or "service",
                                                 exits=list(getattr(self.control_plane, "exits", [])))
            resolving = {alert_id for alert_id, _ in found.resolved}
            due = [alert.id for alert in unresolved if _escalation_due(alert, now, self.settings.alert_escalate_s)
                   and alert.id not in resolving]
            raised: list[Cause] = []
            if found.raised or found.resolved or due:
                raised = self._write(found, due, now)
                self._catalogue.recorded(raised)
            self.looks.inc()
            self._count(unresolved, resolving, raised, set(due))
            self.look_seconds.set(time.perf_counter() - started)
            return found

    def _write(self, found: Findings, due: list[int], now: dt.datetime) -> list[Cause]:
        raised: list[Cause] = []
        with unit_of_work(self._session_factory) as session:
            for alert_id, why in found.resolved:
                if resolve_alert(session, alert_id, why, now):
                    log.info("alert %s resolved: %s", alert_id, why)
            once = [cause.key for cause in found.raised if cause.once]
            seen = causes_seen(session, once) if once else set()
            # Cleared by another process since this look read the state: not raised again on that stale read.
            recent = causes_resolved_since(session, now) if len(once) < len(found.raised) else set()
            for cause in found.raised:
                if cause.key in (seen if cause.once else recent):
                    continue
                alert = raise_alert(session, cause, now)
                if alert is None:
                    continue  # another process raised it first
                raised.append(cause)
                self.raised.labels(type=cause.type.value).inc()
                log.warning("alert %s raised (%s, %s): %s", alert.id, cause.type.value, cause.severity.value,
                            cause.title)
            for alert_id in due:
                if escalate(session, alert_id, now):
                    log.warning("alert %s escalated: critical and unacknowledged for %g s", alert_id,
                                self.settings.alert_escalate_s)
        return raised

    def _count(self, unresolved: list[AlertRecord], resolved: set[int], raised: list[Cause],
               escalated: set[int]) -> None:
        counts: dict[tuple[str, str], int] = {}
        escalated_open = 0
        for alert in unresolved:
            if alert.id in resolved:
                continue
            key = (alert.severity, alert.state.value)
            counts[key] = counts.get(key, 0) + 1
            if alert.acknowledged_at is None and (alert.escalated or alert.id in escalated):
                escalated_open += 1
        for cause in raised:
            if cause.resolved_why is None:
                key = (cause.severity.value, AlertState.OPEN.value)
                counts[key] = counts.get(key, 0) + 1
        self._set_open(counts, escalated_open)

    def _set_open(self, counts: dict[tuple[str, str], int], escalated_open: int) -> None:
        for severity in Severity:
            for state in (AlertState.OPEN, AlertState.ACKNOWLEDGED):
                self.open_alerts.labels(severity=severity.value, state=state.value).set(
                    counts.get((severity.value, state.value), 0))
        self.escalated_open.set(escalated_open)


def _escalation_due(alert: AlertRecord, now: dt.datetime, escalate_s: float) -> bool:
    return (alert.severity == Severity.CRITICAL.value and not alert.escalated and alert.acknowledged_at is None
            and (now - alert.raised_at).total_seconds() >= escalate_s)
