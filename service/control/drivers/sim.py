"""A simulated chair: the exact-arc model of the planner's ``sampled`` mode, running in real time × scale."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from planner import ChairGeometry, advance_pose
from service.control.drivers.base import ChairDriver, DriverHealth, Pose3

# Wall-clock seconds of old-command motion a new command may absorb instead of computing an arc for it.
COMMAND_FOLD_S = 0.001
#: How far a simulated chair at rest may stand from its stored pose and still count as there, m and rad.
POSE_AGREEMENT_M = 0.02
HEADING_AGREEMENT_RAD = 0.02


class SimulatedChair(ChairDriver):
    """Holds the commanded wheel speeds for the hold time, then stands still (like a motor watchdog).

    The pose is advanced lazily, whenever it is read or a new command arrives, by ``advance_pose`` over
    the chair time elapsed since the last change — the same arcs ``simulate(mode="sampled")`` uses, so
    a live trip follows its pre-flight.
    """

    def __init__(
        self,
        geometry: ChairGeometry,
        pose: Pose3,
        time_scale: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.geometry = geometry
        self.time_scale = float(time_scale)
        self._clock = clock
        self._pose: Pose3 = (float(pose[0]), float(pose[1]), float(pose[2]))
        self._v_right = 0.0
        self._v_left = 0.0
        self._since = self.now()  # chair time the pose above refers to
        self._hold_until = self._since

    def now(self) -> float:
        return self._clock() * self.time_scale

    def _advance(self, at_least_s: float = 0.0) -> Pose3:
        """Move the pose on to now; spans shorter than ``at_least_s`` chair seconds are left for later."""
        now = self.now()
        moving_until = min(now, self._hold_until)
        duration = moving_until - self._since
        if duration < at_least_s and now < self._hold_until:
            return self._pose  # a few microseconds since the last read: not worth an arc (half the CPU)
        if duration > 0 and (self._v_right != 0.0 or self._v_left != 0.0):
            self._pose = advance_pose(self.geometry, self._pose, self._v_right, self._v_left, duration)
        self._since = now
        if now >= self._hold_until:
            self._v_right = self._v_left = 0.0
        return self._pose

    @property
    def current_pose(self) -> Pose3:
        """Where the chair is now (no await; on the control loop, as every other call)."""
        return self._advance()

    def at_rest_at(self, pose: Pose3, tolerance_m: float = POSE_AGREEMENT_M,
                   tolerance_rad: float = HEADING_AGREEMENT_RAD) -> bool:
        """Whether the chair stands still at ``pose`` (within the tolerances; headings compared normalised)."""
        x, y, theta = self._advance()
        turned = math.remainder(theta - pose[2], math.tau)
        return (self._v_right == 0.0 and self._v_left == 0.0 and math.hypot(x - pose[0], y - pose[1]) <= tolerance_m
                and abs(turned) <= tolerance_rad)

    async def pose(self) -> Pose3:
        return self._advance()

    async def command_wheel_speeds(self, v_right: float, v_left: float, hold_s: float) -> None:
        # Right after a pose read the chair has moved only microseconds further under the old command;
        # that sliver is folded into the new one (well under a micrometre at wheelchair speeds).
        self._advance(at_least_s=COMMAND_FOLD_S * self.time_scale)
        self._since = self.now()
        self._v_right, self._v_left = float(v_right), float(v_left)
        self._hold_until = self._since + max(0.0, float(hold_s))

    async def stop(self) -> Pose3:
        pose = self._advance()
        self._v_right = self._v_left = 0.0
        self._hold_until = self._since
        return pose

    async def health(self) -> DriverHealth:
        return DriverHealth(ok=True, detail="simulated")

    @property
    def wheel_speeds(self) -> tuple[float, float]:
        """(v_right, v_left) being applied now, rad/s."""
        self._advance()
        return (self._v_right, self._v_left)
