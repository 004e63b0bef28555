"""Bounds on every database call, for a database that refuses connections or accepts them and never answers.

PostgreSQL's own timeouts (``statement_timeout``, ``lock_timeout``) are enforced by the server: they cannot end
a call the server never receives, or whose answer never comes back — a frozen server, a network path that
swallows packets, a proxy that accepts and forwards nothing. TCP keepalives and ``tcp_user_timeout`` end a
connection whose packets go unacknowledged (a partition), but a silent peer whose kernel still acknowledges
(a frozen process, a proxy) defeats them too. So, on the client side:

* **A watchdog** (one thread per process) shuts down the socket of a PostgreSQL connection whose call — a
  statement, a commit or rollback, the ping on checkout — has gone unanswered past its bound: the blocked
  thread gets "server closed the connection", the connection is invalidated, and the caller an error it maps
  to 503 (requests) or retries (the control plane's writer). No thread waits on the database without end.
* **A short memory of an outage** per database: once a connection attempt failed or a call was cut, further
  connection attempts fail at once — one attempt every ``PROBE_EVERY_S`` goes through to find out whether
  the database is back — so that requests are answered 503 within milliseconds rather than each waiting
  its connect timeout, and the request threads are not all taken by waits on a database that is away.

``unavailable_reason`` tells an error that passes (the database away, locked, full, out of time: 503, try again)
from one that does not (a broken schema: 500), in words fit for a response body: never the database's host,
port or user, which libpq's messages carry.
"""

from __future__ import annotations

import functools
import logging
import os
import re
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Engine, event
from sqlalchemy.exc import DBAPIError, DisconnectionError, InterfaceError, OperationalError, PendingRollbackError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError

log = logging.getLogger(__name__)

#: While a database is known to be away, one connection attempt in this many seconds goes through, s.
PROBE_EVERY_S = 0.5
#: How much longer than the server's own statement timeout the client waits before it cuts a call, s: the
#: server gets the chance to answer with its own error first.
CUT_MARGIN_S = 0.5
#: The ping on checkout (a SELECT 1) is given this long at most, s.
PING_BOUND_S = 1.0
#: How often the watchdog looks for calls past their bound, s.
WATCH_EVERY_S = 0.1


class CommitUnconfirmed(Exception):
    """A COMMIT sent whose answer never came: the change may or may not have been made."""

    def __init__(self, why: str) -> None:
        super().__init__(f"{why}: the database did not confirm the change, which may or may not have been made; "
                         "read the current state before trying again")


@dataclass
class _Outage:
    """What a process knows of one database being away."""

    down_since: float | None = None
    next_probe: float = 0.0  # no connection attempt before this (monotonic s)
    probing_until: float = 0.0  # an attempt is under way until it ends, or until this at the latest


#: How long a connection attempt let through counts as under way at most (its connect timeout is shorter), s.
PROBE_LIMIT_S = 65.0


class _Health:
    """Per database (its URL without the password): whether it is away, and when to try it again."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._outages: dict[str, _Outage] = {}
        self._probing = threading.local()  # the key this thread's connection attempt probes, if any

    def failed(self, key: str) -> None:
        """A call was cut or a connection attempt failed: the next attempt waits PROBE_EVERY_S from now."""
        with self._lock:
            outage = self._outages.setdefault(key, _Outage())
            now = time.monotonic()
            outage.next_probe = now + PROBE_EVERY_S
            if getattr(self._probing, "key", None) == key:
                self._probing.key = None
                outage.probing_until = 0.0
            if outage.down_since is None:
                outage.down_since = now
                log.warning("the database does not answer; connection attempts are held back to one every %.1f s "
                            "until it does", PROBE_EVERY_S)

    def succeeded(self, key: str) -> None:
        outage = self._outages.get(key)
        if outage is not None and (outage.down_since is not None or outage.probing_until):
            with self._lock:
                if outage.down_since is not None:
                    log.warning("the database answers again (away for %.1f s)", time.monotonic() - outage.down_since)
                outage.down_since = None
                outage.probing_until = 0.0
                self._probing.key = None

    def probe_over(self, key: str) -> None:
        """This thread's connection attempt ended otherwise (the server refused the login, say)."""
        if getattr(self._probing, "key", None) == key:
            with self._lock:
                self._probing.key = None
                outage = self._outages.get(key)
                if outage is not None:
                    outage.probing_until = 0.0

    def away(self, key: str) -> bool:
        outage = self._outages.get(key)
        return outage is not None and outage.down_since is not None

    def may_try(self, key: str) -> bool:
        """False while the database is away, except for one attempt at a time, PROBE_EVERY_S after the last
        failure."""
        outage = self._outages.get(key)
        if outage is None or outage.down_since is None:
            return True
        with self._lock:
            now = time.monotonic()
            if now < outage.next_probe or now < outage.probing_until:
                return False
            outage.probing_until = now + PROBE_LIMIT_S
            self._probing.key = key
            return True

    def away_for(self, key: str) -> float:
        outage = self._outages.get(key)
        if outage is None or outage.down_since is None:
            return 0.0
        return time.monotonic() - outage.down_since


