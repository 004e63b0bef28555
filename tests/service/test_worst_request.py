"""The worst requests the limits allow do not make other chairs' control ticks late.

The real server (``wheelchair-nav serve`` on a loopback port, TIME_SCALE 1, CONTROL_HZ 20) drives a few
simulated chairs down long lanes while one client sends the heaviest requests it can build: the largest floor
plan the limits accept in one body (10,000 labelled obstacles, 10,000 labelled walls and 1,000 destinations,
just under MAX_BODY_BYTES), read back whole, the plans listed, and a body past the limit. From ``/metrics`` and
the trips' own tick counts: the chairs really drove meanwhile (every chair ticked about 20 times a second of
the window, and the floor's control loop ticked about 20 times a second), and no tick was later than a
generous bound. A behaviour test with a generous bound on a shared machine, not a benchmark:
``benchmarks/load_realtime.py`` measures the same with 20 chairs.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from floorplans import limits
from tests.service.conftest import CAREGIVER, CAREGIVER_KEY, CHAIR_PROFILE, VIEWER_KEY
from tests.service.live_server import LiveServer
from tests.service.prometheus import samples

pytestmark = [pytest.mark.live, pytest.mark.timing]

CHAIRS = 4
CONTROL_HZ = 20.0
LANE_SPACING_M = 3.0
#: Long enough that every chair is still driving when the worst requests are done (0.85 m/s top speed).
LANE_M = 80.0
#: No control tick may start later than this after its time (the per-trip maximum, since the trip started).
LATENESS_BOUND_MS = 250.0
#: The chairs must have ticked at least this share of CHAIRS × CONTROL_HZ × the window (flushing lags a little).
TICK_SHARE = 0.75
MAX_BODY_BYTES = 5_000_000  # the default (test_hardening checks it)


def lanes_plan() -> dict[str, Any]:
    destinations = []
    for lane in range(CHAIRS):
        y = lane * LANE_SPACING_M
        destinations += [{"name": f"start-{lane}", "x": 0.0, "y": y}, {"name": f"end-{lane}", "x": LANE_M, "y": y}]
    return {
        "name": "lanes",
        "units": "m",
        "obstacles": [],
        "destinations": destinations,
        "chair": CHAIR_PROFILE,
        "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0},
    }


def largest_plan(name: str, body_bytes: int) -> bytes:
    """The largest plan the limits accept: every count at its limit, 200-character obstacle labels, and wall
    labels as long as the body limit leaves room for (the body is then just under ``body_bytes``)."""
    side = 100
    obstacles = [
        {
            "x": 4.0 * (k % side) + 2.0,
            "y": 4.0 * (k // side) + 2.0,
            "radius": 0.3,
            "label": f"{k:05d}" + "o" * (limits.MAX_LABEL - 5),
        }
        for k in range(limits.MAX_OBSTACLES)
    ]
    walls = [
        {
            "x1": 4.0 * (k % side) + 0.5,
            "y1": 4.0 * (k // side) + 0.5,
            "x2": 4.0 * (k % side) + 1.0,
            "y2": 4.0 * (k // side) + 0.5,
            "thickness": 0.05,
            "label": "",
        }
        for k in range(limits.MAX_WALLS)
    ]
    destinations = [
        {"name": f"d{k}", "x": 4.0 * (k % side) + 3.5, "y": 4.0 * (k // side) + 3.5}
        for k in range(limits.MAX_DESTINATIONS)
    ]
    plan = {
        "name": name,
        "units": "m",
        "obstacles": obstacles,
        "walls": walls,
        "destinations": destinations,
        "chair": CHAIR_PROFILE,
        "gains": {"alpha": 1.0, "beta": 0.01, "chi": 1.0},
    }
    room = body_bytes - 1_000 - len(json.dumps(plan))
    label = min(limits.MAX_LABEL, max(0, room // limits.MAX_WALLS))
    for k, wall in enumerate(walls):
        wall["label"] = (f"{k:05d}" + "w" * label)[:label]
    body = json.dumps(plan).encode()
    assert len(body) < body_bytes
    return body


def metrics(http: httpx.Client) -> dict[str, float]:
    """The samples of ``GET /metrics`` by line key; the text (the control process's and the service
    process's together) must also be one valid exposition."""
    text = http.get("/metrics").raise_for_status().text
    samples(text)
    values: dict[str, float] = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            name, value = line.rsplit(" ", 1)
            values[name] = float(value)
    return values


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    tmp = tmp_path_factory.mktemp("worst")
    live = LiveServer(
        tmp / "worst.db",
        {
            "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
            "WHEELCHAIR_NAV_TIME_SCALE": "1",
            "WHEELCHAIR_NAV_CONTROL_HZ": f"{CONTROL_HZ:g}",
            "WHEELCHAIR_NAV_PREFLIGHT_PROCESSES": "1",
            "WHEELCHAIR_NAV_MAX_BODY_BYTES": str(MAX_BODY_BYTES),
            "WHEELCHAIR_NAV_LOG_LEVEL": "warning",
        },
        tmp / "server.log",
    ).start()
    try:
        yield live
    finally:
        live.terminate()


def test_the_worst_requests_keep_the_other_chairs_ticks_on_time(server: LiveServer, tmp_path: Path) -> None:
    body = largest_plan("largest", MAX_BODY_BYTES)
    with httpx.Client(base_url=server.url, headers=CAREGIVER, timeout=120.0) as http:
        lanes = http.post("/floorplans", json=lanes_plan()).raise_for_status().json()
        trips = []
        for lane in range(CHAIRS):
            chair = http.post(
                "/chairs",
                json={
                    "name": f"lane-{lane}",
                    "floorplan_id": lanes["id"],
                    "pose": {"x": 0.0, "y": lane * LANE_SPACING_M, "theta": 0.0},
                },
            )
            trip = http.post(
                "/navigate", json={"chair_id": chair.raise_for_status().json()["id"], "destination": f"end-{lane}"}
            )
            trips.append(trip.raise_for_status().json()["trip_id"])
        deadline = time.monotonic() + 60
        while any(http.get(f"/trips/{t}").json()["status"] != "running" for t in trips):
            assert time.monotonic() < deadline, "the chairs did not all start driving"
            time.sleep(0.2)
        time.sleep(1.0)  # every trip's progress (and tick count) flushed at least once
        before = metrics(http)
        snapshot = time.monotonic()
        ticks_before = {t: http.get(f"/trips/{t}").json()["tick_stats"]["ticks"] for t in trips}
        began = time.monotonic()

        timings: dict[str, float] = {}

        def timed(kind: str, call: Any) -> httpx.Response:
            start = time.monotonic()
            response = call()
            timings[kind] = time.monotonic() - start
            assert response.status_code < 500, (kind, response.status_code, response.text[:300])
            return response

        stored = timed(
            "POST /floorplans (largest plan)",
            lambda: http.post("/floorplans", content=body, headers={"Content-Type": "application/json"}),
        )
        assert stored.status_code == 201, stored.text[:300]
        plan_id = stored.json()["id"]
        read = timed("GET /floorplans/{id} (largest)", lambda: http.get(f"/floorplans/{plan_id}"))
        assert read.status_code == 200 and len(read.json()["obstacles"]) == limits.MAX_OBSTACLES
        listed = timed("GET /floorplans", lambda: http.get("/floorplans"))
        assert [plan["obstacle_count"] for plan in listed.json()] == [0, limits.MAX_OBSTACLES]
        again = timed(
            "POST /floorplans (largest plan, new name)",
            lambda: http.post(
                "/floorplans",
                content=body.replace(b'"largest"', b'"largest 2"', 1),
                headers={"Content-Type": "application/json"},
            ),
        )
        assert again.status_code == 201, again.text[:300]
        too_long = timed(
            "POST 6 MB body (413)",
            lambda: http.post(
                "/floorplans", content=b" " * (MAX_BODY_BYTES + 1_000_000), headers={"Content-Type": "application/json"}
            ),
        )
        assert too_long.status_code == 413

        window = time.monotonic() - began
        time.sleep(1.0)  # the last ticks' counts flushed
        after = metrics(http)
        between = time.monotonic() - snapshot  # the two /metrics snapshots' distance
        ended = [http.get(f"/trips/{t}").json() for t in trips]

    report = f"window {window:.1f} s; " + "; ".join(f"{kind} {seconds:.2f} s" for kind, seconds in timings.items())
    # The chairs drove through the whole window (the trips are still running: the lanes are long).
    assert [trip["status"] for trip in ended] == ["running"] * CHAIRS, (report, ended)
    # Each chair ticked about CONTROL_HZ times a second of the window (its own count: one per chair per tick)...
    for trip in ended:
        ticked = trip["tick_stats"]["ticks"] - ticks_before[trip["id"]]
        assert ticked >= TICK_SHARE * CONTROL_HZ * window, (trip["id"], ticked, report)
    # ... and so did the floor's control loop (/metrics counts one tick per floor, whatever its chairs): about
    # CONTROL_HZ a second — at least over the requests, at most over the time between the two snapshots.
    floor_ticks = after["wheelchair_nav_ticks_total"] - before["wheelchair_nav_ticks_total"]
    assert TICK_SHARE * CONTROL_HZ * window <= floor_ticks <= CONTROL_HZ * between + 2, (floor_ticks, report)
    samples = after["wheelchair_nav_telemetry_samples_total"] - before["wheelchair_nav_telemetry_samples_total"]
    shed = after["wheelchair_nav_telemetry_samples_shed_total"] - before["wheelchair_nav_telemetry_samples_shed_total"]
    assert samples + shed >= TICK_SHARE * CHAIRS * CONTROL_HZ * window, (samples, shed, report)
    # No tick was late by more than the bound: none in the window past the histogram's 0.5 s bucket, and none
    # since the trips started past LATENESS_BOUND_MS (each trip's own maximum).
    bucket = 'wheelchair_nav_tick_lateness_seconds_bucket{{le="{}"}}'

    def past_half_a_second(values: dict[str, float]) -> float:
        return values[bucket.format("+Inf")] - values[bucket.format("0.5")]

    assert past_half_a_second(after) == past_half_a_second(before), report
    worst = max(trip["tick_stats"]["max_lateness_ms"] for trip in ended)
    assert worst <= LATENESS_BOUND_MS, (worst, report)
    print(f"{report}; floor ticks {floor_ticks:.0f}, latest tick {worst:.0f} ms late")
