"""The scheduler with a clock the test controls: ``RoutineScheduler.poll(now)`` without APScheduler running.

Real SQLite file and migrations, real trip creation (``trips.service.navigate``); the trip runner is a
stand-in that only records what it was handed, so a chair sent on a trip stays ``busy`` until the test
finishes the trip itself.
"""

from __future__ import annotations

import datetime as dt
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import Engine, select, update
from sqlalchemy.orm import Session, sessionmaker

from floorplans import FloorPlan
from service.chairs.models import ChairRecord, ChairStatus
from service.chairs.schemas import ChairCreate, Pose
from service.chairs.service import create_chair
from service.cluster.service_leases import NotLeaderError, fence, lease_holder, try_acquire
from service.db import make_engine, make_session_factory, unit_of_work, upgrade_database
from service.errors import ConflictError
from service.floorplans.service import create_plan
from service.routines import service as routines
from service.routines import skips
from service.routines.eta import EtaEstimate
from service.routines.models import OccurrenceRecord, RoutineRecord
from service.routines.scheduler import LEASE_NAME, RoutineScheduler
from service.routines.schemas import RoutineCreate, RoutinePatch, SkipRequest
from service.settings import Settings
from service.trips.models import TripRecord, TripStatus

from .conftest import corridor_plan, make_settings, sqlite_only

UTC = dt.UTC
T0 = dt.datetime(2026, 6, 1, 9, 0, tzinfo=UTC)  # Monday 1 June 2026, 10:00 BST


class FakeRunner:
    """Records the trips handed over; never drives them."""

    def __init__(self) -> None:
        self.submitted: list[tuple[int, int]] = []

    def submit(self, trip_id: int, chair_id: int, floorplan_id: int) -> None:
        self.submitted.append((trip_id, chair_id))


class FixedEta:
    """Every trip takes ``seconds`` (wall clock), whatever the pose."""

    def __init__(self, seconds: float = 300.0) -> None:
        self.seconds = seconds

    def key(self, chair: ChairRecord, plan_record: Any, destination: str) -> str:
        return f"fixed:{self.seconds}:{chair.pose_x:.2f}"

    def estimate(self, chair: ChairRecord, plan_record: Any, destination: str) -> EtaEstimate:
        return EtaEstimate(self.seconds, None, self.key(chair, plan_record, destination))


@dataclass
class Home:
    settings: Settings
    engine: Engine
    sessions: sessionmaker[Session]
    chair_ids: list[int]
    runner: FakeRunner = field(default_factory=FakeRunner)
    eta: FixedEta = field(default_factory=FixedEta)

    def scheduler(self, holder: str) -> RoutineScheduler:
        return RoutineScheduler(
            self.settings,
            self.sessions,
            self.runner,  # type: ignore[arg-type]
            self.eta,
            holder=holder,
        )

    def routine(self, now: dt.datetime, **fields: Any) -> int:
        body = {"chair_id": self.chair_ids[0], "destination": "Dining room", "mode": "depart_at", **fields}
        with unit_of_work(self.sessions) as session:
            routine = routines.create_routine(
                session,
                RoutineCreate.model_validate(body),
                settings=self.settings,
                estimator=self.eta,
                now=now,
            )
            return routine.id

    def occurrences(self, routine_id: int | None = None) -> list[OccurrenceRecord]:
        with self.sessions() as session:
            query = select(OccurrenceRecord).order_by(OccurrenceRecord.planned_at, OccurrenceRecord.id)
            if routine_id is not None:
                query = query.where(OccurrenceRecord.routine_id == routine_id)
            return list(session.scalars(query))

    def trips(self) -> list[TripRecord]:
        with self.sessions() as session:
            return list(session.scalars(select(TripRecord).order_by(TripRecord.id)))

    def finish_trips(self) -> None:
        """End every active trip ``succeeded`` and free its chair, as the runner would."""
        with unit_of_work(self.sessions) as session:
            session.execute(
                update(TripRecord)
                .where(TripRecord.status.in_(["queued", "running"]))
                .values(status=TripStatus.SUCCEEDED.value)
            )
            session.execute(
                update(ChairRecord)
                .where(ChairRecord.status == ChairStatus.BUSY.value)
                .values(status=ChairStatus.IDLE.value)
            )

    def set_chair(self, chair_id: int, status: ChairStatus) -> None:
        with unit_of_work(self.sessions) as session:
            session.execute(update(ChairRecord).where(ChairRecord.id == chair_id).values(status=status.value))


