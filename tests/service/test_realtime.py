"""Real-time isolation, as behaviour: an emergency stop with any body stops the chair; a trip no
task drives is ended by the supervisor; a full database makes /readyz 503 and loses no trip's final
status; a request that cannot get a database connection in time is answered 503 with Retry-After."""

from __future__ import annotations

import datetime as dt
import itertools
import re
import sqlite3
import time
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.app import create_app

from .conftest import (
    CAREGIVER,
    CHAIR_PROFILE,
    VIEWER,
    corridor_plan,
    insert_trip,
    make_settings,
    navigate,
    sqlite_only,
    wait_for_trip,
)
from .live_server import wait_for
from .prometheus import sample

pytestmark = pytest.mark.postgres

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
STOP_BODIES: list[tuple[dict[str, str], bytes]] = [
    ({"Content-Type": "application/json"}, b'{"reason": "' + b"x" * 501 + b'"}'),  # over-long
    ({"Content-Type": "application/json"}, b'{"reason": "rider unwell", "urgent": true}'),  # extra field
    ({"Content-Type": "text/plain"}, b"stop it now"),  # not JSON
    ({"Content-Type": "application/json"}, b'{"reason": '),  # broken JSON
    ({"Content-Type": "application/json"}, b'{"reason": "\\ud800 lone surrogate"}'),
    ({"Content-Type": "application/octet-stream"}, bytes(range(256)) * 64),  # binary, 16 KB
    ({"Content-Type": "application/json"}, b'{"reason": 42}'),
    ({}, b""),
]


@pytest.mark.parametrize(("headers", "body"), STOP_BODIES)
def test_an_emergency_stop_with_any_body_stops_the_chair(client: TestClient, chair: dict[str, Any],
                                                         headers: dict[str, str], body: bytes) -> None:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, trip_id, {"running"})
    time.sleep(0.2)
    stopped = client.post(f"/chairs/{chair['id']}/stop", content=body, headers={**CAREGIVER, **headers})
    assert stopped.status_code == 200, stopped.text
    assert stopped.json()["status"] == "stopped" and stopped.json()["current_trip_id"] is None
    reason = stopped.json()["status_reason"]
    assert reason.startswith("emergency stop")
    # Within the chair's 500 characters (PostgreSQL refuses more: the stop's record failed there).
    assert len(reason) <= 500 and "\ud800" not in reason
    trip = client.get(f"/trips/{trip_id}", headers=VIEWER).json()
    assert trip["status"] == "cancelled" and trip["reason"] == reason
    pose = client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()["pose"]
    time.sleep(0.3)
    assert client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()["pose"] == pose  # it stays put
    driver = client.app.state.control_plane.drivers.get(chair["id"])  # type: ignore[attr-defined]
    assert driver.wheel_speeds == (0.0, 0.0)


def test_an_emergency_stop_needs_a_caregiver_key_and_an_existing_chair(client: TestClient,
                                                                       chair: dict[str, Any]) -> None:
    assert client.post(f"/chairs/{chair['id']}/stop").status_code == 401
    assert client.post(f"/chairs/{chair['id']}/stop", headers=VIEWER).status_code == 403
    assert client.post("/chairs/999/stop", headers=CAREGIVER).status_code == 404


