"""A bridged chair keeps its comfort limits: the real service drives chair-sim on loopback, and the ride is
measured from chair-sim's own integrated state (``--log-motion``), per control period.

What the chair does is what counts, not what its odometry seems to say: speeds worked out tick by tick from
the trip's telemetry (poses of varying age, 50 Hz odometry throttled to one a tick) read 14 m/s² on a trip
whose chair never went past 0.53 m/s². chair-sim's state is exact, so the figures here are the chair's own.
A speed profile stepped by the period plus the link's round trip (the safety check's horizon) instead of the
period alone drives the README's chair from the park to the lounge at 4.7 m/s² (0 → 0.24 m/s in one tick,
limit 0.5) and turns it at 11 rad/s² (limit 1.0), while simulated chairs, whose round trip is nil, keep their
limits; this test fails on it.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from floorplans import load_plan
from floorplans.planning import plan_chair
from planner import ChairGeometry, ComfortLimits
from service.tools.chair_sim import Ride, ride

from .chair_sim_process import ChairSimProcess
from .live_server import LiveServer
from .test_bridge_live import CAREGIVER, CAREGIVER_KEY, PLAN, ROOM, START, VIEWER, VIEWER_KEY, _follow

pytestmark = [pytest.mark.live, pytest.mark.timing]

PERIOD_S = 0.05  # the service's control period (20 Hz)
# The chair's ride may exceed a limit by this share: its commands land a few ms off a period after the last
# (the tick's own work, both processes' schedulers, chair-sim niced on a shared machine), so one period's speed
# step may fall in a little less than a period — 45.7 ms after 51.9 ms read 0.543 m/s² against 0.5. Up to 10 ms
# early pass.
TOLERANCE = 1.2
# The commands themselves, one after the other, keep the limits to rounding.
STEP_TOLERANCE = 1.01
CARE_HOME = load_plan("care_home")
# The README's walkthrough: chair-sim's base_link in the chair park, the chair's centre point η ahead of it.
PARK_BASE = (25.0, 1.08, -1.5708)
PARK = {"x": 25.0, "y": 0.8, "theta": -1.5708}


def _chair(plan: Any) -> tuple[ChairGeometry, ComfortLimits]:
    chair = plan_chair(plan)
    assert chair is not None and chair.comfort is not None
    return chair, chair.comfort


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    live = LiveServer(tmp_path / "comfort.db", {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_TELEMETRY_FLUSH_S": "0.1",
    }, tmp_path / "server.log")
    live.start()
    yield live
    live.kill()


@pytest.fixture
def sims() -> Iterator[list[ChairSimProcess]]:
    started: list[ChairSimProcess] = []
    yield started
    for sim in started:
        sim.kill()


def _register(http: httpx.Client, plan: dict[str, Any], name: str, sim: ChairSimProcess,
              pose: dict[str, float]) -> int:
    """A floor of its own (a copy of `plan`) and a bridged chair on it, reached over `sim`."""
    created = http.post("/floorplans", json={**plan, "name": f"{plan['name']} of {name}"}, headers=CAREGIVER)
    assert created.status_code == 201, created.text
    chair = http.post("/chairs", json={"name": name, "floorplan_id": created.json()["id"], "driver": "rosbridge",
                                       "bridge": {"url": sim.url}, "pose": pose}, headers=CAREGIVER)
    assert chair.status_code == 201, chair.text
    return chair.json()["id"]


def _before_approach(events: list[dict[str, Any]], eta: float, reach: float) -> list[dict[str, Any]]:
    """The log up to where the chair's centre point first came within `reach` of where it stopped."""
    motion = [row for row in events if row["event"] == "motion"]
    last = motion[-1]
    end = (last["x"] + eta * math.cos(last["theta"]), last["y"] + eta * math.sin(last["theta"]))
    for k, row in enumerate(motion):
        if math.hypot(row["x"] + eta * math.cos(row["theta"]) - end[0],
                      row["y"] + eta * math.sin(row["theta"]) - end[1]) <= reach:
            return motion[:k]
    return motion


