"""A chair whose driver turns unhealthy mid-trip: the trip fails, the chair goes offline until healthy."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from service.app import create_app
from service.control.drivers.base import DriverHealth
from service.control.drivers.sim import SimulatedChair
from service.planning import ChairSize

from .conftest import CAREGIVER, CHAIR_PROFILE, VIEWER, corridor_plan, make_settings, navigate, wait_for_trip


class FlakyChair(SimulatedChair):
    healthy = True

    async def health(self) -> DriverHealth:
        return DriverHealth(ok=self.healthy, detail="ok" if self.healthy else "motor controller not answering")


def test_unhealthy_driver_fails_the_trip_and_takes_the_chair_offline(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "db.sqlite", health_check_s=0.05)
    with TestClient(create_app(settings)) as client:
        plan_id = client.post("/floorplans", json=corridor_plan(), headers=CAREGIVER).json()["id"]
        body: dict[str, Any] = {
            "name": "flaky",
            "floorplan_id": plan_id,
            "pose": {"x": 0.0, "y": 0.0, "theta": 0.0},
        }
        chair = client.post("/chairs", json=body, headers=CAREGIVER).json()
        driver = FlakyChair(ChairSize(**CHAIR_PROFILE).geometry(), (0.0, 0.0, 0.0), time_scale=settings.time_scale)
        client.app.state.control_plane.drivers.register(chair["id"], driver)  # type: ignore[attr-defined]

        trip_id = navigate(client, chair["id"], destination="Dining room")["trip_id"]
        wait_for_trip(client, trip_id, {"running"})
        driver.healthy = False
        trip = wait_for_trip(client, trip_id, {"failed", "succeeded", "cancelled"})
        assert trip["status"] == "failed"
        assert trip["reason"] == "chair driver not healthy: motor controller not answering"
        offline = client.get(f"/chairs/{chair['id']}", headers=VIEWER).json()
        assert offline["status"] == "offline" and offline["pose"] == trip["pose"]
        assert driver.wheel_speeds == (0.0, 0.0)

        assert (
            client.post("/navigate", json={"chair_id": chair["id"], "x": 1.0, "y": 1.0}, headers=CAREGIVER).status_code
            == 409
        )
        refused = client.post(f"/chairs/{chair['id']}/release", headers=CAREGIVER)
        assert refused.status_code == 409 and "not healthy" in refused.json()["detail"]
        driver.healthy = True
        assert client.post(f"/chairs/{chair['id']}/release", headers=CAREGIVER).json()["status"] == "idle"
