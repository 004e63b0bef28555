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
    created_at: dt.datetime = Field(description="when the plan was first stored (UTC, ISO 8601)")
    updated_at: dt.datetime = Field(description="when the plan was last replaced (UTC, ISO 8601)")


class FloorPlanSummary(BaseModel):
    """One line of the floor-plan list."""

    id: int = Field(description="floor plan id")
    name: str = Field(description="the plan's name")
    units: str = Field(description="'m' (metres) or 'paper' (the paper's unitless numbers)")
    obstacle_count: int = Field(description="number of disk obstacles")
    destinations: list[str] = Field(description="destination names, in plan order")
    updated_at: dt.datetime = Field(description="when the plan was last replaced (UTC)")


class DestinationList(BaseModel):
    floorplan_id: int = Field(description="floor plan id")
    destinations: list[Destination] = Field(description="named target points (x, y in the plan's units)")
