"""The dashboard page: its files over HTTP, and the page itself in headless Chromium against the real server
(fixtures in tests/service/browser.py)."""

# The fixtures are imported from tests/service/browser.py, and a test naming one as its argument redefines it.
# ruff: noqa: F811

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.http.dashboard import STATIC_DIR
from service.settings import Settings

from .browser import (  # noqa: F401 - fixtures
    FINAL,
    PHONE_PORTRAIT,
    TABLET_PORTRAIT,
    browser,
    http,
    open_page,
    screenshot,
    server,
    sign_in,
    wait_for_api,
)
from .conftest import CAREGIVER, CAREGIVER_KEY, VIEWER, VIEWER_KEY, corridor_plan
from .live_server import LiveServer

pytestmark = pytest.mark.live

CAREGIVER_BUTTONS = ("Send", "Cancel trip", "Emergency stop", "Release", "Acknowledge")


# ----- the page's files over HTTP (no browser) ------------------------------------------------------


@pytest.fixture
def page_client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        yield client


def test_page_and_files_need_no_key(page_client: TestClient) -> None:
    page = page_client.get("/")
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert "default-src 'self'" in page.headers["content-security-policy"]
    assert re.search(r'<label for="api-key">API key</label>', page.text)
    for name, media_type in (("app.js", "javascript"), ("style.css", "text/css")):
        response = page_client.get(f"/static/{name}")
        assert response.status_code == 200, name
        assert media_type in response.headers["content-type"]
        assert "default-src 'self'" in response.headers["content-security-policy"]
    # The data stays behind the key.
    assert page_client.get("/chairs").status_code == 401
    assert page_client.get("/chairs", headers=VIEWER).status_code == 200


def test_static_files_stay_in_their_folder(page_client: TestClient) -> None:
    for path in ("/static/../auth.py", "/static/%2e%2e/auth.py", "/static/missing.js"):
        assert page_client.get(path).status_code == 404, path


def test_no_external_resources() -> None:
    # Everything is served locally: no CDN, web font or analytics URL in the page's files.
    allowed = {"http://www.w3.org/2000/svg"}
    for path in STATIC_DIR.iterdir():
        urls = set(re.findall(r"(?:https?:)?//[\w.-]+\.[a-z]{2,}[^\s\"'`)]*", path.read_text()))
        assert urls <= allowed, f"{path.name}: {urls - allowed}"


def test_whoami_says_the_role(page_client: TestClient) -> None:
    assert page_client.get("/auth/whoami", headers=CAREGIVER).json() == {"role": "caregiver"}
    assert page_client.get("/auth/whoami", headers=VIEWER).json() == {"role": "viewer"}
    assert page_client.get("/auth/whoami").status_code == 401


# ----- the page in headless Chromium against the real server ----------------------------------------


@pytest.fixture
def floor(http: httpx.Client) -> dict[str, Any]:
    """The corridor plan with chair-1 at the Lounge and chair-2 beside it."""
    plan = http.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
    assert plan.status_code == 201, plan.text
    chairs = []
    for name, y in (("chair-1", 0.0), ("chair-2", -1.5)):
        chair = http.post(
            "/chairs",
            json={"name": name, "floorplan_id": plan.json()["id"], "pose": {"x": 0.0, "y": y, "theta": 0.0}},
            headers=CAREGIVER,
        )
        assert chair.status_code == 201, chair.text
        chairs.append(chair.json())
    return {"plan": plan.json(), "chairs": chairs}


