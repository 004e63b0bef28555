"""REST schemas of trips and telemetry."""

from __future__ import annotations

import datetime as dt

from pydantic import BaseModel, ConfigDict, Field, model_validator

from floorplans.limits import Angle, Coordinate, Id, Name
from service.chairs.schemas import Pose
from service.trips.models import TripSource, TripStatus

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)


class NavigateRequest(BaseModel):
    """Send a chair to a named destination of its floor plan, or to a point (x, y)."""

    model_config = _STRICT

    chair_id: Id = Field(description="the chair to drive; must be idle")
    destination: Name | None = Field(
        default=None,
        min_length=1,
        description="name of a destination on the chair's floor plan (case-insensitive)",
    )
    x: Coordinate | None = Field(
        default=None, description="target x, metres, inside the floor plan; give x and y instead of destination")
    y: Coordinate | None = Field(
        default=None, description="target y, metres, inside the floor plan; give x and y instead of destination")
    theta: Angle | None = Field(
        default=None,
        description="with x and y: the heading to turn to on arrival, radians (omitted: none); a destination's "
        "spot brings its own",
    )
    wait: bool = Field(
        default=False,
        description="when every spot of the destination is taken: queue for the next free one (first come "
        "first served, for up to TRAFFIC_WAIT_S) instead of answering 409",
    )

    @model_validator(mode="after")
    def _one_target(self) -> NavigateRequest:
        has_point = self.x is not None or self.y is not None
        if self.destination is not None and has_point:
            raise ValueError("give either destination or x and y, not both")
        if self.destination is None and not has_point:
            raise ValueError("give a destination name, or x and y")
        if has_point and (self.x is None or self.y is None):
            raise ValueError("x and y must be given together")
        if self.theta is not None and not has_point:
            raise ValueError("theta goes with x and y; a destination's spots carry their own headings")
        return self


class TripDestination(BaseModel):
    name: str | None = Field(description="destination name, or null when sent to a point")
    x: float = Field(description="target x of the chair's centre point, metres (the spot's, once it has one)")
    y: float = Field(description="target y of the chair's centre point, metres (the spot's, once it has one)")


class TripSpot(BaseModel):
    index: int = Field(description="which of the destination's spots (0-based, in the plan's order)")
    x: float = Field(description="x of the spot, metres")
    y: float = Field(description="y of the spot, metres")
    theta: float | None = Field(description="heading the chair turns to there, radians; null: none")


class NavigateAccepted(BaseModel):
    trip_id: int = Field(description="id of the new trip; follow it at GET /trips/{trip_id}")
    status: TripStatus = Field(description="'queued': the pre-flight simulation runs before the chair moves")
    chair_id: int = Field(description="the chair sent")
    destination: TripDestination = Field(description="where it is going")
    trip_url: str = Field(description="path of the trip resource")
    telemetry_url: str = Field(description="path of the trip's telemetry")


class PreflightSummary(BaseModel):
    status: str | None = Field(
        description="the planner's status of the pre-flight run: arrived, stalled, timeout or rejected "
        "(only arrived lets the chair move)"
    )
    time_s: float | None = Field(description="simulated trip duration, chair-clock seconds")
    path_length: float | None = Field(description="length of the simulated path, metres")
    min_clearance: float | None = Field(description="smallest gap between chair disk and any obstacle, metres")
    eta_s: float | None = Field(
        description="simulated duration with the floor's other chairs moving too (their waits included), "
        "chair-clock seconds"
    )


class TickStats(BaseModel):
    ticks: int = Field(description="control ticks run so far")
    late_ticks: int = Field(description="ticks that started later than one control period after their time")
    max_lateness_ms: float | None = Field(description="largest tick start delay, milliseconds")
    samples_shed: int = Field(
        default=0,
        description="telemetry samples not stored because the database fell behind (the trip went on; "
        "ticks = samples stored + samples shed)",
    )


class TripRead(BaseModel):
    id: int = Field(description="trip id")
    chair_id: int = Field(description="the chair driven")
    destination: TripDestination = Field(description="where the trip goes")
    status: TripStatus = Field(
        description="queued → running → succeeded | failed | cancelled; interrupted: service stopped mid-trip"
    )
    reason: str | None = Field(description="why the trip failed, was cancelled or interrupted; else null")
    progress: float = Field(ge=0, le=1, description="share of the trip done, 0–1")
    distance_remaining: float | None = Field(description="estimated path length still to go, metres")
    eta_s: float | None = Field(description="estimated wall-clock seconds to arrival")
    pose: Pose | None = Field(description="chair pose at the last telemetry batch (null before it moved)")
    start_pose: Pose | None = Field(description="pose the trip started from (null before pre-flight)")
    created_at: dt.datetime = Field(description="when the trip was requested (UTC)")
    started_at: dt.datetime | None = Field(description="when the chair started moving (UTC)")
    finished_at: dt.datetime | None = Field(description="when the trip ended (UTC)")
    source: TripSource = Field(description="'adhoc' (POST /navigate) or 'routine' (a schedule)")
    routine_id: int | None = Field(description="the routine that created the trip, else null")
    preflight: PreflightSummary | None = Field(description="the pre-flight simulation's result, once it ran")
    tick_stats: TickStats = Field(description="control-loop timing of this trip")
    spot: TripSpot | None = Field(description="the parking spot the trip takes at its destination, else null")
    waiting_for: str | None = Field(
        description="what the chair waits for right now, in plain words (another chair in a passage, a chair "
        "in the way, a free spot), else null"
    )
    waited_s: float = Field(description="chair-clock seconds spent waiting for other chairs so far")


class TripPage(BaseModel):
    items: list[TripRead] = Field(description="trips, newest first")
    total: int = Field(description="number of trips matching the filters")
    limit: int = Field(description="page size asked for")
    offset: int = Field(description="number of matching trips skipped")


class TelemetrySample(BaseModel):
    model_config = ConfigDict(populate_by_name=True)

    t: float = Field(description="chair-clock seconds since the trip started moving")
    x: float = Field(description="x of the chair's centre point, metres")
    y: float = Field(description="y of the chair's centre point, metres")
    theta: float = Field(description="heading, radians")
    v_right: float = Field(description="right wheel angular speed commanded from this pose, rad/s")
    v_left: float = Field(description="left wheel angular speed commanded from this pose, rad/s")
    L: float | None = Field(description="Lyapunov function value at this pose (null while waiting or turning)")
    L_dot: float = Field(description="dL/dt under the commanded speeds, 1/s (≤ 0 while driving)")
    waypoint: int = Field(description="index of the route target L is built on (L restarts at each switch)")
    phase: str = Field(description="driving (by LbCS), waiting (for another chair) or turning (to the heading)")


class Telemetry(BaseModel):
    trip_id: int = Field(description="trip id")
    every: int = Field(description="one sample of every `every` ticks is included")
    samples: list[TelemetrySample] = Field(description="one per control tick (down-sampled by `every`)")


TELEMETRY_CSV_COLUMNS = ("t", "x", "y", "theta", "v_right", "v_left", "L", "L_dot", "waypoint", "phase")
