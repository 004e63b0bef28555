"""Regression tests for the hardening cases: bounded inputs, clear 4xx answers, nothing stored that should not be.

Each case here once crashed, exhausted or confused the service (a 500, a process growing to 11 GB, a 5 MB
echo, a trip routed 41 m out of the building); each must now be a 4xx naming the field, and leave the
stored data as it was.
"""

from __future__ import annotations

import json
import math
import unicodedata
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from floorplans import limits
from tests.service.conftest import CAREGIVER, CHAIR_PROFILE, corridor_plan, run_sql

HUGE_ID = 2**63  # one past SQLite's and PostgreSQL's BIGINT


def _locations(response: Any) -> list[list[Any]]:
    return [entry["loc"] for entry in response.json()["detail"]]


@pytest.mark.parametrize("method, path", [
    ("GET", f"/trips/{HUGE_ID}"),
    ("GET", f"/chairs/{HUGE_ID}"),
    ("POST", f"/chairs/{HUGE_ID}/stop"),
    ("POST", f"/chairs/{HUGE_ID}/release"),
    ("GET", f"/floorplans/{HUGE_ID}"),
    ("GET", f"/floorplans/{HUGE_ID}/live"),
    ("GET", f"/trips/{HUGE_ID}/telemetry"),
    ("GET", f"/trips/{HUGE_ID}/report.svg"),
    ("GET", f"/trips?chair_id={HUGE_ID}"),
    ("GET", f"/trips?offset={HUGE_ID}"),
])
def test_ids_beyond_bigint_are_refused_not_overflowed(client: TestClient, method: str, path: str) -> None:
    response = client.request(method, path, headers=CAREGIVER)
    assert response.status_code in (404, 422), response.text
    if response.status_code == 422:
        assert any(loc[0] in ("path", "query") for loc in _locations(response))


def test_navigate_with_a_huge_chair_id_is_422(client: TestClient, chair: dict[str, Any]) -> None:
    response = client.post("/navigate", json={"chair_id": HUGE_ID, "destination": "Lounge"}, headers=CAREGIVER)
    assert response.status_code == 422
    assert ["body", "chair_id"] in _locations(response)


@pytest.mark.parametrize("target, field", [
    ({"x": 1e308, "y": 1e308}, "x"),
    ({"x": -5.0, "y": -3.0}, "x"),
    ({"x": 3.0, "y": 50.0}, "y"),
    ({"x": 50.0, "y": 50.0}, "x"),
])
def test_targets_off_the_floor_are_refused(client: TestClient, chair: dict[str, Any], target: dict[str, float],
                                           field: str) -> None:
    response = client.post("/navigate", json={"chair_id": chair["id"], **target}, headers=CAREGIVER)
    assert response.status_code == 422, response.text
    assert ["body", field] in _locations(response)
    # Nothing was queued: the chair is still idle and has no trip.
    assert client.get(f"/chairs/{chair['id']}", headers=CAREGIVER).json()["current_trip_id"] is None
    assert client.get("/trips", headers=CAREGIVER).json()["total"] == 0


def test_a_huge_destination_string_is_refused_and_not_echoed(client: TestClient, chair: dict[str, Any]) -> None:
    name = "x" * 5_000_000
    response = client.post("/navigate", json={"chair_id": chair["id"], "destination": name}, headers=CAREGIVER)
    assert response.status_code in (413, 422)
    assert len(response.content) < 10_000


def test_a_long_destination_is_refused_with_an_excerpt(client: TestClient, chair: dict[str, Any]) -> None:
    name = "y" * 50_000
    response = client.post("/navigate", json={"chair_id": chair["id"], "destination": name}, headers=CAREGIVER)
    assert response.status_code == 422
    assert ["body", "destination"] in _locations(response)
    assert len(response.content) < 2_000


