"""Several service processes on one database, end to end: real uvicorn processes on loopback ports.

Each floor is driven by exactly one live process (its lease); any process serves any request. Run on
SQLite here and on PostgreSQL by the PostgreSQL pass (LISTEN/NOTIFY there). Chairs run 10× real time;
every wait has a deadline.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import create_engine, text
from standardwebhooks import Webhook

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY, corridor_plan, database_url_for
from .live_server import LiveServer, wait_for
from .sse import EventReader
from .webhook_receiver import Receiver

pytestmark = [pytest.mark.live, pytest.mark.postgres]

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
LEASE_S = 2.0


class Cluster:
    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.database_url = database_url_for(tmp_path / "cluster.db")
        self.servers: list[LiveServer] = []

    def start(self, name: str, **env: str) -> LiveServer:
        values = {
            "WHEELCHAIR_NAV_DATABASE_URL": self.database_url,
            "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
            "WHEELCHAIR_NAV_TIME_SCALE": "10",
            "WHEELCHAIR_NAV_CONTROL_HZ": "40",
            "WHEELCHAIR_NAV_TELEMETRY_FLUSH_S": "0.1",
            "WHEELCHAIR_NAV_FLOOR_LEASE_S": str(LEASE_S),
            "WHEELCHAIR_NAV_SCHEDULER_LEASE_S": "2",
            "WHEELCHAIR_NAV_SCHEDULER_POLL_S": "0.25",
            **env,
        }
        server = LiveServer(self.tmp_path / "unused.db", values, self.tmp_path / f"{name}.log")
        self.servers.append(server)
        return server.start()

    def sql(self, statement: str, params: dict[str, Any] | None = None) -> list[tuple[Any, ...]]:
        engine = create_engine(self.database_url)
        try:
            with engine.begin() as connection:
                result = connection.execute(text(statement), params or {})
                return [tuple(row) for row in result] if result.returns_rows else []
        finally:
            engine.dispose()

    def freeze(self, pid: int) -> None:
        """SIGSTOP ``pid``, at a moment it does not hold SQLite's write lock: frozen holding it, it would keep
        every process on the file from writing (a takeover included) until it wakes — SQLite's one writer,
        which no process can take from another; PostgreSQL ends a frozen holder's sessions instead."""
        database = self.tmp_path / "cluster.db"
        for _ in range(50):
            os.kill(pid, signal.SIGSTOP)
            if not self.database_url.startswith("sqlite") or not _holds_wal_write_lock(pid, database):
                return
            os.kill(pid, signal.SIGCONT)
            time.sleep(0.01)
        raise AssertionError(f"process {pid} held SQLite's write lock at every one of 50 tries")

    def floor_holder_pid(self, floorplan_id: int) -> int | None:
        rows = self.sql("SELECT holder FROM floor_leases WHERE floorplan_id = :id", {"id": floorplan_id})
        return int(rows[0][0].split(":")[1]) if rows and rows[0][0] else None


def _holds_wal_write_lock(pid: int, database: Path) -> bool:
    """Whether ``pid`` holds the write lock of SQLite database ``database`` in WAL mode: a POSIX write lock
    on byte 120 of its ``-shm`` file (the unix VFS's WAL_WRITE_LOCK), as /proc/locks lists it."""
    shm = Path(f"{database}-shm")
    if not shm.exists():
        return False
    inode = shm.stat().st_ino
    for line in Path("/proc/locks").read_text().splitlines():
        fields = line.split()
        if len(fields) >= 8 and fields[1] == "POSIX" and fields[3] == "WRITE" and fields[4] == str(pid) \
                and fields[5].rsplit(":", 1)[-1] == str(inode) and fields[6] == "120":
            return True
    return False


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    made = Cluster(tmp_path)
    yield made
    for server in made.servers:
        if server.process is not None and server.process.poll() is None:
            for pid in {server.process.pid, server.control_pid}:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGCONT)  # in case a test left it frozen
        server.kill()


