"""The database goes away: refusing connections, or accepting them and never answering (a TCP proxy in front of
PostgreSQL on 127.0.0.1:5432, ``db_proxy``), and, on SQLite, a file lock another process holds.

Every request is answered within a second or two — 503 with Retry-After, naming no host, port or user — and
nothing a caller was told failed is done later; an emergency stop is answered within a second with the wheels
halted, its record written when the database is back; trips the outage interrupted say what happened. The service
runs as it does in production (uvicorn, the control plane in a process of its own). The PostgreSQL tests run in
the PostgreSQL pass (``tests/postgres_pass.py``, part of ``make test``), which skips when no server answers and
fails in CI then; the SQLite ones in the main pass.
"""
from __future__ import annotations

import datetime as dt
import subprocess
import sys
import textwrap
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, event, text

from service.app import create_app
from service.db import make_engine, make_session_factory, unit_of_work, upgrade_database
from service.db_guard import CommitUnconfirmed
from service.settings import Settings

from .conftest import (
    CAREGIVER,
    CAREGIVER_KEY,
    TEST_POSTGRES,
    VIEWER,
    VIEWER_KEY,
    corridor_plan,
    make_settings,
    sqlite_only,
)
from .db_proxy import DatabaseProxy, postgres_admin_url, wait_until
from .live_server import LiveServer

pytestmark = [pytest.mark.live, pytest.mark.postgres]

FINAL = {"succeeded", "failed", "cancelled", "interrupted"}
#: The longest a request may take while the database is away (the goal: "within a second or two").
ANSWER_WITHIN_S = 2.6
#: An emergency stop's answer comes within this, database or not.
STOP_WITHIN_S = 1.0


# ----- a database of its own on the local PostgreSQL, and a proxy in front of it ------------------------------


@dataclass
class Outage:
    admin_url: str  # libpq URL of the server's admin database
    database_url: str  # the test's database, straight (SQLAlchemy URL)
    proxy: DatabaseProxy

    @property
    def proxied_url(self) -> str:
        return self.proxy.url(self.database_url)

    def sql(self, statement: str, params: dict[str, Any] | None = None) -> list[tuple[Any, ...]]:
        """A statement on the test's database, past the proxy."""
        engine = create_engine(self.database_url)
        try:
            with engine.begin() as connection:
                result = connection.execute(text(statement), params or {})
                return [tuple(row) for row in result] if result.returns_rows else []
        finally:
            engine.dispose()


@pytest.fixture
def outage() -> Iterator[Outage]:
    if not TEST_POSTGRES:
        pytest.skip("PostgreSQL outages are tested in the PostgreSQL pass: .venv/bin/python tests/postgres_pass.py "
                    "tests/service/test_database_outage.py (make test runs it when a server answers)")
    admin = postgres_admin_url()
    if admin is None:
        pytest.fail(f"no PostgreSQL answers at WHEELCHAIR_NAV_TEST_POSTGRES ({TEST_POSTGRES.split('@')[-1]})")
    if "@127.0.0.1:" not in admin:
        pytest.skip("the outage proxy talks to loopback only; WHEELCHAIR_NAV_TEST_POSTGRES names another host")
    import psycopg

    name = f"wn_outage_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(admin, autocommit=True) as connection:
        connection.execute(f'CREATE DATABASE "{name}"')
    port = int(admin.split("@127.0.0.1:", 1)[1].split("/", 1)[0])
    base = admin.rsplit("/", 1)[0].replace("postgresql://", "postgresql+psycopg://", 1)
    proxy = DatabaseProxy(port).start()
    try:
        yield Outage(admin, f"{base}/{name}", proxy)
    finally:
        proxy.close()
        with psycopg.connect(admin, autocommit=True) as connection:
            connection.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _server(outage: Outage, tmp_path: Path, name: str = "service", **env: str) -> LiveServer:
    values = {
        "WHEELCHAIR_NAV_DATABASE_URL": outage.proxied_url,
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_TIME_SCALE": "10",
        "WHEELCHAIR_NAV_CONTROL_HZ": "40",
        "WHEELCHAIR_NAV_TELEMETRY_FLUSH_S": "0.1",
        "WHEELCHAIR_NAV_SCHEDULER_POLL_S": "0.25",
        **env,
    }
    return LiveServer(tmp_path / "unused.db", values, tmp_path / f"{name}.log").start()