@pytest.mark.parametrize("text", ["\ud800", "bad\x00name", "esc\x1b[31m", "line\nbreak"])
def test_control_characters_and_lone_surrogates_are_refused(client: TestClient, plan_id: int, text: str) -> None:
    body = json.dumps({"name": text, "floorplan_id": plan_id, "pose": {"x": 0.0, "y": 0.0}})
    response = client.post("/chairs", content=body, headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422, response.text
    assert ["body", "name"] in _locations(response)
    assert client.get("/chairs", headers=CAREGIVER).json() == []
    # A floor plan's destination name is held to the same rule.
    plan = corridor_plan("Another")
    plan["destinations"][0]["name"] = text
    response = client.post("/floorplans", content=json.dumps(plan),
                           headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422
    assert any(loc[:3] == ["body", "destinations", 0] for loc in _locations(response))


def test_nfc_and_nfd_spellings_are_one_destination(client: TestClient) -> None:
    plan = corridor_plan("Café floor")
    plan["destinations"][0]["name"] = "caf\u00e9"  # NFC: é precomposed
    plan["destinations"][1]["name"] = "cafe\u0301"  # NFD: e + combining acute
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422
    assert "duplicate destination name" in response.text
    plan["destinations"][1]["name"] = "Dining room"
    stored = client.post("/floorplans", json=plan, headers=CAREGIVER).json()
    assert stored["destinations"][0]["name"] == "caf\u00e9"


@pytest.mark.parametrize("change, field", [
    (lambda p: p["obstacles"][0].update(radius=1e-300), ["obstacles", 0, "radius"]),
    (lambda p: p["obstacles"][0].update(x=1e308), ["obstacles", 0, "x"]),
    (lambda p: p["chair"].update(max_wheel_speed=1e300), ["chair", "max_wheel_speed"]),
    (lambda p: p["obstacles"][0].update(label="z" * 50_000), ["obstacles", 0, "label"]),
    (lambda p: p.update(obstacles=[{"x": 5.0, "y": 5.0 + k * 1e-3, "radius": 0.1}
                                   for k in range(limits.MAX_OBSTACLES + 1)]), ["obstacles"]),
    (lambda p: p["destinations"].append({"name": "far", "x": 600.0, "y": 0.0}), []),
])
def test_absurd_floor_plans_are_refused(client: TestClient, change: Any, field: list[Any]) -> None:
    plan = corridor_plan("Absurd")
    change(plan)
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422, response.text[:300]
    assert any(loc[1:1 + len(field)] == field for loc in _locations(response)), _locations(response)
    assert client.get("/floorplans", headers=CAREGIVER).json() == []


def test_a_body_over_the_limit_is_413_before_it_is_read(client: TestClient, app: Any) -> None:
    limit = app.state.settings.max_body_bytes
    response = client.post("/floorplans", content=b"{" + b" " * limit + b"}",
                           headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 413


def test_an_emergency_stop_with_a_huge_body_still_stops(client: TestClient, app: Any,
                                                        chair: dict[str, Any]) -> None:
    limit = app.state.settings.max_body_bytes
    response = client.post(f"/chairs/{chair['id']}/stop", content=b"x" * (limit + 10),
                           headers={**CAREGIVER, "Content-Type": "text/plain"})
    assert response.status_code == 200
    assert response.json()["status"] == "stopped"


def test_a_body_that_is_not_utf8_is_422_naming_the_body(client: TestClient, chair: dict[str, Any]) -> None:
    response = client.post("/navigate", content=b'{"chair_id": 1, "destination": "\xff\xfe"}',
                           headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422
    assert ["body"] in _locations(response) or any(loc[0] == "body" for loc in _locations(response))


@pytest.mark.parametrize("query", ["from=0", "to=0.5", "from=yesterday"])
def test_trip_time_filters_must_be_iso_8601(client: TestClient, query: str) -> None:
    response = client.get(f"/trips?{query}", headers=CAREGIVER)
    assert response.status_code == 422
    assert any(loc[0] == "query" for loc in _locations(response))


def test_chair_pose_off_the_floor_is_refused(client: TestClient, plan_id: int) -> None:
    body = {"name": "far", "floorplan_id": plan_id, "profile": CHAIR_PROFILE, "pose": {"x": 0.0, "y": 900.0}}
    response = client.post("/chairs", json=body, headers=CAREGIVER)
    assert response.status_code == 422
    assert ["body", "pose", "y"] in _locations(response)


def test_an_unreachable_destination_is_a_warning_on_the_plan(client: TestClient, plan_id: int) -> None:
    stored = client.get(f"/floorplans/{plan_id}", headers=CAREGIVER).json()
    assert len(stored["warnings"]) == 1
    assert "'Garden' cannot be reached" in stored["warnings"][0]
    listed = client.get("/floorplans", headers=CAREGIVER).json()
    assert listed[0]["warnings"] == stored["warnings"]


def test_every_status_a_route_answers_is_documented(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            codes = set(operation["responses"])
            if path != "/healthz":
                assert "401" in codes and "503" in codes, (method, path)
            if method != "get" and path != "/healthz":
                assert "403" in codes, (method, path)
            if "requestBody" in operation:
                assert {"413", "422"} <= codes, (method, path)


# ----- text is measured as stored: NFC first, then the length limit -----------------------------------------

#: One character that NFC writes as three (U+05E9 U+05BC U+05C1): 100 of them are 300 characters when stored.
WIDENS_IN_NFC = "\ufb2c"


@pytest.mark.parametrize("path, make_body, field, limit", [
    ("/chairs", lambda plan, text: {"name": text, "floorplan_id": plan, "pose": {"x": 0.0, "y": 1.6}},
     ["body", "name"], limits.MAX_NAME),
    ("/floorplans", lambda plan, text: corridor_plan(text), ["body", "name"], limits.MAX_LABEL),
    ("/routines", lambda plan, text: {"chair_id": 1, "destination": "Lounge", "schedule": {"times": ["12:00"]},
                                      "label": text}, ["body", "label"], limits.MAX_LABEL),
])
def test_a_length_limit_counts_the_normalised_text(client: TestClient, plan_id: int, chair: dict[str, Any],
                                                   path: str, make_body: Any, field: list[str], limit: int) -> None:
    # Once the limit was checked before NFC: 100 × U+FB2C passed as 100 characters and was stored as 300,
    # past the String(100) column (PostgreSQL: a DataError, a 500).
    text = WIDENS_IN_NFC * limit
    response = client.post(path, json=make_body(plan_id, text), headers=CAREGIVER)
    assert response.status_code == 422, response.text[:300]
    [problem] = [p for p in response.json()["detail"] if p["loc"] == field]
    assert problem["type"] == "string_too_long"
    assert f"at most {limit} characters" in problem["msg"] and f"{3 * limit} in Unicode NFC" in problem["msg"]
    assert len(response.content) < 2_000  # the value quoted as an excerpt, not whole
    # A third of the limit fits: it is stored normalised, at exactly the limit's length.
    fits = WIDENS_IN_NFC * (limit // 3)
    stored = client.post(path, json=make_body(plan_id, fits), headers=CAREGIVER)
    assert stored.status_code == 201, stored.text[:300]
    value = stored.json()[field[1]]
    assert value == unicodedata.normalize("NFC", fits) and len(value) == 3 * (limit // 3) <= limit


def test_a_name_far_past_the_limit_is_refused_before_it_is_scanned(client: TestClient, plan_id: int) -> None:
    # More than three times the limit cannot fit whatever NFC does: refused at once, with the limit.
    body = {"name": "\x00" * (3 * limits.MAX_NAME + 1), "floorplan_id": plan_id, "pose": {"x": 0.0, "y": 0.0}}
    response = client.post("/chairs", content=json.dumps(body),
                           headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422
    assert [(p["loc"], p["type"]) for p in response.json()["detail"]] == [(["body", "name"], "string_too_long")]


def test_the_database_refusing_a_value_or_a_row_is_a_4xx_not_a_500(settings: Any) -> None:
    # The inputs are bounded before the database sees them; should PostgreSQL still refuse something (a value
    # too long for its column, a name taken by a request at the same moment), the answer is a 4xx that says so.
    from sqlalchemy.exc import DataError, IntegrityError

    from service.app import create_app

    app = create_app(settings)

    def refuse_value() -> None:
        raise DataError("INSERT INTO chairs ...", {}, Exception("value too long for type character varying(100)"))

    def refuse_row() -> None:
        raise IntegrityError("INSERT INTO chairs ...", {}, Exception('duplicate key value violates "chairs_name_key"'))

    app.add_api_route("/test-value", refuse_value, methods=["POST"])
    app.add_api_route("/test-row", refuse_row, methods=["POST"])
    with TestClient(app, raise_server_exceptions=False) as test_client:
        value = test_client.post("/test-value", headers=CAREGIVER)
        row = test_client.post("/test-row", headers=CAREGIVER)
    assert value.status_code == 422
    assert value.json()["detail"][0]["loc"] == ["body"]
    assert "value too long for type character varying(100)" in value.json()["detail"][0]["msg"]
    assert row.status_code == 409 and "try again" in row.json()["detail"]


def test_a_navigate_destination_with_a_lone_surrogate_is_422_naming_it(client: TestClient,
                                                                      chair: dict[str, Any]) -> None:
    body = json.dumps({"chair_id": chair["id"], "destination": "Lounge\ud800"})  # written as a \ud800 escape
    response = client.post("/navigate", content=body, headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422, response.text
    [problem] = response.json()["detail"]
    assert problem["loc"] == ["body", "destination"]
    assert "lone surrogate U+D800" in problem["msg"]
    assert client.get(f"/chairs/{chair['id']}", headers=CAREGIVER).json()["current_trip_id"] is None


def test_the_body_limit_defaults_to_5_mb(monkeypatch: pytest.MonkeyPatch) -> None:
    from service.settings import Settings

    monkeypatch.delenv("WHEELCHAIR_NAV_MAX_BODY_BYTES", raising=False)
    assert Settings.model_fields["max_body_bytes"].default == 5_000_000
    assert Settings().max_body_bytes == 5_000_000


# ----- trip reports: a trip that cannot be drawn is a 4xx with the reason --------------------------------------


@pytest.fixture
def ended_trip(client: TestClient, chair: dict[str, Any]) -> int:
    trip = client.post("/navigate", json={"chair_id": chair["id"], "destination": "Dining room"},
                       headers=CAREGIVER).json()
    client.post(f"/trips/{trip['trip_id']}/cancel", headers=CAREGIVER)
    return trip["trip_id"]


@pytest.mark.parametrize("goal", [(1e308, 1e308), (math.inf, -math.inf), (5_000.0, 0.0)])
def test_a_report_of_a_trip_with_an_absurd_goal_is_422_with_the_reason(client: TestClient, settings: Any,
                                                                       ended_trip: int,
                                                                       goal: tuple[float, float]) -> None:
    # Trips stored before targets were checked may hold such a goal; the report once answered 500 ("cannot
    # convert float infinity to integer" for 1e308) or drew a figure of nothing (infinity).
    run_sql(settings, "UPDATE trips SET goal_x = :x, goal_y = :y WHERE id = :id",
            {"x": goal[0], "y": goal[1], "id": ended_trip})
    for image_format in ("svg", "png"):
        response = client.get(f"/trips/{ended_trip}/report.{image_format}", headers=CAREGIVER)
        assert response.status_code == 422, (image_format, response.status_code, response.text[:300])
        detail = response.json()["detail"]
        assert detail.startswith("this trip's report cannot be drawn: its goal") and "floor plan" in detail


def test_a_drawing_that_fails_is_422_with_the_reason(client: TestClient, settings: Any, ended_trip: int,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    # The goal check off: the renderer itself meets 1e308 and fails (matplotlib's limits overflow).
    from service.reports import views

    monkeypatch.setattr(views, "_drawable_problem", lambda goal, trace: None)
    run_sql(settings, "UPDATE trips SET goal_x = 1e308, goal_y = 1e308 WHERE id = :id", {"id": ended_trip})
    response = client.get(f"/trips/{ended_trip}/report.png", headers=CAREGIVER)
    assert response.status_code == 422, response.text[:300]
    assert response.json()["detail"].startswith("this trip's report cannot be drawn: OverflowError")


def test_a_drawing_past_its_budget_is_422_and_the_renderer_goes_on(client: TestClient, ended_trip: int,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from service.reports import views

    with monkeypatch.context() as patch:
        patch.setattr(views, "report_budget_s", lambda inputs: 0.001)
        response = client.get(f"/trips/{ended_trip}/report.svg", headers=CAREGIVER)
    assert response.status_code == 422, response.text[:300]
    assert "ran past its budget of 0.001 s for 12 obstacles, 4 walls and 0 samples" in response.json()["detail"]
    # The renderer was interrupted, not stuck: with its usual budget the same report is drawn.
    assert client.get(f"/trips/{ended_trip}/report.svg", headers=CAREGIVER).status_code == 200


def test_a_drawing_past_its_memory_budget_is_422_and_the_renderer_goes_on(client: TestClient, ended_trip: int,
                                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    from service.reports import views

    with monkeypatch.context() as patch:
        patch.setattr(views, "report_memory_bytes", lambda inputs: 1024 * 1024)  # a PNG's pixels alone are more
        response = client.get(f"/trips/{ended_trip}/report.png", headers=CAREGIVER)
    assert response.status_code == 422, response.text[:300]
    assert "drawing it ran past its memory budget of 1 MB for 12 obstacles" in response.json()["detail"]
    # The cap was the drawing's, not the renderer's: with the usual budget the same report is drawn.
    assert client.get(f"/trips/{ended_trip}/report.png", headers=CAREGIVER).status_code == 200


def test_a_busy_renderer_is_503_with_retry_after(client: TestClient, ended_trip: int,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from service.reports import views

    monkeypatch.setattr(views, "MAX_QUEUED_REPORTS", 0)
    response = client.get(f"/trips/{ended_trip}/report.svg", headers=CAREGIVER)
    assert response.status_code == 503
    assert response.headers["Retry-After"] == str(views.RENDER_RETRY_AFTER_S)
    assert "busy" in response.json()["detail"]


def test_the_report_budget_grows_with_what_is_drawn() -> None:
    from floorplans import load_plan
    from floorplans.planning import plan_gains, plan_scene
    from planner import ChairGeometry, Trace
    from service.reports.render import ReportInputs
    from service.reports.views import REPORT_BUDGET_S, REPORT_MEMORY_MB, report_budget_s, report_memory_bytes

    def inputs(plan: Any, samples: int) -> ReportInputs:
        trace = Trace(*(np.zeros(samples) for _ in range(8)), waypoint=np.zeros(samples, dtype=np.int64))
        return ReportInputs(1, "", trace, plan_scene(plan, plan_gains(plan)),
                            ChairGeometry(wheelbase=0.56, wheel_radius=0.17, eta=0.3, max_wheel_speed=5.0),
                            (0.0, 0.0), True, 1)

    care_home = load_plan("care_home")
    small, large = report_budget_s(inputs(care_home, 0)), report_budget_s(inputs(care_home, 5_000))
    assert REPORT_BUDGET_S < small < large < 2 * REPORT_BUDGET_S
    small, large = report_memory_bytes(inputs(care_home, 0)), report_memory_bytes(inputs(care_home, 5_000))
    assert REPORT_MEMORY_MB * 2**20 < small < large < 2 * REPORT_MEMORY_MB * 2**20


# ----- GET /floorplans: paginated, and listed without parsing every plan ----------------------------------------


def test_floorplans_are_listed_a_page_at_a_time_with_the_total(client: TestClient) -> None:
    ids = [client.post("/floorplans", json=corridor_plan(f"Floor {k}"), headers=CAREGIVER).json()["id"]
           for k in range(3)]
    everything = client.get("/floorplans", headers=CAREGIVER)
    assert [plan["id"] for plan in everything.json()] == ids  # a plain list, oldest first, as before
    assert everything.headers["X-Total-Count"] == "3"
    first = client.get("/floorplans?limit=2", headers=CAREGIVER)
    rest = client.get("/floorplans?limit=2&offset=2", headers=CAREGIVER)
    assert [plan["id"] for plan in first.json()] == ids[:2] and first.headers["X-Total-Count"] == "3"
    assert [plan["id"] for plan in rest.json()] == ids[2:] and rest.headers["X-Total-Count"] == "3"
    assert client.get("/floorplans?offset=3", headers=CAREGIVER).json() == []
    for query in ("limit=0", "limit=501", "offset=-1", f"offset={HUGE_ID}"):
        response = client.get(f"/floorplans?{query}", headers=CAREGIVER)
        assert response.status_code == 422, query
        assert any(loc[0] == "query" for loc in _locations(response))
    spec = client.get("/openapi.json").json()["paths"]["/floorplans"]["get"]
    assert {p["name"]: p["schema"].get("maximum") for p in spec["parameters"]}["limit"] == 500
    assert "X-Total-Count" in spec["responses"]["200"]["headers"]


def test_listing_floorplans_parses_only_plans_it_has_not_summarised(client: TestClient,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    # Once every GET /floorplans parsed every stored document (6-7 s after a 49 MB plan was stored).
    from service.floorplans import models

    ids = [client.post("/floorplans", json=corridor_plan(f"Parsed {k}"), headers=CAREGIVER).json()["id"]
           for k in range(3)]
    parsed: list[str] = []
    real = models._parsed

    def counting(document: str) -> Any:
        parsed.append(json.loads(document)["name"])
        return real(document)

    monkeypatch.setattr(models, "_parsed", counting)
    assert len(client.get("/floorplans", headers=CAREGIVER).json()) == 3
    assert sorted(parsed) == ["Parsed 0", "Parsed 1", "Parsed 2"]  # first listing: once each
    parsed.clear()
    assert len(client.get("/floorplans", headers=CAREGIVER).json()) == 3
    assert parsed == []  # summaries by (id, updated_at): no document read again
    replaced = client.put(f"/floorplans/{ids[1]}", json=corridor_plan("Parsed 1 again"), headers=CAREGIVER)
    assert replaced.status_code == 200
    parsed.clear()
    listed = client.get("/floorplans", headers=CAREGIVER).json()
    assert parsed == ["Parsed 1 again"]  # only the replaced plan, in its new version
    assert [plan["name"] for plan in listed] == ["Parsed 0", "Parsed 1 again", "Parsed 2"]
