"""Headless Chromium against the real server, for the dashboard's tests: fixtures and helpers.

The browser is Debian's /usr/bin/chromium driven by the Python playwright package (never `playwright
install`). The server is uvicorn in a subprocess on a free 127.0.0.1 port; the browser may load nothing
that is not served by it. Screenshots go to test-artifacts/ (gitignored); with
WHEELCHAIR_NAV_SAVE_SCREENSHOTS=1 the ones the README shows are written to docs/screenshots/ as well, as
small palette PNGs.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.settings import Settings

from .conftest import VIEWER
from .live_server import LiveServer
from .test_live_server import _env as live_env

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"
README_SCREENSHOTS = ROOT / "docs" / "screenshots"
# A 6 m trip takes about 7 s of wall time, long enough to watch it run: 35 s of chair time at the paper's speeds,
# about 10 s shaped (cruise 0.8 m/s; at 5x a shaped trip ended before the page drew its goal).
TIME_SCALE = 1.5 if Settings().speed_shaping else 5.0
TABLET_PORTRAIT = {"width": 768, "height": 1024}
TABLET_LANDSCAPE = {"width": 1024, "height": 768}
LAPTOP = {"width": 1366, "height": 768}
DESKTOP = {"width": 1920, "height": 1080}
PHONE_PORTRAIT = {"width": 390, "height": 844}
WAIT_MS = 30_000
FINAL = {"succeeded", "failed", "cancelled", "interrupted"}


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not CHROMIUM.exists():
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} is missing: .ci/run installs Debian's chromium package")
        pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium)")
    from playwright.sync_api import expect, sync_playwright

    expect.set_options(timeout=WAIT_MS)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, timeout=60_000)
        try:
            yield browser
        finally:
            browser.close()


def start_server(tmp_path: Path, **env: str) -> LiveServer:
    return LiveServer(tmp_path / "live.db", {**live_env(TIME_SCALE), **env}, tmp_path / "server.log").start()


@pytest.fixture
def server(tmp_path: Path) -> Iterator[LiveServer]:
    live = start_server(tmp_path)
    try:
        yield live
    finally:
        live.kill()


@pytest.fixture
def http(server: LiveServer) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=10.0) as client:
        yield client


class PageWatch:
    """Everything the page does on the network, and its script errors."""

    def __init__(self, server_url: str) -> None:
        self.server_url = server_url
        self.blocked: list[str] = []
        self.requests: list[tuple[float, str]] = []
        self.errors: list[str] = []

    def route(self, route: Any) -> None:
        url = route.request.url
        if url.startswith(self.server_url + "/") or url.startswith("data:") or url.startswith("blob:"):
            self.requests.append((time.monotonic(), url))
            route.continue_()
        else:  # the page must talk to its own server only
            self.blocked.append(url)
            route.abort()


@pytest.fixture
def open_page(browser: Any, server: LiveServer) -> Iterator[Any]:
    """``open_page(viewport, **context options)`` → (page, watch): a fresh browser context on the server's page."""
    contexts = []
    watches: list[PageWatch] = []

    def open_(
        viewport: dict[str, int] = TABLET_PORTRAIT, url: str | None = None, **options: Any
    ) -> tuple[Any, PageWatch]:
        base = url or server.url
        context = browser.new_context(viewport=viewport, device_scale_factor=1, has_touch=True, **options)
        context.set_default_timeout(WAIT_MS)
        watch = PageWatch(base)
        context.route("**/*", watch.route)
        page = context.new_page()
        page.on("pageerror", lambda error: watch.errors.append(str(error)))
        contexts.append(context)
        watches.append(watch)
        page.goto(base + "/")
        return page, watch

    yield open_
    for context in contexts:
        context.close()
    for watch in watches:
        assert watch.blocked == [], f"the page tried to reach other hosts: {watch.blocked}"
        assert watch.errors == [], f"script errors on the page: {watch.errors}"


def sign_in(page: Any, key: str) -> None:
    page.get_by_label("API key").fill(key)
    page.get_by_role("button", name="Sign in").click()


def wait_for_api(http: httpx.Client, trip_id: int, statuses: set[str], timeout_s: float = 30.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while True:
        trip = http.get(f"/trips/{trip_id}", headers=VIEWER).json()
        if trip["status"] in statuses:
            return trip
        assert time.monotonic() < deadline, f"trip still {trip['status']}: {trip}"
        time.sleep(0.1)


def screenshot(page: Any, name: str, *, full_page: bool = True, readme: bool = False) -> None:
    """Into test-artifacts/; with ``readme`` (and WHEELCHAIR_NAV_SAVE_SCREENSHOTS=1) also the README's copy."""
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / name
    page.screenshot(path=str(path), full_page=full_page)
    if readme and os.environ.get("WHEELCHAIR_NAV_SAVE_SCREENSHOTS") == "1":
        from PIL import Image

        README_SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        with Image.open(path) as image:
            # 64 colours are plenty for flat panels and a line drawing, and keep the file small.
            small = image.convert("RGB").quantize(colors=64, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
            small.save(README_SCREENSHOTS / name, optimize=True)
