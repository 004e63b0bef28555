"""Control capacity: how many chairs one control plane lets drive at once, who goes next, and the loans that
keep a full control plane from locking itself.

Past its capacity every chair's ticks would come late, so a trip whose pre-flight passed waits in its place —
first come first served — rather than slow the chairs already moving. The limit is MAX_DRIVING_CHAIRS, or
fewer where the ticks' measured work per chair would take more than CONTROL_LOAD_LIMIT of the control period.

**Loans.** A chair waiting for capacity stands where it is. If a driving chair waits for it to move out of the
way (the fleet's ``waiting_chair``), neither would ever move again: the driving one holds the room the other
needs. The waiting chair commands zero while it waits, so the queued trip is let through on its room — the
chairs that move stay within the limit. One loan per lender; a loan ends with either trip.

Everything here runs on the control plane's loop.
"""

from __future__ import annotations

import asyncio
import collections
import logging
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from service.control.floor import ActiveTrip
    from service.control.metrics import ControlPlaneMetrics
    from service.settings import Settings

log = logging.getLogger(__name__)

#: How often the queue looks again for room that opened without a trip ending, s.
CAPACITY_RETRY_S = 0.1
#: What a trip waiting here says it waits for (the start of its ``waiting_for``).
WAITING_FOR_CAPACITY = "waiting for control capacity"


class ControlCapacity:
    def __init__(self, settings: Settings, metrics: ControlPlaneMetrics, period_s: float,
                 trip: Callable[[int], ActiveTrip | None]) -> None:
        """``trip``: the active trip of an id (the control plane's own table)."""
        self.settings = settings
        self.metrics = metrics
        self.period_s = period_s
        self._trip = trip
        self._admitted: set[int] = set()  # trips let through to drive
        # Trips waiting for room, in arrival order, each with the future that lets it through.
        self._queue: collections.deque[tuple[int, asyncio.Future[None]]] = collections.deque()
        self._loans: dict[int, int] = {}  # borrower trip id -> lender trip id (``_lend``)
        self.closing = False  # the control plane is shutting down: nobody more is let through

    def driving_count(self) -> int:
        """Trips let through to drive (driving now, or about to)."""
        return len(self._admitted)

    def limit(self) -> int:
        """Chairs let drive at once now: MAX_DRIVING_CHAIRS, or fewer where the ticks' measured work per chair
        would take more than CONTROL_LOAD_LIMIT of the control period (wall-clock: time the process waits for a
        shared core counts too). At least one.

        Not also "none more while ticks come late": sporadic late ticks (0.2 % in a burst of 1,000 routines)
        then held trips back for a second at a time, and starts came up to 5 s late instead of 1 s."""
        limit = self.settings.max_driving_chairs
        per_chair = self.metrics.tick_work_per_chair_s
        if per_chair > 0.0:
            limit = min(limit, int(self.settings.control_load_limit * self.period_s / per_chair))
        limit = max(1, limit)
        self.metrics.control_capacity.set(limit)
        return limit

    async def wait(self, active: ActiveTrip, trip_id: int, record_wait: Callable[[str], Awaitable[object]]
                   ) -> None:
        """Return once the trip may drive; while it may not, its ``waiting_for`` says so (``record_wait`` stores
        it). Cancelled with the trip (a stop, a cancel, shutdown): the queue skips it."""
        # Counted from the moment a trip is let through, not from when its floor first ticks it: trips let
        # through together would otherwise all see room and overrun the limit.
        if not self._queue and self._counted() < self.limit():
            self._admitted.add(trip_id)
            return
        # In arrival order (``release``). Waiters that polled for room went in whatever order they happened to
        # look: with 1,000 routines in a minute some waited 45 s while later ones left at once.
        admitted: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._queue.append((trip_id, admitted))
        self.release()
        if not admitted.done():
            active.waiting_for = (f"{WAITING_FOR_CAPACITY}: {self._counted()} chairs are driving, this "
                                  f"process's limit now ({self.limit()})")
            self.metrics.capacity_waits.inc()
            await record_wait(active.waiting_for)
        await admitted
        if active.waiting_for is not None and active.waiting_for.startswith(WAITING_FOR_CAPACITY):
            active.waiting_for = None

    def ended(self, trip_id: int) -> None:
        """A trip ended: its room, and any loan it was part of, go to the next in line at once."""
        self._admitted.discard(trip_id)
        self._loans.pop(trip_id, None)  # a borrower whose lender ended counts on its own from now on
        for borrower in [b for b, lender in self._loans.items() if lender == trip_id]:
            del self._loans[borrower]
        self.release()

    def release(self) -> None:
        """Let the first trips waiting through, as many as there is room for; then lend where a driving chair
        waits for a queued one."""
        queue = self._queue
        if self.closing or not queue:
            return  # shutting down: the waiting trips are handed back, not started
        room = self.limit() - self._counted()
        while room > 0 and queue:
            trip_id, admitted = queue.popleft()
            if admitted.done():
                continue
            self._admitted.add(trip_id)
            admitted.set_result(None)
            room -= 1
        if queue:
            self._lend()

    def note_waiting_chair(self, active: ActiveTrip, chair_id: int | None) -> None:
        """The fleet says ``active``'s chair now stands still for ``chair_id`` (None: for no chair)."""
        active.waiting_chair = chair_id
        if chair_id is not None and self._queue:
            self._lend()

    async def pump(self) -> None:
        """Room also opens without a trip ending (the ticks' measured work per chair falls): look again every
        CAPACITY_RETRY_S while trips wait, and drop the ones cancelled meanwhile."""
        while True:
            await asyncio.sleep(CAPACITY_RETRY_S)
            if self._queue:
                self._queue = collections.deque(e for e in self._queue if not e[1].done())
                self.release()

    def _counted(self) -> int:
        """Trips that take capacity: every trip let through, but a lender and its borrower as one."""
        return len(self._admitted) - len(self._loans)

    def _lend(self) -> None:
        """Let a queued trip through on the room of a driving trip that stands still waiting for its chair."""
        lending = set(self._loans.values())
        lenders: dict[int, int] = {}  # chair waited for -> the trip that waits for it
        for trip_id in self._admitted:
            active = self._trip(trip_id)
            if (active is not None and active.running and active.waiting_chair is not None
                    and trip_id not in lending and trip_id not in self._loans):
                lenders.setdefault(active.waiting_chair, trip_id)
        if not lenders:
            return
        for entry in list(self._queue):
            trip_id, admitted = entry
            borrower = self._trip(trip_id)
            if admitted.done() or borrower is None or borrower.chair_id not in lenders:
                continue
            self._queue.remove(entry)
            self._admitted.add(trip_id)
            self._loans[trip_id] = lenders.pop(borrower.chair_id)
            self.metrics.capacity_loans.inc()
            log.info("trip %s let through on trip %s's control capacity: that chair waits for it to move",
                     trip_id, self._loans[trip_id])
            admitted.set_result(None)
            if not lenders:
                return
