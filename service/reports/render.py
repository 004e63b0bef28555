"""Drawing a trip report with the planner's own ``plot_run``; runs in the renderer process (see views.py).

Kept apart from the HTTP layer so the renderer process imports only numpy, the planner and matplotlib.
"""

from __future__ import annotations

import importlib.util
import io
import os
import signal
import threading
import time
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from planner import ChairGeometry, Scene, Trace
from planner.plot import PlottingUnavailable, plot_run, save_figure
from service.budgets import memory_budget

ImageFormat = Literal["svg", "png"]
# The id of the SVG group holding the trip's path, for people and programs reading the SVG.
PATH_GID = "trip-path"
UNAVAILABLE = "trip reports need matplotlib, which is not installed here: pip install 'wheelchair-nav[plot]'"


@dataclass(frozen=True)
class ReportInputs:
    """Everything ``plot_run`` needs, read from the database in one unit of work (picklable)."""

    trip_id: int
    title: str
    trace: Trace
    scene: Scene
    chair: ChairGeometry
    goal: tuple[float, float]
    finished: bool
    version: Hashable  # changes whenever the figure would change
    units: str = "m"  # the plan's: "m", or "paper" for the paper's length unit
    period_s: float | None = None  # the trip's control period in chair-clock s (accelerations are per period)
    status: str | None = None  # the trip's status and reason, at the head of the report
    reason: str | None = None
    pose: tuple[float, float, float] | None = None  # where the chair stood (x, y, θ), drawn without telemetry


def watch_parent(parent_pid: int, interval_s: float = 0.5) -> None:
    """Renderer-process initializer: exit as soon as the service process is gone.

    The service may end without shutting the renderer down (SIGKILL, or uvicorn re-raising SIGTERM after
    its graceful shutdown skips atexit); without this the renderer would live on as an orphan.
    """

    global _IN_RENDERER
    _IN_RENDERER = True

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(interval_s)
        os._exit(0)

    threading.Thread(target=watch, name="watch-service-process", daemon=True).start()


#: True in the renderer process (it draws one report at a time: a memory cap there holds one drawing).
_IN_RENDERER = False


def plotting_available() -> bool:
    """Whether matplotlib can be imported, without importing it."""
    try:
        return importlib.util.find_spec("matplotlib") is not None
    except (ImportError, ValueError):
        return False


def render(inputs: ReportInputs, image_format: ImageFormat) -> bytes:
    """The report as SVG or PNG bytes; raises PlottingUnavailable without matplotlib."""
    try:
        import matplotlib
    except ImportError as error:
        raise PlottingUnavailable(UNAVAILABLE) from error
    # Every sample drawn as recorded (no line simplification); stable SVG ids for the same trip.
    with matplotlib.rc_context({"path.simplify": False, "svg.hashsalt": f"trip-{inputs.trip_id}"}):
        figure = plot_run(inputs.trace, inputs.scene, inputs.chair, inputs.goal, title=inputs.title, waypoints=None,
                          units=inputs.units, period_s=inputs.period_s, status=inputs.status,
                          reason=inputs.reason, pose=inputs.pose)
        tag_path(figure, inputs.trace)
        buffer = io.BytesIO()
        save_figure(figure, buffer, image_format)
    return buffer.getvalue()


class RenderBudgetExceeded(Exception):
    """Drawing a report ran past its time budget (raised in the renderer process, re-raised in the service)."""


#: After the budget, the alarm repeats this often (s), in case a drawing library swallowed the first one.
ALARM_REPEAT_S = 0.5


def render_within(inputs: ReportInputs, image_format: ImageFormat, budget_s: float, memory_bytes: int = 0) -> bytes:
    """``render`` cut short with ``RenderBudgetExceeded`` once it has run ``budget_s`` seconds, or with
    ``MemoryBudgetExceeded`` once it needs ``memory_bytes`` more than the renderer held when it began.

    In the renderer process a SIGALRM timer interrupts matplotlib wherever it is, and the process is free for
    the next report at once. Off the main thread (no signals there) the drawing runs unbounded: the service
    only draws on the renderer process's main thread. The memory cap is set in the renderer process only.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        return render(inputs, image_format)
    try:  # imported before the timer starts: an import cut short by the alarm would leave half a module
        import matplotlib.backends.backend_agg
        import matplotlib.backends.backend_svg
        import matplotlib.figure
        import matplotlib.patches  # noqa: F401
    except ImportError as error:
        raise PlottingUnavailable(UNAVAILABLE) from error

    _warm_blas()

    def over_budget(signum: int, frame: object) -> None:
        raise RenderBudgetExceeded(f"drawing it ran past its budget of {budget_s:.3g} s")

    previous = signal.signal(signal.SIGALRM, over_budget)
    signal.setitimer(signal.ITIMER_REAL, max(budget_s, 1e-3), ALARM_REPEAT_S)
    try:
        with memory_budget(memory_bytes if _IN_RENDERER else 0, "drawing it"):
            return render(inputs, image_format)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


_blas_warm = False


def _warm_blas() -> None:
    """Have numpy's BLAS (OpenBLAS) allocate its work buffers now, once per process, before any memory cap.

    matplotlib's transforms multiply and invert matrices; OpenBLAS allocates its buffers on the first such
    call, and when that allocation fails under the cap it aborts the whole process (the renderer died, a 503,
    instead of the drawing failing with MemoryError, a 422).
    """
    global _blas_warm
    if not _blas_warm:
        square = np.ones((256, 256))
        square @ square  # run for its side effect: every BLAS thread takes its buffer
        np.linalg.inv(np.eye(3))
        _blas_warm = True


def tag_path(figure: object, trace: Trace) -> None:
    """Give the line drawn from the trace's (x, y) the SVG id ``trip-path``."""
    if not len(trace):
        return
    for axes in figure.axes:  # type: ignore[attr-defined]
        for line in axes.get_lines():
            xs, ys = line.get_xdata(), line.get_ydata()
            if len(xs) == len(trace) and np.array_equal(xs, trace.x) and np.array_equal(ys, trace.y):
                line.set_gid(PATH_GID)
                return