def test_viewer_watches_a_trip_run_and_succeed(
    open_page: Any, http: httpx.Client, floor: dict[str, Any], server: LiveServer
) -> None:
    from playwright.sync_api import expect

    page, watch = open_page()
    expect(page.get_by_label("API key")).to_be_visible()
    sign_in(page, "not-a-key")
    expect(page.locator("#sign-in-error")).to_contain_text("not accepted")

    sign_in(page, VIEWER_KEY)
    expect(page.locator("#role-badge")).to_have_text(re.compile(r"Viewer"))
    plan = floor["plan"]
    expect(page.locator("#floor-title")).to_have_text(f"Floor plan: {plan['name']}")
    # The floor plan to scale: every obstacle, wall and destination, and both chairs.
    expect(page.locator("#map .obstacle")).to_have_count(len(plan["obstacles"]))
    expect(page.locator("#map .wall")).to_have_count(len(plan["walls"]))
    expect(page.locator("#map .destination")).to_have_count(len(plan["destinations"]))
    assert page.locator("#map .obstacle").first.locator("title").text_content().startswith("armchair")
    chair = floor["chairs"][0]
    chair_on_map = page.locator(f'#map .chair[data-chair-id="{chair["id"]}"]')
    expect(chair_on_map).to_be_visible()
    assert float(chair_on_map.locator(".chair-disk").get_attribute("r")) == pytest.approx(chair["protective_radius"])
    card = page.locator(f'#chair-list [data-chair-id="{chair["id"]}"]')
    expect(card).to_contain_text("chair-1")
    expect(card.locator(".status")).to_have_text(re.compile(r"idle"))
    # A viewer key sees no button that the service would refuse.
    expect(page.locator("#send-panel")).to_be_hidden()
    for name in CAREGIVER_BUTTONS:
        expect(page.get_by_role("button", name=name)).to_have_count(0)
    # The service has an agenda: the upcoming block shows it (nothing planned on this test floor).
    expect(page.locator("#upcoming-block")).to_be_visible()
    expect(page.locator("#upcoming-block")).to_contain_text("Nothing planned today")

    # Polled at least once a second.
    since = time.monotonic()
    page.wait_for_timeout(3500)
    polls = [url for at, url in watch.requests if at >= since and url.endswith("/live")]
    assert len(polls) >= 3, polls

    trip_id = http.post(
        "/navigate", json={"chair_id": chair["id"], "destination": "Dining room"}, headers=CAREGIVER
    ).json()["trip_id"]
    running = page.locator(f'#running-list [data-trip-id="{trip_id}"]')
    expect(running.locator(".trip-status")).to_have_text(re.compile("on its way"))
    expect(card.locator(".status")).to_have_text(re.compile("on a trip"))
    expect(card.locator("progress")).to_be_visible()
    expect(card.locator(".eta")).to_contain_text("ETA")
    path = page.locator(f'#map polyline.path[data-trip-id="{trip_id}"]')
    expect(path).to_have_count(1)
    page.wait_for_function(
        "id => (document.querySelector(`#map polyline[data-trip-id='${id}']`)?.points.length || 0) > 5", arg=trip_id
    )
    expect(page.locator(f'#map .goal[data-trip-id="{trip_id}"]')).to_have_count(1)
    page.wait_for_function(  # half-way, for the screenshot
        "() => (document.querySelector('#chair-list progress')?.value || 0) >= 40 || !document.querySelector("
        "'#chair-list progress')"
    )
    screenshot(page, "dashboard-running.png")

    finished = page.locator(f'#recent-list [data-trip-id="{trip_id}"]')
    expect(finished.locator(".trip-status")).to_have_text(re.compile("arrived"))
    expect(running).to_have_count(0)
    expect(card.locator(".status")).to_have_text(re.compile("idle"))
    trip = http.get(f"/trips/{trip_id}", headers=VIEWER).json()
    assert trip["status"] == "succeeded"
    # The chair on the map stands where the service says it stopped.
    page.wait_for_function(
        "([id, x]) => Math.abs(Number(document.querySelector(`#map .chair[data-chair-id='${id}'] .chair-disk`)"
        ".getAttribute('cx')) - x) < 1e-6",
        arg=[chair["id"], trip["pose"]["x"]],
    )
    for name in CAREGIVER_BUTTONS:
        expect(page.get_by_role("button", name=name)).to_have_count(0)
    screenshot(page, "dashboard.png")

    # The key lives in sessionStorage: a reload stays signed in; signing out forgets it.
    page.reload()
    expect(page.locator("#role-badge")).to_have_text(re.compile(r"Viewer"))
    page.get_by_role("button", name="Sign out").click()
    expect(page.get_by_label("API key")).to_be_visible()
    assert page.evaluate("Object.keys(sessionStorage).filter(k => k.includes('api-key'))") == []
    # Another key in the same tab gets its own role's view.
    sign_in(page, CAREGIVER_KEY)
    expect(page.locator("#role-badge")).to_have_text(re.compile(r"Caregiver"))
    expect(page.get_by_role("button", name="Send", exact=True)).to_be_visible()
    expect(page.locator("#chair-list .card")).to_have_count(2)


