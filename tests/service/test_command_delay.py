"""A floor's safety checks allow for how late its commands land (`FloorLoop.check_link`).

A command is computed from poses read at the start of a tick and sent once the whole floor has been ticked:
meanwhile the chair goes on with its previous command. The clean-clone CI run of 2026-12-21 left two chairs
nose to nose inside the pair margin because nothing allowed for that (see tests/planner/test_fleet_timing.py,
whose four-way crossing reproduces it). The floor measures each tick's read→send delay and gives the fleet
the bound for every chair on a trip (`Fleet.set_link`), on top of a bridged chair's own link round trip."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from floorplans import load_plan
from floorplans.planning import plan_chair
from planner import FleetSettings
from service.control.drivers.sim import SimulatedChair
from service.control.floor import DELAY_FLOOR_S, DELAY_HEADROOM, DELAY_WINDOW_S, ActiveTrip, FloorLoop
from service.planning import RouterCache

PLAN = load_plan("care_home")
GEOMETRY = plan_chair(PLAN)
assert GEOMETRY is not None
PERIOD_S = 0.05


class _LaggingLink(SimulatedChair):
    """A chair whose link reports a measured command→pose round trip."""

    def __init__(self, round_trip_s: float) -> None:
        super().__init__(GEOMETRY, (17.0, 3.0, 0.0))
        self.round_trip_s = round_trip_s

    def latency_bound_s(self) -> float:
        return self.round_trip_s


def _floor(time_scale: float) -> FloorLoop:
    runner = SimpleNamespace(routers=RouterCache(), control_dt=PERIOD_S * time_scale, period_s=PERIOD_S,
                             fleet_settings=FleetSettings(),
                             settings=SimpleNamespace(routing=True, time_scale=time_scale, link_timeout_s=0.5,
                                                      command_delay_check=True),
                             chairs_on_trips=set)
    return FloorLoop(runner, 1, "care-home", PLAN)  # type: ignore[arg-type]


def _on_trip(floor: FloorLoop, chair_id: int, driver: SimulatedChair) -> ActiveTrip:
    floor.place(chair_id, GEOMETRY, (17.0, 3.0 + 2.0 * chair_id, 0.0))
    trip = ActiveTrip(trip_id=chair_id, chair_id=chair_id, floorplan_id=1, driver=driver)
    floor.trips[chair_id] = trip
    return trip


def _lag(floor: FloorLoop, chair_id: int) -> float:
    """How late the fleet's checks of the chair allow its commands to land: link and command delay, chair s."""
    member = floor.fleet._members[chair_id]
    return member.lag_s + member.delay_s


@pytest.mark.parametrize("time_scale", [1.0, 10.0])
def test_every_chair_on_a_trip_is_checked_for_the_floors_read_to_send_delay_in_chair_seconds(
        time_scale: float) -> None:
    floor = _floor(time_scale)
    simulated = _on_trip(floor, 1, SimulatedChair(GEOMETRY, (17.0, 5.0, 0.0), time_scale=time_scale))
    bridged = _on_trip(floor, 2, _LaggingLink(round_trip_s=0.08))
    assert floor.check_link(simulated) is None and floor.check_link(bridged) is None
    assert _lag(floor, 1) == 0.0 and _lag(floor, 2) == pytest.approx(0.08)  # the link's own round trip

    assert floor._note_delay(0.004)  # a tick that took 4 ms from the pose reads to the last command
    for trip in (simulated, bridged):
        floor.check_link(trip)
    expected = (0.004 * DELAY_HEADROOM + DELAY_FLOOR_S) * time_scale
    assert _lag(floor, 1) == pytest.approx(expected)
    assert _lag(floor, 2) == pytest.approx(0.08 + expected)
    # The delay widens only the distances to other chairs: the chair's own arcs stay one period long (it
    # holds each command one period from when it lands), so a lone chair's trip keeps its pre-flight's time.
    assert floor.fleet._members[1].lag_s == 0.0
    assert not floor._note_delay(0.001)  # a quicker tick does not lower the bound at once


def test_the_bound_is_at_most_one_period_and_comes_down_once_a_slow_tick_leaves_the_window() -> None:
    # However late a tick sends, a chair has gone on for at most one period since its pose was read: it
    # holds each command for one period, then stands.
    floor = _floor(10.0)
    trip = _on_trip(floor, 1, SimulatedChair(GEOMETRY, (17.0, 5.0, 0.0), time_scale=10.0))
    assert floor._note_delay(0.9)  # a tick that routed a new trip for 0.9 s
    floor.check_link(trip)
    assert _lag(floor, 1) == pytest.approx(PERIOD_S * 10.0)
    for _ in range(round(DELAY_WINDOW_S / PERIOD_S)):
        floor._note_delay(0.003)
    floor._relax_delay()  # at the next health check
    floor.check_link(trip)
    assert _lag(floor, 1) == pytest.approx((0.003 * DELAY_HEADROOM + DELAY_FLOOR_S) * 10.0)


def test_the_fleets_clock_counts_a_long_gap_between_ticks_as_two_periods() -> None:
    # A starved control loop ticked far apart: each simulated chair moved one period per command and stood the
    # rest, while the fleet judged stalls and traffic waits on the clock ("no progress for 10.6 s (a local
    # minimum)" near a chair's start, with three CPU-bound processes beside the service on two cores).
    floor = _floor(10.0)
    clock = [100.0]
    floor._clock = lambda: clock[0]
    period = floor.control_plane.control_dt
    assert floor.fleet_now() == 100.0
    clock[0] += period
    assert floor.fleet_now() == pytest.approx(100.0 + period)  # ticks on time: the chair clock
    clock[0] += 40 * period
    assert floor.fleet_now() == pytest.approx(100.0 + 3 * period)  # one gap of 40 periods counts as two
    clock[0] += period
    assert floor.fleet_now(clock[0]) == pytest.approx(100.0 + 4 * period)
    assert floor.now() == pytest.approx(100.0 + 42 * period)  # telemetry's clock is the chair clock
