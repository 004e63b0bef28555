"""``python -m service.demo`` (what ``make run`` calls): a working service on the embedded defaults.

SQLite under ./var/, the care-home floor plan and two simulated chairs loaded when absent, and — when
WHEELCHAIR_NAV_API_KEYS is unset — a fresh caregiver key and viewer key printed to the terminal (printed
for the person starting the demo, never logged).
"""

from __future__ import annotations

import json
import secrets

from pydantic import SecretStr

from floorplans import FloorPlan, load_plan
from service.chairs.schemas import ChairCreate, Pose
from service.chairs.service import create_chair
from service.cli import load_settings_or_exit, serve
from service.db import make_engine, make_session_factory, unit_of_work, upgrade_database
from service.floorplans.service import create_plan, find_plan_by_name
from service.settings import Settings

DEMO_PLAN = "care_home"
DEMO_CHAIRS = ("chair-1", "chair-2")


def demo_chair_poses(plan: FloorPlan) -> list[Pose]:
    """Park the demo chairs on the plan's first destinations (those are clear of obstacles by validation)."""
    spots = plan.destinations[: len(DEMO_CHAIRS)]
    while len(spots) < len(DEMO_CHAIRS):
        spots.append(plan.destinations[0])
    return [Pose(x=spot.x, y=spot.y, theta=0.0) for spot in spots]


def demo_destination(plan: FloorPlan) -> str:
    """Where the printed example sends chair 1: the lounge when the plan has one."""
    names = plan.destination_names
    return next((name for name in names if name.casefold() == "lounge"), names[-1])


def preload(settings: Settings) -> tuple[int, list[int]]:
    """Store the care-home plan and the two demo chairs unless they exist; returns (plan id, chair ids)."""
    from sqlalchemy import select

    from service.chairs.models import ChairRecord

    engine = make_engine(settings)
    try:
        upgrade_database(engine)
        with unit_of_work(make_session_factory(engine)) as session:
            plan = load_plan(DEMO_PLAN)
            record = find_plan_by_name(session, plan.name) or create_plan(session, plan)
            chair_ids = []
            for name, pose in zip(DEMO_CHAIRS, demo_chair_poses(plan), strict=True):
                chair = session.scalar(select(ChairRecord).where(ChairRecord.name == name))
                if chair is None:
                    chair = create_chair(session, ChairCreate(name=name, floorplan_id=record.id, pose=pose))
                chair_ids.append(chair.id)
            return record.id, chair_ids
    finally:
        engine.dispose()


def main() -> None:
    settings = load_settings_or_exit()
    generated: dict[str, str] = {}
    if not settings.parsed_api_keys:
        generated = {"caregiver": secrets.token_urlsafe(24), "viewer": secrets.token_urlsafe(24)}
        settings = Settings(api_keys=SecretStr(",".join(f"{role}:{key}" for role, key in generated.items())))
    plan_id, chair_ids = preload(settings)
    plan_destination = demo_destination(load_plan(DEMO_PLAN))
    host = "localhost" if settings.host in ("127.0.0.1", "0.0.0.0") else settings.host
    url = f"http://{host}:{settings.port}"
    caregiver = generated.get("caregiver", "<your caregiver key>")
    print(
        "\n".join(
            [
                "",
                f"wheelchair-nav demo at {url}   (API docs: {url}/docs)",
                f"  database  {settings.database_url}",
                f"  floor plan id {plan_id} ({DEMO_PLAN}); simulated chairs {', '.join(map(str, chair_ids))}",
                f"  time scale {settings.time_scale:g}×, {settings.control_hz:g} Hz control",
                *(
                    [f"  caregiver key  {generated['caregiver']}", f"  viewer key     {generated['viewer']}"]
                    if generated
                    else ["  keys           from WHEELCHAIR_NAV_API_KEYS"]
                ),
                "",
                "try:",
                f'  curl -H "Authorization: Bearer {caregiver}" {url}/floorplans/{plan_id}/destinations',
                f'  curl -H "Authorization: Bearer {caregiver}" -H "Content-Type: application/json" \\',
                "       -d '"
                + json.dumps({"chair_id": chair_ids[0], "destination": plan_destination})
                + f"' {url}/navigate",
                f'  curl -H "Authorization: Bearer {caregiver}" {url}/trips/1',
                "",
            ]
        ),
        flush=True,
    )
    serve(settings)


if __name__ == "__main__":
    main()
