"""The dashboard's plain words (service/static/words.js): every status and reason the service gives becomes a
caregiver's sentence, with chair names and without ids, URLs, coordinates or internal terms. Run in Chromium on
a blank page (no server needed), then end to end: a taken place offers to wait for it."""

# The fixtures are imported from tests/service/browser.py, and a test naming one as its argument redefines it.
# ruff: noqa: F811

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest

from service.http.dashboard import STATIC_DIR

from .browser import browser, http, open_page, server, sign_in  # noqa: F401 - fixtures
from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, corridor_plan

pytestmark = pytest.mark.live

NAMES = {1: "Rose", 2: "Lily", 3: "Ivy"}
ABOUT = {"chair": "Rose", "destination": "Dining room"}
# (kind, the service's text, extra context, the caregiver's sentence, what it offers)
CASES: list[tuple[str, str, dict[str, Any], str, str | None]] = [
    ("refusal", 'all 1 spot at nurse station are taken; send "wait": true to queue until it is free',
     {"status": 409}, "The only parking place at nurse station is taken — wait for it?", "wait"),
    ("refusal", 'all 8 spots at dining room are taken; 2 trip(s) already waiting for one; send "wait": true to '
     "queue until it is free", {"status": 409}, "All 8 parking places at dining room are taken — wait for one?",
     "wait"),
    ("refusal", 'a chair stands at (3.5, 2) or is bound there; send "wait": true to queue until it is free',
     {"status": 409}, "That place is taken — wait for it?", "wait"),
    ("refusal", "chair 2 is busy on trip 14", {"status": 409}, "Lily is already on a trip.", None),
    ("refusal", "chair 3 is stopped (emergency stop: rider asked); release it first", {"status": 409},
     "Ivy is stopped. Check on the rider and release it first.", None),
    ("refusal", "chair 1 is idle, not stopped; nothing to release", {"status": 409},
     "Rose is not stopped: there is nothing to release.", None),
    ("refusal", "trip 7 has already ended (succeeded)", {"status": 409}, "That trip has already ended.", None),
    ("refusal", "the database is busy", {"status": 503}, "The service is busy right now. Try again in a moment.", None),
    ("refusal", "", {"status": 403}, "This needs a caregiver key.", None),
    ("waiting", "waiting for control capacity: 1 chairs are driving, this process's limit now (1)", {},
     "Waiting for its turn: the service is already driving as many chairs as it can.", None),
    ("waiting", "waiting for chair 2 to clear the passage by the dining room wall at (14.0, 6.0)", {},
     "Waiting for Lily to clear the passage by the dining room wall.", None),
    ("waiting", "waiting for another chair to clear the narrow stretch along the hall wall from (1.0, 2.0) to "
     "(5.0, 2.0)", {}, "Waiting for another chair to clear the narrow stretch along the hall wall.", None),
    ("waiting", "following chair 3 through the passage by the lounge door at (20.1, 5.0)", {},
     "Following Ivy through the passage by the lounge door.", None),
    ("waiting", "waiting for a free spot at dining room (all 8 spots at dining room are taken)", {},
     "Waiting for a free parking place at dining room.", None),
    ("waiting", "making way for chair 1", {}, "Making way for Rose.", None),
    ("waiting", "letting chair 3 reach its place first", {},
     "Letting Ivy reach its place first: parked here, it would be in the way.", None),
    ("waiting", "waiting for chair 9, parked at (2.0, 3.0), to move out of the way", {},
     "Waiting for another chair, parked in the way, to move.", None),
    ("reason", "cancelled by a caregiver", ABOUT, "A caregiver cancelled the trip.", None),
    ("reason", "emergency stop: stopped from the dashboard", ABOUT,
     "Stopped with the emergency stop (stopped from the dashboard). Check on the rider, then release the chair.",
     None),
    ("reason", "lost contact with chair 1: no pose for 0.62 s (link timeout 0.5 s)", ABOUT,
     "The service lost contact with Rose. Someone must go to it and check on the rider.", None),
    ("reason", "chair driver not healthy: rosbridge link to ws://chair-3.local:9090 is down", ABOUT,
     "Rose could not be reached, so it did not set off.", None),
    ("reason", "pre-flight rejected: destination enclosed: no free cell connects start and goal", ABOUT,
     "No way leads to Dining room that Rose fits through, so it stayed where it was.", None),
    ("reason", "pre-flight stalled: no progress for 4 s at (3.1, 0.4)", ABOUT,
     "Rose would not have got to Dining room (the service tried the trip out first), so it stayed where it was.",
     None),
    ("reason", "blocked: stalled: no safe command near the armchair", ABOUT,
     "Rose got stuck on the way and could not find a way on.", None),
    ("reason", "waited 301 s for other chairs, longer than the traffic wait limit of 300 s: waiting for chair 2 "
     "to clear the passage by the door at (1.0, 1.0)", ABOUT,
     "Rose waited too long for other chairs, so it stopped trying.", None),
    ("reason", "its place did not become free in time: all 1 spot at Dining room are taken (deadline passed 3 s "
     "ago)", ABOUT, "Its place at Dining room did not become free in time.", None),
    ("outcome", "the chair was busy on trip 12 all through the grace period", {"code": "chair busy"},
     "the chair was on another trip", None),
    ("outcome", "", {"code": "service down"}, "the service was not running", None),
    ("refusal", "chair 1 already has routine 4 ('Lunch') at 12:00 every day (Europe/London): both would run on "
     "2026-12-24 at 12:00; edit or delete routine 4 instead", {"status": 409},
     "Rose already has a routine at 12:00 (Lunch). Change or delete that one instead.", None),
    ("invalid", "Value error, '25:00' is not a time of day: use HH:MM from 00:00 to 23:59 (24-hour, local time)",
     {"field": "schedule.times.0"}, "The time must be written like 14:30 (from 00:00 to 23:59).", None),
    ("invalid", "2020-01-01T12:00:00+00:00 is in the past (now 2026-12-24T09:37:08+00:00)", {"field": "schedule.at"},
     "That time has already passed: choose a later one.", None),
    ("invalid", "no route from chair 2's pose to 'Garden': destination enclosed: no way leads there from the start, "
     'whatever the chair\'s size; give "force": true to store the routine anyway', {"field": "destination"},
     "No way leads from where Lily is to Garden, so the routine could not run.", None),
    ("invalid", "end_date 2027-01-01 is before start_date 2027-01-05", {"field": "end_date"},
     "The last day is before the first day.", None),
    ("invalid", "String should have at most 200 characters", {"field": "label"},
     "The name is too long: at most 200 characters.", None),
]
INTERNAL = re.compile(r"\bchair \d|\btrip \d|wss?://|https?://|\(\s*-?\d+(\.\d+)?,|pre-flight|\bpose\b|\blease\b|"
                      r"capacity|\bspots?\b|\"wait\"")


