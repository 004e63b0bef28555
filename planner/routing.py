"""Global routes through free space, so LbCS is not trapped in local minima (beyond the paper).

A clearance grid (distance from each cell centre to the nearest obstacle surface) is built once per
scene and chair size; A* on it finds a path for the chair's protective radius plus a margin, and
line-of-sight shortcutting reduces it to a few waypoints. The LbCS controller then drives to each
waypoint in turn. Where no route exists, a widest-path search says why: the destination is enclosed, or
the narrowest gap on the best way is too small for this chair.
"""

from __future__ import annotations

import heapq
import itertools
import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar, cast

import numpy as np

from planner import kernels
from planner.jit import BoolArray, FloatArray, IntArray, kernel
from planner.model import InvalidParameter, Scene

T = TypeVar("T")

#: Clearance margins tried beyond r_w, as fractions of r_w, widest first.
MARGINS = (0.5, 0.3, 0.15, 0.05)
#: A wider margin is taken only if its route is at most this much longer than the tightest one.
MARGIN_DETOUR = 1.05
#: Routes that keep clear (keep_clear > 0): the A* step cost at contact, over 1, and how far below the
#: path's own clearance a shortcut may pass, m.
CLEARANCE_WEIGHT = 3.0
SHORTCUT_SLACK = 0.05
#: Routes remembered per Router, and Routers per RouterCache.
ROUTE_MEMO = 256
ROUTER_CACHE = 16
#: Longest leg between waypoints, in protective radii.
MAX_LEG_RADII = 4.0
#: Grid cells: no coarser than r_w / CELLS_PER_RADIUS unless that would make more than MAX_CELLS.
#: Fine cells matter: a gap is found only if a cell centre lies where the clearance suffices.
MAX_CELLS = 2_000_000
#: Grid cells a RouterCache holds at most: four grids of the largest size (a router of MAX_CELLS cells holds
#: ~31 MB, ~66 MB at the peak of a search; BENCHMARKS.md), however many small ones that is.
ROUTER_CACHE_CELLS = 4 * MAX_CELLS
CELLS_PER_RADIUS = 20.0
#: Clearances are computed exactly up to this many r_w from an obstacle, and capped there.
CLEARANCE_CAP_RADII = 3.0

_NEIGHBOURS = np.array([(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)], dtype=np.int64)


class NoRoute(Exception):
    """No collision-free way from start to goal for this chair; `reason` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class Route:
    waypoints: np.ndarray  # (M, 2): intermediate waypoints, then the goal
    length: float  # polyline length from the start through the waypoints, m
    margin: float  # clearance kept beyond r_w along the route, m
    narrowest_gap: float  # least distance from the route to an obstacle surface, m


@kernel
def _stamp_disks(field: FloatArray, x0: float, y0: float, cell: float, xs: FloatArray, ys: FloatArray, rs: FloatArray,
                 cap: float) -> FloatArray:
    """`field` with the disks (xs, ys, rs) added as obstacles (in place): each cell's clearance becomes the
    smaller of its own and its distance to every disk's surface, within `cap` of the disk."""
    ny, nx = field.shape
    for k in range(xs.size):
        reach = rs[k] + cap
        i0 = max(0, int((xs[k] - reach - x0) / cell))
        i1 = min(nx - 1, int((xs[k] + reach - x0) / cell) + 1)
        j0 = max(0, int((ys[k] - reach - y0) / cell))
        j1 = min(ny - 1, int((ys[k] + reach - y0) / cell) + 1)
        for j in range(j0, j1 + 1):
            py = y0 + (j + 0.5) * cell
            for i in range(i0, i1 + 1):
                px = x0 + (i + 0.5) * cell
                gap = math.sqrt((px - xs[k]) ** 2 + (py - ys[k]) ** 2) - rs[k]
                if gap < field[j, i]:
                    field[j, i] = gap
    return field