def test_caregiver_sends_cancels_stops_and_releases_from_the_page(
    open_page: Any, http: httpx.Client, floor: dict[str, Any]
) -> None:
    from playwright.sync_api import expect

    page, _ = open_page()
    sign_in(page, CAREGIVER_KEY)
    expect(page.locator("#role-badge")).to_have_text(re.compile(r"Caregiver"))
    first, second = floor["chairs"]
    card = page.locator(f'#chair-list [data-chair-id="{first["id"]}"]')
    expect(card.locator(".status")).to_have_text(re.compile("idle"))

    # Send chair-1 to the dining room from the page and watch it run and arrive.
    page.locator("#send-panel").get_by_label("Chair", exact=True).select_option(label="chair-1 (idle)")
    page.locator("#send-panel").get_by_label("Destination", exact=True).select_option("Dining room")
    page.get_by_role("button", name="Send", exact=True).click()
    expect(page.locator("#send-feedback")).to_contain_text("on its way to Dining room")
    trips = http.get("/trips", headers=VIEWER).json()["items"]
    assert len(trips) == 1 and trips[0]["chair_id"] == first["id"]
    assert trips[0]["destination"]["name"] == "Dining room" and trips[0]["source"] == "adhoc"
    trip_id = trips[0]["id"]
    running = page.locator(f'#running-list [data-trip-id="{trip_id}"] .trip-status')
    expect(running).to_have_text(re.compile("on its way"))
    expect(card.locator(".status")).to_have_text(re.compile("on a trip"))
    screenshot(page, "dashboard-caregiver-running.png")
    expect(page.locator(f'#recent-list [data-trip-id="{trip_id}"] .trip-status')).to_have_text(re.compile("arrived"))
    assert wait_for_api(http, trip_id, FINAL)["status"] == "succeeded"

    # Send it back and cancel the trip from its card.
    expect(card.locator(".status")).to_have_text(re.compile("idle"))
    page.locator("#send-panel").get_by_label("Chair", exact=True).select_option(label="chair-1 (idle)")
    page.locator("#send-panel").get_by_label("Destination", exact=True).select_option("Lounge")
    page.get_by_role("button", name="Send", exact=True).click()
    expect(page.locator("#send-feedback")).to_contain_text("on its way to Lounge")
    card.get_by_role("button", name="Cancel trip").click()
    expect(page.locator("#action-feedback")).to_contain_text("cancelled")
    back_id = http.get("/trips", headers=VIEWER).json()["items"][0]["id"]
    cancelled = page.locator(f'#recent-list [data-trip-id="{back_id}"]')
    expect(cancelled.locator(".trip-status")).to_have_text(re.compile("cancelled"))
    expect(cancelled).to_contain_text("A caregiver cancelled the trip.")
    assert http.get(f"/trips/{back_id}", headers=VIEWER).json()["status"] == "cancelled"

    # Emergency stop chair-2, then release it.
    other = page.locator(f'#chair-list [data-chair-id="{second["id"]}"]')
    expect(other.get_by_role("button", name="Release")).to_be_hidden()
    other.get_by_role("button", name="Emergency stop").click()
    expect(other.locator(".status")).to_have_text(re.compile("stopped"))
    expect(other.locator(".status-reason")).to_contain_text("stopped from the dashboard")
    expect(other.get_by_role("button", name="Emergency stop")).to_be_hidden()
    expect(page.locator("#send-chair option", has_text="chair-2")).to_be_disabled()
    assert http.get(f"/chairs/{second['id']}", headers=VIEWER).json()["status"] == "stopped"
    screenshot(page, "dashboard-caregiver-stopped.png")
    other.get_by_role("button", name="Release").click()
    expect(other.locator(".status")).to_have_text(re.compile("idle"))
    assert http.get(f"/chairs/{second['id']}", headers=VIEWER).json()["status"] == "idle"


