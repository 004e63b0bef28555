"""Wiring a control plane on a thread of this process — owner identity, its engines, the control plane, the
floor ownership — in one place, for the service process (CONTROL_PLANE=thread) and for the control plane's own
process alike."""

from __future__ import annotations

import asyncio

from sqlalchemy import Engine

from service.cluster.leases import fence_name, process_identity
from service.control.local import LocalControlPlane
from service.control.ownership import FloorOwnership
from service.db import make_engine, make_session_factory
from service.settings import Settings


def control_plane_engines(settings: Settings, owner: str) -> tuple[Engine, Engine]:
    """The control plane's own small pools, so that no burst of requests can make a trip's final status or a
    lease renewal wait for a connection: the control plane's writer's, and the floor leases' (short busy, lock and
    statement timeouts: a renewal stuck behind a lock, or on a database that does not answer, must not outlast
    the lease). Their sessions carry ``owner``'s fence name, so that a process taking a floor whose lease
    ``owner`` let lapse can end them."""
    fence = fence_name(owner)
    control = make_engine(settings, pool_size=2, pool_timeout_s=30.0, application_name=fence,
                          statement_timeout_s=settings.db_control_statement_timeout_s)
    quarter_lease_s = settings.floor_lease / 4
    quarter_lease_ms = int(quarter_lease_s * 1000)
    # A renewal is tried every quarter lease and the floor given up after three quarters without one: a call that
    # goes unanswered is cut within a third of a lease, so that the next renewal still has its chance.
    ownership = make_engine(settings, pool_size=2, pool_timeout_s=5.0, busy_timeout_ms=quarter_lease_ms,
                            application_name=fence, lock_timeout_ms=quarter_lease_ms,
                            statement_timeout_s=quarter_lease_s, call_bound_s=settings.floor_lease / 3)
    return control, ownership


async def start_local_control_plane(settings: Settings) -> LocalControlPlane:
    """A control plane on a thread of this process, with the floor ownership that tells it which floors it
    drives. Its first look at the leases runs before this returns: the floors of a dead process (killed
    before this start, say) are taken, their trips interrupted."""
    owner = process_identity(settings.node_name)  # the trips' owner and the leases' holder
    control_engine, ownership_engine = control_plane_engines(settings, owner)
    control_plane = LocalControlPlane(settings, make_session_factory(control_engine), owner)
    control_plane.engines = (control_engine, ownership_engine)
    await control_plane.start()
    ownership = FloorOwnership(settings, make_session_factory(ownership_engine), control_plane)
    control_plane.ownership = ownership
    await asyncio.to_thread(ownership.start)
    return control_plane
