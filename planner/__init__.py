"""wheelchair-nav's planner: the LbCS controller of Kumar, Vanualailai & Prasad (2021), the chair's
kinematics, and simulation. Pure mathematics: numpy and numba, no I/O outside the CLI."""

from planner.fleet import Fleet, choose_spot
from planner.fleet_sim import FleetChairResult, FleetResult, simulate_fleet
from planner.fleet_state import FleetCommand, FleetSettings, Phase, Wait
from planner.following import route_keep_clear
from planner.model import ChairGeometry, ComfortLimits, Gains, InvalidParameter, Scene
from planner.routing import NoRoute, Route, Router, RouterCache
from planner.simulation import (
    DEFAULT_DT,
    MODES,
    BatchResult,
    ComfortStats,
    Command,
    Controller,
    SimulationResult,
    Status,
    Trace,
    advance_pose,
    check_trip,
    default_max_time,
    default_tolerance,
    normalize_angle,
    simulate,
    simulate_batch,
)

__all__ = [
    "DEFAULT_DT",
    "MODES",
    "BatchResult",
    "ChairGeometry",
    "ComfortLimits",
    "ComfortStats",
    "Command",
    "Controller",
    "Fleet",
    "FleetChairResult",
    "FleetCommand",
    "FleetResult",
    "FleetSettings",
    "Gains",
    "InvalidParameter",
    "NoRoute",
    "Phase",
    "Route",
    "Router",
    "RouterCache",
    "Scene",
    "SimulationResult",
    "Status",
    "Trace",
    "Wait",
    "advance_pose",
    "check_trip",
    "choose_spot",
    "default_max_time",
    "default_tolerance",
    "normalize_angle",
    "route_keep_clear",
    "simulate",
    "simulate_batch",
    "simulate_fleet",
]
