"""Ground truth for `bench_routing.py`: free space on a fine grid, independent of the planner.

Nothing here calls the planner: obstacle geometry, distances, searches and the path refinement are
written afresh (numpy for the distance field, small numba loops for the searches), so the benchmark
does not grade the router against itself.

Obstacles are disks (x, y, r) and walls: segments (x1, y1, x2, y2) of thickness t, i.e. capsules of
half-width t/2 around the segment. The chair is a disk of radius r_w about its centre point.

1. **Clearance field.** A grid of `cell` (default 2 cm ≈ r_w/26) over the scene's extent padded by
   r_w + 0.3 m (a shortest or any connecting path never leaves the convex hull of the start, the goal
   and the inflated obstacles, so nothing beyond is needed). For every cell centre, the exact distance
   to the nearest obstacle surface, computed obstacle by obstacle on the slice of the grid the
   obstacle can influence (vectorised numpy, capped at `cap`).
2. **Reachable?** A cell is free if its centre's clearance exceeds r_w. The widest (maximin) path over
   8-connected moves — a diagonal move also needs both cells it cuts past — gives the bottleneck
   clearance b between start and goal; reachable ⇔ b > r_w. The answer is exact except for gaps within
   about one cell of the chair's width (|b − r_w| ≲ 2 cm), which the report flags as marginal.
3. **Shortest path.** A* over 16-connected moves (knight moves too, each needing the cells it crosses)
   on cells with clearance > r_w + 2 mm (falling back to > r_w in marginal scenes). Its polyline is
   then refined in continuous space with exact segment-to-obstacle distances: greedy line-of-sight
   shortcutting, subdivision, and relaxation of every vertex towards the midpoint of its neighbours
   whenever both of its segments keep clearance > r_w, in rounds at finer spacing. Every accepted move
   shortens the path and keeps it collision-free, so the result is a verified collision-free path: an
   upper bound of the true shortest length. Refinement finds the shortest way on the side of each
   obstacle the grid path took; a grid's directional bias (16-connected: up to 2.75 %) could pick the
   wrong side when two ways are within that of each other, so three differently biased searches are
   refined (16-connected, 8-connected, 16-connected on a grid rotated by atan(1/2)/2) and the shortest
   kept; their spread is reported. `validate()` measures how tight the result is on scenes whose
   shortest path is known in closed form (tangent–arc–tangent around a disk or a wall's end).
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}

#: Grid spacing of the ground truth, m.
CELL = 0.02
#: Distances beyond r_w + CAP_BEYOND are not needed and are capped (keeps the field cheap).
CAP_BEYOND = 0.6
#: The A* grid keeps this much more than r_w, so its straight moves between cell centres are clear.
PATH_SLACK = 0.002
#: Refinement: segment spacings of the successive rounds, m.
SPACINGS = (0.4, 0.2, 0.1, 0.05)


@dataclass(frozen=True)
class Truth:
    reachable: bool
    bottleneck: float  # maximin clearance beyond r_w on the widest way (half the spare width of its narrowest gap), m
    length: float  # refined shortest collision-free path, m (nan if unreachable)
    grid_length: float  # the 16-connected A* path's length (unturned grid) before refinement, m
    path: np.ndarray  # (K, 2) the refined polyline, start to goal
    verified: bool  # every segment of `path` keeps clearance > r_w (exact check)
    cells: int  # grid cells
    seconds: float  # wall time of the whole ground truth
    spread: float = 0.0  # (longest − shortest) / shortest of the refined candidates: near-equal ways



# ----- exact geometry (numpy, vectorised) -----------------------------------------------------------


def point_clearance(xs: np.ndarray, ys: np.ndarray, disks: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest obstacle surface (negative inside); +inf with none."""
    xs = np.asarray(xs, dtype=float).reshape(-1)
    ys = np.asarray(ys, dtype=float).reshape(-1)
    best = np.full(xs.shape, np.inf)
    for chunk in range(0, xs.size, 4096):
        px, py = xs[chunk:chunk + 4096, None], ys[chunk:chunk + 4096, None]
        part = best[chunk:chunk + 4096]
        if disks.shape[0]:
            d = np.hypot(px - disks[None, :, 0], py - disks[None, :, 1]) - disks[None, :, 2]
            np.minimum(part, d.min(axis=1), out=part)
        if walls.shape[0]:
            x1, y1, x2, y2, t = (walls[None, :, k] for k in range(5))
            dx, dy = x2 - x1, y2 - y1
            length2 = dx * dx + dy * dy
            u = np.clip(np.divide((px - x1) * dx + (py - y1) * dy, length2,
                                  out=np.zeros(np.broadcast_shapes(px.shape, dx.shape)), where=length2 > 0), 0, 1)
            d = np.hypot(px - (x1 + u * dx), py - (y1 + u * dy)) - t / 2
            np.minimum(part, d.min(axis=1), out=part)
    return best


