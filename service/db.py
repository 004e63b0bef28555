"""Engine, sessions and the unit of work: the one place in the service that commits.

SQLite gets WAL (readers never block the telemetry writer), foreign keys (off by default in SQLite) and
a busy timeout (a writer waits for the other instead of failing at once) on every new connection.
"""

from __future__ import annotations

import datetime as dt
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import DateTime, Engine, String, create_engine, event, text
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker
from sqlalchemy.types import TypeDecorator

from service.settings import Settings

log = logging.getLogger(__name__)

SQLITE_BUSY_TIMEOUT_MS = 5000
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
_AFTER_COMMIT_KEY = "after_commit_callbacks"


class Base(DeclarativeBase):
    """Declarative base of every ORM model; its metadata is what Alembic migrates."""


class UTCDateTime(TypeDecorator[dt.datetime]):
    """Timezone-aware UTC datetimes; SQLite stores them naive, so the zone is put back on load."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime given to a UTC column")
        return value.astimezone(dt.UTC).replace(tzinfo=None)

    def process_result_value(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        return None if value is None else value.replace(tzinfo=dt.UTC)


class ClippedString(TypeDecorator[str]):
    """A bounded text column for the service's own messages (reasons, waits): a value past the length is
    shortened with an ellipsis, never refused — PostgreSQL refuses an over-long value (SQLite does not), and
    an emergency stop's or a trip's final record must not fail on the length of its reason."""

    impl = String
    cache_ok = True

    def process_bind_param(self, value: str | None, dialect: Any) -> str | None:
        length = self.impl.length  # type: ignore[attr-defined]
        return value if value is None or length is None else clip_text(value, length)


def clip_text(text: str, length: int) -> str:
    """`text`, shortened to `length` characters with an ellipsis when longer."""
    return text if len(text) <= length else text[: length - 1] + "…"


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def _configure_sqlite_connection(dbapi_connection: Any, connection_record: Any, *,
                                 busy_timeout_ms: int = SQLITE_BUSY_TIMEOUT_MS, max_pages: int | None = None) -> None:
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        # WAL + NORMAL is durable across process crashes (only an OS crash can lose the last commits).
        cursor.execute("PRAGMA synchronous=NORMAL")
        if max_pages is not None:
            # A size cap (SQLITE_MAX_MB): past it writes fail as on a full disk, and are retried.
            cursor.execute(f"PRAGMA max_page_count={int(max_pages)}")
    finally:
        cursor.close()


def make_engine(settings: Settings, *, pool_size: int | None = None, pool_timeout_s: float | None = None,
                busy_timeout_ms: int = SQLITE_BUSY_TIMEOUT_MS, application_name: str | None = None,
                lock_timeout_ms: int | None = None) -> Engine:
    """An engine with a bounded pool: at most ``pool_size`` connections (default: the request threads),
    and a checkout that gives up after ``pool_timeout_s`` (answered 503 + Retry-After) instead of hanging.
    On PostgreSQL, ``application_name`` names its sessions (a fence: ``leases.fence_out``) and
    ``lock_timeout_ms`` bounds a wait for a row lock (SQLite's counterpart is ``busy_timeout_ms``)."""
    url = settings.database_url
    connect_args: dict[str, Any] = {}
    is_sqlite = url.startswith("sqlite")
    if is_sqlite:
        path = settings.sqlite_path()
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        # Sessions move between the request thread pool and the runner's writer thread (never in parallel).
        connect_args["check_same_thread"] = False
        connect_args["timeout"] = busy_timeout_ms / 1000
    elif url.startswith("postgresql"):
        if application_name is not None:
            connect_args["application_name"] = application_name
        if lock_timeout_ms is not None:
            connect_args["options"] = f"-c lock_timeout={int(lock_timeout_ms)}"
    options: dict[str, Any] = {}
    if not (is_sqlite and settings.sqlite_path() is None):  # an in-memory database keeps its own pool
        options.update(pool_size=pool_size or settings.db_pool_size, max_overflow=0,
                       pool_timeout=settings.db_pool_timeout_s if pool_timeout_s is None else pool_timeout_s)
    engine = create_engine(url, connect_args=connect_args, pool_pre_ping=not is_sqlite, **options)
    if is_sqlite:
        event.listen(engine, "connect", partial(_configure_sqlite_connection, busy_timeout_ms=busy_timeout_ms,
                                                max_pages=settings.sqlite_max_pages()))
    return engine


def control_plane_engines(settings: Settings, owner: str) -> tuple[Engine, Engine]:
    """The control plane's own small pools, so that no burst of requests can make a trip's final status or a
    lease renewal wait for a connection: the runner's writer's, and the floor leases' (short busy and lock
    timeouts: a renewal stuck behind a lock must not outlast the lease). Their sessions carry ``owner``'s fence
    name, so that a process taking a floor whose lease ``owner`` let lapse can end them."""
    from service.cluster.leases import fence_name

    fence = fence_name(owner)
    control = make_engine(settings, pool_size=2, pool_timeout_s=30.0, application_name=fence)
    quarter_lease_ms = int(settings.floor_lease * 1000 / 4)
    ownership = make_engine(settings, pool_size=2, pool_timeout_s=5.0, busy_timeout_ms=quarter_lease_ms,
                            application_name=fence, lock_timeout_ms=quarter_lease_ms)
    return control, ownership


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    # expire_on_commit=False: views serialise objects after the unit of work has committed.
    return sessionmaker(bind=engine, expire_on_commit=False, autoflush=True)


def after_commit(session: Session, callback: Callable[[], None]) -> None:
    """Run ``callback`` once the unit of work holding ``session`` has committed (not on rollback).

    Used to start a trip's runner only when its row is durable and visible to other connections.
    """
    session.info.setdefault(_AFTER_COMMIT_KEY, []).append(callback)


@contextmanager
def unit_of_work(session_factory: sessionmaker[Session]) -> Iterator[Session]:
    """A session whose work is committed on success and rolled back on any exception.

    Service functions only ``add``/``flush``; committing happens here and nowhere else.
    """
    session = session_factory()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        callbacks: list[Callable[[], None]] = session.info.pop(_AFTER_COMMIT_KEY, [])
        session.close()
    # Reached only when the commit succeeded.
    for callback in callbacks:
        callback()


def database_is_reachable(engine: Engine) -> bool:
    try:
        with engine.connect() as connection:
            connection.execute(text("SELECT 1"))
        return True
    except Exception:
        log.warning("database not reachable", exc_info=True)
        return False


def alembic_config(engine: Engine) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    # The URL is passed as an engine attribute (not the ini option) so '%' in passwords needs no escaping.
    config.attributes["engine"] = engine
    return config


def upgrade_database(engine: Engine, revision: str = "head") -> None:
    """Create or upgrade the schema to ``revision`` with the packaged Alembic migrations."""
    command.upgrade(alembic_config(engine), revision)


def libpq_url(url: str) -> str:
    """A SQLAlchemy PostgreSQL URL (``postgresql+psycopg://…``) as libpq takes it, for a raw connection."""
    from sqlalchemy.engine import make_url

    return make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
