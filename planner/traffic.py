"""Traffic between chairs on one floor: one-way passages and the claims that share them (beyond the paper).

Potential fields alone deadlock two chairs that meet head-on where they cannot pass (a doorway, a
corridor one chair wide: a symmetric saddle of L). Where two chairs *can* pass each other, the moving-
obstacle term of L and the per-tick safety filter let them; where they cannot, chairs take turns, as
Open-RMF's traffic schedule and the zone controllers of warehouse vehicle fleets do:

* `PassageMap` marks the places on a floor where two chairs of this size cannot pass: every point
  whose chair disk does not fit, together with room for a second chair beside it, in one free disk of
  radius 2 r + margins (a morphological opening of free space, computed on the router's clearance grid
  with an exact distance transform). Doorways and corridor pinches come out narrow; halls and rooms wide.
* A route's `stretches` are its runs through narrow places, merged where the wide gap between two is too
  short to wait in, and grown at both ends by a buffer so that a chair waiting before one is clear of a
  chair leaving it.
* `Claims` is the register of who may drive which stretch: a chair asks before it reaches a stretch; it
  is granted when no granted claim and no earlier waiting request conflicts with it (first come, first
  served — a stream of chairs one way cannot starve a chair waiting to go the other way). Two claims
  conflict when their remaining parts come within r_i + r_j + margin of each other while not heading the
  same way; chairs following each other the same way share a stretch.

Pure: numpy and numba, no I/O; the fleet coordinator (planner.fleet) is its one user.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.jit import BoolArray, FloatArray, IntArray, kernel
from planner.model import Scene
from planner.routing import MARGINS, Router, reachable_cells

#: Spacing of the points a route stretch is sampled at, m.
SAMPLE_SPACING = 0.1
#: Directions closer than this (cosine) count as "the same way": such chairs may follow each other.
SAME_WAY_COS = 0.5
_FAR = 1e20


@kernel
def _squared_distance_1d(f: FloatArray, out: FloatArray, v: IntArray, z: FloatArray) -> None:
    """Felzenszwalb & Huttenlocher's lower envelope of parabolas: out[q] = min_p (q − p)² + f[p]."""
    n = f.size
    k = 0
    v[0] = 0
    z[0] = -_FAR
    z[1] = _FAR
    for q in range(1, n):
        s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        while s <= z[k]:
            k -= 1
            s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = _FAR
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        out[q] = (q - v[k]) * (q - v[k]) + f[v[k]]


@kernel
def distance_to_cells(seeds: BoolArray) -> FloatArray:
    """Exact Euclidean distance, in cells, from every cell to the nearest True cell of `seeds`."""
    ny, nx = seeds.shape
    grid = np.empty((ny, nx))
    for j in range(ny):
        for i in range(nx):
            grid[j, i] = 0.0 if seeds[j, i] else _FAR
    n = max(nx, ny)
    f = np.empty(n)
    out = np.empty(n)
    v = np.empty(n, dtype=np.int64)
    z = np.empty(n + 1)
    for i in range(nx):
        for j in range(ny):
            f[j] = grid[j, i]
        _squared_distance_1d(f[:ny], out[:ny], v, z)
        for j in range(ny):
            grid[j, i] = out[j]
    for j in range(ny):
        for i in range(nx):
            f[i] = grid[j, i]
        _squared_distance_1d(f[:nx], out[:nx], v, z)
        for i in range(nx):
            grid[j, i] = math.sqrt(out[i])
    return grid


@dataclass(frozen=True)
class Stretch:
    """A run of a route through narrow places: arc lengths from the route's start, m, and a name."""

    start_s: float  # where a chair must hold a claim (the narrow run minus the buffer)
    end_s: float  # where it lets it go (the narrow run plus the buffer)
    label: str


