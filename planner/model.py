"""The chair, the controller's gains and the obstacle scene: plain value objects.

Symbols follow Kumar, Vanualailai & Prasad (2021): ς wheelbase, r drive-wheel radius, η distance from
the axle centre to the chair's centre point, r_w the protective radius (after eq. 1), α target
convergence (eq. 11), β_k obstacle avoidance (eq. 13), χ the bound parameter of eqs 21–23.
Units are the floor plan's: metres, seconds and radians for real plans.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


class InvalidParameter(ValueError):
    """A chair, gain or scene value that the controller cannot work with; names the field."""

    def __init__(self, field_name: str, message: str) -> None:
        super().__init__(f"{field_name}: {message}")
        self.field = field_name


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise InvalidParameter(name, f"must be a finite number, got {value}")
    if value <= 0:
        raise InvalidParameter(name, f"must be > 0, got {value}")
    return value


@dataclass(frozen=True)
class ComfortLimits:
    """How a chair with a person in it may move (beyond the paper; see the README for where the defaults
    come from). Speeds of the chair's centre point in m/s, accelerations m/s², jerk m/s³, yaw rad/s and
    rad/s², distances m. Speed shaping keeps to them; the safety checks override them when they must."""

    cruise_speed: float = 0.8  # top speed in the open, m/s
    max_accel: float = 0.5  # speeding up, m/s²
    max_decel: float = 0.7  # slowing down, m/s² (a planned stop; an emergency stop is not limited)
    max_jerk: float = 1.0  # rate of change of the acceleration, m/s³
    max_yaw_rate: float = 0.8  # turning rate, rad/s
    max_yaw_accel: float = 1.0  # change of the turning rate, rad/s²
    max_lateral_accel: float = 0.5  # speed × turning rate, m/s²
    slow_speed: float = 0.3  # top speed near obstacles and through doorways, m/s
    slow_clearance: float = 0.3  # "near": a clearance below this, m
    lookahead: float = 0.8  # how far along its route the chair aims, m (blends one leg into the next)

    def __post_init__(self) -> None:
        for name in ("cruise_speed", "max_accel", "max_decel", "max_jerk", "max_yaw_rate", "max_yaw_accel",
                     "max_lateral_accel", "slow_speed", "slow_clearance", "lookahead"):
            _positive(name, getattr(self, name))
        if self.slow_speed > self.cruise_speed:
            raise InvalidParameter("slow_speed", f"must be ≤ cruise_speed ({self.cruise_speed}), got "
                                                 f"{self.slow_speed}")

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in self.__dataclass_fields__}


@dataclass(frozen=True)
class ChairGeometry:
    """A rear-wheel-drive chair (Fig. 2): lengths in metres, wheel speeds in rad/s."""

    wheelbase: float  # ς
    wheel_radius: float  # r
    eta: float  # η > 0: the offset point is what makes (x, y) fully actuated
    max_wheel_speed: float  # v_Rmax
    max_wheel_speed_left: float | None = None  # v_Lmax; defaults to v_Rmax
    # Comfort: how fast the sampled controller may speed a wheel up, rad/s² (None: no limit, as in the
    # paper). Slowing down is never limited — it is what keeps the chair clear of obstacles.
    max_wheel_accel: float | None = None
    # Speed shaping in sampled mode (None: the paper's speeds, as the paper's runs have them).
    comfort: ComfortLimits | None = None

    def __post_init__(self) -> None:
        _positive("wheelbase", self.wheelbase)
        _positive("wheel_radius", self.wheel_radius)
        _positive("eta", self.eta)
        _positive("max_wheel_speed", self.max_wheel_speed)
        if self.max_wheel_speed_left is not None:
            _positive("max_wheel_speed_left", self.max_wheel_speed_left)
        if self.max_wheel_accel is not None:
            _positive("max_wheel_accel", self.max_wheel_accel)

    @property
    def v_right_max(self) -> float:
        return float(self.max_wheel_speed)

    @property
    def v_left_max(self) -> float:
        return float(self.max_wheel_speed if self.max_wheel_speed_left is None else self.max_wheel_speed_left)

    @property
    def protective_radius(self) -> float:
        """r_w = sqrt((ς/2)² + (η + r)²): the smallest disk about (x, y) enclosing the chair."""
        return math.hypot(self.wheelbase / 2.0, self.eta + self.wheel_radius)

    @property
    def max_linear_speed(self) -> float:
        """Upper bound of the centre point's speed: |ẋ, ẏ|² = v² + η²ω² over the wheel-speed box."""
        vmax = max(self.v_right_max, self.v_left_max)
        return self.wheel_radius * vmax * max(1.0, 2.0 * self.eta / self.wheelbase)


@dataclass(frozen=True)
class Gains:
    """Control parameters: α (eq. 11), the default β_k (eq. 13) and χ (eqs 21–23)."""

    alpha: float = 1.0
    beta: float = 0.01
    chi: float = 1.0

    def __post_init__(self) -> None:
        _positive("alpha", self.alpha)
        _positive("beta", self.beta)
        _positive("chi", self.chi)


