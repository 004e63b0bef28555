"""The chair driver interface the trip runner programs against.

A driver is used from the service's event loop only. Wheel-speed commands carry a hold time: the chair
applies them for at most that long and then stops by itself, so a late or lost control tick can make the
chair pause but never carry it further than the arc the controller checked for safety.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

Pose3 = tuple[float, float, float]  # (x m, y m, θ rad)


@dataclass(frozen=True)
class DriverHealth:
    ok: bool
    detail: str = ""


class ChairDriver(ABC):
    #: how many chair-clock seconds pass per wall-clock second (1 for real chairs).
    time_scale: float = 1.0

    @abstractmethod
    def now(self) -> float:
        """The chair's clock, seconds (monotonic); wheel speeds are per chair-clock second."""

    @abstractmethod
    async def pose(self) -> Pose3:
        """The chair's current pose."""

    @abstractmethod
    async def command_wheel_speeds(self, v_right: float, v_left: float, hold_s: float) -> None:
        """Drive the right/left wheels at these angular speeds (rad/s) for at most ``hold_s`` chair s."""

    @abstractmethod
    async def stop(self) -> Pose3:
        """Stop both wheels now; returns the pose where the chair stopped."""

    @abstractmethod
    async def health(self) -> DriverHealth:
        """Whether the chair can be driven (link up, no fault)."""
