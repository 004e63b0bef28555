"""Every router needs a key (401 without or with an unknown one); viewer keys may only read (403)."""

from __future__ import annotations

import logging
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.http.auth import KeyRing
from service.settings import ApiKey, Role, parse_api_keys

from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY, corridor_plan

READS = [
    "/readyz",
    "/metrics",
    "/floorplans",
    "/floorplans/1",
    "/floorplans/1/destinations",
    "/chairs",
    "/chairs/1",
    "/trips",
    "/trips/1",
    "/trips/1/telemetry",
]
WRITES: list[tuple[str, str, Any]] = [
    ("POST", "/floorplans", corridor_plan("other")),
    ("PUT", "/floorplans/1", corridor_plan("other")),
    ("DELETE", "/floorplans/1", None),
    ("POST", "/chairs", {"name": "x", "floorplan_id": 1, "pose": {"x": 0, "y": 0, "theta": 0}}),
    ("POST", "/chairs/1/stop", None),
    ("POST", "/chairs/1/release", None),
    ("POST", "/navigate", {"chair_id": 1, "destination": "Lounge"}),
    ("POST", "/trips/1/cancel", None),
]
ALL = [("GET", path, None) for path in READS] + WRITES
BAD_HEADERS = [
    {},
    {"Authorization": "Bearer not-a-key"},
    {"Authorization": f"Basic {CAREGIVER_KEY}"},
    {"Authorization": "Bearer "},
    {"Authorization": CAREGIVER_KEY},
]


@pytest.mark.parametrize(("method", "path", "body"), ALL)
@pytest.mark.parametrize("headers", BAD_HEADERS, ids=["none", "unknown", "basic", "empty", "no-scheme"])
def test_missing_or_unknown_key_is_401(
    client: TestClient, method: str, path: str, body: Any, headers: dict[str, str]
) -> None:
    response = client.request(method, path, json=body, headers=headers)
    assert response.status_code == 401, response.text
    assert response.headers["www-authenticate"] == "Bearer"


@pytest.mark.parametrize(("method", "path", "body"), WRITES)
def test_viewer_may_not_change_state(client: TestClient, plan_id: int, method: str, path: str, body: Any) -> None:
    response = client.request(method, path, json=body, headers=VIEWER)
    assert response.status_code == 403, response.text
    assert "caregiver" in response.json()["detail"]


@pytest.mark.parametrize("path", READS)
def test_viewer_may_read(client: TestClient, plan_id: int, path: str) -> None:
    response = client.get(path, headers=VIEWER)
    # 404 is fine for ids that do not exist yet: the request got past authentication.
    assert response.status_code in (200, 404), response.text


def test_healthz_needs_no_key(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}


def test_readyz_reports_database(client: TestClient) -> None:
    assert client.get("/readyz", headers=VIEWER).json() == {"status": "ready", "database": True, "writes": True,
                                                            "detail": None}


def test_caregiver_may_write(client: TestClient) -> None:
    assert client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).status_code == 201


def test_no_keys_configured_means_everyone_is_refused(tmp_path: Any) -> None:
    from service.app import create_app

    from .conftest import make_settings

    with TestClient(create_app(make_settings(tmp_path / "db.sqlite", api_keys=""))) as no_keys:
        assert no_keys.get("/chairs", headers=CAREGIVER).status_code == 401
        assert no_keys.get("/healthz").status_code == 200


def test_keys_are_not_logged(client: TestClient, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    client.get("/chairs", headers=CAREGIVER)
    client.get("/chairs", headers={"Authorization": "Bearer wrong-key-abc"})
    text = caplog.text
    assert CAREGIVER_KEY not in text and VIEWER_KEY not in text and "wrong-key-abc" not in text


def test_key_ring_identifies_roles() -> None:
    ring = KeyRing([ApiKey(Role.CAREGIVER, "a"), ApiKey(Role.VIEWER, "b")])
    assert ring.identify("a").role is Role.CAREGIVER  # type: ignore[union-attr]
    assert ring.identify("b").role is Role.VIEWER  # type: ignore[union-attr]
    assert ring.identify("c") is None
    assert ring.identify("") is None


def test_api_keys_parsing() -> None:
    keys = parse_api_keys(" caregiver:abc-0123456789abcdef , viewer:def-0123456789abcdef,")
    assert [(k.role, k.secret) for k in keys] == [
        (Role.CAREGIVER, "abc-0123456789abcdef"),
        (Role.VIEWER, "def-0123456789abcdef"),
    ]
    assert "abc-0123456789abcdef" not in repr(keys)
    with pytest.raises(ValueError, match="unknown role"):
        parse_api_keys("admin:xyz-0123456789abcdef")
    with pytest.raises(ValueError, match="entry 1"):
        parse_api_keys("caregiver")