def test_trip_report_opens_from_the_page(open_page: Any, http: httpx.Client, floor: dict[str, Any]) -> None:
    from playwright.sync_api import expect

    chair = floor["chairs"][0]
    trip_id = http.post(
        "/navigate", json={"chair_id": chair["id"], "destination": "Dining room"}, headers=CAREGIVER
    ).json()["trip_id"]
    assert wait_for_api(http, trip_id, FINAL)["status"] == "succeeded"
    page, _ = open_page()
    sign_in(page, VIEWER_KEY)
    item = page.locator(f'#recent-list [data-trip-id="{trip_id}"]')
    item.get_by_role("button", name="Report of chair-1's trip to Dining room").click()
    dialog = page.locator("#report-dialog")
    expect(dialog).to_be_visible()
    image = dialog.locator("#report-image")
    expect(image).to_be_visible(timeout=60_000)
    page.wait_for_function("() => document.querySelector('#report-image').naturalWidth > 500")
    expect(dialog.locator("#report-status")).to_have_text("")
    screenshot(page, "dashboard-report.png")
    dialog.get_by_role("button", name="Close").click()
    expect(dialog).to_be_hidden()


def test_phone_portrait_layout(open_page: Any, floor: dict[str, Any]) -> None:
    from playwright.sync_api import expect

    page, _ = open_page(PHONE_PORTRAIT)
    sign_in(page, CAREGIVER_KEY)
    expect(page.locator("#map .chair")).to_have_count(2)
    # One column, nothing wider than the screen, touch targets at least 44 px high.
    assert page.evaluate("document.documentElement.scrollWidth") <= PHONE_PORTRAIT["width"]
    for name in ("Send", "Emergency stop", "Sign out"):
        box = page.get_by_role("button", name=name).first.bounding_box()
        assert box is not None and box["height"] >= 44, (name, box)
        assert box["x"] >= 0 and box["x"] + box["width"] <= PHONE_PORTRAIT["width"], (name, box)
    screenshot(page, "dashboard-phone.png")


def test_without_whoami_the_page_stays_read_only(open_page: Any, floor: dict[str, Any]) -> None:
    from playwright.sync_api import expect

    page, _ = open_page()
    # A service without GET /auth/whoami: the page cannot tell the role, so it offers nothing it might refuse.
    page.route("**/auth/whoami", lambda route: route.fulfill(status=404, json={"detail": "Not Found"}))
    sign_in(page, CAREGIVER_KEY)
    expect(page.locator("#role-note")).to_contain_text("did not say what this key may do")
    expect(page.locator("#map .chair")).to_have_count(2)
    for name in CAREGIVER_BUTTONS:
        expect(page.get_by_role("button", name=name)).to_have_count(0)


def test_the_page_greys_out_while_the_service_is_stopped_and_recovers(
    open_page: Any, server: LiveServer, floor: dict[str, Any]
) -> None:
    from playwright.sync_api import expect

    page, _ = open_page()
    sign_in(page, CAREGIVER_KEY)
    expect(page.locator("#connection")).to_have_text("✓ live")
    send = page.get_by_role("button", name="Send", exact=True)
    expect(send).to_be_enabled()
    server.kill()
    expect(page.locator("body")).to_have_attribute("data-connection", "down")
    expect(page.locator("#connection")).to_contain_text("not answering")
    expect(page.locator("#offline-banner")).to_be_visible()
    expect(page.locator("#offline-banner")).to_contain_text("Buttons are off")
    # The last known state stays on screen, greyed, and nothing can be pressed.
    expect(page.locator("#map .chair")).to_have_count(2)
    assert page.evaluate("getComputedStyle(document.querySelector('main')).filter").startswith("grayscale")
    live_controls = page.evaluate(
        "Array.from(document.querySelectorAll('main button, main select, main input'))"
        ".filter((n) => !n.disabled && n.offsetParent !== null).map((n) => n.textContent || n.id)"
    )
    assert live_controls == []
    screenshot(page, "dashboard-unreachable.png", full_page=False)
    server.start()
    expect(page.locator("body")).to_have_attribute("data-connection", "live")
    expect(page.locator("#connection")).to_have_text("✓ live")
    expect(page.locator("#offline-banner")).to_be_hidden()
    expect(send).to_be_enabled()
    card = page.locator(f'#chair-list [data-chair-id="{floor["chairs"][1]["id"]}"]')
    expect(card.get_by_role("button", name="Emergency stop")).to_be_enabled()


