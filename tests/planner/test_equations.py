"""The compiled equations against the paper, each checked by an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner import ChairGeometry, Gains, InvalidParameter, Scene, advance_pose, kernels
from planner.simulation import _Inflated, parameter_vector

from .conftest import chairs, gains


def test_protective_radius_is_the_papers() -> None:
    chair = ChairGeometry(wheelbase=5.0, wheel_radius=2.0, eta=3.0, max_wheel_speed=1.0)
    assert chair.protective_radius == pytest.approx(math.sqrt(2.5**2 + 5.0**2))


@pytest.mark.parametrize("field", ["wheelbase", "wheel_radius", "eta", "max_wheel_speed"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_non_positive_or_non_finite_dimensions_are_refused(field: str, bad: float) -> None:
    values = {"wheelbase": 0.56, "wheel_radius": 0.17, "eta": 0.3, "max_wheel_speed": 5.0, field: bad}
    with pytest.raises(InvalidParameter, match=field):
        ChairGeometry(**values)


def _lyapunov(x: float, y: float, a: float, b: float, alpha: float, scene: Scene, rw: float) -> float:
    """Eqs 11–15 written out directly."""
    H = 0.5 * ((x - a) ** 2 + (y - b) ** 2)
    W = 0.5 * ((x - scene.x) ** 2 + (y - scene.y) ** 2 - (scene.radius + rw) ** 2)
    return alpha * H + H * float(np.sum(scene.beta / W))


@settings(max_examples=60, deadline=None)
@given(chair=chairs(), gain=gains(), data=st.data())
def test_f_g_are_the_gradient_of_lyapunov(chair: ChairGeometry, gain: Gains, data: st.DataObject) -> None:
    count = data.draw(st.integers(1, 5))
    scene = Scene.from_arrays(
        [data.draw(st.floats(-5, 5)) for _ in range(count)],
        [data.draw(st.floats(-5, 5)) for _ in range(count)],
        [data.draw(st.floats(0.1, 1.0)) for _ in range(count)],
        [data.draw(st.floats(0.001, 1.0)) for _ in range(count)],
    )
    x, y = data.draw(st.floats(-8, 8)), data.draw(st.floats(-8, 8))
    a, b = data.draw(st.floats(-8, 8)), data.draw(st.floats(-8, 8))
    rw = chair.protective_radius


    assume(scene.min_clearance(x, y, rw) > 0.05)
    ob = _Inflated.of(scene, chair)
    L, f, g, w_min, _ = kernels.evaluate(x, y, a, b, gain.alpha, *ob.args(), x, y, 0.0)
    assert L == pytest.approx(_lyapunov(x, y, a, b, gain.alpha, scene, rw), rel=1e-9)
    assert w_min > 0
    step = 1e-6
    df = (_lyapunov(x + step, y, a, b, gain.alpha, scene, rw) - _lyapunov(x - step, y, a, b, gain.alpha, scene, rw))
    dg = (_lyapunov(x, y + step, a, b, gain.alpha, scene, rw) - _lyapunov(x, y - step, a, b, gain.alpha, scene, rw))
    scale = 1.0 + abs(f) + abs(g)
    assert f == pytest.approx(df / (2 * step), abs=1e-4 * scale)
    assert g == pytest.approx(dg / (2 * step), abs=1e-4 * scale)


@settings(max_examples=200, deadline=None)
@given(chair=chairs(), gain=gains(), f=st.floats(-1e6, 1e6), g=st.floats(-1e6, 1e6), theta=st.floats(-10, 10))
def test_wheel_speeds_respect_limits_and_lyapunov_derivative(chair: ChairGeometry, gain: Gains, f: float,
                                                            g: float, theta: float) -> None:
    params = parameter_vector(chair, gain)
    v_right, v_left, l_dot = kernels.wheel_speeds(f, g, theta, params)
    assert abs(v_right) <= chair.v_right_max
    assert abs(v_left) <= chair.v_left_max
    # dL/dt along eq. 6 is f·ẋ + g·ẏ (eq. 16); the controller makes it −(v_R²/κ1 + v_L²/κ2) ≤ 0.
    xd, yd, _ = kernels.velocity(theta, v_right, v_left, params)
    assert l_dot <= 0
    assert f * xd + g * yd == pytest.approx(l_dot, rel=1e-9, abs=1e-9 * (1 + abs(f) + abs(g)))


def _integrate_eq6(chair: ChairGeometry, pose: tuple[float, float, float], v_right: float, v_left: float,
                   duration: float, steps: int = 4000) -> tuple[float, float, float]:
    """Eq. 6 with constant wheel speeds by plain RK4, an independent reference for the exact arc."""
    s, r, eta = chair.wheelbase, chair.wheel_radius, chair.eta

    def rhs(state: np.ndarray) -> np.ndarray:
        th = state[2]
        return np.array([
            r / s * (v_right * (s / 2 * math.cos(th) - eta * math.sin(th))
                     + v_left * (s / 2 * math.cos(th) + eta * math.sin(th))),
            r / s * (v_right * (s / 2 * math.sin(th) + eta * math.cos(th))
                     + v_left * (s / 2 * math.sin(th) - eta * math.cos(th))),
            r / s * (v_right - v_left),
        ])

    state = np.array(pose, dtype=float)
    h = duration / steps
    for _ in range(steps):
        k1 = rhs(state)
        k2 = rhs(state + h / 2 * k1)
        k3 = rhs(state + h / 2 * k2)
        k4 = rhs(state + h * k3)
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return float(state[0]), float(state[1]), float(state[2])


@settings(max_examples=40, deadline=None)
@given(chair=chairs(), v_right=st.floats(-10, 10), v_left=st.floats(-10, 10), theta=st.floats(-4, 4),
       duration=st.floats(0.01, 2.0), equal=st.booleans())
def test_advance_pose_is_the_exact_solution_of_eq6(chair: ChairGeometry, v_right: float, v_left: float,
                                                  theta: float, duration: float, equal: bool) -> None:
    if equal:
        v_left = v_right  # the straight-line case, where the arc formula's ω → 0 limit matters
    x, y, th = advance_pose(chair, (1.0, -2.0, theta), v_right, v_left, duration)
    rx, ry, rth = _integrate_eq6(chair, (1.0, -2.0, theta), v_right, v_left, duration)
    assert x == pytest.approx(rx, abs=1e-8)
    assert y == pytest.approx(ry, abs=1e-8)
    assert math.remainder(th - rth, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_scene_rejects_bad_obstacles() -> None:
    with pytest.raises(InvalidParameter, match=r"obstacles.radius\[1\]"):
        Scene.from_arrays([0, 1], [0, 1], [1, -1], [0.1, 0.1])
    with pytest.raises(InvalidParameter, match=r"obstacles\.x"):
        Scene.from_arrays([math.nan], [0], [1], [0.1])
    with pytest.raises(InvalidParameter, match="same length"):
        Scene.from_arrays([0, 1], [0], [1], [0.1])
