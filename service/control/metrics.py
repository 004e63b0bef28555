"""In-process counters and histograms of the control loop, exposed at ``GET /metrics`` (Prometheus text).

Tick lateness = how long after its scheduled time a tick started. A tick is *late* when that exceeds one
control period — the chair then held its last command to the end of that command's hold time and
paused until the tick came (see ``service.control.drivers.base``).
"""

from __future__ import annotations

import bisect
import gc
import os
import threading
import time

# Bucket upper bounds in seconds: fine below one 20 Hz period, coarse above it.
LATENESS_BUCKETS_S: tuple[float, ...] = (
    0.0005,
    0.001,
    0.002,
    0.003,
    0.005,
    0.0075,
    0.01,
    0.015,
    0.02,
    0.025,
    0.03,
    0.04,
    0.05,
    0.075,
    0.1,
    0.2,
    0.5,
    1.0,
    2.0,
    5.0,
)


#: Buckets of the writer's per-call histograms and the pre-flights' (seconds).
WRITER_BUCKETS_S = (0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
PREFLIGHT_BUCKETS_S = (0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)
#: Weight of each floor tick in the moving average of tick work per chair (about the last hundred ticks).
TICK_WORK_SMOOTHING = 0.01


class Histogram:
    def __init__(self, buckets: tuple[float, ...]) -> None:
        self.buckets = buckets
        self.counts = [0] * (len(buckets) + 1)  # last = +Inf
        self.total = 0.0
        self.count = 0

    def observe(self, value: float) -> None:
        self.counts[bisect.bisect_left(self.buckets, value)] += 1
        self.total += value
        self.count += 1


class ControlPlaneMetrics:
    """Updated by the event loop only; read by request threads (a slightly torn read is harmless)."""

    def __init__(self) -> None:
        self.tick_lateness = Histogram(LATENESS_BUCKETS_S)
        self.ticks_total = 0
        self.ticks_late_total = 0
        self.max_tick_lateness_s = 0.0
        self.trips_started_total = 0
        self.trips_finished_total: dict[str, int] = {}
        self.preflights_total = 0
        self.capacity_waits_total = 0  # trips that waited for control capacity (ControlCapacity.limit)
        self.capacity_loans_total = 0  # queued trips let through on a waiting chair's room (ControlCapacity._lend)
        #: A floor tick's work per chair it drives, wall s (moving average): what one more chair would cost.
        self.tick_work_per_chair_s = 0.0
        self.control_capacity = 0  # chairs this process may drive at once now (ControlCapacity.limit)
        self.telemetry_batches_total = 0
        self.telemetry_samples_total = 0
        self.telemetry_batch_seconds = Histogram((0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0))
        self.active_trips = 0
        self.telemetry_samples_shed_total = 0
        self.db_write_failures_total = 0
        self.writer_pending_samples = 0
        #: The writer's urgent calls (load, mark running, finish, claims): time queued, then time to run.
        self.writer_call_wait_seconds = Histogram(WRITER_BUCKETS_S)
        self.writer_call_seconds = Histogram(WRITER_BUCKETS_S)
        #: Pre-flights: time waiting for a worker, then the whole run (as the trip sees it).
        self.preflight_seconds = Histogram(PREFLIGHT_BUCKETS_S)
        self.preflight_compute_seconds = Histogram(PREFLIGHT_BUCKETS_S)  # its run in the worker alone
        self.stranded_trips_total = 0
        self.emergency_stops_total = 0
        self.link_losses_total = 0  # bridged chairs' trips ended by the link watchdog
        self.floor_takeovers_total = 0  # floors this process took (free, or from a process gone)
        self.ownership_failures_total = 0  # looks at the floor leases that failed (database unreachable)
        self.gc_pause_seconds = Histogram((0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5))
        self._gc_started: float | None = None
        self._lock = threading.Lock()  # for the counters touched from the writer thread

    def watch_garbage_collector(self) -> None:
        """Time every collection: a long one stalls the event loop and so every trip's ticks."""
        if self._on_gc not in gc.callbacks:
            gc.callbacks.append(self._on_gc)

    def unwatch_garbage_collector(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._gc_started = time.perf_counter()
        elif self._gc_started is not None:
            self.gc_pause_seconds.observe(time.perf_counter() - self._gc_started)
            self._gc_started = None

    def observe_tick(self, lateness_s: float, period_s: float) -> bool:
        self.ticks_total += 1
        self.tick_lateness.observe(lateness_s)
        if lateness_s > self.max_tick_lateness_s:
            self.max_tick_lateness_s = lateness_s
        late = lateness_s > period_s
        if late:
            self.ticks_late_total += 1
        return late

    def observe_tick_work(self, seconds: float, chairs: int) -> None:
        """One floor tick took ``seconds`` (wall) for ``chairs`` driving chairs."""
        if chairs <= 0:
            return
        per_chair = seconds / chairs
        if self.tick_work_per_chair_s == 0.0:
            self.tick_work_per_chair_s = per_chair
        else:
            self.tick_work_per_chair_s += TICK_WORK_SMOOTHING * (per_chair - self.tick_work_per_chair_s)

    def observe_batch(self, samples: int, seconds: float) -> None:
        with self._lock:
            self.telemetry_batches_total += 1
            self.telemetry_samples_total += samples
            self.telemetry_batch_seconds.observe(seconds)

    def observe_writer_call(self, waited_s: float, ran_s: float) -> None:
        with self._lock:
            self.writer_call_wait_seconds.observe(waited_s)
            self.writer_call_seconds.observe(ran_s)

    def trip_finished(self, status: str) -> None:
        self.trips_finished_total[status] = self.trips_finished_total.get(status, 0) + 1

    def prometheus_text(self) -> str:
        lines: list[str] = []

        def metric(name: str, kind: str, help_text: str, samples: list[tuple[str, float]]) -> None:
            lines.append(f"# HELP {name} {help_text}")
            lines.append(f"# TYPE {name} {kind}")
            for labels, value in samples:
                lines.append(f"{name}{labels} {value:.9g}")

        def histogram(name: str, help_text: str, hist: Histogram) -> None:
            samples: list[tuple[str, float]] = []
            running = 0
            for bound, count in zip((*hist.buckets, float("inf")), hist.counts, strict=True):
                running += count
                le = "+Inf" if bound == float("inf") else f"{bound:g}"
                samples.append((f'_bucket{{le="{le}"}}', running))
            lines.append(f"# HELP {name} {help_text}")
            lines.append(f"# TYPE {name} histogram")
            for suffix_labels, value in samples:
                lines.append(f"{name}{suffix_labels} {value}")
            lines.append(f"{name}_sum {hist.total:.9g}")
            lines.append(f"{name}_count {hist.count}")

        histogram(
            "wheelchair_nav_tick_lateness_seconds",
            "delay of control ticks after their schedule",
            self.tick_lateness,
        )
        metric("wheelchair_nav_ticks_total", "counter", "control ticks run", [("", self.ticks_total)])
        metric(
            "wheelchair_nav_ticks_late_total",
            "counter",
            "ticks later than one control period",
            [("", self.ticks_late_total)],
        )
        metric(
            "wheelchair_nav_tick_lateness_max_seconds",
            "gauge",
            "largest tick delay seen",
            [("", self.max_tick_lateness_s)],
        )
        metric(
            "wheelchair_nav_active_trips",
            "gauge",
            "trips queued or running in this process",
            [("", self.active_trips)],
        )
        metric(
            "wheelchair_nav_trips_started_total",
            "counter",
            "trips handed to the control plane",
            [("", self.trips_started_total)],
        )
        metric(
            "wheelchair_nav_trips_finished_total",
            "counter",
            "trips ended, by final status",
            [(f'{{status="{status}"}}', count) for status, count in sorted(self.trips_finished_total.items())],
        )
        metric(
            "wheelchair_nav_preflights_total",
            "counter",
            "pre-flight simulations run",
            [("", self.preflights_total)],
        )
        metric(
            "wheelchair_nav_capacity_waits_total",
            "counter",
            "trips that waited to start because the control capacity (wheelchair_nav_control_capacity_chairs) "
            "was taken",
            [("", self.capacity_waits_total)],
        )
        metric(
            "wheelchair_nav_capacity_loans_total",
            "counter",
            "queued trips let through on the control capacity of a driving chair that stands still waiting for "
            "their chair to move",
            [("", self.capacity_loans_total)],
        )
        metric(
            "wheelchair_nav_tick_work_per_chair_seconds",
            "gauge",
            "a floor tick's work per chair it drives, wall-clock (moving average)",
            [("", self.tick_work_per_chair_s)],
        )
        metric(
            "wheelchair_nav_control_capacity_chairs",
            "gauge",
            "chairs this process lets drive at once now: MAX_DRIVING_CHAIRS, or fewer where the ticks' measured "
            "work would pass CONTROL_LOAD_LIMIT",
            [("", self.control_capacity)],
        )
        metric(
            "wheelchair_nav_telemetry_samples_total",
            "counter",
            "telemetry samples written",
            [("", self.telemetry_samples_total)],
        )
        metric(
            "wheelchair_nav_telemetry_batches_total",
            "counter",
            "telemetry batch transactions",
            [("", self.telemetry_batches_total)],
        )
        metric(
            "wheelchair_nav_telemetry_samples_shed_total",
            "counter",
            "telemetry samples dropped because the database writer fell behind (the trips went on)",
            [("", self.telemetry_samples_shed_total)],
        )
        metric(
            "wheelchair_nav_db_write_failures_total",
            "counter",
            "database writes of the control plane that failed and were retried",
            [("", self.db_write_failures_total)],
        )
        metric(
            "wheelchair_nav_writer_pending_samples",
            "gauge",
            "telemetry samples waiting for the database writer",
            [("", self.writer_pending_samples)],
        )
        metric(
            "wheelchair_nav_stranded_trips_total",
            "counter",
            "queued or running trips no task was driving, ended by the supervisor",
            [("", self.stranded_trips_total)],
        )
        metric(
            "wheelchair_nav_emergency_stops_total",
            "counter",
            "emergency stops received",
            [("", self.emergency_stops_total)],
        )
        metric(
            "wheelchair_nav_link_losses_total",
            "counter",
            "trips of bridged chairs ended because no fresh pose came (link down, pose too old)",
            [("", self.link_losses_total)],
        )
        metric(
            "wheelchair_nav_floor_takeovers_total",
            "counter",
            "floors this process took to drive (nobody held them, or their owner was gone)",
            [("", self.floor_takeovers_total)],
        )
        metric(
            "wheelchair_nav_floor_ownership_failures_total",
            "counter",
            "looks at the floor leases that failed (the database could not be reached); the floors' chairs stop "
            "when their lease cannot be renewed in time",
            [("", self.ownership_failures_total)],
        )
        histogram(
            "wheelchair_nav_telemetry_batch_seconds",
            "time to write one telemetry batch",
            self.telemetry_batch_seconds,
        )
        histogram("wheelchair_nav_writer_call_wait_seconds",
                  "time an urgent database call of the control plane waited behind others on the writer",
                  self.writer_call_wait_seconds)
        histogram("wheelchair_nav_writer_call_seconds", "time an urgent database call of the control plane ran",
                  self.writer_call_seconds)
        histogram("wheelchair_nav_preflight_seconds", "a trip's pre-flight, from asking to answer (queue included)",
                  self.preflight_seconds)
        histogram("wheelchair_nav_preflight_compute_seconds", "a trip's pre-flight's run in its worker (no queue)",
                  self.preflight_compute_seconds)
        histogram("wheelchair_nav_gc_pause_seconds", "duration of Python garbage collections", self.gc_pause_seconds)
        times = os.times()
        metric(
            "process_cpu_seconds_total",
            "counter",
            "user + system CPU time of the process",
            [("", times.user + times.system)],
        )
        metric(
            "process_uptime_seconds",
            "gauge",
            "seconds since the metrics were created",
            [("", time.monotonic() - _STARTED)],
        )
        return "\n".join(lines) + "\n"


_STARTED = time.monotonic()
