"""Start the real service (``wheelchair-nav serve``) in a subprocess on a free loopback port."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class LiveServer:
    def __init__(self, database: Path, env: dict[str, str], log_path: Path) -> None:
        self.database = database
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "WHEELCHAIR_NAV_DATABASE_URL": f"sqlite:///{database}",
            "WHEELCHAIR_NAV_ACCESS_LOG": "false",
            "WHEELCHAIR_NAV_BRIDGE_HOSTS": "127.0.0.1",  # network tests talk only to loopback
            **env,
        }
        self.log_path = log_path
        self.process: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 120.0) -> LiveServer:
        log = self.log_path.open("ab")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--host", "127.0.0.1", "--port", str(self.port)],
            env=self.env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"server exited with {self.process.returncode}: {self.log_path.read_text()}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.kill()
        raise RuntimeError(f"server did not answer within {timeout_s} s: {self.log_path.read_text()}")

    @property
    def control_pid(self) -> int:
        """The process that drives the chairs and holds the floor leases: the newest control plane process the
        log names (the default), else the service process itself (``CONTROL_PLANE=thread``)."""
        started = re.findall(r"control plane process \S+ started \(pid (\d+)\)", self.log_path.read_text())
        assert self.process is not None
        return int(started[-1]) if started else self.process.pid

    def kill(self) -> None:
        """SIGKILL: the process gets no chance to clean up, like a power cut of the service host."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=10)

    def terminate(self, timeout_s: float = 15.0) -> bool:
        """SIGTERM and wait; True when the service shut down cleanly.

        uvicorn re-raises the signal after its graceful shutdown, so the exit status is -SIGTERM; the
        log line tells whether the application's shutdown (stopping chairs, last batch) completed.
        """
        assert self.process is not None
        self.process.send_signal(signal.SIGTERM)
        try:
            code = self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        return code in (0, -signal.SIGTERM) and "Application shutdown complete" in self.log_path.read_text()


def wait_for(what: str, check: Callable[[], Any], timeout_s: float = 30.0, every_s: float = 0.1) -> Any:
    """Call ``check`` every ``every_s`` until it returns something true (returned); fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        result = check()
        if result:
            return result
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(every_s)
