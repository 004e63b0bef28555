"""The one interface between the API side and the control plane, and the data types it returns.

Request handlers, the routine scheduler, the alert monitor and every domain are given a ``ControlPlane`` and
call only what it declares. Two hosts implement it: ``service.control.local.LocalControlPlane`` drives the
chairs on a thread of this process; ``service.control.process.ControlPlaneProcess`` forwards the calls to a
control plane in a child process. The calls marked ``@forwarded`` are the ones that cross the pipe to the
child, so the child accepts exactly these (``FORWARDED_CALLS``); the others are answered on the service's side
from what the control plane last published, and never wait.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, TypeVar, runtime_checkable

from service.control.drivers.base import DriverHealth, LinkState, Pose3
from service.errors import UnavailableError

if TYPE_CHECKING:
    from service.planning import ChairSize, RouterCache
    from service.settings import Settings

__all__ = ["FORWARDED_CALLS", "STOP_ANSWER_S", "ControlPlane", "ControlPlaneDown", "ControlPlaneExit", "DriverHealth",
           "LinkState", "Pose3", "StopOutcome", "StopPending", "forwarded"]

#: How long an emergency stop's request waits for the database to take the stop's record before it answers
#: with what is known (the wheels are halted before that, whatever the database does), s.
STOP_ANSWER_S = 0.5

F = TypeVar("F", bound=Callable[..., Any])


def forwarded(method: F) -> F:
    """Mark a call of the interface that a control plane in another process is asked over the pipe."""
    method.__control_forwarded__ = True  # type: ignore[attr-defined]
    return method


@dataclass(frozen=True)
class StopPending:
    """An emergency stop whose record (the chair ``stopped``, its trip ended) the database has not taken in the
    time its request waits: what is known without it. The record is written when the database answers."""

    chair_id: int
    halted: bool  # this process drives the chair (or holds its driver), and its wheels were stopped
    trip_id: int | None  # the trip this process was driving for it, if any
    waited_s: float


#: What an emergency stop answers: (the chair as stored, its active trip's id) once recorded; a
#: ``StopPending`` when the database has not taken the record in time; None when there is no such chair.
StopOutcome = tuple[Any, int | None] | StopPending | None


@dataclass
class ControlPlaneExit:
    """A control plane process that died (not stopped by the service's shutdown)."""

    owner: str  # its process identity (the trips' owner, the leases' holder)
    pid: int | None
    exit_code: int | None
    died_at: dt.datetime
    restarted_at: dt.datetime | None = None  # when its successor was ready


class ControlPlaneDown(UnavailableError):
    """The control plane process is not running (starting, or restarting after it died)."""


@runtime_checkable
class ControlPlane(Protocol):
    """The control plane as the rest of the service sees it (both hosts; ``tests/service/test_control_api.py``
    checks that each has every member with the same signature)."""

    settings: Settings
    owner: str  # the process identity that owns its trips and holds its floor leases ("" until started)
    routers: RouterCache  # routes for the routine ETAs (the service side's own cache)
    exits: list[ControlPlaneExit]  # control plane processes that died under this service, oldest first

    async def start(self) -> None:
        """Start driving: ready once its first look at the floor leases is done."""
        ...

    async def shutdown(self) -> None:
        """Stop every moving chair (trips ``interrupted``), hand back unstarted trips, give up the floors."""
        ...

    # ----- calls the control plane answers (across the pipe when it runs in a process of its own) -----

    @forwarded
    def submit(self, trip_id: int, chair_id: int, floorplan_id: int) -> None:
        """Drive the trip, committed ``queued`` (never waits)."""
        ...

    @forwarded
    def halt_now(self, chair_id: int) -> None:
        """Stop the chair's wheels at once, before anything queued behind it (never waits)."""
        ...

    async def emergency_stop_async(self, chair_id: int, reason: str) -> StopOutcome:
        """Halt the chair, end its trip ``cancelled`` and keep it ``stopped``; answers within STOP_ANSWER_S
        with a ``StopPending`` if the database has not taken the record by then."""
        ...

    @forwarded
    def emergency_stop(self, chair_id: int, reason: str) -> bool:
        """As ``emergency_stop_async``, from a thread; whether the chair was known."""
        ...

    @forwarded
    def cancel_trip(self, trip_id: int, reason: str) -> bool:
        """End a trip this control plane drives ``cancelled``; whether it did."""
        ...

    @forwarded
    def cancel_remote_trip(self, trip_id: int, floorplan_id: int, reason: str) -> bool:
        """Ask the floor's owner (through the database) to cancel the trip; whether it did in time."""
        ...

    @forwarded
    def driver_health(self, chair_id: int) -> DriverHealth:
        """The chair's driver as the control plane last saw it."""
        ...

    @forwarded
    def place_chair(self, floorplan_id: int, chair_id: int, size: ChairSize, pose: Pose3) -> None:
        """A chair registered or moved on a floor: the floor's other chairs keep clear of it (never waits)."""
        ...

    @forwarded
    def bridge_changed(self, chair_id: int, floorplan_id: int | None = None) -> None:
        """A bridged chair's link settings changed or it was removed: close its old link (never waits)."""
        ...

    @forwarded
    def metrics_text(self) -> str:
        """The control plane's metrics in the Prometheus text format."""
        ...

    # ----- what the control plane last said (answered where the caller is; never waits) ---------------

    def owns(self, floorplan_id: int) -> bool:
        """Whether this control plane holds the floor's lease now."""
        ...

    def link_state(self, chair_id: int) -> LinkState | None:
        """A bridged chair's link as the control plane last published it (None: not driven here)."""
        ...

    def writer_health(self) -> tuple[bool, str | None]:
        """Whether the control plane's last database write succeeded, and what is wrong if not."""
        ...


#: The calls a control plane process accepts from the service: the interface's ``@forwarded`` members.
FORWARDED_CALLS = frozenset(name for name, member in vars(ControlPlane).items()
                            if getattr(member, "__control_forwarded__", False))
