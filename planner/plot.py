"""The paper's figures 7–10 for one run: path with the chair at intervals, L and dL/dt, wheel angular
and linear velocities. matplotlib is an optional extra (`pip install wheelchair-nav[plot]`)."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np

from planner.model import ChairGeometry, Scene
from planner.simulation import Trace

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

# Colour-blind-safe palette (Okabe & Ito).
BLUE, ORANGE, GREEN, VERMILION, GREY = "#0072B2", "#E69F00", "#009E73", "#D55E00", "#7f7f7f"


class PlottingUnavailable(RuntimeError):
    pass


def _pyplot_free_figure() -> Figure:
    try:
        from matplotlib.figure import Figure
    except ImportError as error:  # pragma: no cover - depends on the installation
        raise PlottingUnavailable(
            "plotting needs matplotlib: pip install 'wheelchair-nav[plot]'") from error
    # A bare Figure (no pyplot) is thread-safe and needs no display: the service draws reports with it.
    return Figure(figsize=(11, 8.5), layout="constrained")


#: Names of a plan's units for labels: length, speed, acceleration. A plan in "paper" units keeps the paper's
#: unitless lengths (its examples); times are seconds and angles radians in either.
UNIT_NAMES: dict[str, tuple[str, str, str]] = {
    "m": ("m", "m/s", "m/s²"),
    "paper": ("paper units", "paper units/s", "paper units/s²"),
}
#: What a time panel says instead of drawing empty axes when a run recorded no sample.
NO_TELEMETRY = "no telemetry recorded"
#: Statuses of a run or trip that ended as it should; any other final status is drawn in the warning colour.
GOOD_ENDS = frozenset({"arrived", "succeeded"})
#: A reason is wrapped to lines of this many characters, at most this many lines (the rest elided).
REASON_WIDTH, REASON_LINES = 110, 6


def unit_names(units: str) -> tuple[str, str, str]:
    """(length, speed, acceleration) unit names for a plan's ``units``; ValueError for an unknown one."""
    try:
        return UNIT_NAMES[units]
    except KeyError:
        raise ValueError(f"units must be one of {', '.join(map(repr, UNIT_NAMES))}, got {units!r}") from None


def control_period(t: np.ndarray) -> float:
    """The usual time between consecutive samples, s (the median positive step: a few late ticks do not move
    it); 0 when no two samples are apart in time."""
    steps = np.diff(np.asarray(t, dtype=float))
    positive = steps[steps > 0]
    return float(np.median(positive)) if positive.size else 0.0


def peak_acceleration(t: np.ndarray, speed: np.ndarray, period_s: float | None = None) -> float:
    """The largest change of ``speed`` per second between consecutive samples, measured over at least one
    control period: each change is divided by the time between the two samples or ``period_s``, whichever is
    longer (units of speed per s).

    A chair's command changes once per tick; when a tick comes late and the next one catches up a few ms after
    it, that tick's step happened within one control period, not within the few ms between the two samples
    (dividing by the gap gave 12 m/s² where the steps were 0.5 m/s² per period). ``period_s`` None: the
    median step between samples (``control_period``); 0: no control period (a continuous run such as the
    paper's RK4 steps), every change over the time between its samples.
    """
    t = np.asarray(t, dtype=float)
    speed = np.asarray(speed, dtype=float)
    if t.size < 2:
        return 0.0
    period = control_period(t) if period_s is None else float(period_s)
    window = np.maximum(np.diff(t), period)
    changes = np.abs(np.diff(speed))
    usable = window > 0  # two samples at the same instant and no period to spread them over: no rate
    return float(np.max(changes[usable] / window[usable])) if usable.any() else 0.0


