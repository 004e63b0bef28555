"""A TCP proxy in front of a database server, for outage tests: it forwards, refuses, or freezes.

* **forward**: bytes pass both ways (the normal case).
* **refuse**: the listening socket is closed (a connect gets ECONNREFUSED) and every open connection is
  reset (RST): a database that is down, or a firewall that rejects.
* **freeze**: connections are accepted and nothing is forwarded either way; the kernel still acknowledges
  what a client sends, so TCP keepalives and ``tcp_user_timeout`` see a healthy peer: a database (or a
  network path) that has gone silent. ``forward()`` afterwards either delivers what was held (``resume``,
  the worst case: a late COMMIT arrives) or drops the frozen connections.

Loopback only, on a thread with its own event loop; every connection and the thread end with ``close()``,
and the proxy closes itself after ``lifetime_s`` whatever the test does.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import struct
import threading
import time
from concurrent.futures import Future
from typing import Any

LOOPBACK = "127.0.0.1"


class DatabaseProxy:
    def __init__(self, target_port: int, *, target_host: str = LOOPBACK, lifetime_s: float = 240.0) -> None:
        assert target_host == LOOPBACK, "outage tests talk to loopback only"
        self.target = (target_host, target_port)
        self.lifetime_s = lifetime_s
        self.port = 0
        self.mode = "forward"
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._run, name="db-proxy", daemon=True)
        self._server: asyncio.base_events.Server | None = None
        self._flowing: asyncio.Event | None = None
        self._connections: set[tuple[asyncio.StreamWriter, asyncio.StreamWriter]] = set()
        self._tasks: set[asyncio.Task[Any]] = set()
        self.accepted = 0

    # ----- from the test's thread ---------------------------------------------------------------------

    def start(self) -> DatabaseProxy:
        self._thread.start()
        self._call(self._listen())
        return self

    def url(self, database_url: str) -> str:
        """``database_url`` (host 127.0.0.1) pointed at this proxy instead of the server."""
        host_port = f"{self.target[0]}:{self.target[1]}"
        assert host_port in database_url, database_url
        return database_url.replace(host_port, f"{LOOPBACK}:{self.port}")

    def forward(self, resume: bool = True) -> None:
        """Pass bytes again; ``resume``: frozen connections deliver what they held, else they are dropped."""
        self._call(self._forward(resume))

    def refuse(self) -> None:
        """Connections refused from now on, open ones reset."""
        self._call(self._refuse())

    def freeze(self) -> None:
        """Accept, and forward nothing (open connections fall silent too)."""
        self._call(self._freeze())

    def close(self) -> None:
        if self._thread.is_alive():
            with contextlib.suppress(Exception):
                self._call(self._shutdown(), timeout_s=5.0)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(5.0)

    def __enter__(self) -> DatabaseProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, coroutine: Any, timeout_s: float = 10.0) -> Any:
        future: Future[Any] = asyncio.run_coroutine_threadsafe(coroutine, self._loop)
        return future.result(timeout_s)

    # ----- on the proxy's loop --------------------------------------------------------------------------

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._flowing = asyncio.Event()
        self._flowing.set()
        self._loop.call_later(self.lifetime_s, lambda: self._loop.create_task(self._shutdown()))
        try:
            self._loop.run_forever()
        finally:
            self._loop.close()

    async def _listen(self) -> None:
        self._server = await asyncio.start_server(self._accept, LOOPBACK, self.port or 0,
                                                  reuse_address=True)
        self.port = self._server.sockets[0].getsockname()[1]

    async def _accept(self, client_reader: asyncio.StreamReader, client_writer: asyncio.StreamWriter) -> None:
        self.accepted += 1
        assert self._flowing is not None
        pair = (client_writer, client_writer)
        self._connections.add(pair)
        # Frozen: held open and never answered until forward() (then connected, or dropped) or refuse().
        await self._flowing.wait()
        if pair not in self._connections:
            return
        try:
            server_reader, server_writer = await asyncio.open_connection(*self.target)
        except OSError:
            self._drop(pair, reset=True)
            return
        self._connections.discard(pair)
        pair = (client_writer, server_writer)
        self._connections.add(pair)
        for reader, writer in ((client_reader, server_writer), (server_reader, client_writer)):
            task = asyncio.get_running_loop().create_task(self._pump(reader, writer, pair))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                    pair: tuple[asyncio.StreamWriter, asyncio.StreamWriter]) -> None:
        assert self._flowing is not None
        try:
            while True:
                await self._flowing.wait()  # frozen: nothing is read, so nothing is forwarded
                data = await reader.read(65536)
                if not data:
                    break
                await self._flowing.wait()  # read just before a freeze: held until it ends
                if pair not in self._connections:
                    return
                writer.write(data)
                await writer.drain()
        except (OSError, asyncio.IncompleteReadError, ConnectionError):
            pass
        finally:
            self._drop(pair, reset=False)

    def _drop(self, pair: tuple[asyncio.StreamWriter, asyncio.StreamWriter], reset: bool) -> None:
        if pair not in self._connections:
            return
        self._connections.discard(pair)
        for writer in set(pair):
            if reset:
                _reset(writer)
            else:
                with contextlib.suppress(Exception):
                    writer.close()

    async def _forward(self, resume: bool) -> None:
        assert self._flowing is not None
        if not resume:
            for pair in list(self._connections):
                self._drop(pair, reset=True)
        self.mode = "forward"
        if self._server is None:
            await self._listen()
        self._flowing.set()

    async def _refuse(self) -> None:
        assert self._flowing is not None
        self.mode = "refuse"
        if self._server is not None:
            self._server.close()
            self._server = None
        for pair in list(self._connections):
            self._drop(pair, reset=True)
        self._flowing.set()

    async def _freeze(self) -> None:
        assert self._flowing is not None
        self.mode = "freeze"
        if self._server is None:
            await self._listen()
        self._flowing.clear()

    async def _shutdown(self) -> None:
        if self._server is not None:
            self._server.close()
            self._server = None
        for pair in list(self._connections):
            self._drop(pair, reset=True)
        for task in list(self._tasks):
            task.cancel()


def _reset(writer: asyncio.StreamWriter) -> None:
    """Close with an RST (SO_LINGER 0), as a host that refuses the connection does."""
    sock = writer.get_extra_info("socket")
    with contextlib.suppress(OSError, AttributeError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    with contextlib.suppress(Exception):
        writer.transport.abort()


def postgres_admin_url() -> str | None:
    """The admin URL of the PostgreSQL server the tests use (``WHEELCHAIR_NAV_TEST_POSTGRES``, else
    postgres@127.0.0.1:5432), if it answers now; else None."""
    import os

    url = os.environ.get("WHEELCHAIR_NAV_TEST_POSTGRES") or "postgresql://postgres@127.0.0.1:5432/postgres"
    try:
        import psycopg

        with psycopg.connect(url, connect_timeout=3):
            return url
    except Exception:
        return None


def wait_until(check: Any, timeout_s: float, every_s: float = 0.05) -> Any:
    """Call ``check`` until it returns something true (returned) or ``timeout_s`` passes (None)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        result = check()
        if result:
            return result
        time.sleep(every_s)
    return None
