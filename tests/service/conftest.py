"""Fixtures for the service tests: settings on a temporary SQLite file, the app, a client, keys, plans.

No mocked database: every test runs the real migrations on its own file. Chairs are simulated and run
TIME_SCALE times faster than real time so trips take a few seconds.
"""

from __future__ import annotations

import copy
import datetime as dt
import os
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from pydantic import SecretStr

from planner.warm_up import warm_up
from service.app import create_app
from service.settings import Settings

CAREGIVER_KEY = "test-caregiver-key-0123456789"
VIEWER_KEY = "test-viewer-key-9876543210"
CAREGIVER = {"Authorization": f"Bearer {CAREGIVER_KEY}"}
VIEWER = {"Authorization": f"Bearer {VIEWER_KEY}"}

# A trip of ~6 m takes ~34 s of chair time: 3-4 s of wall time at TIME_SCALE 10.
TEST_TIME_SCALE = 10.0
TEST_CONTROL_HZ = 40.0  # control period 0.25 chair-seconds at TIME_SCALE 10

CHAIR_PROFILE = {"wheelbase": 0.56, "wheel_radius": 0.17, "eta": 0.30, "max_wheel_speed": 5.0}
# "Garden" at (12, 0) is enclosed by four walls: no route reaches it, so its pre-flight fails.
GARDEN_WALLS = [
    {"x1": 10.0, "y1": -2.0, "x2": 14.0, "y2": -2.0, "thickness": 0.2, "label": "garden fence"},
    {"x1": 14.0, "y1": -2.0, "x2": 14.0, "y2": 2.0, "thickness": 0.2, "label": "garden fence"},
    {"x1": 14.0, "y1": 2.0, "x2": 10.0, "y2": 2.0, "thickness": 0.2, "label": "garden fence"},
    {"x1": 10.0, "y1": 2.0, "x2": 10.0, "y2": -2.0, "thickness": 0.2, "label": "garden fence"},
]
# A row of disks across the corridor at x = 8 m, open at both ends: routes go round it.
HEDGE = [{"x": 8.0, "y": y / 10, "radius": 0.3, "label": "hedge"} for y in range(-20, 21, 4)]


def corridor_plan(name: str = "Test corridor", **changes: Any) -> dict[str, Any]:
    plan: dict[str, Any] = {
        "name": name,
        "units": "m",
        "obstacles": [{"x": 3.0, "y": 0.2, "radius": 0.5, "label": "armchair"}, *copy.deepcopy(HEDGE)],
        "walls": copy.deepcopy(GARDEN_WALLS),
        "destinations": [
            {"name": "Lounge", "x": 0.0, "y": 0.0},
            {"name": "Dining room", "x": 6.0, "y": 0.0},
            {"name": "Garden", "x": 12.0, "y": 0.0},
        ],
        "chair": dict(CHAIR_PROFILE),
        "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0},
    }
    plan.update(changes)
    return plan


# WHEELCHAIR_NAV_TEST_POSTGRES=postgresql://postgres@127.0.0.1:5432/postgres runs the service tests on
# PostgreSQL: each test gets a database of its own, created here and dropped at the end of the session.
TEST_POSTGRES = os.environ.get("WHEELCHAIR_NAV_TEST_POSTGRES", "")
_created_databases: list[str] = []


def database_url_for(database: Path) -> str:
    """The test's database: the SQLite file `database`, or a new PostgreSQL database in PostgreSQL mode."""
    if not TEST_POSTGRES:
        return f"sqlite:///{database}"
    import psycopg

    name = f"wn_test_{uuid.uuid4().hex[:16]}"
    with psycopg.connect(TEST_POSTGRES, autocommit=True) as admin:
        admin.execute(f'CREATE DATABASE "{name}"')
    _created_databases.append(name)
    base = TEST_POSTGRES.rsplit("/", 1)[0].replace("postgresql://", "postgresql+psycopg://", 1)
    return f"{base}/{name}"


@pytest.fixture(scope="session", autouse=True)
def _drop_test_databases() -> Iterator[None]:
    yield
    if TEST_POSTGRES and _created_databases:
        import psycopg

        with psycopg.connect(TEST_POSTGRES, autocommit=True) as admin:
            for name in _created_databases:
                admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


sqlite_only = pytest.mark.skipif(bool(TEST_POSTGRES), reason="SQLite's own behaviour (file, pragmas, size cap)")


def run_sql(settings: Settings, statement: str, params: dict[str, Any] | None = None) -> Any:
    """One statement on the test's database from outside the service (as another process would), committed;
    returns the first column of the first row, if any."""
    from sqlalchemy import create_engine, text

    engine = create_engine(settings.database_url)
    try:
        with engine.begin() as connection:
            result = connection.execute(text(statement), params or {})
            return result.scalar() if result.returns_rows else None
    finally:
        engine.dispose()


