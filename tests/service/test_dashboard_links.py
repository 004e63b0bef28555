"""A bridged chair on the dashboard: its link (up with its latency, or down) is shown, and while the link is
down the chair is not offered for a trip. The chair is ``chair-sim`` behind rosbridge, as in
test_bridge_live.py, and the service runs in real time as bridged chairs need (fixtures in browser.py)."""

# The fixtures are imported from tests/service/browser.py, and a test naming one as its argument redefines it.
# ruff: noqa: F811

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from .browser import FINAL, browser, http, open_page, sign_in, wait_for_api  # noqa: F401 - fixtures
from .chair_sim_process import ChairSimProcess
from .conftest import CAREGIVER, CAREGIVER_KEY, CHAIR_PROFILE, VIEWER, corridor_plan
from .live_server import LiveServer
from .test_live_server import _env as live_env

pytestmark = pytest.mark.live


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    live = LiveServer(tmp_path / "live.db", {**live_env(1.0), "WHEELCHAIR_NAV_LINK_TIMEOUT_S": "0.5"},
                      tmp_path / "server.log").start()
    try:
        yield live
    finally:
        live.kill()


@pytest.fixture
def sim(tmp_path: Path) -> Iterator[ChairSimProcess]:
    started = ChairSimProcess.for_centre_point(tmp_path / "sim.jsonl", (0.0, 0.0, 0.0), CHAIR_PROFILE["eta"])
    try:
        yield started.start()
    finally:
        started.kill()


def test_a_bridged_chair_with_its_link_down_cannot_be_sent(
    open_page: Any, http: httpx.Client, sim: ChairSimProcess
) -> None:
    from playwright.sync_api import expect

    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
    body = {"name": "rosie", "floorplan_id": plan["id"], "driver": "rosbridge", "bridge": {"url": sim.url},
            "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}
    rosie = http.post("/chairs", json=body, headers=CAREGIVER)
    assert rosie.status_code == 201, rosie.text
    rosie_id = rosie.json()["id"]
    other = http.post("/chairs", json={"name": "chair-2", "floorplan_id": plan["id"],
                                       "pose": {"x": 0.0, "y": -1.5, "theta": 0.0}}, headers=CAREGIVER)
    assert other.status_code == 201, other.text

    page, _ = open_page()
    sign_in(page, CAREGIVER_KEY)
    card = page.locator(f'#chair-list [data-chair-id="{rosie_id}"]')
    expect(card.locator(".link-line")).to_contain_text("Link not opened yet")
    # A trip opens the link; cancelled after it set off, the link stays up and is measured.
    trip_id = http.post("/navigate", json={"chair_id": rosie_id, "destination": "Dining room"},
                        headers=CAREGIVER).json()["trip_id"]
    wait_for_api(http, trip_id, {"running", *FINAL})
    expect(card.locator(".link-line")).to_contain_text("Link up")
    page.wait_for_timeout(1500)
    http.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)
    wait_for_api(http, trip_id, FINAL)
    expect(card.locator(".status")).to_have_text("✓ idle")
    # The round trip the service measured, in milliseconds, when it has measured one.
    latency = http.get(f"/chairs/{rosie_id}", headers=VIEWER).json()["link"]["latency_ms"]
    expected = "Link up" if latency is None else re.compile(r"^Link up · \d+ ms$")
    expect(card.locator(".link-line")).to_have_text(expected)
    option = page.locator("#send-chair option", has_text="rosie")
    expect(option).to_be_enabled()

    # The chair's computer goes away: the page says the link is down and does not offer the chair.
    sim.kill()
    expect(card.locator(".link-line")).to_contain_text("Link down")
    expect(card).to_have_attribute("data-link", "down")
    expect(option).to_be_disabled()
    expect(option).to_have_text("rosie (link down)")
    expect(page.locator(f'#map .chair[data-chair-id="{rosie_id}"]')).to_have_class("chair chair-idle chair-link-down")
    expect(page.locator("#attention-list .attention-item", has_text="rosie").first).to_be_visible()
    # The other chair is still offered, and is what the form picks.
    expect(page.locator("#send-chair")).to_have_value(str(other.json()["id"]))
    link = http.get(f"/chairs/{rosie_id}", headers=VIEWER).json()["link"]
    assert link["state"] in ("lost", "connecting"), link


def test_the_alarm_sounds_when_a_chair_on_a_trip_loses_its_link_and_stops_when_acknowledged(
    open_page: Any, http: httpx.Client, sim: ChairSimProcess
) -> None:
    from playwright.sync_api import expect

    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
    body = {"name": "rosie", "floorplan_id": plan["id"], "driver": "rosbridge", "bridge": {"url": sim.url},
            "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}
    rosie = http.post("/chairs", json=body, headers=CAREGIVER)
    assert rosie.status_code == 201, rosie.text
    page, _ = open_page()
    sign_in(page, CAREGIVER_KEY)
    body_tag = page.locator("body")
    expect(body_tag).to_have_attribute("data-events", "live")
    trip_id = http.post("/navigate", json={"chair_id": rosie.json()["id"], "destination": "Dining room"},
                        headers=CAREGIVER).json()["trip_id"]
    wait_for_api(http, trip_id, {"running", *FINAL})
    deadline = time.monotonic() + 30.0
    # On its way and off every destination (0.5 m from the Lounge's point): a chair stopped there is critical.
    while math.hypot(*(http.get(f"/trips/{trip_id}", headers=VIEWER).json()["pose"][k] for k in "xy")) < 1.0:
        assert time.monotonic() < deadline, "the chair did not get going"
        time.sleep(0.1)
    expect(body_tag).to_have_attribute("data-alarm", "silent")

    sim.kill()  # the chair's computer goes away mid-trip
    ended = wait_for_api(http, trip_id, FINAL)
    assert ended["status"] == "failed" and "lost contact" in ended["reason"], ended
    expect(body_tag).to_have_attribute("data-alarm", "sounding", timeout=15_000)
    alert = page.locator('#attention-list .attention-item[data-kind="alert"][data-severity="critical"]')
    expect(alert).to_have_count(1)
    expect(alert).to_contain_text("rosie")
    alert.locator(".action-acknowledge").click()
    expect(body_tag).to_have_attribute("data-alarm", "silent")
