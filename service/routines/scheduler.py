"""The routine scheduler: APScheduler 3 inside the service, one firing process per database.

**Source of truth.** The ``routines`` table. Jobs are never persisted: at start-up, whenever this process
becomes the leader, on every change made through this process's API, and on every poll
(SCHEDULER_POLL_S), the scheduler reads each routine's next wake-up time (the departure of its next
occurrence, or the next retry of a waiting one) and keeps one APScheduler ``DateTrigger`` job per routine
at that time. The jobs are alarm clocks: when one rings, the scheduler looks at the database and handles
whatever is due then (``service.routines.firing.process_routine``). The occurrence times themselves come
from the routines' APScheduler triggers (``service.routines.schedule``).

**Exactly once.** Only the holder of the lease row ``scheduler_lease['routines']`` fires routines.
It takes the lease when it is free or lapsed, renews it every third of SCHEDULER_LEASE_S, and gives it
up on shutdown; a process that dies (kill -9) holds it until it lapses, then another takes over. Every
firing transaction starts with a *fence*: a conditional UPDATE that renews the lease only if this process
still holds it unexpired — in SQLite that also takes the database's write lock, so no other process can
take over (or fire) until the transaction has committed, and a process that lost the lease (paused,
clock jumped) fires nothing. Inside that transaction an occurrence is recorded under a unique
(routine, time) index and the routine's cursor is advanced, and its trip is created by the same
conditional chair claim as ``POST /navigate``. So one occurrence makes at most one trip, however many
processes share the database; and every occurrence is recorded — as a trip or with the reason there was
none — because the cursor only advances past an occurrence by recording it.

Lease times are compared with each process's own clock, so processes sharing a database must share a
clock (one host, or NTP-synchronised hosts: skew must stay well below SCHEDULER_LEASE_S).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import os
import socket
import threading
import uuid
from collections.abc import Callable
from typing import TYPE_CHECKING

from apscheduler.executors.pool import ThreadPoolExecutor
from apscheduler.jobstores.base import JobLookupError
from apscheduler.schedulers.background import BackgroundScheduler
from apscheduler.triggers.date import DateTrigger
from apscheduler.triggers.interval import IntervalTrigger
from sqlalchemy.orm import Session, sessionmaker

from service.cluster.service_leases import NotLeaderError, fence, release, try_acquire
from service.db import unit_of_work, utcnow
from service.routines import firing
from service.routines.eta import Estimator
from service.routines.schedule import zone
from service.settings import Settings

if TYPE_CHECKING:
    from service.control.client import ControlPlane

log = logging.getLogger(__name__)

LEASE_NAME = "routines"
_JOB_PREFIX = "routine-"


class RoutineScheduler:
    """Holds (or waits for) the lease and fires due routine occurrences; see the module docstring.

    ``poll(now)`` is one complete look at the database and can be called directly with any ``now``
    (tests do, without starting APScheduler); ``start()`` runs it every SCHEDULER_POLL_S and at each
    routine's wake-up time on APScheduler's single worker thread.
    """

    def __init__(
        self,
        settings: Settings,
        session_factory: sessionmaker[Session],
        control_plane: ControlPlane,
        estimator: Estimator,
        *,
        clock: Callable[[], dt.datetime] = utcnow,
        holder: str | None = None,
    ) -> None:
        self.settings = settings
        self.session_factory = session_factory
        self.control_plane = control_plane
        self.estimator = estimator
        self.clock = clock
        self.holder = holder or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._lease_s = settings.scheduler_lease_s
        self._renew_every = dt.timedelta(seconds=settings.scheduler_lease_s / 3)
        self._leader = False
        self._renewed_at: dt.datetime | None = None
        self._alarms: dict[int, dt.datetime] = {}
        self._lock = threading.RLock()
        self._aps: BackgroundScheduler | None = None

    @property
    def is_leader(self) -> bool:
        return self._leader

    # ----- life cycle ---------------------------------------------------------------------------------

    def start(self) -> None:
        for name in ("apscheduler.executors.default", "apscheduler.scheduler"):
            logger = logging.getLogger(name)
            if logger.level == logging.NOTSET:
                logger.setLevel(logging.WARNING)  # it logs every job run at INFO: one a second here
        aps = BackgroundScheduler(
            timezone=zone(self.settings.timezone),
            # One worker: every look at the database happens on one thread, in order.
            executors={"default": ThreadPoolExecutor(max_workers=1)},
            job_defaults={"coalesce": True, "max_instances": 1, "misfire_grace_time": None},
        )
        # Poll at least three times per lease, so a renewal never comes too late.
        every_s = min(self.settings.scheduler_poll_s, self.settings.scheduler_lease_s / 3)
        aps.add_job(
            self.poll,
            IntervalTrigger(seconds=every_s, timezone=dt.UTC),
            id="poll",
            name="routine scheduler poll",
            next_run_time=dt.datetime.now(dt.UTC),
        )
        aps.start()
        self._aps = aps
        log.info("routine scheduler started as %s", self.holder)

    def shutdown(self) -> None:
        """Stop the jobs (waiting for one that runs) and hand the lease back so another process takes over."""
        aps, self._aps = self._aps, None
        if aps is not None:
            aps.shutdown(wait=True)
        with self._lock:
            if self._leader:
                try:
                    with unit_of_work(self.session_factory) as session:
                        release(session, self.holder, LEASE_NAME)
                    log.info("routine scheduler lease released by %s", self.holder)
                except Exception:
                    log.exception("could not release the scheduler lease (it lapses by itself)")
            self._leader = False
            self._alarms.clear()

    def notify(self) -> None:
        """A routine changed in this process: look again now (callable from any thread)."""
        aps = self._aps
        if aps is not None and aps.running:
            aps.add_job(self.poll, id="poll-now", name="routine scheduler poll (change)", replace_existing=True)

    # ----- one look at the database -------------------------------------------------------------------

    def poll(self, now: dt.datetime | None = None) -> None:
        with self._lock:
            now = now or self.clock()
            try:
                if not self._hold_lease(now):
                    return
                self._refresh_etas(now)
                fires, wakes = self._wakes()
                due = sorted(routine_id for routine_id, wake in wakes.items() if wake <= now)
                for routine_id in due:
                    self.process(routine_id, now, fires.get(routine_id))
                if due:
                    _, wakes = self._wakes()
                self._set_alarms({routine_id: wake for routine_id, wake in wakes.items() if wake > now})
            except NotLeaderError:
                self._lose_lease("the lease was taken over")
            except Exception:
                log.exception("routine scheduler poll failed; retrying in %g s", self.settings.scheduler_poll_s)

    def process(self, routine_id: int, now: dt.datetime, fire_at: dt.datetime | None = None) -> None:
        """Handle what is due for one routine (made due at ``fire_at``), in one fenced transaction."""
        try:
            with unit_of_work(self.session_factory) as session:
                if not fence(session, self.holder, now, self._lease_s, LEASE_NAME):
                    raise NotLeaderError
                firing.process_routine(session, routine_id, self.control_plane, settings=self.settings, now=now,
                                         fire_at=fire_at)
        except NotLeaderError:
            raise
        except Exception:
            log.exception("routine %s: processing failed; it is tried again at the next poll", routine_id)

    # ----- internals ----------------------------------------------------------------------------------

    def _hold_lease(self, now: dt.datetime) -> bool:
        if self._leader and self._renewed_at is not None and now - self._renewed_at < self._renew_every:
            return True
        with unit_of_work(self.session_factory) as session:
            held = try_acquire(session, self.holder, now, self._lease_s, LEASE_NAME)
        if held:
            self._renewed_at = now
            if not self._leader:
                self._leader = True
                log.info("routine scheduler %s holds the lease: it fires routines now", self.holder)
            return True
        if self._leader:
            self._lose_lease("another process holds it")
        return False

    def _lose_lease(self, why: str) -> None:
        if self._leader:
            log.warning("routine scheduler %s lost the lease (%s): it stops firing routines", self.holder, why)
        self._leader = False
        self._renewed_at = None
        self._set_alarms({})

    def _refresh_etas(self, now: dt.datetime) -> None:
        try:
            with unit_of_work(self.session_factory) as session:
                firing.refresh_etas(session, self.estimator, now)
        except Exception:
            log.exception("could not refresh routine ETAs; the last estimates stay in use")

    def _wakes(self) -> tuple[dict[int, dt.datetime], dict[int, dt.datetime]]:
        """The routines' next fire times, and when to look at each (those, or an open occurrence's retry)."""
        with self.session_factory() as session:
            fires = firing.next_fire_times(session, self.settings)
            return fires, firing.wake_times(session, self.settings, fires)

    def _set_alarms(self, wakes: dict[int, dt.datetime]) -> None:
        """One DateTrigger job per routine at its (future) wake-up time; what is due now the poll handles."""
        aps = self._aps
        for routine_id in list(self._alarms):
            if routine_id not in wakes:
                del self._alarms[routine_id]
                if aps is not None:
                    with contextlib.suppress(JobLookupError):  # it rang and is gone
                        aps.remove_job(f"{_JOB_PREFIX}{routine_id}")
        for routine_id, wake in wakes.items():
            if self._alarms.get(routine_id) == wake:
                continue
            self._alarms[routine_id] = wake
            if aps is not None:
                aps.add_job(
                    self.poll,
                    DateTrigger(run_date=wake, timezone=dt.UTC),
                    id=f"{_JOB_PREFIX}{routine_id}",
                    name=f"routine {routine_id} due",
                    replace_existing=True,
                )
