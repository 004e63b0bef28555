"""The dashboard hears of changes from ``GET /events`` and sounds an alarm for a critical alert nobody has
acknowledged: it starts when a chair is emergency-stopped, can be muted on this device (remembered across a
reload) and stops when a caregiver acknowledges the alert with one tap. Headless Chromium against the real
server (fixtures in browser.py)."""

# The fixtures are imported from tests/service/browser.py, and a test naming one as its argument redefines it.
# ruff: noqa: F811

from __future__ import annotations

import time
from typing import Any

import httpx
import pytest

from .browser import browser, http, open_page, server, sign_in  # noqa: F401 - fixtures
from .conftest import CAREGIVER, CAREGIVER_KEY, corridor_plan

pytestmark = pytest.mark.live


def _beeps(page: Any) -> int:
    return int(page.evaluate("Number(document.body.dataset.alarmBeeps || 0)"))


def _wait_for_beeps_above(page: Any, count: int, timeout_s: float = 10.0) -> None:
    # Polled from here: the page's Content-Security-Policy forbids the evaluated strings wait_for_function uses.
    deadline = time.monotonic() + timeout_s
    while _beeps(page) <= count:
        assert time.monotonic() < deadline, f"no beep after {count} within {timeout_s} s"
        time.sleep(0.1)


def test_a_critical_alert_sounds_the_alarm_until_it_is_acknowledged(open_page: Any, http: httpx.Client) -> None:
    from playwright.sync_api import expect

    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
    chair = http.post("/chairs", json={"name": "Rose", "floorplan_id": plan["id"],
                                       "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER).json()
    page, watch = open_page()
    sign_in(page, CAREGIVER_KEY)
    body = page.locator("body")
    expect(body).to_have_attribute("data-events", "live")  # the page reads the event stream
    expect(body).to_have_attribute("data-alarm", "silent")
    expect(page.locator("#alarm-mute")).to_be_hidden()

    # The stop is pressed elsewhere (another tablet): the alert is pushed to this page.
    stopped = http.post(f"/chairs/{chair['id']}/stop", json={"reason": "rider unwell"}, headers=CAREGIVER)
    assert stopped.status_code in (200, 202), stopped.text
    expect(body).to_have_attribute("data-alarm", "sounding", timeout=10_000)
    alert = page.locator(".attention-item[data-kind='alert']")
    expect(alert).to_have_count(1)
    first = _beeps(page)
    assert first >= 1
    _wait_for_beeps_above(page, first)  # it repeats

    # Muted on this device: the alarm still shows, the sound stops, and a reload keeps the choice.
    page.get_by_role("button", name="Mute alarm").click()
    expect(body).to_have_attribute("data-alarm", "muted")
    muted_at = _beeps(page)
    time.sleep(2.0)  # longer than the beep's period
    assert _beeps(page) == muted_at
    page.reload()
    expect(body).to_have_attribute("data-alarm", "muted", timeout=10_000)
    page.get_by_role("button", name="unmute").click()
    expect(body).to_have_attribute("data-alarm", "sounding")

    # One tap acknowledges it: the alarm stops (the chair still needs releasing; its alert stays, acknowledged).
    page.locator(".attention-item[data-kind='alert'] .action-acknowledge").click()
    expect(body).to_have_attribute("data-alarm", "silent")
    expect(page.locator("#alarm-mute")).to_be_hidden()
    silent_at = _beeps(page)
    time.sleep(2.0)
    assert _beeps(page) == silent_at
    answered = http.get("/alerts", params={"state": "acknowledged"}, headers=CAREGIVER).json()
    assert [a["chair_id"] for a in answered] == [chair["id"]]
    # The stream was used: one GET /events, not a poll of it, before the reload and one after.
    streams = [url for _, url in watch.requests if url.endswith("/events")]
    assert 1 <= len(streams) <= 3, streams


def test_a_chairs_and_a_trips_alert_history_is_shown_on_the_page(open_page: Any, http: httpx.Client) -> None:
    from playwright.sync_api import expect

    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
    chair = http.post("/chairs", json={"name": "Rose", "floorplan_id": plan["id"],
                                       "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER).json()
    # An emergency stop, seen to and over; then a trip to the walled-in Garden, which fails before it moves.
    assert http.post(f"/chairs/{chair['id']}/stop", json={"reason": "drill"}, headers=CAREGIVER).status_code == 200
    stop_alert = _wait_for_alert(http, {"chair_id": chair["id"], "type": "emergency_stop"})
    assert http.post(f"/alerts/{stop_alert['id']}/acknowledge", headers=CAREGIVER).status_code == 200
    assert http.post(f"/chairs/{chair['id']}/release", headers=CAREGIVER).status_code == 200
    trip = http.post("/navigate", json={"chair_id": chair["id"], "destination": "Garden"}, headers=CAREGIVER).json()
    trip_alert = _wait_for_alert(http, {"trip_id": trip["trip_id"]})
    _wait_for_alert(http, {"chair_id": chair["id"], "type": "emergency_stop", "state": "resolved"})

    page, _ = open_page()
    sign_in(page, CAREGIVER_KEY)
    page.get_by_role("button", name="Alert history of Rose").click()
    dialog = page.locator("#history-dialog")
    expect(dialog.locator("#history-title")).to_have_text("Alert history: Rose")
    entries = dialog.locator("#history-list li")
    expect(entries).to_have_count(2)  # newest first: the trip's, then the stop's
    expect(entries.nth(0)).to_have_attribute("data-alert-id", str(trip_alert["id"]))
    expect(entries.nth(1)).to_have_attribute("data-state", "resolved")
    expect(entries.nth(1).locator(".history-meta")).to_contain_text("urgent · resolved at")
    dialog.get_by_role("button", name="Close").click()
    expect(dialog).to_be_hidden()

    page.locator(f'.trip-item[data-trip-id="{trip["trip_id"]}"] .action-history').click()
    expect(entries).to_have_count(1)
    expect(entries.first).to_have_attribute("data-alert-id", str(trip_alert["id"]))
    expect(entries.first.locator(".history-title")).to_have_text(trip_alert["title"])


def _wait_for_alert(http: httpx.Client, filters: dict[str, Any], timeout_s: float = 15.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        found = http.get("/alerts", params={"state": "all", **filters}, headers=CAREGIVER).json()
        if found:
            return dict(found[0])
        assert time.monotonic() < deadline, f"no alert {filters}"
        time.sleep(0.2)
