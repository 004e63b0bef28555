"""The dashboard on a tablet and on wider screens: the floor map and "Needs a person" in the first screenful,
touch targets, readable report text, nothing moving under a finger after an action (fixtures in browser.py).

A care home is loaded with three chairs: one on a trip, one emergency-stopped (an alert), one idle.
"""

# The fixtures are imported from tests/service/browser.py, and a test naming one as its argument redefines it.
# ruff: noqa: F811

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import httpx
import pytest

from .browser import (  # noqa: F401 - fixtures
    DESKTOP,
    FINAL,
    LAPTOP,
    TABLET_LANDSCAPE,
    TABLET_PORTRAIT,
    browser,
    http,
    open_page,
    screenshot,
    server,
    sign_in,
    wait_for_api,
)
from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER

pytestmark = pytest.mark.live

CARE_HOME = Path(__file__).resolve().parents[2] / "floorplans" / "plans" / "care_home.json"
SIZES = [TABLET_PORTRAIT, TABLET_LANDSCAPE, LAPTOP, DESKTOP]
MIN_TOUCH_PX = 44
MIN_TEXT_PX = 14
# Every control a finger may need: buttons, fields, toggles, link-buttons (checkboxes and radios by their label).
CONTROLS = "button, select, input:not([type=checkbox]):not([type=radio]), summary, .button-link, .field-check label"


