"""Floor ownership: which process drives which floor, when several service processes share a database.

**Why floors.** The chairs of one floor are driven by one ``planner.Fleet`` (they must see each other
tick by tick), so a floor is the unit of ownership: exactly one live process drives all its chairs.

**Why a lease row, not an advisory lock.** A PostgreSQL advisory lock is held by a connection: it frees
itself when the holder's connection drops (quick fail-over) but it exists only on PostgreSQL, ties up a
connection per process, and says nothing when the holder is alive but stalled with its connection open. A
lease row with a heartbeat works the same on SQLite and PostgreSQL, shows who drives what (and since when),
expires by time — so a holder cut off from the database knows *by its own clock* when it must stop driving
— and is the same mechanism as the routine scheduler's lease. Its cost is a write per process every
``FLOOR_LEASE_S``/4 and a fail-over that waits out the lease (3 s by default: the chairs of a dead process
have stopped by their own command hold time long before).

**How it runs.** A thread per process (this class), with its own connection, never the control plane's
loop:

1. Renews this process's leases every quarter lease; a lease it failed to renew for three quarters of
   the lease (database unreachable, process stalled) is given up *before* anyone else can take it: the
   floor's trips end ``interrupted`` and its chairs stop.
2. Takes every floor that has a queued or running trip and no live owner (free, lapsed, or held by a
   process on this host that no longer exists); taking a floor ends the previous owner's running trips
   ``interrupted`` with the reason and stops their chairs, and re-queues the trips it had not started.
3. Hands this process's floors' queued trips that no process has taken to the control plane.
4. Carries out control requests (stop, cancel, new chair, new link) that other processes posted for this
   process's floors.

It wakes when a trip is queued or a request posted: on PostgreSQL by LISTEN/NOTIFY (the notification is
sent in the request's own transaction), otherwise by polling every ``CLUSTER_POLL_S``; a request handled by
this very process wakes it at once. On shutdown it hands its not-yet-started trips back and releases its
leases, so another process takes the floors at once.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import math
import threading
import time
from typing import TYPE_CHECKING, Any, Protocol

from sqlalchemy.orm import Session, sessionmaker

from service.cluster import leases
from service.db import unit_of_work, utcnow
from service.db_guard import public_text
from service.settings import Settings

if TYPE_CHECKING:
    from service.control.metrics import ControlPlaneMetrics

log = logging.getLogger(__name__)

#: Renew the leases this often, as a share of the lease.
RENEW_SHARE = 0.25
#: Stop driving a floor whose lease has not been renewed for this share of the lease.
SELF_FENCE_SHARE = 0.75
#: Seconds of control requests re-read on every look (ids are not committed in order).
REQUEST_WINDOW_S = 30.0
#: A process that holds more floors than its share gives up at most one idle floor this many leases apart.
REBALANCE_EVERY_LEASES = 1.0
#: The first wait before a failed LISTEN connection is made again, and the longest (doubling between), s.
LISTEN_RETRY_FIRST_S = 0.5
LISTEN_RETRY_MAX_S = 30.0
#: A process that drives more floors than another live one leaves a floor nobody holds to it this long
#: (s) before taking it itself: floors spread over the processes, and none waits longer than this for a driver.
BALANCE_GRACE_S = 0.5


class DrivenFloors(Protocol):
    """What the floor ownership needs of the control plane whose floors it holds (``LocalControlPlane``)."""

    owner: str  # the process identity the leases are held under
    metrics: ControlPlaneMetrics
    lease_problem: str | None  # why the last renewal failed (None after one that succeeded)

    def set_floor_deadlines(self, deadlines: dict[int, float]) -> None: ...

    def drop_floor(self, floorplan_id: int, why: str | None = None) -> None: ...

    def drives_on(self, floorplan_id: int) -> bool: ...

    def submit_local(self, trip_id: int, chair_id: int, floorplan_id: int) -> None: ...

    def link_snapshot(self, floors: set[int]) -> dict[int, dict[str, dict[str, Any]]]: ...

    # what other processes ask of this one through the database (control requests)
    def emergency_stop(self, chair_id: int, reason: str) -> bool: ...

    def cancel_trip(self, trip_id: int, reason: str) -> bool: ...

    def place_stored_chair(self, floorplan_id: int, chair_id: int) -> None: ...

    def bridge_changed(self, chair_id: int, floorplan_id: int | None = None) -> None: ...


class FloorOwnership:
    def __init__(self, settings: Settings, session_factory: sessionmaker[Session],
                 control_plane: DrivenFloors) -> None:
        self.settings = settings
        self.lease_s = settings.floor_lease
        self.poll_s = settings.cluster_poll_s
        self._session_factory = session_factory
        self.control_plane = control_plane
        self.holder = control_plane.owner
        # The floors this process holds, each until when it may drive it (monotonic s): a quarter of a lease
        # before the lease it last wrote for that floor lapses. The control plane gets a copy at every change.
        self._deadlines: dict[int, float] = {}
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name="floor-ownership", daemon=True)
        self._next_renew = 0.0
        self._handled: dict[int, float] = {}  # control request id → monotonic time handled
        # When this process took each floor: a request posted before was for the previous owner, who acted
        # on it or died (then taking the floor stopped its chairs) — replaying it could stop a chair since
        # released.
        self._taken_at: dict[int, dt.datetime] = {}
        self._with_links: set[int] = set()  # floors whose row holds links written by this process
        self._deferred: dict[int, float] = {}  # free floors left to a process with fewer, since (monotonic)
        self._last_prune = 0.0
        self._next_rebalance = 0.0
        self._look_began: float | None = None
        # The LISTEN connection (PostgreSQL), made again with back-off when it fails, on a thread of its own: a
        # connection attempt to a database that does not answer must not hold up the renewals.
        self._listener: Any = None
        self._listener_lock = threading.Lock()
        self._listen_retry_s = LISTEN_RETRY_FIRST_S
        self._next_listen = 0.0
        self._listening: threading.Thread | None = None
        self.listen_connections = 0  # LISTEN connections made, for the tests

    # ----- life cycle -----------------------------------------------------------------------------

    def start(self) -> None:
        """First look synchronously (start-up recovery: floors of dead processes are taken now), then the
        thread."""
        self._listener = self._listen()
        self.step()
        self._thread.start()

    def wake(self) -> None:
        """Something for this process to look at now (a trip queued on a floor it may take)."""
        self._wake.set()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop looking; the control plane has already handed back its unstarted trips. Release every lease so
        another process takes the floors at once (it is told on PostgreSQL)."""
        self._stopping.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        try:
            with unit_of_work(self._session_factory) as session:
                released = leases.release_floors(session, self.holder)
                leases.leave(session, self.holder, utcnow(), self.lease_s)
            if released:
                log.info("released floors %s", sorted(released))
        except Exception:
            log.exception("could not release the floor leases; they lapse in %.0f s", self.lease_s)
        self._deadlines = {}
        if self._listener is not None:
            with contextlib.suppress(Exception):
                self._listener.close()

    # ----- one look ---------------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stopping.is_set():
            self._wait()
            if self._stopping.is_set():
                break
            try:
                self.step()
            except Exception as error:
                self.control_plane.metrics.ownership_failures.inc()
                # Said on the trips of a floor given up for it: in the service's own words (no host or port).
                self.control_plane.lease_problem = ("the database refused or did not answer the renewal "
                                                    f"({public_text(error)})")
                log.exception("floor ownership: a look at the database failed; trying again")

    def looking_for(self) -> float:
        """Seconds the look under way has taken so far (0 when none is): a database that does not answer."""
        began = self._look_began
        return 0.0 if began is None else time.monotonic() - began

    def step(self) -> None:
        self._look_began = time.monotonic()
        try:
            self._step()
        finally:
            self._look_began = None

    def _step(self) -> None:
        monotonic = time.monotonic()
        now = utcnow()
        taken: list[leases.Takeover] = []
        renewed: set[int] | None = None
        lost: dict[int, str | None] = {}  # floors this process held whose renewal came too late → their holder now
        with unit_of_work(self._session_factory) as session:
            if monotonic >= self._next_renew:
                leases.heartbeat(session, self.holder, now)
                renewed = leases.renew_floors(session, self.holder, now, self.lease_s)
                lost = {floorplan_id: leases.lease_of(session, floorplan_id)[0]
                        for floorplan_id in set(self._deadlines) - renewed}
                # The bridged chairs' links, for the other processes to show (only this one has them open).
                links: dict[int, dict[str, dict[str, Any]] | None] = dict(self.control_plane.link_snapshot(renewed))
                for floorplan_id in self._with_links - set(links):
                    if floorplan_id in renewed:
                        links[floorplan_id] = None
                leases.publish_links(session, self.holder, links)
                self._with_links = {f for f, states in links.items() if states}
            held = set(self._deadlines) if renewed is None else renewed
            wanted = sorted(leases.floors_with_work(session) - held)
            counts = leases.floors_held(session, now, self.lease_s) if wanted else {}
            others = [n for holder, n in counts.items() if holder != self.holder]
            fewest = min(others) if others else None
            for floorplan_id in set(self._deferred) - set(wanted):
                del self._deferred[floorplan_id]  # taken by another, or its work is done
            for floorplan_id in wanted:
                busier = fewest is not None and len(held) + len(taken) > fewest
                if busier and leases.lease_of(session, floorplan_id)[0] is None:
                    # Nobody holds it: a process with fewer floors may take it; take it only if none has soon.
                    first = self._deferred.setdefault(floorplan_id, monotonic)
                    if monotonic - first < BALANCE_GRACE_S:
                        continue  # looked at again within the poll interval
                self._deferred.pop(floorplan_id, None)
                got, previous, how = leases.try_take_floor(session, floorplan_id, self.holder, now, self.lease_s)
                if got:
                    taken.append(leases.take_over(session, floorplan_id, self.holder, previous, now, how))
            if renewed is not None and monotonic >= self._next_rebalance:
                self._next_rebalance = monotonic + REBALANCE_EVERY_LEASES * self.lease_s
                spare = self._spare_floor(session, now, renewed)
                if spare is not None:
                    # Out of the control plane's hands first (nothing moves there), then free for whoever gets
                    # work on it.
                    self.control_plane.drop_floor(spare, "the floor was left to a process with fewer floors")
                    leases.release_floors(session, self.holder, [spare])
                    renewed.discard(spare)
                    self._taken_at.pop(spare, None)
                    log.info("left idle floor %s to a process with fewer floors", spare)
        # Committed: only now are the leases written ours (a failed commit leaves the old deadline to run out).
        deadline = monotonic + SELF_FENCE_SHARE * self.lease_s
        if renewed is not None:
            problem, self.control_plane.lease_problem = self.control_plane.lease_problem, None
            for floorplan_id, holder in lost.items():
                # Renewed, but not this one: its lease had lapsed (this process's chairs there have stopped).
                self._taken_at.pop(floorplan_id, None)
                if holder is not None and holder != self.holder:
                    why = (f"another process ({holder}) holds the floor's lease now: this process renewed it too "
                           "late (its lease had run out)")
                else:
                    why = (f"this process's lease on the floor ran out before it could be renewed "
                           f"({problem or 'this process stalled'}); nobody else took the floor")
                self.control_plane.drop_floor(floorplan_id, why)
            self._deadlines = dict.fromkeys(renewed, deadline)
            self._next_renew = monotonic + RENEW_SHARE * self.lease_s
        for takeover in taken:
            self._deadlines[takeover.floorplan_id] = deadline
            self._taken_at[takeover.floorplan_id] = now
            self.control_plane.metrics.floor_takeovers.inc()
            log.warning("took floor %s (previous owner %s): %d running trip(s) interrupted, %d queued taken on",
                        takeover.floorplan_id, takeover.previous_holder or "none", len(takeover.interrupted),
                        len(takeover.requeued))
        # A floor just taken is the control plane's only once the trips queued on it are handed over, oldest first: a
        # trip asked for meanwhile would otherwise start first (the control plane starts trips of floors it owns at
        # once), and its pre-flight would take the chairs of the earlier trips, not yet leaving, for parked.
        fresh = {takeover.floorplan_id for takeover in taken}
        self.control_plane.set_floor_deadlines({f: d for f, d in self._deadlines.items() if f not in fresh})
        if not self._deadlines:
            return
        try:
            queued, requests = self._floor_work(now, monotonic)
            for trip_id, chair_id, floorplan_id in queued:
                self.control_plane.submit_local(trip_id, chair_id, floorplan_id)
        finally:
            if fresh:
                self.control_plane.set_floor_deadlines(dict(self._deadlines))
        for request in requests:
            if request.id in self._handled:
                continue
            self._handled[request.id] = monotonic
            self._carry_out(request)
        for request_id, at in list(self._handled.items()):
            if monotonic - at > 2 * REQUEST_WINDOW_S:
                del self._handled[request_id]

    def _spare_floor(self, session: Session, now: dt.datetime, mine: set[int]) -> int | None:
        """An idle floor this process should give up so that floors spread again (after a fail-over the survivor
        holds them all; a process that comes back holds none): only while this process holds more than its share
        and two more than the live process with the fewest, and only a floor with no trip on it — no chair on it
        moves or is about to. None when there is none to give."""
        counts = leases.floors_held(session, now, self.lease_s)
        others = [n for holder, n in counts.items() if holder != self.holder]
        if not others:
            return None
        share = math.ceil(leases.floor_count(session) / (len(others) + 1))
        if len(mine) <= share or len(mine) - min(others) < 2:
            return None
        busy = leases.floors_with_work(session)
        # Floors whose bridged chairs' links this process keeps open go last: giving one up closes the links.
        idle = sorted((bool(self.control_plane.link_snapshot({f})), f) for f in mine
                      if f not in busy and not self.control_plane.drives_on(f))
        return idle[0][1] if idle else None

    def _floor_work(self, now: dt.datetime, monotonic: float) -> tuple[list[tuple[int, int, int]], list[Any]]:
        """This process's floors' queued trips nobody has taken (oldest first), and the requests for them."""
        with unit_of_work(self._session_factory) as session:
            queued = leases.unowned_queued_trips(session, self._deadlines)
            window = now - dt.timedelta(seconds=REQUEST_WINDOW_S)
            since = {floor: max(window, self._taken_at.get(floor, window)) for floor in self._deadlines}
            requests = leases.requests_since(session, since, self.holder)
            if monotonic - self._last_prune > 60.0:
                self._last_prune = monotonic
                leases.prune_requests(session, now)
        return queued, requests

    def _carry_out(self, request: Any) -> None:
        control_plane = self.control_plane
        log.info("control request %s from %s: %s chair %s trip %s", request.id, request.sender, request.kind,
                 request.chair_id, request.trip_id)
        try:
            if request.kind == "stop" and request.chair_id is not None:
                control_plane.emergency_stop(request.chair_id, request.reason or "emergency stop")
            elif request.kind == "cancel" and request.trip_id is not None:
                control_plane.cancel_trip(request.trip_id, request.reason or "cancelled by a caregiver")
            elif request.kind == "place" and request.chair_id is not None:
                control_plane.place_stored_chair(request.floorplan_id, request.chair_id)
            elif request.kind == "link" and request.chair_id is not None:
                control_plane.bridge_changed(request.chair_id)
        except Exception:
            log.exception("control request %s (%s) failed", request.id, request.kind)

    # ----- waking up --------------------------------------------------------------------------------

    def _listen(self) -> Any:
        """A connection LISTENing on the channel (PostgreSQL), or None (poll only; tried again later)."""
        url = self.settings.database_url
        if not url.startswith("postgresql"):
            return None
        try:
            import psycopg

            from service.db import libpq_url
            from service.db_guard import postgres_connect_args

            bounds = postgres_connect_args(connect_timeout_s=self.settings.db_connect_timeout_s,
                                           statement_timeout_ms=None, lock_timeout_ms=None, application_name=None)
            connection = psycopg.connect(libpq_url(url), autocommit=True, **bounds)
            connection.execute(f"LISTEN {leases.CHANNEL}")
        except Exception as error:
            log.warning("could not LISTEN for floor work (%s); polling every %.2f s, and trying again in %.1f s",
                        public_text(error), self.poll_s, self._listen_retry_s)
            self._next_listen = time.monotonic() + self._listen_retry_s
            self._listen_retry_s = min(LISTEN_RETRY_MAX_S, 2 * self._listen_retry_s)
            return None
        self._listen_retry_s = LISTEN_RETRY_FIRST_S
        self.listen_connections += 1
        return connection

    def _listen_again(self) -> None:
        """On a thread of its own: a new LISTEN connection, handed over when made."""
        connection = self._listen()
        with self._listener_lock:
            if connection is not None and (self._listener is not None or self._stopping.is_set()):
                with contextlib.suppress(Exception):
                    connection.close()
                return
            if connection is not None:
                log.info("LISTENing for floor work again")
                self._listener = connection

    def _maybe_listen_again(self) -> None:
        if (self._listener is not None or not self.settings.database_url.startswith("postgresql")
                or time.monotonic() < self._next_listen or self._stopping.is_set()):
            return
        if self._listening is not None and self._listening.is_alive():
            return
        self._listening = threading.Thread(target=self._listen_again, name="floor-listen", daemon=True)
        self._listening.start()

    def _wait(self) -> None:
        deadline = time.monotonic() + self.poll_s
        self._maybe_listen_again()
        while not self._wake.is_set() and not self._stopping.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                break
            with self._listener_lock:
                listener = self._listener
            if listener is None:
                self._wake.wait(left)
                continue
            try:
                if any(True for _ in listener.notifies(timeout=min(left, 0.05), stop_after=1)):
                    break
            except Exception as error:
                log.warning("the LISTEN connection failed (%s); polling, and LISTENing again in %.1f s",
                            public_text(error), self._listen_retry_s)
                with contextlib.suppress(Exception):
                    listener.close()
                with self._listener_lock:
                    self._listener = None
                self._next_listen = time.monotonic() + self._listen_retry_s
                self._listen_retry_s = min(LISTEN_RETRY_MAX_S, 2 * self._listen_retry_s)
        self._wake.clear()
