"""Small bounded pools for the requests that walk schedules, so that they cannot take every request thread.

Walking a schedule is pure Python: it holds the interpreter lock while it runs, and a request thread for as
long. The request threads are as many as the database connections (DB_POOL_SIZE, 16), so a burst of costly
agenda reads once held all of them and ``/readyz`` went unanswered for minutes. Each gate lets at most
``slots`` of its requests run at once; up to ``queue`` more wait for a slot on the event loop (holding no
thread and no connection) for at most ``wait_s``; past that, or with the queue full, the request is answered
503 with Retry-After (``service.errors.UnavailableError``) at once. Every other request keeps its threads.

Two gates, so that a caregiver's slow changes (a routine's ETA is a pre-flight, seconds on a large plan) do
not hold up viewers' reads, and the other way round:

* ``reads``: ``GET /agenda`` and ``GET /routines``;
* ``changes``: ``POST /routines``, ``PATCH /routines/{id}`` and ``POST /routines/{id}/skip``.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

from fastapi import FastAPI, Request

from service.errors import RETRY_AFTER_S, UnavailableError


@dataclass(frozen=True)
class GateSize:
    slots: int  # requests that run at once
    queue: int  # requests that may wait for a slot besides
    wait_s: float  # the longest a request waits for its slot, s


#: The gates' sizes: two slots each (the machine the service is sized for has two cores; the control plane,
#: pre-flights and reports have processes of their own), queues long enough for a dashboard's page loads.
GATE_SIZES = {
    "reads": GateSize(slots=2, queue=16, wait_s=5.0),
    "changes": GateSize(slots=2, queue=16, wait_s=30.0),  # an ETA ahead may take its pre-flight budget
}
#: How the refusal words what was busy.
_WORK = {"reads": "agenda and routine reads", "changes": "routine changes"}


class WorkGate:
    """At most ``slots`` requests at once, ``queue`` more waiting; the rest refused (503 + Retry-After).

    Entered and left on the event loop only (a dependency of the route, not its thread), so its counts need
    no lock. A new event loop (a test's second client of one app) starts it afresh.
    """

    def __init__(self, what: str, slots: int, queue: int, wait_s: float) -> None:
        self.what = what
        self.slots = slots
        self.queue = queue
        self.wait_s = wait_s
        self._loop: asyncio.AbstractEventLoop | None = None
        self._semaphore = asyncio.Semaphore(slots)
        self._admitted = 0  # running or waiting

    @property
    def admitted(self) -> int:
        """Requests running or waiting for a slot now."""
        return self._admitted

    def _busy(self, why: str) -> UnavailableError:
        return UnavailableError(
            f"the service is busy with {_WORK.get(self.what, self.what)} ({why}); try again in {RETRY_AFTER_S} s"
        )

    def _bind(self) -> None:
        loop = asyncio.get_running_loop()
        if self._loop is not loop:
            self._loop, self._semaphore, self._admitted = loop, asyncio.Semaphore(self.slots), 0

    async def enter(self) -> None:
        """Take a slot, waiting in the queue if there is room; UnavailableError when there is none in time."""
        self._bind()
        if self._admitted >= self.slots + self.queue:
            raise self._busy(f"{self.slots} running and {self.queue} waiting")
        self._admitted += 1
        try:
            await asyncio.wait_for(self._semaphore.acquire(), self.wait_s)
        except TimeoutError:
            self._admitted -= 1
            raise self._busy(f"no slot came free within {self.wait_s:g} s") from None
        except BaseException:  # the client went away while it waited
            self._admitted -= 1
            raise

    def leave(self) -> None:
        self._semaphore.release()
        self._admitted -= 1


def gate(app: FastAPI, name: str) -> WorkGate:
    """The app's gate ``name`` (made on first use, sized by GATE_SIZES)."""
    attribute = f"work_gate_{name}"
    found: WorkGate | None = getattr(app.state, attribute, None)
    if found is None:
        size = GATE_SIZES[name]
        found = WorkGate(name, size.slots, size.queue, size.wait_s)
        setattr(app.state, attribute, found)
    return found


def through(name: str) -> Callable[[Request], AsyncIterator[None]]:
    """A route dependency that runs the request through the gate ``name`` (slot taken before the handler's
    thread and session, given back when the handler returns)."""

    async def dependency(request: Request) -> AsyncIterator[None]:
        work_gate = gate(request.app, name)
        await work_gate.enter()
        try:
            yield
        finally:
            work_gate.leave()

    return dependency