@pytest.fixture
def servers() -> Iterator[list[LiveServer]]:
    started: list[LiveServer] = []
    yield started
    for server in started:
        server.kill()


def _floor(http: httpx.Client, chairs: int = 1, name: str = "Test corridor") -> tuple[int, list[int]]:
    body = corridor_plan(name)
    body["destinations"].append({"name": "Porch", "x": 3.0, "y": 1.8})
    plan = http.post("/floorplans", json=body, headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    ids = []
    for index in range(chairs):
        chair = http.post("/chairs", json={"name": f"{name} chair-{index + 1}", "floorplan_id": plan.json()["id"],
                                           "pose": {"x": 0.0, "y": 1.5 * index - 1.5}}, headers=CAREGIVER)
        assert chair.status_code == 201, chair.text
        ids.append(chair.json()["id"])
    return plan.json()["id"], ids


def _until(http: httpx.Client, trip_id: int, statuses: set[str], timeout_s: float = 30.0) -> dict[str, Any]:
    def look() -> dict[str, Any] | None:
        answer = http.get(f"/trips/{trip_id}", headers=VIEWER)
        return answer.json() if answer.status_code == 200 and answer.json()["status"] in statuses else None

    found = wait_until(look, timeout_s, every_s=0.1)
    assert found, f"trip {trip_id} not {statuses} within {timeout_s} s"
    return found


@dataclass
class Answer:
    status: int | None  # None: no answer within the client's timeout
    headers: httpx.Headers | None
    text: str
    seconds: float


def _ask(http: httpx.Client, method: str, path: str, **kwargs: Any) -> Answer:
    began = time.monotonic()
    try:
        response = http.request(method, path, headers=CAREGIVER, **kwargs)
    except httpx.HTTPError as error:
        return Answer(None, None, type(error).__name__, time.monotonic() - began)
    return Answer(response.status_code, response.headers, response.text, time.monotonic() - began)


def _requests(plan_id: int, chair_id: int, trip_id: int | None = None) -> list[tuple[str, str, dict[str, Any]]]:
    """What dashboards and caregivers ask of the service, one of each."""
    asked = [("GET", "/readyz", {}), ("GET", "/trips", {}), ("GET", f"/chairs/{chair_id}", {}),
             ("GET", f"/floorplans/{plan_id}/live", {}), ("GET", "/chairs", {}),
             ("POST", "/navigate", {"json": {"chair_id": chair_id, "destination": "Porch"}}),
             ("POST", "/floorplans", {"json": corridor_plan("During the outage")})]
    if trip_id is not None:
        asked.append(("GET", f"/trips/{trip_id}", {}))
    return asked


def _names_no_connection_details(answer: Answer, outage: Outage) -> None:
    port = outage.proxied_url.rsplit(":", 1)[1].split("/", 1)[0]
    for secret in ("127.0.0.1", "localhost", port, "postgres", "psycopg", "wn_outage"):
        assert secret not in answer.text, f"{secret!r} in {answer.text}"


# ----- item: a database that refuses connections ----------------------------------------------------------


def test_a_database_that_refuses_connections_is_503_with_retry_after_naming_no_host(
        outage: Outage, tmp_path: Path, servers: list[LiveServer]) -> None:
    # Once 481 answers of 500 "database error: connection failed: connection to server at "127.0.0.1", port …".
    server = _server(outage, tmp_path)
    servers.append(server)
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        plan_id, chairs = _floor(http)
        outage.proxy.refuse()
        time.sleep(0.3)
        for method, path, kwargs in _requests(plan_id, chairs[0], trip_id=1):
            answer = _ask(http, method, path, **kwargs)
            assert answer.status == 503, (method, path, answer)
            assert answer.headers is not None and "retry-after" in answer.headers, (method, path, answer)
            assert answer.seconds < ANSWER_WITHIN_S, (method, path, answer)
            _names_no_connection_details(answer, outage)
        outage.proxy.forward()
        assert wait_until(lambda: http.get("/trips", headers=VIEWER).status_code == 200, 5.0), "not back in 5 s"
        # Ready again once the control plane's writer has written again (it retries with back-off, 2 s at most).
        assert wait_until(lambda: http.get("/readyz", headers=VIEWER).status_code == 200, 5.0), "not ready in 5 s"


# ----- item: a database that accepts connections and never answers ----------------------------------------


def test_a_silent_database_is_503_within_two_seconds_and_what_was_refused_is_never_done(
        outage: Outage, tmp_path: Path, servers: list[LiveServer]) -> None:
    # Once: /readyz, GET /trips, GET /chairs/1, /live and POST /navigate had no answer in 60 s, and the navigate was
    # carried out when the database came back — started, and interrupted 0.4 s later ("another process may hold
    # the floor's lease now", with one process).
    server = _server(outage, tmp_path)
    servers.append(server)
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        plan_id, chairs = _floor(http)
        before = outage.sql("SELECT count(*) FROM trips")[0][0]
        plans_before = outage.sql("SELECT count(*) FROM floorplans")[0][0]
        outage.proxy.freeze()
        time.sleep(1.0)
        for method, path, kwargs in _requests(plan_id, chairs[0]):
            answer = _ask(http, method, path, **kwargs)
            assert answer.status == 503, (method, path, answer)
            assert answer.headers is not None and "retry-after" in answer.headers, (method, path, answer)
            assert answer.seconds < ANSWER_WITHIN_S, (method, path, answer)
            _names_no_connection_details(answer, outage)
        # Back, delivering whatever it held (the worst case: a late statement arrives).
        outage.proxy.forward(resume=True)
        assert wait_until(lambda: http.get("/trips", headers=VIEWER).status_code == 200, 5.0), "not back in 5 s"
        time.sleep(3.0)  # room for anything held to be carried out
        assert outage.sql("SELECT count(*) FROM trips")[0][0] == before  # the refused navigate: never made
        assert outage.sql("SELECT count(*) FROM floorplans")[0][0] == plans_before
        assert http.get(f"/chairs/{chairs[0]}", headers=VIEWER).json()["status"] == "idle"
        # And the service drives as before: a trip asked now runs to its end.
        sent = http.post("/navigate", json={"chair_id": chairs[0], "destination": "Porch"}, headers=CAREGIVER)
        assert sent.status_code == 202, sent.text
        ended = _until(http, sent.json()["trip_id"], FINAL)
        assert ended["status"] == "succeeded", ended


def test_a_commit_held_up_on_its_way_is_not_carried_out_when_it_arrives_late(outage: Outage) -> None:
    # The client cuts a COMMIT that gets no answer and tells its caller the change failed — or may have been made
    # — while the COMMIT itself may still reach the server: it must not be carried out then.
    settings = Settings(database_url=outage.proxied_url)
    upgrade_database(make_engine(Settings(database_url=outage.database_url)))
    engine = make_engine(settings)
    sessions = make_session_factory(engine)
    with unit_of_work(sessions) as session:
        session.execute(text("SELECT 1"))
    event.listen(engine, "commit", lambda connection: outage.proxy.freeze())  # just before the COMMIT is sent
    began = time.monotonic()
    with pytest.raises(CommitUnconfirmed, match="may or may not have been made"), unit_of_work(sessions) as session:
        session.execute(text("INSERT INTO cluster_members (holder, started_at, seen_at) VALUES "
                             "('late-commit', now(), now())"))
    assert time.monotonic() - began < ANSWER_WITHIN_S + 0.5
    outage.proxy.forward(resume=True)  # the COMMIT arrives now
    time.sleep(1.0)
    assert outage.sql("SELECT count(*) FROM cluster_members WHERE holder = 'late-commit'") == [(0,)]
    engine.dispose()


# ----- item: an emergency stop while the database is away; what the outage's trips say ---------------------


def test_an_emergency_stop_is_answered_within_a_second_while_the_database_is_silent(
        outage: Outage, tmp_path: Path, servers: list[LiveServer]) -> None:
    # Once the wheels stopped within 0.3 s but the caller heard 503 after 10.35 s; and the outage's trips said "the
    # service process driving it stopped while the trip was running" of a process alive all along.
    server = _server(outage, tmp_path, WHEELCHAIR_NAV_TIME_SCALE="1")  # real time: trips outlast the outage
    servers.append(server)
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        _, chairs = _floor(http, chairs=3)
        stopped = http.post("/navigate", json={"chair_id": chairs[0], "destination": "Dining room"},
                            headers=CAREGIVER).json()["trip_id"]
        driven = http.post("/navigate", json={"chair_id": chairs[2], "destination": "Porch"},
                           headers=CAREGIVER).json()["trip_id"]
        for trip_id in (stopped, driven):
            _until(http, trip_id, {"running"})
        time.sleep(1.0)
        outage.proxy.freeze()
        time.sleep(0.5)
        asked_at = dt.datetime.now(dt.UTC)
        answer = _ask(http, "POST", f"/chairs/{chairs[0]}/stop", json={"reason": "rider asked"})
        assert answer.seconds < STOP_WITHIN_S, answer
        assert answer.status == 202, answer
        body = httpx.Response(200, text=answer.text).json()
        assert body["halted"] is True and body["recorded"] is False and body["trip_id"] == stopped, body
        time.sleep(4.0)  # past the 3 s lease: the floor is given up, its other trip interrupted
        outage.proxy.forward(resume=False)
        ended = _until(http, stopped, FINAL, timeout_s=15.0)
        assert ended["status"] == "cancelled" and "rider asked" in ended["reason"], ended  # written when back
        chair = http.get(f"/chairs/{chairs[0]}", headers=VIEWER).json()
        assert chair["status"] == "stopped", chair
        # The wheels stopped when asked: the last sample is from then, and the chair stands where it ended.
        started = dt.datetime.fromisoformat(ended["started_at"])
        last = outage.sql("SELECT max(t) FROM telemetry_samples WHERE trip_id = :id", {"id": stopped})[0][0]
        assert last <= (asked_at - started).total_seconds() + 0.5, (last, asked_at, started)
        time.sleep(0.5)
        assert http.get(f"/chairs/{chairs[0]}", headers=VIEWER).json()["pose"] == chair["pose"]
        # The other trip: interrupted, saying what happened — the database did not answer — in the service's words.
        other = _until(http, driven, FINAL, timeout_s=15.0)
        assert other["status"] == "interrupted", other
        assert "could not renew the floor's lease in time" in other["reason"], other
        assert "did not answer" in other["reason"] and "stalled" not in other["reason"], other
        assert "stopped while the trip was running" not in other["reason"], other
        _names_no_connection_details(Answer(200, None, other["reason"], 0.0), outage)
        assert http.get(f"/chairs/{chairs[2]}", headers=VIEWER).json()["status"] == "stopped"


def test_after_an_outage_two_processes_agree_the_trip_was_lost_to_the_database(
        outage: Outage, tmp_path: Path, servers: list[LiveServer]) -> None:
    # Both lose the database; when it is back, the other process may take the floor before the driver has written
    # its trip's ending: the trip still says what its driver saw (once: "the service process driving it (…)
    # stopped while the trip was running", of a process that was alive).
    lease = {"WHEELCHAIR_NAV_FLOOR_LEASE_S": "2", "WHEELCHAIR_NAV_TIME_SCALE": "1"}
    first = _server(outage, tmp_path, "first", **lease)
    second = _server(outage, tmp_path, "second", **lease)
    servers.extend((first, second))
    with httpx.Client(base_url=first.url, timeout=10.0) as http:
        plan_id, chairs = _floor(http)
        trip_id = http.post("/navigate", json={"chair_id": chairs[0], "destination": "Dining room"},
                            headers=CAREGIVER).json()["trip_id"]
        _until(http, trip_id, {"running"})
        holder = int(outage.sql("SELECT holder FROM floor_leases WHERE floorplan_id = :id", {"id": plan_id})[0][0]
                     .split(":")[1])
        other = second if holder == first.control_pid else first
        outage.proxy.refuse()
        time.sleep(0.5)
        # A stop asked of the process that does not drive the chair cannot reach the one that does: 503 at once,
        # and nothing of it is done when the database is back (it would stop a chair released since).
        with httpx.Client(base_url=other.url, timeout=10.0) as elsewhere:
            answer = _ask(elsewhere, "POST", f"/chairs/{chairs[0]}/stop", json={"reason": "asked elsewhere"})
        assert answer.status == 503 and answer.seconds < STOP_WITHIN_S, answer
        assert answer.headers is not None and "retry-after" in answer.headers
        time.sleep(2.5)  # past the lease
        outage.proxy.forward()
        ended = _until(http, trip_id, FINAL, timeout_s=20.0)
        assert ended["status"] == "interrupted", ended
        # The floor's new owner may end the trip first; its driver adds its account when its own write lands (its
        # writer retries with back-off, 2 s at most).
        account = "could not renew the floor's lease in time: the database refused or did not answer"

        def told() -> dict[str, Any]:
            return http.get(f"/trips/{trip_id}", headers=VIEWER).json()

        ended = wait_until(lambda: account in ((trip := told())["reason"] or "") and trip, 10.0) or told()
        assert account in ended["reason"], ended
        _names_no_connection_details(Answer(200, None, ended["reason"], 0.0), outage)
        time.sleep(3.0)
        assert outage.sql("SELECT count(*) FROM control_requests WHERE kind = 'stop'") == [(0,)]
        chair = http.get(f"/chairs/{chairs[0]}", headers=VIEWER).json()
        assert "asked elsewhere" not in (chair["status_reason"] or ""), chair


# ----- item: the LISTEN connection after a blip --------------------------------------------------------------


def test_the_listen_connection_is_made_again_after_a_database_blip(outage: Outage, tmp_path: Path) -> None:
    # Once: "LISTEN connection failed; polling", and never subscribed again.
    settings = make_settings(tmp_path / "unused.db", database_url=outage.proxied_url)
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        ownership = client.app.state.control_plane.ownership  # type: ignore[attr-defined]
        assert ownership._listener is not None
        outage.proxy.refuse()  # resets every connection, the LISTEN one too
        assert wait_until(lambda: ownership._listener is None, 3.0), "the broken LISTEN connection went unnoticed"
        time.sleep(1.0)
        outage.proxy.forward()
        assert wait_until(lambda: ownership._listener is not None, 10.0), "not LISTENing again 10 s after the blip"
        assert ownership.listen_connections >= 2
        # It works: a trip asked is picked up (NOTIFY or poll) and driven.
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        chair = client.post("/chairs", json={"name": "c", "floorplan_id": plan, "pose": {"x": 0.0, "y": 0.0}},
                            headers=CAREGIVER).json()["id"]
        trip = client.post("/navigate", json={"chair_id": chair, "destination": "Dining room"}, headers=CAREGIVER)
        assert trip.status_code == 202, trip.text
        assert wait_until(lambda: client.get(f"/trips/{trip.json()['trip_id']}", headers=VIEWER).json()["status"]
                          == "succeeded", 30.0)


# ----- SQLite: a lock another process holds ------------------------------------------------------------------

_HOLD_LOCK = textwrap.dedent("""
    import sqlite3, sys, time
    connection = sqlite3.connect(sys.argv[1], isolation_level=None, timeout=30)
    connection.execute("BEGIN EXCLUSIVE")
    print("locked", flush=True)
    time.sleep(float(sys.argv[2]))
    connection.execute("ROLLBACK")
""")


@sqlite_only
def test_a_sqlite_file_locked_by_another_process_is_503_quickly_and_a_stop_halts_at_once(
        tmp_path: Path) -> None:
    database = tmp_path / "locked.db"
    settings = make_settings(database, time_scale=1.0)
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        plan = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        chairs = [client.post("/chairs", json={"name": f"c{k}", "floorplan_id": plan,
                                               "pose": {"x": 0.0, "y": 1.5 * k - 1.5}}, headers=CAREGIVER).json()["id"]
                  for k in range(2)]
        moving = client.post("/navigate", json={"chair_id": chairs[0], "destination": "Dining room"},
                             headers=CAREGIVER).json()["trip_id"]
        assert wait_until(lambda: client.get(f"/trips/{moving}", headers=VIEWER).json()["status"] == "running", 20.0)
        before = len(client.get("/trips", headers=VIEWER).json()["items"])
        holder = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(database), "6"], stdout=subprocess.PIPE,
                                  text=True)
        try:
            assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
            for method, path, kwargs in [("POST", "/navigate", {"json": {"chair_id": chairs[1], "x": 4.5, "y": -1.2}}),
                                         ("POST", "/floorplans", {"json": corridor_plan("While locked")})]:
                began = time.monotonic()
                answer = client.request(method, path, headers=CAREGIVER, **kwargs)
                took = time.monotonic() - began
                assert answer.status_code == 503 and "retry-after" in answer.headers, (path, answer.text)
                assert took < ANSWER_WITHIN_S, (path, took)
            for path in ("/trips", f"/chairs/{chairs[1]}", f"/floorplans/{plan}/live"):  # readers are not held up
                began = time.monotonic()
                assert client.get(path, headers=VIEWER).status_code == 200
                assert time.monotonic() - began < 1.0, path
            began = time.monotonic()
            stop = client.post(f"/chairs/{chairs[0]}/stop", json={"reason": "rider asked"}, headers=CAREGIVER)
            assert time.monotonic() - began < STOP_WITHIN_S, stop.text
            assert stop.status_code == 202 and stop.json()["halted"] is True, stop.text
        finally:
            holder.wait(timeout=30)
        ended = wait_until(lambda: (t := client.get(f"/trips/{moving}", headers=VIEWER).json())["status"] in FINAL
                           and t, 15.0)
        assert ended and ended["status"] == "cancelled" and "rider asked" in ended["reason"], ended
        assert client.get(f"/chairs/{chairs[0]}", headers=VIEWER).json()["status"] == "stopped"
        assert len(client.get("/trips", headers=VIEWER).json()["items"]) == before  # the refused navigate: never made


