"""Routines on the dashboard: made from the page (with the API's refusals in plain words), one occurrence skipped,
run now, paused, deleted; the day's agenda shows what became of each occurrence (fixtures in browser.py)."""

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

from .browser import (  # noqa: F401 - fixtures
    FINAL,
    browser,
    http,
    open_page,
    screenshot,
    sign_in,
    start_server,
    wait_for_api,
)
from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, corridor_plan
from .live_server import LiveServer
from .test_dashboard_clock import home_zone

pytestmark = pytest.mark.live

HOME = home_zone()  # a zone whose day has time left in it, so that a routine made now runs today


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    live = start_server(tmp_path, WHEELCHAIR_NAV_TIMEZONE=HOME)
    try:
        yield live
    finally:
        live.kill()


def fill_routine(page: Any, *, label: str = "", destination: str, kind: str = "daily", time: str = "",
                 at: str = "") -> None:
    form = page.locator("#routine-form")
    form.get_by_label("Name (optional)").fill(label)
    form.get_by_label("Destination").select_option(destination)
    form.get_by_label({"daily": "Every day", "days": "On some days", "once": "Once"}[kind]).check()
    if time:
        form.get_by_label("Time", exact=True).fill(time)
    if at:
        form.get_by_label("Date and time").fill(at)
    form.get_by_role("button", name="Create the routine").click()