def clearance_field(disks: np.ndarray, walls: np.ndarray, x0: float, y0: float, nx: int, ny: int,
                    cell: float, cap: float) -> np.ndarray:
    """(ny, nx) distances from cell centres to the nearest obstacle surface, capped at `cap`.

    Each obstacle updates only the slice of the grid within `cap` of its surface.
    """
    field = np.full((ny, nx), cap)
    xs = x0 + (np.arange(nx) + 0.5) * cell
    ys = y0 + (np.arange(ny) + 0.5) * cell

    def window(xlo: float, xhi: float, ylo: float, yhi: float) -> tuple[slice, slice] | None:
        i0, i1 = max(0, int((xlo - x0) / cell)), min(nx, int((xhi - x0) / cell) + 2)
        j0, j1 = max(0, int((ylo - y0) / cell)), min(ny, int((yhi - y0) / cell) + 2)
        return (slice(j0, j1), slice(i0, i1)) if i0 < i1 and j0 < j1 else None

    for cx, cy, r in disks:
        reach = r + cap
        w = window(cx - reach, cx + reach, cy - reach, cy + reach)
        if w is None:
            continue
        d = np.hypot(xs[None, w[1]] - cx, ys[w[0], None] - cy) - r
        np.minimum(field[w], d, out=field[w])
    for x1, y1, x2, y2, t in walls[:, :5]:
        reach = t / 2 + cap
        w = window(min(x1, x2) - reach, max(x1, x2) + reach, min(y1, y2) - reach, max(y1, y2) + reach)
        if w is None:
            continue
        dx, dy = x2 - x1, y2 - y1
        length2 = dx * dx + dy * dy
        px, py = xs[None, w[1]], ys[w[0], None]
        u = np.clip(((px - x1) * dx + (py - y1) * dy) / length2, 0.0, 1.0) if length2 > 0 else np.zeros((1, 1))
        d = np.hypot(px - (x1 + u * dx), py - (y1 + u * dy)) - t / 2
        np.minimum(field[w], d, out=field[w])
    return field


# ----- exact geometry (numba, for the searches and the refinement) ----------------------------------


@njit(**_JIT)
def _point_segment2(px, py, ax, ay, dx, dy):
    len2 = dx * dx + dy * dy
    u = 0.0
    if len2 > 0.0:
        u = ((px - ax) * dx + (py - ay) * dy) / len2
        u = min(1.0, max(0.0, u))
    ex = px - (ax + u * dx)
    ey = py - (ay + u * dy)
    return ex * ex + ey * ey


@njit(**_JIT)
def _segments2(ax, ay, adx, ady, bx, by, bdx, bdy):
    """Squared distance between segments a + s·ad and b + t·bd (s, t in [0, 1])."""
    cross = adx * bdy - ady * bdx
    if cross != 0.0:
        s = ((bx - ax) * bdy - (by - ay) * bdx) / cross
        t = ((bx - ax) * ady - (by - ay) * adx) / cross
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            return 0.0
    best = _point_segment2(ax, ay, bx, by, bdx, bdy)
    best = min(best, _point_segment2(ax + adx, ay + ady, bx, by, bdx, bdy))
    best = min(best, _point_segment2(bx, by, ax, ay, adx, ady))
    return min(best, _point_segment2(bx + bdx, by + bdy, ax, ay, adx, ady))


