"""``GET /metrics``: one valid Prometheus exposition of every part's metrics (prometheus-client), with the
values the parts count."""

from __future__ import annotations

import time
from typing import Any

from fastapi.testclient import TestClient
from prometheus_client.parser import text_string_to_metric_families

from service.control.metrics import ControlPlaneMetrics

from .conftest import CAREGIVER, VIEWER, navigate, wait_for_trip
from .prometheus import sample, samples


def test_metrics_are_one_valid_exposition_of_every_part(client: TestClient, chair: dict[str, Any]) -> None:
    trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
    wait_for_trip(client, trip_id, {"running"})
    time.sleep(0.3)
    client.post(f"/trips/{trip_id}/cancel", headers=CAREGIVER)
    wait_for_trip(client, trip_id, {"cancelled"})
    answer = client.get("/metrics", headers=VIEWER)
    assert answer.status_code == 200
    assert answer.headers["content-type"].startswith("text/plain; version=0.0.4")
    text = answer.text
    families = {family.name: family for family in text_string_to_metric_families(text)}
    # The control plane's, the alert monitor's, the event hub's and the webhook deliverer's, and the process's.
    for name in ("wheelchair_nav_ticks", "wheelchair_nav_tick_lateness_seconds", "wheelchair_nav_alerts_open",
                 "wheelchair_nav_event_streams", "wheelchair_nav_webhook_deliveries", "process_cpu_seconds"):
        assert name in families, name
    assert families["wheelchair_nav_tick_lateness_seconds"].type == "histogram"
    assert families["wheelchair_nav_ticks"].type == "counter"
    assert sample(text, "wheelchair_nav_trips_finished_total", status="cancelled") == 1
    assert sample(text, "wheelchair_nav_trips_started_total") == 1
    ticks = sample(text, "wheelchair_nav_ticks_total")
    assert ticks > 0 and sample(text, "wheelchair_nav_tick_lateness_seconds_count") == ticks
    assert sample(text, "wheelchair_nav_tick_lateness_seconds_bucket", le="+Inf") == ticks
    assert sample(text, "wheelchair_nav_active_trips") == 0
    assert sample(text, "wheelchair_nav_alerts_open", severity="critical", state="open") == 0
    assert sample(text, "wheelchair_nav_webhook_deliveries_total", outcome="failed") == 0
    assert sample(text, "process_cpu_seconds_total") > 0
    assert not any(found.name.endswith("_created") for found in samples(text))


def test_each_control_plane_counts_in_a_registry_of_its_own() -> None:
    first, second = ControlPlaneMetrics(), ControlPlaneMetrics()
    assert first.observe_tick(0.08, 0.05) and not first.observe_tick(0.001, 0.05)
    first.trip_finished("succeeded")
    assert first.value("wheelchair_nav_ticks_total") == 2 and first.value("wheelchair_nav_ticks_late_total") == 1
    assert first.value("wheelchair_nav_tick_lateness_max_seconds") == 0.08
    assert first.value("wheelchair_nav_trips_finished_total", {"status": "succeeded"}) == 1
    assert second.value("wheelchair_nav_ticks_total") == 0
    text = first.prometheus_text()
    assert sample(text, "wheelchair_nav_tick_lateness_seconds_bucket", le="0.075") == 1  # 0.001 only
    assert sample(text, "wheelchair_nav_tick_lateness_seconds_bucket", le="0.1") == 2
