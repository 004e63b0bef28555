"""REST schemas of floor plans: the plan format is ``floorplans.FloorPlan`` itself, plus bookkeeping."""

from __future__ import annotations

import datetime as dt

from pydantic import BaseModel, Field

from floorplans import Destination, FloorPlan

# The request body of POST/PUT is exactly the floor-plan JSON format; no second definition of it here.
FloorPlanWrite = FloorPlan


class FloorPlanRead(FloorPlan):
    """A stored floor plan: the plan document plus its id and timestamps."""

    id: int = Field(description="floor plan id, used by chairs (floorplan_id) and in URLs")
    warnings: list[str] = Field(
        default_factory=list,
        description="what is stored but will not work, e.g. a destination the plan's chair cannot reach (a "
        "routine to it is refused unless forced)",
    )
    created_at: dt.datetime = Field(description="when the plan was first stored (UTC, ISO 8601)")
    updated_at: dt.datetime = Field(description="when the plan was last replaced (UTC, ISO 8601)")


class FloorPlanSummary(BaseModel):
    """One line of the floor-plan list."""

    id: int = Field(description="floor plan id")
    name: str = Field(description="the plan's name")
    units: str = Field(description="'m' (metres) or 'paper' (the paper's unitless numbers)")
    obstacle_count: int = Field(description="number of disk obstacles")
    destinations: list[str] = Field(description="destination names, in plan order")
    warnings: list[str] = Field(description="as on GET /floorplans/{id}: destinations the plan's chair cannot reach")
    updated_at: dt.datetime = Field(description="when the plan was last replaced (UTC)")


class DestinationList(BaseModel):
    floorplan_id: int = Field(description="floor plan id")
    destinations: list[Destination] = Field(description="named target points (x, y in the plan's units)")


class SpotState(BaseModel):
    destination: str = Field(description="the destination the spot belongs to")
    index: int = Field(description="the spot's index in the destination's spots (0-based)")
    x: float = Field(description="x of the spot, metres")
    y: float = Field(description="y of the spot, metres")
    theta: float | None = Field(description="heading a chair turns to there, radians; null: none")
    state: str = Field(description="free; occupied (a chair stands on it); or claimed (a trip is on its way)")
    chair_id: int | None = Field(description="the chair standing on it or bound for it, else null")
    trip_id: int | None = Field(description="the trip that claimed it, else null")


class SpotList(BaseModel):
    floorplan_id: int = Field(description="floor plan id")
    spots: list[SpotState] = Field(description="every spot of every destination, in plan order")
