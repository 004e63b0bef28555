"""Start ``wheelchair-nav chair-sim`` (a simulated ROS chair behind rosbridge) in a subprocess on loopback."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

SIM_NICENESS = 10


class ChairSimProcess:
    """chair-sim on a free loopback port; `events()` reads the JSON lines it logged (commands, stops)."""

    def __init__(self, log_path: Path, pose_of_base: tuple[float, float, float], *flags: str) -> None:
        self.log_path = log_path
        self.pose = pose_of_base
        self.flags = flags
        self.process: subprocess.Popen[str] | None = None
        self.port = 0

    @classmethod
    def for_centre_point(cls, log_path: Path, centre: tuple[float, float, float], eta: float,
                         *flags: str) -> ChairSimProcess:
        """chair-sim publishes base_link (the axle midpoint); the service's pose is η ahead of it."""
        x, y, theta = centre
        return cls(log_path, (x - eta * math.cos(theta), y - eta * math.sin(theta), theta), *flags)

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 15.0) -> ChairSimProcess:
        x, y, theta = self.pose
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "chair-sim", "--port", "0", "--x", repr(x), "--y", repr(y),
             "--theta", repr(theta), "--seed", "7", "--log", str(self.log_path), *self.flags],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
            # A real chair's bridge runs on the chair's own computer, not on the service's cores: here the
            # simulators yield to the service (five of them took a core's worth of the 2-core CI machine, and
            # the service's link watchdog saw poses come in up to 0.9 s late).
            preexec_fn=lambda: os.nice(SIM_NICENESS))
        assert self.process.stdout is not None
        deadline = time.monotonic() + timeout_s
        line = ""
        while time.monotonic() < deadline and "rosbridge v2 on" not in line:
            line = self.process.stdout.readline()
            if not line and self.process.poll() is not None:
                raise RuntimeError(f"chair-sim exited with {self.process.returncode}")
        self.port = int(line.strip().rsplit(":", 1)[1])
        return self

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=10)

    def events(self, kind: str | None = None) -> list[dict[str, Any]]:
        rows = [json.loads(line) for line in self.log_path.read_text().splitlines() if line.strip()]
        return [row for row in rows if kind is None or row["event"] == kind]

    def wheels_stopped_at(self, after: float, before: float = math.inf) -> float | None:
        """Wall time the wheels stood still (until `before`) after `after`: a zero command or the chair's own
        timeout."""
        stopped = None
        for row in self.events():
            if row["t"] < after or row["t"] >= before:
                continue
            if row["event"] == "timeout_stop":
                stopped = stopped or row["at"]  # the instant the base's own timeout stopped it
            elif row["event"] == "command" and row["v"] == 0 and row["omega"] == 0:
                stopped = stopped or row["t"]
            elif row["event"] == "command":
                stopped = None  # moving again
        return stopped