def test_a_stranded_trip_is_handed_back_or_ended_by_the_supervisor(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "db.sqlite", supervisor_s=0.2)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        ids = []
        for name, y in (("queued-one", 0.0), ("running-one", 1.5)):
            body = {"name": name, "floorplan_id": plan_id, "pose": {"x": 0.0, "y": y}}
            ids.append(client.post("/chairs", json=body, headers=CAREGIVER).json()["id"])
        # Trips this process took (owner) but no task of it drives (as after a lost hand-over). A queued trip
        # that no process has taken is not stranded: it is the queue, and the floor's owner starts it.
        a_minute_ago = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=1)
        mine = client.app.state.control_plane.owner
        for chair_id, status, owner in ((ids[0], "queued", mine), (ids[1], "running", mine)):
            insert_trip(settings, chair_id, plan_id, status, owner, a_minute_ago)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            trips = client.get("/trips", headers=VIEWER).json()["items"]
            if all(t["status"] in FINAL for t in trips):
                break
            time.sleep(0.1)
        by_chair = {t["chair_id"]: t for t in trips}
        # The queued one's chair never moved: handed back, it is driven on by the floor's owner (this process).
        assert by_chair[ids[0]]["status"] == "succeeded", by_chair[ids[0]]
        assert by_chair[ids[1]]["status"] == "interrupted" and "stranded" in by_chair[ids[1]]["reason"]
        chairs = {c["id"]: c for c in client.get("/chairs", headers=VIEWER).json()}
        assert chairs[ids[0]]["status"] == "idle"
        assert chairs[ids[1]]["status"] == "stopped"  # a caregiver checks the rider first
        metrics = client.get("/metrics", headers=VIEWER).text
        assert sample(metrics, "wheelchair_nav_stranded_trips_total") == 2


@sqlite_only
def test_a_full_database_makes_readyz_503_and_loses_no_final_status(tmp_path: Path) -> None:
    database = tmp_path / "full.sqlite"
    settings = make_settings(database, sqlite_max_mb=0.5)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        body = {"name": "chair-1", "floorplan_id": plan_id, "pose": {"x": 0.0, "y": 0.0}}
        chair_id = client.post("/chairs", json=body, headers=CAREGIVER).json()["id"]
        assert client.get("/readyz", headers=VIEWER).status_code == 200
        trip_id = navigate(client, chair_id, destination="Dining room")["trip_id"]
        wait_for_trip(client, trip_id, {"running"})
        # Fill the file to its cap from outside (the service's connections keep the cap).
        with sqlite3.connect(database) as db:
            db.execute("PRAGMA max_page_count = 2147483646")
            db.execute("CREATE TABLE ballast (x BLOB)")
            db.execute("INSERT INTO ballast VALUES (zeroblob(600000))")
        deadline = time.monotonic() + 20
        ready = client.get("/readyz", headers=VIEWER)
        while ready.status_code == 200 and time.monotonic() < deadline:
            time.sleep(0.1)
            ready = client.get("/readyz", headers=VIEWER)
        assert ready.status_code == 503, ready.text
        assert ready.json()["writes"] is False and "full" in ready.json()["detail"]
        assert ready.headers["retry-after"]
        # The trip goes on and ends while its writes wait; then there is room again.
        time.sleep(4.0)
        with sqlite3.connect(database) as db:
            db.execute("DROP TABLE ballast")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            ready = client.get("/readyz", headers=VIEWER)
            trip = client.get(f"/trips/{trip_id}", headers=VIEWER).json()
            if ready.status_code == 200 and trip["status"] in FINAL:
                break
            time.sleep(0.2)
        assert ready.status_code == 200, ready.text
        assert trip["status"] == "succeeded", trip
        samples = client.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"]
        assert len(samples) + trip["tick_stats"]["samples_shed"] == trip["tick_stats"]["ticks"]
        assert "wheelchair_nav_db_write_failures_total" in client.get("/metrics", headers=VIEWER).text


def test_no_database_connection_in_time_is_503_with_retry_after(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "pool.sqlite", db_pool_size=1, db_pool_timeout_s=0.3)
    with TestClient(create_app(settings)) as client:
        client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
        engine = client.app.state.engine  # type: ignore[attr-defined]
        held = engine.connect()  # the only pooled connection, taken as a slow request would
        try:
            started = time.monotonic()
            busy = client.get("/chairs", headers=VIEWER)
            assert busy.status_code == 503
            assert busy.headers["retry-after"] == "1"
            assert "try again" in busy.json()["detail"]
            assert time.monotonic() - started < 2.0
            assert client.get("/healthz").status_code == 200  # the process itself answers
        finally:
            held.close()
        assert client.get("/chairs", headers=VIEWER).status_code == 200


