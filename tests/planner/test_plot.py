"""planner.plot: the ride summary's accelerations, the figures' axis labels in the plan's units, and what a
run without telemetry draws. The figures are real matplotlib figures, read back through their axes."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from planner import ChairGeometry, ComfortLimits, Scene, Trace
from planner.cli import main
from planner.plot import NO_TELEMETRY, VERMILION, plot_fleet, plot_run, ride_summary

pytest.importorskip("matplotlib")

# A chair of the care home's size with the default comfort limits (max_accel 0.5 m/s², max_decel 0.7 m/s²).
CHAIR = ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.30, max_wheel_speed=5.0, comfort=ComfortLimits())
SCENE = Scene.from_arrays([3.0], [2.0], [0.4], [0.01])
PERIOD_S = 0.05  # the service's default control period (20 Hz)


def straight_trace(t: np.ndarray, speed: np.ndarray) -> Trace:
    """A run along y = 0 at the given speeds of the centre point (m/s), both wheels alike."""
    wheel = speed / CHAIR.wheel_radius
    x = np.concatenate([[0.0], np.cumsum(speed[:-1] * np.diff(t))])
    zeros = np.zeros_like(t)
    return Trace(t=t, x=x, y=zeros, theta=zeros, v_right=wheel, v_left=wheel.copy(), L=zeros, L_dot=zeros,
                 waypoint=np.zeros(t.size, dtype=np.int64))


def ramp_with_a_late_tick() -> Trace:
    """Speed stepping up 0.025 m/s per 50 ms tick (0.5 m/s² per control period) to 0.8 m/s, where tick 10
    comes 48 ms late and tick 11 on time, 2 ms after it: the gap that made the report say 12 m/s²."""
    ticks = np.arange(60)
    t = ticks * PERIOD_S
    t[10] += 0.048
    speed = np.minimum(ticks * 0.025, 0.8)
    return straight_trace(t, speed)


def peak_in(summary: str) -> float:
    match = re.search(r"peak acceleration ([0-9.e+-]+) m/s²", summary)
    assert match, summary
    return float(match.group(1))


def test_peak_acceleration_is_per_control_period_across_a_late_tick() -> None:
    trace = ramp_with_a_late_tick()
    raw = np.abs(np.diff(trace.speed(CHAIR))) / np.diff(trace.t)
    assert raw.max() == pytest.approx(12.5)  # what dividing by the 2 ms gap gives
    for period in (PERIOD_S, None):  # told the period, or taking it from the samples
        summary = ride_summary(trace, CHAIR, SCENE, period_s=period)
        assert peak_in(summary) == pytest.approx(0.5, abs=0.02), summary
        assert "smooth: peak acceleration" in summary


def test_a_real_jolt_is_still_reported() -> None:
    # 0 → 0.233 m/s within one 62 ms tick, as a bridged chair did: 3.8 m/s², a jolt whatever the period.
    t = np.array([0.0, 0.05, 0.112, 0.162, 0.212])
    speed = np.array([0.0, 0.0, 0.233, 0.233, 0.233])
    summary = ride_summary(straight_trace(t, speed), CHAIR, SCENE, period_s=PERIOD_S)
    assert peak_in(summary) == pytest.approx(0.233 / 0.062, rel=0.02)
    assert "jolts: peak acceleration" in summary


def test_a_continuous_run_differences_every_step() -> None:
    # period 0: no control period (the paper's RK4 steps); the speed's slope between samples as recorded.
    t = np.array([0.0, 0.01, 0.015, 0.02])
    speed = np.array([0.0, 0.01, 0.015, 0.02])
    assert peak_in(ride_summary(straight_trace(t, speed), CHAIR, SCENE, period_s=0.0)) == pytest.approx(1.0)


def all_labels(figure: object) -> list[str]:
    texts = [figure._suptitle.get_text()] if figure._suptitle is not None else []  # type: ignore[attr-defined]
    for axis in figure.axes:  # type: ignore[attr-defined]
        texts += [axis.get_xlabel(), axis.get_ylabel(), axis.get_title()]
        legend = axis.get_legend()
        if legend is not None:
            texts += [text.get_text() for text in legend.get_texts()]
    return texts


def metre_labels(texts: list[str]) -> list[str]:
    return [text for text in texts if re.search(r"\bm(/s²?)?\b", text)]


def test_plot_run_labels_follow_the_units() -> None:
    trace = ramp_with_a_late_tick()
    metres = plot_run(trace, SCENE, CHAIR, (2.0, 0.0), units="m")
    floor, _, angular, linear = metres.axes
    assert (floor.get_xlabel(), floor.get_ylabel(), linear.get_ylabel()) == ("x (m)", "y (m)", "m/s")
    paper = plot_run(trace, SCENE, CHAIR, (2.0, 0.0), units="paper")
    floor, _, angular, linear = paper.axes
    assert (floor.get_xlabel(), floor.get_ylabel()) == ("x (paper units)", "y (paper units)")
    assert linear.get_ylabel() == "paper units/s"
    assert angular.get_ylabel() == "rad/s"  # angles are the same in any length unit
    assert "paper units/s²" in paper._suptitle.get_text()  # type: ignore[union-attr]
    assert metre_labels(all_labels(paper)) == []
    with pytest.raises(ValueError, match="units"):
        plot_run(trace, SCENE, CHAIR, (2.0, 0.0), units="feet")


def test_plot_fleet_labels_follow_the_units() -> None:
    rows = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.5, 0.0, 0.0]])
    floor = plot_fleet([rows], [0.5], [(1.0, 0.0)], SCENE, units="paper").axes[0]
    assert (floor.get_xlabel(), floor.get_ylabel()) == ("x (paper units)", "y (paper units)")
    floor = plot_fleet([rows], [0.5], [(1.0, 0.0)], SCENE).axes[0]
    assert (floor.get_xlabel(), floor.get_ylabel()) == ("x (m)", "y (m)")


def svg_texts(path: Path) -> list[str]:
    """The strings of an SVG matplotlib wrote (it draws text as glyphs and keeps each line as a comment)."""
    return [text.strip() for text in re.findall(r"<!--(.*?)-->", path.read_text(), re.S)]


def test_cli_plots_of_a_paper_plan_are_in_paper_units(tmp_path: Path) -> None:
    run = tmp_path / "run.svg"
    assert main(["simulate", "paper_example_1", "--start", "10,10,0.3", "--goal", "target", "--mode", "paper",
                 "--plot", str(run)]) == 0
    texts = svg_texts(run)
    assert {"x (paper units)", "y (paper units)", "paper units/s"} <= set(texts)
    assert metre_labels(texts) == []
    fleet = tmp_path / "fleet.svg"
    assert main(["fleet", "paper_example_1", "--chair", "10,10,0.3:target", "--no-route", "--plot", str(fleet)]) == 0
    texts = svg_texts(fleet)
    assert {"x (paper units)", "y (paper units)"} <= set(texts)
    assert metre_labels(texts) == []


def test_a_run_without_telemetry_says_so_instead_of_empty_axes() -> None:
    empty = straight_trace(np.empty(0), np.empty(0))
    figure = plot_run(empty, SCENE, CHAIR, (2.0, 0.0), title="Trip 3: chair-1 to Garden — failed",
                      status="failed", reason="pre-flight rejected: no route to the goal", pose=(0.0, 0.0, 0.0))
    floor, lyapunov, angular, linear = figure.axes
    for axis in (lyapunov, angular, linear):
        assert axis.get_lines() == []
        assert [text.get_text() for text in axis.texts] == [NO_TELEMETRY]
    # The floor still shows the plan, the goal and where the chair stood.
    assert {"goal", "chair (no movement)"} <= {text.get_text() for text in floor.get_legend().get_texts()}
    heading = figure._suptitle.get_text()  # type: ignore[union-attr]
    assert "failed: pre-flight rejected: no route to the goal" in heading
    assert figure._suptitle.get_color() == VERMILION  # type: ignore[union-attr]