class PassageMap:
    """Where on a floor two chairs of protective radius `router.radius` cannot pass each other.

    A chair centred at p leaves room for another beside it when some free disk of radius
    R2 = 2 r + 2 m_route + m_pair/2 (two chairs side by side, each m_route from the walls and m_pair
    apart) holds the chair's disk: |p − c| ≤ R2 − r for a centre c whose clearance is ≥ R2. Everywhere
    else a chair can reach is narrow.
    """

    def __init__(self, router: Router, pair_margin: float) -> None:
        self.router = router
        grid = self.grid = router.grid  # this map is of this grid (the router may grow a new one later)
        self.version = grid.version
        radius = router.radius
        route_margin = MARGINS[-1] * radius
        self.pass_radius = 2.0 * radius + 2.0 * route_margin + 0.5 * pair_margin
        seeds = grid.field >= self.pass_radius
        reach = distance_to_cells(seeds) * grid.cell
        drivable = grid.field > radius + route_margin
        # Half a cell of slack: the grid samples cell centres.
        self.narrow = drivable & (reach > self.pass_radius - radius + 0.5 * grid.cell)
        self._scene = router.scene

    def is_narrow(self, x: float, y: float) -> bool:
        if not self.grid.covers(x, y):
            return False
        j, i = self.grid.cell_of(x, y)
        return bool(self.narrow[j, i])

    def narrow_along(self, points: np.ndarray) -> np.ndarray:
        """Whether each of `points` (n, 2) is in a narrow place."""
        j, i = self.grid.cells_of(points)
        return self.narrow[j, i]

    def stretches(self, polyline: np.ndarray, buffer: float, min_gap: float) -> list[Stretch]:
        """The narrow runs of `polyline` (n, 2; the route from its start), merged where the wide gap between
        two is shorter than `min_gap` (no room to wait between them), each grown by `buffer` at both ends."""
        samples, s, _ = sample_polyline(polyline, SAMPLE_SPACING)
        if samples.shape[0] == 0:
            return []
        narrow = self.narrow_along(samples)
        runs: list[list[float]] = []
        for is_narrow, group in itertools.groupby(range(samples.shape[0]), key=lambda k: bool(narrow[k])):
            indices = list(group)
            if not is_narrow:
                continue
            begin, end = s[indices[0]], s[indices[-1]]
            if runs and begin - runs[-1][1] < min_gap + 2.0 * buffer:
                runs[-1][1] = end
            else:
                runs.append([begin, end])
        total = float(s[-1])
        found = []
        for begin, end in runs:
            middle = point_at(polyline, 0.5 * (begin + end))
            first, last = point_at(polyline, begin), point_at(polyline, end)
            found.append(Stretch(max(0.0, begin - buffer), min(total, end + buffer),
                                 self._describe(first, middle, last, end - begin)))
        return found

    def _describe(self, first: np.ndarray, middle: np.ndarray, last: np.ndarray, length: float) -> str:
        scene = self._scene
        label = _nearest_label(scene, float(middle[0]), float(middle[1]))
        if length > 3.0:
            return (f"the narrow stretch along the {label} from ({first[0]:.1f}, {first[1]:.1f}) "
                    f"to ({last[0]:.1f}, {last[1]:.1f})")
        return f"the passage by the {label} at ({middle[0]:.1f}, {middle[1]:.1f})"


def _nearest_label(scene: Scene, x: float, y: float) -> str:
    if scene.count == 0:
        return "open floor"
    gaps = scene.clearances(x, y, 0.0)
    k = int(np.argmin(gaps))
    return scene.label(k)


