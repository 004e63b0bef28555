"""The dashboard: one page at ``/`` and its static files under ``/static/`` (plain files, no build step);
and the API's documentation pages, ``/docs`` (Swagger UI) and ``/redoc`` (ReDoc), with their scripts and styles
served by this process too.

The pages and their files need no key: they hold no data. The dashboard asks for an API key, keeps it in the
browser's ``sessionStorage`` and sends it as ``Authorization: Bearer`` to the API, which enforces it.
Everything is served from this process (the care home may have no internet): no CDN, no web fonts. FastAPI's
own documentation pages load Swagger UI and ReDoc from a CDN, so they are replaced by the same pages pointing
at the copies the ``fastapi-offline`` package ships (Swagger UI, ReDoc, under their own licences).
"""

from __future__ import annotations

import importlib.resources
import logging
from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles
from starlette.routing import BaseRoute

log = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).parent.parent / "static"

# The page loads only its own files and talks only to its own origin; inline script and style are not
# needed, so a reflected or stored string (a chair name, a trip reason) can never run as code.
CONTENT_SECURITY_POLICY = "; ".join(
    [
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self'",
        "img-src 'self' blob: data:",
        "connect-src 'self'",
        "object-src 'none'",
        "base-uri 'none'",
        "form-action 'self'",
        "frame-ancestors 'none'",
    ]
)
PAGE_HEADERS = {
    "Content-Security-Policy": CONTENT_SECURITY_POLICY,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    # The page is tiny and changes with the service: always revalidate (ETag/Last-Modified make it cheap).
    "Cache-Control": "no-cache",
}


#: Where the documentation pages' scripts, styles and icon are served.
DOCS_ASSETS_URL = "/docs/assets"
# The documentation pages start Swagger UI / ReDoc with an inline script (FastAPI's page), and ReDoc runs a
# worker from a blob; nothing may come from anywhere but this service.
DOCS_CONTENT_SECURITY_POLICY = "; ".join(
    [
        "default-src 'self'",
        "script-src 'self' 'unsafe-inline' blob:",
        "style-src 'self' 'unsafe-inline'",
        "img-src 'self' data: blob:",
        "font-src 'self' data:",
        "worker-src 'self' blob:",
        "connect-src 'self'",
        "object-src 'none'",
        "base-uri 'none'",
        "frame-ancestors 'none'",
    ]
)
DOCS_HEADERS = {
    "Content-Security-Policy": DOCS_CONTENT_SECURITY_POLICY,
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}


class _StaticFiles(StaticFiles):
    """StaticFiles with the page's security and caching headers on every file."""

    def file_response(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        response = super().file_response(*args, **kwargs)
        response.headers.update(PAGE_HEADERS)
        return response


def mount_dashboard(app: FastAPI) -> None:
    """Serve the dashboard page at ``/`` and ``service/static/`` at ``/static/`` (no auth on either)."""
    if not (STATIC_DIR / "index.html").is_file():  # pragma: no cover - a broken installation
        raise RuntimeError(f"dashboard files missing: {STATIC_DIR / 'index.html'}")

    async def dashboard_page() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", media_type="text/html", headers=PAGE_HEADERS)

    app.add_api_route("/", dashboard_page, methods=["GET"], include_in_schema=False)
    app.mount("/static", _StaticFiles(directory=STATIC_DIR), name="static")
    serve_docs_offline(app)


def docs_assets_dir() -> Path | None:
    """The folder of Swagger UI's and ReDoc's files in the installed ``fastapi-offline`` package, if any."""
    try:
        folder = importlib.resources.files("fastapi_offline") / "static"
    except ModuleNotFoundError:
        return None
    path = Path(str(folder))
    return path if (path / "swagger-ui-bundle.js").is_file() and (path / "redoc.standalone.js").is_file() else None


def serve_docs_offline(app: FastAPI) -> None:
    """Replace FastAPI's ``/docs``, its OAuth2 redirect and ``/redoc`` by pages that load their files from this
    service (the routes FastAPI added for them are taken out, the OpenAPI description stays where it is)."""
    assets = docs_assets_dir()
    if assets is None:  # pragma: no cover - a broken installation
        log.warning("fastapi-offline is not installed: /docs and /redoc load Swagger UI and ReDoc from a CDN")
        return
    docs_url, redoc_url, redirect_url = app.docs_url, app.redoc_url, app.swagger_ui_oauth2_redirect_url
    replaced = {url for url in (docs_url, redoc_url, redirect_url) if url}
    app.router.routes[:] = [route for route in app.router.routes if not _serves(route, replaced)]
    openapi_url = app.openapi_url or "/openapi.json"
    favicon = f"{DOCS_ASSETS_URL}/favicon.png"

    def swagger_page() -> HTMLResponse:
        page = get_swagger_ui_html(
            openapi_url=openapi_url,
            title=f"{app.title} - API",
            oauth2_redirect_url=redirect_url,
            swagger_js_url=f"{DOCS_ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{DOCS_ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=favicon,
            # No badge fetched from validator.swagger.io.
            swagger_ui_parameters={**(app.swagger_ui_parameters or {}), "validatorUrl": None},
        )
        page.headers.update(DOCS_HEADERS)
        return page

    def redirect_page() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    def redoc_page() -> HTMLResponse:
        page = get_redoc_html(openapi_url=openapi_url, title=f"{app.title} - API", with_google_fonts=False,
                              redoc_js_url=f"{DOCS_ASSETS_URL}/redoc.standalone.js", redoc_favicon_url=favicon)
        page.headers.update(DOCS_HEADERS)
        return page

    if docs_url:
        app.add_api_route(docs_url, swagger_page, methods=["GET"], include_in_schema=False)
        if redirect_url:
            app.add_api_route(redirect_url, redirect_page, methods=["GET"], include_in_schema=False)
    if redoc_url:
        app.add_api_route(redoc_url, redoc_page, methods=["GET"], include_in_schema=False)
    app.mount(DOCS_ASSETS_URL, StaticFiles(directory=assets), name="docs-assets")


def _serves(route: BaseRoute, paths: set[str]) -> bool:
    return getattr(route, "path", None) in paths
