"""No single connection may hold the API: oversized heads are refused before they are read, slow and idle
connections are timed out, and an emergency stop stays fast while a flood of oversized heads runs.

The real server (``wheelchair-nav serve``) on a loopback port with short timeouts; raw sockets play the
misbehaving clients. Every loop here is bounded in count and time.
"""

from __future__ import annotations

import re
import socket
import statistics
import threading
import time
from collections.abc import Iterator

import httpx
import pytest
from fastapi.testclient import TestClient

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY, corridor_plan
from .live_server import LiveServer

pytestmark = pytest.mark.live

HEADER_TIMEOUT_S = 1.0
BODY_TIMEOUT_S = 1.5


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    folder = tmp_path_factory.mktemp("guard")
    live = LiveServer(folder / "guard.db", {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_HEADER_TIMEOUT_S": str(HEADER_TIMEOUT_S),
        "WHEELCHAIR_NAV_BODY_TIMEOUT_S": str(BODY_TIMEOUT_S),
    }, folder / "server.log").start()
    yield live
    live.kill()


def _connect(server: LiveServer) -> socket.socket:
    raw = socket.create_connection(("127.0.0.1", server.port), timeout=10.0)
    raw.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return raw


def _answer(raw: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection (or 10 s pass)."""
    received = b""
    raw.settimeout(10.0)
    try:
        while chunk := raw.recv(65536):
            received += chunk
    except (ConnectionResetError, TimeoutError):
        pass
    return received


def _status(answer: bytes) -> int:
    assert answer.startswith(b"HTTP/1.1 "), answer[:200]
    return int(answer.split(b" ", 2)[1])


def _send_ignoring_reset(raw: socket.socket, data: bytes) -> int:
    """Send ``data`` in pieces until the server closes; returns the bytes it took."""
    sent = 0
    try:
        for start in range(0, len(data), 65536):
            raw.sendall(data[start:start + 65536])
            sent += min(65536, len(data) - start)
    except (BrokenPipeError, ConnectionResetError):
        pass
    return sent


def test_a_huge_header_is_431_before_it_is_read(server: LiveServer) -> None:
    huge = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Junk: " + b"a" * 50_000_000 + b"\r\n\r\n"
    with _connect(server) as raw:
        sent = _send_ignoring_reset(raw, huge)
        answer = _answer(raw)
    assert _status(answer) == 431, answer[:300]
    assert sent < len(huge), "the server read all 50 MB"


def test_a_hundred_thousand_headers_are_431(server: LiveServer) -> None:
    many = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n" + b"X-A: b\r\n" * 100_000 + b"\r\n"
    with _connect(server) as raw:
        _send_ignoring_reset(raw, many)
        assert _status(_answer(raw)) == 431


def test_too_many_small_headers_within_the_size_limit_are_431(server: LiveServer) -> None:
    many = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n" + b"X-A: b\r\n" * 150 + b"\r\n"
    with _connect(server) as raw:
        raw.sendall(many)
        answer = _answer(raw)
    assert _status(answer) == 431 and b"header fields" in answer


def test_a_huge_url_is_414(server: LiveServer) -> None:
    with _connect(server) as raw:
        _send_ignoring_reset(raw, b"GET /healthz?q=" + b"x" * 100_000 + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        assert _status(_answer(raw)) == 414


def test_an_ordinary_request_and_keep_alive_still_work(server: LiveServer) -> None:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        for _ in range(3):
            assert http.get("/healthz", headers={"X-Padding": "p" * 8000}).status_code == 200
        plan = http.post("/floorplans", json=corridor_plan(name="Guarded"), headers=CAREGIVER)
        assert plan.status_code == 201, plan.text


@pytest.mark.parametrize("opening", [b"", b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: "],
                         ids=["idle", "slow-head"])
def test_an_idle_or_slow_head_is_timed_out(server: LiveServer, opening: bytes) -> None:
    with _connect(server) as raw:
        started = time.monotonic()
        raw.sendall(opening)
        answer = _answer(raw)
        waited = time.monotonic() - started
    assert _status(answer) == 408, answer
    assert HEADER_TIMEOUT_S * 0.8 < waited < HEADER_TIMEOUT_S + 5.0


def test_a_slow_body_is_timed_out(server: LiveServer) -> None:
    head = (b"POST /floorplans HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
            b"Authorization: " + CAREGIVER["Authorization"].encode() + b"\r\nContent-Length: 1000\r\n\r\n")
    with _connect(server) as raw:
        started = time.monotonic()
        raw.sendall(head + b'{"name": ')
        answer = _answer(raw)
        waited = time.monotonic() - started
    assert _status(answer) == 408, answer
    assert BODY_TIMEOUT_S * 0.8 < waited < BODY_TIMEOUT_S + 5.0


def test_an_emergency_stop_stays_fast_during_a_flood_of_oversized_heads(server: LiveServer) -> None:
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        plan = http.post("/floorplans", json=corridor_plan(name="Flooded"), headers=CAREGIVER).json()
        chair = http.post("/chairs", json={"name": "flooded", "floorplan_id": plan["id"],
                                           "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER).json()
        flood_until = time.monotonic() + 20.0
        stop_flood = threading.Event()
        flooded = [0]

        def flood() -> None:
            oversized = b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Junk: " + b"a" * 2_000_000 + b"\r\n\r\n"
            while not stop_flood.is_set() and time.monotonic() < flood_until:
                try:
                    with _connect(server) as raw:
                        _send_ignoring_reset(raw, oversized)
                        _answer(raw)
                        flooded[0] += 1
                except OSError:
                    pass

        flooders = [threading.Thread(target=flood, daemon=True) for _ in range(6)]
        for thread in flooders:
            thread.start()
        try:
            time.sleep(0.5)
            latencies = []
            for _ in range(20):
                started = time.monotonic()
                response = http.post(f"/chairs/{chair['id']}/stop", headers=CAREGIVER)
                latencies.append(time.monotonic() - started)
                assert response.status_code == 200, response.text
                assert http.get("/readyz", headers=VIEWER).status_code == 200
        finally:
            stop_flood.set()
            for thread in flooders:
                thread.join(timeout=15.0)
    p99 = statistics.quantiles(latencies, n=100)[98]
    print(f"stop latency during the flood: p50 {statistics.median(latencies) * 1000:.0f} ms, "
          f"p99 {p99 * 1000:.0f} ms, max {max(latencies) * 1000:.0f} ms; {flooded[0]} oversized heads refused")
    assert flooded[0] > 0
    # Before the guard one such upload held a stop 9.2 s; the bound is generous for a loaded 2-core machine.
    assert p99 < 2.0, latencies




def test_a_405_allows_every_method_of_the_path(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for template, operations in paths.items():
        concrete = re.sub(r"\{[^/]+\}", "1", template)
        response = client.request("TRACE", concrete, headers=CAREGIVER)
        assert response.status_code == 405, (template, response.status_code)
        allowed = {method.strip() for method in response.headers["allow"].split(",")}
        expected = {method.upper() for method in operations} | ({"HEAD"} if "get" in operations else set())
        assert allowed == expected, template


def test_the_http_layers_answers_are_documented_on_every_operation(client: TestClient) -> None:
    for template, operations in client.get("/openapi.json").json()["paths"].items():
        for method, operation in operations.items():
            assert {"400", "408", "413", "414", "431"} <= set(operation["responses"]), (method, template)
