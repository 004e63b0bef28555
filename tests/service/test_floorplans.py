"""Floor plans over REST: CRUD, validation 422s that name the field, 409s, and no corrupted state."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from fastapi.testclient import TestClient

from .conftest import CAREGIVER, VIEWER, corridor_plan


def _locs(response: Any) -> list[list[Any]]:
    return [detail["loc"] for detail in response.json()["detail"]]


def test_create_read_list_replace_delete(client: TestClient) -> None:
    created = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
    assert created.status_code == 201
    plan = created.json()
    assert plan["id"] >= 1 and plan["name"] == "Test corridor" and plan["units"] == "m"
    assert [d["name"] for d in plan["destinations"]] == ["Lounge", "Dining room", "Garden"]

    fetched = client.get(f"/floorplans/{plan['id']}", headers=VIEWER).json()
    assert fetched == plan
    listing = client.get("/floorplans", headers=VIEWER).json()
    assert [(p["id"], p["obstacle_count"], p["destinations"]) for p in listing] == [
        (plan["id"], len(plan["obstacles"]), ["Lounge", "Dining room", "Garden"])
    ]
    destinations = client.get(f"/floorplans/{plan['id']}/destinations", headers=VIEWER).json()
    assert destinations["destinations"][1] == {"name": "Dining room", "x": 6.0, "y": 0.0, "spots": None}

    changed = corridor_plan(destinations=[{"name": "Lounge", "x": 0.0, "y": 0.0}])
    replaced = client.put(f"/floorplans/{plan['id']}", json=changed, headers=CAREGIVER)
    assert replaced.status_code == 200, replaced.text
    assert [d["name"] for d in replaced.json()["destinations"]] == ["Lounge"]
    assert replaced.json()["created_at"] == plan["created_at"]

    assert client.delete(f"/floorplans/{plan['id']}", headers=CAREGIVER).status_code == 204
    assert client.get(f"/floorplans/{plan['id']}", headers=VIEWER).status_code == 404
    assert client.delete(f"/floorplans/{plan['id']}", headers=CAREGIVER).status_code == 404


def test_negative_radius_is_422_naming_the_field(client: TestClient) -> None:
    plan = corridor_plan()
    plan["obstacles"][1]["radius"] = -1.0
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422
    assert ["body", "obstacles", 1, "radius"] in _locs(response)


def test_non_finite_number_is_422(client: TestClient) -> None:
    text = json.dumps(corridor_plan()).replace('"x": 3.0', '"x": NaN', 1)
    response = client.post("/floorplans", content=text, headers={**CAREGIVER, "Content-Type": "application/json"})
    assert response.status_code == 422
    assert ["body", "obstacles", 0, "x"] in _locs(response)
    assert client.get("/floorplans", headers=VIEWER).json() == []


def test_duplicate_destination_names_are_422(client: TestClient) -> None:
    plan = corridor_plan(
        destinations=[{"name": "Lounge", "x": 0.0, "y": 0.0}, {"name": " lounge ", "x": 6.0, "y": 0.0}]
    )
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422
    detail = response.json()["detail"]
    assert detail[0]["loc"] == ["body", "destinations", 1, "name"]
    assert "duplicate" in detail[0]["msg"]


def test_destination_inside_an_obstacle_is_422(client: TestClient) -> None:
    plan = corridor_plan(destinations=[{"name": "Armchair", "x": 3.0, "y": 0.2}])
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "destinations", 0]


def test_spots_inside_an_obstacle_or_too_close_together_are_422_naming_each_spot(client: TestClient) -> None:
    plan = corridor_plan(
        destinations=[
            {"name": "Lounge", "x": 0.0, "y": 0.0, "spots": [{"x": 0.0, "y": 0.0}, {"x": 3.1, "y": 0.3}]},
            {
                "name": "Dining room",
                "x": 6.0,
                "y": 0.0,
                "spots": [{"x": 6.0, "y": 0.0, "theta": 0.0}, {"x": 6.0, "y": 0.8, "theta": 0.0}],
            },
        ]
    )
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422, response.text
    detail = {tuple(d["loc"]): d["msg"] for d in response.json()["detail"]}
    assert set(detail) == {("body", "destinations", 0, "spots", 1), ("body", "destinations", 1, "spots", 1)}
    assert (
        "spot 1 (3.1, 0.3) of 'Lounge' is inside obstacles[0] ('armchair')"
        in detail[("body", "destinations", 0, "spots", 1)]
    )
    # The plan's chair has r_w ≈ 0.547 m: two parked chairs need 1.09 m between the spots.
    assert (
        "spot 1 (6, 0.8) of 'Dining room' is 0.8 from spot 0 (6, 0) of 'Dining room'; two parked chairs of "
        "the plan's size need at least 2 r_w = 1.09"
    ) in detail[("body", "destinations", 1, "spots", 1)]
    assert client.get("/floorplans", headers=VIEWER).json() == []  # nothing stored
    plan["destinations"][0]["spots"][1] = {"x": 0.0, "y": 1.2}
    plan["destinations"][1]["spots"][1]["y"] = 1.2
    assert client.post("/floorplans", json=plan, headers=CAREGIVER).status_code == 201


def test_destination_too_close_for_the_plans_chair_is_422(client: TestClient) -> None:
    # Armchair radius 0.5 m + chair radius 0.55 m: 0.9 m from its centre is outside the disk, yet too close.
    plan = corridor_plan(destinations=[{"name": "By the armchair", "x": 3.0, "y": 1.1}])
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422
    detail = response.json()["detail"]
    assert detail[0]["loc"] == ["body", "destinations"]
    assert "By the armchair" in detail[0]["msg"]


def test_a_spot_no_chair_can_turn_onto_is_422_naming_it(client: TestClient) -> None:
    # Inside the garden fence: spot 1 faces north 0.7 m in front of the south fence's face, where a chair
    # that drives forwards and turns in place has no room to turn onto that heading (only reversing would do).
    def garden(theta: float) -> dict[str, Any]:
        return {"name": "Garden", "x": 12.0, "y": 0.0,
                "spots": [{"x": 12.0, "y": 0.8, "theta": 1.5708}, {"x": 12.0, "y": -1.2, "theta": theta}]}

    plan = corridor_plan(destinations=[{"name": "Lounge", "x": 0.0, "y": 0.0}, garden(1.5708)])
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422, response.text
    (detail,) = response.json()["detail"]
    assert detail["loc"] == ["body", "destinations", 1, "spots", 1]
    assert "spot 1 (12, -1.2) of 'Garden'" in detail["msg"] and "cannot come in and end on it" in detail["msg"]
    assert client.get("/floorplans", headers=VIEWER).json() == []
    # Facing the fence it is parked on straight in.
    facing_the_fence = corridor_plan(destinations=[{"name": "Lounge", "x": 0.0, "y": 0.0}, garden(-1.5708)])
    assert client.post("/floorplans", json=facing_the_fence, headers=CAREGIVER).status_code == 201


def test_destination_too_close_for_a_registered_chair_is_422(
    client: TestClient, plan_id: int, make_chair: Callable[..., dict[str, Any]]
) -> None:
    big = {"wheelbase": 0.8, "wheel_radius": 0.2, "eta": 0.5, "max_wheel_speed": 4.0}  # r_w ≈ 0.81 m
    make_chair(profile=big)
    # 1.2 m from the armchair's centre: fine for the plan's 0.55 m chair, not for the registered 0.81 m one.
    plan = corridor_plan(destinations=[{"name": "Lounge", "x": 0.0, "y": 0.0}, {"name": "Nook", "x": 3.0, "y": 1.4}])
    small_only = corridor_plan("fresh", destinations=plan["destinations"])
    assert client.post("/floorplans", json=small_only, headers=CAREGIVER).status_code == 201
    response = client.put(f"/floorplans/{plan_id}", json=plan, headers=CAREGIVER)
    assert response.status_code == 422, response.text
    assert "Nook" in response.json()["detail"][0]["msg"]
    assert client.get(f"/floorplans/{plan_id}", headers=VIEWER).json()["destinations"][1]["name"] == "Dining room"


def test_replacing_a_plan_may_not_put_an_obstacle_on_a_chair(
    client: TestClient, plan_id: int, make_chair: Callable[..., dict[str, Any]]
) -> None:
    make_chair(x=0.0, y=0.0)
    plan = corridor_plan()
    plan["obstacles"].append({"x": 0.0, "y": 0.7, "radius": 0.3})
    plan["destinations"][0] = {"name": "Lounge", "x": 0.0, "y": -2.0}
    response = client.put(f"/floorplans/{plan_id}", json=plan, headers=CAREGIVER)
    assert response.status_code == 422
    assert response.json()["detail"][0]["loc"] == ["body", "obstacles"]


def test_unknown_field_and_wrong_types_are_422(client: TestClient) -> None:
    plan = corridor_plan()
    plan["obstacle"] = []
    plan["units"] = "feet"
    response = client.post("/floorplans", json=plan, headers=CAREGIVER)
    assert response.status_code == 422
    assert {("body", "obstacle"), ("body", "units")} <= {tuple(loc) for loc in _locs(response)}
    assert (
        client.post(
            "/floorplans", content=b"not json", headers={**CAREGIVER, "Content-Type": "application/json"}
        ).status_code
        == 422
    )


def test_duplicate_plan_name_is_409(client: TestClient, plan_id: int) -> None:
    response = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER)
    assert response.status_code == 409
    other = client.post("/floorplans", json=corridor_plan("Other"), headers=CAREGIVER).json()
    assert client.put(f"/floorplans/{other['id']}", json=corridor_plan(), headers=CAREGIVER).status_code == 409


def test_delete_while_a_chair_uses_the_plan_is_409(
    client: TestClient, plan_id: int, make_chair: Callable[..., dict[str, Any]]
) -> None:
    make_chair()
    response = client.delete(f"/floorplans/{plan_id}", headers=CAREGIVER)
    assert response.status_code == 409
    assert "chair" in response.json()["detail"]
    assert client.get(f"/floorplans/{plan_id}", headers=VIEWER).status_code == 200


def test_unknown_plan_is_404(client: TestClient) -> None:
    assert client.get("/floorplans/99", headers=VIEWER).status_code == 404
    assert client.put("/floorplans/99", json=corridor_plan(), headers=CAREGIVER).status_code == 404
    assert client.get("/floorplans/abc", headers=VIEWER).status_code == 422


def test_openapi_describes_every_field(client: TestClient) -> None:
    schema = client.get("/openapi.json").json()
    undescribed = []
    for name, component in schema["components"]["schemas"].items():
        if name in {"HTTPValidationError", "ValidationError"}:
            continue
        for field, spec in component.get("properties", {}).items():
            if "description" not in spec:
                undescribed.append(f"{name}.{field}")
    assert undescribed == []


def _routine(client: TestClient, chair_id: int, destination: str, **fields: Any) -> dict[str, Any]:
    response = client.post("/routines", json={"chair_id": chair_id, "destination": destination,
                                              "schedule": {"times": ["12:00"]}, **fields}, headers=CAREGIVER)
    assert response.status_code == 201, response.text
    return response.json()


def _without(name: str, **renamed: str) -> dict[str, Any]:
    """The corridor plan without destination ``name``, others renamed as given (old name → new name)."""
    plan = corridor_plan()
    plan["destinations"] = [{**d, "name": renamed.get(d["name"], d["name"])} for d in plan["destinations"]
                            if d["name"] != name]
    return plan


def test_a_destination_that_enabled_routines_go_to_may_not_be_removed_or_renamed(
    client: TestClient, plan_id: int, make_chair: Callable[..., dict[str, Any]]
) -> None:
    chair = make_chair()
    lunch = _routine(client, chair["id"], "Dining room", label="Lunch")
    before = client.get(f"/floorplans/{plan_id}", headers=VIEWER).json()

    removed = client.put(f"/floorplans/{plan_id}", json=_without("Dining room"), headers=CAREGIVER)
    assert removed.status_code == 409, removed.text
    message = removed.json()["detail"]
    assert "'Dining room'" in message and f"routine {lunch['id']} 'Lunch' of chair {chair['id']}" in message
    renamed = corridor_plan()
    renamed["destinations"][1]["name"] = "Dining hall"
    response = client.put(f"/floorplans/{plan_id}", json=renamed, headers=CAREGIVER)
    assert response.status_code == 409 and f"routine {lunch['id']}" in response.json()["detail"]
    assert client.get(f"/floorplans/{plan_id}", headers=VIEWER).json() == before  # nothing stored

    # Another destination may go, and the routine's may change its case or its place (trips find it so).
    assert client.put(f"/floorplans/{plan_id}", json=_without("Garden"), headers=CAREGIVER).status_code == 200
    moved = _without("Garden")
    moved["destinations"][1] = {"name": "DINING ROOM", "x": 6.0, "y": -1.0}
    assert client.put(f"/floorplans/{plan_id}", json=moved, headers=CAREGIVER).status_code == 200

    # Once the routine is disabled (or deleted), its destination may go.
    assert client.patch(f"/routines/{lunch['id']}", json={"enabled": False}, headers=CAREGIVER).status_code == 200
    response = client.put(f"/floorplans/{plan_id}", json=_without("Dining room"), headers=CAREGIVER)
    assert response.status_code == 200, response.text


def test_a_deleted_routine_does_not_hold_its_destination(
    client: TestClient, plan_id: int, make_chair: Callable[..., dict[str, Any]]
) -> None:
    chair = make_chair()
    routine = _routine(client, chair["id"], "Dining room")
    assert client.delete(f"/routines/{routine['id']}", headers=CAREGIVER).status_code == 204
    response = client.put(f"/floorplans/{plan_id}", json=_without("Dining room"), headers=CAREGIVER)
    assert response.status_code == 200, response.text