HEALTH = _Health()


class _Watchdog:
    """Cuts PostgreSQL connections whose call has gone unanswered past its bound (one thread per process).

    Arming is a dict write under a lock (every statement arms and disarms): the thread is not woken for it, but
    looks every WATCH_EVERY_S, so a call is cut at most that long after its bound."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._armed: dict[int, tuple[float, Any, str, str]] = {}  # id(connection) → (deadline, it, what, key)
        self._thread: threading.Thread | None = None
        self.cuts = 0

    def arm(self, connection: Any, bound_s: float, what: str, key: str) -> None:
        with self._lock:
            self._armed[id(connection)] = (time.monotonic() + bound_s, connection, what, key)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="db-watchdog", daemon=True)
                self._thread.start()

    def disarm(self, connection: Any) -> None:
        if connection is None:
            return
        with self._lock:
            self._armed.pop(id(connection), None)

    def _run(self) -> None:
        while True:
            time.sleep(WATCH_EVERY_S)
            with self._lock:
                now = time.monotonic()
                due = [key for key, (deadline, *_) in self._armed.items() if deadline <= now]
                for key in due:
                    _, connection, what, database = self._armed.pop(key)
                    # Under the lock: a call that finished meanwhile has disarmed first, so a connection back
                    # in the pool (or in another thread's hands) is never cut.
                    if _cut(connection):
                        self.cuts += 1
                        HEALTH.failed(database)
                        log.warning("the database did not answer a %s in time; its connection was cut", what)


WATCHDOG = _Watchdog()


def _cut(connection: Any) -> bool:
    """Shut the connection's socket down (both ways): the thread blocked on it wakes with an error."""
    try:
        fd = connection.pgconn.socket
    except Exception:  # closed already
        return False
    try:
        duplicate = socket.socket(fileno=os.dup(fd))
    except OSError:
        return False
    try:
        duplicate.shutdown(socket.SHUT_RDWR)
    except OSError:
        return False
    finally:
        duplicate.close()
    return True


def database_key(engine: Engine) -> str:
    return engine.url.render_as_string(hide_password=True)


def postgres_connect_args(*, connect_timeout_s: float, statement_timeout_ms: int | None,
                          lock_timeout_ms: int | None, application_name: str | None) -> dict[str, Any]:
    """libpq parameters bounding a connection: its connect, its statements and row-lock waits on the server,
    and TCP keepalives with a user timeout, so a connection whose packets go unacknowledged ends in seconds."""
    args: dict[str, Any] = {
        "connect_timeout": max(2, round(connect_timeout_s)),  # libpq's minimum is 2 s
        "keepalives": 1,
        "keepalives_idle": 2,
        "keepalives_interval": 1,
        "keepalives_count": 2,
        "tcp_user_timeout": 5000,
    }
    if application_name is not None:
        args["application_name"] = application_name
    options = []
    if statement_timeout_ms is not None:
        options.append(f"-c statement_timeout={int(statement_timeout_ms)}")
    if lock_timeout_ms is not None:
        options.append(f"-c lock_timeout={int(lock_timeout_ms)}")
    if options:
        args["options"] = " ".join(options)
    return args


