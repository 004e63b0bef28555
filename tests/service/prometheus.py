"""Read ``GET /metrics`` as Prometheus does (prometheus-client's parser), not by matching text."""

from __future__ import annotations

from prometheus_client.parser import text_string_to_metric_families
from prometheus_client.samples import Sample


def samples(text: str) -> list[Sample]:
    """Every sample of an exposition; fails on a malformed line or a family written twice."""
    found: list[Sample] = []
    names: set[str] = set()
    for family in text_string_to_metric_families(text):
        assert family.name not in names, f"{family.name} is written twice"
        assert family.documentation, f"{family.name} has no HELP"
        names.add(family.name)
        found.extend(family.samples)
    return found


def sample(text: str, name: str, **labels: str) -> float:
    """The value of one series (``wheelchair_nav_ticks_total``, ``..._bucket`` with ``le="0.5"``)."""
    for found in samples(text):
        if found.name == name and found.labels == labels:
            return float(found.value)
    raise AssertionError(f"no sample {name}{labels or ''} in the metrics")
