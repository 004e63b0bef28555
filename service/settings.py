"""Service configuration, read from the environment with the prefix ``WHEELCHAIR_NAV_``."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property
from pathlib import Path

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///./var/wheelchair_nav.db"



class ControlPlaneMode(StrEnum):
    PROCESS = "process"
    THREAD = "thread"

class Role(StrEnum):
    """What a key may do: caregivers change state, viewers only read."""

    CAREGIVER = "caregiver"
    VIEWER = "viewer"


@dataclass(frozen=True)
class ApiKey:
    role: Role
    secret: str

    def __repr__(self) -> str:  # keys must never end up in logs or tracebacks
        return f"ApiKey(role={self.role.value!r}, secret=<hidden>)"


# A key is a bearer secret: short ones can be guessed online (every request is one guess), so refuse them.
MIN_API_KEY_LENGTH = 16
_ROLE_NAMES = ", ".join(role.value for role in Role)


def parse_api_keys(raw: str) -> list[ApiKey]:
    """``"caregiver:<key>,viewer:<key>"`` → keys; raises ValueError naming the bad entry and the rule.

    The messages carry entry positions only, never the entry's text: when ``role:key`` is written the wrong
    way round (``<key>:caregiver``) the "role" is the secret, so quoting it would print the key.
    Refused: an entry that is not ``role:key``, an unknown role, a key shorter than MIN_API_KEY_LENGTH, and
    a key given twice (for two roles, or the same one) — a shared key would make the role depend on order.
    """
    keys: list[ApiKey] = []
    first_entry_of: dict[str, int] = {}
    for position, entry in enumerate((part.strip() for part in raw.split(",")), start=1):
        if not entry:
            continue  # tolerate "a,,b" and a trailing comma
        role_text, separator, secret = entry.partition(":")
        secret = secret.strip()
        if not separator or not secret:
            raise ValueError(f"API_KEYS entry {position} must look like role:key with role one of {_ROLE_NAMES}")
        try:
            role = Role(role_text.strip().lower())
        except ValueError:
            raise ValueError(
                f"API_KEYS entry {position} has an unknown role; write role:key with role one of {_ROLE_NAMES}"
            ) from None
        if len(secret) < MIN_API_KEY_LENGTH:
            raise ValueError(
                f"API_KEYS entry {position} has a key shorter than {MIN_API_KEY_LENGTH} characters; use a long "
                "random key, e.g. python -c 'import secrets; print(secrets.token_urlsafe(24))'"
            )
        if secret in first_entry_of:
            raise ValueError(
                f"API_KEYS entry {position} repeats the key of entry {first_entry_of[secret]}; "
                "every entry needs a key of its own"
            )
        first_entry_of[secret] = position
        keys.append(ApiKey(role=role, secret=secret))
    return keys


#: A bridge allow-list: host (lower case; an IPv6 address without brackets) → the ports allowed on it, or None
#: for any port.
BridgeHosts = dict[str, frozenset[int] | None]
_PORTED_IPV6 = re.compile(r"^\[([^\[\]]+)\](?::(\d+))?$")


def parse_bridge_hosts(raw: str, setting: str = "BRIDGE_HOSTS") -> BridgeHosts:
    """``"chair-3.local:9090,10.0.0.7,[fd00::7]:9090"`` → {host: ports}; raises ValueError naming the entry of
    ``setting`` (BRIDGE_HOSTS, or WEBHOOK_HOSTS, which has the same form).

    A bare host allows every port on it (and wins over a host:port entry for the same host); host:port
    entries for one host add up. An address with more than one colon and no brackets is an IPv6 address,
    any port."""
    hosts: BridgeHosts = {}
    for position, entry in enumerate((part.strip() for part in raw.split(",")), start=1):
        if not entry:
            continue
        port_text: str | None
        if entry.startswith("["):
            match = _PORTED_IPV6.match(entry)
            if match is None:
                raise ValueError(f"{setting} entry {position} ({entry!r}) must look like [address] or "
                                 "[address]:port")
            host, port_text = match.group(1), match.group(2)
        elif entry.count(":") == 1:
            host, _, port_text = entry.partition(":")
        else:
            host, port_text = entry, None
        if not host or any(c.isspace() or c in "/@[]" for c in host):
            raise ValueError(f"{setting} entry {position} ({entry!r}) must be a host name or address, "
                             "optionally with :port")
        host = host.lower()
        if port_text is None:
            hosts[host] = None
            continue
        if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
            raise ValueError(f"{setting} entry {position} ({entry!r}) has a port that is not 1 to 65535")
        if host not in hosts or hosts[host] is not None:
            hosts[host] = (hosts.get(host) or frozenset()) | {int(port_text)}
    return hosts


def listed_hosts(raw: str) -> str:
    """An allow-list setting's entries as a message quotes them: trimmed, sorted, comma-separated."""
    return ", ".join(sorted(entry.strip() for entry in raw.split(",") if entry.strip()))


