"""A bounded schemathesis run against the real server and its own OpenAPI description.

Every operation is fed generated requests — valid and invalid, boundary values, odd Unicode — with a
caregiver key, and each response is checked: never a 5xx, a status code the description lists, a body that
matches the documented schema, and the content type it declares. The server is the real process
(``wheelchair-nav serve`` on a free loopback port) on its own SQLite file, seeded with a plan, chairs, a trip
and a routine so that ids in paths can hit something; at the end it must still be healthy and its stored
data readable. The run is bounded twice: CASES requests in all, shared evenly by the operations and the two
generation modes (37 operations: 37 × 2 modes × 4 = 296 of the default 300), and BUDGET_S seconds of wall-clock
time — past it, each operation and mode not yet tried still gets its first request, the rest are left out
(and said so in a warning). The seed is fixed so a failure reproduces. A failure class found here gets its
own regression test (``test_hardening.py``).
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis.errors import Unsatisfiable
from schemathesis.generation import GenerationMode
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from tests.service.conftest import CAREGIVER, CAREGIVER_KEY, CHAIR_PROFILE, VIEWER_KEY, corridor_plan
from tests.service.live_server import LiveServer

pytestmark = pytest.mark.live

#: Generated requests in all (each operation gets CASES // (2 × operations) per generation mode, at least one).
CASES = int(os.environ.get("WHEELCHAIR_NAV_FUZZ_CASES", "300"))
#: Wall-clock seconds the run may take; past it, only each operation and mode's first request is still sent.
BUDGET_S = float(os.environ.get("WHEELCHAIR_NAV_FUZZ_BUDGET_S", "60"))
MODES = (GenerationMode.POSITIVE, GenerationMode.NEGATIVE)


def _not_server_error(ctx: object, response: object, case: object) -> bool | None:
    status = response.status_code  # type: ignore[attr-defined]
    if status >= 500:
        raise AssertionError(f"server error {status}: {response.text[:300]}")  # type: ignore[attr-defined]
    return None


CHECKS = [_not_server_error, status_code_conformance, response_schema_conformance, content_type_conformance]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    tmp = tmp_path_factory.mktemp("fuzz")
    live = LiveServer(tmp / "fuzz.db", {
        "WHEELCHAIR_NAV_API_KEYS": f"caregiver:{CAREGIVER_KEY},viewer:{VIEWER_KEY}",
        "WHEELCHAIR_NAV_TIME_SCALE": "20",
        "WHEELCHAIR_NAV_PREFLIGHT_PROCESSES": "1",
    }, tmp / "server.log").start()
    try:
        with httpx.Client(base_url=live.url, headers=CAREGIVER, timeout=30.0) as http:
            plan = http.post("/floorplans", json=corridor_plan("Fuzz corridor")).raise_for_status().json()
            for k, (x, y) in enumerate([(0.0, 0.0), (6.0, 0.0), (0.0, 1.6)]):
                http.post("/chairs", json={"name": f"fuzz-{k}", "floorplan_id": plan["id"], "profile": CHAIR_PROFILE,
                                           "pose": {"x": x, "y": y, "theta": 0.0}}).raise_for_status()
            http.post("/navigate", json={"chair_id": 3, "x": 2.0, "y": 1.6}).raise_for_status()
            http.post("/routines", json={"chair_id": 1, "destination": "Dining room",
                                         "schedule": {"times": ["12:00"]}}).raise_for_status()
        yield live
    finally:
        live.terminate()


def test_no_operation_fails_its_own_description(server: LiveServer) -> None:
    # Driven by hand rather than by schemathesis' pytest plugin, which does not load under this pytest.
    schema = schemathesis.openapi.from_url(f"{server.url}/openapi.json")
    # GET /events is a stream that never ends by itself (one valid case would hang the run); its parameters'
    # refusals are tested in test_events_live.
    operations = [op for op in (result.ok() for result in schema.get_all_operations()) if op.path != "/events"]
    assert len(operations) >= 25
    per_mode = max(1, CASES // (len(MODES) * len(operations)))
    deadline = time.monotonic() + BUDGET_S
    failures: dict[str, str] = {}
    sent = left_out = 0
    for operation in operations:
        # Valid requests, and invalid ones (wrong types, out-of-range values, missing fields): both must
        # be answered as documented.
        for mode in MODES:
            tried = 0

            @seed(2026)
            @settings(max_examples=per_mode, deadline=None, derandomize=True, database=None,
                      phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
            @given(case=operation.as_strategy(generation_mode=mode))
            def exercise(case: schemathesis.Case) -> None:
                nonlocal tried, sent, left_out
                if tried and time.monotonic() > deadline:
                    left_out += 1  # over budget: this operation and mode had its first request
                    return
                tried += 1
                sent += 1
                response = case.call(base_url=server.url, headers=dict(CAREGIVER), timeout=30)
                case.validate_response(response, checks=CHECKS)

            try:
                exercise()
            except Unsatisfiable:
                # Nothing to get wrong in this operation's request (no parameters, no body): fine.
                assert mode is GenerationMode.NEGATIVE, operation.label
            except (Exception, BaseExceptionGroup) as error:  # one failure must not hide the others'
                failures[f"{operation.label} ({mode.value})"] = f"{type(error).__name__}: {_describe(error)[:2000]}"
    if left_out:
        warnings.warn(f"fuzz run over its {BUDGET_S:g} s budget: {sent} requests sent, {left_out} left out",
                      stacklevel=1)
    assert sent <= CASES + len(MODES) * len(operations), sent  # bounded (the first of each always goes)
    assert not failures, "\n\n".join(f"{label}\n{text}" for label, text in failures.items())


def _describe(error: BaseException) -> str:
    if isinstance(error, BaseExceptionGroup):
        return "; ".join(_describe(inner) for inner in error.exceptions) + f" — {error.message}"
    return str(error)


def test_the_server_survived_the_fuzzing(server: LiveServer, tmp_path: Path) -> None:
    with httpx.Client(base_url=server.url, headers=CAREGIVER, timeout=10.0) as http:
        assert http.get("/healthz").status_code == 200
        assert http.get("/readyz").status_code == 200
        for path in ("/floorplans", "/chairs", "/trips", "/routines", "/agenda"):
            assert http.get(path).status_code == 200, path
