"""Engine, sessions and the unit of work: the one place in the service that commits.

SQLite gets WAL (readers never block the telemetry writer), foreign keys (off by default in SQLite) and
a busy timeout (a writer waits for the other instead of failing at once) on every new connection.
"""

from __future__ import annotations

import datetime as dt
import logging
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import DateTime, Engine, String, create_engine, event, text
from sqlalchemy.exc import DBAPIError, InterfaceError
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker
from sqlalchemy.types import TypeDecorator

from service.db_guard import (
    CUT_MARGIN_S,
    CommitUnconfirmed,
    guard_engine,
    postgres_connect_args,
    public_text,
    unavailable_reason,
)
from service.settings import Settings

log = logging.getLogger(__name__)

SQLITE_BUSY_TIMEOUT_MS = 5000
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
_AFTER_COMMIT_KEY = "after_commit_callbacks"
#: PostgreSQL engines → how long the server waits for a transaction's COMMIT once it is due (``_commit``), ms.
_COMMIT_GRACE_MS: weakref.WeakKeyDictionary[Engine, int] = weakref.WeakKeyDictionary()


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
        length = getattr(self.impl_instance, "length", None)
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
                lock_timeout_ms: int | None = None, statement_timeout_s: float | None = None,
                call_bound_s: float | None = None) -> Engine:
    """An engine with a bounded pool: at most ``pool_size`` connections (default: the request threads),
    and a checkout that gives up after ``pool_timeout_s`` (answered 503 + Retry-After) instead of hanging.

    On PostgreSQL every call is bounded too (``service.db_guard``): the connect (``DB_CONNECT_TIMEOUT_S``), a
    statement and a row-lock wait on the server (``statement_timeout_s``, default ``DB_STATEMENT_TIMEOUT_S``;
    ``lock_timeout_ms``, default the same), and on the client side a call the server never answers is cut
    ``call_bound_s`` after it began (default: the statement timeout + 0.5 s). ``application_name`` names its
    sessions (a fence: ``leases.fence_out``). SQLite's counterpart is ``busy_timeout_ms``: how long a writer
    waits for another's lock."""
    url = settings.database_url
    connect_args: dict[str, Any] = {}
    is_sqlite = url.startswith("sqlite")
    is_postgres = url.startswith("postgresql")
    statement_s = settings.db_statement_timeout_s if statement_timeout_s is None else statement_timeout_s
    if is_sqlite:
        path = settings.sqlite_path()
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        # Sessions move between the request thread pool and the control plane's writer thread (never in parallel).
        connect_args["check_same_thread"] = False
        connect_args["timeout"] = busy_timeout_ms / 1000
    elif is_postgres:
        connect_args = postgres_connect_args(
            connect_timeout_s=settings.db_connect_timeout_s, statement_timeout_ms=int(statement_s * 1000),
            lock_timeout_ms=int(statement_s * 1000) if lock_timeout_ms is None else lock_timeout_ms,
            application_name=application_name)
    options: dict[str, Any] = {}
    if not (is_sqlite and settings.sqlite_path() is None):  # an in-memory database keeps its own pool
        options.update(pool_size=pool_size or settings.db_pool_size, max_overflow=0,
                       pool_timeout=settings.db_pool_timeout_s if pool_timeout_s is None else pool_timeout_s)
    # PostgreSQL: pooled connections are pinged on checkout by guard_engine, with a bound (pool_pre_ping's has none).
    engine = create_engine(url, connect_args=connect_args, pool_pre_ping=not is_sqlite and not is_postgres,
                           **options)
    if is_sqlite:
        event.listen(engine, "connect", partial(_configure_sqlite_connection, busy_timeout_ms=busy_timeout_ms,
                                                max_pages=settings.sqlite_max_pages()))
    elif is_postgres:
        guard_engine(engine, statement_s + CUT_MARGIN_S if call_bound_s is None else call_bound_s)
        _COMMIT_GRACE_MS[engine] = int(statement_s * 1000)
    return engine


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    # expire_on_commit=False: views serialise objects after the unit of work has committed.
    return sessionmaker(bind=engine, expire_on_commit=False, autoflush=True)


def after_commit(session: Session, callback: Callable[[], None]) -> None:
    """Run ``callback`` once the unit of work holding ``session`` has committed (not on rollback).

    Used to start a trip's control_plane only when its row is durable and visible to other connections.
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
        _commit(session)
    except BaseException:
        session.rollback()
        raise
    finally:
        callbacks: list[Callable[[], None]] = session.info.pop(_AFTER_COMMIT_KEY, [])
        session.close()
    # Reached only when the commit succeeded.
    for callback in callbacks:
        callback()


def _commit(session: Session) -> None:
    """Commit; on PostgreSQL with a deadline for the COMMIT to reach the server. A COMMIT held up on its way (a
    network path or proxy that went silent) would otherwise be carried out whenever it arrives — after the
    client has cut the call and told its caller the change failed. The server ends a transaction that waits
    longer than the statement timeout for its next command; past the client's bound (longer), the caller is told
    the change may or may not have been made (``CommitUnconfirmed``): its answer, not its COMMIT, was lost."""
    bind = session.get_bind()
    grace_ms = _COMMIT_GRACE_MS.get(bind) if isinstance(bind, Engine) else None
    if grace_ms:
        session.flush()
        if session.in_transaction():
            session.execute(text(f"SET LOCAL idle_in_transaction_session_timeout = {int(grace_ms)}"))
        try:
            session.commit()
        except DBAPIError as error:
            # Lost on the way (cut for silence, or the connection dropped): the outcome is not known. Any other
            # error at COMMIT (a conflict, say) is the server's answer: nothing was made.
            if error.connection_invalidated or isinstance(error, InterfaceError):
                raise CommitUnconfirmed(unavailable_reason(error) or "the database did not answer") from error
            raise
        return
    session.commit()


def database_is_reachable(engine: Engine) -> bool:
    try:
        with engine.connect() as connection:
            connection.execute(text("SELECT 1"))
        return True
    except Exception as error:
        log.warning("database not reachable: %s", public_text(error))
        return False


def alembic_config(engine: Engine) -> Config:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    # The URL is passed as an engine attribute (not the ini option) so '%' in passwords needs no escaping.
    config.attributes["engine"] = engine
    return config


def upgrade_database(engine: Engine, revision: str = "head") -> None:
    """Create or upgrade the schema to ``revision`` with the packaged Alembic migrations.

    On PostgreSQL on a connection of its own, without the request engines' statement bounds (a migration may
    rewrite a large table); it still gives up connecting after ``connect_timeout``."""
    if engine.dialect.name != "postgresql":
        command.upgrade(alembic_config(engine), revision)
        return
    from sqlalchemy.pool import NullPool

    unbounded = create_engine(engine.url, poolclass=NullPool, connect_args={"connect_timeout": 10})
    try:
        command.upgrade(alembic_config(unbounded), revision)
    finally:
        unbounded.dispose()


def libpq_url(url: str) -> str:
    """A SQLAlchemy PostgreSQL URL (``postgresql+psycopg://…``) as libpq takes it, for a raw connection."""
    from sqlalchemy.engine import make_url

    return make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)
