"""Speed limits along a route, for speed shaping (planner.shaping): where the chair must be slower.

A route is a polyline from the chair to the goal. Two things along it call for a lower speed, and the
profile brakes for them in time:
- **corners**: following a target `lookahead` m ahead, the chair turns through a corner of angle Δ on a
  curve of curvature about 2·sin(Δ/2)/lookahead (pure pursuit), so its yaw rate v·κ and lateral
  acceleration v²·κ stay within the limits only below v = min(ω_max/κ, √(a_lat/κ));
- **narrow stretches**: where the route, or the corner-cutting path the chair will take along it (a point
  chasing the look-ahead target), passes within the slow-zone clearance of an obstacle (doorways, a gap
  between furniture), the slow-zone speed.
The goal's stop is not a zone here: the kernels add it.
"""

from __future__ import annotations

import math

import numpy as np

from planner import kernels
from planner.jit import FloatArray, kernel
from planner.model import ComfortLimits
from planner.shaping import N_ZONE_COLS, NO_ZONES

#: Spacing of the clearance samples along a route, m.
SAMPLE_SPACING = 0.05
#: The turn's curvature is taken this much above the pure-pursuit estimate: the chair's heading lags its
#: centre point, which tightens the turn.
CURVATURE_MARGIN = 1.3
#: Step of the pursuit path's prediction, m.
PURSUIT_STEP = 0.02
#: The clearance a speed-shaped chair's route keeps from obstacles where the floor has room, over the slow-zone
#: clearance, m: the chair tracks its route within about 0.05–0.15 m of it.
ROUTE_CLEARANCE_OVER_SLOW = 0.15


def route_keep_clear(comfort: ComfortLimits | None) -> float:
    """The `keep_clear` (m, planner.routing.Router.route) of the routes a chair with these comfort limits
    drives: with speed shaping, out of the slow zone wherever the floor has room — half of a shortest route
    through the care home runs within it, at the slow-zone speed (BENCHMARKS.md, comfort); without, the
    shortest route (0)."""
    return 0.0 if comfort is None else comfort.slow_clearance + ROUTE_CLEARANCE_OVER_SLOW


def polyline(start: tuple[float, float], targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(points, cumulative arc lengths) of the route from `start` through `targets`."""
    points = np.vstack([np.asarray(start, dtype=float).reshape(1, 2), np.asarray(targets, dtype=float).reshape(-1, 2)])
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    return points, cum


def corner_speed(turn: float, comfort: ComfortLimits) -> float:
    """The speed at which a corner turning through `turn` rad keeps the yaw-rate and lateral limits, m/s."""
    curvature = CURVATURE_MARGIN * 2.0 * math.sin(0.5 * min(abs(turn), math.pi)) / comfort.lookahead
    if curvature <= 0.0:
        return comfort.cruise_speed
    return min(comfort.cruise_speed, comfort.max_yaw_rate / curvature,
               math.sqrt(comfort.max_lateral_accel / curvature))


@kernel
def _pursuit(points: FloatArray, cum: FloatArray, cuts: FloatArray, lookahead: float,
             step: float) -> tuple[FloatArray, FloatArray]:
    total = cum[cum.size - 1]
    n = int(4.0 * total / step) + 10
    progress = np.empty(n + 1)
    xy = np.empty((n + 1, 2))
    x, y, s = points[0, 0], points[0, 1], 0.0
    progress[0], xy[0, 0], xy[0, 1] = 0.0, x, y
    count = 1
    for _ in range(n):
        s = kernels.progress_on_path(x, y, points, cum, s, 2.0 + lookahead, kernels.PROGRESS_RATE * step)
        a, b, _ = kernels.point_on_route(points, cum, cuts, min(total, s + lookahead))
        d = math.hypot(a - x, b - y)
        if d <= step:
            break
        x += step * (a - x) / d
        y += step * (b - y) / d
        progress[count], xy[count, 0], xy[count, 1] = s, x, y
        count += 1
    return progress[:count], xy[:count]


def pursuit_path(points: np.ndarray, cum: np.ndarray, lookahead: float, cuts: np.ndarray | None = None,
                 step: float = PURSUIT_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Where a point chasing a target `lookahead` m ahead along the polyline goes (the LbCS centre point
    driving at the carrot, obstacles aside), the target rounding the corners by `cuts` (kernels.corner_cuts;
    None: sharp): (route arc length of each point's progress, the points). It cuts every corner, towards
    the obstacle the route turns round."""
    points = np.ascontiguousarray(points, dtype=float)
    cuts = np.zeros(points.shape[0]) if cuts is None else np.ascontiguousarray(cuts, dtype=float)
    return _pursuit(points, np.ascontiguousarray(cum, dtype=float), cuts, float(lookahead), float(step))


def _narrow_rows(s: np.ndarray, narrow: np.ndarray, speed: float) -> list[tuple[float, float, float]]:
    """Runs of narrow samples (arc lengths `s`) as zones, widened by a sample each way."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], narrow.astype(np.int8), [0]])))
    return [(float(s[max(0, first - 1)]), float(s[min(s.size - 1, end)]), speed)
            for first, end in zip(edges[::2], edges[1::2], strict=True)]


def route_zones(points: np.ndarray, cum: np.ndarray, comfort: ComfortLimits, ox: np.ndarray, oy: np.ndarray,
                R: np.ndarray, walls: np.ndarray, cuts: np.ndarray | None = None) -> np.ndarray:
    """Speed-limit zones (s_from, s_to, v_max) along the polyline `points` for a chair whose inflated
    obstacles are (ox, oy, R, walls) in the kernels' layout; `cuts`: the polyline's rounded corners if the
    caller has them (kernels.corner_cuts with the comfort look-ahead), else they are computed here."""
    rows: list[tuple[float, float, float]] = []
    lookahead = comfort.lookahead
    for i in range(1, points.shape[0] - 1):
        before = points[i] - points[i - 1]
        after = points[i + 1] - points[i]
        if not (np.any(before) and np.any(after)):
            continue
        turn = math.atan2(before[0] * after[1] - before[1] * after[0], float(before @ after))
        speed = corner_speed(turn, comfort)
        if speed < comfort.cruise_speed:
            rows.append((cum[i] - lookahead, cum[i] + 0.5 * lookahead, speed))
    total = float(cum[-1])
    if total > 0.0 and (ox.size or walls.shape[0]):
        s = np.linspace(0.0, total, max(2, math.ceil(total / SAMPLE_SPACING) + 1))
        xs = np.interp(s, cum, points[:, 0])
        ys = np.interp(s, cum, points[:, 1])
        gaps = kernels.clearances(xs, ys, ox, oy, R, walls)
        rows += _narrow_rows(s, gaps < comfort.slow_clearance, comfort.slow_speed)
        # And where the chair will be: aiming `lookahead` ahead, it cuts the route's corners, nearer what they
        # turn round — a slow zone met there unforeseen would be braked for beyond the limits.
        if cuts is None:
            cuts = kernels.corner_cuts(np.ascontiguousarray(points, dtype=float),
                                       np.ascontiguousarray(cum, dtype=float), lookahead, ox, oy, R, walls)
        progress, cut = pursuit_path(points, cum, lookahead, cuts)
        cut_gaps = kernels.clearances(np.ascontiguousarray(cut[:, 0]), np.ascontiguousarray(cut[:, 1]), ox, oy, R,
                                      walls)
        rows += _narrow_rows(progress, cut_gaps < comfort.slow_clearance, comfort.slow_speed)
    if not rows:
        return NO_ZONES
    return np.ascontiguousarray(np.array(rows, dtype=float).reshape(-1, N_ZONE_COLS))