@pytest.fixture
def home(tmp_path: Path) -> Iterator[Home]:
    settings = make_settings(
        tmp_path / "routines.db",
        routine_grace_s=600.0,
        routine_retry_s=15.0,
        arrive_by_margin_s=120.0,
        scheduler_lease_s=15.0,
    )
    engine = make_engine(settings)
    upgrade_database(engine)
    sessions = make_session_factory(engine)
    with unit_of_work(sessions) as session:
        plan = create_plan(session, FloorPlan.model_validate(corridor_plan()))
        chair_ids = [
            create_chair(session, ChairCreate(name=f"chair-{n}", floorplan_id=plan.id, pose=Pose(x=0.0, y=y))).id
            for n, y in ((1, 0.0), (2, 1.5))
        ]
    yield Home(settings, engine, sessions, chair_ids)
    engine.dispose()


def at(moment: dt.datetime) -> dict[str, Any]:
    return {"schedule": {"at": moment.isoformat()}}


def seconds(n: float) -> dt.timedelta:
    return dt.timedelta(seconds=n)


# ----- firing ---------------------------------------------------------------------------------------


def test_a_one_shot_fires_once_at_its_time(home: Home) -> None:
    due = T0 + dt.timedelta(minutes=5)
    routine_id = home.routine(T0, **at(due))
    scheduler = home.scheduler("A")
    scheduler.poll(T0)
    scheduler.poll(due - seconds(1))
    assert home.trips() == [] and home.occurrences() == []
    scheduler.poll(due)
    scheduler.poll(due + seconds(1))
    scheduler.poll(due + dt.timedelta(hours=1))
    trips = home.trips()
    assert len(trips) == 1
    assert (trips[0].source, trips[0].routine_id, trips[0].destination_name) == ("routine", routine_id, "Dining room")
    [occurrence] = home.occurrences()
    assert (occurrence.status, occurrence.trip_id, occurrence.planned_at) == ("started", trips[0].id, due)
    assert home.runner.submitted == [(trips[0].id, home.chair_ids[0])]
    with home.sessions() as session:
        assert session.get(RoutineRecord, routine_id).next_planned_at is None  # type: ignore[union-attr]


def test_arrive_by_departs_early_by_eta_and_margin(home: Home) -> None:
    arrive = T0 + dt.timedelta(hours=2)  # 12:00 BST
    home.routine(T0, mode="arrive_by", schedule={"times": ["12:00"]})
    scheduler = home.scheduler("A")
    leave = arrive - seconds(300 + 120)  # ETA 300 s + margin 120 s → 11:53 BST
    scheduler.poll(leave - seconds(1))
    assert home.trips() == []
    scheduler.poll(leave)
    [occurrence] = home.occurrences()
    assert (occurrence.planned_at, occurrence.due_at, occurrence.eta_s) == (arrive, leave, 300.0)
    assert len(home.trips()) == 1


def test_routines_departing_together_are_fired_apart_and_still_leave_at_their_departure(home: Home) -> None:
    # Issue 10: a burst of routines is made ahead, one per ROUTINE_PREFLIGHT_S / PREFLIGHT_PROCESSES, from
    # the last departure backwards, so the pre-flights keep up; each chair still leaves at its departure.
    home.settings = home.settings.model_copy(update={"routine_lead_s": 5.0, "routine_preflight_s": 20.0,
                                                     "preflight_processes": 2})
    due = T0 + dt.timedelta(minutes=5)
    first = home.routine(T0, **at(due))
    second = home.routine(T0, chair_id=home.chair_ids[1], **at(due))
    scheduler = home.scheduler("A")
    spacing = seconds(20.0 / 2)
    scheduler.poll(due - seconds(5) - spacing - seconds(1))
    assert home.trips() == []
    scheduler.poll(due - seconds(5) - spacing)  # the lower id first
    [made] = home.trips()
    assert made.routine_id == first and made.depart_at == due
    [occurrence] = home.occurrences()
    assert (occurrence.routine_id, occurrence.due_at, occurrence.status) == (first, due, "started")
    scheduler.poll(due - seconds(5) - seconds(1))
    assert len(home.trips()) == 1
    scheduler.poll(due - seconds(5))
    assert [(trip.routine_id, trip.depart_at) for trip in home.trips()] == [(first, due), (second, due)]
    scheduler.poll(due + seconds(60))
    assert len(home.trips()) == 2 and len(home.occurrences()) == 2  # each fired once


