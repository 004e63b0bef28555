"""Prometheus metrics, by prometheus-client: every part that counts keeps its own registry, and
``GET /metrics`` shows them one after another (their names never overlap).

Why registries of their own rather than the library's global one: a process may hold several control planes
or monitors at once (the tests do, a restart does), and a separate control process renders its registry
itself and sends the text over its pipe — the library's multiprocess mode (a shared directory of memory-mapped
files) is for a pool of workers that update the *same* metrics, which no two processes here do.
"""

from __future__ import annotations

from prometheus_client import CollectorRegistry, disable_created_metrics, generate_latest

# The `*_created` series (when each counter was made) tell a reader nothing `process_start_time_seconds`
# does not, and double the counters' lines.
disable_created_metrics()  # type: ignore[no-untyped-call]  # the library leaves it unannotated

#: Content type of the text format that ``render`` writes.
CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"


def new_registry() -> CollectorRegistry:
    return CollectorRegistry(auto_describe=True)


def render(registry: CollectorRegistry) -> str:
    return generate_latest(registry).decode()


def sample_value(registry: CollectorRegistry, name: str, labels: dict[str, str] | None = None) -> float:
    """The current value of one series (0.0 when it has none yet), e.g. ``wheelchair_nav_ticks_total``."""
    value = registry.get_sample_value(name, labels or {})
    return 0.0 if value is None else value
