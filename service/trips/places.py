"""Where a trip may go now: the chairs parked on a floor, the places other trips are bound for, a free spot of
a destination. Read by ``navigate`` when a trip is asked for and by the control plane while a trip waits for
its place, so both judge a place by the same rules."""

from __future__ import annotations

import math

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from floorplans import Destination
from planner import choose_spot
from service.chairs.models import ChairRecord, ChairStatus
from service.trips.models import ACTIVE_TRIP_STATUSES, TripRecord

#: Metres kept between two chairs' protective disks when deciding whether a spot or a point is taken.
SPOT_MARGIN_M = 0.05



def parked_on(session: Session, floorplan_id: int, except_chair: int) -> list[tuple[int, float, float, float]]:
    """The chairs standing on a floor without a trip of their own: (id, x, y, r_w) where the database last
    saw them. A chair on a trip is on its way out of where it stands; the fleet waits for it to go."""
    others = session.scalars(
        select(ChairRecord).where(
            ChairRecord.floorplan_id == floorplan_id,
            ChairRecord.id != except_chair,
            ChairRecord.status != ChairStatus.BUSY.value,
        )
    )
    return [(c.id, c.pose_x, c.pose_y, c.size.protective_radius) for c in others]


def active_trips_on(session: Session, floorplan_id: int, except_chair: int) -> list[TripRecord]:
    return list(
        session.scalars(
            select(TripRecord).where(
                TripRecord.floorplan_id == floorplan_id,
                TripRecord.status.in_(ACTIVE_TRIP_STATUSES),
                TripRecord.chair_id != except_chair,
            )
        )
    )


def place_taken(session: Session, chair: ChairRecord, x: float, y: float,
                parked: list[tuple[int, float, float, float]] | None = None) -> str | None:
    """Why a chair of this size may not be sent to (x, y) now — a parked chair stands there, or another
    trip is bound for it — or None when it may."""
    radius = chair.size.protective_radius
    parked = parked_on(session, chair.floorplan_id, chair.id) if parked is None else parked
    for other_id, px, py, r in parked:
        if math.hypot(px - x, py - y) <= r + radius + SPOT_MARGIN_M:
            return f"chair {other_id} stands at ({px:.3g}, {py:.3g}), within reach of ({x:.3g}, {y:.3g})"
    for trip, r in bound_for(session, chair.floorplan_id, chair.id):
        if math.hypot(trip.goal_x - x, trip.goal_y - y) <= r + radius + SPOT_MARGIN_M:
            return (f"chair {trip.chair_id} is on its way to ({trip.goal_x:.3g}, {trip.goal_y:.3g}) (trip {trip.id}), "
                    f"within reach of ({x:.3g}, {y:.3g})")
    return None


def bound_for(session: Session, floorplan_id: int, except_chair: int) -> list[tuple[TripRecord, float]]:
    """The other active trips on a floor that have a goal, each with its chair's r_w (m): where those
    chairs will stand, each as big as it is (a plan's spots are spaced for its default chair only)."""
    rows = session.execute(
        select(TripRecord, ChairRecord)
        .join(ChairRecord, ChairRecord.id == TripRecord.chair_id)
        .where(
            TripRecord.floorplan_id == floorplan_id,
            TripRecord.status.in_(ACTIVE_TRIP_STATUSES),
            TripRecord.chair_id != except_chair,
            TripRecord.goal_pending.is_(False),
        )
    )
    return [(trip, other.size.protective_radius) for trip, other in rows]


def free_spot(session: Session, chair: ChairRecord, destination: Destination,
              parked: list[tuple[int, float, float, float]] | None = None) -> int | None:
    """The first spot of ``destination`` (in the plan's order) no parked chair stands on and no other
    trip has claimed; the spot the chair stands on already counts as free for it."""
    poses = destination.spot_poses()
    # The other trips bound somewhere on the floor (a trip still waiting for its spot has none yet).
    bound = bound_for(session, chair.floorplan_id, chair.id)
    claimed = [t.spot_index for t, _ in bound if t.destination_name == destination.name and t.spot_index is not None]
    here = [k for k, (x, y, _) in enumerate(poses) if math.hypot(x - chair.pose_x, y - chair.pose_y) <= 1e-6]
    if here and here[0] not in claimed:
        return here[0]
    parked = parked_on(session, chair.floorplan_id, chair.id) if parked is None else parked
    # Where other chairs stand and where those on trips will stand: a spot beside one is taken too when
    # the two chairs would not fit side by side (bigger chairs than the plan's spacing was checked for).
    disks = np.array([(x, y, r) for _, x, y, r in parked] + [(t.goal_x, t.goal_y, r) for t, r in bound]).reshape(-1, 3)
    return choose_spot(poses, chair.size.protective_radius, disks, claimed, margin=SPOT_MARGIN_M)


def waiting_text(destination: str | None, x: float, y: float, taken: str) -> str:
    """What a trip queued for its place says it waits for."""
    if destination is not None:
        return f"waiting for a free spot at {destination} ({taken})"
    return f"waiting for ({x:.3g}, {y:.3g}) to be free: {taken}"
