"""Every status code a route can answer, in the OpenAPI description, added in one place.

Routes document what is particular to them (404 for an unknown id, 409 for a busy chair); the answers that
come from the layers around every route — the key check, the body limit, validation, a busy database — are
added here, so that a client (or schemathesis) reading the description meets no undocumented status.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

_ERROR = {"application/json": {"schema": {"type": "object", "properties": {"detail": {}}}}}

#: Paths that need no key.
PUBLIC_PATHS = frozenset({"/healthz"})
READ_METHODS = frozenset({"get", "head", "options"})


_TEXT = {"text/plain": {"schema": {"type": "string"}}, **_ERROR}

#: What the HTTP layer answers before any route sees the request (service/http/http_guard.py, the body limit).
HTTP_LAYER_ANSWERS = {
    "400": "the request is not well-formed HTTP/1.1 (broken chunked framing, say); the connection is closed",
    "408": "the request's head did not arrive within HEADER_TIMEOUT_S of the connection opening (or of its "
           "last answer), or its body within BODY_TIMEOUT_S of its head; the connection is closed",
    "413": "the request's Content-Length (or its body as read) is longer than MAX_BODY_BYTES, on any method",
    "414": "the request line is longer than MAX_HEADER_BYTES; the connection is closed",
    "431": "the request head is longer than MAX_HEADER_BYTES, or has more than MAX_HEADER_COUNT header "
           "fields; the connection is closed",
}


def _response(description: str, content: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"description": description, "content": content or _ERROR}


def document_responses(app: FastAPI) -> None:
    """Replace ``app.openapi`` with one that adds the shared answers to every operation."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        for path, operations in schema.get("paths", {}).items():
            for method, operation in operations.items():
                if not isinstance(operation, dict) or "responses" not in operation:
                    continue
                responses = operation["responses"]
                for status, description in HTTP_LAYER_ANSWERS.items():
                    responses.setdefault(status, _response(description, _TEXT))
                if path in PUBLIC_PATHS:
                    continue
                responses.setdefault("401", _response("no key, or an unknown key (`Authorization: Bearer <key>`)"))
                if method not in READ_METHODS:
                    responses.setdefault("403", _response("a viewer key: this needs a caregiver key"))
                    # A row the database refuses (a name taken by a request at the same moment): see errors.py.
                    responses.setdefault("409", _response("the change conflicts with the stored data, perhaps "
                                                          "with a change made at the same moment; try again"))
                if operation.get("parameters") or "requestBody" in operation:
                    responses.setdefault("422", _response("a parameter or the body is not valid; `detail` names "
                                                          "the field"))
                responses.setdefault("503", _response(
                    "the database is busy or cannot be written; try again after `Retry-After` seconds"))
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
