"""The control plane's database writer on its own: urgent work first, a cancelled caller does not take the
writer down, passing failures are retried, telemetry is shed (and counted) when it cannot keep up."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest
from sqlalchemy.exc import OperationalError

from service.control.metrics import ControlPlaneMetrics
from service.control.writer import DatabaseWriter, is_transient


def test_a_caller_cancelled_while_its_work_runs_leaves_the_writer_working() -> None:
    started, release = threading.Event(), threading.Event()

    def slow() -> str:
        started.set()
        release.wait(5)
        return "slow"

    writer = DatabaseWriter(ControlPlaneMetrics(), lambda samples, progress: None)

    async def scenario() -> str:
        task = asyncio.create_task(writer.call(slow))
        await asyncio.to_thread(started.wait, 5)
        task.cancel()  # the trip was halted while its write ran
        with pytest.raises(asyncio.CancelledError):
            await task
        release.set()
        return await asyncio.wait_for(writer.call(lambda: "next"), 5)

    try:
        assert asyncio.run(scenario()) == "next"
    finally:
        writer.close(2)


def test_passing_failures_are_retried_and_reported_meanwhile() -> None:
    metrics = ControlPlaneMetrics()
    writer = DatabaseWriter(metrics, lambda samples, progress: None)
    attempts = []

    def flaky() -> str:
        attempts.append(time.monotonic())
        if len(attempts) < 3:
            raise OperationalError("INSERT", {}, Exception("database or disk is full"))
        return "written"

    try:
        assert asyncio.run(writer.call(flaky)) == "written"
        assert len(attempts) == 3 and metrics.value("wheelchair_nav_db_write_failures_total") == 2
        assert writer.healthy
    finally:
        writer.close(2)
    assert is_transient(OperationalError("x", {}, Exception("database is locked")))
    assert not is_transient(OperationalError("x", {}, Exception("no such table: trips")))


def test_telemetry_beyond_the_limit_is_shed_oldest_first_and_counted() -> None:
    metrics = ControlPlaneMetrics()
    gate = threading.Event()
    written: list[dict[int, list]] = []

    def write_batch(samples: dict[int, list], progress: list) -> None:
        gate.wait(5)
        written.append(samples)

    writer = DatabaseWriter(metrics, write_batch, max_pending_samples=100)
    try:
        writer.submit_telemetry({1: list(range(10))}, [])  # taken by the (blocked) writer at once
        time.sleep(0.1)
        writer.submit_telemetry({1: list(range(10, 160))}, [])  # 150 more wait: 50 are shed
        assert metrics.value("wheelchair_nav_telemetry_samples_shed_total") == 50 and writer.shed_for(1) == 50
        rows, _ = writer.take_trip(1)
        assert rows == list(range(60, 160))  # the newest kept
    finally:
        gate.set()
        writer.close(2)


def test_work_a_chair_waits_on_goes_ahead_of_the_other_urgent_work_and_is_timed() -> None:
    # Issue 10: in a burst of routines, a departure's write (mark running) must not wait behind the trips being
    # loaded; among themselves, both kinds keep the order they were asked in.
    started, release = threading.Event(), threading.Event()
    order: list[str] = []

    def blocker() -> None:
        started.set()
        release.wait(5)

    metrics = ControlPlaneMetrics()
    writer = DatabaseWriter(metrics, lambda samples, progress: None)

    async def scenario() -> None:
        first = asyncio.create_task(writer.call(blocker))
        await asyncio.to_thread(started.wait, 5)
        calls = [writer.call(order.append, "load 1"), writer.call(order.append, "load 2"),
                 writer.call(order.append, "depart 1", first=True), writer.call(order.append, "depart 2", first=True)]
        tasks = [asyncio.create_task(call) for call in calls]
        await asyncio.sleep(0.05)  # all four queued behind the blocker
        release.set()
        await asyncio.wait_for(asyncio.gather(first, *tasks), 5)

    try:
        asyncio.run(scenario())
    finally:
        writer.close(2)
    assert order == ["depart 1", "depart 2", "load 1", "load 2"]
    assert metrics.value("wheelchair_nav_writer_call_wait_seconds_count") == 5
    assert metrics.value("wheelchair_nav_writer_call_seconds_count") == 5
    assert metrics.value("wheelchair_nav_writer_call_wait_seconds_sum") >= 4 * 0.04  # four waited on the blocker