@njit(**_JIT)
def segment_clearance(ax, ay, bx, by, disks, walls):
    """Least distance from segment a–b to any obstacle surface (negative: it enters one)."""
    dx = bx - ax
    dy = by - ay
    best = np.inf
    for k in range(disks.shape[0]):
        best = min(best, math.sqrt(_point_segment2(disks[k, 0], disks[k, 1], ax, ay, dx, dy)) - disks[k, 2])
    for k in range(walls.shape[0]):
        d2 = _segments2(ax, ay, dx, dy, walls[k, 0], walls[k, 1], walls[k, 2] - walls[k, 0],
                        walls[k, 3] - walls[k, 1])
        best = min(best, math.sqrt(d2) - 0.5 * walls[k, 4])
    return best


# ----- searches -------------------------------------------------------------------------------------


@njit(**_JIT)
def _widest(field, sj, si, gj, gi):
    """Maximin clearance over 8-connected paths from (sj, si) to (gj, gi); a diagonal move also passes
    the two cells beside it. −inf if the goal cannot be reached at all (cannot happen on a grid)."""
    ny, nx = field.shape
    best = np.full((ny, nx), -np.inf)
    done = np.zeros((ny, nx), dtype=np.bool_)
    best[sj, si] = field[sj, si]
    heap = [(-field[sj, si], sj * nx + si)]
    while heap:
        neg, node = heapq.heappop(heap)
        j = node // nx
        i = node % nx
        if done[j, i]:
            continue
        done[j, i] = True
        if j == gj and i == gi:
            return -neg
        for dj in range(-1, 2):
            for di in range(-1, 2):
                if di == 0 and dj == 0:
                    continue
                jj = j + dj
                ii = i + di
                if jj < 0 or jj >= ny or ii < 0 or ii >= nx or done[jj, ii]:
                    continue
                through = min(-neg, field[jj, ii])
                if di != 0 and dj != 0:
                    through = min(through, field[j, ii], field[jj, i])
                if through > best[jj, ii]:
                    best[jj, ii] = through
                    heapq.heappush(heap, (-through, jj * nx + ii))
    return -np.inf


def _moves16() -> np.ndarray:
    """Rows (di, dj, checks, c1i, c1j, c2i, c2j): the move and the cells it crosses besides its ends."""
    rows = []
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        rows.append((di, dj, 0, 0, 0, 0, 0))
    for di in (1, -1):
        for dj in (1, -1):
            rows.append((di, dj, 2, di, 0, 0, dj))
            # knight moves: (2, 1) crosses cells (1, 0) and (1, 1); (1, 2) crosses (0, 1) and (1, 1)
            rows.append((2 * di, dj, 2, di, 0, di, dj))
            rows.append((di, 2 * dj, 2, 0, dj, di, dj))
    return np.array(rows, dtype=np.int64)


MOVES16 = _moves16()


