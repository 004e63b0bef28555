"""Bounded work: a pre-flight has a wall-clock budget, and an abandoned one stops in its worker."""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

import pytest
from fastapi.testclient import TestClient

from floorplans import load_plan
from floorplans.planning import plan_chair
from planner import FleetSettings, Status
from service.control.preflight import CANCEL_SLOTS, PreflightInput, PreflightPool, run_preflight
from service.planning import RouterCache
from tests.service.conftest import CAREGIVER, make_settings, wait_for_trip

CARE_HOME = load_plan("care_home")
CHAIR = plan_chair(CARE_HOME)
assert CHAIR is not None
# Entrance hall to bedroom 6: a long trip (the corridor), a few seconds of pre-flight at 100 Hz.
LONG_TRIP = dict(start=(16.5, 1.6, math.pi / 2), goal=CARE_HOME.destination("bedroom 6").spot_poses()[0][:2])


def _job(**changes: Any) -> PreflightInput:
    values: dict[str, Any] = dict(plan=CARE_HOME, geometry=CHAIR, heading=None, parked=(), movers=(), dt=0.01,
                                  settings=FleetSettings(), routing=True, **LONG_TRIP)
    values.update(changes)
    return PreflightInput(**values)


def test_a_preflight_past_its_budget_ends_timeout_with_the_reason() -> None:
    verdict = run_preflight(_job(budget_s=0.0))
    assert verdict.run.status is Status.TIMEOUT
    assert "budget of 0 s" in verdict.run.reason and "104 obstacles" in verdict.run.reason
    assert run_preflight(_job(dt=0.05)).run.arrived  # the same trip with time to finish arrives


@pytest.mark.timing  # a cancelled run's end against a whole run's wall time, both on this machine
def test_a_cancelled_preflight_stops_in_its_worker() -> None:
    pool = PreflightPool(0, RouterCache(), budget_s=600.0)
    run_preflight(_job(dt=0.05))  # compile and route once, so the timing below is the simulation's

    async def scenario() -> tuple[float, float]:
        began = time.monotonic()
        task = asyncio.ensure_future(pool.run(_job()))
        await asyncio.sleep(0.3)  # it is running in the worker now
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        cancelled_at = time.monotonic()
        while pool.free_slots < CANCEL_SLOTS:  # the slot comes back once the job really ended
            await asyncio.sleep(0.01)
        return cancelled_at - began, time.monotonic() - cancelled_at

    try:
        _, ended_after = asyncio.run(scenario())
    finally:
        pool.close()
    full = time.monotonic()
    run_preflight(_job())
    full = time.monotonic() - full
    # The whole pre-flight takes `full` seconds; the abandoned one ended long before it would have.
    assert ended_after < full / 2, (ended_after, full)


def test_a_preflight_past_its_memory_budget_is_rejected_with_the_reason_and_the_worker_lives_on() -> None:
    # A worker process caps a job's memory (RLIMIT_DATA) at what it holds plus the job's budget; a 1 kB budget
    # (plus 20 kB per element of the plan: 3 MB) cannot hold the recorded run of a long trip at 1 kHz.
    pool = PreflightPool(1, RouterCache(), budget_s=600.0, memory_mb=0.001)

    async def scenario() -> None:
        refused = await pool.run(_job(dt=0.001))
        assert refused.run.status is Status.REJECTED, refused.run
        assert "the pre-flight (a plan of 104 obstacles" in refused.run.reason
        assert "ran past its memory budget of 3 MB" in refused.run.reason, refused.run.reason  # 1 kB + 141 × 20 kB
        assert not math.isfinite(refused.eta_s)
        # The same worker process, its cap lifted, runs the same job within a roomy budget.
        workers = set(pool._executor._processes)  # type: ignore[union-attr]
        pool.memory_mb = 512.0
        assert (await pool.run(_job(dt=0.001))).run.arrived
        assert set(pool._executor._processes) == workers  # type: ignore[union-attr]

    try:
        asyncio.run(scenario())
    finally:
        pool.close()


def test_past_its_cancel_slots_a_preflight_waits_for_one_and_can_still_be_abandoned() -> None:
    # Once a job beyond the slots ran without a cancel flag: cancelling its trip left it busy to the end.
    pool = PreflightPool(0, RouterCache(), budget_s=600.0, slots=1)
    run_preflight(_job(dt=0.05))

    async def scenario() -> None:
        short = await asyncio.gather(*(pool.run(_job(dt=0.05)) for _ in range(3)))
        assert all(verdict.run.arrived for verdict in short)  # each waited for the slot in turn
        assert pool.free_slots == 1
        # Long enough (about 2.5 s) to be still running when looked at: the default job now takes ~0.4 s.
        first = asyncio.ensure_future(pool.run(_job(dt=0.001)))
        second = asyncio.ensure_future(pool.run(_job(dt=0.001)))
        await asyncio.sleep(0.3)
        assert pool.free_slots == 0 and len(pool._slot_waiters) == 1  # the second waits; it has not started
        began = time.monotonic()
        for task in (second, first):
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
        while pool.free_slots < 1:  # the first job stops in its worker; the second never ran
            await asyncio.sleep(0.01)
        stopped_after = time.monotonic() - began
        full = time.monotonic()
        await pool.run(_job(dt=0.001))
        assert stopped_after < (time.monotonic() - full) / 2, stopped_after
        assert pool.free_slots == 1 and not any(not w.done() for w in pool._slot_waiters)

    try:
        asyncio.run(scenario())
    finally:
        pool.close()


def test_a_trip_whose_preflight_runs_out_of_budget_fails_and_says_why(tmp_path: Any,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from service.app import create_app
    from service.control import preflight

    monkeypatch.setattr(preflight, "BUDGET_PER_ELEMENT_S", 0.0)  # the base budget alone: a microsecond
    settings = make_settings(tmp_path / "budget.db", preflight_budget_s=1e-6)
    with TestClient(create_app(settings)) as client:
        plan = client.post("/floorplans", json=CARE_HOME.to_dict(), headers=CAREGIVER).json()
        chair = client.post("/chairs", json={"name": "c", "floorplan_id": plan["id"],
                                             "pose": {"x": 16.5, "y": 1.6, "theta": math.pi / 2}},
                            headers=CAREGIVER).json()
        trip = client.post("/navigate", json={"chair_id": chair["id"], "destination": "bedroom 6"},
                           headers=CAREGIVER).json()
        ended = wait_for_trip(client, trip["trip_id"], {"failed", "succeeded"})
    assert ended["status"] == "failed"
    assert ended["reason"].startswith("pre-flight timeout:") and "budget" in ended["reason"]
    assert ended["preflight"]["status"] == "timeout"


_POOL_THEN_SLEEP = """
import sys, time
from service.planning import RouterCache
from service.control.preflight import PreflightPool, _noop
pool = PreflightPool(1, RouterCache())
print(pool._pool().submit(_noop).result(), flush=True)
time.sleep(600)
"""


def test_pre_flight_workers_end_when_the_service_is_killed() -> None:
    # Once, every service killed with -9 (a test, a crash) left its pre-flight workers waiting for ever, a
    # few hundred MB each: dozens of them filled the machine's memory.
    import os
    import signal
    import subprocess
    import sys

    service = subprocess.Popen([sys.executable, "-c", _POOL_THEN_SLEEP], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(service.stdout.readline())
        os.kill(worker, 0)  # alive
        service.send_signal(signal.SIGKILL)
        service.wait(timeout=10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.kill(worker, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)
        os.kill(worker, signal.SIGKILL)
        raise AssertionError("the worker outlived its service")
    finally:
        if service.poll() is None:
            service.kill()
