"""Database work of the control plane, done on its writer thread (``service.control.writer``).

A single thread means the control plane's writes never compete with each other for SQLite's write lock and
keep their order: a trip's pending telemetry lands with (never after) its final status.
"""

from __future__ import annotations

import datetime as dt
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar, cast

from sqlalchemy import Table, bindparam, insert, or_, select, update
from sqlalchemy.orm import Session, sessionmaker

from floorplans import FloorPlan
from service.chairs.models import ChairRecord, ChairStatus
from service.cluster import leases
from service.control.drivers.base import Pose3
from service.control.metrics import ControlPlaneMetrics
from service.control.writer import DatabaseWriter
from service.db import unit_of_work, utcnow
from service.db_guard import HEALTH, database_key
from service.events import log as events
from service.floorplans.models import FloorPlanRecord
from service.planning import ChairSize
from service.trips.models import ACTIVE_TRIP_STATUSES, TelemetrySampleRecord, TripRecord, TripStatus
from service.trips.places import free_spot, parked_on, place_taken, waiting_text

T = TypeVar("T")

# (seq, t, x, y, theta, v_right, v_left, L, L_dot, waypoint, phase) — tuples, not dicts: one is made per tick.
SampleRow = tuple[int, float, float, float, float, float, float, float, float, int, str]


@dataclass(frozen=True)
class FloorChair:
    """Another chair registered on the trip's floor, as the database knows it."""

    chair_id: int
    driver_kind: str
    size: ChairSize
    pose: Pose3
    status: str


@dataclass(frozen=True)
class TripJob:
    """What the control plane needs to drive one trip, read once when it starts."""

    trip_id: int
    chair_id: int
    driver_kind: str
    size: ChairSize
    stored_pose: Pose3
    plan: FloorPlan
    goal: tuple[float, float]
    floorplan_id: int = 0
    goal_theta: float | None = None
    destination_name: str | None = None
    spot_index: int | None = None
    wait_for_spot: bool = False
    spot_deadline: dt.datetime | None = None
    source: str = "adhoc"
    floor_chairs: tuple[FloorChair, ...] = ()
    goal_pending: bool = False  # queued until its spot or point is free (it was taken when asked for)
    depart_at: dt.datetime | None = None  # the chair does not move before this (a routine fired ahead)
    bridge: dict[str, Any] | None = None  # link settings of a rosbridge chair


@dataclass(frozen=True)
class Progress:
    """Where a running trip stands, written with each telemetry batch."""

    trip_id: int
    chair_id: int
    pose: Pose3
    progress: float
    distance_travelled: float
    distance_remaining: float
    eta_s: float
    ticks: int
    late_ticks: int
    max_tick_lateness_ms: float | None
    waiting_for: str | None = None
    waited_s: float = 0.0


@dataclass(frozen=True)
class Ending:
    """How a trip ends and what becomes of its chair."""

    status: TripStatus
    reason: str | None
    chair_status: ChairStatus
    chair_reason: str | None = None
    preflight_status: str | None = None  # the planner's status when the pre-flight decided the ending


