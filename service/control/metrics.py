"""The control plane's counters and histograms (prometheus-client), exposed at ``GET /metrics``.

Tick lateness = how long after its scheduled time a tick started. A tick is *late* when that exceeds one
control period — the chair then held its last command to the end of that command's hold time and
paused until the tick came (see ``service.control.drivers.base``).
"""

from __future__ import annotations

import gc
import time

from prometheus_client import Counter, Gauge, Histogram, ProcessCollector

from service.metrics import new_registry, render, sample_value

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
BATCH_BUCKETS_S = (0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0)
GC_BUCKETS_S = (0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5)
#: Weight of each floor tick in the moving average of tick work per chair (about the last hundred ticks).
TICK_WORK_SMOOTHING = 0.01


class ControlPlaneMetrics:
    """The control plane's metrics in a registry of its own (thread-safe: the event loop, the writer thread
    and request threads all touch them)."""

    def __init__(self) -> None:
        self.registry = new_registry()
        registry = self.registry
        self.tick_lateness = Histogram("wheelchair_nav_tick_lateness_seconds",
                                       "delay of control ticks after their schedule",
                                       buckets=LATENESS_BUCKETS_S, registry=registry)
        self.ticks = Counter("wheelchair_nav_ticks_total", "control ticks run", registry=registry)
        self.ticks_late = Counter("wheelchair_nav_ticks_late_total", "ticks later than one control period",
                                  registry=registry)
        self.tick_lateness_max = Gauge("wheelchair_nav_tick_lateness_max_seconds", "largest tick delay seen",
                                       registry=registry)
        self._max_lateness_s = 0.0
        self.active_trips = Gauge("wheelchair_nav_active_trips", "trips queued or running in this process",
                                  registry=registry)
        self.trips_started = Counter("wheelchair_nav_trips_started_total", "trips handed to the control plane",
                                     registry=registry)
        self.trips_finished = Counter("wheelchair_nav_trips_finished_total", "trips ended, by final status",
                                      ["status"], registry=registry)
        self.preflights = Counter("wheelchair_nav_preflights_total", "pre-flight simulations run",
                                  registry=registry)
        self.capacity_waits = Counter(
            "wheelchair_nav_capacity_waits_total",
            "trips that waited to start because the control capacity (wheelchair_nav_control_capacity_chairs) "
            "was taken", registry=registry)
        self.capacity_loans = Counter(
            "wheelchair_nav_capacity_loans_total",
            "queued trips let through on the control capacity of a driving chair that stands still waiting for "
            "their chair to move", registry=registry)
        #: A floor tick's work per chair it drives, wall s (moving average): what one more chair would cost.
        #: A plain number the capacity reads at every admission; the gauge shows it.
        self.tick_work_per_chair_s = 0.0
        Gauge("wheelchair_nav_tick_work_per_chair_seconds",
              "a floor tick's work per chair it drives, wall-clock (moving average)",
              registry=registry).set_function(lambda: self.tick_work_per_chair_s)
        self.control_capacity = Gauge(
            "wheelchair_nav_control_capacity_chairs",
            "chairs this process lets drive at once now: MAX_DRIVING_CHAIRS, or fewer where the ticks' measured "
            "work would pass CONTROL_LOAD_LIMIT", registry=registry)
        self.telemetry_samples = Counter("wheelchair_nav_telemetry_samples_total", "telemetry samples written",
                                         registry=registry)
        self.telemetry_batches = Counter("wheelchair_nav_telemetry_batches_total", "telemetry batch transactions",
                                         registry=registry)
        self.telemetry_samples_shed = Counter(
            "wheelchair_nav_telemetry_samples_shed_total",
            "telemetry samples dropped because the database writer fell behind (the trips went on)",
            registry=registry)
        self.db_write_failures = Counter("wheelchair_nav_db_write_failures_total",
                                         "database writes of the control plane that failed and were retried",
                                         registry=registry)
        self.writer_pending_samples = Gauge("wheelchair_nav_writer_pending_samples",
                                            "telemetry samples waiting for the database writer", registry=registry)
        self.stranded_trips = Counter("wheelchair_nav_stranded_trips_total",
                                      "queued or running trips no task was driving, ended by the supervisor",
                                      registry=registry)
        self.emergency_stops = Counter("wheelchair_nav_emergency_stops_total", "emergency stops received",
                                       registry=registry)
        self.link_losses = Counter(
            "wheelchair_nav_link_losses_total",
            "trips of bridged chairs ended because no fresh pose came (link down, pose too old)", registry=registry)
        self.floor_takeovers = Counter(
            "wheelchair_nav_floor_takeovers_total",
            "floors this process took to drive (nobody held them, or their owner was gone)", registry=registry)
        self.ownership_failures = Counter(
            "wheelchair_nav_floor_ownership_failures_total",
            "looks at the floor leases that failed (the database could not be reached); the floors' chairs stop "
            "when their lease cannot be renewed in time", registry=registry)
        self.telemetry_batch_seconds = Histogram("wheelchair_nav_telemetry_batch_seconds",
                                                 "time to write one telemetry batch",
                                                 buckets=BATCH_BUCKETS_S, registry=registry)
        #: The writer's urgent calls (load, mark running, finish, claims): time queued, then time to run.
        self.writer_call_wait_seconds = Histogram(
            "wheelchair_nav_writer_call_wait_seconds",
            "time an urgent database call of the control plane waited behind others on the writer",
            buckets=WRITER_BUCKETS_S, registry=registry)
        self.writer_call_seconds = Histogram("wheelchair_nav_writer_call_seconds",
                                             "time an urgent database call of the control plane ran",
                                             buckets=WRITER_BUCKETS_S, registry=registry)
        #: Pre-flights: time waiting for a worker, then the whole run (as the trip sees it); its run alone.
        self.preflight_seconds = Histogram("wheelchair_nav_preflight_seconds",
                                           "a trip's pre-flight, from asking to answer (queue included)",
                                           buckets=PREFLIGHT_BUCKETS_S, registry=registry)
        self.preflight_compute_seconds = Histogram("wheelchair_nav_preflight_compute_seconds",
                                                   "a trip's pre-flight's run in its worker (no queue)",
                                                   buckets=PREFLIGHT_BUCKETS_S, registry=registry)
        self.gc_pause_seconds = Histogram("wheelchair_nav_gc_pause_seconds", "duration of Python garbage collections",
                                          buckets=GC_BUCKETS_S, registry=registry)
        # process_cpu_seconds_total, memory, open files, start time: read from /proc where there is one.
        ProcessCollector(registry=registry)
        self._gc_started: float | None = None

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
        """Count one tick that started ``lateness_s`` after its schedule; True when it was late."""
        self.ticks.inc()
        self.tick_lateness.observe(lateness_s)
        if lateness_s > self._max_lateness_s:
            self._max_lateness_s = lateness_s
            self.tick_lateness_max.set(lateness_s)
        late = lateness_s > period_s
        if late:
            self.ticks_late.inc()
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
        self.telemetry_batches.inc()
        self.telemetry_samples.inc(samples)
        self.telemetry_batch_seconds.observe(seconds)

    def observe_writer_call(self, waited_s: float, ran_s: float) -> None:
        self.writer_call_wait_seconds.observe(waited_s)
        self.writer_call_seconds.observe(ran_s)

    def trip_finished(self, status: str) -> None:
        self.trips_finished.labels(status=status).inc()

    def value(self, name: str, labels: dict[str, str] | None = None) -> float:
        """One series' current value, by its exposed name (``wheelchair_nav_ticks_total``)."""
        return sample_value(self.registry, name, labels)

    def prometheus_text(self) -> str:
        return render(self.registry)
