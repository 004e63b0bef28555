"""One driver object per chair, created on first use: simulated from the chair's stored pose, bridged from
its link settings."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any

from service.control.drivers.base import ChairDriver, Pose3
from service.control.drivers.sim import SimulatedChair
from service.planning import ChairSize

DRIVER_KINDS = ("sim", "rosbridge")

log = logging.getLogger(__name__)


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
        if driver is not None and kind == "sim" and not (
                isinstance(driver, SimulatedChair) and driver.at_rest_at(stored_pose)):
            # A simulated chair at rest is where the database says: another process may have driven it since
            # this one last did (a floor taken over and given back), or its pose was set anew.
            log.warning("chair %d: the simulated chair stood at %s, the stored pose is %s; it starts from the "
                        "stored pose", chair_id, _pose_text(driver), _format(stored_pose))
            replaced, driver = driver, None
        if driver is None:
            if kind == "sim":
                # A simulated chair is where the database says; a bridged one reports its own pose.
                driver = SimulatedChair(size.geometry(), stored_pose, time_scale=self.time_scale)
            elif kind == "rosbridge" and bridge is not None:
                from service.control.drivers.rosbridge import BridgeConfig, BridgedChair

                driver = BridgedChair(chair_id, BridgeConfig(**bridge), size.wheelbase, size.wheel_radius, size.eta,
                                      self.link_timeout_s, stored_pose, self.period_s)
                driver.connect()
                self._bridges[chair_id] = dict(bridge)
            else:
                raise ValueError(f"unknown driver kind {kind!r}; known: {', '.join(DRIVER_KINDS)}")
            self._drivers[chair_id] = driver
        return driver, replaced

    def forget_all(self, chair_ids: Iterable[int]) -> list[ChairDriver]:
        """Drop the drivers of these chairs (their floor was given up: another process drives them now); the
        caller closes them. A bridged chair's link is closed with its driver."""
        return [driver for driver in (self.forget(chair_id) for chair_id in chair_ids) if driver is not None]

    def close_all(self) -> None:
        for driver in self._drivers.values():
            driver.close()
        self._drivers.clear()
        self._bridges.clear()


def _format(pose: Pose3) -> str:
    return f"({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f})"


def _pose_text(driver: ChairDriver) -> str:
    return _format(driver.current_pose) if isinstance(driver, SimulatedChair) else "(unknown)"
