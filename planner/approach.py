"""Coming in to a spot that has a heading: where the chair stops, from where it drives its last stretch, and
whether a spot can be parked on at all by a chair that drives forwards and turns in place.

A turn in place about the axle swings the centre point (η ahead of it) round a circle of radius η. To end with
the centre point on the spot G facing θ_s, the axle must stand at A = G − η u(θ_s). Facing φ = θ_s − δ, the
chair stops at P = A + η u(φ) and turns by δ (δ = 0: straight in from behind, P = G, no turn). It gets there
on a straight run-up ending at P along φ. A spot whose every such way in is blocked (its back to a wall a
chair cannot turn in front of, the far end of a pocket it would have to turn round in) can be reached only
by reversing, which these chairs do not do.

Pure geometry on the floor's fixed obstacles; units metres and radians.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner import kernels
from planner.model import ChairGeometry, Scene
from planner.routing import MARGINS
from planner.simulation import _Inflated

Point = tuple[float, float]

#: The straight run-up to the stop is this many protective radii long, or half that where the longer one
#: does not fit.
APPROACH_RADII = 2.4
#: The turns in place onto the heading tried at the stop (rad): straight in first, then from the side.
APPROACH_TURNS = (0.0, math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2, 3 * math.pi / 4,
                  -3 * math.pi / 4, math.pi)
#: Where the way in turns onto the run-up's line by more than this (rad), the chair stops there and turns to
#: face along it; by less it drives through.
THROUGH_TURN = math.radians(45.0)
#: A chair stopped where its last turn would not end on the spot drives off and comes in again at most this
#: many times.
MAX_REAPPROACHES = 2
#: The run-up's line keeps this many r_w from every obstacle (the router's third-least margin), and its last
#: half r_w onto the stop this many.
DRIVE_MARGIN = MARGINS[-3]
STOP_MARGIN = MARGINS[-2]
#: Points on the centre point's arc checked for each turn in place.
ARC_POINTS = 7


@dataclass(frozen=True)
class Approach:
    """One way in: turn by `turn` (rad) at `stop`, reached straight from `run_up` (`length` m behind it)."""

    turn: float
    stop: Point
    run_up: Point
    length: float


def axle_place(goal: Point, heading: float, eta: float) -> Point:
    """A = G − η u(θ_s): where the axle stands when the chair is on the spot facing its heading."""
    return goal[0] - eta * math.cos(heading), goal[1] - eta * math.sin(heading)


def approaches(goal: Point, heading: float, radius: float, eta: float, gap: Callable[[float, float], float],
               sight: Callable[[Point, Point], float]) -> list[Approach]:
    """Every way in to (goal, heading) on the fixed obstacles, in the order of `APPROACH_TURNS`: for each turn
    whose arc of the centre point about A is clear (`gap(x, y)`: the gap between the protective disk there and
    the nearest obstacle, m; more than the router's least margin), each run-up length (the longer first)
    whose line keeps `DRIVE_MARGIN` r_w from every obstacle, and `STOP_MARGIN` r_w its last half r_w onto the
    stop (`sight(a, b)`: the least distance from the segment to an obstacle's surface, m). The turns are exact
    moves; the run-up is driven by LbCS, which near an obstacle bends away from it and comes in askew, or
    stalls."""
    ax, ay = axle_place(goal, heading, eta)
    turning = MARGINS[-1] * radius
    driving = DRIVE_MARGIN * radius
    stopping = STOP_MARGIN * radius
    found = []
    for turn in APPROACH_TURNS:
        phi = heading - turn
        ux, uy = math.cos(phi), math.sin(phi)
        stop = (ax + eta * ux, ay + eta * uy)
        steps = np.linspace(0.0, 1.0, ARC_POINTS if turn else 1)
        if not all(gap(ax + eta * math.cos(phi + s * turn), ay + eta * math.sin(phi + s * turn)) > turning
                   for s in steps):
            continue
        # The last half radius, where LbCS brakes onto the stop, may come nearer (a spot facing a wall).
        braking = (stop[0] - 0.5 * radius * ux, stop[1] - 0.5 * radius * uy)
        if sight(braking, stop) < radius + stopping:
            continue
        for length in (APPROACH_RADII * radius, 0.5 * APPROACH_RADII * radius):
            run_up = (stop[0] - length * ux, stop[1] - length * uy)
            if sight(run_up, braking) >= radius + driving:
                found.append(Approach(turn, stop, run_up, length))
    return found


def scene_checks(scene: Scene, chair: ChairGeometry) -> tuple[Callable[[float, float], float],
                                                                 Callable[[Point, Point], float]]:
    """`gap` and `sight` for `approaches` on the scene's fixed obstacles, for this chair."""
    inflated = _Inflated.of(scene, chair)
    walls = np.ascontiguousarray(scene.walls)

    def gap(x: float, y: float) -> float:
        return float(kernels.clearance(x, y, inflated.ox, inflated.oy, inflated.R, inflated.walls))

    def sight(a: Point, b: Point) -> float:
        return float(kernels.segment_clearance(a[0], a[1], b[0], b[1], scene.x, scene.y, scene.radius, walls))

    return gap, sight


def can_park(scene: Scene, chair: ChairGeometry, goal: Point, heading: float | None) -> bool:
    """Whether a chair can come in to the spot and end on it facing `heading` (always, without a heading)."""
    if heading is None:
        return True
    gap, sight = scene_checks(scene, chair)
    return bool(approaches(goal, heading, chair.protective_radius, chair.eta, gap, sight))
