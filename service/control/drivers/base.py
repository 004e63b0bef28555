"""The chair driver interface the control plane programs against.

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


class LinkLost(Exception):
    """No fresh pose from the chair (link down, pose too old, wrong frame): it must not be driven."""


@dataclass(frozen=True)
class LinkState:
    """What the service knows of a bridged chair's link (times in seconds)."""

    state: str  # idle (not opened yet), connecting, connected, lost (reconnecting)
    url: str
    pose_age_s: float | None  # since the last pose arrived
    latency_s: float | None  # median command→pose round trip
    latency_p99_s: float | None
    losses: int  # times the link went down
    detail: str | None = None


class ChairDriver(ABC):
    #: how many chair-clock seconds pass per wall-clock second (1 for real chairs).
    time_scale: float = 1.0
    #: True for a chair that keeps its last command until the next one (or its own velocity timeout) rather
    #: than for the hold time: its speed changes when, and only when, a command lands.
    keeps_last_command: bool = False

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

    async def wait_ready(self, timeout_s: float) -> None:  # noqa: B027 - a simulated chair is always ready
        """Until the chair can be driven (a bridged chair: link up, a fresh pose), at most `timeout_s`."""

    def link_state(self) -> LinkState | None:
        """The link to a bridged chair (None: no link, e.g. simulated)."""
        return None

    def latency_bound_s(self) -> float:
        """How long after a command is sent it may take effect, s: the safety check covers it too."""
        return 0.0

    def close(self) -> None:  # noqa: B027 - most drivers hold nothing to release
        """Release the connection (blocking: called off the control loop)."""


# The furthest a bridged chair may travel on one command before the next can take effect, m: a slow link
# slows the chair so that a late correction still comes in time (a fifth of a metre at walking pace).
BLIND_TRAVEL_M = 0.25


def link_limits(lag_s: float, period_s: float, max_linear_speed: float, wheel_radius: float,
                link_timeout_s: float) -> tuple[float | None, str | None]:
    """For a command→pose round trip of `lag_s`: the wheel-speed cap (rad/s; None: none needed) that keeps
    one command's travel within BLIND_TRAVEL_M, and why the link is too slow to drive on at all (None: it
    is not). Past the link timeout a pose is too old by the time it is acted on."""
    if lag_s > link_timeout_s:
        return None, (f"the command→pose round trip is {lag_s * 1000:.0f} ms (p99), more than the link timeout "
                      f"of {link_timeout_s * 1000:.0f} ms: too slow a link to drive on")
    allowed = BLIND_TRAVEL_M / (period_s + lag_s)
    if allowed >= max_linear_speed:
        return None, None
    return allowed / wheel_radius, None
