"""The control plane in a process of its own (``WHEELCHAIR_NAV_CONTROL_PLANE=process``, the default).

On a thread, the control plane shares one interpreter lock with every request handler, the telemetry reader
and the floor-plan parser: at 100 chairs and 100 clients the service process held the lock about 93 % of
the time and ticks came up to 0.4 s late (BENCHMARKS.md, "Real-time isolation"). In a child process the
control plane — control ticks, drivers, safety checks, emergency stops, the telemetry writer, the floor leases —
has an interpreter of its own; request handlers, the scheduler and reports stay in the service process.

The two talk over one pipe (``multiprocessing.Pipe``):

* service → control plane: ``(call_id, method, args)``; ``call_id`` None for calls nobody waits for
  (``halt_now``, ``submit``, ``place_chair``, ``bridge_changed``). The control plane's reader thread acts
  on ``halt_now`` itself, before anything queued behind it; every other call runs on a small pool of
  threads there, as the request threads call a ``LocalControlPlane`` on a thread.
* control plane → service: ``("reply", call_id, ok, value)`` and, every ``STATE_EVERY_S``, ``("state",
  ControlState)``: the floors it drives, the bridged chairs' links and whether its writes succeed, which
  ``owns``, ``link_state`` and ``/readyz`` read without waiting.

Life: the child dies with the service (Linux ``PR_SET_PDEATHSIG``, and a closed pipe) — a kill -9 of the
service kills both, as when they were one process; the child ignores SIGINT/SIGTERM and stops when the
service's shutdown tells it to (chairs stopped first, as on a thread). A control plane that dies on its own
is started again; calls meanwhile are answered 503 + Retry-After; its floors' leases run out and the new one
takes them, ending the trips it left ``interrupted``.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import itertools
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from multiprocessing.connection import Connection
from typing import Any

from service.control.client import FORWARDED_CALLS, ControlPlaneDown, ControlPlaneExit, StopOutcome
from service.control.drivers.base import DriverHealth, LinkState, Pose3
from service.db import utcnow
from service.planning import ChairSize, RouterCache
from service.settings import Settings

log = logging.getLogger(__name__)

#: How often the control plane sends its state (floor deadlines, links, writer health), s.
STATE_EVERY_S = 0.1
#: How long the service waits for a new control plane to be ready (a cold start compiles the planner), s.
READY_TIMEOUT_S = 600.0
#: A call's answer is awaited this long beyond the control plane's own halt timeout (10 s), s.
CALL_TIMEOUT_S = 12.0
#: An emergency stop's answer is awaited this long: the control plane gives it within 0.5 s when the database does
#: not answer, and within about 4 s when it does and another process, which drives the chair, must act, s.
STOP_CALL_TIMEOUT_S = 8.0
#: How long the shutdown waits for the control plane to stop its chairs and write their trips, s.
SHUTDOWN_TIMEOUT_S = 15.0
#: Wait before starting a control plane that died (no tight restart loop), s.
RESTART_DELAY_S = 1.0
#: Threads in the control plane that run calls that wait (cancel, stop and read, driver health).
CALL_THREADS = 16
_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class ControlState:
    """What the control plane last said of itself."""

    floor_deadlines: dict[int, float] = field(default_factory=dict)  # floor → until when it drives it (monotonic s)
    links: dict[int, LinkState] = field(default_factory=dict)
    writer_healthy: bool = True
    writer_error: str | None = None


#: Deaths of the control plane remembered for the alert monitor.
MAX_EXITS_KEPT = 20


class ControlPlaneProcess:
    """The service's side of a control plane in a child process: the same calls as ``LocalControlPlane`` offers
    request handlers and the scheduler, forwarded over the pipe."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.routers = RouterCache()  # the routine ETAs' own (the control plane keeps its own)
        self.owner = ""  # the control plane's process identity, once it is ready
        self.pid: int | None = None
        self._state = ControlState()
        self._process: multiprocessing.process.BaseProcess | None = None
        self._conn: Connection | None = None
        self._send_lock = threading.Lock()
        self._pending: dict[int, Future[Any]] = {}
        self._ids = itertools.count(1)
        self._closing = False
        self._keeper: threading.Thread | None = None
        # Control plane processes that died under this service, oldest first (the alert monitor tells of them).
        self.exits: list[ControlPlaneExit] = []

    # ----- life cycle -------------------------------------------------------------------------------

    async def start(self) -> None:
        """Start the control plane and wait until it is ready (its first look at the floor leases done)."""
        ready: Future[None] = Future()
        # One long-lived thread starts the child and reads from it, and starts it again if it dies: Linux
        # delivers PR_SET_PDEATHSIG when the *thread* that started a child ends, so that thread must live
        # as long as the service.
        self._keeper = threading.Thread(target=self._keep, args=(ready,), name="control-plane-keeper", daemon=True)
        self._keeper.start()
        await asyncio.wrap_future(ready)

    def _keep(self, ready: Future[None]) -> None:
        try:
            conn, process = self._spawn()
        except Exception as error:
            ready.set_exception(error)
            return
        ready.set_result(None)
        while True:
            self._read(conn)
            if self._closing:
                return
            process.join(1.0)
            log.critical("the control plane process (pid %s) died (exit code %s); starting a new one",
                         process.pid, process.exitcode)
            died = ControlPlaneExit(self.owner, process.pid, process.exitcode, utcnow())
            self.exits = [*self.exits[-(MAX_EXITS_KEPT - 1):], died]
            self._state = ControlState()
            while not self._closing:
                time.sleep(RESTART_DELAY_S)
                try:
                    conn, process = self._spawn()
                    died.restarted_at = utcnow()
                    break
                except Exception:
                    log.exception("could not start a new control plane process")
            if self._closing:
                return

    def _spawn(self) -> tuple[Connection, multiprocessing.process.BaseProcess]:
        context = multiprocessing.get_context("spawn")
        mine, theirs = context.Pipe(duplex=True)
        # Not a daemon: a daemon may not start processes, and the control plane runs the pre-flight pool.
        process = context.Process(target=control_plane_main, args=(self.settings, theirs), name="control-plane")
        process.start()
        theirs.close()  # the child holds it now; when the child dies, our end reads EOF
        deadline = time.monotonic() + READY_TIMEOUT_S
        while True:
            if mine.poll(0.5):
                message = mine.recv()
                if message[0] == "ready":
                    owner = message[1]
                    break
            if not process.is_alive() or time.monotonic() > deadline:
                process.kill()
                mine.close()
                raise RuntimeError(f"the control plane process did not start (exit code {process.exitcode})")
        with self._send_lock:
            self._process, self._conn, self.pid, self.owner = process, mine, process.pid, owner
        log.info("control plane process %s started (pid %s)", owner, process.pid)
        return mine, process

    async def shutdown(self) -> None:
        """Stop every moving chair (trips ``interrupted``), hand back unstarted trips, give up the floors."""
        self._closing = True
        process = self._process
        if process is None:
            return
        try:
            future = self._send("shutdown", (), reply=True)
            await asyncio.wait_for(asyncio.wrap_future(future), SHUTDOWN_TIMEOUT_S)
        except Exception:
            log.exception("the control plane did not shut down cleanly")
        await asyncio.to_thread(process.join, 5.0)
        if process.is_alive():
            process.kill()
            await asyncio.to_thread(process.join, 5.0)

    def _read(self, conn: Connection) -> None:
        """Answers and state from the control plane, until it closes the pipe (or dies)."""
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                break
            if message[0] == "state":
                self._state = message[1]
            elif message[0] == "reply":
                _, call_id, ok, value = message
                future = self._pending.pop(call_id, None)
                if future is not None and not future.done():
                    if ok:
                        future.set_result(value)
                    else:
                        future.set_exception(value if isinstance(value, BaseException) else RuntimeError(value))
        with self._send_lock:
            self._conn = None
            pending, self._pending = self._pending, {}
        with contextlib.suppress(OSError):
            conn.close()
        for future in pending.values():
            if not future.done():
                future.set_exception(ControlPlaneDown("the control plane stopped; try again"))

    # ----- calls ------------------------------------------------------------------------------------

    def _send(self, method: str, args: tuple[Any, ...], reply: bool) -> Future[Any]:
        future: Future[Any] = Future()
        with self._send_lock:
            if self._conn is None:
                raise ControlPlaneDown("the control plane is restarting; try again")
            call_id = next(self._ids) if reply else None
            if call_id is not None:
                self._pending[call_id] = future
            try:
                self._conn.send((call_id, method, args))
            except (OSError, ValueError) as error:
                self._pending.pop(call_id, None)  # type: ignore[arg-type]
                raise ControlPlaneDown(f"the control plane cannot be reached: {error}") from error
        if call_id is None:
            future.set_result(None)
        return future

    def _call(self, method: str, *args: Any) -> Any:
        try:
            return self._send(method, args, reply=True).result(timeout=CALL_TIMEOUT_S)
        except TimeoutError as error:
            raise ControlPlaneDown(f"the control plane did not answer within {CALL_TIMEOUT_S:g} s") from error

    def halt_now(self, chair_id: int) -> None:
        """Stop the chair's wheels at once (the control plane acts on it before anything queued behind it)."""
        self._send("halt_now", (chair_id,), reply=False)

    async def emergency_stop_async(self, chair_id: int, reason: str) -> StopOutcome:
        """The stop's record, or a ``StopPending`` when the database has not taken it within the control plane's
        STOP_ANSWER_S (the control plane answers within that whatever the database does)."""
        future = self._send("emergency_stop_async", (chair_id, reason), reply=True)
        try:
            outcome: StopOutcome = await asyncio.wait_for(asyncio.wrap_future(future), STOP_CALL_TIMEOUT_S)
            return outcome
        except TimeoutError as error:
            raise ControlPlaneDown(f"the control plane did not confirm the halt within {STOP_CALL_TIMEOUT_S:g} s; "
                                   "send the stop again") from error

    def submit(self, trip_id: int, chair_id: int, floorplan_id: int) -> None:
        # A trip handed over while the control plane restarts stays queued; the new one finds it.
        with contextlib.suppress(ControlPlaneDown):
            self._send("submit", (trip_id, chair_id, floorplan_id), reply=False)

    def cancel_trip(self, trip_id: int, reason: str) -> bool:
        return bool(self._call("cancel_trip", trip_id, reason))

    def cancel_remote_trip(self, trip_id: int, floorplan_id: int, reason: str) -> bool:
        return bool(self._call("cancel_remote_trip", trip_id, floorplan_id, reason))

    def emergency_stop(self, chair_id: int, reason: str) -> bool:
        return bool(self._call("emergency_stop", chair_id, reason))

    def driver_health(self, chair_id: int) -> DriverHealth:
        health: DriverHealth = self._call("driver_health", chair_id)
        return health

    def place_chair(self, floorplan_id: int, chair_id: int, size: ChairSize, pose: Pose3) -> None:
        self._send("place_chair", (floorplan_id, chair_id, size, pose), reply=False)

    def bridge_changed(self, chair_id: int, floorplan_id: int | None = None) -> None:
        self._send("bridge_changed", (chair_id, floorplan_id), reply=False)

    def metrics_text(self) -> str:
        text: str = self._call("metrics_text")
        return text

    # ----- what the control plane last said (never waits) ---------------------------------------------

    def owns(self, floorplan_id: int) -> bool:
        deadline = self._state.floor_deadlines.get(floorplan_id)
        return deadline is not None and time.monotonic() < deadline

    def link_state(self, chair_id: int) -> LinkState | None:
        return self._state.links.get(chair_id)

    def writer_health(self) -> tuple[bool, str | None]:
        if self._conn is None:
            return False, "the control plane process is not running"
        return self._state.writer_healthy, self._state.writer_error