@pytest.fixture
def words_page(browser: Any) -> Any:
    context = browser.new_context()
    page = context.new_page()
    page.set_content("<!doctype html><html><body></body></html>")
    page.add_script_tag(path=str(STATIC_DIR / "words.js"))
    yield page
    context.close()


def test_every_reason_becomes_a_caregivers_sentence(words_page: Any) -> None:
    results = words_page.evaluate(
        """([cases, names]) => cases.map(([kind, text, extra]) => PlainWords.say(kind, text,
             {name: (id) => names[id] || null, ...extra}))""",
        [[list(case[:3]) for case in CASES], {str(k): v for k, v in NAMES.items()}],
    )
    for (kind, text, _, expected, offer), said in zip(CASES, results, strict=True):
        assert said["text"] == expected, (kind, text, said)
        assert said.get("offer") == offer, (kind, text, said)
        assert not INTERNAL.search(said["text"]), (kind, text, said)


def test_unknown_texts_are_tidied_not_quoted(words_page: Any) -> None:
    said = words_page.evaluate(
        """() => ['reason', 'waiting', 'refusal'].map((kind) => PlainWords.say(kind,
             'chair 7 did something new with its pose at (1.5, 2.5) via ws://10.0.0.7:9090/x', {status: 409}).text)"""
    )
    for text in said:
        assert not INTERNAL.search(text), text
        assert text[0].isupper() and text.endswith("."), text
    statuses = words_page.evaluate(
        "() => [PlainWords.tripStatus('running').label, PlainWords.tripStatus('failed').label,"
        " PlainWords.chairStatus('offline').label, PlainWords.tripStatus('weird').label]"
    )
    assert statuses == ["on its way", "did not arrive", "cannot be reached", "weird"]


def test_a_taken_place_offers_to_wait_for_it(open_page: Any, http: httpx.Client) -> None:
    from playwright.sync_api import expect

    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()
    chairs = []
    for name, y in (("Rose", 0.0), ("Lily", -1.5)):
        body = {"name": name, "floorplan_id": plan["id"], "pose": {"x": 0.0, "y": y, "theta": 0.0}}
        chairs.append(http.post("/chairs", json=body, headers=CAREGIVER).json())
    page, _ = open_page()
    sign_in(page, CAREGIVER_KEY)
    # Rose is parked on the Lounge's only place: sending Lily there is refused, in plain words, with an offer.
    page.locator("#send-panel").get_by_label("Chair", exact=True).select_option(str(chairs[1]["id"]))
    page.locator("#send-panel").get_by_label("Destination", exact=True).select_option("Lounge")
    page.get_by_role("button", name="Send", exact=True).click()
    feedback = page.locator("#send-feedback")
    expect(feedback).to_have_text("Lily was not sent. The only parking place at Lounge is taken — wait for it?")
    offer = page.get_by_role("button", name=re.compile("^Wait for a place at Lounge"))
    expect(offer).to_be_visible()
    offer.click()
    expect(offer).to_be_hidden()
    expect(feedback).to_contain_text("Lily is waiting to leave for Lounge")
    expect(feedback).to_contain_text("Waiting for a free parking place at Lounge.")
    trip = http.get("/trips", headers=VIEWER).json()["items"][0]
    assert trip["chair_id"] == chairs[1]["id"] and trip["status"] == "queued", trip
    assert trip["waiting_for"].startswith("waiting for a free spot at Lounge"), trip
    waiting = page.locator("#running-list .trip-waiting")
    expect(waiting).to_have_text("◔ Waiting for a free parking place at Lounge.")
    # Nothing on the page quotes the service's own terms.
    body = page.locator("main").inner_text()
    assert not INTERNAL.search(body), INTERNAL.search(body)
