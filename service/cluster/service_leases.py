"""Leases on a job only one service process at a time may do — firing routines (``routines``), delivering
webhooks (``webhooks``) — in the ``scheduler_lease`` table: a holder until ``expires_at``, renewed by it, taken
over by another once it lapses. Functions on a session, so tests can drive them with any clock.

Lease times are compared with each process's own clock, so processes sharing a database must share a clock
(one host, or NTP-synchronised hosts: skew must stay well below the lease).
"""

from __future__ import annotations

import datetime as dt

from sqlalchemy import case, or_, update
from sqlalchemy.orm import Session

from service.cluster.models import ServiceLeaseRecord


class NotLeaderError(Exception):
    """The lease is no longer ours: nothing may be fired."""


def lease_holder(session: Session, name: str) -> tuple[str | None, dt.datetime | None]:
    row = session.get(ServiceLeaseRecord, name, populate_existing=True)
    return (None, None) if row is None else (row.holder, row.expires_at)


def try_acquire(session: Session, holder: str, now: dt.datetime, lease_s: float, name: str) -> bool:
    """Take or renew the lease ``name`` for ``holder`` if it is ours, free or lapsed at
    ``now``; True when we hold it."""
    current, expires_at = lease_holder(session, name)
    if current is not None and current != holder and expires_at is not None and expires_at > now:
        return False  # held by another process (checked without a write: cheap for standbys)
    table = ServiceLeaseRecord
    result = session.execute(
        update(table)
        .where(
            table.name == name,
            or_(table.holder == holder, table.holder.is_(None), table.expires_at.is_(None), table.expires_at <= now),
        )
        .values(
            holder=holder,
            acquired_at=case((table.holder == holder, table.acquired_at), else_=now),
            renewed_at=now,
            expires_at=now + dt.timedelta(seconds=lease_s),
        )
        .execution_options(synchronize_session=False)
    )
    if result.rowcount == 1:  # type: ignore[attr-defined]
        return True
    if session.get(ServiceLeaseRecord, name) is None:  # the migration seeds it; be robust anyway
        session.add(
            ServiceLeaseRecord(
                name=name,
                holder=holder,
                acquired_at=now,
                renewed_at=now,
                expires_at=now + dt.timedelta(seconds=lease_s),
            )
        )
        session.flush()
        return True
    return False


def fence(session: Session, holder: str, now: dt.datetime, lease_s: float, name: str) -> bool:
    """First statement of every firing transaction: renew the lease only if we still hold it unexpired.

    Being a write, it also takes SQLite's write lock for the rest of the transaction.
    """
    table = ServiceLeaseRecord
    result = session.execute(
        update(table)
        .where(table.name == name, table.holder == holder, table.expires_at > now)
        .values(renewed_at=now, expires_at=now + dt.timedelta(seconds=lease_s))
        .execution_options(synchronize_session=False)
    )
    return bool(result.rowcount == 1)  # type: ignore[attr-defined]


def release(session: Session, holder: str, name: str) -> bool:
    table = ServiceLeaseRecord
    result = session.execute(
        update(table)
        .where(table.name == name, table.holder == holder)
        .values(holder=None, expires_at=None)
        .execution_options(synchronize_session=False)
    )
    return bool(result.rowcount == 1)  # type: ignore[attr-defined]


# ----- the scheduler ----------------------------------------------------------------------------------