def test_a_retry_of_an_open_occurrence_does_not_fire_the_next_one_early(home: Home) -> None:
    # The scheduler wakes a routine for an open occurrence's retry too; that wake is not its next fire time.
    home.settings = home.settings.model_copy(update={"routine_lead_s": 0.0, "routine_retry_s": 15.0})
    routine_id = home.routine(T0, schedule={"times": ["10:10"]})  # 09:10 UTC daily
    scheduler = home.scheduler("A")
    home.set_chair(home.chair_ids[0], ChairStatus.BUSY)
    first_due = T0 + dt.timedelta(minutes=10)
    scheduler.poll(first_due)
    [waiting] = home.occurrences(routine_id)
    assert waiting.status == "waiting"
    scheduler.poll(first_due + seconds(15))  # the retry: the chair is still busy
    assert [o.planned_at for o in home.occurrences(routine_id)] == [first_due]
    assert home.trips() == []


def test_daily_routine_fires_at_noon_local_on_both_sides_of_dst(home: Home) -> None:
    start = dt.datetime(2026, 10, 23, 12, 0, tzinfo=UTC)
    home.routine(start, schedule={"times": ["12:00"]}, timezone="Europe/London")
    scheduler = home.scheduler("A")
    moment = start
    while moment < dt.datetime(2026, 10, 27, 0, 0, tzinfo=UTC):  # poll every 30 min over the change
        scheduler.poll(moment)
        home.finish_trips()
        moment += dt.timedelta(minutes=30)
    planned = [occurrence.planned_at for occurrence in home.occurrences()]
    assert planned == [
        dt.datetime(2026, 10, 24, 11, 0, tzinfo=UTC),  # 12:00 BST
        dt.datetime(2026, 10, 25, 12, 0, tzinfo=UTC),  # 12:00 GMT
        dt.datetime(2026, 10, 26, 12, 0, tzinfo=UTC),
    ]
    assert [occurrence.status for occurrence in home.occurrences()] == ["started"] * 3
    assert len(home.trips()) == 3


def test_end_date_stops_the_routine(home: Home) -> None:
    routine_id = home.routine(T0, schedule={"times": ["12:00"]}, end_date="2026-06-02")
    scheduler = home.scheduler("A")
    for day in range(5):
        scheduler.poll(T0 + dt.timedelta(days=day, hours=3))
        home.finish_trips()
    assert len(home.occurrences()) == 2
    with home.sessions() as session:
        assert session.get(RoutineRecord, routine_id).next_planned_at is None  # type: ignore[union-attr]


# ----- exactly once with two schedulers ---------------------------------------------------------------


def test_two_schedulers_on_one_database_make_one_trip_per_occurrence(home: Home) -> None:
    home.routine(T0, schedule={"cron": "*/10 * * * *"})
    a, b = home.scheduler("A"), home.scheduler("B")
    moment = T0
    for _ in range(60):  # both poll every 20 s for 20 minutes
        a.poll(moment)
        b.poll(moment)
        home.finish_trips()
        moment += seconds(20)
    assert a.is_leader and not b.is_leader
    occurrences = home.occurrences()
    assert len(occurrences) == 2
    assert len(home.trips()) == 2
    assert {occurrence.status for occurrence in occurrences} == {"started"}


def test_a_standby_takes_over_when_the_lease_lapses(home: Home) -> None:
    home.routine(T0, schedule={"cron": "*/10 * * * *"})
    a, b = home.scheduler("A"), home.scheduler("B")
    a.poll(T0)
    b.poll(T0)
    assert (a.is_leader, b.is_leader) == (True, False)
    # A dies (no more polls). B waits for the lease to lapse (15 s), then fires the next occurrence.
    b.poll(T0 + seconds(10))
    assert not b.is_leader
    b.poll(T0 + seconds(16))
    assert b.is_leader
    b.poll(T0 + dt.timedelta(minutes=10))
    assert len(home.trips()) == 1
    with home.sessions() as session:
        assert lease_holder(session, LEASE_NAME)[0] == "B"


