"""/docs (Swagger UI) and /redoc (ReDoc) work without internet: their scripts and styles are served by the service
(the fastapi-offline package's copies), checked in Chromium with every request off the loopback refused."""

# The fixtures are imported from tests/service/browser.py, and a test naming one as its argument redefines it.
# ruff: noqa: F811

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings

from .browser import browser, open_page, server  # noqa: F401 - fixtures

pytestmark = pytest.mark.live


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as test_client:
        yield test_client


def test_docs_pages_name_only_local_files(client: TestClient) -> None:
    for path in ("/docs", "/redoc"):
        page = client.get(path)
        assert page.status_code == 200, path
        assert page.headers["content-type"].startswith("text/html")
        assert "default-src 'self'" in page.headers["content-security-policy"]
        assert not re.search(r"(src|href)=\"?https?://", page.text), page.text
        for asset in re.findall(r"(/docs/assets/[\w.-]+)", page.text):
            answer = client.get(asset)
            assert answer.status_code == 200, asset
    assert client.get("/docs/assets/swagger-ui-bundle.js").headers["content-type"].startswith(
        ("application/javascript", "text/javascript"))
    assert client.get("/docs/oauth2-redirect").status_code == 200
    # The API's description is where it was, and the documentation pages are not in it.
    spec = client.get("/openapi.json").json()
    assert "/navigate" in spec["paths"]
    assert not any(path.startswith(("/docs", "/redoc")) for path in spec["paths"])


def test_swagger_ui_and_redoc_render_with_the_network_blocked(open_page: Any) -> None:
    from playwright.sync_api import expect

    # open_page's watch refuses (and records) every request that is not to the service on 127.0.0.1.
    page, watch = open_page(url=None)
    page.goto(page.url.rstrip("/") + "/docs")
    expect(page.locator(".swagger-ui .info .title")).to_contain_text("wheelchair-nav")
    expect(page.locator(".opblock-summary-path", has_text="/navigate").first).to_be_visible()
    page.goto(page.url.replace("/docs", "/redoc"))
    expect(page.locator("h1", has_text="wheelchair-nav").first).to_be_visible()
    expect(page.get_by_text("/navigate").first).to_be_attached()
    assert watch.blocked == []
    assert any(url.endswith("/docs/assets/redoc.standalone.js") for _, url in watch.requests)
