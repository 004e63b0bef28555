"""Floor leases and control requests: functions on a session, so tests can drive them with any clock.

A floor's lease row names the one process that drives its chairs until ``expires_at``. Taking it is a
compare-and-set on (holder, expires_at) as read, so of two processes racing for a lapsed lease exactly
one wins; renewing it is an UPDATE that matches only while it is still ours and unexpired. Lease times
are compared with each process's own clock: processes sharing a database must share a clock (one host, or
NTP-synchronised hosts, skew well below the lease).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
import os
import secrets
import socket
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from sqlalchemy import delete, func, or_, select, text, update
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import Session

from service.chairs.models import ChairRecord, ChairStatus
from service.cluster.models import ClusterMemberRecord, ControlRequestRecord, FloorLeaseRecord
from service.events import log as events
from service.trips.models import ACTIVE_TRIP_STATUSES, TripRecord, TripStatus

log = logging.getLogger(__name__)

#: The PostgreSQL channel every process listens on: "trip <floor>", "request <floor>", "released <floor>".
CHANNEL = "wheelchair_nav"

#: Control requests older than this (s) are deleted; their owner has long acted on them (or died).
REQUEST_KEEP_S = 600.0
#: How a floor's previous holder is known to have gone when its process is gone from this very node.
HOW_DEAD_HERE = "its process no longer exists on this host"
#: The words a trip's reason ends with when a floor's new owner ended it (``take_over``).
TAKEN_OVER_BY = "the floor was taken over by"


@dataclass(frozen=True)
class Takeover:
    """A floor this process has just taken: from whom, and what that ended."""

    floorplan_id: int
    previous_holder: str | None
    interrupted: tuple[int, ...]  # running trips of the previous holder, now interrupted
    requeued: tuple[int, ...]  # its queued trips (their chairs never moved), now this process's to start


#: Longest host name kept whole in a process identity; longer ones are shortened with a hash (the trip's
#: `owner` column holds 100 characters, the lease's `holder` 200).
HOST_PART_MAX = 64


def host_part(node_name: str | None = None) -> str:
    """This host, as process identities name it: ``node_name`` (the NODE_NAME setting) or the host name,
    shortened with a hash of it past HOST_PART_MAX characters (some platforms allow 255), without ':' (the
    identity's separator)."""
    host = (node_name or socket.gethostname()).replace(":", "_")
    if len(host) > HOST_PART_MAX:
        host = host[:HOST_PART_MAX - 9] + "~" + hashlib.sha256(host.encode()).hexdigest()[:8]
    return host


def process_identity(node_name: str | None = None) -> str:
    """Who this process is, for trip owners and lease holders: node (host), pid and a random token (a pid
    comes back after a restart; the token tells the two lives apart). At most HOST_PART_MAX + 30 characters."""
    return f"{host_part(node_name)}:{os.getpid()}:{secrets.token_hex(4)}"


def holder_is_dead_here(holder: str | None, here: str | None = None) -> bool:
    """True when ``holder`` names a process on this node (``here``, as process identities name it; default
    this host) that no longer exists (kill -9, then a restart): its lease need not be waited out. A process
    on another node is judged by its lease only."""
    if not holder:
        return False
    parts = holder.split(":")
    if len(parts) < 3 or parts[0] != (here if here is not None else host_part()):
        return False
    try:
        pid = int(parts[1])
    except ValueError:
        return False
    if pid == os.getpid():
        return False  # ourselves, under another token: not dead, and not ours either
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False  # exists, someone else's
    return False


def fence_name(holder: str) -> str:
    """The PostgreSQL ``application_name`` of ``holder``'s control-plane connections (the control plane's writer and the
    floor leases'): what a process taking one of its floors over terminates (``fence_out``). A hash, since
    identities may be longer than the 63 bytes PostgreSQL keeps of the name."""
    return f"wheelchair-nav control {hashlib.sha256(holder.encode()).hexdigest()[:16]}"


_TERMINATE = text("SELECT count(*) FILTER (WHERE pg_terminate_backend(pid)) FROM pg_stat_activity "
                  "WHERE application_name = :name AND pid <> pg_backend_pid()")


def fence_out(session: Session, holder: str) -> int:
    """End every control-plane session of ``holder``, whose lease has lapsed, before its floor is taken
    (PostgreSQL; elsewhere nothing: SQLite has one writer at a time). A holder that stalled (SIGSTOP, a frozen
    VM, a partition) may wake inside a transaction begun before: it would commit samples and poses onto trips
    the new owner has ended — a check of ownership before a write is stale by the commit — and the row locks it
    holds would keep the new owner waiting for as long as it stays frozen. A terminated session's transaction
    is rolled back; the holder's writer retries on a new connection, where the ownership check stops it.
    Returns the sessions terminated (0 also when this role may not terminate them: that is logged)."""
    if session.get_bind().dialect.name != "postgresql":
        return 0
    try:
        with session.begin_nested():
            return int(session.scalar(_TERMINATE, {"name": fence_name(holder)}) or 0)
    except DBAPIError as error:
        log.warning("could not end the sessions of %s, whose lease lapsed: %s", holder, error)
        return 0


def notify(session: Session, message: str) -> None:
    """Tell every process listening (PostgreSQL: delivered when the transaction commits; elsewhere
    nothing: the others poll)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(select(func.pg_notify(CHANNEL, message)))


def lease_of(session: Session, floorplan_id: int) -> tuple[str | None, dt.datetime | None]:
    row = session.get(FloorLeaseRecord, floorplan_id, populate_existing=True)
    return (None, None) if row is None else (row.holder, row.expires_at)


def floors_held(session: Session, now: dt.datetime, lease_s: float) -> dict[str, int]:
    """The live processes — members seen within a lease, and holders of unexpired leases — and how many
    floors each drives (0 for a member that drives none yet)."""
    table = FloorLeaseRecord
    rows = session.execute(select(table.holder, func.count()).where(table.holder.is_not(None), table.expires_at > now)
                           .group_by(table.holder))
    counts = {holder: count for holder, count in rows if holder is not None}
    recent = now - dt.timedelta(seconds=lease_s)
    for holder in session.scalars(select(ClusterMemberRecord.holder).where(ClusterMemberRecord.seen_at > recent)):
        counts.setdefault(holder, 0)
    return counts


def floor_count(session: Session) -> int:
    """Floors with a lease row, held or free: the floors there are to spread over the processes."""
    return int(session.scalar(select(func.count()).select_from(FloorLeaseRecord)) or 0)


def heartbeat(session: Session, holder: str, now: dt.datetime) -> None:
    """``holder`` is alive (with every renewal): a member for the spreading of floors."""
    updated = session.execute(update(ClusterMemberRecord).where(ClusterMemberRecord.holder == holder)
                              .values(seen_at=now).execution_options(synchronize_session=False))
    if not updated.rowcount:  # type: ignore[attr-defined]
        session.add(ClusterMemberRecord(holder=holder, started_at=now, seen_at=now))


def leave(session: Session, holder: str, now: dt.datetime, lease_s: float) -> None:
    """``holder`` stops (SIGTERM): no longer a member; members unseen for long are cleared away too."""
    stale = now - dt.timedelta(seconds=max(60.0, 10 * lease_s))
    session.execute(delete(ClusterMemberRecord).where(
        or_(ClusterMemberRecord.holder == holder, ClusterMemberRecord.seen_at < stale)))


def try_take_floor(session: Session, floorplan_id: int, holder: str, now: dt.datetime, lease_s: float
                   ) -> tuple[bool, str | None, str]:
    """Take the floor's lease if it is free, lapsed, ours or held by a process known dead; returns
    (taken, previous holder, how the previous holder's hold ended)."""
    current, expires_at = lease_of(session, floorplan_id)
    expires = now + dt.timedelta(seconds=lease_s)
    if current == holder and expires_at is not None and expires_at > now:
        return True, holder, "ours"
    # A holder known dead is said so even when its lease has lapsed too (a restart slower than the lease).
    if current is None:
        how = "nobody held the floor"
    elif current == holder:
        # Its own lease, lapsed (the database was away): taken like any lapsed lease, by compare-and-set — another
        # process may be taking it at this moment, and only one of the two may win.
        how = "this process's own lease on the floor had lapsed"
    elif holder_is_dead_here(current, holder.split(":")[0]):
        how = HOW_DEAD_HERE
    elif expires_at is None or expires_at <= now:
        how = "its lease on the floor lapsed"
    else:
        return False, current, "held"
    if current is not None and current != holder:
        fence_out(session, current)  # before the compare-and-set: its open transaction may lock the lease row
    table = FloorLeaseRecord
    if session.get(FloorLeaseRecord, floorplan_id) is None:
        try:
            with session.begin_nested():
                session.add(FloorLeaseRecord(floorplan_id=floorplan_id, holder=holder, acquired_at=now,
                                             renewed_at=now, expires_at=expires, handovers=0))
            return True, None, how
        except IntegrityError:
            return False, None, "held"  # another process inserted it first
    # Compare-and-set on what we read: a holder that renewed meanwhile (or a rival that won) keeps it.
    same_holder = table.holder.is_(None) if current is None else table.holder == current
    same_expiry = table.expires_at.is_(None) if expires_at is None else table.expires_at == expires_at
    result = session.execute(
        update(table)
        .where(table.floorplan_id == floorplan_id, same_holder, same_expiry)
        .values(holder=holder, acquired_at=now, renewed_at=now, expires_at=expires, handovers=table.handovers + 1)
        .execution_options(synchronize_session=False)
    )
    return result.rowcount == 1, current, how  # type: ignore[attr-defined]


def renew_floors(session: Session, holder: str, now: dt.datetime, lease_s: float) -> set[int]:
    """Renew every lease ``holder`` still holds unexpired; returns those floors (the others are lost)."""
    table = FloorLeaseRecord
    session.execute(
        update(table)
        .where(table.holder == holder, table.expires_at > now)
        .values(renewed_at=now, expires_at=now + dt.timedelta(seconds=lease_s))
        .execution_options(synchronize_session=False)
    )
    return set(session.scalars(select(table.floorplan_id).where(table.holder == holder, table.expires_at > now)))


def publish_links(session: Session, holder: str, links: dict[int, dict[str, dict[str, object]] | None]) -> None:
    """Write the links of the bridged chairs on ``holder``'s floors (None clears a floor's), for any process
    to show; only on rows ``holder`` still holds."""
    table = FloorLeaseRecord
    for floorplan_id, states in links.items():
        session.execute(update(table).where(table.floorplan_id == floorplan_id, table.holder == holder)
                        .values(links=states).execution_options(synchronize_session=False))


def floor_links(session: Session, floorplan_id: int) -> tuple[str | None, dt.datetime | None, dict[str, object]]:
    """The floor's holder, when it last renewed (and wrote the links), and its chairs' links by chair id."""
    row = session.get(FloorLeaseRecord, floorplan_id)
    if row is None:
        return None, None, {}
    return row.holder, row.renewed_at, dict(row.links or {})


def release_floors(session: Session, holder: str, floors: Iterable[int] | None = None) -> list[int]:
    """Give up ``holder``'s leases (all, or those of ``floors``) so another process takes them at once."""
    table = FloorLeaseRecord
    conditions = [table.holder == holder]
    if floors is not None:
        conditions.append(table.floorplan_id.in_(list(floors)))
    released = list(session.scalars(select(table.floorplan_id).where(*conditions)))
    if released:
        session.execute(update(table).where(*conditions).values(holder=None, expires_at=None)
                        .execution_options(synchronize_session=False))
        for floorplan_id in released:
            notify(session, f"released {floorplan_id}")
    return released


def floors_with_work(session: Session) -> set[int]:
    """Floors with a queued or running trip: each needs a live owner."""
    return set(session.scalars(
        select(TripRecord.floorplan_id).where(TripRecord.status.in_(ACTIVE_TRIP_STATUSES)).distinct()))


def take_over(session: Session, floorplan_id: int, holder: str, previous: str | None, now: dt.datetime,
              how: str = "its lease on the floor lapsed") -> Takeover:
    """What a floor's new owner does first, in the transaction that took the lease: the running trips of
    any other process end ``interrupted`` and their chairs ``stopped`` (nobody knows what became of the
    rider since; a caregiver checks and releases — never drive on silently); queued trips another process
    had taken but not started (their chairs never moved) become this process's to start; a chair left
    ``busy`` without a trip is stopped the same way."""
    trips = TripRecord
    who = previous or "none recorded"
    running = session.execute(select(trips.id, trips.chair_id, trips.owner).where(
        trips.floorplan_id == floorplan_id, trips.status == TripStatus.RUNNING.value,
        or_(trips.owner.is_(None), trips.owner != holder))).all()
    # What the taker knows: a process of its own node that no longer exists stopped; any other let its lease lapse
    # — stopped, stalled, or cut off from the database (then it stops its chairs itself, and adds its own account
    # of what happened to the trip when it can: TripStore.finish).
    dead = how == HOW_DEAD_HERE
    if dead:
        what = f"stopped while the trip was running ({how})"
    else:
        what = (f"did not renew its lease on the floor in time ({how}: that process stopped, stalled, or could not "
                "reach the database)")
    interrupted: list[tuple[int, int]] = []
    for trip_id, chair_id, owner in running:
        # Only while still running: its driver may be writing its own ending at this moment, and that one stands.
        ended = session.execute(
            update(trips).where(trips.id == trip_id, trips.status == TripStatus.RUNNING.value)
            .values(status=TripStatus.INTERRUPTED.value,
                    reason=f"the service process driving it ({owner or who}) {what}; {TAKEN_OVER_BY} {holder}",
                    finished_at=now, eta_s=None, waiting_for=None)
            .execution_options(synchronize_session=False))
        if ended.rowcount == 1:  # type: ignore[attr-defined]
            interrupted.append((trip_id, chair_id))
    requeued = list(session.scalars(select(trips.id).where(
        trips.floorplan_id == floorplan_id, trips.status == TripStatus.QUEUED.value,
        trips.owner.is_not(None), trips.owner != holder)))
    if requeued:
        session.execute(update(trips).where(trips.id.in_(requeued), trips.status == TripStatus.QUEUED.value)
                        .values(owner=None).execution_options(synchronize_session=False))
    active_chairs = select(trips.chair_id).where(trips.status.in_(ACTIVE_TRIP_STATUSES))
    stranded = set(session.scalars(select(ChairRecord.id).where(
        ChairRecord.floorplan_id == floorplan_id, ChairRecord.status == ChairStatus.BUSY.value,
        ChairRecord.id.not_in(active_chairs))))
    stranded.update(chair_id for _, chair_id in interrupted)
    if stranded:
        session.execute(
            update(ChairRecord).where(ChairRecord.id.in_(stranded)).values(
                status=ChairStatus.STOPPED.value,
                status_reason=f"the service process driving the chair {'stopped' if dead else 'lost its floor'} "
                "during a trip; check the rider, then release the chair",
                updated_at=now)
            .execution_options(synchronize_session=False))
    events.trips_changed(session, [trip_id for trip_id, _ in interrupted])
    events.chairs_changed(session, stranded)
    session.flush()
    return Takeover(floorplan_id, previous, tuple(trip_id for trip_id, _ in interrupted), tuple(requeued))


def unowned_queued_trips(session: Session, floors: Iterable[int]) -> list[tuple[int, int, int]]:
    """(trip, chair, floor) of queued trips on ``floors`` that no process has taken yet, oldest first."""
    floor_ids = list(floors)
    if not floor_ids:
        return []
    trips = TripRecord
    rows = session.execute(select(trips.id, trips.chair_id, trips.floorplan_id).where(
        trips.floorplan_id.in_(floor_ids), trips.status == TripStatus.QUEUED.value, trips.owner.is_(None))
        .order_by(trips.id))
    return [(row[0], row[1], row[2]) for row in rows if row[2] is not None]


def post_request(session: Session, floorplan_id: int, kind: str, sender: str, *, chair_id: int | None = None,
                 trip_id: int | None = None, reason: str | None = None) -> None:
    """Ask the floor's owner (whoever it is) to act; it reads the request within its poll interval, or at
    once on PostgreSQL."""
    session.add(ControlRequestRecord(floorplan_id=floorplan_id, kind=kind, chair_id=chair_id, trip_id=trip_id,
                                     reason=reason, sender=sender))
    session.flush()
    notify(session, f"request {floorplan_id}")


def requests_since(session: Session, since: dict[int, dt.datetime], sender: str) -> list[Any]:
    """Requests by other processes for each floor of ``since`` created since its time, oldest first (the
    caller keeps the ids it has handled: ids are not committed in order, so a window of time is read, not an
    id cursor)."""
    if not since:
        return []
    table = ControlRequestRecord
    # Plain rows (the record's columns by name), not ORM objects: read ten times a second on the control
    # plane's process, whose interpreter lock is the ticks' too.
    rows = session.execute(select(*table.__table__.columns).where(
        table.created_at >= min(since.values()), table.floorplan_id.in_(list(since)), table.sender != sender)
        .order_by(table.id))
    return [row for row in rows if row.created_at >= since[row.floorplan_id]]


def prune_requests(session: Session, now: dt.datetime) -> None:
    session.execute(delete(ControlRequestRecord).where(
        ControlRequestRecord.created_at < now - dt.timedelta(seconds=REQUEST_KEEP_S)))