@kernel
def _clearance_field(x0: float, y0: float, cell: float, nx: int, ny: int, ox: FloatArray, oy: FloatArray, r: FloatArray,
                     walls_raw: FloatArray, cap: float) -> FloatArray:
    """Distance from each cell centre to the nearest obstacle surface (negative inside), capped at
    `cap`. Each obstacle visits only the cells within `cap` of it, so the cost grows with the obstacles'
    count, not with the count times the grid."""
    field = np.full((ny, nx), cap)
    _stamp_disks(field, x0, y0, cell, ox, oy, r, cap)
    for k in range(walls_raw.shape[0]):
        ax, ay, bx, by = walls_raw[k, 0], walls_raw[k, 1], walls_raw[k, 2], walls_raw[k, 3]
        half = 0.5 * walls_raw[k, 4]
        reach = half + cap
        i0 = max(0, int((min(ax, bx) - reach - x0) / cell))
        i1 = min(nx - 1, int((max(ax, bx) + reach - x0) / cell) + 1)
        j0 = max(0, int((min(ay, by) - reach - y0) / cell))
        j1 = min(ny - 1, int((max(ay, by) + reach - y0) / cell) + 1)
        for j in range(j0, j1 + 1):
            py = y0 + (j + 0.5) * cell
            for i in range(i0, i1 + 1):
                px = x0 + (i + 0.5) * cell
                gap = math.sqrt(kernels._point_segment_distance2(px, py, ax, ay, bx - ax, by - ay)) - half
                if gap < field[j, i]:
                    field[j, i] = gap
    return field