#: Floor lease on PostgreSQL (row locks: a long write elsewhere does not hold up the renewal), s.
DEFAULT_FLOOR_LEASE_S = 3.0
#: Floor lease on SQLite (one writer at a time: the renewal waits behind any long write), s.
SQLITE_FLOOR_LEASE_S = 10.0


class Settings(BaseSettings):
    """Everything configurable; each field is the environment variable without its prefix."""

    # hide_input_in_errors: str(ValidationError) would otherwise quote the raw API_KEYS text (input_value=...)
    # in any traceback of a refused start-up.
    model_config = SettingsConfigDict(
        env_prefix="WHEELCHAIR_NAV_", extra="ignore", frozen=True, hide_input_in_errors=True
    )

    database_url: str = Field(
        default=DEFAULT_DATABASE_URL,
        description="SQLAlchemy URL: a SQLite file under ./var/ by default (created when missing), or PostgreSQL "
        "as postgresql+psycopg://user:password@host:5432/dbname",
    )
    api_keys: SecretStr = Field(
        default=SecretStr(""),
        description="comma-separated role:key pairs, roles caregiver and viewer; empty = every request 401",
    )
    time_scale: float = Field(
        default=1.0, gt=0, le=1000, description="simulated chairs run this many times faster than real time"
    )
    control_hz: float = Field(default=20.0, gt=0, le=1000, description="control ticks per second per trip")
    bridge_hosts: str = Field(
        default="",
        max_length=10_000,
        description="comma-separated hosts a bridged chair's URL may name (empty: any), each a host name or "
        "address (any port on it) or host:port (that port only; an IPv6 address with a port in brackets, "
        "[fd00::7]:9090); the port of a URL without one is 80 (ws) or 443 (wss). A caregiver key then cannot "
        "point the service at an arbitrary host, nor at another service on an allowed one",
    )
    link_timeout_s: float = Field(
        default=0.5,
        gt=0,
        le=1.0,
        description="a bridged chair whose last pose is older than this, seconds, is stopped and its trip failed",
    )
    telemetry_flush_s: float = Field(
        default=0.5,
        gt=0,
        le=60,
        description="seconds between telemetry/progress batch writes (one transaction each)",
    )
    trip_time_limit_factor: float = Field(
        default=2.0,
        ge=1,
        description="a trip is stopped and failed after this many times its pre-flight time (+60 s)",
    )
    health_check_s: float = Field(default=1.0, gt=0, description="seconds between driver health checks on a trip")
    command_delay_check: bool = Field(
        default=True,
        description="allow, in the distance every chair on a trip keeps from other chairs, for the floor's measured "
                    "delay from reading a pose to sending the command computed from it (chair seconds; the chair "
                    "goes on under its previous command meanwhile). Keep it on with SPEED_SHAPING: without it two "
                    "shaped chairs met nose to nose 0.047 m apart at time scale 10; on with shaping off, eight chairs "
                    "sent to the dining room jammed at its door",
    )
    db_pool_size: int = Field(
        default=16, ge=1, le=256,
        description="database connections for request handlers; also the number of request threads, so a "
        "handler never waits for a connection another thread of its own pool holds",
    )
    db_pool_timeout_s: float = Field(
        default=2.0, gt=0, le=60,
        description="seconds a request waits for a database connection before it is answered 503 with "
        "Retry-After (instead of hanging)",
    )
    db_connect_timeout_s: float = Field(
        default=2.0, ge=2, le=60,
        description="PostgreSQL: seconds a new connection may take to be made (libpq's connect_timeout; 2 at "
        "least); past it the request is answered 503 with Retry-After",
    )
    db_statement_timeout_s: float = Field(
        default=2.0, gt=0, le=600,
        description="PostgreSQL: seconds one statement of a request may run, or wait for a row lock, on the "
        "server (statement_timeout, lock_timeout); a database that does not answer at all is cut on the client "
        "side 0.5 s later. Past either, the request is answered 503 with Retry-After and nothing it did is kept",
    )
    db_control_statement_timeout_s: float = Field(
        default=5.0, gt=0, le=600,
        description="PostgreSQL: the same for the control plane's writer (telemetry, trips' final statuses) and "
        "the routine scheduler; their writes are retried, never dropped. The floor leases' calls are bounded by a "
        "quarter of the lease",
    )
    sqlite_max_mb: float | None = Field(
        default=None, gt=0,
        description="cap on the SQLite file's size, MB (none by default): writes past it fail as on a full "
        "disk — the control plane retries them and /readyz says 503 — instead of filling the disk",
    )
    max_body_bytes: int = Field(
        default=5_000_000,
        ge=4096,
        le=1_000_000_000,
        description="largest request body, bytes; a longer one is answered 413 before it is read (an "
        "emergency stop is exempt: it reads at most 4 KB of any body)",
    )
    max_header_bytes: int = Field(
        default=32_768, ge=4096, le=1_048_576,
        description="largest request head (request line and header fields), bytes; past it the request is "
        "answered 431 (414 while still in the URL) and its connection closed, before the rest is read",
    )
    max_header_count: int = Field(
        default=100, ge=16, le=10_000,
        description="most header fields in one request; past it the request is answered 431 and closed",
    )
    header_timeout_s: float = Field(
        default=10.0, gt=0, le=600,
        description="wall-clock seconds a connection has to send a whole request head, from when it opens or "
        "its last answer was sent; a slower or idle one is answered 408 and closed",
    )
    body_timeout_s: float = Field(
        default=20.0, gt=0, le=3600,
        description="wall-clock seconds a request has to send its whole body after its head; a slower one is "
        "answered 408 (when nothing was answered yet) and its connection closed",
    )
    host: str = Field(default="127.0.0.1", description="address `serve` binds to")
    port: int = Field(default=8000, ge=0, le=65535, description="port `serve` listens on")
    log_level: str = Field(default="info", description="uvicorn/service log level")
    access_log: bool = Field(default=True, description="log one line per HTTP request (never headers or keys)")
    routing: bool = Field(
        default=True,
        description="plan a route of waypoints through free space before each trip (beyond the paper: plain "
        "LbCS is trapped behind walls); off drives straight at the destination with the paper's controller",
    )
    control_plane: ControlPlaneMode = Field(
        default=ControlPlaneMode.PROCESS,
        description="where the chairs are driven: 'process' (default) runs the control plane — control ticks, "
        "drivers, safety checks, emergency stops, floor leases — in a child process of its own, so no request, "
        "query or report can take its CPU or interpreter lock; 'thread' runs it on a thread of the service "
        "process (the tests, and hosts that cannot start processes)",
    )
    preflight_processes: int = Field(
        default_factory=lambda: min(2, os.cpu_count() or 1), ge=0, le=64,
        description="worker processes that run the pre-flights, off the control plane (0: threads of the "
        "service process instead)",
    )
    max_driving_chairs: int = Field(
        default=200,
        ge=1,
        le=100_000,
        description="chairs one process drives at once at most; a trip past it waits (queued, saying so) until "
        "one ends, so the chairs moving keep their 20 Hz ticks (see also CONTROL_LOAD_LIMIT)",
    )
    control_load_limit: float = Field(
        default=0.5,
        gt=0,
        le=1,
        description="share of each control period the chairs' ticks may take, measured (the work per chair of "
        "the last ticks × chairs driving): a trip that would pass it waits, as past MAX_DRIVING_CHAIRS, so that "
        "on slower or shared cores fewer chairs drive rather than all of them late",
    )
    preflight_budget_s: float = Field(
        default=20.0,
        gt=0,
        le=3600,
        description="wall-clock seconds a pre-flight may take on a small plan (more on a large one: 2 ms per "
        "obstacle, wall and parked chair); past it the trip fails with that reason",
    )
    node_name: str | None = Field(
        default=None, min_length=1, max_length=64, pattern=r"^[^:\s]+$",
        description="this machine's name in trip owners and floor-lease holders (default: the host name); a "
        "process that finds a lease held by a dead process of its own node takes the floor at once, without "
        "waiting the lease out — give every machine or container its own name",
    )
    preflight_memory_mb: float = Field(
        default=512.0,
        ge=0,
        le=65536,
        description="memory (MB) a pre-flight may take on top of what its worker process holds, on a small plan "
        "(more on a large one: 20 kB per obstacle, wall and parked chair); past it the trip fails with that "
        "reason. Enforced in worker processes only (not with PREFLIGHT_PROCESSES=0); 0: no memory budget",
    )
    routine_lead_s: float = Field(
        default=30.0, ge=0, le=3600,
        description="seconds before a routine's departure its trip is made and pre-flighted; the chair "
        "still leaves at the departure time",
    )
    routine_preflight_s: float = Field(
        default=0.4, ge=0, le=60,
        description="seconds of a pre-flight worker one routine's trip takes, about (BENCHMARKS.md); when "
        "routines depart closer together than the PREFLIGHT_PROCESSES workers can pre-flight them, the earlier "
        "ones are fired earlier, one every ROUTINE_PREFLIGHT_S / PREFLIGHT_PROCESSES seconds, so that every "
        "chair is ready by its departure (0: no spreading)",
    )
    routine_max_lead_s: float = Field(
        default=600.0, ge=0, le=86_400,
        description="seconds before its departure a routine's trip is made at the earliest when a burst of "
        "routines is spread (ROUTINE_PREFLIGHT_S); meanwhile its chair is reserved for it",
    )
    supervisor_s: float = Field(
        default=2.0, gt=0, le=600,
        description="seconds between the supervisor's looks for queued or running trips no task drives",
    )
    speed_shaping: bool = Field(
        default=True,
        description="live trips, their pre-flights and routine ETAs follow each chair's comfort limits (speed "
        "shaping: cruise speed, smooth acceleration and jerk, no jolts at waypoints); a chair whose comfort "
        "block says speed_shaping false keeps the paper's speeds. Off: every chair at the paper's speeds "
        "(then turn COMMAND_DELAY_CHECK off too)",
    )
    traffic_wait_s: float = Field(
        default=300.0,
        gt=0,
        le=86_400,
        description="seconds a trip may wait for other chairs in all (a passage, a chair in the way, a free spot) "
        "before it fails with that reason",
    )
    pair_margin_m: float = Field(
        default=0.05,
        gt=0,
        le=1.0,
        description="metres kept between two chairs' protective disks at every instant, beyond r_i + r_j",
    )
    warm_up_planner: bool = Field(
        default=True, description="compile the planner's kernels at start-up so the first trip does not wait"
    )
    # ----- routines and their scheduler -----
    timezone: str = Field(
        default="Europe/London",
        description="IANA time zone of the home: default for routines and for the agenda's days",
    )
    routine_grace_s: float = Field(
        default=600.0,
        gt=0,
        description="seconds after its departure time a routine occurrence may still start (chair busy or "
        "stopped, service down); after that it is recorded as missed",
    )
    routine_retry_s: float = Field(
        default=15.0, gt=0, description="seconds between attempts while a routine's chair is busy or stopped"
    )
    arrive_by_margin_s: float = Field(
        default=120.0,
        ge=0,
        description="seconds an arrive_by routine sets off earlier than its pre-flight ETA alone would say",
    )
    scheduler_enabled: bool = Field(
        default=True, description="run the routine scheduler in this process (it fires only while it holds the lease)"
    )
    scheduler_lease_s: float = Field(
        default=15.0,
        gt=0,
        description="seconds the scheduler lease lasts unrenewed: another process takes over at most this long "
        "after the holder died (renewed every third of it)",
    )
    scheduler_poll_s: float = Field(
        default=1.0,
        gt=0,
        description="seconds between the scheduler's looks at the database (lease, changes made by other "
        "processes, retries)",
    )

    floor_lease_s: float | None = Field(
        default=None,
        ge=0.5,
        le=60.0,
        description="seconds a process's lease on a floor (the right to drive its chairs) lasts unrenewed: "
        "after its owner dies another process takes the floor this long later (renewed every quarter of it; "
        "an owner that could not renew it for three quarters stops driving the floor). Default 3 s on "
        "PostgreSQL; 10 s on SQLite, where one long write (storing a 5 MB plan: ~3 s) holds every other "
        "writer, the renewal included, and a shorter lease would stop the chairs for it",
    )
    cluster_poll_s: float = Field(
        default=0.1,
        gt=0,
        le=5.0,
        description="seconds between a process's looks for work queued by other processes (trips on its "
        "floors, stop and cancel requests); on PostgreSQL LISTEN/NOTIFY wakes it at once besides",
    )
    # ----- alerts (service.alerts) -----
    alert_poll_s: float = Field(
        default=1.0, gt=0, le=60,
        description="seconds between the alert monitor's full looks at the stored state (trips, chairs, links, "
        "routines, floor leases); it also looks within EVENTS_POLL_S of any change that appends an event (a trip "
        "ending, a chair stopping), so this bounds only the causes that come with time (a wait, a lost lease)",
    )
    alert_wait_s: float = Field(
        default=120.0, gt=0, le=86_400,
        description="wall-clock seconds a chair on a trip may wait (for traffic, a free spot or control "
        "capacity) without advancing 0.1 m along its route before a 'chair waiting' alert is raised",
    )
    alert_escalate_s: float = Field(
        default=120.0, gt=0, le=86_400,
        description="wall-clock seconds a critical alert may stay unacknowledged before it is marked escalated",
    )
    alert_write_failure_s: float = Field(
        default=5.0, ge=0, le=3600,
        description="wall-clock seconds the control plane's database writes must keep failing (what /readyz "
        "reports) before a 'database writes failing' alert is raised: a passing lock retried at once raises none",
    )
    # ----- webhooks (service.webhooks) -----
    webhook_hosts: str = Field(
        default="",
        max_length=10_000,
        description="comma-separated hosts a webhook's URL may name, as BRIDGE_HOSTS (host, or host:port); empty: "
        "no webhooks at all. Link-local and cloud metadata addresses are refused whatever this says",
    )
    webhook_poll_s: float = Field(
        default=1.0, gt=0, le=60,
        description="seconds between the delivering process's looks for new events and due deliveries",
    )
    webhook_timeout_s: float = Field(
        default=10.0, gt=0, le=60,
        description="seconds a receiver has to answer one delivery before it counts as failed (and is retried)",
    )
    webhook_retry_base_s: float = Field(
        default=5.0, gt=0, le=3600,
        description="seconds before the first retry of a failed delivery; each next one waits twice as long (at most "
        "an hour), with ±50 % jitter",
    )
    webhook_retry_for_s: float = Field(
        default=86_400.0, gt=0, le=7 * 86_400,
        description="seconds after its event a delivery is retried; then it is given up ('failed')",
    )
    webhook_rotation_s: float = Field(
        default=86_400.0, ge=0, le=30 * 86_400,
        description="seconds a webhook's previous secret still signs deliveries after a rotation (both signatures "
        "are sent), so a receiver can switch without losing one",
    )
    # ----- the event stream (service.events) -----
    events_poll_s: float = Field(
        default=0.25, gt=0, le=10,
        description="seconds between a process's reads of the event log while a stream is open: an event reaches "
        "GET /events at most about this long after its change was committed, on whichever process",
    )
    events_keep_s: float = Field(
        default=86_400.0, ge=60, le=30 * 86_400,
        description="seconds events are kept: a stream resumed with an older Last-Event-ID gets a 'resync' event "
        "(read the state afresh) instead of what it missed",
    )
    events_max_streams: int = Field(
        default=500, ge=1, le=100_000,
        description="open GET /events streams one service process serves; past it a new stream gets 503 with "
        "Retry-After",
    )

    @field_validator("api_keys")
    @classmethod
    def _keys_parse(cls, value: SecretStr) -> SecretStr:
        parse_api_keys(value.get_secret_value())  # fail at start-up, not on the first request
        return value

    @field_validator("bridge_hosts")
    @classmethod
    def _bridge_hosts_parse(cls, value: str) -> str:
        parse_bridge_hosts(value)  # fail at start-up, not when a chair is registered
        return value

    @field_validator("webhook_hosts")
    @classmethod
    def _webhook_hosts_parse(cls, value: str) -> str:
        parse_bridge_hosts(value, "WEBHOOK_HOSTS")
        return value

    @cached_property
    def webhook_allow_list(self) -> BridgeHosts:
        """``webhook_hosts`` parsed (empty: no webhook may be made)."""
        return parse_bridge_hosts(self.webhook_hosts, "WEBHOOK_HOSTS")

    @cached_property
    def bridge_allow_list(self) -> BridgeHosts:
        """``bridge_hosts`` parsed (empty: any host)."""
        return parse_bridge_hosts(self.bridge_hosts)

    @field_validator("timezone")
    @classmethod
    def _known_timezone(cls, value: str) -> str:
        from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

        try:
            ZoneInfo(value)
        except (ZoneInfoNotFoundError, ValueError):
            raise ValueError(f"unknown time zone {value!r}: use an IANA name such as 'Europe/London'") from None
        return value

    @cached_property
    def parsed_api_keys(self) -> list[ApiKey]:
        return parse_api_keys(self.api_keys.get_secret_value())

    @property
    def floor_lease(self) -> float:
        """``floor_lease_s``, or its default for the database in use."""
        if self.floor_lease_s is not None:
            return self.floor_lease_s
        return SQLITE_FLOOR_LEASE_S if self.database_url.startswith("sqlite") else DEFAULT_FLOOR_LEASE_S

    @property
    def control_period_s(self) -> float:
        """Wall-clock seconds between two ticks of one trip."""
        return 1.0 / self.control_hz

    def sqlite_max_pages(self) -> int | None:
        """``sqlite_max_mb`` in SQLite pages (4096 bytes), or None."""
        return None if self.sqlite_max_mb is None else max(16, int(self.sqlite_max_mb * 1e6 / 4096))

    def sqlite_path(self) -> Path | None:
        """The database file when the URL is a SQLite file, else None."""
        prefix = "sqlite:///"
        if not self.database_url.startswith(prefix):
            return None
        path = self.database_url[len(prefix) :].split("?", 1)[0]
        return None if path in ("", ":memory:") else Path(path)
