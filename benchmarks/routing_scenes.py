"""The seeded scenario suite of `bench_routing.py`: cups, doorways, corridors, clutter, enclosed goals.

`make(seed)` builds one scene from its seed alone (numpy's PCG64 seeded with it), so a failing scene is
reproduced by its seed. The family is `FAMILIES[seed % 5]`; the variant within a family cycles with
`seed // 5`. Every scene is turned by a random angle about the origin, so nothing is axis-aligned.

Geometry in metres. Disks are rows (x, y, r); walls rows (x1, y1, x2, y2, thickness): capsules around
the segment, as the planner's walls are. Start and goal keep at least `GAP` beyond the chair's
protective radius from every obstacle surface and lie at least `MIN_TRIP` apart; a draw that breaks
this is discarded and redrawn (start and goal up to 40 times, then the whole layout).

Families:

- **cup** — a U of three walls or of a chain of disks (surface gaps 0.1–0.7 m, narrower than the chair),
  inner width 1.6–3.2 m, depth 1.2–2.6 m, its open side towards the start; the goal behind its bottom.
  The start is in front of the opening, sometimes inside its mouth. 0–3 stray disks around.
- **doorway** — a closed room (3.5–6 × 3–5 m) whose one wall has a door of clear width 0.6–1.7 m
  (the chair needs 2 r_w = 1.06 m, so about 40 % are too narrow); 0–3 furniture disks inside, away
  from the door. The start is outside — in front of the door, beside the room or behind it — and the
  goal inside; for 30 % the trip is the other way round.
- **corridor** — a corridor closed at both ends, 1.3–2.2 m wide, of 2–4 straight legs joined by bends of
  35–95°; half of them have a pinch: a disk on one side leaving 0.75–1.6 m. Start near one end, goal
  near the other.
- **clutter** — a closed room 8–11 × 6–9 m with random disks (r 0.15–0.45 m) at three densities
  (0.06, 0.14, 0.24 per m²), start near the west wall, goal near the east wall.
- **enclosed** — the goal inside a ring 1.3–2.3 m in radius: a closed polygon of walls, a ring of disks
  with gaps narrower than the chair, or a ring of either kind with one opening of 0.7–1.7 m; the start
  outside, 1.5–4.5 m beyond the ring; 0–4 stray disks around.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from routing_truth import point_clearance

#: The benchmark chair (metres, rad/s) and its protective radius r_w.
WHEELBASE, WHEEL_RADIUS, ETA, MAX_WHEEL_SPEED = 0.56, 0.17, 0.28, 5.9
R_W = math.hypot(WHEELBASE / 2, ETA + WHEEL_RADIUS)
#: Start and goal keep this much beyond r_w from every obstacle surface.
GAP = 0.1
#: Start and goal at least this far apart.
MIN_TRIP = 2.0

FAMILIES = ("cup", "doorway", "corridor", "clutter", "enclosed")
CLUTTER_DENSITY = {"low": 0.06, "medium": 0.14, "high": 0.24}  # disks per m²

Point = tuple[float, float]
Sampler = Callable[[], Point]
WallRow = tuple[float, float, float, float, float]


@dataclass(frozen=True)
class Scenario:
    seed: int
    family: str
    variant: str
    disks: np.ndarray  # (N, 3): x, y, r
    walls: np.ndarray  # (M, 5): x1, y1, x2, y2, thickness
    start: tuple[float, float, float]  # x, y, θ
    goal: Point
    detail: str  # the parameters that matter, in words
    redraws: int  # discarded draws (start/goal inside an inflated obstacle, too close, bad layout)

    @property
    def obstacles(self) -> int:
        return int(self.disks.shape[0] + self.walls.shape[0])


@dataclass
class _Layout:
    variant: str
    detail: str
    start: Sampler
    goal: Sampler
    disks: list[tuple[float, float, float]] = field(default_factory=list)
    walls: list[WallRow] = field(default_factory=list)
    valid: bool = True


def _polyline_walls(points: list[Point], t: float, closed: bool = False) -> list[WallRow]:
    ring = [*points, points[0]] if closed else points
    return [(a[0], a[1], b[0], b[1], t) for a, b in itertools.pairwise(ring)]


def _stray(rng: np.random.Generator, count: int, box: tuple[float, float, float, float],
           rmin: float = 0.15, rmax: float = 0.35) -> list[tuple[float, float, float]]:
    x0, y0, x1, y1 = box
    return [(float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), float(rng.uniform(rmin, rmax)))
            for _ in range(count)]


# ----- families -------------------------------------------------------------------------------------


def _cup(rng: np.random.Generator, seed: int) -> _Layout:
    width = rng.uniform(1.6, 3.2)
    depth = rng.uniform(1.2, 2.6)
    if (seed // 5) % 2 == 0:
        t = rng.uniform(0.1, 0.2)
        a = width / 2 + t / 2
        walls = _polyline_walls([(-depth, -a), (0.0, -a), (0.0, a), (-depth, a)], t)
        disks: list[tuple[float, float, float]] = []
        variant, detail = "walls", f"U of walls, inner {width:.2f} × {depth:.2f} m"
    else:
        r = rng.uniform(0.15, 0.3)
        gap = rng.uniform(0.1, 0.7)
        a = width / 2 + r
        corners = np.array([(-depth, -a), (0.0, -a), (0.0, a), (-depth, a)])
        legs = np.hypot(*np.diff(corners, axis=0).T)
        total = float(legs.sum())
        n = math.ceil(total / (2 * r + gap)) + 1
        along = np.linspace(0.0, total, n)
        disks = []
        for s in along:
            k = min(2, int(np.searchsorted(np.cumsum(legs), s, side="right")))
            before = float(np.cumsum(legs)[k] - legs[k])
            f = (s - before) / legs[k]
            p = corners[k] + f * (corners[k + 1] - corners[k])
            disks.append((float(p[0]), float(p[1]), r))
        walls = []
        actual = total / (n - 1) - 2 * r
        variant, detail = "disks", f"U of {n} disks r {r:.2f}, gaps {actual:.2f} m, inner {width:.2f} × {depth:.2f} m"
    a_out = width / 2 + 0.3
    disks += _stray(rng, int(rng.integers(0, 4)), (-depth - 4.0, -a_out - 2.5, 4.0, a_out + 2.5))
    return _Layout(
        variant, detail,
        start=lambda: (float(rng.uniform(-depth - 3.0, -0.4 * depth)), float(rng.uniform(-0.35, 0.35) * width)),
        goal=lambda: (float(rng.uniform(1.0, 3.5)), float(rng.uniform(-a_out, a_out))),
        disks=disks, walls=walls)


def _doorway(rng: np.random.Generator, seed: int) -> _Layout:
    lx, ly = rng.uniform(3.5, 6.0), rng.uniform(3.0, 5.0)
    t = rng.uniform(0.1, 0.2)
    door = rng.uniform(0.6, 1.7)
    yd = rng.uniform(0.4 + door / 2 + t, ly - 0.4 - door / 2 - t)
    half = door / 2 + t / 2
    walls = [(0.0, 0.0, 0.0, yd - half, t), (0.0, yd + half, 0.0, ly, t),
             *_polyline_walls([(0.0, ly), (lx, ly), (lx, 0.0), (0.0, 0.0)], t)]
    disks = _stray(rng, int(rng.integers(0, 4)), (1.4, 0.5, lx - 0.5, ly - 0.5), 0.2, 0.45)
    side = str(rng.choice(["front", "beside", "behind"], p=[0.4, 0.3, 0.3]))

    def outside() -> Point:
        if side == "front":
            return float(rng.uniform(-3.0, -1.0)), float(rng.uniform(-1.0, ly + 1.0))
        if side == "behind":
            return float(rng.uniform(lx + 1.0, lx + 3.0)), float(rng.uniform(0.0, ly))
        y = -rng.uniform(1.0, 2.5) if rng.random() < 0.5 else ly + rng.uniform(1.0, 2.5)
        return float(rng.uniform(0.0, lx)), float(y)

    def inside() -> Point:
        return float(rng.uniform(0.7, lx - 0.7)), float(rng.uniform(0.7, ly - 0.7))

    leaving = rng.random() < 0.3
    variant = "narrow door" if door <= 2 * R_W else "wide door"
    detail = (f"door {door:.2f} m (chair {2 * R_W:.2f} m), room {lx:.1f} × {ly:.1f} m, "
              f"{'leaving to' if leaving else 'entering from'} {side}")
    return _Layout(variant, detail, start=inside if leaving else outside, goal=outside if leaving else inside,
                   disks=disks, walls=walls)


def _corridor(rng: np.random.Generator, seed: int) -> _Layout:
    width = rng.uniform(1.3, 2.2)
    t = rng.uniform(0.1, 0.2)
    legs = int(rng.integers(2, 5))
    heading = 0.0
    centre = [np.zeros(2)]
    for k in range(legs):
        length = rng.uniform(2.5, 4.5)
        centre.append(centre[-1] + length * np.array([math.cos(heading), math.sin(heading)]))
        if k < legs - 1:
            heading += (1 if rng.random() < 0.5 else -1) * math.radians(rng.uniform(35.0, 95.0))
    pts = np.array(centre)
    dirs = np.diff(pts, axis=0)
    dirs /= np.hypot(*dirs.T)[:, None]
    normals = np.column_stack([-dirs[:, 1], dirs[:, 0]])
    offset = width / 2 + t / 2
    sides: dict[int, list[Point]] = {1: [], -1: []}
    for k in range(pts.shape[0]):
        if k == 0 or k == pts.shape[0] - 1:
            m, scale = normals[min(k, normals.shape[0] - 1)], 1.0
        else:
            m = normals[k - 1] + normals[k]
            m /= np.hypot(*m)
            scale = 1.0 / float(m @ normals[k])
        for sign in (1, -1):
            p = pts[k] + sign * offset * scale * m
            sides[sign].append((float(p[0]), float(p[1])))
    walls = (_polyline_walls(sides[1], t) + _polyline_walls(sides[-1], t)
             + [(*sides[1][0], *sides[-1][0], t), (*sides[1][-1], *sides[-1][-1], t)])
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    total = float(cum[-1])

    def at(s: float) -> tuple[np.ndarray, np.ndarray]:
        k = min(legs - 1, int(np.searchsorted(cum, s, side="right")) - 1)
        return pts[k] + (s - cum[k]) * dirs[k], normals[k]

    # The centre line must keep half the width from every wall: no leg folds back onto another.
    samples = np.array([at(s)[0] for s in np.linspace(0.8, total - 0.8, 200)])
    wall_rows = np.array(walls)
    valid = bool(point_clearance(samples[:, 0], samples[:, 1], np.empty((0, 3)), wall_rows).min() >= width / 2 - 1e-6)
    disks: list[tuple[float, float, float]] = []
    detail = f"{legs} legs, width {width:.2f} m"
    variant = f"{legs - 1} bend{'s' if legs > 2 else ''}"
    if (seed // 5) % 2 == 1:
        gap = rng.uniform(0.75, 1.6)
        r = max(rng.uniform(0.2, 0.4), (width - gap) / 2 + 0.02)
        p, n = at(rng.uniform(1.8, total - 1.8))
        side = 1 if rng.random() < 0.5 else -1
        c = p + side * (gap + r - width / 2) * n
        disks.append((float(c[0]), float(c[1]), float(r)))
        detail += f", pinch {gap:.2f} m (chair {2 * R_W:.2f} m)"
        variant += ", pinch"
    lateral = max(0.0, width / 2 - R_W - GAP - 0.01)

    def near(s: float) -> Sampler:
        def sample() -> Point:
            p, n = at(s)
            q = p + rng.uniform(-lateral, lateral) * n
            return float(q[0]), float(q[1])
        return sample

    return _Layout(variant, detail, start=near(0.8), goal=near(total - 0.8), disks=disks, walls=walls, valid=valid)


def _clutter(rng: np.random.Generator, seed: int) -> _Layout:
    level = ("low", "medium", "high")[(seed // 5) % 3]
    lx, ly = rng.uniform(8.0, 11.0), rng.uniform(6.0, 9.0)
    t = rng.uniform(0.1, 0.2)
    n = round(CLUTTER_DENSITY[level] * lx * ly)
    disks = _stray(rng, n, (0.0, 0.0, lx, ly), 0.15, 0.45)
    walls = _polyline_walls([(0.0, 0.0), (lx, 0.0), (lx, ly), (0.0, ly)], t, closed=True)
    return _Layout(
        level, f"{n} disks in {lx:.1f} × {ly:.1f} m ({CLUTTER_DENSITY[level]:.2f}/m²)",
        start=lambda: (float(rng.uniform(0.7, 2.0)), float(rng.uniform(0.7, ly - 0.7))),
        goal=lambda: (float(rng.uniform(lx - 2.0, lx - 0.7)), float(rng.uniform(0.7, ly - 0.7))),
        disks=disks, walls=walls)


def _enclosed(rng: np.random.Generator, seed: int) -> _Layout:
    kind = ("wall ring", "disk ring", "ring with opening")[(seed // 5) % 3]
    turn = rng.uniform(0, 2 * math.pi)
    walls: list[WallRow] = []
    disks: list[tuple[float, float, float]] = []
    use_walls = kind == "wall ring" or (kind == "ring with opening" and rng.random() < 0.5)
    if use_walls:
        opening = kind == "ring with opening"
        sides = int(rng.integers(4, 6)) if opening else int(rng.integers(4, 9))
        ring = rng.uniform(1.5, 2.3) if opening else rng.uniform(1.3, 2.3)
        t = rng.uniform(0.1, 0.2)
        angles = turn + 2 * math.pi * np.arange(sides) / sides
        verts = [(float(ring * math.cos(a)), float(ring * math.sin(a))) for a in angles]
        walls = _polyline_walls(verts, t, closed=True)
        detail = f"{sides}-sided wall ring, radius {ring:.2f} m"
        if opening:
            x1, y1, x2, y2, _ = walls[0]
            edge = math.hypot(x2 - x1, y2 - y1)
            door = min(rng.uniform(0.7, 1.7), edge - t - 0.2)
            ex, ey = (x2 - x1) / edge, (y2 - y1) / edge
            mx, my = (x1 + x2) / 2, (y1 + y2) / 2
            half = door / 2 + t / 2
            walls[0:1] = [(x1, y1, mx - half * ex, my - half * ey, t), (mx + half * ex, my + half * ey, x2, y2, t)]
            detail += f", opening {door:.2f} m (chair {2 * R_W:.2f} m)"
    else:
        ring = rng.uniform(1.3, 2.3)
        r = rng.uniform(0.2, 0.4)
        gap = rng.uniform(0.15, 0.9)
        n = math.ceil(2 * math.pi * ring / (2 * r + gap))
        keep = np.ones(n, dtype=bool)
        actual = 2 * ring * math.sin(math.pi / n) - 2 * r
        detail = f"ring of {n} disks r {r:.2f}, radius {ring:.2f} m, gaps {actual:.2f} m"
        if kind == "ring with opening":
            target = rng.uniform(0.7, 1.7)
            removed = 1
            while 2 * ring * math.sin((removed + 1) * math.pi / n) - 2 * r < target and removed < n - 3:
                removed += 1
            keep[:removed] = False
            wide = 2 * ring * math.sin((removed + 1) * math.pi / n) - 2 * r
            detail += f", opening {wide:.2f} m (chair {2 * R_W:.2f} m)"
        angles = turn + 2 * math.pi * np.arange(n) / n
        disks = [(float(ring * math.cos(a)), float(ring * math.sin(a)), float(r)) for a in angles[keep]]
    strays = [d for d in _stray(rng, int(rng.integers(0, 5)), (-ring - 5, -ring - 5, ring + 5, ring + 5))
              if math.hypot(d[0], d[1]) > ring + 0.8]
    disks += strays
    far = (ring + 1.5, ring + 4.5)

    def outside() -> Point:
        a, d = rng.uniform(0, 2 * math.pi), rng.uniform(*far)
        return float(d * math.cos(a)), float(d * math.sin(a))

    def inside() -> Point:
        a, d = rng.uniform(0, 2 * math.pi), 0.3 * math.sqrt(rng.uniform())
        return float(d * math.cos(a)), float(d * math.sin(a))

    return _Layout(kind, detail, start=outside, goal=inside, disks=disks, walls=walls)


BUILDERS: dict[str, Callable[[np.random.Generator, int], _Layout]] = {
    "cup": _cup, "doorway": _doorway, "corridor": _corridor, "clutter": _clutter, "enclosed": _enclosed,
}


# ----- the suite ------------------------------------------------------------------------------------


def _ok(point: Point, disks: np.ndarray, walls: np.ndarray) -> bool:
    if not (disks.shape[0] or walls.shape[0]):
        return True
    gap = point_clearance(np.array([point[0]]), np.array([point[1]]), disks, walls)[0]
    return bool(gap >= R_W + GAP)


def make(seed: int) -> Scenario:
    """Scene `seed` of the suite (deterministic)."""
    rng = np.random.default_rng(seed)
    family = FAMILIES[seed % len(FAMILIES)]
    redraws = 0
    while True:
        layout = BUILDERS[family](rng, seed)
        disks = np.array(layout.disks, dtype=float).reshape(-1, 3)
        walls = np.array(layout.walls, dtype=float).reshape(-1, 5)
        start = goal = None
        if layout.valid:
            for _ in range(40):
                s = layout.start()
                if _ok(s, disks, walls):
                    start = s
                    break
                redraws += 1
            for _ in range(40):
                g = layout.goal()
                if start is not None and _ok(g, disks, walls) and math.dist(start, g) >= MIN_TRIP:
                    goal = g
                    break
                redraws += 1
        if start is not None and goal is not None:
            break
        redraws += 1
    # Turn the whole scene about the origin.
    phi = rng.uniform(-math.pi, math.pi)
    c, s_ = math.cos(phi), math.sin(phi)

    def rot(x: np.ndarray | float, y: np.ndarray | float) -> tuple:
        return c * x - s_ * y, s_ * x + c * y

    if disks.shape[0]:
        disks[:, 0], disks[:, 1] = rot(disks[:, 0], disks[:, 1])
    if walls.shape[0]:
        walls[:, 0], walls[:, 1] = rot(walls[:, 0], walls[:, 1])
        walls[:, 2], walls[:, 3] = rot(walls[:, 2], walls[:, 3])
    sx, sy = rot(start[0], start[1])
    gx, gy = rot(goal[0], goal[1])
    theta = float(rng.uniform(-math.pi, math.pi))
    return Scenario(seed, family, layout.variant, np.ascontiguousarray(disks), np.ascontiguousarray(walls),
                    (float(sx), float(sy), theta), (float(gx), float(gy)), layout.detail, redraws)


def suite(first_seed: int, count: int) -> list[Scenario]:
    return [make(seed) for seed in range(first_seed, first_seed + count)]