def guard_engine(engine: Engine, call_bound_s: float, ping_bound_s: float = PING_BOUND_S) -> None:
    """Bound every call of a PostgreSQL engine's connections on the client side (the watchdog), ping a pooled
    connection before it is handed out (bounded too), and hold connection attempts back while the database is
    away. (``pool_pre_ping`` would ping without a bound: a silent database held it forever.)"""
    key = database_key(engine)

    @event.listens_for(engine, "do_connect")
    def _before_connect(dialect: Any, record: Any, cargs: Any, cparams: Any) -> None:
        if not HEALTH.may_try(key):
            raise _held_back()(f"the database has not answered for {HEALTH.away_for(key):.1f} s; a connection is "
                               f"tried again every {PROBE_EVERY_S:g} s")

    @event.listens_for(engine, "connect")
    def _connected(dbapi_connection: Any, record: Any) -> None:
        record.info["fresh"] = True
        HEALTH.succeeded(key)

    @event.listens_for(engine, "checkout")
    def _checkout(dbapi_connection: Any, record: Any, proxy: Any) -> None:
        if record.info.pop("fresh", False):
            return  # made just now: it answered
        if HEALTH.away(key):
            # The pooled connections are as dead (or silent) as the database: make a new one, held back too.
            raise DisconnectionError("the database was away; a pooled connection is not trusted")
        WATCHDOG.arm(dbapi_connection, ping_bound_s, "ping", key)
        try:
            cursor = dbapi_connection.cursor()
            try:
                cursor.execute("SELECT 1")
            finally:
                cursor.close()
        except Exception as error:
            # A stale connection (the server restarted, the connection was ended): replaced, as pool_pre_ping
            # would. A ping cut for silence has marked the database away already.
            raise DisconnectionError(f"the ping of a pooled connection failed: {type(error).__name__}") from error
        finally:
            WATCHDOG.disarm(dbapi_connection)
        HEALTH.succeeded(key)

    @event.listens_for(engine, "checkin")
    def _checkin(dbapi_connection: Any, record: Any) -> None:
        WATCHDOG.disarm(dbapi_connection)

    @event.listens_for(engine, "before_cursor_execute")
    def _before_execute(connection: Any, cursor: Any, statement: Any, parameters: Any, context: Any,
                        executemany: bool) -> None:
        WATCHDOG.arm(cursor.connection, call_bound_s, "statement", key)

    @event.listens_for(engine, "after_cursor_execute")
    def _after_execute(connection: Any, cursor: Any, statement: Any, parameters: Any, context: Any,
                       executemany: bool) -> None:
        WATCHDOG.disarm(cursor.connection)
        HEALTH.succeeded(key)

    for name in ("commit", "rollback"):
        # Disarmed when the connection goes back to the pool (or by its next statement).
        event.listen(engine, name, _arming(call_bound_s, name, key))

    @event.listens_for(engine, "handle_error")
    def _failed(context: Any) -> None:
        cursor = getattr(context.execution_context, "cursor", None)
        WATCHDOG.disarm(getattr(cursor, "connection", None) or _raw(context.connection))
        original = context.original_exception
        if isinstance(original, _held_back()) or context.connection is not None:
            # Held back, not an attempt; or a call on a connection made before: one connection lost (ended by a
            # fence, or stale) says nothing of the database — the next connection attempt will.
            return
        if context.is_disconnect or _connection_lost(original):
            HEALTH.failed(key)  # a connection attempt refused, or out of time
        else:
            HEALTH.probe_over(key)  # an answer, if not the one hoped for: the database is there


@functools.cache
def _held_back() -> type[Exception]:
    """The error a connection attempt held back raises: a psycopg OperationalError (so that SQLAlchemy and every
    caller treat it as the connection failure it stands for), of a type of its own."""
    import psycopg

    class HeldBack(psycopg.OperationalError):
        pass

    return HeldBack


def _arming(bound_s: float, what: str, key: str) -> Any:
    def arm(connection: Any) -> None:
        raw = _raw(connection)
        if raw is not None:
            WATCHDOG.arm(raw, bound_s, what, key)

    return arm


def _raw(connection: Any) -> Any:
    """The DB-API connection under a SQLAlchemy ``Connection`` (None when it has none: closed, invalidated)."""
    fairy = getattr(connection, "_dbapi_connection", None)
    return getattr(fairy, "dbapi_connection", None)