@pytest.fixture
def care_home(http: httpx.Client) -> dict[str, Any]:
    """The shipped care home; Rose on her way to the lounge, Lily emergency-stopped, Ivy idle at the chair park."""
    plan = http.post("/floorplans", json=json.loads(CARE_HOME.read_text()), headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    chairs = {}
    for name, (x, y) in (("Rose", (25.0, 0.8)), ("Lily", (26.25, 0.8)), ("Ivy", (27.5, 0.8))):
        body = {"name": name, "floorplan_id": plan.json()["id"], "pose": {"x": x, "y": y, "theta": -1.5708}}
        created = http.post("/chairs", json=body, headers=CAREGIVER)
        assert created.status_code == 201, created.text
        chairs[name] = created.json()
    stopped = http.post(f"/chairs/{chairs['Lily']['id']}/stop", json={"reason": "rider asked to stop"},
                        headers=CAREGIVER)
    assert stopped.status_code == 200, stopped.text
    trip = http.post("/navigate", json={"chair_id": chairs["Rose"]["id"], "destination": "bedroom 6"},
                     headers=CAREGIVER)
    assert trip.status_code == 202, trip.text
    return {"plan": plan.json(), "chairs": chairs, "trip_id": trip.json()["trip_id"]}


def box(page: Any, selector: str) -> dict[str, float]:
    found = page.locator(selector).first.bounding_box()
    assert found is not None, f"{selector} is not shown"
    return found


def assert_in_first_screen(page: Any, selector: str, viewport: dict[str, int]) -> None:
    b = box(page, selector)
    where = f"{selector} at {viewport['width']}×{viewport['height']}: {b}"
    assert b["x"] >= 0 and b["y"] >= 0, where
    assert b["x"] + b["width"] <= viewport["width"] + 0.5, where
    assert b["y"] + b["height"] <= viewport["height"] + 0.5, where


def small_controls(page: Any) -> list[Any]:
    """Every visible control smaller than a fingertip (44 × 44 CSS px), with its text."""
    return page.evaluate(
        """([selector, least]) => Array.from(document.querySelectorAll(selector)).filter((node) => {
             const r = node.getBoundingClientRect();
             return r.width > 0 && r.height > 0 && getComputedStyle(node).visibility !== 'hidden'
               && !node.closest('[hidden]') && (r.height < least || r.width < least);
           }).map((node) => [node.tagName, node.id, node.textContent.trim().slice(0, 40),
                             Math.round(node.getBoundingClientRect().width),
                             Math.round(node.getBoundingClientRect().height)])""",
        [CONTROLS, MIN_TOUCH_PX],
    )


def test_map_and_what_needs_a_person_fit_the_first_screen_at_every_size(
    browser: Any, open_page: Any, http: httpx.Client, care_home: dict[str, Any]
) -> None:
    from playwright.sync_api import expect

    lily = care_home["chairs"]["Lily"]
    for viewport in SIZES:
        page, _ = open_page(viewport)
        sign_in(page, CAREGIVER_KEY)
        expect(page.locator("#map .chair")).to_have_count(3)
        # The emergency stop raised an alert: it is on top of "Needs a person", with its one-tap buttons.
        alert = page.locator('#attention-list .attention-item[data-kind="alert"]').first
        expect(alert).to_contain_text("Lily")
        expect(alert.get_by_role("button", name=re.compile("^Acknowledge"))).to_be_visible()
        expect(page.locator(f'#running-list [data-trip-id="{care_home["trip_id"]}"]')).to_have_count(1)
        for selector in ("#map", "#attention", "#attention-title", ".topbar"):
            assert_in_first_screen(page, selector, viewport)
        # The alert's buttons are in sight, not scrolled away inside the panel.
        shown = box(page, "#attention .attention-scroll")
        for name in ("Acknowledge", "Release"):
            button = alert.get_by_role("button", name=re.compile(f"^{name}")).bounding_box()
            assert button is not None and button["y"] + button["height"] <= shown["y"] + shown["height"] + 0.5, (
                name, viewport, button, shown)
        assert page.evaluate("document.documentElement.scrollWidth") <= viewport["width"]
        assert small_controls(page) == []
        name = f"dashboard-{viewport['width']}x{viewport['height']}.png"
        screenshot(page, name, full_page=False, readme=viewport in (TABLET_PORTRAIT, TABLET_LANDSCAPE))
        page.context.close()
    assert http.get(f"/chairs/{lily['id']}", headers=VIEWER).json()["status"] == "stopped"


def test_nothing_moves_under_a_finger_after_an_action(
    open_page: Any, http: httpx.Client, care_home: dict[str, Any]
) -> None:
    from playwright.sync_api import expect

    page, _ = open_page(TABLET_PORTRAIT)  # upright: "Needs a person" sits above the map
    sign_in(page, CAREGIVER_KEY)
    alert = page.locator('#attention-list .attention-item[data-kind="alert"]').first
    expect(alert).to_contain_text("Lily")
    expect(page.locator("#send-chair option", has_text="Ivy")).to_be_enabled()
    # Rose's trip under way (its card grows a line when it sets off): what follows must move nothing.
    wait_for_api(http, care_home["trip_id"], {"running"})
    expect(page.locator(f'#running-list [data-trip-id="{care_home["trip_id"]}"]')).to_have_attribute(
        "data-status", "running")
    page.wait_for_timeout(1500)  # the poll after that has drawn every card
    watched = ("#map", "#attention", "#send-button", "#send-feedback", "#chair-list")

    def layout() -> dict[str, Any]:
        # Where each part is on the page (not on the screen: a tap may scroll its button into view first).
        sx, sy = page.evaluate("[window.scrollX, window.scrollY]")
        placed = {}
        for selector in watched:
            b = box(page, selector)
            placed[selector] = {**b, "x": b["x"] + sx, "y": b["y"] + sy}
        return {"scroll": [sx, sy], **placed}

    before = layout()
    # One tap acknowledges the alert; the page shows what the service answered.
    alert.get_by_role("button", name=re.compile("^Acknowledge")).click()
    expect(page.locator("#attention-feedback")).to_contain_text("Acknowledged")
    expect(alert).to_have_attribute("data-state", "acknowledged")
    expect(alert.get_by_role("button", name=re.compile("^Acknowledge"))).to_be_hidden()
    alert_id = int(alert.get_attribute("data-alert-id"))
    assert http.get(f"/alerts/{alert_id}", headers=VIEWER).json()["state"] == "acknowledged"
    assert layout() == before

    # Sending a chair (below the map when upright: scrolled to first, as a finger would): the message appears
    # in the room kept for it; the map and the buttons stay put.
    page.locator("#send-panel").scroll_into_view_if_needed()
    page.wait_for_timeout(300)
    before = layout()
    page.locator("#send-panel").get_by_label("Chair", exact=True).select_option(str(care_home["chairs"]["Ivy"]["id"]))
    page.locator("#send-panel").get_by_label("Destination", exact=True).select_option("lounge")
    page.get_by_role("button", name="Send", exact=True).click()
    expect(page.locator("#send-feedback")).to_contain_text("Ivy")
    page.wait_for_timeout(1500)  # a poll or two: the new trip is drawn on the map and listed
    after = layout()
    for selector in ("#map", "#attention", "#send-button", "#send-feedback"):
        assert after[selector] == before[selector], selector
    assert after["scroll"] == before["scroll"]

    # Releasing Lily from "Needs a person": her alert clears, the panel keeps its size.
    alert.get_by_role("button", name="Release Lily").click()
    expect(page.locator("#attention-list .attention-item", has_text="Lily")).to_have_count(0)
    released = layout()
    for selector in ("#map", "#attention", "#send-button"):
        assert released[selector] == before[selector], selector


def test_report_dialog_text_is_readable_on_a_tablet(
    open_page: Any, http: httpx.Client, care_home: dict[str, Any]
) -> None:
    from playwright.sync_api import expect

    trip_id = care_home["trip_id"]
    cancelled = http.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)
    assert cancelled.status_code == 200, cancelled.text
    assert wait_for_api(http, trip_id, FINAL, timeout_s=60.0)["status"] == "cancelled"
    page, _ = open_page(TABLET_PORTRAIT)
    sign_in(page, CAREGIVER_KEY)
    page.locator(f'#recent-list [data-trip-id="{trip_id}"]').get_by_role("button", name=re.compile("^Report")).click()
    dialog = page.locator("#report-dialog")
    expect(dialog.locator("#report-image")).to_be_visible(timeout=60_000)
    page.wait_for_function("() => document.querySelector('#report-image').naturalWidth > 500")
    expect(dialog.locator("#report-summary")).to_contain_text("Rose")
    # The dialog's own words, and the figure's smallest words as drawn (7 pt at the image's scale).
    sizes = page.evaluate(
        """() => Array.from(document.querySelectorAll('#report-dialog *')).filter((n) => n.childNodes.length
             && Array.from(n.childNodes).some((c) => c.nodeType === 3 && c.textContent.trim())
             && n.getBoundingClientRect().height > 0).map((n) => parseFloat(getComputedStyle(n).fontSize))"""
    )
    assert sizes and min(sizes) >= MIN_TEXT_PX, sizes
    scale = page.evaluate(
        "() => { const i = document.querySelector('#report-image');"
        " return i.getBoundingClientRect().width / i.naturalWidth; }"
    )
    assert 7 * 96 / 72 * scale >= MIN_TEXT_PX - 0.01, scale
    assert small_controls(page) == []
    screenshot(page, "dashboard-report-tablet.png", full_page=False)
    # Fitted to the screen on request, and back.
    dialog.get_by_role("button", name="Fit to the screen").click()
    expect(dialog.get_by_role("button", name="Readable size")).to_be_visible()
    dialog.get_by_role("button", name="Close").click()
    expect(dialog).to_be_hidden()