def ride_summary(trace: Trace, chair: ChairGeometry, scene: Scene, units: str = "m",
                 period_s: float | None = None) -> str:
    """One plain line for a caregiver: "11.2 m in 19 s, top speed 0.8 m/s, closest approach 0.21 m, smooth:
    peak acceleration 0.48 m/s²" (in the plan's units, see UNIT_NAMES). The peak acceleration is per control
    period ``period_s`` (s; see ``peak_acceleration``)."""
    unit, per, per_second = unit_names(units)
    if len(trace) < 2:
        return "no movement recorded"
    length = float(np.sum(np.hypot(np.diff(trace.x), np.diff(trace.y))))
    duration = float(trace.t[-1] - trace.t[0])
    speed = trace.speed(chair)
    closest = min((scene.min_clearance(float(x), float(y), chair.protective_radius) for x, y in
                   zip(trace.x, trace.y, strict=True)), default=math.inf)
    peak = peak_acceleration(trace.t, speed, period_s)
    text = f"{length:.1f} {unit} in {duration:.0f} s, top speed {float(speed.max()):.2g} {per}"
    if math.isfinite(closest):
        text += f", closest approach {closest:.2f} {unit}"
    limits = chair.comfort
    if limits is not None:
        feel = "smooth" if peak <= max(limits.max_accel, limits.max_decel) * 1.05 + 1e-9 else "jolts"
        text += f", {feel}: peak acceleration {peak:.2g} {per_second}"
    else:
        text += f", peak acceleration {peak:.2g} {per_second}"
    return text


def status_lines(status: str | None, reason: str | None) -> list[str]:
    """"status: reason" wrapped for a figure's heading (none without a reason)."""
    if not reason:
        return []
    lines = textwrap.wrap(f"{status}: {reason}" if status else reason, REASON_WIDTH) or [""]
    if len(lines) > REASON_LINES:
        lines = [*lines[: REASON_LINES - 1], textwrap.shorten(" ".join(lines[REASON_LINES - 1:]), REASON_WIDTH)]
    return lines


def _mark_switches(axis: Axes, trace: Trace) -> None:
    """Dotted vertical lines where the route's next waypoint became the target."""
    for t in trace.t[1:][np.diff(trace.waypoint) != 0]:
        axis.axvline(float(t), color=GREEN, linewidth=0.6, linestyle=":")