@kernel
def _astar(free: BoolArray, cost: FloatArray, start_j: int, start_i: int, goal_j: int, goal_i: int,
           neighbours: IntArray) -> IntArray:
    """8-connected A* on `free` cells (start and goal count as free), each step costing its length times
    the mean of its two cells' `cost` (≥ 1, so the straight-line heuristic stays admissible; an empty
    `cost` is 1 everywhere). Returns the cell path, goal first; empty when there is none."""
    ny, nx = free.shape
    uniform = cost.shape[0] == 0
    best = np.full((ny, nx), np.inf)
    parent = np.full((ny, nx), -1, dtype=np.int64)
    closed = np.zeros((ny, nx), dtype=np.bool_)
    best[start_j, start_i] = 0.0
    heap = [(math.hypot(goal_j - start_j, goal_i - start_i), 0.0, start_j * nx + start_i)]
    found = False
    while heap:
        _, spent, node = heapq.heappop(heap)
        j = node // nx
        i = node % nx
        if closed[j, i]:
            continue
        closed[j, i] = True
        if j == goal_j and i == goal_i:
            found = True
            break
        for n in range(neighbours.shape[0]):
            di = neighbours[n, 0]
            dj = neighbours[n, 1]
            jj = j + dj
            ii = i + di
            if jj < 0 or jj >= ny or ii < 0 or ii >= nx or closed[jj, ii]:
                continue
            if not free[jj, ii] and not (jj == goal_j and ii == goal_i):
                continue
            if di != 0 and dj != 0 and not (free[j, ii] and free[jj, i]):
                continue  # no corner cutting between two blocked cells
            step = 1.4142135623730951 if di != 0 and dj != 0 else 1.0
            new_cost = spent + (step if uniform else step * 0.5 * (cost[j, i] + cost[jj, ii]))
            if new_cost < best[jj, ii]:
                best[jj, ii] = new_cost
                parent[jj, ii] = node
                heapq.heappush(heap, (new_cost + math.hypot(goal_j - jj, goal_i - ii), new_cost, jj * nx + ii))
    path = np.empty((0, 2), dtype=np.int64)
    if not found:
        return path
    count = 1
    node = goal_j * nx + goal_i
    while parent[node // nx, node % nx] != -1:
        node = parent[node // nx, node % nx]
        count += 1
    path = np.empty((count, 2), dtype=np.int64)
    node = goal_j * nx + goal_i
    for k in range(count):
        path[k, 0] = node // nx
        path[k, 1] = node % nx
        node = parent[node // nx, node % nx]
    return path


_UNIFORM_COST = np.empty((0, 0))


def _clearance_cost(field: FloatArray, radius: float, keep_clear: float) -> FloatArray:
    """Per-cell step cost for A*: 1 where the chair would keep `keep_clear` m from every obstacle surface,
    rising linearly to 1 + CLEARANCE_WEIGHT at contact (an inflation layer, as Nav2's costmaps have); empty
    (1 everywhere, no grid-sized array made) when `keep_clear` is 0."""
    if keep_clear <= 0.0:
        return _UNIFORM_COST
    shortfall = np.clip((keep_clear - (field - radius)) / keep_clear, 0.0, 1.0)
    return 1.0 + CLEARANCE_WEIGHT * shortfall


@kernel
def _widest(field: FloatArray, start_j: int, start_i: int, goal_j: int, goal_i: int, neighbours: IntArray) -> float:
    """Largest c such that some 4/8-connected path from start to goal keeps every cell's clearance ≥ c
    (maximin Dijkstra); −inf when the goal is walled off even for a point."""
    ny, nx = field.shape
    best = np.full((ny, nx), -np.inf)
    best[start_j, start_i] = np.inf
    heap = [(-np.inf, start_j * nx + start_i)]
    while heap:
        neg, node = heapq.heappop(heap)
        width = -neg
        j = node // nx
        i = node % nx
        if width < best[j, i]:
            continue
        if j == goal_j and i == goal_i:
            return width
        for n in range(neighbours.shape[0]):
            jj = j + neighbours[n, 1]
            ii = i + neighbours[n, 0]
            if jj < 0 or jj >= ny or ii < 0 or ii >= nx:
                continue
            through = min(width, field[jj, ii]) if not (jj == goal_j and ii == goal_i) else width
            if neighbours[n, 0] != 0 and neighbours[n, 1] != 0:
                through = min(through, field[j, ii], field[jj, i])  # no corner cutting, as in A*
            if through > best[jj, ii] and field[jj, ii] > 0.0:
                best[jj, ii] = through
                heapq.heappush(heap, (-through, jj * nx + ii))
    return -np.inf


@kernel
def _components(free: BoolArray, neighbours: IntArray) -> IntArray:
    """Connected groups of `free` cells (8-connected, as A* moves): a label ≥ 0 per free cell, -1 elsewhere."""
    ny, nx = free.shape
    labels = np.full((ny, nx), -1, dtype=np.int64)
    stack = np.empty(ny * nx, dtype=np.int64)
    count = 0
    for j0 in range(ny):
        for i0 in range(nx):
            if not free[j0, i0] or labels[j0, i0] >= 0:
                continue
            labels[j0, i0] = count
            stack[0] = j0 * nx + i0
            top = 1
            while top > 0:
                top -= 1
                j, i = divmod(stack[top], nx)
                for k in range(neighbours.shape[0]):
                    jj, ii = j + neighbours[k, 0], i + neighbours[k, 1]
                    if 0 <= jj < ny and 0 <= ii < nx and free[jj, ii] and labels[jj, ii] < 0:
                        labels[jj, ii] = count
                        stack[top] = jj * nx + ii
                        top += 1
            count += 1
    return labels


def _as_disks(extra: np.ndarray | Sequence[Sequence[float]] | None) -> np.ndarray:
    """Extra disk obstacles as an (n, 3) array of x, y, radius (other chairs standing on the floor)."""
    if extra is None:
        return np.empty((0, 3))
    disks = np.ascontiguousarray(np.asarray(extra, dtype=np.float64).reshape(-1, 3))
    if not np.all(np.isfinite(disks)) or np.any(disks[:, 2] < 0):
        raise ValueError("extra disks must be finite with radius ≥ 0")
    return disks


@dataclass(frozen=True)
class Grid:
    """One clearance grid: cell (j, i) has its centre at (x0 + (i + ½)·cell, y0 + (j + ½)·cell) and `field`
    holds the distance from there to the nearest obstacle surface. Never changed once built: a Router that
    grows builds a new one and swaps it in, so a reader holding a Grid always sees one consistent grid."""

    x0: float
    y0: float
    cell: float
    nx: int
    ny: int
    field: np.ndarray
    version: int

    def covers(self, x: float, y: float) -> bool:
        return self.x0 <= x < self.x0 + self.nx * self.cell and self.y0 <= y < self.y0 + self.ny * self.cell

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        i = min(self.nx - 1, max(0, int((x - self.x0) / self.cell)))
        j = min(self.ny - 1, max(0, int((y - self.y0) / self.cell)))
        return j, i

    def cells_of(self, points: np.ndarray) -> tuple[IntArray, IntArray]:
        """(j, i) index arrays of the cells holding `points` (n, 2), clamped to the grid."""
        i = np.clip(((points[:, 0] - self.x0) / self.cell).astype(np.int64), 0, self.nx - 1)
        j = np.clip(((points[:, 1] - self.y0) / self.cell).astype(np.int64), 0, self.ny - 1)
        return j, i

    def centre(self, j: int, i: int) -> tuple[float, float]:
        return self.x0 + (i + 0.5) * self.cell, self.y0 + (j + 0.5) * self.cell


def reachable_cells(grid: Grid, radius: float, start: Sequence[float], blocking: np.ndarray) -> BoolArray:
    """Cells of `grid` a chair of `radius` standing at `start` can drive to, past the disks in `blocking`
    (rows x, y, radius) and with the routing's least margin (one flood fill of the grid)."""
    field = grid.field.copy()
    blocking = np.asarray(blocking, dtype=float).reshape(-1, 3)
    if blocking.shape[0]:
        _stamp_disks(field, grid.x0, grid.y0, grid.cell, np.ascontiguousarray(blocking[:, 0]),
                     np.ascontiguousarray(blocking[:, 1]), np.ascontiguousarray(blocking[:, 2]), 2.0 * radius)
    labels = _components(field > radius * (1.0 + MARGINS[-1]), _NEIGHBOURS)
    j0, i0 = grid.cell_of(float(start[0]), float(start[1]))
    # The chair may stand nearer an obstacle than the margin (it got there driving): the group of a free
    # cell next to it, as Router.unreachable does.
    for dj in (0, -1, 1, -2, 2):
        for di in (0, -1, 1, -2, 2):
            jj, ii = j0 + dj, i0 + di
            if 0 <= jj < grid.ny and 0 <= ii < grid.nx and labels[jj, ii] >= 0:
                group: BoolArray = labels == labels[jj, ii]
                return group
    return np.zeros(labels.shape, dtype=bool)


class Router:
    """Routes for one scene and one chair size. Build once (the clearance grid is the costly part) and
    ask for many routes; callers cache it by floor-plan version and r_w. The grid covers the scene (or
    `extent`) and grows when a route starts or ends outside it."""

    def __init__(self, scene: Scene, protective_radius: float, extent: Sequence[float] | None = None,
                 cell: float | None = None, max_leg: float | None = None) -> None:
        self.scene = scene
        self.radius = float(protective_radius)
        # Legs longer than this are split: L = H·(α + Σβ/W) weighs the obstacles' push by the squared
        # distance to the target, so a far target turns a doorway's mouth into a trap.
        self.max_leg = MAX_LEG_RADII * self.radius if max_leg is None else float(max_leg)
        self._cell_request = cell
        self._walls = np.ascontiguousarray(scene.walls)
        # Remembered routes by (start x, y, goal x, y, keep_clear).
        self._routes: OrderedDict[tuple[float, float, float, float, float], Route] = OrderedDict()
        self._lock = threading.Lock()  # the memo and a growing grid are shared by concurrent pre-flights
        self._derived: dict[Hashable, tuple[int, Any]] = {}
        self._build(scene.bounds() if extent is None else tuple(float(v) for v in extent))

    def _build(self, extent: Sequence[float]) -> None:
        xmin, ymin, xmax, ymax = extent
        pad = 2.0 * self.radius
        xmin, ymin, xmax, ymax = xmin - pad, ymin - pad, xmax + pad, ymax + pad
        area = max((xmax - xmin) * (ymax - ymin), 1e-12)
        cell = self._cell_request
        cell = float(cell) if cell else max(self.radius / CELLS_PER_RADIUS, math.sqrt(area / MAX_CELLS))
        nx = max(2, math.ceil((xmax - xmin) / cell))
        ny = max(2, math.ceil((ymax - ymin) / cell))
        s = self.scene
        field = _clearance_field(xmin, ymin, cell, nx, ny, s.x, s.y, s.radius, self._walls,
                                 CLEARANCE_CAP_RADII * self.radius)
        previous = getattr(self, "grid", None)
        # One assignment: readers on other threads see the old grid or the new one, never a mixture.
        self.grid = Grid(xmin, ymin, cell, nx, ny, field, 1 if previous is None else previous.version + 1)

    def derived(self, key: Hashable, build: Callable[[Router], T]) -> T:
        """What ``build(self)`` makes of this router's grid (the fleet's passage map), made once per grid
        version and ``key``: the many short fleet simulations of one floor (pre-flights) share it instead of
        each paying for its distance transform."""
        version = self.grid.version
        found = self._derived.get(key)
        if found is not None and found[0] == version:
            return cast(T, found[1])  # made by `build` for this key: a key always has the same `build`
        made = build(self)
        with self._lock:
            self._derived[key] = (version, made)
        return made

    # The grid's parts, for readers that need only one of them (take `grid` once to read several).
    @property
    def version(self) -> int:
        return self.grid.version

    @property
    def field(self) -> np.ndarray:
        return self.grid.field

    @property
    def cell(self) -> float:
        return self.grid.cell

    @property
    def x0(self) -> float:
        return self.grid.x0

    @property
    def y0(self) -> float:
        return self.grid.y0

    @property
    def nx(self) -> int:
        return self.grid.nx

    @property
    def ny(self) -> int:
        return self.grid.ny

    def _extend(self, *points: tuple[float, float]) -> None:
        """Grow the grid to take in `points` (with the usual padding) when they lie outside it."""
        grid = self.grid
        if all(grid.covers(*p) for p in points):
            return
        pad = 2.0 * self.radius
        xs = [grid.x0 + pad, grid.x0 + grid.nx * grid.cell - pad, *(p[0] for p in points)]
        ys = [grid.y0 + pad, grid.y0 + grid.ny * grid.cell - pad, *(p[1] for p in points)]
        self._build((min(xs), min(ys), max(xs), max(ys)))

    def covers(self, x: float, y: float) -> bool:
        return self.grid.covers(x, y)

    def _cell_of(self, x: float, y: float) -> tuple[int, int]:
        return self.grid.cell_of(x, y)

    def _centre(self, j: int, i: int) -> tuple[float, float]:
        return self.grid.centre(j, i)

    def _sight(self, a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
               extra: np.ndarray | None = None) -> float:
        s = self.scene
        if extra is None or not extra.shape[0]:
            return float(kernels.segment_clearance(a[0], a[1], b[0], b[1], s.x, s.y, s.radius, self._walls))
        return float(kernels.segment_clearance(a[0], a[1], b[0], b[1], np.concatenate([s.x, extra[:, 0]]),
                                               np.concatenate([s.y, extra[:, 1]]),
                                               np.concatenate([s.radius, extra[:, 2]]), self._walls))

    def sight(self, a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
              extra: np.ndarray | None = None) -> float:
        """Least distance from the segment a–b to any obstacle's surface (and to the `extra` disks), m."""
        return self._sight(a, b, None if extra is None else _as_disks(extra))

    def clearance_at(self, x: float, y: float) -> float:
        """The grid's clearance (distance to the nearest obstacle surface) at the cell holding (x, y), m."""
        grid = self.grid
        j, i = grid.cell_of(x, y)
        return float(grid.field[j, i])

    def _shortcut(self, points: list[tuple[float, float]], needed: float, extra: np.ndarray | None = None,
                  gaps: np.ndarray | None = None, keep_clear: float = 0.0) -> list[tuple[float, float]]:
        """Greedy string pulling: from each kept point, jump to the farthest later point in sight — a chord
        whose distance to every obstacle surface is at least `needed` (r_w plus a margin). With `keep_clear`
        > 0 it also keeps the path's own clearance up to that: a chord from point i to j passes at least
        min(keep_clear, the least of `gaps` (each point's clearance) from i to j) − SHORTCUT_SLACK from every
        obstacle surface."""
        kept = [points[0]]
        i = 0
        while i < len(points) - 1:
            # own[k]: the path's least clearance from point i to i + k
            own = np.minimum.accumulate(gaps[i:]) if keep_clear > 0.0 and gaps is not None else None
            # A start nearer an obstacle than `needed` (and the cells it escapes by, `_escape`) may leave on a
            # chord that gets no nearer than it stands.
            here = min(needed, self._sight(points[i], points[i], extra))
            j = len(points) - 1
            while j > i + 1:
                floor = here if own is None else max(
                    here, self.radius + min(keep_clear, float(own[j - i])) - SHORTCUT_SLACK)
                if self._sight(points[i], points[j], extra) >= floor:
                    break
                j -= 1
            kept.append(points[j])
            i = j
        return kept

    def route(self, start: Sequence[float], goal: Sequence[float],
              extra: np.ndarray | Sequence[Sequence[float]] | None = None, keep_clear: float = 0.0) -> Route:
        """Waypoints from `start` (x, y) to `goal` (x, y); raises NoRoute with the reason.

        `extra`: more disk obstacles for this route only, rows (x, y, radius) — other chairs standing on
        the floor (their protective radius); the chair keeps its own radius plus a margin from them too.
        `keep_clear` (m, default 0): the clearance the route keeps from obstacles wherever the floor leaves
        room for it — through a door narrower than that, along its middle — at the price of a longer way
        (A* with an inflation cost, as Nav2's costmaps have); 0 gives the shortest route.
        """
        if not (math.isfinite(keep_clear) and keep_clear >= 0.0):
            raise InvalidParameter("keep_clear", f"must be a finite number ≥ 0 (m), got {keep_clear}")
        keep_clear = float(keep_clear)
        start_xy = (float(start[0]), float(start[1]))
        goal_xy = (float(goal[0]), float(goal[1]))
        disks = _as_disks(extra)
        if disks.shape[0]:
            with self._lock:  # not remembered: the other chairs will have moved on
                return self._plan(start_xy, goal_xy, disks, keep_clear)
        key = (*start_xy, *goal_xy, keep_clear)
        with self._lock:
            if key in self._routes:  # the same trip again (a routine from where the chair parks)
                self._routes.move_to_end(key)
                return self._routes[key]
            found = self._plan(start_xy, goal_xy, None, keep_clear)
            self._routes[key] = found
            if len(self._routes) > ROUTE_MEMO:
                self._routes.popitem(last=False)
            return found

    def _plan(self, start_xy: tuple[float, float], goal_xy: tuple[float, float],
              extra: np.ndarray | None = None, keep_clear: float = 0.0) -> Route:
        extra = None if extra is None or not extra.shape[0] else extra
        self._extend(start_xy, goal_xy)
        grid = self.grid
        sj, si = grid.cell_of(*start_xy)
        gj, gi = grid.cell_of(*goal_xy)
        if self._sight(start_xy, goal_xy, extra) >= self.radius + max(self.radius * MARGINS[0], keep_clear):
            return self._made([goal_xy], start_xy, self.radius * MARGINS[0], extra)
        field = grid.field
        if extra is not None:
            field = _stamp_disks(grid.field.copy(), grid.x0, grid.y0, grid.cell, extra[:, 0], extra[:, 1],
                                 extra[:, 2], CLEARANCE_CAP_RADII * self.radius)
        cost = _clearance_cost(field, self.radius, keep_clear)
        escape = self._escape(field, sj, si)
        found: list[tuple[float, list[tuple[float, float]], float]] = []
        for fraction in reversed(MARGINS):  # tightest first: it is the shortest
            margin = fraction * self.radius
            # Between two neighbouring free centres the clearance dips by at most 0.71 cell (the field is
            # 1-Lipschitz); the margin, at least a cell, absorbs that, so the chair's disk stays clear.
            free = field > self.radius + margin
            if escape is not None:
                j0, i0, mask = escape
                free[j0:j0 + mask.shape[0], i0:i0 + mask.shape[1]] |= mask
            cells = _astar(free, cost, sj, si, gj, gi, _NEIGHBOURS)
            if cells.shape[0] == 0:
                break
            inner = cells[::-1][1:-1]
            points = [start_xy] + [grid.centre(j, i) for j, i in inner] + [goal_xy]
            # Start and goal may sit nearer obstacles than the margin; they are checked in full elsewhere.
            gaps = None
            if keep_clear > 0.0:
                gaps = np.concatenate([[np.inf], field[inner[:, 0], inner[:, 1]] - self.radius, [np.inf]])
            kept = self._shortcut(points, self.radius + 0.5 * margin, extra, gaps, keep_clear)
            length = sum(math.dist(p, q) for p, q in itertools.pairwise(kept))
            if found and length > MARGIN_DETOUR * found[0][0]:
                break
            found.append((length, kept, margin))
        if not found:
            raise NoRoute(self._why_not(sj, si, gj, gi, field))  # same grid: field is grid.field or its copy
        _, kept, margin = found[-1]
        return self._made(kept[1:], start_xy, margin, extra)

    def _escape(self, field: np.ndarray, sj: int, si: int) -> tuple[int, int, np.ndarray] | None:
        """Cells a chair standing at cell (sj, si) nearer an obstacle than the tightest margin may leave
        through: within MARGINS[0] r_w of it and at least as clear as where it stands, so it gets no nearer
        to anything (A* counts only the start itself as free, and from such a place every neighbour may be
        blocked: a chair that driving left 7 mm nearer a hall wall than the margin waited there for good).
        Returns (j0, i0, mask) of a window of the grid, or None when the start is clear of the margin."""
        start_field = float(field[sj, si])
        if start_field > self.radius * (1.0 + MARGINS[-1]) or start_field <= 0.0:
            return None
        cell = self.grid.cell
        reach = MARGINS[0] * self.radius
        k = int(reach / cell) + 1
        j0, j1 = max(0, sj - k), min(field.shape[0], sj + k + 1)
        i0, i1 = max(0, si - k), min(field.shape[1], si + k + 1)
        dj, di = np.meshgrid(np.arange(j0, j1) - sj, np.arange(i0, i1) - si, indexing="ij")
        mask = (np.hypot(dj, di) * cell <= reach) & (field[j0:j1, i0:i1] >= start_field)
        return j0, i0, mask

    def _made(self, waypoints: list[tuple[float, float]], start: tuple[float, float], margin: float,
              extra: np.ndarray | None = None) -> Route:
        points = [start]
        for point in waypoints:
            pieces = max(1, math.ceil(math.dist(points[-1], point) / self.max_leg))
            previous = points[-1]
            points += [(previous[0] + (point[0] - previous[0]) * k / pieces,
                        previous[1] + (point[1] - previous[1]) * k / pieces) for k in range(1, pieces + 1)]
        waypoints = points[1:]
        length = sum(math.dist(p, q) for p, q in itertools.pairwise(points))
        narrowest = min(self._sight(p, q, extra) for p, q in itertools.pairwise(points))
        return Route(np.array(waypoints, dtype=float).reshape(-1, 2), length, margin, narrowest)

    def unreachable(self, points: Sequence[Sequence[float]]) -> list[tuple[int, str]]:
        """Which of `points` (x, y) a chair of this size cannot reach from most of the others, each with the
        reason (the narrowest gap on the widest way there). One flood fill of the grid, however many points:
        the check a floor plan gets when it is stored."""
        if len(points) < 2:
            return []
        with self._lock:
            self._extend(*((float(p[0]), float(p[1])) for p in points))
            grid = self.grid
        free = grid.field > self.radius * (1.0 + MARGINS[-1])
        labels = _components(free, _NEIGHBOURS)
        cells = [grid.cell_of(float(p[0]), float(p[1])) for p in points]
        groups = []
        for j, i in cells:
            # A point may stand nearer an obstacle than the routing margin (A* lets start and goal be so):
            # it belongs to the group of a free cell next to it.
            label = -1
            for dj in (0, -1, 1):
                for di in (0, -1, 1):
                    jj, ii = j + dj, i + di
                    if label < 0 and 0 <= jj < grid.ny and 0 <= ii < grid.nx:
                        label = int(labels[jj, ii])
            groups.append(label)
        counted = [g for g in groups if g >= 0]
        if not counted:
            return [(k, "enclosed: no way leads out of it for this chair") for k in range(len(points))]
        main = max(set(counted), key=counted.count)
        anchor = cells[groups.index(main)]
        return [(k, self._why_not(j, i, *anchor)) for k, ((j, i), group) in enumerate(zip(cells, groups, strict=True))
                if group != main]

    def reaches(self, start: Sequence[float], goal: Sequence[float], blocking: np.ndarray) -> bool:
        """Whether a chair of this size standing at `start` can drive to `goal` past the disks in `blocking`
        (rows x, y, radius), with the routing's least margin (`reachable_cells`). A goal nearer an obstacle
        than the margin (a spot by a table) counts by a free cell next to it."""
        with self._lock:
            self._extend((float(start[0]), float(start[1])), (float(goal[0]), float(goal[1])))
            grid = self.grid
        reachable = reachable_cells(grid, self.radius, start, blocking)
        j, i = grid.cell_of(float(goal[0]), float(goal[1]))
        return bool(reachable[max(0, j - 2):j + 3, max(0, i - 2):i + 3].any())

    def _why_not(self, sj: int, si: int, gj: int, gi: int, field: np.ndarray | None = None) -> str:
        width = float(_widest(self.field if field is None else field, sj, si, gj, gi, _NEIGHBOURS))
        if not math.isfinite(width) or width <= 0.0:
            return "destination enclosed: no way leads there from the start, whatever the chair's size"
        return (f"no gap wide enough for this chair: narrowest {2.0 * width:.3f} m, "
                f"chair needs {2.0 * (self.radius + MARGINS[-1] * self.radius):.3f} m")


class RouterCache:
    """Routers by key — e.g. (floor plan id, plan version, r_w) — so each plan and chair size builds its
    clearance grid once. Least recently used ones are dropped; safe to share between threads."""

    def __init__(self, size: int = ROUTER_CACHE, max_cells: int = ROUTER_CACHE_CELLS) -> None:
        self._size = size
        self._max_cells = max_cells
        self._routers: OrderedDict[Hashable, Router] = OrderedDict()
        self._lock = threading.Lock()

    def cells(self) -> int:
        """Grid cells held by the cached routers (each about 16 bytes while cached, more during a search)."""
        with self._lock:
            return sum(router.grid.nx * router.grid.ny for router in self._routers.values())

    def get(self, key: Hashable, scene: Scene, protective_radius: float,
            extent: Sequence[float] | None = None) -> Router:
        """The Router for `key`, built on first use over `extent` (xmin, ymin, xmax, ymax; default the
        scene's obstacles)."""
        with self._lock:
            router = self._routers.get(key)
            if router is not None:
                self._routers.move_to_end(key)
                return router
        router = Router(scene, protective_radius, extent=extent)  # built outside the lock: it takes a while
        with self._lock:
            self._routers[key] = router
            # Bounded by count and by memory: a few routers of the largest plans fill it as a dozen small ones do.
            held = sum(r.grid.nx * r.grid.ny for r in self._routers.values())
            while len(self._routers) > 1 and (len(self._routers) > self._size or held > self._max_cells):
                _, dropped = self._routers.popitem(last=False)
                held -= dropped.grid.nx * dropped.grid.ny
        return router