def test_a_routine_is_made_and_pre_flighted_ahead_and_the_chair_leaves_on_time(tmp_path: Path) -> None:
    import datetime as dt

    settings = make_settings(tmp_path / "lead.sqlite", routine_lead_s=3.0, scheduler_poll_s=0.2)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        body = {"name": "chair-1", "floorplan_id": plan_id, "pose": {"x": 0.0, "y": 0.0}}
        chair_id = client.post("/chairs", json=body, headers=CAREGIVER).json()["id"]
        due = dt.datetime.now(dt.UTC) + dt.timedelta(seconds=6)
        routine = client.post("/routines", json={"chair_id": chair_id, "destination": "Dining room",
                                                 "mode": "depart_at", "schedule": {"at": due.isoformat()}},
                              headers=CAREGIVER)
        assert routine.status_code == 201, routine.text
        seen_ready = None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            trips = client.get("/trips", params={"routine_id": routine.json()["id"]}, headers=VIEWER).json()["items"]
            if trips and trips[0]["status"] == "queued" and (trips[0]["waiting_for"] or "").startswith("ready"):
                seen_ready = trips[0]
            if trips and trips[0]["started_at"]:
                break
            time.sleep(0.05)
        assert seen_ready is not None, "the trip was made and pre-flighted before its departure"
        assert seen_ready["preflight"]["status"] == "arrived"
        created = dt.datetime.fromisoformat(trips[0]["created_at"].replace("Z", "+00:00"))
        started = dt.datetime.fromisoformat(trips[0]["started_at"].replace("Z", "+00:00"))
        assert created <= due - dt.timedelta(seconds=2)
        assert due - dt.timedelta(seconds=0.3) <= started <= due + dt.timedelta(seconds=2)
        assert wait_for_trip(client, trips[0]["id"], FINAL)["status"] == "succeeded"


def test_a_trip_past_the_driving_limit_waits_for_capacity_and_then_goes(tmp_path: Path) -> None:
    # Issue 10: past what the control plane can tick on time, a trip waits (saying so) instead of slowing
    # the chairs already moving; it starts once one of them has arrived.
    settings = make_settings(tmp_path / "capacity.db", max_driving_chairs=1)
    with TestClient(create_app(settings)) as client:
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
        first, second = (client.post("/chairs", json={"name": f"c{k}", "floorplan_id": plan["id"],
                                                      "profile": CHAIR_PROFILE,
                                                      "pose": {"x": 0.0, "y": 1.8 * k, "theta": 0.0}},
                                     headers=CAREGIVER).json() for k in (0, 1))
        one = client.post("/navigate", json={"chair_id": first["id"], "x": 5.0, "y": 0.0}, headers=CAREGIVER).json()
        wait_for_trip(client, one["trip_id"], {"running"})
        two = client.post("/navigate", json={"chair_id": second["id"], "x": 5.0, "y": 1.8},
                          headers=CAREGIVER).json()
        seen = set()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            trip = client.get(f"/trips/{two['trip_id']}", headers=CAREGIVER).json()
            if trip["waiting_for"]:
                seen.add(trip["waiting_for"])
            if trip["status"] in ("succeeded", "failed"):
                break
            time.sleep(0.05)
        assert trip["status"] == "succeeded", trip
        assert any("waiting for control capacity" in text for text in seen), seen
        first_trip = client.get(f"/trips/{one['trip_id']}", headers=CAREGIVER).json()
        assert first_trip["status"] == "succeeded"
        # It started only after the first had finished.
        assert trip["started_at"] >= first_trip["finished_at"]
        assert sample(client.get("/metrics", headers=CAREGIVER).text, "wheelchair_nav_capacity_waits_total") == 1