def insert_trip(settings: Settings, chair_id: int, plan_id: int, status: str, owner: str | None,
                created_at: dt.datetime) -> None:
    """A trip written straight into the database (as another process, or a lost hand-over, would leave it),
    its chair marked busy; goal (6, 0) of the corridor plan."""
    run_sql(settings, "UPDATE chairs SET status = 'busy' WHERE id = :id", {"id": chair_id})
    run_sql(settings,
            "INSERT INTO trips (chair_id, floorplan_id, goal_x, goal_y, status, source, progress, "
            "distance_travelled, ticks, late_ticks, created_at, wait_for_spot, waited_s, goal_pending, "
            "telemetry_shed, owner) VALUES (:chair, :plan, 6, 0, :status, 'adhoc', 0, 0, 0, 0, :created, "
            "false, 0, false, 0, :owner)",
            {"chair": chair_id, "plan": plan_id, "status": status,
             "created": created_at.astimezone(dt.UTC).replace(tzinfo=None), "owner": owner})


def make_settings(database: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "database_url": database_url_for(database),
        "api_keys": SecretStr(f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}"),
        "time_scale": TEST_TIME_SCALE,
        "control_hz": TEST_CONTROL_HZ,
        "telemetry_flush_s": 0.1,
        "access_log": False,
        "bridge_hosts": "127.0.0.1",  # network tests talk only to loopback
        # Pre-flights on threads (a worker process per app would add seconds to every test; the live-server
        # tests run the real process pool), and routines fired at their departure, not ahead of it.
        "preflight_processes": 0,
        "routine_lead_s": 0.0,
        # The runner on a thread of the test's own process (tests look into it; a control plane process per
        # app would add seconds to each). The live-server tests run the default, a process of its own.
        "control_plane": "thread",
        # The planner's kernels are warmed once per test process (below), not by every app again.
        "warm_up_planner": False,
    }
    values.update(overrides)
    return Settings(**values)


@pytest.fixture(scope="session", autouse=True)
def _planner_warmed() -> None:
    """Compile (or load from numba's cache) the planner's kernels once in this test process, so that no test's
    first trip waits for them; each app's own warm-up (WARM_UP_PLANNER) would repeat a short run per test."""
    warm_up(TEST_TIME_SCALE / TEST_CONTROL_HZ)


@pytest.fixture
def database_path(tmp_path: Path) -> Path:
    return tmp_path / "service.db"


@pytest.fixture
def settings(database_path: Path) -> Settings:
    return make_settings(database_path)


@pytest.fixture
def app(settings: Settings) -> FastAPI:
    return create_app(settings)


@pytest.fixture
def client(app: FastAPI) -> Iterator[TestClient]:
    # The context manager runs the lifespan: migrations, recovery, the trip runner.
    with TestClient(app, base_url="http://127.0.0.1") as test_client:
        yield test_client


@pytest.fixture
def plan_id(client: TestClient) -> int:
    response = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
    assert response.status_code == 201, response.text
    return response.json()["id"]


@pytest.fixture
def make_chair(client: TestClient, plan_id: int) -> Callable[..., dict[str, Any]]:
    counter = iter(range(1, 1000))

    def create(x: float = 0.0, y: float = 0.0, theta: float = 0.0, **fields: Any) -> dict[str, Any]:
        body = {
            "name": f"chair-{next(counter)}",
            "floorplan_id": plan_id,
            "pose": {"x": x, "y": y, "theta": theta},
        }
        body.update(fields)
        response = client.post("/chairs", json=body, headers=CAREGIVER)
        assert response.status_code == 201, response.text
        return response.json()

    return create


@pytest.fixture
def chair(make_chair: Callable[..., dict[str, Any]]) -> dict[str, Any]:
    return make_chair()


def wait_for_trip(client: TestClient, trip_id: int, statuses: set[str], timeout_s: float = 30.0) -> dict[str, Any]:
    """Poll GET /trips/{id} until its status is one of ``statuses``; fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        trip = client.get(f"/trips/{trip_id}", headers=VIEWER).json()
        if trip["status"] in statuses:
            return trip
        if time.monotonic() > deadline:
            raise AssertionError(f"trip {trip_id} still {trip['status']} after {timeout_s} s: {trip}")
        time.sleep(0.05)


def navigate(client: TestClient, chair_id: int, **target: Any) -> dict[str, Any]:
    response = client.post("/navigate", json={"chair_id": chair_id, **target}, headers=CAREGIVER)
    assert response.status_code == 202, response.text
    return response.json()