def _steps(events: list[dict[str, Any]], chair: ChairGeometry, limits: ComfortLimits) -> list[str]:
    """The commands, in the order chair-sim applied them, whose centre-point speed changed by more than one
    period of the limits allows (each held until the next, as a base holds its twist)."""
    found = []
    previous = 0.0
    for row in events:
        if row["event"] != "command":
            continue
        v = 0.5 * chair.wheel_radius * (row["v_right"] + row["v_left"])
        omega = chair.wheel_radius * (row["v_right"] - row["v_left"]) / chair.wheelbase
        speed = math.hypot(v, chair.eta * omega)
        change = (speed - previous) / PERIOD_S
        if change > limits.max_accel * STEP_TOLERANCE or -change > limits.max_decel * STEP_TOLERANCE:
            found.append(f"{previous:.3f} → {speed:.3f} m/s at {row['t']:.3f}")
        previous = speed
    return found


def _within(measured: Ride, limits: ComfortLimits, *, yaw_accel: bool = True) -> list[str]:
    """The limits `measured` breaks (beyond TOLERANCE), each with its figure."""
    checks = {"acceleration": (measured.max_accel, limits.max_accel),
              "deceleration": (measured.max_decel, limits.max_decel),
              "yaw rate": (measured.max_yaw_rate, limits.max_yaw_rate),
              "speed": (measured.max_speed, limits.cruise_speed)}
    if yaw_accel:
        checks["yaw acceleration"] = (measured.max_yaw_accel, limits.max_yaw_accel)
    return [f"{what} {value:.3f} > {limit:g}" for what, (value, limit) in checks.items() if value > limit * TOLERANCE]


def test_a_bridged_chair_keeps_its_comfort_limits_per_control_period(
        server: LiveServer, sims: list[ChairSimProcess], tmp_path: Path) -> None:
    care_chair, care_limits = _chair(CARE_HOME)
    room_chair, room_limits = _chair(PLAN)
    park = ChairSimProcess(tmp_path / "park.jsonl", PARK_BASE, "--log-motion").start()
    sims.append(park)
    room = ChairSimProcess.for_centre_point(tmp_path / "room.jsonl", START, room_chair.eta, "--log-motion").start()
    sims.append(room)
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        chairs = {"park": _register(http, CARE_HOME.to_dict(), "rosie", park, PARK),
                  "room": _register(http, ROOM, "robin", room, dict(zip(("x", "y", "theta"), START, strict=True)))}
        trips = {}
        for name, destination in (("park", "lounge"), ("room", "window")):
            accepted = http.post("/navigate", json={"chair_id": chairs[name], "destination": destination},
                                 headers=CAREGIVER)
            assert accepted.status_code == 202, accepted.text
            trips[name] = accepted.json()["trip_id"]
        ended = dict(zip(trips, _follow(http, list(trips.values())), strict=True))
        for name, trip in ended.items():
            assert trip["status"] == "succeeded", (name, trip["reason"])
            link = http.get(f"/chairs/{chairs[name]}", headers=VIEWER).json()["link"]
            assert link["latency_ms"] is not None  # a round trip was measured and allowed for
    # What the service sent: every command's speed within one period's change of the one before.
    assert _steps(park.events("command"), care_chair, care_limits) == []
    assert _steps(room.events("command"), room_chair, room_limits) == []
    # What the chair did. The room's trip has no heading to turn to: every limit, the whole way.
    room_ride = ride(room.events(), room_chair.eta, PERIOD_S)
    assert room_ride.max_speed > 0.9 * room_limits.cruise_speed, room_ride  # it did get going
    assert _within(room_ride, room_limits) == [], room_ride
    # The lounge: the turn in place out of the park, the drive at cruise speed through the corridor and the
    # lounge door. Its spot has a heading: on the final approach (planner.approach) the fleet aims its target at
    # where the turn to that heading ends (Fleet._aim_turn), and LbCS easing its turn onto it may bend the way
    # faster than the yaw-acceleration limit — the linear limits hold to the end, the yaw acceleration is
    # checked up to there.
    events = park.events()
    park_ride = ride(events, care_chair.eta, PERIOD_S)
    assert park_ride.max_speed > 0.9 * care_limits.cruise_speed, park_ride
    assert _within(park_ride, care_limits, yaw_accel=False) == [], park_ride
    approach = 2.0 * care_chair.eta + care_chair.protective_radius  # where the fleet re-aims for the heading
    before = ride(_before_approach(events, care_chair.eta, approach), care_chair.eta, PERIOD_S)
    assert before.max_yaw_accel <= care_limits.max_yaw_accel * TOLERANCE, before

