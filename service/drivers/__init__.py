"""How the service talks to a chair: the driver interface and its implementations."""

from service.drivers.base import ChairDriver, DriverHealth, Pose3
from service.drivers.registry import DriverRegistry
from service.drivers.sim import SimulatedChair

__all__ = ["ChairDriver", "DriverHealth", "DriverRegistry", "Pose3", "SimulatedChair"]