def test_a_send_that_fails_says_so(open_page: Any, http: httpx.Client, floor: dict[str, Any]) -> None:
    from playwright.sync_api import expect

    # The Garden is walled in: the trip is accepted, its pre-flight finds no way, and it fails at once.
    page, _ = open_page()
    sign_in(page, CAREGIVER_KEY)
    page.locator("#send-panel").get_by_label("Chair", exact=True).select_option(label="chair-1 (idle)")
    page.locator("#send-panel").get_by_label("Destination", exact=True).select_option("Garden")
    page.get_by_role("button", name="Send", exact=True).click()
    feedback = page.locator("#send-feedback")
    expect(feedback).to_have_attribute("data-tone", "error")
    expect(feedback).to_contain_text("did not get to Garden")
    assert "on its way" not in feedback.inner_text()
    trip = http.get("/trips", headers=VIEWER).json()["items"][0]
    assert trip["status"] == "failed" and trip["destination"]["name"] == "Garden"
    page.wait_for_timeout(1500)  # later polls do not bring back a hopeful message
    expect(feedback).to_have_attribute("data-tone", "error")


def test_spots_and_a_waiting_chair_are_drawn_with_what_it_waits_for(open_page: Any, http: httpx.Client) -> None:
    from playwright.sync_api import expect

    from .test_fleet_service import two_rooms

    plan = http.post("/floorplans", json=two_rooms(), headers=CAREGIVER).json()
    chairs = []
    for name, (x, y, theta) in (("west-1", (5.0, 4.0, 0.0)), ("east-1", (9.0, 4.3, 3.14))):
        body = {"name": name, "floorplan_id": plan["id"], "pose": {"x": x, "y": y, "theta": theta}}
        chairs.append(http.post("/chairs", json=body, headers=CAREGIVER).json())
    page, _ = open_page()
    sign_in(page, VIEWER_KEY)
    # Every spot (the West room's point counts as its one spot), all free to begin with.
    spots = page.locator("#map .spot")
    expect(spots).to_have_count(3)
    expect(page.locator('#map .spot[data-state="free"]')).to_have_count(3)
    # Send them through the one door in opposite directions: one waits, and the page says for what.
    going_east = http.post("/navigate", json={"chair_id": chairs[0]["id"], "destination": "East room"},
                           headers=CAREGIVER).json()["trip_id"]
    http.post("/navigate", json={"chair_id": chairs[1]["id"], "destination": "West room"}, headers=CAREGIVER)
    claimed = page.locator('#map .spot[data-destination="East room"][data-index="0"]')
    expect(claimed).to_have_attribute("data-state", re.compile("claimed|occupied"))
    waiting = page.locator("#map .chair.chair-waiting")
    expect(waiting).to_have_count(1)
    expect(waiting.locator(".chair-label")).to_contain_text("(waiting)")
    expect(page.locator("#running-list .trip-waiting")).to_contain_text(re.compile(r"Waiting for (west|east)-1"))
    screenshot(page, "dashboard-waiting.png")
    assert wait_for_api(http, going_east, FINAL, timeout_s=60)["status"] == "succeeded"
    expect(page.locator('#map .spot[data-destination="East room"][data-index="0"]')).to_have_attribute(
        "data-state", "occupied")


def test_a_plan_warning_is_shown_above_the_map(open_page: Any, floor: dict[str, Any]) -> None:
    from playwright.sync_api import expect

    # The corridor plan's Garden is walled in (a destination its chair can never reach is flagged).
    page, _ = open_page()
    sign_in(page, VIEWER_KEY)
    warnings = page.locator("#plan-warnings")
    expect(warnings).to_be_visible()
    expect(warnings).to_contain_text("'Garden' cannot be reached")