def test_a_routine_is_made_skipped_run_paused_and_deleted_from_the_page(open_page: Any, http: httpx.Client) -> None:
    from playwright.sync_api import expect

    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
    chair = http.post("/chairs", json={"name": "chair-1", "floorplan_id": plan["id"],
                                       "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER)
    assert chair.status_code == 201, chair.text
    zone = ZoneInfo(HOME)
    now = dt.datetime.now(zone)
    lunch = (now + dt.timedelta(minutes=50)).strftime("%H:%M")
    page, _ = open_page()
    sign_in(page, CAREGIVER_KEY)
    panel = page.locator("#routines-panel")
    expect(panel).to_contain_text("No routines on this floor yet.")
    panel.locator("#routine-new summary").click()

    # Made from the page: the service's answer is what the page shows.
    fill_routine(page, label="Lunch", destination="Dining room", time=lunch)
    feedback = page.locator("#routine-form-feedback")
    expect(feedback).to_contain_text(f"Lunch is stored: every day, there by {lunch}.")
    routines = http.get("/routines", headers=VIEWER).json()
    assert [(r["label"], r["schedule"]["times"], r["mode"], r["timezone"]) for r in routines] == [
        ("Lunch", [lunch], "arrive_by", HOME)]
    routine_id = routines[0]["id"]
    item = panel.locator(f'.routine-item[data-routine-id="{routine_id}"]')
    expect(item).to_contain_text("Lunch: chair-1 → Dining room")
    expect(item.locator(".routine-next")).to_contain_text(f"Next: today at {lunch}")

    # The API's refusals, in plain words.
    fill_routine(page, label="Lunch again", destination="Dining room", time=lunch)
    expect(feedback).to_have_text(f"Not stored: chair-1 already has a routine at {lunch} (Lunch). "
                                  "Change or delete that one instead.")
    yesterday = (now - dt.timedelta(days=1)).strftime("%Y-%m-%dT%H:%M")
    fill_routine(page, destination="Dining room", kind="once", at=yesterday)
    expect(feedback).to_have_text("Not stored: That time has already passed: choose a later one.")
    fill_routine(page, destination="Garden", time=(now + dt.timedelta(minutes=55)).strftime("%H:%M"))
    expect(feedback).to_have_text("Not stored: No way leads from where chair-1 is to Garden, so the routine could "
                                  "not run.")
    assert len(http.get("/routines", headers=VIEWER).json()) == 1

    # Today's occurrence is skipped from the agenda.
    planned = page.locator('#upcoming-list .agenda-item[data-outcome="planned"]')
    expect(planned).to_have_count(1)
    planned.get_by_role("button", name=f"Skip Lunch at {lunch}").click()
    expect(page.locator("#routine-feedback")).to_contain_text(f"Lunch today at {lunch} is skipped.")
    skipped = page.locator('#upcoming-list .agenda-item[data-outcome="skipped"]')
    expect(skipped).to_contain_text(lunch)
    expect(skipped.locator(".agenda-outcome")).to_contain_text("skipped")
    agenda = http.get("/agenda", headers=VIEWER).json()["items"]
    assert [i["outcome"] for i in agenda if i["routine_id"] == routine_id] == ["skipped"]

    # Run now: the trip names its routine; the agenda shows how the occurrence ended.
    item.get_by_role("button", name="Run Lunch now").click()
    expect(page.locator("#routine-feedback")).to_contain_text("Lunch started now: chair-1 is getting ready")
    running = page.locator("#running-list .trip-item").first
    expect(running.locator(".trip-routine")).to_have_text(" · Lunch")
    manual = page.locator("#upcoming-list .agenda-item", has_text="run now by hand")
    expect(manual).to_have_count(1)
    trip_id = int(manual.get_attribute("data-trip-id"))
    assert wait_for_api(http, trip_id, FINAL)["status"] == "succeeded"
    expect(manual.locator(".agenda-outcome")).to_contain_text(re.compile(r"arrived \d\d:\d\d"))
    screenshot(page, "dashboard-routines.png")

    # Paused and resumed, then deleted with two taps.
    item.get_by_role("button", name="Pause Lunch").click()
    expect(item.locator(".routine-next")).to_have_text("Paused: it does not run until it is resumed.")
    assert http.get(f"/routines/{routine_id}", headers=VIEWER).json()["enabled"] is False
    item.get_by_role("button", name="Resume Lunch").click()
    expect(item.locator(".routine-next")).to_contain_text("Next:")
    assert http.get(f"/routines/{routine_id}", headers=VIEWER).json()["enabled"] is True
    item.get_by_role("button", name="Delete Lunch").click()
    assert http.get(f"/routines/{routine_id}", headers=VIEWER).status_code == 200  # asked, not done yet
    item.get_by_role("button", name="Tap again to delete Lunch").click()
    expect(page.locator("#routine-feedback")).to_contain_text("Lunch is deleted")
    expect(item).to_have_count(0)
    assert http.get(f"/routines/{routine_id}", headers=VIEWER).status_code == 404
    # What it did today stays in the agenda.
    expect(manual.locator(".agenda-outcome")).to_contain_text("arrived")


def test_a_routine_is_edited_from_the_page(open_page: Any, http: httpx.Client) -> None:
    from playwright.sync_api import expect

    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
    chair = http.post("/chairs", json={"name": "chair-1", "floorplan_id": plan["id"],
                                       "pose": {"x": 0.0, "y": 0.0, "theta": 0.0}}, headers=CAREGIVER).json()
    now = dt.datetime.now(ZoneInfo(HOME))
    lunch, later = ((now + dt.timedelta(minutes=m)).strftime("%H:%M") for m in (50, 70))
    made = http.post("/routines", json={"chair_id": chair["id"], "destination": "Dining room", "label": "Lunch",
                                        "schedule": {"times": [lunch]}}, headers=CAREGIVER)
    assert made.status_code == 201, made.text
    routine_id = made.json()["id"]
    page, _ = open_page()
    sign_in(page, CAREGIVER_KEY)
    item = page.locator(f'.routine-item[data-routine-id="{routine_id}"]')
    item.get_by_role("button", name="Edit Lunch").click()

    # The form holds the routine as it is; what is changed there is saved with the service's answer shown.
    form = page.locator("#routine-form")
    expect(page.locator("#routine-form-title")).to_have_text("Edit Lunch")
    expect(form.get_by_label("Name (optional)")).to_have_value("Lunch")
    expect(form.get_by_label("Time", exact=True)).to_have_value(lunch)
    expect(form.get_by_label("Destination")).to_have_value("Dining room")
    form.get_by_label("Name (optional)").fill("Late lunch")
    form.get_by_label("On some days").check()
    form.get_by_label("Time", exact=True).fill(later)
    for day in ("Mon", "Wed", "Fri"):
        form.get_by_label(day, exact=True).check()
    form.get_by_label("set off").check()
    form.get_by_role("button", name="Save the changes").click()
    feedback = page.locator("#routine-form-feedback")
    expect(feedback).to_contain_text("Late lunch is changed:")
    stored = http.get(f"/routines/{routine_id}", headers=VIEWER).json()
    assert (stored["label"], stored["schedule"]["times"], stored["schedule"]["days"], stored["mode"]) == (
        "Late lunch", [later], ["mon", "wed", "fri"], "depart_at")
    assert len(http.get("/routines", headers=VIEWER).json()) == 1  # changed, not made anew
    expect(item).to_contain_text("Late lunch: chair-1 → Dining room")
    expect(page.locator("#routine-form-title")).to_have_text("New routine")
    expect(form.get_by_role("button", name="Create the routine")).to_be_visible()

    # A refusal leaves the routine as it was, said in plain words.
    item.get_by_role("button", name="Edit Late lunch").click()
    form.get_by_label("Destination").select_option("Garden")
    form.get_by_role("button", name="Save the changes").click()
    expect(feedback).to_contain_text("Not changed: No way leads from where chair-1 is to Garden")
    assert http.get(f"/routines/{routine_id}", headers=VIEWER).json()["destination"] == "Dining room"
    page.get_by_role("button", name="Stop editing").click()
    expect(page.locator("#routine-form-title")).to_have_text("New routine")