@njit(**_JIT)
def _astar(free, sj, si, gj, gi, moves):
    """Shortest 16-connected path over `free` cells; (K, 2) cells (j, i) start to goal, empty if none."""
    ny, nx = free.shape
    cost = np.full((ny, nx), np.inf)
    parent = np.full((ny, nx), -1, dtype=np.int64)
    done = np.zeros((ny, nx), dtype=np.bool_)
    steps = np.empty(moves.shape[0])
    for m in range(moves.shape[0]):
        steps[m] = math.hypot(moves[m, 0], moves[m, 1])
    cost[sj, si] = 0.0
    heap = [(math.hypot(gj - sj, gi - si), sj * nx + si)]
    found = False
    while heap:
        _, node = heapq.heappop(heap)
        j = node // nx
        i = node % nx
        if done[j, i]:
            continue
        done[j, i] = True
        if j == gj and i == gi:
            found = True
            break
        here = cost[j, i]
        for m in range(moves.shape[0]):
            ii = i + moves[m, 0]
            jj = j + moves[m, 1]
            if jj < 0 or jj >= ny or ii < 0 or ii >= nx or done[jj, ii] or not free[jj, ii]:
                continue
            if moves[m, 2] and not (free[j + moves[m, 4], i + moves[m, 3]] and free[j + moves[m, 6], i + moves[m, 5]]):
                continue
            new = here + steps[m]
            if new < cost[jj, ii]:
                cost[jj, ii] = new
                parent[jj, ii] = node
                heapq.heappush(heap, (new + math.hypot(gj - jj, gi - ii), jj * nx + ii))
    if not found:
        return np.empty((0, 2), dtype=np.int64)
    count = 1
    node = gj * nx + gi
    while parent[node // nx, node % nx] != -1:
        node = parent[node // nx, node % nx]
        count += 1
    out = np.empty((count, 2), dtype=np.int64)
    node = gj * nx + gi
    for k in range(count - 1, -1, -1):
        out[k, 0] = node // nx
        out[k, 1] = node % nx
        node = parent[node // nx, node % nx]
    return out


# ----- refinement -----------------------------------------------------------------------------------


@njit(**_JIT)
def _shortcut(px, py, disks, walls, need):
    """Greedy line of sight: from each kept vertex, the farthest following vertex in a row still in sight."""
    n = px.size
    keep = np.zeros(n, dtype=np.bool_)
    keep[0] = True
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n and segment_clearance(px[i], py[i], px[j + 1], py[j + 1], disks, walls) > need:
            j += 1
        keep[j] = True
        i = j
    return px[keep].copy(), py[keep].copy()


@njit(**_JIT)
def _relax(px, py, disks, walls, need, sweeps):
    """Move each interior vertex towards the midpoint of its neighbours (the full way, or 1/2 … 1/64 of
    it) when both its segments stay clear; stops when nothing moves more than 1e-7 m."""
    n = px.size
    for _ in range(sweeps):
        moved = 0.0
        for k in range(1, n - 1):
            tx = 0.5 * (px[k - 1] + px[k + 1]) - px[k]
            ty = 0.5 * (py[k - 1] + py[k + 1]) - py[k]
            if tx * tx + ty * ty < 1e-18:
                continue
            lam = 1.0
            for _try in range(7):
                qx = px[k] + lam * tx
                qy = py[k] + lam * ty
                if (segment_clearance(px[k - 1], py[k - 1], qx, qy, disks, walls) > need
                        and segment_clearance(qx, qy, px[k + 1], py[k + 1], disks, walls) > need):
                    moved = max(moved, lam * math.hypot(tx, ty))
                    px[k] = qx
                    py[k] = qy
                    break
                lam *= 0.5
        if moved < 1e-7:
            break
    return px, py


def _subdivide(px: np.ndarray, py: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [px[:1]], [py[:1]]
    for k in range(px.size - 1):
        pieces = max(1, math.ceil(math.hypot(px[k + 1] - px[k], py[k + 1] - py[k]) / spacing))
        f = np.arange(1, pieces + 1) / pieces
        xs.append(px[k] + f * (px[k + 1] - px[k]))
        ys.append(py[k] + f * (py[k + 1] - py[k]))
    return np.concatenate(xs), np.concatenate(ys)


def polyline_length(px: np.ndarray, py: np.ndarray) -> float:
    return float(np.sum(np.hypot(np.diff(px), np.diff(py))))


def refine(px: np.ndarray, py: np.ndarray, disks: np.ndarray, walls: np.ndarray, need: float,
           spacings: tuple[float, ...] = SPACINGS, sweeps: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Shorten a collision-free polyline (clearance > `need` on every segment) while keeping it so."""
    px, py = np.array(px, dtype=float), np.array(py, dtype=float)
    px, py = _shortcut(px, py, disks, walls, need)
    for spacing in spacings:
        for _ in range(3):
            before = polyline_length(px, py)
            px, py = _subdivide(px, py, spacing)
            px, py = _relax(px, py, disks, walls, need, sweeps)
            px, py = _shortcut(px, py, disks, walls, need)
            if before - polyline_length(px, py) < 1e-6:
                break
    return px, py


def verify(px: np.ndarray, py: np.ndarray, disks: np.ndarray, walls: np.ndarray, need: float) -> bool:
    return all(segment_clearance(px[k], py[k], px[k + 1], py[k + 1], disks, walls) > need
               for k in range(px.size - 1))


# ----- the ground truth of one scene ----------------------------------------------------------------


def _grid(disks: np.ndarray, walls: np.ndarray, points: list[tuple[float, float]], r_w: float,
          cell: float) -> tuple[np.ndarray, float, float]:
    """The clearance field over the padded extent of the obstacles and `points`, with its origin."""
    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    if disks.shape[0]:
        xs += [float((disks[:, 0] - disks[:, 2]).min()), float((disks[:, 0] + disks[:, 2]).max())]
        ys += [float((disks[:, 1] - disks[:, 2]).min()), float((disks[:, 1] + disks[:, 2]).max())]
    if walls.shape[0]:
        half = walls[:, 4] / 2
        xs += [float((walls[:, [0, 2]].min(axis=1) - half).min()), float((walls[:, [0, 2]].max(axis=1) + half).max())]
        ys += [float((walls[:, [1, 3]].min(axis=1) - half).min()), float((walls[:, [1, 3]].max(axis=1) + half).max())]
    pad = r_w + 0.3
    x0, y0 = min(xs) - pad, min(ys) - pad
    nx = math.ceil((max(xs) + pad - x0) / cell)
    ny = math.ceil((max(ys) + pad - y0) / cell)
    return clearance_field(disks, walls, x0, y0, nx, ny, cell, r_w + CAP_BEYOND), x0, y0


def _rotated(disks: np.ndarray, walls: np.ndarray, points: list[tuple[float, float]], angle: float
             ) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float]]]:
    c, s = math.cos(angle), math.sin(angle)

    def turn(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return c * x - s * y, s * x + c * y

    d = disks.copy()
    d[:, 0], d[:, 1] = turn(disks[:, 0], disks[:, 1])
    w = walls.copy()
    w[:, 0], w[:, 1] = turn(walls[:, 0], walls[:, 1])
    w[:, 2], w[:, 3] = turn(walls[:, 2], walls[:, 3])
    moved = [tuple(float(v) for v in turn(np.array(p[0]), np.array(p[1]))) for p in points]
    return np.ascontiguousarray(d), np.ascontiguousarray(w), moved  # type: ignore[return-value]


#: Candidate searches: (grid rotation, moves). Grid paths carry the grid's directional bias (16-connected:
#: up to 2.75 %, 8-connected: up to 8.2 %), which can pick the wrong side of an obstacle when two ways
#: are nearly as long; refining several differently biased candidates and keeping the shortest guards
#: against that. atan(1/2)/2 rotates the 16-connected grid's worst direction onto its best.
CANDIDATES = ((0.0, MOVES16), (0.0, MOVES16[[0, 1, 2, 3, 4, 7, 10, 13]]), (0.5 * math.atan(0.5), MOVES16))


def ground_truth(disks: np.ndarray, walls: np.ndarray, start: tuple[float, float], goal: tuple[float, float],
                 r_w: float, cell: float = CELL) -> Truth:
    """Reachability, bottleneck clearance and shortest collision-free path length for a chair of
    protective radius `r_w` from `start` to `goal` (both (x, y), outside every inflated obstacle)."""
    began = time.perf_counter()
    disks = np.ascontiguousarray(np.asarray(disks, dtype=float).reshape(-1, 3))
    walls = np.ascontiguousarray(np.asarray(walls, dtype=float).reshape(-1, 5))
    need = r_w + 1e-9
    best: tuple[float, float, np.ndarray, bool] | None = None  # (length, grid length, path, verified)
    lengths: list[float] = []
    first_grid: float | None = None  # the first candidate's (16-connected, unturned) grid path length
    bottleneck = -math.inf
    cells_total = 0
    fields: dict[float, tuple[np.ndarray, float, float, tuple[int, int], tuple[int, int]]] = {}
    for angle, moves in CANDIDATES:
        d, w, (s, g) = (disks, walls, [start, goal]) if angle == 0.0 else _rotated(disks, walls, [start, goal], angle)
        if angle not in fields:
            field, x0, y0 = _grid(d, w, [s, g], r_w, cell)
            sj, si = int((s[1] - y0) / cell), int((s[0] - x0) / cell)
            gj, gi = int((g[1] - y0) / cell), int((g[0] - x0) / cell)
            fields[angle] = (field, x0, y0, (sj, si), (gj, gi))
            if angle == 0.0:
                cells_total = field.size
                bottleneck = float(_widest(field, sj, si, gj, gi))
                if bottleneck <= r_w:
                    return Truth(False, bottleneck - r_w, math.nan, math.nan, np.empty((0, 2)), False, cells_total,
                                 time.perf_counter() - began)
        field, x0, y0, (sj, si), (gj, gi) = fields[angle]
        cells = np.empty((0, 2), dtype=np.int64)
        for slack in (PATH_SLACK, 0.0):
            cells = _astar(field > r_w + slack, sj, si, gj, gi, moves)
            if cells.shape[0]:
                break
        if not cells.shape[0]:
            continue  # only a rotated grid can miss a gap within a cell of the chair's width
        px = x0 + (cells[:, 1] + 0.5) * cell
        py = y0 + (cells[:, 0] + 0.5) * cell
        px[0], py[0], px[-1], py[-1] = s[0], s[1], g[0], g[1]
        grid_length = polyline_length(px, py)
        ok = verify(px, py, d, w, need)
        if ok:
            px, py = refine(px, py, d, w, need)
            ok = verify(px, py, d, w, need)
        length = polyline_length(px, py)
        if angle != 0.0:
            c, sn = math.cos(-angle), math.sin(-angle)
            px, py = c * px - sn * py, sn * px + c * py
        lengths.append(length)
        if first_grid is None:
            first_grid = grid_length
        if best is None or (ok, -length) > (best[3], -best[0]):
            best = (length, grid_length, np.column_stack([px, py]), ok)
    assert best is not None and first_grid is not None
    return Truth(True, bottleneck - r_w, best[0], first_grid, best[2], best[3], cells_total,
                 time.perf_counter() - began, max(lengths) / min(lengths) - 1.0)


# ----- validation against closed forms --------------------------------------------------------------


def around_circle(s: tuple[float, float], g: tuple[float, float], c: tuple[float, float], R: float,
                  clockwise: bool | None = None) -> float:
    """Shortest path from s to g around the open disk (c, R): straight if it clears, else tangent–arc–
    tangent, on the shorter side or (`clockwise` True/False) on the given one."""
    sx, sy = s[0] - c[0], s[1] - c[1]
    gx, gy = g[0] - c[0], g[1] - c[1]
    ds, dg = math.hypot(sx, sy), math.hypot(gx, gy)
    turn = (math.atan2(sy, sx) - math.atan2(gy, gx)) % (2 * math.pi)  # clockwise angle from s to g
    sweep = {None: min(turn, 2 * math.pi - turn), True: turn, False: 2 * math.pi - turn}[clockwise]
    arc = sweep - math.acos(R / ds) - math.acos(R / dg)
    if arc <= 0:
        return math.hypot(gx - sx, gy - sy)
    return math.sqrt(ds * ds - R * R) + math.sqrt(dg * dg - R * R) + R * arc


def validate(r_w: float, cases: int = 24, seed: int = 12345) -> dict[str, object]:
    """Relative error (estimate / exact − 1) of `ground_truth` on closed-form cases, and the reachability
    threshold on doors just narrower and just wider than the chair."""
    rng = np.random.default_rng(seed)
    errors: list[float] = []
    grid_errors: list[float] = []
    kinds: dict[str, list[float]] = {"disk": [], "wall end": []}
    for k in range(cases):
        phi = rng.uniform(-math.pi, math.pi)
        rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        if k % 2 == 0:
            r = rng.uniform(0.2, 1.0)
            s = rot @ np.array([-rng.uniform(2.0, 5.0), rng.uniform(-0.4, 0.4)])
            g = rot @ np.array([rng.uniform(2.0, 5.0), rng.uniform(-0.4, 0.4)])
            disks, walls = np.array([[0.0, 0.0, r]]), np.empty((0, 5))
            exact = around_circle(tuple(s), tuple(g), (0.0, 0.0), r + r_w)
            kind = "disk"
        else:
            # A long wall across the way from s to g, passed around its upper end: closed form when
            # both tangent points lie on that end's half circle (checked; otherwise redrawn).
            t = rng.uniform(0.1, 0.25)
            top = rng.uniform(0.3, 1.0)
            while True:
                s = np.array([-rng.uniform(1.0, 4.0), rng.uniform(-1.5, top - 0.2)])
                g = np.array([rng.uniform(1.0, 4.0), rng.uniform(-1.5, top - 0.2)])
                R = t / 2 + r_w
                if all(_tangent_on_top((float(p[0]), float(p[1])), (0.0, top), R) for p in (s, g)):
                    break
            exact = around_circle(tuple(s), tuple(g), (0.0, top), R, clockwise=True)
            s, g = rot @ s, rot @ g
            a, b = rot @ np.array([0.0, -6.0]), rot @ np.array([0.0, top])
            disks, walls = np.empty((0, 3)), np.array([[a[0], a[1], b[0], b[1], t]])
            kind = "wall end"
        truth = ground_truth(disks, walls, (float(s[0]), float(s[1])), (float(g[0]), float(g[1])), r_w)
        error = truth.length / exact - 1.0
        errors.append(error)
        grid_errors.append(truth.grid_length / exact - 1.0)
        kinds[kind].append(error)
    threshold = []
    for delta in (-0.03, -0.01, 0.01, 0.03):
        width = 2 * r_w + delta
        walls = door_room(width)
        truth = ground_truth(np.empty((0, 3)), walls, (-2.0, 1.0), (3.0, 1.0), r_w)
        threshold.append((delta, truth.reachable, truth.bottleneck))
    return {"errors": errors, "grid_errors": grid_errors, "kinds": kinds, "threshold": threshold}


def _tangent_on_top(p: tuple[float, float], c: tuple[float, float], R: float) -> bool:
    """Both tangent points from p to circle (c, R) that the path around the top uses lie above c."""
    dx, dy = p[0] - c[0], p[1] - c[1]
    d = math.hypot(dx, dy)
    if d <= R * 1.05:
        return False
    base = math.atan2(dy, dx)
    off = math.acos(R / d)
    # The tangent point on the far side from the wall (towards the top) is at base ∓ off.
    point = base - off if dx < 0 else base + off
    return math.sin(point) > 0.02


def door_room(width: float, t: float = 0.15) -> np.ndarray:
    """Walls of a closed 6 × 4 m room (x 0…6, y −1…3) whose west wall has a door of clear `width` at y 1."""
    half = width / 2 + t / 2
    return np.array([[0.0, -1.0, 0.0, 1.0 - half, t], [0.0, 1.0 + half, 0.0, 3.0, t], [0.0, 3.0, 6.0, 3.0, t],
                     [6.0, 3.0, 6.0, -1.0, t], [6.0, -1.0, 0.0, -1.0, t]])
