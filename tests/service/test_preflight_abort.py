"""Cancelling a trip, or stopping its chair, during a long pre-flight on the default worker processes:
the trip ends cancelled at once, and the pre-flight stops in its worker (its cancel slot comes back, the worker
goes idle) long before it would have finished.

The pre-flight is made long the way tests/service/test_preflight_budget.py makes it: the care home's entrance
hall to bedroom 1 (the corridor's far end) at a fine control period (here 1 kHz at TIME_SCALE 1: tens of
thousands of fleet ticks, many seconds of a worker's time). The module first times that pre-flight left
alone, the yardstick the abandoned ones are held to.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from floorplans import load_plan
from service.control.preflight import CANCEL_SLOTS, PreflightPool
from service.settings import Settings
from tests.service.conftest import CAREGIVER, make_settings, wait_for_trip

pytestmark = pytest.mark.live

CARE_HOME = load_plan("care_home")
ENTRANCE = {"x": 16.5, "y": 1.6, "theta": math.pi / 2}
#: After a cancel, the worker must be idle within this (the pre-flight polls its flag every few ticks).
ABANDON_WITHIN_S = 2.0
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def _workers_cpu(pool: PreflightPool) -> float:
    executor = pool._executor
    assert executor is not None and executor._processes, "no pre-flight worker processes"
    return sum(_cpu_s(pid) for pid in list(executor._processes))


def _wait(condition: Callable[[], bool], timeout_s: float, what: str) -> float:
    began = time.monotonic()
    while not condition():
        if time.monotonic() - began > timeout_s:
            raise AssertionError(f"{what}: not within {timeout_s} s")
        time.sleep(0.05)
    return time.monotonic() - began


def _idle(pool: PreflightPool, window_s: float = 0.5, most_s: float = 0.1) -> bool:
    """Whether the workers together used at most ``most_s`` CPU seconds over ``window_s``."""
    before = _workers_cpu(pool)
    time.sleep(window_s)
    return _workers_cpu(pool) - before <= most_s


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, PreflightPool, dict[str, Any]]]:
    default_workers = Settings.model_fields["preflight_processes"].default_factory()  # type: ignore[misc]
    assert default_workers >= 1
    settings = make_settings(
        tmp_path_factory.mktemp("abort") / "abort.db",
        preflight_processes=default_workers,
        time_scale=1.0,
        control_hz=1000.0,
    )
    from service.app import create_app

    with TestClient(create_app(settings)) as client:
        pool: PreflightPool = client.app.state.control_plane.preflights  # type: ignore[attr-defined]
        assert pool.processes == default_workers
        plan = client.post("/floorplans", json=CARE_HOME.to_dict(), headers=CAREGIVER).json()
        chair = client.post(
            "/chairs", json={"name": "abort", "floorplan_id": plan["id"], "pose": ENTRANCE}, headers=CAREGIVER
        ).json()
        # The workers have loaded the planner (each warms its kernels when it starts) and sit idle.
        _wait(
            lambda: pool._executor is not None and len(pool._executor._processes) == default_workers,
            60.0,
            "the pre-flight workers started",
        )
        _wait(lambda: _idle(pool), 90.0, "the pre-flight workers warmed up")
        # The yardstick: the same pre-flight left alone keeps a worker busy this long (to the end, or to its
        # budget); its trip, once running, is cancelled at once.
        trip_id = _navigate(client, chair)
        _wait(lambda: pool.free_slots < CANCEL_SLOTS, 10.0, "the pre-flight was submitted")
        full_s = _wait(lambda: pool.free_slots == CANCEL_SLOTS, 120.0, "the pre-flight ended")
        client.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)
        wait_for_trip(client, trip_id, {"cancelled", "failed", "succeeded"}, timeout_s=10.0)
        yield client, pool, {**chair, "full_s": full_s}


def _navigate(client: TestClient, chair: dict[str, Any]) -> int:
    trip = client.post("/navigate", json={"chair_id": chair["id"], "destination": "bedroom 1"}, headers=CAREGIVER)
    assert trip.status_code == 202, trip.text
    return trip.json()["trip_id"]


@pytest.mark.parametrize("how", ["cancel", "stop"])
def test_cancel_or_stop_abandons_a_running_preflight_in_its_worker(
    service: tuple[TestClient, PreflightPool, dict[str, Any]], how: str
) -> None:
    client, pool, chair = service
    full_s = chair["full_s"]
    client.post(f"/chairs/{chair['id']}/release", headers=CAREGIVER)  # stopped by an earlier case: idle again
    before = _workers_cpu(pool)
    trip_id = _navigate(client, chair)
    # The pre-flight is running in a worker: a slot is taken and the workers burn CPU for it.
    _wait(lambda: pool.free_slots < CANCEL_SLOTS, 10.0, "the pre-flight was submitted")
    _wait(lambda: _workers_cpu(pool) - before >= min(1.0, full_s / 5), 60.0, "the pre-flight ran a while")
    assert client.get(f"/trips/{trip_id}", headers=CAREGIVER).json()["status"] == "queued"

    began = time.monotonic()
    if how == "cancel":
        answer = client.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)
        assert answer.status_code == 200 and answer.json()["status"] == "cancelled", answer.text
    else:
        answer = client.post(f"/chairs/{chair['id']}/stop", json={"reason": "test stop"}, headers=CAREGIVER)
        assert answer.status_code == 200 and answer.json()["status"] == "stopped", answer.text
    ended = wait_for_trip(client, trip_id, {"cancelled", "failed", "succeeded"}, timeout_s=5.0)
    answered_s = time.monotonic() - began
    assert ended["status"] == "cancelled", ended
    assert answered_s < 2.0, answered_s

    # The worker abandons it within a few ticks: the slot comes back and the workers go idle.
    _wait(lambda: pool.free_slots == CANCEL_SLOTS, ABANDON_WITHIN_S, "the cancel slot came back")
    abandoned_s = time.monotonic() - began
    assert _idle(pool), "a worker still computes the abandoned pre-flight"
    assert abandoned_s < full_s / 3, (abandoned_s, full_s)
