"""FastAPI dependencies shared by the routers: the unit-of-work session and the app's long-lived parts."""

from __future__ import annotations

from collections.abc import AsyncIterator, Iterator
from typing import Annotated

from fastapi import Depends, Request
from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session

from service.control.client import ControlPlane
from service.db import unit_of_work


async def get_session(request: Request) -> AsyncIterator[Session]:
    """One unit of work per request: committed when the handler returns, rolled back when it raises.

    Async so that opening the session (no I/O yet) costs no trip to the thread pool; the commit or
    rollback, which does I/O, runs in the pool. Fewer thread hops per request keep the event loop,
    and with it the trips' control ticks, on time.
    """
    work = unit_of_work(request.app.state.session_factory)
    session = work.__enter__()
    try:
        yield session
    except BaseException as error:
        await run_in_threadpool(work.__exit__, type(error), error, error.__traceback__)
        raise
    await run_in_threadpool(work.__exit__, None, None, None)


def get_read_session(request: Request) -> Iterator[Session]:
    """A session for reads, opened and closed on a request thread (never on an event loop: a read that
    waits for a pooled connection must not hold up anything else). Nothing is written or committed."""
    session: Session = request.app.state.session_factory()
    try:
        yield session
    finally:
        session.close()


async def get_control_plane(request: Request) -> ControlPlane:
    control_plane: ControlPlane = request.app.state.control_plane
    return control_plane


# scope="function": commit before the response is sent, so a 2xx means the change is durable and a
# failed commit becomes a 500 instead of a success the client already saw.
SessionDep = Annotated[Session, Depends(get_session, scope="function")]
ReadSessionDep = Annotated[Session, Depends(get_read_session, scope="function")]
ControlPlaneDep = Annotated[ControlPlane, Depends(get_control_plane)]