def _setup(http: httpx.Client, chairs: int = 3, name: str = "Test corridor",
           comfort: dict[str, float] | None = None) -> tuple[int, list[int]]:
    body = corridor_plan(name)
    body["destinations"].append({"name": "Porch", "x": 3.0, "y": 1.8})
    if comfort is not None:
        body["chair"]["comfort"] = comfort
    plan = http.post("/floorplans", json=body, headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    plan_id = plan.json()["id"]
    ids = []
    for index in range(chairs):
        body = {"name": f"{name} chair-{index + 1}", "floorplan_id": plan_id,
                "pose": {"x": 0.0, "y": 1.5 * index - 1.5}}
        response = http.post("/chairs", json=body, headers=CAREGIVER)
        assert response.status_code == 201, response.text
        ids.append(response.json()["id"])
    return plan_id, ids


def _send(http: httpx.Client, chair_id: int, destination: str | tuple[float, float] = "Dining room") -> int:
    target = {"destination": destination} if isinstance(destination, str) else dict(zip("xy", destination, strict=True))
    response = http.post("/navigate", json={"chair_id": chair_id, **target}, headers=CAREGIVER)
    assert response.status_code == 202, response.text
    return response.json()["trip_id"]


def _trip(http: httpx.Client, trip_id: int) -> dict[str, Any]:
    response = http.get(f"/trips/{trip_id}", headers=VIEWER)
    assert response.status_code == 200, response.text
    return response.json()


def _until(http: httpx.Client, trip_id: int, statuses: set[str], timeout_s: float = 40.0) -> dict[str, Any]:
    return wait_for(f"trip {trip_id} {statuses}", lambda: (t := _trip(http, trip_id))["status"] in statuses and t,
                     timeout_s)


def _assert_telemetry_whole(cluster: Cluster, trip_id: int) -> int:
    """One driver wrote the trip's samples: numbered 0..n-1 without a gap or a double."""
    rows = cluster.sql("SELECT seq FROM telemetry_samples WHERE trip_id = :id ORDER BY seq", {"id": trip_id})
    seqs = [row[0] for row in rows]
    assert seqs == list(range(len(seqs))), f"trip {trip_id}: samples {seqs[:5]}… not one contiguous run"
    return len(seqs)


def test_trips_asked_of_either_process_are_driven_once_by_the_floors_owner(cluster: Cluster) -> None:
    first = cluster.start("first")
    second = cluster.start("second")
    with httpx.Client(base_url=first.url, timeout=10.0) as one, httpx.Client(base_url=second.url, timeout=10.0) as two:
        plan_id, chairs = _setup(one)
        trips = [_send(one, chairs[0]), _send(two, chairs[2], "Porch")]
        for trip_id in trips:
            assert _until(two, trip_id, FINAL)["status"] == "succeeded"
        owners = {row[0] for row in cluster.sql("SELECT owner FROM trips")}
        assert len(owners) == 1, owners  # one process drove the floor
        holder = cluster.floor_holder_pid(plan_id)
        assert holder in (first.control_pid, second.control_pid)
        assert owners.pop().split(":")[1] == str(holder)
        for trip_id in trips:
            assert _assert_telemetry_whole(cluster, trip_id) > 0
        # A stop and a cancel asked of the process that does not drive the floor reach the one that does.
        other = two if holder == first.control_pid else one
        cancelled = _send(other, chairs[1], (4.5, -1.2))
        _until(other, cancelled, {"running"})
        answer = other.post(f"/trips/{cancelled}/cancel", headers=CAREGIVER)
        assert answer.status_code == 200, answer.text
        assert answer.json()["status"] == "cancelled"
        stopped = _send(other, chairs[0], (1.5, -1.5))
        _until(other, stopped, {"running"})
        answer = other.post(f"/chairs/{chairs[0]}/stop", json={"reason": "rider asked"}, headers=CAREGIVER)
        assert answer.status_code == 200 and answer.json()["status"] == "stopped", answer.text
        ended = _until(other, stopped, FINAL, timeout_s=5.0)
        assert ended["status"] == "cancelled" and "rider asked" in ended["reason"]
        poses = [_trip(one, stopped)["pose"]["x"]]
        time.sleep(0.5)
        poses.append(_trip(one, stopped)["pose"]["x"])
        assert poses[0] == pytest.approx(poses[1], abs=1e-6)  # it does not drive on
    assert first.terminate() and second.terminate()


def test_kill_9_of_the_floors_owner_the_other_takes_the_floor_within_the_lease(cluster: Cluster) -> None:
    first = cluster.start("first")
    second = cluster.start("second")
    with httpx.Client(base_url=first.url, timeout=10.0) as one, httpx.Client(base_url=second.url, timeout=10.0) as two:
        plan_id, chairs = _setup(one)
        trip_id = _send(one, chairs[0])
        _until(one, trip_id, {"running"})
        owner_pid = cluster.floor_holder_pid(plan_id)
        owner, survivor, survivor_http = ((first, second, two) if owner_pid == first.control_pid
                                          else (second, first, one))
        time.sleep(0.6)  # a few telemetry batches
        # Frozen, not dead (a stalled host): nobody on this host can tell, so the lease is waited out.
        cluster.freeze(owner.control_pid)  # the process that drives the chairs
        frozen_at = time.monotonic()
        samples_at_freeze = _assert_telemetry_whole(cluster, trip_id)
        ended = _until(survivor_http, trip_id, FINAL, timeout_s=LEASE_S + 5.0)
        took_s = time.monotonic() - frozen_at
        assert ended["status"] == "interrupted", ended
        assert "did not renew its lease on the floor in time" in ended["reason"]  # frozen: not known to be dead
        assert "lease on the floor lapsed" in ended["reason"]
        assert took_s <= LEASE_S + 1.0 + 0.5, f"took {took_s:.2f} s"  # lease + 1 s (+ this test's polling)
        assert cluster.floor_holder_pid(plan_id) == survivor.control_pid
        chair = survivor_http.get(f"/chairs/{chairs[0]}", headers=VIEWER).json()
        assert chair["status"] == "stopped"  # a caregiver checks the rider; never driven on silently
        assert _assert_telemetry_whole(cluster, trip_id) == samples_at_freeze  # all there, nothing after

        # The frozen process wakes: it has lost the floor and must not drive or write for it any more.
        os.kill(owner.control_pid, signal.SIGCONT)
        new_trip = _send(survivor_http, chairs[2], "Porch")
        assert _until(survivor_http, new_trip, FINAL)["status"] == "succeeded"
        time.sleep(1.0)
        assert _trip(survivor_http, trip_id)["status"] == "interrupted"
        assert _assert_telemetry_whole(cluster, trip_id) == samples_at_freeze
        owners = {row[0] for row in cluster.sql("SELECT owner FROM trips WHERE id = :id", {"id": new_trip})}
        assert owners == {cluster.sql("SELECT holder FROM floor_leases")[0][0]}

        # kill -9 of the new owner: the first process (alive again) takes the floor back.
        survivor.kill()
        owner_http = one if owner is first else two
        # On the far side of the start line from the frozen chair's way to the dining room, and clear of the Porch:
        # a point beside that way once met the frozen chair there (409: shaped chairs get further
        # by the freeze).
        again = _send(owner_http, chairs[1], (1.0, 1.2))
        assert _until(owner_http, again, FINAL, timeout_s=LEASE_S + 40.0)["status"] == "succeeded"


def test_sigterm_hands_the_floor_over_without_interrupting_queued_trips(cluster: Cluster) -> None:
    # One chair at a time on the first process: the second trip waits (queued, its chair never moved).
    # Slow chairs in real time on the first process, so that the moving one is still moving when it is told to
    # stop: the second process's start is in between (at time scale 2 the trip once ended first, CI on a loaded
    # machine, 2026-12-21; at 0.25 m/s it ended first twice in three runs beside a benchmark, 2026-12-23).
    first = cluster.start("first", WHEELCHAIR_NAV_MAX_DRIVING_CHAIRS="1", WHEELCHAIR_NAV_TIME_SCALE="1")
    with httpx.Client(base_url=first.url, timeout=10.0) as one:
        plan_id, chairs = _setup(one, comfort={"cruise_speed": 0.15, "slow_speed": 0.15})
        moving = _send(one, chairs[0])
        _until(one, moving, {"running"})
        waiting = _send(one, chairs[2], "Porch")
        wait_for("the second trip to wait for capacity",
                  lambda: "control capacity" in (_trip(one, waiting)["waiting_for"] or ""), 20.0)
        second = cluster.start("second")
        handed_at = time.monotonic()
        assert first.terminate()
    with httpx.Client(base_url=second.url, timeout=10.0) as two:
        interrupted = _trip(two, moving)
        assert interrupted["status"] == "interrupted" and "shut down" in interrupted["reason"]  # it was moving
        running = _until(two, waiting, {"running"} | FINAL, timeout_s=15.0)
        assert running["status"] == "running", running  # handed over, not interrupted
        assert time.monotonic() - handed_at < LEASE_S + 10.0
        assert cluster.floor_holder_pid(plan_id) == second.control_pid
        assert _until(two, waiting, FINAL)["status"] == "succeeded"
        assert _assert_telemetry_whole(cluster, waiting) > 0


def test_routine_occurrences_fire_exactly_once_across_a_fail_over(cluster: Cluster) -> None:
    env = {"WHEELCHAIR_NAV_ROUTINE_RETRY_S": "0.5", "WHEELCHAIR_NAV_ROUTINE_GRACE_S": "4",
           "WHEELCHAIR_NAV_ROUTINE_LEAD_S": "0", "WHEELCHAIR_NAV_ARRIVE_BY_MARGIN_S": "0.5"}
    first = cluster.start("first", **env)
    second = cluster.start("second", **env)
    count = 200
    with httpx.Client(base_url=first.url, timeout=20.0) as one, httpx.Client(base_url=second.url, timeout=20.0) as two:
        # A hall with a chair per routine (a chair has one routine a minute: a second is a duplicate), all
        # but three stopped: their occurrences are missed ("chair stopped"), recorded once each; the three
        # idle ones make real trips.
        hall = {"name": "Hall", "units": "m", "obstacles": [], "walls": [],
                "destinations": [{"name": "West", "x": 0.0, "y": 0.0}, {"name": "East", "x": 30.0, "y": 20.0}],
                "chair": {"wheelbase": 0.56, "wheel_radius": 0.17, "eta": 0.30, "max_wheel_speed": 5.0}}
        plan = one.post("/floorplans", json=hall, headers=CAREGIVER)
        assert plan.status_code == 201, plan.text
        chairs = []
        for index in range(count):
            pose = {"x": 2.0 + 1.25 * (index % 20), "y": 2.0 + 1.25 * (index // 20), "theta": 0.0}
            body = {"name": f"chair-{index}", "floorplan_id": plan.json()["id"], "pose": pose}
            made = one.post("/chairs", json=body, headers=CAREGIVER)
            assert made.status_code == 201, made.text
            chairs.append(made.json()["id"])
            if index >= 3:
                assert one.post(f"/chairs/{chairs[-1]}/stop", headers=CAREGIVER).status_code == 200
        leader_pid = int(cluster.sql("SELECT holder FROM scheduler_lease WHERE name = 'routines'")[0][0].split(":")[1])
        leader, survivor = (first, two) if leader_pid == first.process.pid else (second, one)  # type: ignore[union-attr]
        routine_ids = []
        created = time.monotonic()
        for index, chair_id in enumerate(chairs):  # each due 4 s after it is made: firing spans the creation
            when = dt.datetime.now(dt.UTC) + dt.timedelta(seconds=4)
            destination = ("East", "West")[index % 2] if index < 3 else "East"
            body = {"chair_id": chair_id, "destination": destination, "schedule": {"at": when.isoformat()},
                    "mode": "depart_at", "label": f"r{index}"}
            response = survivor.post("/routines", json=body, headers=CAREGIVER)
            assert response.status_code == 201, response.text
            routine_ids.append(response.json()["id"])
            if index == count // 2:
                half_at = time.monotonic()
        time.sleep(max(0.0, half_at + 4.5 - time.monotonic()))
        leader.kill()  # mid-way through the firing
        killed_after_s = time.monotonic() - created
        wait_for("every occurrence settled", lambda: len(cluster.sql(
            "SELECT DISTINCT routine_id FROM routine_occurrences WHERE status NOT IN ('pending', 'waiting')"))
            == count, timeout_s=90.0)
        occurrences = cluster.sql("SELECT routine_id, status, reason, trip_id FROM routine_occurrences")
        assert sorted(row[0] for row in occurrences) == sorted(routine_ids), killed_after_s  # none doubled or lost
        for routine_id, status, reason, trip_id in occurrences:
            assert (status == "started") == (trip_id is not None), (routine_id, status, reason)
            assert status in ("started", "missed"), (routine_id, status)
            assert status == "started" or reason, (routine_id, status)  # a missed one says why
        assert sum(row[1] == "started" for row in occurrences) >= 1
        trips_per_routine = cluster.sql("SELECT routine_id, count(*) FROM trips WHERE routine_id IS NOT NULL "
                                        "GROUP BY routine_id")
        assert all(n == 1 for _, n in trips_per_routine)
        holder = cluster.sql("SELECT holder FROM scheduler_lease WHERE name = 'routines'")[0][0]
        assert int(holder.split(":")[1]) != leader_pid  # the survivor fired the rest


def test_a_bridged_chairs_link_is_shown_by_the_process_that_does_not_drive_it(cluster: Cluster) -> None:
    # Only the floor's owner has the chair's link open; the other process shows what the owner wrote with its
    # last lease renewal, saying whose view it is and how old (it once showed nothing, or a link it had closed).
    from .chair_sim_process import ChairSimProcess
    from .test_bridge_live import ETA, ROOM, START

    sim = ChairSimProcess.for_centre_point(cluster.tmp_path / "sim.jsonl", START, ETA).start()
    try:
        real_time = {"WHEELCHAIR_NAV_TIME_SCALE": "1", "WHEELCHAIR_NAV_CONTROL_HZ": "20"}  # a bridged chair
        first, second = cluster.start("a", **real_time), cluster.start("b", **real_time)
        with httpx.Client(base_url=first.url, timeout=10.0) as a, httpx.Client(base_url=second.url, timeout=10.0) as b:
            plan = a.post("/floorplans", json=ROOM, headers=CAREGIVER)
            assert plan.status_code == 201, plan.text
            body = {"name": "bridged", "floorplan_id": plan.json()["id"], "driver": "rosbridge",
                    "bridge": {"url": sim.url}, "pose": dict(zip(("x", "y", "theta"), START, strict=True))}
            created = a.post("/chairs", json=body, headers=CAREGIVER)
            assert created.status_code == 201, created.text
            chair = created.json()["id"]
            trip = _send(a, chair, "window")
            _until(a, trip, {"running"})
            pid = cluster.floor_holder_pid(plan.json()["id"])
            owner, other = (a, b) if first.control_pid == pid else (b, a)

            def link(http: httpx.Client) -> dict[str, Any] | None:
                return http.get(f"/chairs/{chair}", headers=VIEWER).json()["link"]

            mine = wait_for("the owner's view of the link", lambda: (x := link(owner)) and x["state"] == "connected"
                            and x, 10.0)
            assert "as seen" not in (mine["detail"] or "")
            theirs = wait_for("the other process's view", lambda: (x := link(other)) and x["state"] == "connected"
                              and x["latency_ms"] is not None and x, 10.0)  # the round trip measured too
            assert theirs["url"] == sim.url
            assert "by the process driving the floor" in theirs["detail"], theirs
            listed = {c["id"]: c for c in other.get("/chairs", headers=VIEWER).json()}
            assert listed[chair]["link"]["state"] == "connected"
            # The link goes down mid-trip: the owner stops the chair and fails the trip; the other process will
            # not release the chair while the owner still sees the link down.
            sim.kill()
            ended = _until(a, trip, FINAL, timeout_s=20.0)
            assert ended["status"] == "failed", ended
            wait_for("the lost link published", lambda: (x := link(other)) and x["state"] != "connected", 10.0)
            refused = other.post(f"/chairs/{chair}/release", headers=CAREGIVER)
            assert refused.status_code == 409, refused.text
            assert "still not healthy: its link is" in refused.json()["detail"], refused.text
    finally:
        sim.kill()


def test_floors_nobody_holds_are_spread_over_the_processes(cluster: Cluster) -> None:
    # Floors are taken when work appears on them. Once, the process asked first took all of them (one process
    # drove 80 of 100 chairs in the benchmark); a process that drives more floors than another live one now
    # leaves a free floor to it (for up to BALANCE_GRACE_S).
    first = cluster.start("first")
    second = cluster.start("second")
    with httpx.Client(base_url=first.url, timeout=10.0) as one:
        floors = [_setup(one, chairs=1, name=f"Floor {k}") for k in range(4)]
        trips = [_send(one, chairs[0]) for _, chairs in floors]  # every trip asked of the first process
        for trip_id in trips:
            _until(one, trip_id, {"running"} | FINAL)
        holders = [cluster.floor_holder_pid(plan_id) for plan_id, _ in floors]
        pids = [first.control_pid, second.control_pid]
        assert sorted(holders.count(pid) for pid in pids) == [2, 2], holders
        for trip_id in trips:
            assert _until(one, trip_id, FINAL)["status"] == "succeeded"
        members = {row[0].split(":")[1] for row in cluster.sql("SELECT holder FROM cluster_members")}
        assert members == {str(pid) for pid in pids}
    assert first.terminate() and second.terminate()
    assert cluster.sql("SELECT holder FROM cluster_members") == []  # each left on SIGTERM


def test_floors_spread_again_when_a_process_comes_back_after_a_fail_over(cluster: Cluster) -> None:
    # After a fail-over the survivor held every floor, and kept them when a process came back: one process drove
    # everything from then on. Now a process with more than its share leaves idle floors (no trip on them, no
    # chair moving) free, one a lease apart, and the process that came back takes them when work comes.
    first = cluster.start("first")
    second = cluster.start("second")
    with httpx.Client(base_url=first.url, timeout=10.0) as one:
        floors = [_setup(one, chairs=1, name=f"Floor {k}") for k in range(4)]
        for trip_id in [_send(one, chairs[0]) for _, chairs in floors]:
            assert _until(one, trip_id, FINAL)["status"] == "succeeded"
        pids = [cluster.floor_holder_pid(plan_id) for plan_id, _ in floors]
        assert sorted(pids.count(pid) for pid in (first.control_pid, second.control_pid)) == [2, 2], pids
        second.kill()  # kill -9: the survivor takes its floors as work comes to them
        for trip_id in [_send(one, chairs[0], "Lounge") for _, chairs in floors]:
            assert _until(one, trip_id, FINAL)["status"] == "succeeded"
        assert [cluster.floor_holder_pid(plan_id) for plan_id, _ in floors] == [first.control_pid] * 4
        third = cluster.start("third")

        def held_by_first() -> int:
            return [cluster.floor_holder_pid(plan_id) for plan_id, _ in floors].count(first.control_pid)

        wait_for("the survivor to leave two idle floors free", lambda: held_by_first() == 2, 6 * LEASE_S + 10.0)
        time.sleep(LEASE_S)
        assert held_by_first() == 2  # its share, no fewer
        for trip_id in [_send(one, chairs[0]) for _, chairs in floors]:  # every trip asked of the survivor
            assert _until(one, trip_id, FINAL)["status"] == "succeeded"
        holders = [cluster.floor_holder_pid(plan_id) for plan_id, _ in floors]
        assert holders.count(third.control_pid) == 2 and holders.count(first.control_pid) == 2, holders
    assert first.terminate() and third.terminate()


def test_event_streams_on_every_process_tell_the_same_changes_in_the_same_order(cluster: Cluster) -> None:
    # A change made or driven by one process reaches a stream opened on the other (the event log, read by each
    # process's hub), with the same ids; an alert raised by either monitor arrives on both.
    first = cluster.start("first")
    second = cluster.start("second")
    with httpx.Client(base_url=first.url, timeout=10.0) as one, \
            EventReader(first.url, VIEWER) as on_first, EventReader(second.url, VIEWER) as on_second:
        for reader in (on_first, on_second):
            reader.wait_for("the ready event", lambda e: e.event == "ready")
        _, chairs = _setup(one, chairs=2)
        trip = _send(one, chairs[0])
        stopped = one.post(f"/chairs/{chairs[1]}/stop", json={"reason": "rider asked"}, headers=CAREGIVER)
        assert stopped.status_code in (200, 202), stopped.text
        for reader in (on_first, on_second):
            reader.wait_for("the trip's end", lambda e: e.event == "trip.status" and e.data["data"]["trip_id"] == trip
                            and e.data["data"]["status"] in FINAL, 40.0)
            reader.wait_for("the stop's alert", lambda e: e.event == "alert.raised"
                            and e.data["data"]["chair_id"] == chairs[1], 15.0)
    seen = [[(e.id, e.event, e.data) for e in reader.events if e.event not in ("ready", "resync")]
            for reader in (on_first, on_second)]
    common = min(len(seen[0]), len(seen[1]))
    assert common >= 6 and seen[0][:common] == seen[1][:common]
    ids = [int(event_id or 0) for event_id, _, _ in seen[1]]
    assert ids == list(range(ids[0], ids[0] + len(ids)))  # in order, without gaps
    statuses = [data["data"]["status"] for _, kind, data in seen[1]
                if kind == "trip.status" and data["data"]["trip_id"] == trip]
    assert statuses == ["queued", "running", "succeeded"], statuses


def test_webhooks_are_delivered_once_by_one_process_of_the_cluster(cluster: Cluster) -> None:
    # Both processes run a deliverer; the lease lets one deliver. Changes made through either reach the receiver,
    # each once, signed; killing the delivering process hands the delivering over within its lease.
    env = {"WHEELCHAIR_NAV_WEBHOOK_HOSTS": "127.0.0.1", "WHEELCHAIR_NAV_WEBHOOK_POLL_S": "0.2",
           "WHEELCHAIR_NAV_WEBHOOK_RETRY_BASE_S": "0.3"}
    first = cluster.start("first", **env)
    second = cluster.start("second", **env)
    with Receiver() as receiver, httpx.Client(base_url=first.url, timeout=10.0) as one, \
            httpx.Client(base_url=second.url, timeout=10.0) as two:
        made = one.post("/webhooks", json={"url": receiver.url, "event_types": ["chair.status"]}, headers=CAREGIVER)
        assert made.status_code == 201, made.text
        secret = made.json()["secret"]
        _, chairs = _setup(one, chairs=2)
        for http, chair in ((one, chairs[0]), (two, chairs[1])):
            stopped = http.post(f"/chairs/{chair}/stop", json={"reason": "drill"}, headers=CAREGIVER)
            assert stopped.status_code in (200, 202), stopped.text
        receiver.wait_for("four changes", lambda requests: len({r.headers["webhook-id"] for r in requests}) >= 4)
        # Recorded as delivered before the kill (an attempt sent but not yet recorded would be sent again: at least
        # once, not exactly once).
        wait_for("the deliveries recorded", lambda: [d["status"] for d in one.get(
            f"/webhooks/{made.json()['id']}/deliveries", headers=VIEWER).json()] == ["delivered"] * 4)
        holder = cluster.sql("SELECT holder FROM scheduler_lease WHERE name = 'webhooks'")[0][0]
        assert first.process is not None and second.process is not None
        delivering = first if holder.split(":")[1] == str(first.process.pid) else second
        assert holder.split(":")[1] == str(delivering.process.pid), holder
        delivering.kill()
        survivor = two if delivering is first else one
        assert survivor.post(f"/chairs/{chairs[0]}/release", headers=CAREGIVER).status_code == 200
        receiver.wait_for("the release, from the other process", lambda requests: len(
            {r.headers["webhook-id"] for r in requests}) >= 5, timeout_s=30.0)
    ids = [r.headers["webhook-id"] for r in receiver.requests]
    assert len(ids) == len(set(ids)) == 5, ids  # each once
    for request in receiver.requests:
        Webhook(secret).verify(request.body, request.headers)
