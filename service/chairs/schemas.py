"""REST schemas of chairs."""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from floorplans import Chair as ChairProfile
from floorplans.limits import Angle, Coordinate, Id, Name
from service.chairs.models import ChairStatus

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)


class Pose(BaseModel):
    """Where a chair's centre point is and which way it faces."""

    model_config = _STRICT

    x: Coordinate = Field(description="x of the chair's centre point, metres (the floor plan's units)")
    y: Coordinate = Field(description="y of the chair's centre point, metres (the floor plan's units)")
    theta: Angle = Field(default=0.0, description="heading θ, radians from the +x axis, counter-clockwise")


class ChairCreate(BaseModel):
    """A chair to register; it starts `idle` at `pose` on floor plan `floorplan_id`."""

    model_config = _STRICT

    name: Name = Field(min_length=1, description="unique name, e.g. 'chair-1'")
    floorplan_id: Id = Field(description="id of the floor plan the chair drives on")
    pose: Pose = Field(description="where the chair stands now; must be clear of every obstacle")
    # The profile fields (wheelbase, wheel_radius, eta, max_wheel_speed) are the floor-plan format's own.
    profile: ChairProfile | None = Field(
        default=None,
        description="the chair's geometry and wheel-speed limit; omitted = the floor plan's chair",
    )
    driver: Literal["sim"] = Field(
        default="sim",
        description="how the service talks to the chair: 'sim' (simulated; bridged chairs later)",
    )


class ChairRead(BaseModel):
    id: int = Field(description="chair id")
    name: str = Field(description="unique name")
    floorplan_id: int = Field(description="floor plan the chair drives on")
    driver: str = Field(description="driver kind ('sim')")
    profile: ChairProfile = Field(description="geometry (metres) and wheel-speed limit (rad/s)")
    protective_radius: float = Field(
        description="r_w = sqrt((wheelbase/2)² + (eta + wheel_radius)²), metres: the disk kept off obstacles"
    )
    pose: Pose = Field(description="last known pose (updated while moving; the next trip starts here)")
    status: ChairStatus = Field(
        description="idle (may be sent), busy (on a trip), stopped (emergency stop or interrupted trip: "
        "needs "
        "POST /chairs/{id}/release), offline (driver unhealthy)"
    )
    status_reason: str | None = Field(description="why the chair is stopped or offline, else null")
    current_trip_id: int | None = Field(description="the queued or running trip, else null")
    created_at: dt.datetime = Field(description="registration time (UTC)")
    updated_at: dt.datetime = Field(description="last change of status or pose (UTC)")


class StopRequest(BaseModel):
    model_config = _STRICT

    reason: str | None = Field(
        default=None,
        max_length=500,
        description="why the chair is stopped, recorded on the chair and its trip",
    )
