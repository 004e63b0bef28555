"""Bridged chairs end to end on loopback: the real service and ``chair-sim`` (a simulated ROS chair behind
rosbridge v2) as separate processes, with the faults a real link brings. Several chairs run at once, each
on a floor of its own with its own chair-sim, so the cases share one trip's wall time."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from floorplans import FloorPlan
from floorplans.planning import plan_gains, plan_scene

from .chair_sim_process import ChairSimProcess
from .live_server import LiveServer
from .prometheus import sample

pytestmark = pytest.mark.live

CAREGIVER_KEY = "caregiver-key-for-bridge-tests"
VIEWER_KEY = "viewer-key-for-bridge-tests-0"
CAREGIVER = {"Authorization": f"Bearer {CAREGIVER_KEY}"}
VIEWER = {"Authorization": f"Bearer {VIEWER_KEY}"}
LINK_TIMEOUT_S = 0.5
CHAIR_TIMEOUT_S = 0.5  # chair-sim's own cmd_vel timeout, as ros2_control's

ROOM: dict[str, Any] = {
    "name": "bridge test room",
    "units": "m",
    "obstacles": [{"x": 4.0, "y": 3.25, "radius": 0.35, "label": "table"}],
    "walls": [
        {"x1": 0, "y1": 0, "x2": 8, "y2": 0, "thickness": 0.2, "label": "wall"},
        {"x1": 8, "y1": 0, "x2": 8, "y2": 6, "thickness": 0.2, "label": "wall"},
        {"x1": 8, "y1": 6, "x2": 0, "y2": 6, "thickness": 0.2, "label": "wall"},
        {"x1": 0, "y1": 6, "x2": 0, "y2": 0, "thickness": 0.2, "label": "wall"},
    ],
    "destinations": [{"name": "door", "x": 1.5, "y": 3.0}, {"name": "window", "x": 6.3, "y": 3.0}],
    # A slow chair (0.3 m/s): its trips outlast the link faults the simulators inject 5 s in.
    "chair": {"wheelbase": 0.56, "wheel_radius": 0.17, "eta": 0.28, "max_wheel_speed": 5.9,
              "comfort": {"cruise_speed": 0.3, "slow_speed": 0.2}},
    "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0},
}
PLAN = FloorPlan.model_validate(ROOM)
SCENE = plan_scene(PLAN, plan_gains(PLAN))
assert PLAN.chair is not None
ETA, R_W = PLAN.chair.eta, PLAN.chair.protective_radius
START = (1.5, 3.0, 0.0)


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    live = LiveServer(tmp_path / "bridge.db", {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_TELEMETRY_FLUSH_S": "0.1",
        "WHEELCHAIR_NAV_LINK_TIMEOUT_S": str(LINK_TIMEOUT_S),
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


def _bridged_chair(http: httpx.Client, sim: ChairSimProcess, name: str) -> int:
    """A floor of its own (a copy of the room) and a chair on it reached over `sim`."""
    plan = http.post("/floorplans", json={**ROOM, "name": f"room of {name}"}, headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    body = {"name": name, "floorplan_id": plan.json()["id"], "driver": "rosbridge", "bridge": {"url": sim.url},
            "pose": dict(zip(("x", "y", "theta"), START, strict=True))}
    created = http.post("/chairs", json=body, headers=CAREGIVER)
    assert created.status_code == 201, created.text
    assert created.json()["bridge"]["pose_topic"] == "/odom"  # the defaults filled in
    return created.json()["id"]


def _follow(http: httpx.Client, trip_ids: list[int], timeout_s: float = 120.0) -> list[dict[str, Any]]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        trips = [http.get(f"/trips/{trip_id}", headers=VIEWER).json() for trip_id in trip_ids]
        if all(t["status"] in ("succeeded", "failed", "cancelled", "interrupted") for t in trips):
            return trips
        time.sleep(0.3)
    raise AssertionError(f"trips still running after {timeout_s} s: {[t['status'] for t in trips]}")


def _drive_all(http: httpx.Client, chairs: dict[str, int], destination: str) -> dict[str, dict[str, Any]]:
    """Send every chair to `destination` at once; their trips once all have ended, by case name."""
    trip_ids = {}
    for name, chair in chairs.items():
        accepted = http.post("/navigate", json={"chair_id": chair, "destination": destination}, headers=CAREGIVER)
        assert accepted.status_code == 202, accepted.text
        trip_ids[name] = accepted.json()["trip_id"]
    return dict(zip(trip_ids, _follow(http, list(trip_ids.values())), strict=True))


def _start(sims: list[ChairSimProcess], tmp_path: Path, name: str, *flags: str) -> ChairSimProcess:
    sim = ChairSimProcess.for_centre_point(tmp_path / f"{name}.jsonl", START, ETA, *flags).start()
    sims.append(sim)
    return sim


def _least_clearance(http: httpx.Client, trip_id: int) -> tuple[float, int]:
    samples = http.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"]
    return min(SCENE.min_clearance(s["x"], s["y"], R_W) for s in samples), len(samples)


def test_bridged_trips_arrive_through_latency_drop_noise_and_slip(
        server: LiveServer, sims: list[ChairSimProcess], tmp_path: Path) -> None:
    cases = {
        "clean": (),
        "latency": ("--latency-ms", "100", "--jitter-ms", "30"),
        "drop": ("--drop", "0.05"),
        "noise": ("--odom-noise", "0.02", str(math.radians(1.0))),
        "slip": ("--slip", "0.1"),
    }
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        chairs = {name: _bridged_chair(http, _start(sims, tmp_path, name, *flags), name)
                  for name, flags in cases.items()}
        trips = _drive_all(http, chairs, "window")
        for name, trip in trips.items():
            assert trip["status"] == "succeeded", (name, trip["reason"])
            clearance, count = _least_clearance(http, trip["id"])
            assert clearance > 0, name  # at every logged pose
            stats = trip["tick_stats"]
            assert stats["samples_shed"] == 0 and count >= stats["ticks"] - 1, (name, stats, count)  # complete
            chair = http.get(f"/chairs/{chairs[name]}", headers=VIEWER).json()
            assert chair["status"] == "idle"
            assert chair["link"]["state"] == "connected", name
            window = PLAN.destination("window")
            assert math.hypot(chair["pose"]["x"] - window.x, chair["pose"]["y"] - window.y) < 0.3, name
        latency = http.get(f"/chairs/{chairs['latency']}", headers=VIEWER).json()["link"]
        clean = http.get(f"/chairs/{chairs['clean']}", headers=VIEWER).json()["link"]
        # The round trip is measured: 2 × 100 ms each way show, the clean link does not.
        assert latency["latency_ms"] is not None and latency["latency_ms"] > 150, latency
        assert clean["latency_ms"] is not None and clean["latency_ms"] < latency["latency_ms"], clean
    # The driver spoke rosbridge v2 with the protocol's field names.
    seen = {row["op"]: row["fields"] for sim in sims for row in sim.events("op_seen")}
    assert {"advertise", "subscribe", "publish"} <= set(seen), seen
    assert {"op", "topic", "type"} <= set(seen["advertise"]) and {"op", "topic", "msg"} <= set(seen["publish"])
    assert not [row for sim in sims for row in sim.events("protocol_error")]


def test_a_lost_link_stops_the_chair_and_fails_its_trip_with_the_reason(
        server: LiveServer, sims: list[ChairSimProcess], tmp_path: Path) -> None:
    # Each fault 2 s into the chair's motion, however long the set-up took (on a loaded machine the three
    # chairs' registration alone outlasted a fault counted from the simulator's start, and the trip
    # then ran after it).
    cases = {"cut": ("--disconnect-after", "2", "--down-for", "2", "--faults-from-motion"),
             "frozen": ("--freeze-after", "2", "--faults-from-motion"),
             "crash": ("--crash-after", "2", "--faults-from-motion")}
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        started = {name: _start(sims, tmp_path, name, *flags) for name, flags in cases.items()}
        chairs = {name: _bridged_chair(http, sim, name) for name, sim in started.items()}
        trips = _drive_all(http, chairs, "window")
        for name, trip in trips.items():
            assert trip["status"] == "failed", (name, trip)
            assert trip["reason"].startswith(f"lost contact with chair {chairs[name]}"), trip["reason"]
            chair = http.get(f"/chairs/{chairs[name]}", headers=VIEWER).json()
            assert chair["status"] == "stopped" and "lost contact" in chair["status_reason"]
            _, count = _least_clearance(http, trip["id"])
            assert count > 0  # the samples received up to then are kept
        assert "no pose for" in trips["frozen"]["reason"]
        metrics = http.get("/metrics", headers=VIEWER).text
        assert sample(metrics, "wheelchair_nav_link_losses_total") == 3
        assert http.get("/readyz", headers=VIEWER).status_code == 200  # one chair's link is not the service's health

        # The cut link comes back (reconnected in the background, with backoff): once a caregiver has
        # released the chair it drives again.
        chair = chairs["cut"]
        deadline = time.monotonic() + 30
        while True:
            link = http.get(f"/chairs/{chair}", headers=VIEWER).json()["link"]
            if link["state"] == "connected" and link["pose_age_s"] < LINK_TIMEOUT_S:  # poses flow again
                break
            assert time.monotonic() < deadline, f"the link did not come back: {link}"
            time.sleep(0.3)
        assert link["losses"] >= 1
        assert http.post(f"/chairs/{chair}/release", headers=CAREGIVER).status_code == 200
        again = http.post("/navigate", json={"chair_id": chair, "destination": "door"}, headers=CAREGIVER)
        assert again.status_code == 202, again.text
        [back] = _follow(http, [again.json()["trip_id"]])
        assert back["status"] == "succeeded", back["reason"]

    cut = started["cut"]
    commands = [row for row in cut.events("command") if row["v"] or row["omega"]]
    disconnect = cut.events("disconnect")[0]["t"]
    reconnected = min(row["t"] for row in cut.events("connected") if row["t"] > disconnect)
    # The chair's own timeout counts from the last command it received: one already in its socket's buffer
    # when the link was cut may be read just after the cut is logged (seen on a loaded machine).
    last = max(row["t"] for row in commands if row["t"] < reconnected)
    stopped = cut.wheels_stopped_at(last, before=reconnected)
    assert stopped is not None and stopped - last <= CHAIR_TIMEOUT_S + 0.01  # by the chair's own timeout

    frozen = started["frozen"]
    freeze = frozen.events("moving")[0]["t"] + 2.0
    halted = frozen.wheels_stopped_at(freeze)
    # The watchdog's zero command: within the link timeout of the last pose (judged a tick early, so that the
    # next tick would not be too late), plus the loopback.
    assert halted is not None and halted - freeze <= LINK_TIMEOUT_S + 0.03, halted - freeze
    zero = [row for row in frozen.events("command") if row["t"] >= freeze and row["v"] == 0 and row["omega"] == 0]
    assert zero, "the service sent zero velocity while the link was up"

    crashed = started["crash"]
    assert crashed.process is not None and crashed.process.wait(timeout=5) == 3


def test_the_chair_stops_by_its_own_timeout_when_the_service_dies(
        server: LiveServer, sims: list[ChairSimProcess], tmp_path: Path) -> None:
    sim = _start(sims, tmp_path, "orphan")
    with httpx.Client(base_url=server.url, timeout=10.0) as http:
        chair = _bridged_chair(http, sim, "orphan")
        accepted = http.post("/navigate", json={"chair_id": chair, "destination": "window"}, headers=CAREGIVER)
        assert accepted.status_code == 202, accepted.text
        deadline = time.monotonic() + 60
        while http.get(f"/trips/{accepted.json()['trip_id']}", headers=VIEWER).json()["status"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.2)
        time.sleep(2.0)  # driving
    server.kill()  # kill -9: no zero command is ever sent
    killed = time.time()
    time.sleep(CHAIR_TIMEOUT_S + 0.5)
    moving = [row for row in sim.events("command") if row["v"] or row["omega"]]
    assert moving, "the chair was driving"
    last = moving[-1]["t"]
    assert last <= killed
    stops = [row for row in sim.events("timeout_stop") if row["t"] >= last]
    assert stops and stops[0]["at"] - last <= CHAIR_TIMEOUT_S + 0.01, stops