def test_trips_let_through_together_never_overrun_the_driving_limit(tmp_path: Path) -> None:
    # Trips whose pre-flights end together once all saw room and drove past the limit (268 chairs moving
    # under a limit of 150 in the 1,000-routines benchmark).
    settings = make_settings(tmp_path / "overrun.db", max_driving_chairs=2)
    with TestClient(create_app(settings)) as client:
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
        chairs = [client.post("/chairs", json={"name": f"c{k}", "floorplan_id": plan["id"], "profile": CHAIR_PROFILE,
                                               "pose": {"x": 0.0, "y": -1.8 + 1.2 * k, "theta": 0.0}},
                              headers=CAREGIVER).json() for k in range(4)]
        trips = [client.post("/navigate", json={"chair_id": c["id"], "x": 1.5, "y": -1.8 + 1.2 * k},
                             headers=CAREGIVER).json()["trip_id"] for k, c in enumerate(chairs)]
        most = 0
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            # One query, one snapshot (reading the trips one by one would straddle a hand-over).
            most = max(most, client.get("/trips", params={"status": "running"}, headers=CAREGIVER).json()["total"])
            statuses = [client.get(f"/trips/{t}", headers=CAREGIVER).json()["status"] for t in trips]
            if all(s in ("succeeded", "failed") for s in statuses):
                break
            time.sleep(0.02)
        assert statuses == ["succeeded"] * 4
        assert most <= 2


