"""The pre-flight's ETA with the fleet: the other chairs on trips are simulated with it, ranked as the
live runner ranks them — every chair already moving set off earlier, so it has the right of way over the new
trip where they meet (the new chair once ranked first in the simulation and was never seen waiting)."""

from __future__ import annotations

import math
from typing import Any

from floorplans import parse_plan
from floorplans.planning import plan_chair
from planner import FleetSettings
from service.control.preflight import PreflightInput, run_preflight

# Two rooms 14 m × 8 m joined by one door (1.5 m clear, at x = 7 about y = 4): two chairs cannot pass in it.
_WALL = {"thickness": 0.2, "label": "outer wall"}
DOOR_PLAN = parse_plan(
    {
        "name": "Two rooms",
        "units": "m",
        "walls": [
            {"x1": 0, "y1": 0, "x2": 14, "y2": 0, **_WALL},
            {"x1": 14, "y1": 0, "x2": 14, "y2": 8, **_WALL},
            {"x1": 14, "y1": 8, "x2": 0, "y2": 8, **_WALL},
            {"x1": 0, "y1": 8, "x2": 0, "y2": 0, **_WALL},
            {"x1": 7, "y1": 0, "x2": 7, "y2": 3.2, "thickness": 0.12, "label": "middle wall"},
            {"x1": 7, "y1": 4.8, "x2": 7, "y2": 8, "thickness": 0.12, "label": "middle wall"},
        ],
        "destinations": [{"name": "West room", "x": 2.0, "y": 4.0}, {"name": "East room", "x": 12.0, "y": 4.0}],
        "chair": {"wheelbase": 0.56, "wheel_radius": 0.17, "eta": 0.28, "max_wheel_speed": 5.9},
    }
)
CHAIR = plan_chair(DOOR_PLAN)
assert CHAIR is not None


def _job(**changes: Any) -> PreflightInput:
    # The new trip: from 2.5 m west of the door to the east room.
    values: dict[str, Any] = dict(
        plan=DOOR_PLAN,
        geometry=CHAIR,
        start=(4.5, 4.0, 0.0),
        goal=(12.0, 4.0),
        heading=None,
        parked=(),
        movers=(),
        dt=0.05,
        settings=FleetSettings(),
        routing=True,
    )
    values.update(changes)
    return PreflightInput(**values)


def test_the_eta_waits_for_a_moving_chair_that_has_the_door_first() -> None:
    solo = run_preflight(_job())
    assert solo.run.arrived, solo.run.reason
    assert solo.eta_s == solo.run.time_s  # alone, the ETA is the solo run
    # A chair already on its way west, 3 m east of the same door: both reach the door together, and the moving
    # chair, which set off first, goes through first. The new chair waits before the door for it.
    mover = (CHAIR, (10.0, 4.2, math.pi), (2.0, 4.0), None, False)
    crowded = run_preflight(_job(movers=(mover,)))
    assert crowded.run.arrived and crowded.run.time_s == solo.run.time_s  # the solo verdict is the same
    # The mover needs about 10 s to clear the door and its buffer; an ETA that ranked the new chair first
    # would be the solo time (the mover waiting instead).
    assert crowded.eta_s > solo.eta_s + 8.0, (solo.eta_s, crowded.eta_s)
    # A moving chair whose way stays in the far corner of the west room, behind the new chair, changes nothing.
    elsewhere = (CHAIR, (1.0, 7.0, -math.pi / 2), (1.0, 1.0), None, False)
    assert run_preflight(_job(movers=(elsewhere,))).eta_s == solo.eta_s


def test_a_routine_trip_goes_before_a_moving_ad_hoc_chair_and_after_a_moving_routine() -> None:
    # Live, routines have the right of way over ad-hoc trips whenever they set off: the ETA run ranks so too.
    solo = run_preflight(_job(routine=True))
    ad_hoc = (CHAIR, (10.0, 4.2, math.pi), (2.0, 4.0), None, False)
    first = run_preflight(_job(routine=True, movers=(ad_hoc,)))
    assert first.eta_s < solo.eta_s + 3.0, (solo.eta_s, first.eta_s)  # the ad-hoc chair waits for it
    routine = (CHAIR, (10.0, 4.2, math.pi), (2.0, 4.0), None, True)
    after = run_preflight(_job(routine=True, movers=(routine,)))
    assert after.eta_s > solo.eta_s + 8.0, (solo.eta_s, after.eta_s)  # the routine that set off first goes first
