"""The floor lock: one request at a time may check a floor's chairs and places and write what that check allows.

A module of its own (it needs only the floor plans' table) so that every domain that checks a floor — chairs,
floor plans, trips — can take it without importing the others.
"""

from __future__ import annotations

import datetime as dt

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from service.floorplans.models import FloorPlanRecord


def lock_floor(session: Session, floorplan_id: int) -> dt.datetime | None:
    """Hold floor plan ``floorplan_id`` for the rest of the unit of work: another request that locks the same
    floor (registering a chair on it, replacing or deleting the plan) waits until this one has committed or
    rolled back, so a check of the floor's chairs and obstacles and the write it allows are one step. Returns
    the plan's ``updated_at`` as it stands once locked (None: no such plan), for a caller that checked an
    earlier read to tell whether the plan changed meanwhile.

    PostgreSQL: a row lock (``FOR NO KEY UPDATE``: inserts of rows that refer to the plan, such as trips, are
    not held up), which holds across every process on the database. SQLite: the database's write lock — the
    only lock it has — taken by a write that changes nothing, because its driver opens a transaction only at a
    transaction's first write; the reads that follow then see every commit made before the lock was had."""
    if session.get_bind().dialect.name == "sqlite":
        session.execute(
            update(FloorPlanRecord)
            .where(FloorPlanRecord.id == floorplan_id)
            .values(updated_at=FloorPlanRecord.updated_at)  # set: so its onupdate does not fire either
            .execution_options(synchronize_session=False)
        )
    else:
        session.execute(select(FloorPlanRecord.id).where(FloorPlanRecord.id == floorplan_id)
                        .with_for_update(key_share=True))
    return session.scalar(select(FloorPlanRecord.updated_at).where(FloorPlanRecord.id == floorplan_id))
