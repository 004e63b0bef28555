"""Domain errors raised by the service layer and how they map to HTTP responses.

Service functions raise these instead of HTTP exceptions so the logic stays usable outside FastAPI
(the control plane, the demo loader); ``install_error_handlers`` turns them into 404/409/422 bodies.
"""

from __future__ import annotations

from collections.abc import Sequence

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError, DBAPIError, IntegrityError, PendingRollbackError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError

from floorplans.limits import excerpt
from service.db_guard import CommitUnconfirmed, public_text, unavailable_reason

Location = tuple[str | int, ...]


class ServiceError(Exception):
    status_code = 400

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class NotFoundError(ServiceError):
    status_code = 404


class ConflictError(ServiceError):
    """The request is valid but the current state forbids it (busy chair, plan in use, ...)."""

    status_code = 409


class InvalidInputError(ServiceError):
    """Well-formed input that fails a domain check; reported like pydantic's 422 with field locations."""

    status_code = 422

    def __init__(self, problems: Sequence[tuple[Location, str]]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(f"{'.'.join(map(str, loc))}: {msg}" for loc, msg in self.problems))

    @classmethod
    def at(cls, location: Location, message: str) -> InvalidInputError:
        return cls([(location, message)])


class UnavailableError(ServiceError):
    """Valid, but another party has not answered in time (another service process): 503, try again."""

    status_code = 503


def _service_error_response(request: Request, error: Exception) -> JSONResponse:
    assert isinstance(error, ServiceError)
    if isinstance(error, InvalidInputError):
        detail: object = [
            {"type": "value_error", "loc": list(location), "msg": message} for location, message in error.problems
        ]
    else:
        detail = error.message
    headers = {"Retry-After": str(RETRY_AFTER_S)} if error.status_code == 503 else None
    return JSONResponse(status_code=error.status_code, content={"detail": detail}, headers=headers)


#: Seconds a client is asked to wait before trying again when the database is busy.
RETRY_AFTER_S = 1


def _database_busy_response(request: Request, error: Exception) -> JSONResponse:
    """The database cannot be used just now (it refused the connection, did not answer in time, is locked or
    full, or no connection came free): 503 with Retry-After, saying so in words of our own, since libpq's
    messages name the database's host, port and user. Anything else (a broken schema, say) is a 500 that says
    what failed, without those details either."""
    reason = unavailable_reason(error)
    if reason is None:
        return JSONResponse(status_code=500, content={"detail": f"database error: {public_text(error)}"})
    detail = str(error) if isinstance(error, CommitUnconfirmed) else (
        f"the database cannot be used just now ({reason}); try again in {RETRY_AFTER_S} s")
    return JSONResponse(status_code=503, headers={"Retry-After": str(RETRY_AFTER_S)}, content={"detail": detail})


def _database_refused_response(request: Request, error: Exception) -> JSONResponse:
    """The database refused a value (PostgreSQL: too long for its column, out of range) or a row (a unique name
    or a reference taken by a request at the same moment). Inputs are bounded before they reach the database
    (``floorplans.limits``: lengths are counted after NFC, as stored), so this is a backstop: a 422 naming the
    body, or a 409 for a conflicting row — never a 500. The database's message is quoted as an excerpt."""
    text = excerpt(str(getattr(error, "orig", None) or error).splitlines()[0])
    if isinstance(error, IntegrityError):
        return JSONResponse(status_code=409, content={
            "detail": f"the change conflicts with the stored data, perhaps with a change made at the same moment "
                      f"({text}); read the current state and try again"})
    return JSONResponse(status_code=422, content={"detail": [{
        "type": "value_error", "loc": ["body"], "msg": f"a value does not fit the database ({text})"}]})


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ServiceError, _service_error_response)
    app.add_exception_handler(DataError, _database_refused_response)
    app.add_exception_handler(IntegrityError, _database_refused_response)
    # Every other database error (OperationalError, InterfaceError, a lost connection's PendingRollbackError, a
    # commit whose answer never came): 503 when it passes, else a 500 naming no host, port or user.
    for kind in (DBAPIError, PoolTimeoutError, PendingRollbackError, CommitUnconfirmed):
        app.add_exception_handler(kind, _database_busy_response)