def test_a_process_that_lost_the_lease_fires_nothing(home: Home) -> None:
    due = T0 + dt.timedelta(minutes=1)
    routine_id = home.routine(T0, **at(due))
    a, b = home.scheduler("A"), home.scheduler("B")
    a.poll(T0)
    # A pauses for longer than the lease; B takes over meanwhile and fires the occurrence.
    b.poll(T0 + seconds(20))
    assert b.is_leader
    b.poll(due)
    # A wakes up still believing it leads, and tries to fire: its fence fails, nothing happens.
    assert a.is_leader
    with pytest.raises(NotLeaderError):
        a.process(routine_id, due)
    a.poll(due + seconds(1))
    assert not a.is_leader
    assert len(home.trips()) == 1 and len(home.occurrences()) == 1


def test_lease_acquisition_rules(home: Home) -> None:
    with unit_of_work(home.sessions) as session:
        assert try_acquire(session, "A", T0, 15.0, LEASE_NAME)
        assert not try_acquire(session, "B", T0 + seconds(14), 15.0, LEASE_NAME)
        assert try_acquire(session, "A", T0 + seconds(14), 15.0, LEASE_NAME)  # renewal
        assert not try_acquire(session, "B", T0 + seconds(28), 15.0, LEASE_NAME)
        assert try_acquire(session, "B", T0 + seconds(29), 15.0, LEASE_NAME)  # A's renewal lapsed at T0+29
        assert not fence(session, "A", T0 + seconds(30), 15.0, LEASE_NAME)
        assert fence(session, "B", T0 + seconds(30), 15.0, LEASE_NAME)


def test_shutdown_hands_the_lease_over_at_once(home: Home) -> None:
    a, b = home.scheduler("A"), home.scheduler("B")
    a.poll(T0)
    a.shutdown()
    b.poll(T0 + seconds(1))
    assert b.is_leader


# ----- chair busy, stopped; grace period --------------------------------------------------------------


def test_busy_chair_waits_then_goes_when_free(home: Home) -> None:
    due = T0 + dt.timedelta(minutes=5)
    home.routine(T0, **at(due))
    home.set_chair(home.chair_ids[0], ChairStatus.BUSY)
    scheduler = home.scheduler("A")
    scheduler.poll(due)
    [occurrence] = home.occurrences()
    assert (occurrence.status, occurrence.reason) == ("waiting", "chair busy")
    assert occurrence.next_attempt_at == due + seconds(15)
    scheduler.poll(due + seconds(10))  # not yet time to retry
    assert home.occurrences()[0].attempts == 1
    home.set_chair(home.chair_ids[0], ChairStatus.IDLE)
    scheduler.poll(due + seconds(15))
    [occurrence] = home.occurrences()
    assert occurrence.status == "started" and occurrence.attempts == 2
    assert len(home.trips()) == 1


@pytest.mark.parametrize(
    ("status", "reason"), [(ChairStatus.BUSY, "chair busy"), (ChairStatus.STOPPED, "chair stopped")]
)
def test_chair_not_free_within_grace_is_missed_with_the_reason(home: Home, status: ChairStatus, reason: str) -> None:
    due = T0 + dt.timedelta(minutes=5)
    home.routine(T0, **at(due))
    home.set_chair(home.chair_ids[0], status)
    scheduler = home.scheduler("A")
    moment = due
    while moment <= due + dt.timedelta(minutes=11):
        scheduler.poll(moment)
        moment += seconds(5)
    [occurrence] = home.occurrences()
    assert (occurrence.status, occurrence.reason) == ("missed", reason)
    assert occurrence.attempts == 41  # at 0, 15, ..., 600 s
    assert occurrence.settled_at == due + dt.timedelta(minutes=10)
    assert home.trips() == []


def test_a_removed_destination_is_missed_as_cannot_run(home: Home) -> None:
    due = T0 + dt.timedelta(minutes=5)
    home.routine(T0, **at(due))
    with unit_of_work(home.sessions) as session:
        routine = session.scalars(select(RoutineRecord)).one()
        routine.destination = "Conservatory"  # as if the floor plan lost it
    home.scheduler("A").poll(due)
    [occurrence] = home.occurrences()
    assert (occurrence.status, occurrence.reason) == ("missed", "cannot run")
    assert "Conservatory" in (occurrence.detail or "")


# ----- downtime ---------------------------------------------------------------------------------------


