"""Database setup, migrations, start-up recovery and batched telemetry writes."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any

import pytest
from alembic.script import ScriptDirectory
from fastapi.testclient import TestClient
from sqlalchemy import text

from service.app import create_app
from service.db import MIGRATIONS_DIR, make_engine
from service.settings import Settings

from .conftest import CAREGIVER, VIEWER, make_settings, navigate, run_sql, sqlite_only, wait_for_trip

pytestmark = pytest.mark.postgres


@sqlite_only
def test_sqlite_connections_use_wal_foreign_keys_and_a_busy_timeout(settings: Settings) -> None:
    engine = make_engine(settings)
    with engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert connection.execute(text("PRAGMA busy_timeout")).scalar() == 5000
    engine.dispose()


def test_migrations_run_at_start_up(client: TestClient, settings: Settings) -> None:
    from sqlalchemy import create_engine, inspect

    engine = create_engine(settings.database_url)
    tables = set(inspect(engine).get_table_names())
    engine.dispose()
    version = run_sql(settings, "SELECT version_num FROM alembic_version")
    assert {"floorplans", "chairs", "trips", "telemetry_samples", "routines", "alembic_version"} <= tables
    # Upgraded to the newest revision the package ships.
    scripts = ScriptDirectory(str(MIGRATIONS_DIR))
    assert version == scripts.get_current_head()


def test_default_database_is_a_file_under_var(tmp_path: Path, monkeypatch: Any) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("WHEELCHAIR_NAV_DATABASE_URL", raising=False)
    settings = Settings()
    assert settings.sqlite_path() == Path("var/wheelchair_nav.db")
    make_engine(settings).dispose()
    assert (tmp_path / "var").is_dir()


def test_settings_from_environment(monkeypatch: Any) -> None:
    monkeypatch.setenv("WHEELCHAIR_NAV_TIME_SCALE", "5")
    monkeypatch.setenv("WHEELCHAIR_NAV_CONTROL_HZ", "10")
    monkeypatch.setenv("WHEELCHAIR_NAV_API_KEYS", "caregiver:k1-0123456789abcdef,viewer:k2-0123456789abcdef")
    settings = Settings()
    assert settings.time_scale == 5 and settings.control_period_s == 0.1
    assert [key.role.value for key in settings.parsed_api_keys] == ["caregiver", "viewer"]
    assert "k1-0123456789abcdef" not in repr(settings) and "k1-0123456789abcdef" not in str(settings.model_dump())


def test_trips_left_running_become_interrupted_at_start_up(
    database_path: Path, settings: Settings, client: TestClient, chair: dict[str, Any]
) -> None:
    finished = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, finished, {"succeeded"})
    client.__exit__(None, None, None)  # stop the first process's app

    # What a killed process leaves behind: a running trip and a busy chair.
    run_sql(settings,
            "INSERT INTO trips (chair_id, floorplan_id, goal_x, goal_y, status, source, progress, distance_travelled,"
            " ticks, late_ticks, created_at, wait_for_spot, waited_s, goal_pending, telemetry_shed)"
            " VALUES (:chair, :plan, 0, 0, 'running', 'adhoc', 0.3, 1.0, 10, 0, :created, false, 0, false, 0)",
            {"chair": chair["id"], "plan": chair["floorplan_id"], "created": dt.datetime(2026, 1, 1)})
    run_sql(settings, "UPDATE chairs SET status = 'busy' WHERE id = :id", {"id": chair["id"]})
    stale = run_sql(settings, "SELECT max(id) FROM trips")

    with TestClient(create_app(settings)) as again:
        trip = again.get(f"/trips/{stale}", headers=VIEWER).json()
        assert trip["status"] == "interrupted" and trip["finished_at"] is not None
        assert trip["progress"] == 0.3
        assert again.get(f"/chairs/{chair['id']}", headers=VIEWER).json()["status"] == "stopped"
        assert again.get(f"/trips/{finished}", headers=VIEWER).json()["status"] == "succeeded"
        assert len(again.get(f"/trips/{finished}/telemetry", headers=VIEWER).json()["samples"]) > 50


def test_telemetry_is_written_in_batches(client: TestClient, chair: dict[str, Any]) -> None:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    trip = wait_for_trip(client, trip_id, {"succeeded"})
    metrics = client.app.state.control_plane.metrics  # type: ignore[attr-defined]
    assert metrics.value("wheelchair_nav_telemetry_samples_total") == trip["tick_stats"]["ticks"]
    # ~40 ticks per 0.1 s flush would be 4 per batch; never one commit per tick.
    assert metrics.value("wheelchair_nav_telemetry_batches_total") * 2 < trip["tick_stats"]["ticks"]


def test_a_failed_write_leaves_the_data_unchanged(client: TestClient, plan_id: int) -> None:
    before = client.get(f"/floorplans/{plan_id}", headers=VIEWER).json()
    from .conftest import corridor_plan

    bad = corridor_plan(destinations=[{"name": "Nowhere", "x": 3.0, "y": 0.2}])
    assert client.put(f"/floorplans/{plan_id}", json=bad, headers=CAREGIVER).status_code == 422
    assert client.get(f"/floorplans/{plan_id}", headers=VIEWER).json() == before


def test_the_migrations_build_exactly_the_models_schema(tmp_path: Path) -> None:
    """Alembic's own comparison of the migrated database with the ORM models finds nothing to add or drop."""
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from service.db import make_engine, upgrade_database
    from service.models import Base

    engine = make_engine(make_settings(tmp_path / "schema.db"))
    upgrade_database(engine)
    on_postgres = engine.dialect.name == "postgresql"
    with engine.connect() as connection:
        # PostgreSQL keeps types and comments as declared: both are compared there (SQLite keeps neither in
        # a comparable form). Server defaults that migrations add for existing rows are not in the models.
        context = MigrationContext.configure(connection, opts={"compare_type": on_postgres})
        differences = compare_metadata(context, Base.metadata)
    engine.dispose()
    ignored = ("modify_default",) if on_postgres else ("modify_comment", "modify_default")
    items = [item for d in differences for item in (d if isinstance(d, list) else [d])]
    assert [item for item in items if item[0] not in ignored] == []