def _as_vector(name: str, values: object) -> np.ndarray:
    array = np.ascontiguousarray(np.asarray(values, dtype=np.float64).reshape(-1))
    if not np.all(np.isfinite(array)):
        raise InvalidParameter(name, "must hold finite numbers only")
    return array


WALL_COLUMNS = ("x1", "y1", "x2", "y2", "thickness", "beta")


@dataclass(frozen=True)
class Scene:
    """Disk obstacles (eq. 9) as parallel arrays — centres, radii and per-obstacle β_k — and walls as
    line segments, one row (x1, y1, x2, y2, thickness, β) each."""

    x: np.ndarray
    y: np.ndarray
    radius: np.ndarray
    beta: np.ndarray
    labels: tuple[str, ...] = field(default=())
    walls: np.ndarray = field(default_factory=lambda: np.empty((0, len(WALL_COLUMNS))))
    wall_labels: tuple[str, ...] = field(default=())

    @classmethod
    def from_arrays(
        cls,
        x: object,
        y: object,
        radius: object,
        beta: object,
        labels: tuple[str, ...] = (),
        walls: object = None,
        wall_labels: tuple[str, ...] = (),
    ) -> Scene:
        """`walls`: rows (x1, y1, x2, y2, thickness, β), or None for none."""
        ox, oy = _as_vector("obstacles.x", x), _as_vector("obstacles.y", y)
        radii, betas = _as_vector("obstacles.radius", radius), _as_vector("obstacles.beta", beta)
        if betas.size == 1 and ox.size != 1:
            betas = np.full(ox.size, betas[0])
        if not (ox.size == oy.size == radii.size == betas.size):
            raise InvalidParameter("obstacles", "x, y, radius and beta must have the same length")
        for name, array in (("obstacles.radius", radii), ("obstacles.beta", betas)):
            bad = np.flatnonzero(array <= 0)
            if bad.size:
                raise InvalidParameter(f"{name}[{bad[0]}]", f"must be > 0, got {array[bad[0]]}")
        wall_rows = np.empty((0, len(WALL_COLUMNS))) if walls is None else np.asarray(walls, dtype=np.float64)
        wall_rows = np.ascontiguousarray(wall_rows.reshape(-1, len(WALL_COLUMNS)))
        if not np.all(np.isfinite(wall_rows)):
            raise InvalidParameter("walls", "must hold finite numbers only")
        for column, name in ((4, "thickness"), (5, "beta")):
            bad = np.flatnonzero(wall_rows[:, column] <= 0)
            if bad.size:
                raise InvalidParameter(f"walls[{bad[0]}].{name}", f"must be > 0, got {wall_rows[bad[0], column]}")
        return cls(ox, oy, radii, betas, tuple(labels), wall_rows, tuple(wall_labels))

    @classmethod
    def empty(cls) -> Scene:
        return cls.from_arrays([], [], [], [])

    @property
    def count(self) -> int:
        """Obstacles of either kind."""
        return int(self.x.size + self.walls.shape[0])

    def label(self, k: int) -> str:
        """A name for obstacle k of `clearances` (disks first, then walls)."""
        if k < self.x.size:
            return self.labels[k] if k < len(self.labels) and self.labels[k] else f"obstacle {k}"
        w = k - self.x.size
        return self.wall_labels[w] if w < len(self.wall_labels) and self.wall_labels[w] else f"wall {w}"

    def clearances(self, x: float, y: float, protective_radius: float) -> np.ndarray:
        """Gap between the chair's disk and each obstacle, disks then walls (negative: overlapping)."""
        disks: np.ndarray = np.hypot(x - self.x, y - self.y) - (self.radius + protective_radius)
        if not self.walls.shape[0]:
            return disks
        x1, y1, x2, y2, thickness = (self.walls[:, i] for i in range(5))
        dx, dy = x2 - x1, y2 - y1
        length2 = dx * dx + dy * dy
        u = np.clip(np.divide((x - x1) * dx + (y - y1) * dy, length2, out=np.zeros_like(dx), where=length2 > 0), 0, 1)
        walls = np.hypot(x - (x1 + u * dx), y - (y1 + u * dy)) - (thickness / 2 + protective_radius)
        return np.concatenate([disks, walls])

    def min_clearance(self, x: float, y: float, protective_radius: float) -> float:
        if self.count == 0:
            return math.inf
        return float(self.clearances(x, y, protective_radius).min())

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of every obstacle's extent; zeros for an empty scene."""
        if self.count == 0:
            return 0.0, 0.0, 0.0, 0.0
        xs = [self.x - self.radius, self.x + self.radius]
        ys = [self.y - self.radius, self.y + self.radius]
        if self.walls.shape[0]:
            half = self.walls[:, 4] / 2
            ends_x, ends_y = self.walls[:, [0, 2]], self.walls[:, [1, 3]]
            xs += [ends_x.min(axis=1) - half, ends_x.max(axis=1) + half]
            ys += [ends_y.min(axis=1) - half, ends_y.max(axis=1) + half]
        lows_x, lows_y = np.concatenate(xs), np.concatenate(ys)
        return float(lows_x.min()), float(lows_y.min()), float(lows_x.max()), float(lows_y.max())