def plot_run(
    trace: Trace,
    scene: Scene,
    chair: ChairGeometry,
    goal: Sequence[float],
    *,
    title: str = "",
    snapshots: int = 8,
    waypoints: np.ndarray | None = None,
    units: str = "m",
    period_s: float | None = None,
    status: str | None = None,
    reason: str | None = None,
    pose: Sequence[float] | None = None,
) -> Figure:
    """Four panels in the manner of the paper's Figs 7–10 for a recorded run, under its status and reason
    and a one-line summary (`ride_summary`, accelerations per control period `period_s`, s); axes in the
    plan's `units` (see UNIT_NAMES) and seconds, waypoint switches marked on the time plots, and L per leg of
    the route, as a fraction of its value where the leg began (so its resets at a switch read as such).

    `status` and `reason` (how the run or trip ended) head the figure, in the warning colour unless the run
    arrived; `pose` (x, y, θ) is where the chair stood, drawn when the trace has no sample. A trace without
    samples draws the floor plan and the goal, and each time panel says NO_TELEMETRY instead of empty axes.
    """
    length_unit, speed_unit, _ = unit_names(units)
    figure = _pyplot_free_figure()
    axes = figure.subplots(2, 2)
    floor, lyapunov, angular, linear = axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]
    radius = chair.protective_radius
    recorded = len(trace) > 0
    # A lone sample is a point: drawn as a marker, since a line through one point shows nothing.
    marker = "o" if len(trace) == 1 else None

    for k in range(scene.x.size):
        floor.add_patch(_circle(scene.x[k], scene.y[k], scene.radius[k], fill=True, color=GREY, alpha=0.6))
        floor.add_patch(_circle(scene.x[k], scene.y[k], scene.radius[k] + radius, fill=False,
                                color=GREY, linestyle=":", linewidth=0.8))
    for x1, y1, x2, y2, thickness, _ in scene.walls:
        floor.plot([x1, x2], [y1, y2], color=GREY, linewidth=max(1.0, 2.0 * thickness * 20), solid_capstyle="round")
    if waypoints is not None and len(waypoints):
        floor.plot(waypoints[:, 0], waypoints[:, 1], "D", color=GREEN, markersize=4, label="waypoints")
    if recorded:
        floor.plot(trace.x, trace.y, color=BLUE, linewidth=1.5, marker=marker, label="path of (x, y)")
        # Snapshots evenly spaced in time, as in Fig. 7 (evenly in index would bunch where steps refine).
        times = np.linspace(trace.t[0], trace.t[-1], max(2, snapshots))
        for i in np.unique(np.minimum(np.searchsorted(trace.t, times), len(trace) - 1)):
            x, y, th = trace.x[i], trace.y[i], trace.theta[i]
            floor.add_patch(_circle(x, y, radius, fill=False, color=ORANGE, linewidth=1.0))
            floor.plot([x, x + radius * math.cos(th)], [y, y + radius * math.sin(th)], color=ORANGE, linewidth=1.0)
            floor.annotate(f"t={trace.t[i]:.3g}", (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
        floor.plot(trace.x[0], trace.y[0], "o", color=GREEN, label="start")
    elif pose is not None:
        x, y, th = (float(v) for v in pose[:3])
        floor.add_patch(_circle(x, y, radius, fill=False, color=ORANGE, linewidth=1.2, label="chair (no movement)"))
        floor.plot([x, x + radius * math.cos(th)], [y, y + radius * math.sin(th)], color=ORANGE, linewidth=1.2)
    floor.plot(goal[0], goal[1], "*", color=VERMILION, markersize=12, label="goal")
    floor.add_patch(_circle(goal[0], goal[1], radius, fill=False, color=VERMILION, linestyle="--"))
    floor.set_aspect("equal", adjustable="datalim")
    floor.autoscale_view()
    floor.set_xlabel(f"x ({length_unit})")
    floor.set_ylabel(f"y ({length_unit})")
    floor.set_title("Path, chair disk and heading (Fig. 7)")
    floor.legend(loc="best", fontsize=7)

    legs = np.concatenate([[0], np.flatnonzero(np.diff(trace.waypoint) != 0) + 1]) if recorded else np.array([0])
    if legs.size > 1:
        # Each leg's L over its value where the leg began: L is built on the leg's target and resets there.
        start_of_leg = np.repeat(trace.L[legs], np.diff(np.concatenate([legs, [len(trace)]])))
        scale = np.where(np.abs(start_of_leg) > 0, np.abs(start_of_leg), 1.0)
        lyapunov.plot(trace.t, trace.L / scale, color=BLUE, label="L / L at the leg's start")
        lyapunov.plot(trace.t, trace.L_dot / scale, color=VERMILION, linestyle="--", label="dL/dt / same (1/s)")
        lyapunov.set_title("Lyapunov function per leg of the route (Fig. 8)")
    else:
        lyapunov.set_title("Lyapunov function and its derivative (Fig. 8)")
        if recorded:
            lyapunov.plot(trace.t, trace.L, color=BLUE, marker=marker, label="L")
            lyapunov.plot(trace.t, trace.L_dot, color=VERMILION, linestyle="--", marker=marker, label="dL/dt (per s)")
            lyapunov.set_yscale("symlog", linthresh=max(1e-6, float(np.max(np.abs(trace.L), initial=1.0)) * 1e-4))
    lyapunov.set_xlabel("t (s)")

    angular.set_xlabel("t (s)")
    angular.set_ylabel("rad/s")
    angular.set_title("Wheel angular velocities (Fig. 9)")
    linear.set_xlabel("t (s)")
    linear.set_ylabel(speed_unit)
    linear.set_title("Wheel linear velocities and the chair's speed (Fig. 10)")
    if recorded:
        angular.plot(trace.t, trace.v_right, color=BLUE, marker=marker, label="v_R")
        angular.plot(trace.t, trace.v_left, color=ORANGE, linestyle="--", marker=marker, label="v_L")
        for limit in (chair.v_right_max, -chair.v_right_max):
            angular.axhline(limit, color=GREY, linewidth=0.6, linestyle=":")
        linear.plot(trace.t, chair.wheel_radius * trace.v_right, color=BLUE, marker=marker, label="r·v_R")
        linear.plot(trace.t, chair.wheel_radius * trace.v_left, color=ORANGE, linestyle="--", marker=marker,
                    label="r·v_L")
        linear.plot(trace.t, trace.speed(chair), color="#000000", linewidth=0.9, marker=marker,
                    label="speed of (x, y)")
    for axis in (lyapunov, angular, linear):
        if recorded:
            _mark_switches(axis, trace)
            axis.legend(fontsize=7)
            axis.tick_params(labelsize=8)
            axis.locator_params(axis="x", nbins=8)
        else:
            axis.text(0.5, 0.5, NO_TELEMETRY, transform=axis.transAxes, ha="center", va="center", fontsize=11,
                      color=GREY)
            axis.set_xticks([])
            axis.set_yticks([])

    heading = [title] if title else []
    heading += status_lines(status, reason)
    heading.append(ride_summary(trace, chair, scene, units, period_s))
    ended_badly = status is not None and status not in GOOD_ENDS and bool(reason)
    figure.suptitle("\n".join(heading), color=VERMILION if ended_badly else "black",
                    fontweight="bold" if ended_badly else "normal")
    return figure


#: One colour per chair in fleet plots (Okabe & Ito, then greys).
FLEET_COLOURS = (BLUE, ORANGE, GREEN, VERMILION, "#CC79A7", "#56B4E9", "#F0E442", "#000000")


def plot_fleet(traces: Sequence[np.ndarray], radii: Sequence[float], goals: Sequence[Sequence[float]], scene: Scene,
               *, title: str = "", snapshot_s: float = 10.0, units: str = "m") -> Figure:
    """Every chair's path on the floor, its disk every `snapshot_s` seconds (labelled with the time) and its
    goal; `traces` rows (t, x, y, θ, ...) as `simulate_fleet` records them; axes in the plan's `units`."""
    length_unit = unit_names(units)[0]
    figure = _pyplot_free_figure()
    floor = figure.subplots(1, 1)
    for k in range(scene.x.size):
        floor.add_patch(_circle(scene.x[k], scene.y[k], scene.radius[k], fill=True, color=GREY, alpha=0.6))
    for x1, y1, x2, y2, thickness, _ in scene.walls:
        floor.plot([x1, x2], [y1, y2], color=GREY, linewidth=max(1.0, 2.0 * thickness * 20), solid_capstyle="round")
    for index, (rows, radius, goal) in enumerate(zip(traces, radii, goals, strict=True)):
        colour = FLEET_COLOURS[index % len(FLEET_COLOURS)]
        if len(rows):
            floor.plot(rows[:, 1], rows[:, 2], color=colour, linewidth=1.2, label=f"chair {index}")
            marks = np.unique(np.searchsorted(rows[:, 0], np.arange(rows[0, 0], rows[-1, 0] + 1e-9, snapshot_s)))
            for i in np.minimum(marks, len(rows) - 1):
                x, y, th = rows[i, 1], rows[i, 2], rows[i, 3]
                floor.add_patch(_circle(x, y, radius, fill=False, color=colour, linewidth=0.7))
                floor.plot([x, x + radius * math.cos(th)], [y, y + radius * math.sin(th)], color=colour, linewidth=0.7)
                floor.annotate(f"{rows[i, 0]:.0f} s", (x, y), fontsize=6, color=colour)
        floor.plot(goal[0], goal[1], "*", color=colour, markersize=10)
    floor.set_aspect("equal", adjustable="datalim")
    floor.autoscale_view()
    floor.set_xlabel(f"x ({length_unit})")
    floor.set_ylabel(f"y ({length_unit})")
    floor.legend(loc="best", fontsize=7)
    if title:
        floor.set_title(title)
    return figure


def _circle(x: float, y: float, radius: float, **style: object) -> Circle:
    from matplotlib.patches import Circle

    return Circle((float(x), float(y)), float(radius), **style)


def save_figure(figure: Figure, target: str | Path | BinaryIO, image_format: str | None = None) -> None:
    """Write as PNG or SVG (from the file name, or `image_format` for a stream)."""
    figure.savefig(target, format=image_format, dpi=110)