# ----- what an error says ------------------------------------------------------------------------------------


@sqlite_only
def test_a_broken_schema_is_a_500_that_names_what_failed(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "broken.db")
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        engine = create_engine(settings.database_url)
        with engine.begin() as connection:
            connection.execute(text("DROP TABLE telemetry_samples"))
            connection.execute(text("DROP TABLE trips"))
        engine.dispose()
        answer = client.get("/trips", headers=VIEWER)
        assert answer.status_code == 500, answer.text  # not a passing condition: no Retry-After
        assert "retry-after" not in answer.headers
        assert answer.json()["detail"] == "database error: OperationalError: no such table: trips"


def test_database_errors_are_told_in_words_that_name_no_host_port_or_user() -> None:
    import psycopg
    from sqlalchemy.exc import OperationalError, ProgrammingError

    from service.db_guard import public_text, redacted, unavailable_reason

    refused = psycopg.OperationalError('connection failed: connection to server at "10.1.2.3", port 6543 failed: '
                                       'Connection refused\n\tIs the server running on that host?')
    wrapped = OperationalError("SELECT 1", {}, refused)
    assert unavailable_reason(wrapped) == "the database refused the connection or did not answer"
    assert "10.1.2.3" not in public_text(wrapped) and "6543" not in public_text(wrapped)
    login = psycopg.OperationalError('connection failed: connection to server at "db.example" (10.1.2.3), port 5432 '
                                     'failed: FATAL:  password authentication failed for user "nurse"')
    for text_ in (public_text(OperationalError("x", {}, login)), redacted(str(login))):
        for secret in ("db.example", "10.1.2.3", "5432", "nurse"):
            assert secret not in text_, text_
    timeout = psycopg.errors.ConnectionTimeout("connection timeout expired")
    assert unavailable_reason(OperationalError("x", {}, timeout)) == "the database did not answer in time"
    schema = ProgrammingError("SELECT", {}, psycopg.errors.UndefinedTable('relation "trips" does not exist'))
    assert unavailable_reason(schema) is None  # a 500: it would fail the same way again
    assert public_text(schema) == 'UndefinedTable: relation "trips" does not exist'
    assert redacted('could not connect to server: host=10.0.0.7 port=5432 user=admin dbname=care') == \
        "could not connect to server: … … … …"
