"""One driver object per chair, created on first use from the chair's stored pose."""

from __future__ import annotations

from service.drivers.base import ChairDriver, Pose3
from service.drivers.sim import SimulatedChair
from service.planning import ChairSize

DRIVER_KINDS = ("sim",)


class DriverRegistry:
    def __init__(self, time_scale: float) -> None:
        self.time_scale = time_scale
        self._drivers: dict[int, ChairDriver] = {}

    def register(self, chair_id: int, driver: ChairDriver) -> None:
        """Use ``driver`` for the chair from now on (bridged chairs, tests)."""
        self._drivers[chair_id] = driver

    def get(self, chair_id: int) -> ChairDriver | None:
        return self._drivers.get(chair_id)

    def get_or_create(self, chair_id: int, kind: str, size: ChairSize, stored_pose: Pose3) -> ChairDriver:
        driver = self._drivers.get(chair_id)
        if driver is None:
            if kind != "sim":
                raise ValueError(f"unknown driver kind {kind!r}; known: {', '.join(DRIVER_KINDS)}")
            # A simulated chair is where the database says; a bridged one will report its own pose.
            driver = SimulatedChair(size.geometry(), stored_pose, time_scale=self.time_scale)
            self._drivers[chair_id] = driver
        return driver
