"""The dashboard keeps the home's clock: a tablet set to another time zone shows every time in the service's
WHEELCHAIR_NAV_TIMEZONE, names that zone once, and takes "today" from the home (fixtures in browser.py)."""

# The fixtures are imported from tests/service/browser.py, and a test naming one as its argument redefines it.
# ruff: noqa: F811

from __future__ import annotations

import datetime as dt
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import httpx
import pytest

from .browser import browser, http, open_page, sign_in, start_server  # noqa: F401 - fixtures
from .conftest import CAREGIVER, VIEWER_KEY, corridor_plan
from .live_server import LiveServer

pytestmark = pytest.mark.live

BROWSER_ZONE = "America/New_York"
# Zones far from New York: the first whose clock now leaves an hour of its day, preferring one whose date
# differs from New York's (so "today" is tested too).
HOME_ZONES = ("Pacific/Kiritimati", "Asia/Tokyo", "Australia/Sydney", "Europe/London", "Pacific/Honolulu")


def home_zone() -> str:
    now = dt.datetime.now(dt.UTC)
    new_york = now.astimezone(ZoneInfo(BROWSER_ZONE)).date()
    usable = [z for z in HOME_ZONES if now.astimezone(ZoneInfo(z)).time() < dt.time(22, 30)]
    differing = [z for z in usable if now.astimezone(ZoneInfo(z)).date() != new_york]
    return (differing or usable)[0]


HOME = home_zone()


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    live = start_server(tmp_path, WHEELCHAIR_NAV_TIMEZONE=HOME)
    try:
        yield live
    finally:
        live.kill()


def test_a_tablet_in_new_york_shows_the_homes_times(open_page: Any, http: httpx.Client) -> None:
    from playwright.sync_api import expect

    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
    chair = http.post("/chairs", json={"name": "chair-1", "floorplan_id": plan["id"],
                                       "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER).json()
    zone = ZoneInfo(HOME)
    at = (dt.datetime.now(zone) + dt.timedelta(minutes=50)).replace(second=0, microsecond=0)
    hhmm = at.strftime("%H:%M")
    routine = http.post("/routines", json={"chair_id": chair["id"], "destination": "Dining room", "label": "Lunch",
                                           "schedule": {"times": [hhmm]}}, headers=CAREGIVER)
    assert routine.status_code == 201, routine.text

    page, _ = open_page(timezone_id=BROWSER_ZONE)
    assert page.evaluate("Intl.DateTimeFormat().resolvedOptions().timeZone") == BROWSER_ZONE
    sign_in(page, VIEWER_KEY)
    # The zone is named once, in the header, beside the home's clock.
    expect(page.locator("#clock-zone")).to_have_text(f"{HOME.replace('_', ' ')} time")
    assert page.locator("body").inner_text().count(HOME.replace("_", " ")) == 1
    now = dt.datetime.now(zone)
    shown = page.locator("#clock-time").inner_text()
    assert shown in {(now + dt.timedelta(minutes=m)).strftime("%H:%M") for m in (-1, 0, 1)}, shown
    # The agenda is the home's today, and the routine's time is the home's wall-clock time, not New York's.
    expect(page.locator("#upcoming-title")).to_have_text(f"Today, {now.strftime('%A')} {now.day} {now.strftime('%B')}")
    item = page.locator("#upcoming-list .agenda-item").first
    expect(item.locator(".agenda-time")).to_have_text(re.compile(rf"{hhmm}$"))
    expect(item).to_contain_text("Lunch: chair-1 → Dining room")
    in_new_york = at.astimezone(ZoneInfo(BROWSER_ZONE)).strftime("%H:%M")
    assert in_new_york != hhmm
    assert in_new_york not in item.inner_text()
    # The "updated" time beside the connection is the home's too.
    updated = page.locator("#updated-at").inner_text()
    stamp = re.search(r"(\d\d):(\d\d):\d\d", updated)
    assert stamp is not None, updated
    assert abs(int(stamp.group(1)) - dt.datetime.now(zone).hour) in (0, 1, 23), updated
