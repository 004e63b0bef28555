"""A webhook receiver for the tests (and benchmarks/load_events.py): an HTTP server on 127.0.0.1 that keeps every
request and answers with the statuses it is told to (one per request, then 200)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass(frozen=True)
class Request:
    path: str
    headers: dict[str, str]
    body: bytes
    status: int  # what the receiver answered
    at: float


class Receiver:
    def __init__(self, answers: list[int] | None = None, answer: Callable[[int], int] | None = None,
                 delay_s: float = 0.0, check: Callable[[bytes, dict[str, str]], object] | None = None) -> None:
        """``check``: called with each request's body and headers as it comes (a signature checked on receipt,
        as a receiver does); the requests it raises for are counted in ``refused``."""
        self.answers = list(answers or [])
        self.answer = answer  # status for the n-th request (from 0), when given
        self.delay_s = delay_s
        self.check = check
        self.refused = 0
        self.requests: list[Request] = []
        self._lock = threading.Lock()
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers.get("content-length") or 0))
                headers = {k.lower(): v for k, v in self.headers.items()}
                refused = 0
                if receiver.check is not None:
                    try:
                        receiver.check(body, headers)
                    except Exception:
                        refused = 1
                with receiver._lock:
                    receiver.refused += refused
                    index = len(receiver.requests)
                    if receiver.answer is not None:
                        status = receiver.answer(index)
                    else:
                        status = receiver.answers.pop(0) if receiver.answers else 200
                    receiver.requests.append(Request(self.path, headers, body, status, time.monotonic()))
                if receiver.delay_s:
                    time.sleep(receiver.delay_s)
                self.send_response(status)
                self.send_header("content-length", "0")
                self.end_headers()

            def log_message(self, *_: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/hooks/wheelchairs"
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    def __enter__(self) -> Receiver:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.server.shutdown()
        self.server.server_close()

    def taken(self) -> list[Request]:
        """The requests answered 2xx."""
        with self._lock:
            return [r for r in self.requests if 200 <= r.status < 300]

    def wait_for(self, what: str, check: Callable[[list[Request]], Any], timeout_s: float = 20.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                got = check(list(self.requests))
            if got:
                return got
            assert time.monotonic() < deadline, f"timed out waiting for {what}: {len(self.requests)} requests"
            time.sleep(0.05)