# ----- the child -------------------------------------------------------------------------------------------


def control_plane_main(settings: Settings, conn: Connection) -> None:
    """The control plane process: a ``LocalControlPlane`` and the floor leases, serving the service's calls."""
    _die_with_parent()
    # The service stops it (chairs first); a Ctrl-C or a SIGTERM to the group must not kill it midway.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    logging.basicConfig(level=settings.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s control-plane %(name)s: %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)  # its plugins announce themselves on import
    from service.control.wiring import start_local_control_plane  # here: the service's side never needs it

    control_plane = asyncio.run(start_local_control_plane(settings))
    send_lock = threading.Lock()

    def send(message: tuple[Any, ...]) -> None:
        with send_lock:
            conn.send(message)

    send(("ready", control_plane.owner))
    stopped = threading.Event()

    def publish() -> None:
        while not stopped.wait(STATE_EVERY_S):
            healthy, error = control_plane.writer_health()
            state = ControlState(control_plane.floor_deadlines(), control_plane.link_states(), healthy, error)
            try:
                send(("state", state))
            except (OSError, ValueError):
                return

    threading.Thread(target=publish, name="control-state", daemon=True).start()
    calls = ThreadPoolExecutor(CALL_THREADS, thread_name_prefix="control-call")

    def answer(call_id: int | None, method: str, args: tuple[Any, ...]) -> None:
        try:
            value, ok = getattr(control_plane, method)(*args), True
        except Exception as error:  # the caller gets it, as a thread calling the control plane would
            if call_id is None:
                log.exception("control plane call %s failed", method)
            value, ok = error, False
        if call_id is not None:
            try:
                send(("reply", call_id, ok, value))
            except Exception as error:  # not picklable, say
                with contextlib.suppress(OSError, ValueError):
                    send(("reply", call_id, False, RuntimeError(f"{method}: {type(error).__name__}: {error}")))

    shutdown_call: int | None = None
    while True:
        try:
            call_id, method, args = conn.recv()
        except (EOFError, OSError):
            # The service is gone (PR_SET_PDEATHSIG covers Linux; this, the rest): stop the wheels, go.
            log.critical("the service process is gone; stopping every chair")
            with contextlib.suppress(Exception):
                control_plane.drivers.close_all()
            os._exit(1)
        if method == "halt_now":
            control_plane.halt_now(*args)  # first, before anything queued behind it
        elif method == "emergency_stop_async" and call_id is not None:
            # On the control loop itself, not the call threads: those may all be waiting on the database.
            control_plane.emergency_stop_future(*args).add_done_callback(partial(_reply_with, send, call_id))
        elif method == "shutdown":
            shutdown_call = call_id
            break
        elif method in FORWARDED_CALLS:
            calls.submit(answer, call_id, method, args)
        elif call_id is not None:
            send(("reply", call_id, False, RuntimeError(f"no such control plane call: {method}")))
    calls.shutdown(wait=True, cancel_futures=False)
    asyncio.run(control_plane.shutdown())  # the chairs, then the floors, then its connections
    stopped.set()
    with contextlib.suppress(OSError, ValueError):
        send(("reply", shutdown_call, True, None))
    conn.close()


def _reply_with(send: Any, call_id: int, future: Future[Any]) -> None:
    """Send a call's answer once its future is done (any thread)."""
    try:
        value, ok = future.result(), True
    except BaseException as error:
        value, ok = error, False
    try:
        send(("reply", call_id, ok, value))
    except Exception as error:  # not picklable, say
        with contextlib.suppress(OSError, ValueError):
            send(("reply", call_id, False, RuntimeError(f"emergency stop: {type(error).__name__}: {error}")))


def _die_with_parent() -> None:
    """Linux: this process gets SIGKILL when the service process dies (kill -9 of the service kills both)."""
    if not sys.platform.startswith("linux"):
        return
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() == 1:  # the parent died before the call took effect
        os._exit(1)
