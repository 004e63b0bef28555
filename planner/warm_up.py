"""Compile (or load from numba's cache) every planner kernel now, so that no later call waits for it."""

from __future__ import annotations

from planner.fleet_sim import simulate_fleet
from planner.model import ChairGeometry, ComfortLimits, Gains, Scene
from planner.routing import Router
from planner.simulation import Controller, simulate


def warm_up(dt: float) -> None:
    """Tiny trips through every kernel (routing, passages, a fleet with a final turn, the live controller),
    with speed shaping as the service's chairs drive (its kernels and the moving target's compile too). `dt`:
    the caller's control period, chair s."""
    geometry = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.3, max_wheel_speed=5.0, comfort=ComfortLimits())
    scene = Scene.from_arrays([2.0], [0.3], [0.3], [0.01], walls=[[2.0, -2.0, 2.0, -1.0, 0.1, 0.01]])
    route = Router(scene, geometry.protective_radius).route((0.0, 0.0), (4.0, 0.0))
    waypoints = route.waypoints[:-1]
    simulate(scene, geometry, Gains(), start=(0.0, 0.0, 0.0), goal=(4.0, 0.0), dt=dt, record=False,
             waypoints=waypoints)
    Controller(scene, geometry, Gains(), goal=(4.0, 0.0), dt=dt, waypoints=waypoints).command(0.0, 0.0, 0.0)
    # A coarse period for the fleet: the same kernels, a tenth of the ticks (0.8 s at 40 Hz held up every start-up).
    simulate_fleet(scene, [(geometry, (0.0, 0.0, 0.0), (4.0, 0.0)), (geometry, (4.0, 1.5, 3.1), (0.0, 1.5))],
                   Gains(), headings=[1.0, None], dt=max(dt, 0.25), record=False)
