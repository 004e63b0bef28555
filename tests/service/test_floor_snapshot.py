"""What a trip's pre-flight is told of the other chairs on its floor (`FloorLoop.snapshot`), in particular of
chairs whose routine trips were fired ahead and wait, ready, for their own departure: until they leave they
stand where they are. Before, they were left out of the snapshot altogether (neither parked nor moving), so
a pre-flight could plan through a chair that would still be standing there."""

from __future__ import annotations

import time
from types import SimpleNamespace

from floorplans import load_plan
from floorplans.planning import plan_chair
from planner import FleetSettings
from service.control.floor import ActiveTrip, FloorLoop
from service.planning import RouterCache

PLAN = load_plan("care_home")
GEOMETRY = plan_chair(PLAN)
assert GEOMETRY is not None


def _floor(on_trips: set[int]) -> FloorLoop:
    # Only what FloorLoop reads of its runner: the routers, the control period, the fleet's settings.
    runner = SimpleNamespace(routers=RouterCache(), control_dt=0.05, period_s=0.05, fleet_settings=FleetSettings(),
                             settings=SimpleNamespace(routing=True, time_scale=1.0),
                             chairs_on_trips=lambda: set(on_trips))
    return FloorLoop(runner, 1, "care-home", PLAN)  # type: ignore[arg-type]


def _waiting(floor: FloorLoop, chair_id: int, pose: tuple[float, float, float], goal: tuple[float, float],
             leaves_at: float) -> None:
    floor.place(chair_id, GEOMETRY, pose)
    trip = ActiveTrip(trip_id=100 + chair_id, chair_id=chair_id, floorplan_id=1, goal=goal, heading=None,
                      routine=True, pose=pose)
    floor.departing[chair_id] = (trip, leaves_at)


def test_a_chair_waiting_to_leave_after_this_one_is_parked_where_it_stands_and_one_leaving_first_moves() -> None:
    floor = _floor(on_trips={1, 2, 3, 4})
    floor.place(1, GEOMETRY, (17.0, 3.0, 0.0))  # the chair whose pre-flight this is
    now = time.time()
    _waiting(floor, 2, (20.0, 3.0, 0.0), (12.0, 6.0), leaves_at=now + 60.0)  # leaves a minute after it
    _waiting(floor, 3, (22.0, 3.0, 0.0), (16.5, 11.0), leaves_at=now + 5.0)  # leaves before it
    floor.place(4, GEOMETRY, (24.0, 3.0, 0.0))  # on a trip not yet pre-flighted: leaving, not known when

    snapshot = floor.snapshot(1, departs_at=now + 10.0)

    parked = [pose[:2] for _, pose in snapshot.parked]
    movers = [(pose[:2], goal) for _, pose, goal, _, _ in snapshot.movers]
    assert (20.0, 3.0) in parked  # still there when chair 1 passes
    assert movers == [((22.0, 3.0), (16.5, 11.0))]  # on its way by then
    assert (16.5, 11.0) in parked  # and its spot taken by the time chair 1 gets anywhere near it
    assert (22.0, 3.0) not in parked and (24.0, 3.0) not in parked
    assert (12.0, 6.0) not in parked  # chair 2 gets to its spot after chair 1 has passed


def test_a_trip_leaving_now_sees_every_chair_that_waits_for_a_later_departure_as_parked() -> None:
    floor = _floor(on_trips={1, 2})
    floor.place(1, GEOMETRY, (17.0, 3.0, 0.0))
    _waiting(floor, 2, (20.0, 3.0, 0.0), (12.0, 6.0), leaves_at=time.time() + 30.0)
    snapshot = floor.snapshot(1)
    assert [pose[:2] for _, pose in snapshot.parked] == [(20.0, 3.0)]
    assert snapshot.movers == ()
    floor.departing.clear()  # it has left its wait: a trip not yet driving, as before — left out
    assert floor.snapshot(1).parked == () and floor.snapshot(1).movers == ()
