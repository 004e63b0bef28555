"""Trip reports: ``GET /trips/{id}/report.svg`` and ``.png``, drawn by the planner's plot_run from telemetry."""

from __future__ import annotations

import re
import sys
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from service.reports.render import PATH_GID

from .conftest import CAREGIVER, VIEWER, navigate, wait_for_trip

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
