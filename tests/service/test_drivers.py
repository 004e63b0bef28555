"""The simulated chair: exact arcs, real time × scale, commands that expire."""

from __future__ import annotations

import asyncio

import pytest

from planner import ChairGeometry, advance_pose
from service.control.drivers.sim import SimulatedChair

GEOMETRY = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.30, max_wheel_speed=5.0)


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_pose_follows_the_exact_arc_scaled_in_time() -> None:
    clock = FakeClock()
    chair = SimulatedChair(GEOMETRY, (1.0, 2.0, 0.3), time_scale=4.0, clock=clock)

    async def scenario() -> None:
        await chair.command_wheel_speeds(2.0, 1.0, hold_s=10.0)
        clock.now += 0.5  # 2 chair seconds
        assert await chair.pose() == pytest.approx(advance_pose(GEOMETRY, (1.0, 2.0, 0.3), 2.0, 1.0, 2.0))

    asyncio.run(scenario())


def test_a_command_holds_only_for_its_hold_time() -> None:
    clock = FakeClock()
    chair = SimulatedChair(GEOMETRY, (0.0, 0.0, 0.0), clock=clock)

    async def scenario() -> None:
        await chair.command_wheel_speeds(3.0, 3.0, hold_s=0.05)
        clock.now += 1.0  # the next command never came
        expected = advance_pose(GEOMETRY, (0.0, 0.0, 0.0), 3.0, 3.0, 0.05)
        assert await chair.pose() == pytest.approx(expected)
        assert chair.wheel_speeds == (0.0, 0.0)

    asyncio.run(scenario())


def test_stop_halts_immediately() -> None:
    clock = FakeClock()
    chair = SimulatedChair(GEOMETRY, (0.0, 0.0, 0.0), clock=clock)

    async def scenario() -> None:
        await chair.command_wheel_speeds(3.0, 2.0, hold_s=5.0)
        clock.now += 0.2
        stopped_at = await chair.stop()
        clock.now += 1.0
        assert await chair.pose() == stopped_at
        assert (await chair.health()).ok

    asyncio.run(scenario())


def test_a_slow_link_slows_the_chair_and_a_too_slow_one_is_refused_with_the_figures() -> None:
    from service.control.drivers.base import BLIND_TRAVEL_M, link_limits

    # A fast link: no cap (one command at top speed carries the chair less than the blind-travel budget).
    assert link_limits(0.01, 0.05, 1.0, 0.17, 0.5) == (None, None)
    # 300 ms: one command may act for 0.35 s, so the chair goes at most BLIND_TRAVEL_M in that time.
    cap, refused = link_limits(0.3, 0.05, 1.0, 0.17, 0.5)
    assert refused is None and cap is not None
    assert cap * 0.17 * (0.05 + 0.3) == pytest.approx(BLIND_TRAVEL_M)
    # Past the link timeout a pose is too old by the time it is acted on.
    cap, refused = link_limits(0.62, 0.05, 1.0, 0.17, 0.5)
    assert cap is None and refused is not None and "620 ms" in refused and "500 ms" in refused
