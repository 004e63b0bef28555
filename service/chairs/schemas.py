"""REST schemas of chairs."""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal
from urllib.parse import urlsplit, urlunsplit

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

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


# ROS 2 names: tokens of letters, digits and underscores, not starting with a digit, joined by '/'.
_ROS_NAME = r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$"
_FRAME_ID = r"^[A-Za-z_][A-Za-z0-9_./-]*$"


class BridgeSettings(BaseModel):
    """How to reach a chair over rosbridge (protocol v2) and which topics and frame it uses."""

    model_config = _STRICT

    url: str = Field(max_length=2000, description="rosbridge WebSocket URL, e.g. 'ws://chair-3.local:9090'")
    cmd_vel_topic: str = Field(default="/cmd_vel", max_length=200, pattern=_ROS_NAME,
                               description="topic the chair's base takes velocity commands on")
    stamped: bool = Field(default=False, description="publish geometry_msgs/TwistStamped instead of Twist")
    pose_topic: str = Field(default="/odom", max_length=200, pattern=_ROS_NAME,
                            description="topic the chair publishes its localised pose on (base_link)")
    pose_type: Literal["nav_msgs/Odometry", "geometry_msgs/PoseWithCovarianceStamped"] = Field(
        default="nav_msgs/Odometry", description="message type of the pose topic"
    )
    frame: str = Field(default="map", max_length=100, pattern=_FRAME_ID,
                       description="frame_id the pose must come in: the floor plan's frame (poses in any other "
                       "frame are not used)")

    @field_validator("url")
    @classmethod
    def _websocket_url(cls, url: str) -> str:
        return check_bridge_url(url)


def check_bridge_url(url: str) -> str:
    """``url`` if the chair's WebSocket client (roslibpy over autobahn) can connect to it as written and it
    holds nothing secret; ValueError saying what is wrong otherwise. The URL is stored and shown to every
    viewer of the chair, and a URL the client refuses would fail every trip of the chair later, not now."""
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as error:
        raise ValueError(f"not a URL: {error}") from None
    if parts.scheme not in ("ws", "wss"):
        raise ValueError("must be a ws:// or wss:// URL")
    if any(ord(c) < 33 for c in url):
        raise ValueError("must not contain spaces or control characters")
    if "@" in parts.netloc:
        # The client sends no credentials from a URL, and the URL is shown to viewers: a secret in it would
        # be published and not even used.
        raise ValueError("must not carry credentials (user:password@ before the host): the service shows the URL "
                         "to everyone who may read the chair, and its rosbridge client does not log in; give "
                         "the URL without them and keep the bridge reachable only from the service's network")
    if not parts.hostname:
        raise ValueError("must name a host, e.g. ws://chair-3.local:9090")
    if parts.hostname == "unix":
        raise ValueError("host 'unix' means a Unix socket to the WebSocket client, which a chair's link cannot use; "
                         "name the chair's host")
    if port == 0:
        raise ValueError("port 0 is not a port")
    if "#" in url:
        raise ValueError("must not have a fragment ('#...'): a WebSocket URL has none, and the client refuses it")
    if ";" in parts.path:
        raise ValueError("must not have ';' in its path: the client would drop what follows it")
    return url


def masked_bridge_url(url: str) -> str:
    """``url`` with any credentials before its host replaced by '***', for showing a URL stored before they
    were refused."""
    try:
        parts = urlsplit(url)
    except ValueError:
        return url
    if "@" not in parts.netloc:
        return url
    return urlunsplit(parts._replace(netloc="***@" + parts.netloc.rpartition("@")[2]))


class BridgeRead(BaseModel):
    """A bridged chair's link settings as stored (credentials in a URL stored before they were refused are
    masked)."""

    url: str = Field(description="rosbridge WebSocket URL")
    cmd_vel_topic: str = Field(description="topic the chair's base takes velocity commands on")
    stamped: bool = Field(description="whether commands are geometry_msgs/TwistStamped instead of Twist")
    pose_topic: str = Field(description="topic the chair publishes its localised pose on (base_link)")
    pose_type: str = Field(description="message type of the pose topic")
    frame: str = Field(description="frame_id the pose must come in")

    @classmethod
    def of(cls, stored: dict[str, Any]) -> BridgeRead:
        # Stored settings are read as they are, with the defaults for fields an older row lacks: validating
        # them again as input would refuse (and fail the answer for) a URL stored before a rule was added.
        values = {name: field.default for name, field in BridgeSettings.model_fields.items()}
        values.update({k: v for k, v in stored.items() if k in values})
        return cls(**{**values, "url": masked_bridge_url(str(values["url"]))})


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
    driver: Literal["sim", "rosbridge"] = Field(
        default="sim",
        description="how the service talks to the chair: 'sim' (simulated) or 'rosbridge' (a real ROS chair "
        "over rosbridge; needs `bridge`)",
    )
    bridge: BridgeSettings | None = Field(default=None, description="link settings; required for 'rosbridge'")

    @model_validator(mode="after")
    def _bridge_matches_driver(self) -> ChairCreate:
        if self.driver == "rosbridge" and self.bridge is None:
            raise ValueError("bridge: a 'rosbridge' chair needs its link settings, at least {\"url\": ...}")
        if self.driver == "sim" and self.bridge is not None:
            raise ValueError("bridge: only a 'rosbridge' chair has link settings")
        return self


class ChairUpdate(BaseModel):
    """New link settings of a bridged chair (while it is not on a trip)."""

    model_config = _STRICT

    bridge: BridgeSettings = Field(description="the chair's rosbridge link settings")


class LinkRead(BaseModel):
    state: Literal["idle", "connecting", "connected", "lost"] = Field(
        description="idle (not opened yet), connecting, connected, lost (reconnecting with backoff)"
    )
    url: str = Field(description="rosbridge URL")
    pose_age_s: float | None = Field(description="seconds since the last pose arrived (null: none yet)")
    latency_ms: float | None = Field(description="median command→pose round trip, milliseconds (null: none seen)")
    latency_p99_ms: float | None = Field(description="99th percentile of the round trip, milliseconds")
    losses: int = Field(description="times the link went down since the service started")
    detail: str | None = Field(description="what is wrong, if anything")


class ChairRead(BaseModel):
    id: int = Field(description="chair id")
    name: str = Field(description="unique name")
    floorplan_id: int = Field(description="floor plan the chair drives on")
    driver: str = Field(description="driver kind ('sim' or 'rosbridge')")
    bridge: BridgeRead | None = Field(description="rosbridge link settings (null for simulated chairs)")
    link: LinkRead | None = Field(description="the bridged chair's link now (null: simulated, or no link opened)")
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
