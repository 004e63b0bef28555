"""Runs that must not start are `rejected` with a reason naming what is wrong."""

from __future__ import annotations

import math

import pytest

from planner import Controller, InvalidParameter, Status, check_trip, simulate, simulate_batch

from .conftest import EXAMPLE_1_GOAL, EXAMPLE_1_START


@pytest.mark.parametrize(
    ("start", "goal", "words"),
    [
        ((50.0, 50.0, 0.0), EXAMPLE_1_GOAL, "start (50, 50) is inside"),
        ((62.0, 50.0, 0.0), EXAMPLE_1_GOAL, "start (62, 50) is inside"),  # clear of the disk, not of r_w
        ((10.0, 10.0, 0.0), (55.0, 45.0), "goal (55, 45) is inside"),
        ((math.nan, 10.0, 0.0), EXAMPLE_1_GOAL, "start: must be finite"),
        ((10.0, 10.0, math.inf), EXAMPLE_1_GOAL, "start: must be finite"),
        ((10.0, 10.0, 0.0), (math.nan, 1.0), "goal: must be finite"),
        ((10.0, 10.0), EXAMPLE_1_GOAL, "start: must be 3 numbers"),
    ],
)
def test_bad_start_or_goal_is_rejected(example_1, start, goal, words: str) -> None:
    scene, chair, gains = example_1
    result = simulate(scene, chair, gains, start, goal)
    assert result.status is Status.REJECTED
    assert words in result.reason
    assert result.steps == 0
    assert check_trip(scene, chair, start, goal) == result.reason


@pytest.mark.parametrize(("option", "value"), [("dt", 0.0), ("dt", -0.1), ("dt", math.nan), ("tolerance", 0.0),
                                               ("max_time", -1.0)])
def test_bad_run_options_are_rejected(example_1, option: str, value: float) -> None:
    scene, chair, gains = example_1
    result = simulate(scene, chair, gains, (*EXAMPLE_1_START, 0.0), EXAMPLE_1_GOAL, **{option: value})
    assert result.status is Status.REJECTED
    assert result.reason.startswith(option)


def test_unknown_mode_is_rejected(example_1) -> None:
    scene, chair, gains = example_1
    result = simulate(scene, chair, gains, (*EXAMPLE_1_START, 0.0), EXAMPLE_1_GOAL, mode="euler")  # type: ignore[arg-type]
    assert result.status is Status.REJECTED
    assert "mode" in result.reason


def test_batch_rejects_rows_individually(example_1) -> None:
    scene, chair, gains = example_1
    batch = simulate_batch(scene, chair, gains, [[10, 10, 0], [50, 50, 0]], EXAMPLE_1_GOAL, mode="sampled")
    assert list(batch.status) == ["arrived", "rejected"]


def test_controller_refuses_a_bad_period(example_1) -> None:
    scene, chair, gains = example_1
    with pytest.raises(InvalidParameter, match="dt"):
        Controller(scene, chair, gains, EXAMPLE_1_GOAL, dt=0.0)
