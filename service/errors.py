"""Domain errors raised by the service layer and how they map to HTTP responses.

Service functions raise these instead of HTTP exceptions so the logic stays usable outside FastAPI
(the runner, the demo loader); ``install_error_handlers`` turns them into 404/409/422 bodies.
"""

from __future__ import annotations

from collections.abc import Sequence

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeoutError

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


def _service_error_response(request: Request, error: Exception) -> JSONResponse:
    assert isinstance(error, ServiceError)
    if isinstance(error, InvalidInputError):
        detail: object = [
            {"type": "value_error", "loc": list(location), "msg": message} for location, message in error.problems
        ]
    else:
        detail = error.message
    return JSONResponse(status_code=error.status_code, content={"detail": detail})


#: Seconds a client is asked to wait before trying again when the database is busy.
RETRY_AFTER_S = 1


def _database_busy_response(request: Request, error: Exception) -> JSONResponse:
    """A request that could not get a connection in time, or met a locked/full database: 503, try again."""
    text = str(getattr(error, "orig", None) or error).splitlines()[0][:120]
    if isinstance(error, OperationalError) and not any(word in text for word in ("locked", "busy", "full")):
        # Not a passing condition (a broken schema, say): a 500 that says so.
        return JSONResponse(status_code=500, content={"detail": f"database error: {text}"})
    return JSONResponse(status_code=503, headers={"Retry-After": str(RETRY_AFTER_S)},
                        content={"detail": f"the database is busy ({text}); try again in {RETRY_AFTER_S} s"})


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ServiceError, _service_error_response)
    app.add_exception_handler(PoolTimeoutError, _database_busy_response)
    app.add_exception_handler(OperationalError, _database_busy_response)
