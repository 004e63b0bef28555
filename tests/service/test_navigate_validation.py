"""POST /navigate judges the request before the chair's state: a target that can never be reached is 422
naming the field, also for a chair that is busy or stopped; a valid one to a chair not free is 409."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from .conftest import CAREGIVER, navigate, wait_for_trip

BAD_TARGETS = [
    ({"destination": "Moon"}, ["body", "destination"], "unknown destination 'Moon'"),
    ({"x": 40.0, "y": 0.0}, ["body", "x"], "outside floor plan"),
    ({"x": 3.0, "y": 0.2}, ["body", "x"], "cannot stand at the target"),  # inside the armchair
]


@pytest.mark.parametrize(("target", "loc", "words"), BAD_TARGETS)
def test_a_busy_chair_sent_where_it_cannot_go_is_told_the_target_is_wrong(
    client: TestClient, chair: dict[str, Any], target: dict[str, Any], loc: list[str], words: str
) -> None:
    trip = navigate(client, chair["id"], destination="Dining room")
    try:
        response = client.post("/navigate", json={"chair_id": chair["id"], **target}, headers=CAREGIVER)
        assert response.status_code == 422, response.text
        [problem] = response.json()["detail"]
        assert problem["loc"] == loc and words in problem["msg"], problem
        # A valid request is still refused while the chair is on its trip.
        busy = client.post("/navigate", json={"chair_id": chair["id"], "destination": "Lounge"}, headers=CAREGIVER)
        assert busy.status_code == 409 and "busy" in busy.json()["detail"]
    finally:
        client.post(f"/trips/{trip['trip_id']}/cancel", headers=CAREGIVER)
        wait_for_trip(client, trip["trip_id"], {"cancelled", "succeeded", "failed"})


@pytest.mark.parametrize(("target", "loc", "words"), BAD_TARGETS)
def test_a_stopped_chair_sent_where_it_cannot_go_is_told_the_target_is_wrong(
    client: TestClient, chair: dict[str, Any], target: dict[str, Any], loc: list[str], words: str
) -> None:
    assert client.post(f"/chairs/{chair['id']}/stop", headers=CAREGIVER).status_code == 200
    response = client.post("/navigate", json={"chair_id": chair["id"], **target}, headers=CAREGIVER)
    assert response.status_code == 422, response.text
    assert response.json()["detail"][0]["loc"] == loc
    stopped = client.post("/navigate", json={"chair_id": chair["id"], "destination": "Lounge"}, headers=CAREGIVER)
    assert stopped.status_code == 409 and "stopped" in stopped.json()["detail"]


def test_an_unknown_chair_is_still_404(client: TestClient, plan_id: int) -> None:
    response = client.post("/navigate", json={"chair_id": 99, "destination": "Moon"}, headers=CAREGIVER)
    assert response.status_code == 404
