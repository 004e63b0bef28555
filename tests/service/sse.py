"""A Server-Sent Events reader for the tests: reads ``GET /events`` on a thread and keeps what arrives."""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any

import httpx


@dataclass(frozen=True)
class Received:
    event: str
    id: str | None
    data: Any
    at: float  # time.monotonic() when its blank line arrived


class EventReader:
    """``GET {url}/events`` with ``headers``, parsed as the SSE wire format (fields up to a blank line)."""

    def __init__(self, url: str, headers: dict[str, str]) -> None:
        self.url = url
        self.headers = headers
        self.status: int | None = None
        self.response_headers: dict[str, str] = {}
        self.events: list[Received] = []
        self.comments = 0
        self.ended = threading.Event()
        self._stop = threading.Event()
        self._opened = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._client = httpx.Client(timeout=httpx.Timeout(5.0, read=20.0))
        self._socket: socket.socket | None = None

    def __enter__(self) -> EventReader:
        self._thread.start()
        assert self._opened.wait(15.0), "the stream did not answer"
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        if self._socket is not None:
            # The connection goes: the reading thread's wait for the next line ends at once (closing the client
            # from this thread would not wake it), and the server sees the client leave.
            with contextlib.suppress(OSError):
                self._socket.shutdown(socket.SHUT_RDWR)
        self._thread.join(10.0)
        assert not self._thread.is_alive(), "the reader did not stop"

    def _read(self) -> None:
        try:
            with self._client.stream("GET", f"{self.url}/events", headers=self.headers) as response:
                self.status = response.status_code
                self._socket = response.extensions["network_stream"].get_extra_info("socket")
                self.response_headers = dict(response.headers)
                self._opened.set()
                fields: dict[str, str] = {}
                for line in response.iter_lines():
                    if self._stop.is_set():
                        return
                    if line == "":
                        if "event" in fields or "data" in fields:
                            data = json.loads(fields["data"]) if "data" in fields else None
                            self.events.append(Received(fields.get("event", "message"), fields.get("id"), data,
                                                        time.monotonic()))
                        fields = {}
                    elif line.startswith(":"):
                        self.comments += 1
                    else:
                        name, _, value = line.partition(":")
                        fields[name] = value[1:] if value.startswith(" ") else value
        except (httpx.HTTPError, RuntimeError, OSError):
            pass  # closed by __exit__, or by the server
        finally:
            self._opened.set()
            self.ended.set()
            self._client.close()

    def wait_for(self, what: str, match: Any, timeout_s: float = 15.0) -> Received:
        """The first event received for which ``match(event)`` is true; fails after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for event in list(self.events):
                if match(event):
                    return event
            time.sleep(0.02)
        raise AssertionError(f"no {what} within {timeout_s} s; got {[(e.event, e.id) for e in self.events]}")

    def of(self, event_type: str) -> list[Received]:
        return [event for event in self.events if event.event == event_type]