def test_after_downtime_occurrences_within_grace_run_and_older_ones_are_missed(home: Home) -> None:
    routine_id = home.routine(T0, schedule={"times": ["12:00"]})  # 11:00 UTC
    first = home.scheduler("A")
    first.poll(dt.datetime(2026, 6, 1, 11, 0, tzinfo=UTC))
    home.finish_trips()
    # The service is down from 1 June 11:01 until 3 June 11:05 UTC (12:05 BST, within the 10 min grace).
    restarted = home.scheduler("A2")
    restarted.poll(dt.datetime(2026, 6, 3, 11, 5, tzinfo=UTC))
    occurrences = home.occurrences(routine_id)
    assert [(o.planned_at.day, o.status, o.reason) for o in occurrences] == [
        (1, "started", None),
        (2, "missed", "service down"),
        (3, "started", None),
    ]
    assert len(home.trips()) == 2


def test_a_waiting_occurrence_survives_a_restart(home: Home) -> None:
    due = T0 + dt.timedelta(minutes=5)
    home.routine(T0, **at(due))
    home.set_chair(home.chair_ids[0], ChairStatus.BUSY)
    home.scheduler("A").poll(due)
    home.set_chair(home.chair_ids[0], ChairStatus.IDLE)
    home.scheduler("B").poll(due + dt.timedelta(minutes=3))  # A died; its lease lapsed
    [occurrence] = home.occurrences()
    assert occurrence.status == "started"


# ----- skips, disable, changes ------------------------------------------------------------------------


def test_a_skipped_date_is_recorded_as_skipped(home: Home) -> None:
    routine_id = home.routine(T0, schedule={"times": ["12:00"]})
    with unit_of_work(home.sessions) as session:
        skips.skip(session, routine_id, SkipRequest(date=dt.date(2026, 6, 2), note="family visit"), now=T0)
    scheduler = home.scheduler("A")
    for day in range(3):
        scheduler.poll(dt.datetime(2026, 6, 1 + day, 11, 0, tzinfo=UTC))
        home.finish_trips()
    assert [(o.planned_at.day, o.status, o.reason, o.detail) for o in home.occurrences()] == [
        (1, "started", None, None),
        (2, "skipped", "skipped", "family visit"),
        (3, "started", None, None),
    ]


def test_disabling_applies_at_once_and_enabling_does_not_backfill(home: Home) -> None:
    routine_id = home.routine(T0, schedule={"cron": "0 * * * *"})  # hourly
    scheduler = home.scheduler("A")
    scheduler.poll(T0)  # 09:00 UTC fires
    home.finish_trips()
    with unit_of_work(home.sessions) as session:
        routines.update_routine(
            session, routine_id, RoutinePatch(enabled=False), settings=home.settings, estimator=home.eta, now=T0
        )
    for hour in range(1, 4):
        scheduler.poll(T0 + dt.timedelta(hours=hour))
    assert len(home.occurrences()) == 1
    later = T0 + dt.timedelta(hours=3, minutes=30)
    with unit_of_work(home.sessions) as session:
        routines.update_routine(
            session, routine_id, RoutinePatch(enabled=True), settings=home.settings, estimator=home.eta, now=later
        )
    scheduler.poll(T0 + dt.timedelta(hours=4))
    assert [o.planned_at.hour for o in home.occurrences()] == [9, 13]


def test_disabling_skips_a_waiting_occurrence(home: Home) -> None:
    due = T0 + dt.timedelta(minutes=5)
    routine_id = home.routine(T0, **at(due))
    home.set_chair(home.chair_ids[0], ChairStatus.STOPPED)
    scheduler = home.scheduler("A")
    scheduler.poll(due)
    with unit_of_work(home.sessions) as session:
        routines.update_routine(
            session, routine_id, RoutinePatch(enabled=False), settings=home.settings, estimator=home.eta, now=due
        )
    home.set_chair(home.chair_ids[0], ChairStatus.IDLE)
    scheduler.poll(due + seconds(30))
    [occurrence] = home.occurrences()
    assert (occurrence.status, occurrence.reason) == ("skipped", "routine disabled")
    assert home.trips() == []


def test_a_schedule_change_applies_to_the_next_occurrence(home: Home) -> None:
    routine_id = home.routine(T0, schedule={"times": ["12:00"]})
    with unit_of_work(home.sessions) as session:
        routines.update_routine(
            session,
            routine_id,
            RoutinePatch.model_validate({"schedule": {"times": ["10:30"]}}),
            settings=home.settings,
            estimator=home.eta,
            now=T0,
        )
    scheduler = home.scheduler("A")
    scheduler.poll(dt.datetime(2026, 6, 1, 9, 30, tzinfo=UTC))  # 10:30 BST
    scheduler.poll(dt.datetime(2026, 6, 1, 11, 0, tzinfo=UTC))  # the old 12:00: nothing
    assert [o.planned_at.strftime("%H:%M") for o in home.occurrences()] == ["09:30"]