HALL = {"name": "Hall", "units": "m", "obstacles": [],
        "walls": [{"x1": -1.0, "y1": -1.2, "x2": 7.0, "y2": -1.2, "thickness": 0.1, "label": "hall wall"},
                  {"x1": -1.0, "y1": 1.2, "x2": 7.0, "y2": 1.2, "thickness": 0.1, "label": "hall wall"}],
        "destinations": [{"name": "West", "x": 0.0, "y": 0.0}, {"name": "East", "x": 6.0, "y": 0.0}],
        "chair": dict(CHAIR_PROFILE), "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0}}


def test_two_chairs_swapping_ends_of_a_hall_both_arrive_at_a_driving_limit_of_one(tmp_path: Path) -> None:
    # The chair let through drives to the other's place and waits for it to move out of the way; the other's
    # trip waits for control capacity that the first holds. Without a loan of the waiting chair's room
    # neither moves again and the first fails after the traffic wait.
    settings = make_settings(tmp_path / "swap.db", max_driving_chairs=1)
    with TestClient(create_app(settings)) as client:
        plan = client.post("/floorplans", json=HALL, headers=CAREGIVER).json()
        west, east = (client.post("/chairs", json={"name": name, "floorplan_id": plan["id"], "profile": CHAIR_PROFILE,
                                                   "pose": {"x": x, "y": 0.0, "theta": theta}},
                                  headers=CAREGIVER).json() for name, x, theta in (("w", 0.0, 0.0), ("e", 6.0, 3.1416)))
        # The east chair's trip first: it waits for the west chair's place, which frees once that one drives.
        east_trip = client.post("/navigate", json={"chair_id": east["id"], "x": 0.0, "y": 0.0, "wait": True},
                                headers=CAREGIVER).json()["trip_id"]
        west_trip = client.post("/navigate", json={"chair_id": west["id"], "x": 6.0, "y": 0.0, "wait": True},
                                headers=CAREGIVER).json()["trip_id"]
        waits: set[str] = set()
        deadline = time.monotonic() + 90.0  # on a busy machine too (a deadlock ends the first trip 'failed')
        while time.monotonic() < deadline:
            trips = [client.get(f"/trips/{t}", headers=CAREGIVER).json() for t in (east_trip, west_trip)]
            waits.update(trip["waiting_for"] for trip in trips if trip["waiting_for"])
            if all(trip["status"] in FINAL for trip in trips):
                break
            time.sleep(0.05)
        assert [trip["status"] for trip in trips] == ["succeeded", "succeeded"], (trips, waits)
        # The east chair had to move for the west one to arrive, and only a loan could let it: the west one held
        # the only room. (Whether its trip is seen waiting for capacity first depends on timing: lent at once
        # when the west chair already stands waiting for it.)
        loans = re.search(r"^wheelchair_nav_capacity_loans_total (\d+)",
                          client.get("/metrics", headers=CAREGIVER).text, re.M)
        assert loans is not None and int(loans.group(1)) >= 1


def _queue_behind_one_driving(client: TestClient, count: int) -> list[int]:
    """``count`` chairs on the corridor, one trip each: the first drives 6 m, each of the others is sent once the
    one before it waits for control capacity (MAX_DRIVING_CHAIRS 1; at time scale 2 the first trip, about 5 s,
    outlasts the others' queueing). Their trip ids, in the order sent."""
    plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
    chairs = [client.post("/chairs", json={"name": f"c{k}", "floorplan_id": plan["id"], "profile": CHAIR_PROFILE,
                                           "pose": {"x": 0.0, "y": -1.8 + 1.2 * k, "theta": 0.0}},
                          headers=CAREGIVER).json() for k in range(count)]
    trips = []
    for k, chair in enumerate(chairs):
        trip = client.post("/navigate", json={"chair_id": chair["id"], "x": 6.0 if k == 0 else 1.0,
                                              "y": -1.8 + 1.2 * k}, headers=CAREGIVER).json()["trip_id"]
        trips.append(trip)
        if k == 0:
            wait_for_trip(client, trip, {"running"})
        else:
            wait_for(f"trip {trip} to wait for capacity", lambda trip=trip: "control capacity" in (
                client.get(f"/trips/{trip}", headers=CAREGIVER).json()["waiting_for"] or ""), 20.0, 0.02)
    return trips


def test_a_trip_cancelled_while_waiting_for_capacity_gives_its_place_to_the_next(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "skip.db", max_driving_chairs=1, time_scale=2.0, control_hz=20.0)
    with TestClient(create_app(settings)) as client:
        trips = _queue_behind_one_driving(client, 3)
        assert client.post(f"/trips/{trips[1]}/cancel", headers=CAREGIVER).status_code == 200
        finals = [wait_for_trip(client, trip, FINAL, 60.0) for trip in trips]
        assert [t["status"] for t in finals] == ["succeeded", "cancelled", "succeeded"], finals
        assert finals[2]["started_at"] >= finals[0]["finished_at"]
        assert finals[1]["started_at"] is None  # it never moved


def test_past_the_measured_control_load_a_trip_waits_though_under_the_driving_limit(tmp_path: Path) -> None:
    # On slower or shared cores the ticks' own work says how many chairs fit: a load limit so low that one chair's
    # measured ticks pass it leaves room for that one only (never for none), whatever MAX_DRIVING_CHAIRS allows.
    settings = make_settings(tmp_path / "load.db", max_driving_chairs=100, control_load_limit=1e-6)
    with TestClient(create_app(settings)) as client:
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
        first, second = (client.post("/chairs", json={"name": f"c{k}", "floorplan_id": plan["id"],
                                                      "profile": CHAIR_PROFILE,
                                                      "pose": {"x": 0.0, "y": 1.8 * k, "theta": 0.0}},
                                     headers=CAREGIVER).json() for k in (0, 1))
        one = client.post("/navigate", json={"chair_id": first["id"], "x": 5.0, "y": 0.0}, headers=CAREGIVER).json()
        wait_for_trip(client, one["trip_id"], {"running"})
        two = client.post("/navigate", json={"chair_id": second["id"], "x": 5.0, "y": 1.8},
                          headers=CAREGIVER).json()
        waiting = wait_for("the second trip to wait for capacity", lambda: client.get(
            f"/trips/{two['trip_id']}", headers=CAREGIVER).json()["waiting_for"], 20.0, 0.02)
        assert "waiting for control capacity" in waiting and "limit now (1)" in waiting, waiting
        metrics = client.get("/metrics", headers=CAREGIVER).text
        assert sample(metrics, "wheelchair_nav_control_capacity_chairs") == 1
        work = re.search(r"^wheelchair_nav_tick_work_per_chair_seconds (\S+)$", metrics, re.M)
        assert work is not None and float(work.group(1)) > 0.0
        finals = [wait_for_trip(client, trip, FINAL, 60.0) for trip in (one["trip_id"], two["trip_id"])]
        assert [t["status"] for t in finals] == ["succeeded", "succeeded"]
        assert finals[1]["started_at"] >= finals[0]["finished_at"]


def test_control_capacity_follows_the_measured_tick_work(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "policy.db", max_driving_chairs=150, control_load_limit=0.5)
    with TestClient(create_app(settings)) as client:
        runner = client.app.state.control_plane
        assert runner.control_capacity() == 150  # nothing measured yet: the setting
        period = runner.period_s
        # Half the period is room for 125 chairs whose ticks take 0.4 % of it each (to rounding).
        runner.metrics.observe_tick_work(period * 0.004 * 10, 10)
        assert runner.control_capacity() in (124, 125)
        runner.metrics.observe_tick_work(period * 0.02 * 10, 10)  # dearer ticks: the average follows
        assert runner.control_capacity() < 124
        runner.metrics.tick_work_per_chair_s = period  # a chair's ticks alone fill the period
        assert runner.control_capacity() == 1  # never none
        runner.metrics.tick_work_per_chair_s = period * 0.001
        assert runner.control_capacity() == 150


def test_trips_waiting_for_capacity_go_in_the_order_they_came(tmp_path: Path) -> None:
    # 1,000 routines in a minute: waiters that only polled for room left in whatever order they looked, some
    # 45 s late while later ones left at once. First come, first served.
    settings = make_settings(tmp_path / "order.db", max_driving_chairs=1, time_scale=2.0, control_hz=20.0)
    with TestClient(create_app(settings)) as client:
        trips = _queue_behind_one_driving(client, 4)
        assert client.get(f"/trips/{trips[0]}", headers=CAREGIVER).json()["status"] == "running"
        finals = [wait_for_trip(client, trip, FINAL, 60.0) for trip in trips]
        assert [t["status"] for t in finals] == ["succeeded"] * 4
        starts = [t["started_at"] for t in finals]
        assert starts == sorted(starts), starts
        # One at a time: each left after the one before it had arrived.
        assert all(later["started_at"] >= earlier["finished_at"] for earlier, later in itertools.pairwise(finals))


def test_telemetry_time_counts_from_started_at_however_slow_the_start_is_written(tmp_path: Path) -> None:
    # started_at and the telemetry's t = 0 are one instant: a start written 0.5 s late (5 chair-s at time scale
    # 10) used to shift every sample put on the wall clock (started_at + t / scale) by that much — two chairs
    # a fleet kept 1.14 m apart read 0.68 m apart.
    settings = make_settings(tmp_path / "clock.db")
    with TestClient(create_app(settings)) as client:
        store = client.app.state.control_plane.store
        mark_running = store.mark_running

        def slow_mark_running(*args: Any, **kwargs: Any) -> bool:
            time.sleep(0.5)
            return bool(mark_running(*args, **kwargs))

        store.mark_running = slow_mark_running
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
        chair = client.post("/chairs", json={"name": "c", "floorplan_id": plan["id"], "profile": CHAIR_PROFILE,
                                             "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER).json()
        trip = navigate(client, chair["id"], x=1.5, y=0.0)
        assert wait_for_trip(client, trip["trip_id"], FINAL)["status"] == "succeeded"
        samples = wait_for("telemetry", lambda: client.get(f"/trips/{trip['trip_id']}/telemetry",
                                                            headers=CAREGIVER).json()["samples"], 10.0, 0.1)
        first = samples[0]
        assert first["t"] >= 4.0, first  # the chair stood at its start while the start was written
        assert abs(first["x"]) < 0.01 and abs(first["y"]) < 0.01, first
