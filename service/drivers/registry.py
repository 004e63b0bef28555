"""One driver object per chair, created on first use: simulated from the chair's stored pose, bridged from
its link settings."""

from __future__ import annotations

from typing import Any

from service.drivers.base import ChairDriver, Pose3
from service.drivers.sim import SimulatedChair
from service.planning import ChairSize

DRIVER_KINDS = ("sim", "rosbridge")


class DriverRegistry:
    def __init__(self, time_scale: float, link_timeout_s: float = 0.5, period_s: float = 0.05) -> None:
        self.time_scale = time_scale
        self.link_timeout_s = link_timeout_s
        self.period_s = period_s
        self._drivers: dict[int, ChairDriver] = {}
        self._bridges: dict[int, dict[str, Any]] = {}  # the settings each bridged driver was opened with

    def register(self, chair_id: int, driver: ChairDriver) -> None:
        """Use ``driver`` for the chair from now on (tests)."""
        self._drivers[chair_id] = driver

    def get(self, chair_id: int) -> ChairDriver | None:
        return self._drivers.get(chair_id)

    def chair_ids(self) -> list[int]:
        """The chairs with a driver (a copy: safe to iterate from any thread)."""
        return list(self._drivers)

    def forget(self, chair_id: int) -> ChairDriver | None:
        """Drop the chair's driver (its settings changed); the caller closes it."""
        self._bridges.pop(chair_id, None)
        return self._drivers.pop(chair_id, None)

    def get_or_create(self, chair_id: int, kind: str, size: ChairSize, stored_pose: Pose3,
                      bridge: dict[str, Any] | None = None) -> tuple[ChairDriver, ChairDriver | None]:
        """The chair's driver, and a replaced one the caller must close (bridge settings changed)."""
        driver = self._drivers.get(chair_id)
        replaced = None
        if driver is not None and kind == "rosbridge" and self._bridges.get(chair_id) != bridge:
            replaced, driver = driver, None
        if driver is None:
            if kind == "sim":
                # A simulated chair is where the database says; a bridged one reports its own pose.
                driver = SimulatedChair(size.geometry(), stored_pose, time_scale=self.time_scale)
            elif kind == "rosbridge" and bridge is not None:
                from service.drivers.rosbridge import BridgeConfig, BridgedChair

                driver = BridgedChair(chair_id, BridgeConfig(**bridge), size.wheelbase, size.wheel_radius, size.eta,
                                      self.link_timeout_s, stored_pose, self.period_s)
                driver.connect()
                self._bridges[chair_id] = dict(bridge)
            else:
                raise ValueError(f"unknown driver kind {kind!r}; known: {', '.join(DRIVER_KINDS)}")
            self._drivers[chair_id] = driver
        return driver, replaced

    def close_all(self) -> None:
        for driver in self._drivers.values():
            driver.close()
        self._drivers.clear()
        self._bridges.clear()