def _connection_lost(error: BaseException | None) -> bool:
    """A psycopg error that says the connection could not be made or was lost (no SQLSTATE: libpq's own)."""
    if error is None or not type(error).__module__.startswith("psycopg"):
        return False
    import psycopg

    if isinstance(error, psycopg.InterfaceError):
        return True
    return isinstance(error, psycopg.OperationalError) and getattr(error, "sqlstate", None) in (None, "57P01",
                                                                                                   "57P02", "57P03")


# ----- what an error means for the caller --------------------------------------------------------------------

_LOST = "the connection to the database was lost"
_AWAY = "the database refused the connection or did not answer"


def unavailable_reason(error: BaseException) -> str | None:
    """A short reason, fit for a response body, when ``error`` says the database cannot be used just now (a 503:
    try again) — away, silent, locked, full, out of time, out of connections; None for an error that would fail
    the same way again (a missing table, a broken constraint). Never the database's host, port or user."""
    if isinstance(error, PoolTimeoutError):
        return "no database connection came free in time"
    if isinstance(error, PendingRollbackError):
        return _LOST
    if isinstance(error, CommitUnconfirmed):
        return str(error)
    if not isinstance(error, DBAPIError):
        return None
    original = error.orig
    if isinstance(original, _held_back()):
        return _AWAY
    if error.connection_invalidated or isinstance(error, InterfaceError):
        return _LOST
    sqlstate = getattr(original, "sqlstate", None)
    text = str(original if original is not None else error).lower()
    if sqlstate:
        if sqlstate.startswith("08"):
            return _LOST
        if sqlstate in ("57P01", "57P02", "57P03"):
            return "the database is shutting down or starting up"
        if sqlstate == "57014":
            return "the database did not answer in time (a statement ran out of time)"
        if sqlstate == "55P03":
            return "the database rows this needs are locked by other work (it ran out of time waiting)"
        if sqlstate in ("40001", "40P01"):
            return "the database refused the change because of a conflict with other work at the same moment"
        if sqlstate.startswith("53"):
            return "the database is out of resources (connections, memory or disk)"
        return None
    if not isinstance(error, OperationalError):
        return None
    if "locked" in text or "busy" in text:
        return "the database is locked by another writer"
    if "full" in text or "disk i/o" in text:
        return "the database's disk is full or failing"
    if "unable to open" in text:
        return "the database file could not be opened"
    if type(original).__module__.startswith("psycopg"):
        # libpq's own errors carry no SQLSTATE: the connection could not be made, timed out, or was lost.
        if "timeout" in text:
            return "the database did not answer in time"
        if "closed" in text or "terminat" in text or "lost" in text:
            return _LOST
        return _AWAY
    return None


_REDACTIONS = (
    # libpq: 'connection to server at "127.0.0.1", port 5432 failed: ...' and the socket-file form.
    (re.compile(r'connection to server (?:at|on) "[^"]*"(?: \([^)]*\))?,? (?:port \d+ )?failed:\s*'), ""),
    (re.compile(r'\b(?:host|hostaddr|port|user|password|dbname)\s*=\s*\S+'), "…"),
    (re.compile(r'\b(user|role|database) "[^"]*"', re.IGNORECASE), r'\1 "…"'),
    (re.compile(r'\bport \d+'), "port …"),
    (re.compile(r'\b\d{1,3}(?:\.\d{1,3}){3}\b'), "…"),
    (re.compile(r'"?/[^\s"]*\.s\.PGSQL\.\d+"?'), "…"),
)


def redacted(text: str) -> str:
    """``text`` without the host, port, user, database name or socket path a database message may carry."""
    for pattern, replacement in _REDACTIONS:
        text = pattern.sub(replacement, text)
    return text


def public_text(error: BaseException, length: int = 160) -> str:
    """What a response body, a trip's reason or ``/readyz`` may say of a database error."""
    reason = unavailable_reason(error)
    if reason is not None:
        return reason
    original = getattr(error, "orig", None) or error
    first = (str(original).strip().splitlines() or [""])[0]
    return redacted(f"{type(original).__name__}: {first}")[:length]
