"""Shared scenes for the planner's tests: the paper's Example 1 and a strategy for random scenes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume
from hypothesis import strategies as st

from planner import ChairGeometry, Gains, Scene

EXAMPLE_1_CHAIR = ChairGeometry(wheelbase=5.0, wheel_radius=2.0, eta=3.0, max_wheel_speed=1.0)
EXAMPLE_1_GAINS = Gains(alpha=2.0, beta=0.01, chi=1.0)
EXAMPLE_1_SCENE = Scene.from_arrays([50.0], [50.0], [10.0], [0.01])
EXAMPLE_1_START = (10.0, 10.0)
EXAMPLE_1_GOAL = (100.0, 100.0)


@pytest.fixture
def example_1() -> tuple[Scene, ChairGeometry, Gains]:
    return EXAMPLE_1_SCENE, EXAMPLE_1_CHAIR, EXAMPLE_1_GAINS


def point_clearances(scene: Scene, chair: ChairGeometry, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Gap between the chair disk and every obstacle disk at each point, computed independently of the
    kernels: shape (points, obstacles)."""
    return (np.hypot(xs[:, None] - scene.x[None, :], ys[:, None] - scene.y[None, :])
            - (scene.radius[None, :] + chair.protective_radius))


@st.composite
def chairs(draw: st.DrawFn) -> ChairGeometry:
    wheelbase = draw(st.floats(0.3, 1.0))
    right = draw(st.floats(1.0, 10.0))
    return ChairGeometry(
        wheelbase=wheelbase,
        wheel_radius=draw(st.floats(0.08, 0.3)),
        eta=draw(st.floats(0.05, 0.6)),
        max_wheel_speed=right,
        max_wheel_speed_left=draw(st.one_of(st.none(), st.floats(1.0, 10.0))),
    )


@st.composite
def gains(draw: st.DrawFn) -> Gains:
    return Gains(alpha=draw(st.floats(0.1, 5.0)), beta=draw(st.floats(0.001, 1.0)), chi=draw(st.floats(0.1, 5.0)))


@st.composite
def scenes(draw: st.DrawFn, chair: ChairGeometry, size: float = 12.0) -> tuple[Scene, tuple, tuple]:
    """A few disks in a size×size room and a start pose and goal outside all inflated disks."""
    count = draw(st.integers(0, 8))
    xs = [draw(st.floats(0.0, size)) for _ in range(count)]
    ys = [draw(st.floats(0.0, size)) for _ in range(count)]
    radii = [draw(st.floats(0.1, 1.5)) for _ in range(count)]
    betas = [draw(st.floats(0.001, 0.5)) for _ in range(count)]
    scene = Scene.from_arrays(xs, ys, radii, betas)
    margin = 1e-3

    def free_point() -> tuple[float, float]:
        x = draw(st.floats(-2.0, size + 2.0))
        y = draw(st.floats(-2.0, size + 2.0))
        assume(scene.min_clearance(x, y, chair.protective_radius) > margin)
        return x, y

    sx, sy = free_point()
    gx, gy = free_point()
    theta = draw(st.floats(-np.pi, np.pi))
    return scene, (sx, sy, theta), (gx, gy)
