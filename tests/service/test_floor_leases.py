"""Floor leases on a session with a controlled clock: who may drive a floor, and what taking it ends."""

from __future__ import annotations

import datetime as dt
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, text
from sqlalchemy.exc import DBAPIError

from service.app import create_app
from service.chairs.models import ChairRecord
from service.cluster import leases
from service.db import make_engine, make_session_factory, unit_of_work
from service.settings import Settings
from service.trips.models import TripRecord

from .conftest import CAREGIVER, corridor_plan, insert_trip, make_settings, wait_for_trip

pytestmark = pytest.mark.postgres

T0 = dt.datetime(2026, 12, 15, 12, 0, tzinfo=dt.UTC)
LEASE_S = 3.0


def _floor_with_chairs(tmp_path: Path) -> tuple[Settings, int, list[int]]:
    """A plan and three chairs, written by the real app (which then shuts down and releases its leases)."""
    settings = make_settings(tmp_path / "leases.db")
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        chairs = [client.post("/chairs", json={"name": f"c{i}", "floorplan_id": plan_id,
                                               "pose": {"x": 0.0, "y": 1.5 * i - 1.5}}, headers=CAREGIVER).json()["id"]
                  for i in range(3)]
    return settings, plan_id, chairs


def test_one_holder_at_a_time_until_the_lease_lapses(tmp_path: Path) -> None:
    settings, plan_id, _ = _floor_with_chairs(tmp_path)
    sessions = make_session_factory(make_engine(settings))
    with unit_of_work(sessions) as session:
        assert leases.try_take_floor(session, plan_id, "a:1:x", T0, LEASE_S)[0]
    with unit_of_work(sessions) as session:
        taken, holder, how = leases.try_take_floor(session, plan_id, "b:2:y", T0 + dt.timedelta(seconds=2), LEASE_S)
        assert (taken, holder, how) == (False, "a:1:x", "held")
        assert leases.renew_floors(session, "a:1:x", T0 + dt.timedelta(seconds=2), LEASE_S) == {plan_id}
    with unit_of_work(sessions) as session:  # renewed at 2 s: still held at 4 s
        assert not leases.try_take_floor(session, plan_id, "b:2:y", T0 + dt.timedelta(seconds=4), LEASE_S)[0]
    with unit_of_work(sessions) as session:  # lapsed at 5 s
        taken, holder, how = leases.try_take_floor(session, plan_id, "b:2:y", T0 + dt.timedelta(seconds=5.1), LEASE_S)
        assert (taken, holder, how) == (True, "a:1:x", "its lease on the floor lapsed")
        # The old holder's renewal finds nothing to renew: it has lost the floor.
        assert leases.renew_floors(session, "a:1:x", T0 + dt.timedelta(seconds=5.2), LEASE_S) == set()
    with unit_of_work(sessions) as session:
        assert leases.release_floors(session, "b:2:y") == [plan_id]
        assert leases.lease_of(session, plan_id) == (None, None)
        assert leases.try_take_floor(session, plan_id, "a:1:x", T0 + dt.timedelta(seconds=6), LEASE_S)[:2] == (
            True, None)
        handovers = session.scalar(select(leases.FloorLeaseRecord.handovers))
        assert handovers == 2


def test_a_dead_process_on_this_host_is_not_waited_out(tmp_path: Path) -> None:
    settings, plan_id, _ = _floor_with_chairs(tmp_path)
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    dead = f"{socket.gethostname()}:{gone.pid}:dead"
    alive = f"{socket.gethostname()}:{os.getppid()}:alive"
    assert leases.holder_is_dead_here(dead) and not leases.holder_is_dead_here(alive)
    assert not leases.holder_is_dead_here(f"elsewhere:{gone.pid}:x")  # another host: judged by its lease
    sessions = make_session_factory(make_engine(settings))
    with unit_of_work(sessions) as session:
        assert leases.try_take_floor(session, plan_id, dead, T0, LEASE_S)[0]
    with unit_of_work(sessions) as session:
        here = leases.process_identity()  # a process of this host (the dead one's node)
        taken, _, how = leases.try_take_floor(session, plan_id, here, T0 + dt.timedelta(seconds=1), LEASE_S)
        assert taken and how == "its process no longer exists on this host"