def test_eta_is_re_estimated_when_the_chair_moves(home: Home) -> None:
    routine_id = home.routine(T0, mode="arrive_by", schedule={"times": ["12:00"]})
    scheduler = home.scheduler("A")
    scheduler.poll(T0)
    home.eta.seconds = 600.0
    with unit_of_work(home.sessions) as session:
        session.execute(update(ChairRecord).where(ChairRecord.id == home.chair_ids[0]).values(pose_x=1.0))
    scheduler.poll(T0 + seconds(1))
    with home.sessions() as session:
        routine = session.get(RoutineRecord, routine_id)
        assert routine is not None and routine.eta_s == 600.0
    leave = dt.datetime(2026, 6, 1, 11, 0, tzinfo=UTC) - seconds(600 + 120)
    scheduler.poll(leave - seconds(1))
    assert home.occurrences() == []
    scheduler.poll(leave)
    assert home.occurrences()[0].due_at == leave


class SlowEta(FixedEta):
    """Each estimate takes ``delay_s`` of wall-clock time (a pre-flight on a large plan), then runs ``during``."""

    def __init__(self, delay_s: float, during: Callable[[], None] | None = None) -> None:
        super().__init__()
        self.delay_s = delay_s
        self.during = during

    def estimate(self, chair: ChairRecord, plan_record: Any, destination: str) -> EtaEstimate:
        time.sleep(self.delay_s)
        if self.during is not None:
            self.during()
        return super().estimate(chair, plan_record, destination)


def _rival_writes(database: str, while_alive: threading.Thread) -> tuple[int, int]:
    """Short writes from another connection (50 ms busy timeout, as a lease renewal under load) while
    ``while_alive`` runs: (tried, refused)."""
    tried = refused = 0
    while while_alive.is_alive():
        rival = sqlite3.connect(database, timeout=0.05, isolation_level=None)
        try:
            tried += 1
            rival.execute("BEGIN IMMEDIATE")
            rival.execute("UPDATE chairs SET status_reason = NULL WHERE id = -1")
            rival.execute("COMMIT")
        except sqlite3.OperationalError:
            refused += 1
        finally:
            rival.close()
        time.sleep(0.05)
    return tried, refused


@sqlite_only
def test_a_routine_change_computes_its_eta_without_holding_the_write_lock(home: Home) -> None:
    routine_id = home.routine(T0, schedule={"times": ["12:00"]})
    slow = SlowEta(delay_s=0.8)

    def change() -> None:
        with unit_of_work(home.sessions) as session:
            routines.update_routine(session, routine_id, RoutinePatch.model_validate({"mode": "arrive_by"}),
                                    settings=home.settings, estimator=slow, now=T0)

    changing = threading.Thread(target=change)
    changing.start()
    tried, refused = _rival_writes(home.settings.database_url.removeprefix("sqlite:///"), changing)
    changing.join()
    assert tried >= 8 and refused == 0, f"{refused} of {tried} writes waited out while the ETA was computed"
    with home.sessions() as session:
        stored = session.get(RoutineRecord, routine_id)
        assert stored is not None and (stored.mode, stored.eta_s) == ("arrive_by", 300.0)


def test_a_routine_changed_by_another_request_meanwhile_is_409(home: Home) -> None:
    routine_id = home.routine(T0, schedule={"times": ["12:00"]})

    def another_request() -> None:
        with unit_of_work(home.sessions) as session:
            routines.update_routine(session, routine_id, RoutinePatch(label="lunch"), settings=home.settings,
                                    estimator=home.eta, now=T0)

    with pytest.raises(ConflictError, match="changed by another request"), unit_of_work(home.sessions) as session:
        routines.update_routine(session, routine_id, RoutinePatch.model_validate({"mode": "arrive_by"}),
                                settings=home.settings, estimator=SlowEta(0.0, during=another_request), now=T0)
    with home.sessions() as session:
        stored = session.get(RoutineRecord, routine_id)
        assert stored is not None and (stored.mode, stored.label) == ("depart_at", "lunch")
