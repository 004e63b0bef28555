"""Trip reports: ``GET /trips/{id}/report.svg`` and ``.png``, drawn by the planner's plot_run from telemetry."""

from __future__ import annotations

import datetime as dt
import re
import sys
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from planner.plot import NO_TELEMETRY
from service.reports.render import PATH_GID
from service.settings import Settings

from .conftest import (
    CAREGIVER,
    CHAIR_PROFILE,
    TEST_CONTROL_HZ,
    TEST_TIME_SCALE,
    VIEWER,
    insert_trip,
    navigate,
    run_sql,
    wait_for_trip,
)

SVG = "{http://www.w3.org/2000/svg}"
FINAL = {"succeeded", "failed", "cancelled", "interrupted"}


@pytest.fixture
def finished_trip(client: TestClient, chair: dict[str, Any]) -> dict[str, Any]:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    trip = wait_for_trip(client, trip_id, FINAL)
    assert trip["status"] == "succeeded", trip
    return trip


def path_vertices(svg_text: str) -> np.ndarray:
    """The (x, y) vertices of the line in the SVG group ``trip-path`` (matplotlib writes 'M x y L x y ...')."""
    root = ET.fromstring(svg_text)
    groups = [g for g in root.iter(f"{SVG}g") if g.get("id") == PATH_GID]
    assert len(groups) == 1, f"expected one <g id={PATH_GID!r}>, found {len(groups)}"
    paths = list(groups[0].iter(f"{SVG}path"))
    assert len(paths) == 1
    d = paths[0].get("d") or ""
    assert set(re.findall(r"[A-Za-z]", d)) <= {"M", "L"}, d[:200]
    numbers = [float(n) for n in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", d)]
    return np.array(numbers).reshape(-1, 2)


def test_svg_report_draws_the_trip_path_from_its_telemetry(client: TestClient, finished_trip: dict[str, Any]) -> None:
    trip_id = finished_trip["id"]
    response = client.get(f"/trips/{trip_id}/report.svg", headers=VIEWER)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/svg+xml"
    assert f'filename="trip-{trip_id}-report.svg"' in response.headers["content-disposition"]
    # Text is drawn as glyph paths; matplotlib keeps each string as a comment next to it.
    assert f"<!-- Trip {trip_id}: chair-1 to Dining room — succeeded -->" in response.text

    samples = client.get(f"/trips/{trip_id}/telemetry", headers=VIEWER).json()["samples"]
    assert len(samples) > 10
    vertices = path_vertices(response.text)
    assert len(vertices) == len(samples)  # every sample, none simplified away
    # On the floor panel, SVG coordinates are an axis-aligned affine map of (x, y): fit it, check every point.
    xs = np.array([s["x"] for s in samples])
    ys = np.array([s["y"] for s in samples])
    for data, drawn in ((xs, vertices[:, 0]), (ys, vertices[:, 1])):
        slope, offset = np.polyfit(data, drawn, 1)
        assert abs(slope) > 1.0  # pixels per metre
        assert np.max(np.abs(slope * data + offset - drawn)) < 0.05  # matplotlib rounds to 6 digits
    # y grows upwards on the floor, downwards in SVG.
    assert np.polyfit(ys, vertices[:, 1], 1)[0] < 0 or np.ptp(ys) < 1e-9

    again = client.get(f"/trips/{trip_id}/report.svg", headers=CAREGIVER)
    assert again.status_code == 200 and again.content == response.content  # finished trips are cached


def test_png_report(client: TestClient, finished_trip: dict[str, Any]) -> None:
    response = client.get(f"/trips/{finished_trip['id']}/report.png", headers=VIEWER)
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/png"
    assert response.content.startswith(b"\x89PNG\r\n\x1a\n")
    width, height = (int.from_bytes(response.content[offset : offset + 4], "big") for offset in (16, 20))
    assert (width, height) == (1210, 935)  # planner.plot: 11 x 8.5 in at 110 dpi


def test_report_of_a_trip_without_telemetry(client: TestClient, chair: dict[str, Any]) -> None:
    # The pre-flight cannot pass the wall of disks: the trip fails before the chair moves.
    trip_id = navigate(client, chair["id"], destination="Garden")["trip_id"]
    trip = wait_for_trip(client, trip_id, FINAL)
    assert trip["status"] == "failed", trip
    response = client.get(f"/trips/{trip_id}/report.svg", headers=VIEWER)
    assert response.status_code == 200, response.text
    assert f"<!-- Trip {trip_id}: chair-1 to Garden — failed -->" in response.text
    assert f'id="{PATH_GID}"' not in response.text


def svg_text(svg: str) -> str:
    """Every string in a report, one line after another (matplotlib keeps each line of text as a comment)."""
    return " ".join(" ".join(line.split()) for line in re.findall(r"<!--(.*?)-->", svg, re.S))


def test_failed_trip_report_shows_its_status_and_reason(client: TestClient, chair: dict[str, Any]) -> None:
    trip_id = navigate(client, chair["id"], destination="Garden")["trip_id"]
    trip = wait_for_trip(client, trip_id, FINAL)
    assert trip["status"] == "failed" and trip["reason"], trip
    response = client.get(f"/trips/{trip_id}/report.svg", headers=VIEWER)
    assert response.status_code == 200, response.text
    text = svg_text(response.text)
    # The status and the reason, word for word (long reasons wrap over lines), in the report itself.
    assert f"failed: {' '.join(trip['reason'].split())}" in text, text[-2000:]
    # No empty axes: each time panel says plainly that there is no telemetry.
    assert text.count(NO_TELEMETRY) == 3


def test_report_acceleration_is_per_control_period_across_a_late_tick(
    client: TestClient, settings: Settings, chair: dict[str, Any], plan_id: int
) -> None:
    """A finished trip's stored telemetry (written as the control plane writes it): the speed steps up
    0.125 m/s per 0.25 s tick (0.5 m/s² per control period) to 0.75 m/s, along y = -1.2 m (clear of the
    armchair), and tick 3 comes late, 0.02 chair-s (2 ms of wall time at the tests' time scale) before the
    next."""
    period = TEST_TIME_SCALE / TEST_CONTROL_HZ
    insert_trip(settings, chair["id"], plan_id, "succeeded", None, dt.datetime.now(dt.UTC))
    run_sql(settings, "UPDATE chairs SET status = 'idle' WHERE id = :id", {"id": chair["id"]})
    trip_id = run_sql(settings, "SELECT max(id) FROM trips")
    ticks = 30
    t = np.arange(ticks) * period
    t[3] += period - 0.02
    speed = np.minimum(np.arange(ticks) * 0.125, 0.75)
    x = np.concatenate([[0.0], np.cumsum(speed[:-1] * np.diff(t))])
    wheel = speed / CHAIR_PROFILE["wheel_radius"]
    for seq in range(ticks):
        run_sql(settings,
                "INSERT INTO telemetry_samples (trip_id, seq, t, x, y, theta, v_right, v_left, lyapunov, "
                "lyapunov_rate) VALUES (:trip, :seq, :t, :x, -1.2, 0, :w, :w, 1, -0.1)",
                {"trip": trip_id, "seq": seq, "t": float(t[seq]), "x": float(x[seq]), "w": float(wheel[seq])})
    run_sql(settings, "UPDATE trips SET ticks = :n WHERE id = :id", {"n": ticks, "id": trip_id})

    response = client.get(f"/trips/{trip_id}/report.svg", headers=VIEWER)
    assert response.status_code == 200, response.text
    match = re.search(r"(smooth|jolts): peak acceleration ([0-9.e+-]+) m/s²", svg_text(response.text))
    assert match, svg_text(response.text)[-1000:]
    # Between the raw samples it is 0.125 / 0.02 = 6.2 m/s²; per control period, 0.5 m/s².
    assert float(match.group(2)) == pytest.approx(0.5, abs=0.02)
    assert match.group(1) == "smooth"


def test_unknown_trip_is_404(client: TestClient) -> None:
    for suffix in ("svg", "png"):
        response = client.get(f"/trips/999/report.{suffix}", headers=VIEWER)
        assert response.status_code == 404
        assert response.json() == {"detail": "trip 999 not found"}
        assert response.json() == client.get("/trips/999", headers=VIEWER).json()


def test_auth_is_the_trips_routers(client: TestClient, finished_trip: dict[str, Any]) -> None:
    trip_url = f"/trips/{finished_trip['id']}"
    for suffix in ("svg", "png"):
        url = f"{trip_url}/report.{suffix}"
        for headers in ({}, {"Authorization": "Bearer not-a-key"}, {"Authorization": "Basic abc"}):
            report, trip = client.get(url, headers=headers), client.get(trip_url, headers=headers)
            assert report.status_code == trip.status_code == 401
            assert report.json() == trip.json()
            assert report.headers["www-authenticate"] == "Bearer"
        # Read-only: viewers may read reports like they read trips.
        assert client.get(url, headers=VIEWER).status_code == 200
        assert client.get(url, headers=CAREGIVER).status_code == 200
        # No write method on a report, for anyone.
        assert client.post(url, headers=CAREGIVER).status_code == 405
    # The unknown-trip 404 is behind auth too: no key, no information.
    assert client.get("/trips/999/report.svg").status_code == 401


def test_without_matplotlib_the_report_is_501(
    client: TestClient, finished_trip: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    # As if matplotlib were not installed (`import matplotlib` raises ImportError).
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    for suffix in ("png", "svg"):
        response = client.get(f"/trips/{finished_trip['id']}/report.{suffix}", headers=VIEWER)
        assert response.status_code == 501, response.text
        assert "matplotlib" in response.json()["detail"]
        assert "pip install 'wheelchair-nav[plot]'" in response.json()["detail"]