class TripStore:
    def __init__(self, session_factory: sessionmaker[Session], metrics: ControlPlaneMetrics, owner: str) -> None:
        self._session_factory = session_factory
        self._metrics = metrics
        self.writer = DatabaseWriter(metrics, self.write_batch)
        self.owner = owner  # the process (host:pid:token) whose trips these are: its writes are fenced on it

    async def call(self, function: Callable[..., T], *args: object) -> T:
        """Run one of the operations below on the writer thread, ahead of telemetry; await the result."""
        return await self.writer.call(function, *args)

    async def call_first(self, function: Callable[..., T], *args: object) -> T:
        """As ``call``, ahead of the other urgent work too: for what a chair waits on (its departure, an
        emergency stop's record)."""
        return await self.writer.call(function, *args, first=True)

    def close(self, timeout_s: float = 8.0) -> None:
        self.writer.close(timeout_s)

    # ----- operations (run on the writer thread) ------------------------------------------------

    def load_job(self, trip_id: int, owner: str) -> TripJob | None:
        """The trip and its chair and plan, or None when the trip is no longer queued; the trip is marked
        as this process's (``owner``) so that no other process's supervisor takes it for stranded."""
        with unit_of_work(self._session_factory) as session:
            found = self._queued(session, trip_id)
            if found is None or found[0].owner not in (None, owner):
                return None  # ended, or another process's
            found[0].owner = owner
            return self._job(session, *found)

    def active_trips(self) -> list[tuple[int, int, str, str | None, dt.datetime]]:
        """(id, chair id, status, owner, created at) of every queued or running trip."""
        with unit_of_work(self._session_factory) as session:
            rows = session.execute(
                select(TripRecord.id, TripRecord.chair_id, TripRecord.status, TripRecord.owner,
                       TripRecord.created_at).where(TripRecord.status.in_(ACTIVE_TRIP_STATUSES))
            )
            return [tuple(row) for row in rows]  # type: ignore[misc]

    def database_away(self) -> bool:
        """Whether the database refused or did not answer a moment ago (and has not answered since)."""
        bind = self._session_factory.kw.get("bind")
        return bind is not None and HEALTH.away(database_key(bind))

    def stop_chair(self, chair_id: int, reason: str, abandoned: threading.Event | None = None) -> None:
        """An emergency stop of a chair with no trip in this process: it stays ``stopped`` until released. Not
        written once ``abandoned`` is set (its caller was told it failed), however often the writer retries."""
        if abandoned is not None and abandoned.is_set():
            return
        with unit_of_work(self._session_factory) as session:
            session.execute(
                update(ChairRecord)
                .where(ChairRecord.id == chair_id)
                .values(status=ChairStatus.STOPPED.value, status_reason=reason, updated_at=utcnow())
                .execution_options(synchronize_session=False)
            )
            events.chairs_changed(session, [chair_id])

    def read_chair(self, chair_id: int) -> tuple[ChairRecord, int | None] | None:
        """The chair (detached) and its active trip's id, or None when there is no such chair."""
        with unit_of_work(self._session_factory) as session:
            chair = session.get(ChairRecord, chair_id)
            if chair is None:
                return None
            trip_id = session.scalar(
                select(TripRecord.id).where(TripRecord.chair_id == chair_id,
                                            TripRecord.status.in_(ACTIVE_TRIP_STATUSES)).limit(1)
            )
            session.expunge(chair)
            return chair, trip_id

    @staticmethod
    def _queued(session: Session, trip_id: int) -> tuple[TripRecord, ChairRecord, FloorPlanRecord] | None:
        """A queued trip with its chair and its chair's plan (None: gone, or no longer queued)."""
        trip = session.get(TripRecord, trip_id)
        if trip is None or trip.status != TripStatus.QUEUED:
            return None
        chair = session.get(ChairRecord, trip.chair_id)
        assert chair is not None  # foreign keys
        plan_record = session.get(FloorPlanRecord, chair.floorplan_id)
        assert plan_record is not None
        return trip, chair, plan_record

    @staticmethod
    def _job(session: Session, trip: TripRecord, chair: ChairRecord, plan_record: FloorPlanRecord) -> TripJob:
        # Plain rows, not ORM objects: a floor of a hundred chairs is read for every trip that starts there, on
        # the control plane's process (its interpreter lock is the ticks' too).
        others = session.execute(
            select(ChairRecord.id, ChairRecord.driver, ChairRecord.wheelbase, ChairRecord.wheel_radius, ChairRecord.eta,
                   ChairRecord.max_wheel_speed, ChairRecord.comfort, ChairRecord.pose_x, ChairRecord.pose_y,
                   ChairRecord.pose_theta, ChairRecord.status)
            .where(ChairRecord.floorplan_id == plan_record.id, ChairRecord.id != chair.id)
        )
        return TripJob(
            trip_id=trip.id,
            chair_id=chair.id,
            driver_kind=chair.driver,
            size=chair.size,
            stored_pose=chair.pose,
            plan=plan_record.plan(),
            bridge=chair.bridge,
            goal=(trip.goal_x, trip.goal_y),
            floorplan_id=plan_record.id,
            goal_theta=trip.goal_theta,
            destination_name=trip.destination_name,
            spot_index=trip.spot_index,
            wait_for_spot=trip.wait_for_spot,
            spot_deadline=trip.spot_deadline,
            source=trip.source,
            floor_chairs=tuple(
                FloorChair(c.id, c.driver,
                           ChairSize.of(c.wheelbase, c.wheel_radius, c.eta, c.max_wheel_speed, c.comfort),
                           (c.pose_x, c.pose_y, c.pose_theta), c.status)
                for c in others),
            goal_pending=trip.goal_pending,
            depart_at=trip.depart_at,
        )

    def claim_goal(self, trip_id: int, live: dict[int, Pose3]) -> TripJob | str | None:
        """Give a trip queued for its place (``wait``) a free spot, or its point once free; first come first
        served among the trips queued for one destination.

        ``live``: where the control plane sees chairs now (the database's poses lag behind). Returns the job with
        its place, a sentence saying what it still waits for, or None when the trip is no longer queued.
        The unique index on active spots keeps two processes from claiming one spot.
        """

        with unit_of_work(self._session_factory) as session:
            found = self._queued(session, trip_id)
            if found is None:
                return None
            trip, chair, plan_record = found
            if not trip.goal_pending:
                return self._job(session, trip, chair, plan_record)
            parked = [(cid, *live.get(cid, (x, y))[:2], r) for cid, x, y, r in
                      parked_on(session, chair.floorplan_id, chair.id)]
            if trip.destination_name is None:
                taken = place_taken(session, chair, trip.goal_x, trip.goal_y, parked)
                if taken:
                    return waiting_text(None, trip.goal_x, trip.goal_y, taken)
            else:
                destination = plan_record.plan().destination(trip.destination_name)
                earlier = session.scalar(
                    select(TripRecord.id)
                    .where(
                        TripRecord.floorplan_id == trip.floorplan_id,
                        TripRecord.destination_name == trip.destination_name,
                        TripRecord.status == TripStatus.QUEUED.value,
                        TripRecord.goal_pending.is_(True),
                        TripRecord.id < trip.id,
                    )
                    .limit(1)
                )
                count = len(destination.spot_poses())
                taken = f"all {count} spot{'s' if count != 1 else ''} at {destination.name} are taken"
                if earlier is not None:
                    return waiting_text(destination.name, 0.0, 0.0, f"{taken}; trip {earlier} asked first")
                spot = free_spot(session, chair, destination, parked)
                if spot is None:
                    return waiting_text(destination.name, 0.0, 0.0, taken)
                trip.spot_index = spot
                trip.goal_x, trip.goal_y, trip.goal_theta = destination.spot_poses()[spot]
            trip.goal_pending = False
            trip.waiting_for = None
            session.flush()
            return self._job(session, trip, chair, plan_record)

    def mark_running(
        self,
        trip_id: int,
        start: Pose3,
        time_s: float,
        path_length: float,
        min_clearance: float,
        route_length: float,
        eta_s: float,
        preflight_status: str = "arrived",
        preflight_eta_s: float | None = None,
        started_at: dt.datetime | None = None,
    ) -> bool:
        """The trip runs from ``started_at`` (UTC; now if not given): the instant its telemetry's t = 0 is."""
        with unit_of_work(self._session_factory) as session:
            result = session.execute(
                update(TripRecord)
                .where(TripRecord.id == trip_id, TripRecord.status == TripStatus.QUEUED.value,
                       TripRecord.owner == self.owner)  # not if the floor's new owner has taken it back
                .values(
                    status=TripStatus.RUNNING.value,
                    started_at=started_at or utcnow(),
                    start_x=start[0],
                    start_y=start[1],
                    start_theta=start[2],
                    pose_x=start[0],
                    pose_y=start[1],
                    pose_theta=start[2],
                    preflight_time_s=time_s,
                    preflight_path_length=path_length,
                    preflight_min_clearance=min_clearance,
                    distance_remaining=route_length,
                    eta_s=eta_s,
                    preflight_status=preflight_status,
                    preflight_eta_s=preflight_eta_s,
                    waiting_for=None,
                )
                .execution_options(synchronize_session=False)
            )
            if result.rowcount != 1:  # type: ignore[attr-defined]
                return False
            events.trips_changed(session, [trip_id])
            return True

    def set_waiting(self, trip_id: int, waiting_for: str | None, preflight_status: str | None = None) -> None:
        """What a queued trip waits for (a spot), or its pre-flight's planner status once known."""
        values: dict[str, object] = {"waiting_for": waiting_for}
        if preflight_status is not None:
            values["preflight_status"] = preflight_status
        with unit_of_work(self._session_factory) as session:
            session.execute(
                update(TripRecord)
                .where(TripRecord.id == trip_id, TripRecord.status.in_(ACTIVE_TRIP_STATUSES))
                .values(**values)
                .execution_options(synchronize_session=False)
            )

    def hand_back(self, trip_ids: list[int]) -> None:
        """Queued trips this process had taken but not started: left for whoever owns their floor next."""
        with unit_of_work(self._session_factory) as session:
            session.execute(
                update(TripRecord)
                .where(TripRecord.id.in_(trip_ids), TripRecord.status == TripStatus.QUEUED.value,
                       TripRecord.owner == self.owner)
                .values(owner=None)
                .execution_options(synchronize_session=False)
            )
            floors = session.scalars(select(TripRecord.floorplan_id).where(TripRecord.id.in_(trip_ids)))
            for floorplan_id in set(floors):
                leases.notify(session, f"trip {floorplan_id}")

    def post_request(self, floorplan_id: int, kind: str, chair_id: int | None, trip_id: int | None,
                     reason: str | None, abandoned: threading.Event | None = None) -> None:
        """A stop, cancel, new chair or new link for the process that drives the floor (not once ``abandoned``)."""
        if abandoned is not None and abandoned.is_set():
            return
        with unit_of_work(self._session_factory) as session:
            leases.post_request(session, floorplan_id, kind, self.owner, chair_id=chair_id, trip_id=trip_id,
                                reason=reason)

    def trip_is_active(self, trip_id: int) -> bool:
        with unit_of_work(self._session_factory) as session:
            status = session.scalar(select(TripRecord.status).where(TripRecord.id == trip_id))
            return status in ACTIVE_TRIP_STATUSES

    def write_batch(self, samples: dict[int, list[SampleRow]], progress: list[Progress]) -> None:
        """One transaction: every buffered sample of every trip, and where each trip and chair stand."""
        started = time.perf_counter()
        with unit_of_work(self._session_factory) as session:
            self._write(session, samples, progress)
        self._metrics.observe_batch(sum(len(rows) for rows in samples.values()), time.perf_counter() - started)

    def finish(
        self,
        trip_id: int,
        chair_id: int,
        ending: Ending,
        samples: list[SampleRow],
        progress: Progress | None,
        final_pose: Pose3 | None,
    ) -> None:
        """The trip's last samples (with those still pending on the writer), its final status and its
        chair's status and pose, in one transaction."""
        started = time.perf_counter()
        pending, pending_progress = self.writer.take_trip(trip_id)
        samples = pending + samples
        progress = progress or pending_progress
        with unit_of_work(self._session_factory) as session:
            self._write(session, {trip_id: samples} if samples else {}, [progress] if progress else [])
            values: dict[str, object] = {
                "status": ending.status.value,
                "reason": ending.reason,
                "finished_at": utcnow(),
                "waiting_for": None,
                "telemetry_shed": self.writer.shed_for(trip_id),
            }
            if ending.preflight_status is not None:
                values["preflight_status"] = ending.preflight_status
            if ending.status is TripStatus.SUCCEEDED:
                values.update(progress=1.0, distance_remaining=0.0, eta_s=0.0)
            else:
                values.update(eta_s=None)  # it will not arrive
            ended = session.execute(
                update(TripRecord)
                .where(TripRecord.id == trip_id, TripRecord.status.in_(ACTIVE_TRIP_STATUSES),
                       or_(TripRecord.owner == self.owner, TripRecord.owner.is_(None)))
                .values(**values)
                .execution_options(synchronize_session=False)
            )
            if ended.rowcount != 1:  # type: ignore[attr-defined]
                # Ended already (by a caregiver, or by the floor's new owner): its chair is not ours. A new owner
                # could only guess why this process stopped driving; this process knows, and says so first.
                theirs = session.scalar(select(TripRecord.reason).where(
                    TripRecord.id == trip_id, TripRecord.owner == self.owner,
                    TripRecord.status == TripStatus.INTERRUPTED.value))
                if theirs and leases.TAKEN_OVER_BY in theirs and not theirs.startswith(_OWN_ACCOUNT):
                    said = ending.reason or "no reason given"
                    ours = f"{_OWN_ACCOUNT} {said}" if ending.status is TripStatus.INTERRUPTED else (
                        f"{_OWN_ACCOUNT} {ending.status.value}: {said}")
                    session.execute(update(TripRecord).where(TripRecord.id == trip_id)
                                    .values(reason=f"{ours}; then {theirs}")
                                    .execution_options(synchronize_session=False))
                return
            chair_values: dict[str, object] = {
                "status": ending.chair_status.value,
                "status_reason": ending.chair_reason,
                "updated_at": utcnow(),
            }
            if final_pose is not None:
                chair_values.update(pose_x=final_pose[0], pose_y=final_pose[1], pose_theta=final_pose[2])
            session.execute(
                update(ChairRecord)
                .where(ChairRecord.id == chair_id)
                .values(**chair_values)
                .execution_options(synchronize_session=False)
            )
            events.trips_changed(session, [trip_id])
            events.chairs_changed(session, [chair_id])
        self._metrics.observe_batch(len(samples), time.perf_counter() - started)

    def _write(self, session: Session, samples: dict[int, list[SampleRow]], progress: list[Progress]) -> None:
        # Table-level (Core) executemany statements: several times less CPU than ORM bulk operations,
        # and CPU held by this thread is the GIL kept from the event loop that runs the ticks.
        trip_ids = {*samples, *(p.trip_id for p in progress)}
        if trip_ids:
            # Only trips still this process's: after its floor was taken over (it stalled past its lease),
            # what it still had buffered must not land on trips the new owner has ended.
            ours = set(session.scalars(select(TripRecord.id).where(
                TripRecord.id.in_(trip_ids), TripRecord.status.in_(ACTIVE_TRIP_STATUSES),
                or_(TripRecord.owner == self.owner, TripRecord.owner.is_(None)))))
            samples = {trip_id: rows for trip_id, rows in samples.items() if trip_id in ours}
            progress = [p for p in progress if p.trip_id in ours]
        rows = [
            dict(zip(_SAMPLE_COLUMNS, (trip_id, *sample), strict=True))
            for trip_id, trip_rows in samples.items()
            for sample in trip_rows
        ]
        if rows:
            session.execute(_INSERT_SAMPLES, rows)
        if progress:
            session.execute(
                _UPDATE_TRIP_PROGRESS,
                [
                    {
                        "b_id": p.trip_id,
                        "b_pose_x": p.pose[0],
                        "b_pose_y": p.pose[1],
                        "b_pose_theta": p.pose[2],
                        "b_progress": p.progress,
                        "b_distance_travelled": p.distance_travelled,
                        "b_distance_remaining": p.distance_remaining,
                        "b_eta_s": p.eta_s,
                        "b_ticks": p.ticks,
                        "b_late_ticks": p.late_ticks,
                        "b_max_tick_lateness_ms": p.max_tick_lateness_ms,
                        "b_waiting_for": p.waiting_for,
                        "b_waited_s": p.waited_s,
                        "b_telemetry_shed": self.writer.shed_for(p.trip_id),
                    }
                    for p in progress
                ],
            )
            # The chair's pose persists as it moves, so a crash leaves it where it last was.
            session.execute(
                _UPDATE_CHAIR_POSE,
                [
                    {
                        "b_id": p.chair_id,
                        "b_pose_x": p.pose[0],
                        "b_pose_y": p.pose[1],
                        "b_pose_theta": p.pose[2],
                    }
                    for p in progress
                ],
            )


