"""The dashboard: one page at ``/`` and its static files under ``/static/`` (plain files, no build step).

The page and its files need no key: they hold no data. The page asks for an API key, keeps it in the
browser's ``sessionStorage`` and sends it as ``Authorization: Bearer`` to the API, which enforces it.
Everything is served from this process (the care home may have no internet): no CDN, no web fonts.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

STATIC_DIR = Path(__file__).parent / "static"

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