def sample_polyline(polyline: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points every `spacing` m along `polyline` (its vertices included), their arc lengths and unit
    directions of travel."""
    points = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if points.shape[0] < 2:
        return points.copy(), np.zeros(points.shape[0]), np.zeros((points.shape[0], 2))
    pieces, lengths, directions = [], [], []
    travelled = 0.0
    for a, b in itertools.pairwise(points):
        step = b - a
        length = float(math.hypot(step[0], step[1]))
        if length == 0.0:
            continue
        count = max(1, math.ceil(length / spacing))
        fractions = np.arange(count) / count
        pieces.append(a[None, :] + fractions[:, None] * step[None, :])
        lengths.append(travelled + fractions * length)
        directions.append(np.repeat((step / length)[None, :], count, axis=0))
        travelled += length
    if not pieces:
        return points[:1].copy(), np.zeros(1), np.zeros((1, 2))
    pieces.append(points[-1:])
    lengths.append(np.array([travelled]))
    directions.append(directions[-1][-1:])
    return np.vstack(pieces), np.concatenate(lengths), np.vstack(directions)


def polyline_lengths(polyline: np.ndarray) -> np.ndarray:
    """Arc length at each vertex of `polyline`."""
    points = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if points.shape[0] == 0:
        return np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])


def point_at(polyline: np.ndarray, s: float) -> np.ndarray:
    """The point at arc length `s` along `polyline` (clamped to its ends)."""
    points = np.asarray(polyline, dtype=float).reshape(-1, 2)
    lengths = polyline_lengths(points)
    # numpy types a row taken by an integer index as Any: these rows are float arrays.
    if points.shape[0] == 1 or s <= 0.0:
        first: FloatArray = points[0]
        return first.copy()
    if s >= lengths[-1]:
        last: FloatArray = points[-1]
        return last.copy()
    k = int(np.searchsorted(lengths, s, side="right")) - 1
    span = lengths[k + 1] - lengths[k]
    fraction = 0.0 if span == 0.0 else (s - lengths[k]) / span
    before: FloatArray = points[k]
    after: FloatArray = points[k + 1]
    return before + fraction * (after - before)


def project(polyline: np.ndarray, lengths: np.ndarray, x: float, y: float, near_s: float,
            window: float) -> float:
    """Arc length of the point of `polyline` nearest to (x, y) among those within `window` of `near_s`
    (a chair's progress moves on smoothly; a global nearest point could jump to another leg)."""
    best_s, best_d2 = near_s, math.inf
    for k in range(lengths.size - 1):
        if lengths[k + 1] < near_s - window or lengths[k] > near_s + window:
            continue
        a, b = polyline[k], polyline[k + 1]
        dx, dy = b[0] - a[0], b[1] - a[1]
        length2 = dx * dx + dy * dy
        u = 0.0 if length2 == 0.0 else min(1.0, max(0.0, ((x - a[0]) * dx + (y - a[1]) * dy) / length2))
        px, py = a[0] + u * dx, a[1] + u * dy
        d2 = (x - px) ** 2 + (y - py) ** 2
        if d2 < best_d2:
            best_d2, best_s = d2, float(lengths[k] + u * math.sqrt(length2))
    return best_s


@dataclass
class Claim:
    """A chair's request for, or hold on, one stretch of its route."""

    chair: Hashable
    radius: float
    stretch: Stretch
    samples: np.ndarray  # (m, 2) points of the stretch
    s: np.ndarray  # (m,) their arc lengths along the chair's route
    directions: np.ndarray  # (m, 2) unit directions of travel
    requested_at: float
    granted: bool = False
    progress: float = 0.0  # the chair's arc length along its route, m (the part behind it is let go)
    sequence: int = field(default=0)

    def remaining(self) -> tuple[np.ndarray, np.ndarray]:
        """The part of the stretch still ahead of the chair (its own disk's length behind its centre kept)."""
        keep = self.s >= self.progress - self.radius
        return self.samples[keep], self.directions[keep]

    @property
    def done(self) -> bool:
        return self.progress >= self.stretch.end_s


def meeting(first: Claim, second: Claim, margin: float) -> tuple[bool, bool]:
    """(share, oppose): whether two chairs' claims' remaining parts come within r_1 + r_2 + margin of each
    other at all, and whether they do so somewhere they do not head the same way."""
    p, dp = first.remaining()
    q, dq = second.remaining()
    if p.shape[0] == 0 or q.shape[0] == 0:
        return False, False
    reach = first.radius + second.radius + margin
    # Cheap reject on the bounding boxes first: most pairs of claims are nowhere near each other.
    if (p[:, 0].min() - q[:, 0].max() > reach or q[:, 0].min() - p[:, 0].max() > reach
            or p[:, 1].min() - q[:, 1].max() > reach or q[:, 1].min() - p[:, 1].max() > reach):
        return False, False
    d2 = (p[:, None, 0] - q[None, :, 0]) ** 2 + (p[:, None, 1] - q[None, :, 1]) ** 2
    close = d2 < reach * reach
    if not close.any():
        return False, False
    same_way = (dp[:, None, 0] * dq[None, :, 0] + dp[:, None, 1] * dq[None, :, 1]) >= SAME_WAY_COS
    return True, bool(np.any(close & ~same_way))


def conflict(first: Claim, second: Claim, margin: float) -> bool:
    """Whether two chairs' claims cannot be driven at the same time: their remaining parts come within
    r_1 + r_2 + margin of each other somewhere they do not head the same way (the same way, they may follow
    each other through: `Fleet` keeps them in single file)."""
    return meeting(first, second, margin)[1]


class Claims:
    """Who may drive which stretch, first come first served. Not thread-safe: one coordinator per floor."""

    def __init__(self, margin: float) -> None:
        self.margin = margin
        self._claims: list[Claim] = []
        self._sequence = itertools.count()

    def make(self, chair: Hashable, radius: float, route: np.ndarray, stretch: Stretch,
             requested_at: float) -> Claim:
        """A claim (not yet registered) on `stretch` of `route` (the chair's polyline from its start)."""
        samples, s, directions = sample_polyline(route, SAMPLE_SPACING)
        keep = (s >= stretch.start_s) & (s <= stretch.end_s)
        return Claim(chair, radius, stretch, samples[keep], s[keep], directions[keep], requested_at)

    def request(self, claim: Claim) -> bool:
        """Register `claim` (once) and grant it if nothing granted or asked earlier conflicts."""
        if claim not in self._claims:
            claim.sequence = next(self._sequence)
            self._claims.append(claim)
        if not claim.granted:
            blocker = self.blocker(claim)
            claim.granted = blocker is None
        return claim.granted

    def blocker(self, claim: Claim) -> Claim | None:
        """The granted claim, or the earlier waiting request, that `claim` must wait for (None: none)."""
        for other in self._claims:
            if other is claim or other.chair == claim.chair:
                continue
            earlier = (other.requested_at, other.sequence) < (claim.requested_at, claim.sequence)
            if (other.granted or earlier) and conflict(claim, other, self.margin):
                return other
        return None

    def release(self, claim: Claim) -> None:
        if claim in self._claims:
            self._claims.remove(claim)

    def release_chair(self, chair: Hashable) -> None:
        self._claims = [c for c in self._claims if c.chair != chair]

    def held_by(self, chair: Hashable) -> list[Claim]:
        return [c for c in self._claims if c.chair == chair]

    def all(self) -> list[Claim]:
        return list(self._claims)


def refuge(router: Router, passages: PassageMap | None, near: Sequence[float], avoid: Sequence[np.ndarray],
           keep_away: float, others: np.ndarray, search_radius: float = 4.0, reach_from: Sequence[float] | None = None,
           blocking: np.ndarray | None = None) -> tuple[float, float] | None:
    """A place to wait near `near` that is out of the way: drivable with room to spare, at least `keep_away`
    from every polyline in `avoid` (the routes of the chairs waited for) and clear of the chairs in `others`
    (rows x, y, radius; their radius plus ours plus a margin). With `reach_from` (where the chair stands),
    only places it can drive to from there past the chairs in `blocking` (rows x, y, radius; default
    `others`): the nearest place as the crow flies may lie behind a wall, through a door that the very chair
    being made way for stands in. The nearest such grid point to `near` that is not narrow (where a chair
    waiting is in no third chair's way); failing one, the nearest narrow one (an alcove, a stretch of a
    corridor the other does not drive: on a floor that is narrow throughout, the only places off its way);
    None when there is neither."""
    radius = router.radius
    grid = passages.grid if passages is not None else router.grid  # one consistent grid throughout
    step = max(grid.cell, 0.1)
    offsets = np.arange(-search_radius, search_radius + 1e-9, step)
    gx, gy = np.meshgrid(near[0] + offsets, near[1] + offsets)
    candidates = np.column_stack([gx.ravel(), gy.ravel()])
    distance = np.hypot(candidates[:, 0] - near[0], candidates[:, 1] - near[1])
    candidates, distance = candidates[distance <= search_radius], distance[distance <= search_radius]
    inside = ((candidates[:, 0] >= grid.x0) & (candidates[:, 0] < grid.x0 + grid.nx * grid.cell)
              & (candidates[:, 1] >= grid.y0) & (candidates[:, 1] < grid.y0 + grid.ny * grid.cell))
    candidates, distance = candidates[inside], distance[inside]
    j, i = grid.cells_of(candidates)
    ok = grid.field[j, i] > radius * (1.0 + MARGINS[1])
    for line in avoid:
        if line.shape[0] == 0:
            continue
        ok &= _distance_to_polyline(candidates, line) >= keep_away
    for x, y, r in others:
        ok &= np.hypot(candidates[:, 0] - x, candidates[:, 1] - y) >= r + radius + 0.2
    if reach_from is not None and ok.any():
        ok &= reachable_cells(grid, radius, reach_from, others if blocking is None else blocking)[j, i]
    if not ok.any():
        return None
    if passages is not None and (ok & ~passages.narrow[j, i]).any():
        ok &= ~passages.narrow[j, i]
    best = int(np.argmin(np.where(ok, distance, np.inf)))
    return float(candidates[best, 0]), float(candidates[best, 1])


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance from each of `points` (n, 2) to the polyline `line` (m, 2)."""
    if line.shape[0] == 1:
        to_point: FloatArray = np.hypot(points[:, 0] - line[0, 0], points[:, 1] - line[0, 1])
        return to_point
    a = line[:-1]
    d = line[1:] - a
    length2 = np.maximum((d * d).sum(axis=1), 1e-18)
    rel = points[:, None, :] - a[None, :, :]
    u = np.clip((rel * d[None, :, :]).sum(axis=2) / length2[None, :], 0.0, 1.0)
    closest = a[None, :, :] + u[:, :, None] * d[None, :, :]
    distance: FloatArray = np.sqrt(((points[:, None, :] - closest) ** 2).sum(axis=2)).min(axis=1)
    return distance