#: How the account of a trip's own driver begins when it is added to a new owner's ending (``finish``).
_OWN_ACCOUNT = "as its driver saw it:"

_SAMPLE_COLUMNS = ("trip_id", "seq", "t", "x", "y", "theta", "v_right", "v_left", "lyapunov", "lyapunov_rate",
                   "waypoint", "phase")
_INSERT_SAMPLES = insert(cast(Table, TelemetrySampleRecord.__table__))
_trips = cast(Table, TripRecord.__table__)
_UPDATE_TRIP_PROGRESS = (
    _trips.update()
    .where(_trips.c.id == bindparam("b_id"))
    .values(
        {
            name: bindparam(f"b_{name}")
            for name in (
                "pose_x",
                "pose_y",
                "pose_theta",
                "progress",
                "distance_travelled",
                "distance_remaining",
                "eta_s",
                "ticks",
                "late_ticks",
                "max_tick_lateness_ms",
                "waiting_for",
                "waited_s",
                "telemetry_shed",
            )
        }
    )
)
_chairs = cast(Table, ChairRecord.__table__)
_UPDATE_CHAIR_POSE = (
    _chairs.update()
    .where(_chairs.c.id == bindparam("b_id"))
    .values(pose_x=bindparam("b_pose_x"), pose_y=bindparam("b_pose_y"), pose_theta=bindparam("b_pose_theta"))
)
