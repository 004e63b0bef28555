"""``python -m service.tools.demo`` (make run): preloads the care home and two chairs, prints keys, serves."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from floorplans import sample_plan_names
from service.tools.demo import DEMO_CHAIRS, DEMO_PLAN, preload

from .conftest import make_settings
from .live_server import free_port

pytestmark = pytest.mark.live

needs_care_home = pytest.mark.skipif(
    DEMO_PLAN not in sample_plan_names(), reason="the care-home sample plan is not shipped yet"
)


@needs_care_home
def test_preload_is_idempotent(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "demo.db")
    first = preload(settings)
    assert preload(settings) == first
    assert len(first[1]) == len(DEMO_CHAIRS)


@needs_care_home
def test_demo_prints_keys_and_serves(tmp_path: Path) -> None:
    port = free_port()
    env = {key: value for key, value in os.environ.items() if not key.startswith("WHEELCHAIR_NAV_")}
    env.update(
        WHEELCHAIR_NAV_DATABASE_URL=f"sqlite:///{tmp_path / 'demo.db'}",
        WHEELCHAIR_NAV_PORT=str(port),
        WHEELCHAIR_NAV_ACCESS_LOG="false",
    )
    log_path = tmp_path / "demo.log"
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            [sys.executable, "-m", "service.tools.demo"],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=tmp_path,
        )
    try:
        deadline = time.monotonic() + 30
        while "caregiver key" not in log_path.read_text() or "Uvicorn running" not in log_path.read_text():
            assert process.poll() is None, log_path.read_text()
            assert time.monotonic() < deadline, log_path.read_text()
            time.sleep(0.1)
        output = log_path.read_text()
        assert f"http://localhost:{port}" in output
        caregiver = re.search(r"caregiver key\s+(\S+)", output).group(1)  # type: ignore[union-attr]
        viewer = re.search(r"viewer key\s+(\S+)", output).group(1)  # type: ignore[union-attr]
        url = f"http://127.0.0.1:{port}"
        chairs = httpx.get(f"{url}/chairs", headers={"Authorization": f"Bearer {viewer}"}, timeout=5).json()
        assert [chair["name"] for chair in chairs] == list(DEMO_CHAIRS)
        assert all(chair["status"] == "idle" for chair in chairs)
        refused = httpx.post(f"{url}/chairs/1/stop", headers={"Authorization": f"Bearer {viewer}"}, timeout=5)
        assert refused.status_code == 403
        plans = httpx.get(f"{url}/floorplans", headers={"Authorization": f"Bearer {caregiver}"}, timeout=5).json()
        assert len(plans) == 1
    finally:
        process.kill()
        process.wait(timeout=10)