def test_a_long_host_name_gives_an_identity_that_fits_the_owner_column(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    # Host names of up to 255 characters exist (not on Linux, elsewhere); the trip's owner column holds 100.
    monkeypatch.setattr(socket, "gethostname", lambda: "care-home-node-" + "x" * 240)
    identity = leases.process_identity()
    assert len(identity) <= 100, identity
    assert identity != leases.process_identity()  # a new token for every process life
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    dead = f"{leases.host_part()}:{gone.pid}:dead"
    assert leases.holder_is_dead_here(dead)  # recognised as this host's by the same shortening
    monkeypatch.setattr(socket, "gethostname", lambda: "care-home-node-" + "y" * 240)
    assert not leases.holder_is_dead_here(dead)  # another long name with the same start is another host
    settings, plan_id, chairs = _floor_with_chairs(tmp_path)
    insert_trip(settings, chairs[0], plan_id, "running", identity, T0)  # stored whole, not cut
    sessions = make_session_factory(make_engine(settings))
    with unit_of_work(sessions) as session:
        assert session.scalars(select(TripRecord.owner)).one() == identity


def test_taking_a_floor_interrupts_the_old_owners_running_trips_and_takes_its_queued_ones(tmp_path: Path) -> None:
    settings, plan_id, chairs = _floor_with_chairs(tmp_path)
    for chair_id, status, owner in ((chairs[0], "running", "old:1:a"), (chairs[1], "queued", "old:1:a"),
                                    (chairs[2], "queued", None)):
        insert_trip(settings, chair_id, plan_id, status, owner, T0)
    sessions = make_session_factory(make_engine(settings))
    with unit_of_work(sessions) as session:
        assert leases.floors_with_work(session) == {plan_id}
        done = leases.take_over(session, plan_id, "new:2:b", "old:1:a", T0, "its lease on the floor lapsed")
    with unit_of_work(sessions) as session:
        trips = {t.chair_id: t for t in session.scalars(select(TripRecord))}
        chair_rows = {c.id: c for c in session.scalars(select(ChairRecord))}
        assert len(done.interrupted) == 1 and len(done.requeued) == 1
        running = trips[chairs[0]]
        # A lapsed lease: it may have stopped, stalled, or lost the database (it was once said to have stopped).
        assert running.status == "interrupted" and "did not renew its lease on the floor in time" in running.reason
        assert "old:1:a" in running.reason and "new:2:b" in running.reason
        assert chair_rows[chairs[0]].status == "stopped"  # a caregiver checks the rider
        # Queued ones never moved: the new owner starts them, oldest first.
        assert trips[chairs[1]].status == "queued" and trips[chairs[1]].owner is None
        assert trips[chairs[2]].status == "queued"
        assert chair_rows[chairs[1]].status == "busy" and chair_rows[chairs[2]].status == "busy"
        assert [row[1] for row in leases.unowned_queued_trips(session, {plan_id})] == [chairs[1], chairs[2]]


def test_a_holder_stalled_inside_a_transaction_is_fenced_out_when_its_floor_is_taken(tmp_path: Path) -> None:
    """A make test run of 2026-12-23 (test_cluster_live, PostgreSQL): the floor's owner, frozen by
    SIGSTOP between its writer's ownership check and its commit, woke after the takeover and committed four
    samples onto the trip the new owner had ended. Frozen inside a transaction, it also holds the row locks of
    its writes and renewals, and the new owner would wait on them for as long as it stayed frozen."""
    settings, plan_id, chairs = _floor_with_chairs(tmp_path)
    if not settings.database_url.startswith("postgresql"):
        pytest.skip("PostgreSQL sessions (SQLite has one writer at a time, behind a file lock)")
    stale = "old:1:a"
    insert_trip(settings, chairs[0], plan_id, "running", stale, T0)
    with unit_of_work(make_session_factory(make_engine(settings))) as session:
        assert leases.try_take_floor(session, plan_id, stale, T0, LEASE_S)[0]
        trip_id = session.scalar(select(TripRecord.id))
    # The stale holder's control plane, frozen mid-transaction: a sample written, the trip's progress and the
    # lease row updated (its writer's batch and its renewal), nothing committed.
    frozen = make_engine(settings, application_name=leases.fence_name(stale)).connect()
    frozen.begin()
    frozen.execute(text("INSERT INTO telemetry_samples (trip_id, seq, t, x, y, theta, v_right, v_left, lyapunov, "
                        "lyapunov_rate, waypoint, phase) VALUES (:id, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 'driving')"),
                   {"id": trip_id})
    frozen.execute(text("UPDATE trips SET progress = 0.5 WHERE id = :id"), {"id": trip_id})
    frozen.execute(text("UPDATE floor_leases SET renewed_at = renewed_at WHERE floorplan_id = :id"), {"id": plan_id})
    # Another process takes the floor once the lease has lapsed; a lock it would wait for fails it in 2 s.
    taker = make_session_factory(make_engine(settings, lock_timeout_ms=2000))
    with unit_of_work(taker) as session:
        taken, previous, how = leases.try_take_floor(session, plan_id, "new:2:b", T0 + dt.timedelta(seconds=5.1),
                                                     LEASE_S)
        assert (taken, previous, how) == (True, stale, "its lease on the floor lapsed")
        done = leases.take_over(session, plan_id, "new:2:b", previous, T0 + dt.timedelta(seconds=5.1), how)
    assert done.interrupted == (trip_id,)
    # The stale process wakes: its transaction is gone, and nothing of it landed.
    with pytest.raises(DBAPIError):
        frozen.commit()
    frozen.close()
    with unit_of_work(taker) as session:
        trip = session.get(TripRecord, trip_id)
        assert trip is not None and trip.status == "interrupted" and trip.progress == 0.0
        assert session.scalar(text("SELECT count(*) FROM telemetry_samples")) == 0
    # Its own sessions are not the fence's: a process never ends itself.
    assert leases.fence_name(stale) != leases.fence_name("new:2:b")


def test_the_lease_defaults_to_3_s_on_postgresql_and_10_s_on_sqlite() -> None:
    # On SQLite every writer waits behind the longest write (storing a 5 MB plan held the lock ~3 s): a 3 s lease
    # there made the owner give its floor up, stopping every chair on it, for one big request.
    assert Settings(database_url="postgresql+psycopg://u@h/d").floor_lease == 3.0
    assert Settings(database_url="sqlite:///x.db").floor_lease == 10.0
    assert Settings(database_url="sqlite:///x.db", floor_lease_s=2.0).floor_lease == 2.0


def test_a_request_posted_before_the_floor_was_taken_is_not_carried_out_by_the_new_owner(tmp_path: Path) -> None:
    # A stop asked of the previous owner was acted on by it (or it died, and taking the floor stopped its chairs);
    # replayed by the new owner it would stop a chair released since.
    settings, plan_id, chairs = _floor_with_chairs(tmp_path)
    sessions = make_session_factory(make_engine(settings))
    with unit_of_work(sessions) as session:
        leases.post_request(session, plan_id, "stop", "a:1:x", chair_id=chairs[0], reason="rider asked")
    posted = dt.datetime.now(dt.UTC)
    with unit_of_work(sessions) as session:
        before = posted - dt.timedelta(seconds=30)
        def stops(since: dt.datetime, reader: str) -> list[int | None]:
            return [r.chair_id for r in leases.requests_since(session, {plan_id: since}, reader) if r.kind == "stop"]

        assert stops(before, "b:2:y") == [chairs[0]]
        assert stops(before, "a:1:x") == []  # not its own
        assert stops(posted + dt.timedelta(seconds=1), "b:2:y") == []
        assert leases.requests_since(session, {}, "b:2:y") == []


@pytest.mark.parametrize("renewal", ["refused", "lost"])
def test_a_floor_given_up_says_whether_the_database_refused_the_renewal_or_the_lease_was_lost(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, renewal: str) -> None:
    # Both stop every chair on the floor (another process may drive it now); the caregiver reading the trip
    # learns which: a locked or unreachable database (the lease ran out unrenewed), or a lease already gone.
    from sqlalchemy.exc import OperationalError

    settings = make_settings(tmp_path / "renewal.db", floor_lease_s=1.0, time_scale=1.0)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        chair = client.post("/chairs", json={"name": "c", "floorplan_id": plan_id, "pose": {"x": 0.0, "y": 0.0}},
                            headers=CAREGIVER).json()["id"]
        trip = client.post("/navigate", json={"chair_id": chair, "destination": "Dining room"}, headers=CAREGIVER)
        trip_id = trip.json()["trip_id"]
        wait_for_trip(client, trip_id, {"running"})

        def refused(*_: object) -> set[int]:
            raise OperationalError("UPDATE floor_leases", {}, Exception("database is locked"))

        monkeypatch.setattr(leases, "renew_floors", refused if renewal == "refused" else lambda *_: set())
        ended = wait_for_trip(client, trip_id, {"interrupted"}, timeout_s=10.0)
        if renewal == "refused":
            assert "could not renew the floor's lease in time: the database refused or did not answer the renewal " \
                   "(the database is locked by another writer)" in ended["reason"], ended["reason"]
        else:
            reason = ended["reason"]
            assert "renewed it too late" in reason or "ran out before it could be renewed" in reason, reason
        assert client.get(f"/chairs/{chair}", headers=CAREGIVER).json()["status"] == "stopped"


def test_a_dead_holder_is_taken_over_at_once_only_by_a_process_of_its_own_node(tmp_path: Path) -> None:
    # NODE_NAME names the machine in identities: two containers on one host are two nodes, and neither can see
    # the other's processes — so only the dead process's own node may skip the lease.
    settings, plan_id, _ = _floor_with_chairs(tmp_path)
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    sessions = make_session_factory(make_engine(settings))
    with unit_of_work(sessions) as session:
        assert leases.try_take_floor(session, plan_id, f"node-a:{gone.pid}:dead", T0, LEASE_S)[0]
    soon = T0 + dt.timedelta(seconds=1)
    with unit_of_work(sessions) as session:
        assert not leases.try_take_floor(session, plan_id, "node-b:2:y", soon, LEASE_S)[0]  # waits the lease out
    with unit_of_work(sessions) as session:
        taken, _, how = leases.try_take_floor(session, plan_id, leases.process_identity("node-a"), soon, LEASE_S)
        assert taken and how == "its process no longer exists on this host"
    assert leases.process_identity("node-a").startswith("node-a:")
    assert Settings(node_name="node-b").node_name == "node-b"
    with pytest.raises(ValueError, match="node_name"):
        Settings(node_name="bad:name")


def test_a_lapsed_lease_is_taken_by_one_process_only_its_old_holder_included(tmp_path: Path) -> None:
    # After a database outage both processes found the floor's lease lapsed: its old holder "took" it back without
    # writing anything (it was its own), the other took it by compare-and-set, and both drove the floor.
    settings, plan_id, _ = _floor_with_chairs(tmp_path)
    sessions = make_session_factory(make_engine(settings))
    with unit_of_work(sessions) as session:
        assert leases.try_take_floor(session, plan_id, "a:1:x", T0, LEASE_S)[0]
    later = T0 + dt.timedelta(seconds=LEASE_S + 1)
    with unit_of_work(sessions) as session:
        again = leases.try_take_floor(session, plan_id, "a:1:x", later, LEASE_S)
    with unit_of_work(sessions) as session:
        rival = leases.try_take_floor(session, plan_id, "b:2:y", later, LEASE_S)
    assert again == (True, "a:1:x", "this process's own lease on the floor had lapsed")
    assert rival == (False, "a:1:x", "held")
    with unit_of_work(sessions) as session:
        assert leases.lease_of(session, plan_id) == ("a:1:x", later + dt.timedelta(seconds=LEASE_S))
