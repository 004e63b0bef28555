"""``make run`` (python -m service.tools.demo) says what it prepares, step by step, and prints the address only once
the service answers."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from service.tools import demo

from .live_server import free_port

pytestmark = pytest.mark.live


def test_the_banner_waits_for_the_service(capsys: pytest.CaptureFixture[str]) -> None:
    asked: list[float] = []

    def ready(url: str) -> bool:
        asked.append(time.monotonic())
        return len(asked) >= 3  # the third look finds it answering

    announcement = demo.Announcement(["banner line"], time.monotonic())
    thread = demo.announce_when_ready("http://127.0.0.1:1", announcement, ready)
    time.sleep(demo.READY_POLL_S / 2)
    assert "banner line" not in capsys.readouterr().out  # not before the service answers
    thread.join(timeout=5)
    out = capsys.readouterr().out
    assert len(asked) == 3
    assert "ready after" in out and "banner line" in out
    announcement()  # uvicorn's "running" line after the poll: printed once only
    assert capsys.readouterr().out == ""


def test_the_banner_comes_with_uvicorns_running_line(capsys: pytest.CaptureFixture[str]) -> None:
    announcement = demo.Announcement(["banner line"], time.monotonic())
    hook = demo.AnnounceWhenServing(announcement)
    starting = logging.LogRecord("uvicorn.error", logging.INFO, __file__, 1, "Waiting for application startup.",
                                 None, None)
    assert hook.filter(starting) and capsys.readouterr().out == ""
    running = logging.LogRecord("uvicorn.error", logging.INFO, __file__, 1, "Uvicorn running on %s://%s:%d",
                                ("http", "127.0.0.1", 8000), None)
    assert hook.filter(running)
    assert "banner line" in capsys.readouterr().out


@pytest.mark.skipif(demo.DEMO_PLAN not in __import__("floorplans").sample_plan_names(), reason="no care home")
def test_make_run_says_what_it_prepares_and_the_address_comes_last(tmp_path: Path) -> None:
    port = free_port()
    env = {key: value for key, value in os.environ.items() if not key.startswith("WHEELCHAIR_NAV_")}
    env.update(
        WHEELCHAIR_NAV_DATABASE_URL=f"sqlite:///{tmp_path / 'demo.db'}",
        WHEELCHAIR_NAV_PORT=str(port),
        WHEELCHAIR_NAV_ACCESS_LOG="false",
    )
    log_path = tmp_path / "demo.log"
    with log_path.open("wb") as log:
        process = subprocess.Popen([sys.executable, "-m", "service.tools.demo"], env=env, stdout=log,
                                   stderr=subprocess.STDOUT, cwd=tmp_path)
    address = f"wheelchair-nav demo at http://localhost:{port}"
    try:
        deadline = time.monotonic() + 60
        while address not in log_path.read_text():
            assert process.poll() is None, log_path.read_text()
            assert time.monotonic() < deadline, log_path.read_text()
            time.sleep(0.1)
        output = log_path.read_text()
        assert httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=5).status_code == 200
        steps = ["getting ready", "caregiver key", "1/3 database", "2/3 planner", "planner ready in", "3/3 service",
                 "Application startup complete", "ready after", address, "Uvicorn running on"]
        at = [output.index(step) for step in steps]
        assert at == sorted(at), output
        assert "caregiver key" in output[output.index(address):]  # again with the address, for the examples
        # The address is not printed before the service answers (uvicorn's own line names 127.0.0.1).
        assert f"localhost:{port}" not in output[: output.index("ready after")], output
    finally:
        process.kill()
        process.wait(timeout=10)
