"""How the service talks to a chair: the driver interface and its implementations."""

from service.control.drivers.base import ChairDriver, DriverHealth, Pose3
from service.control.drivers.registry import DriverRegistry
from service.control.drivers.sim import SimulatedChair

__all__ = ["ChairDriver", "DriverHealth", "DriverRegistry", "Pose3", "SimulatedChair"]
