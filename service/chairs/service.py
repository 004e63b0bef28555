"""Chair logic: registration checks, emergency stop and release."""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from sqlalchemy import select
from sqlalchemy.orm import Session

from floorplans import Chair as ChairProfile
from floorplans.model import Comfort
from planner import InvalidParameter
from service.chairs.models import ChairRecord, ChairStatus
from service.chairs.schemas import ChairCreate, ChairUpdate
from service.cluster import leases
from service.control.client import LinkState
from service.db import after_commit, utcnow
from service.errors import ConflictError, InvalidInputError, NotFoundError
from service.events import log as events
from service.floorplans.locks import lock_floor
from service.floorplans.models import FloorPlanRecord
from service.planning import ChairSize, outside_floor_problem, position_clearance_problem
from service.settings import Settings, listed_hosts
from service.trips.models import ACTIVE_TRIP_STATUSES, TripRecord

if TYPE_CHECKING:
    from service.control.client import ControlPlane


def list_chairs(session: Session) -> list[ChairRecord]:
    return list(session.scalars(select(ChairRecord).order_by(ChairRecord.id)))


def get_chair(session: Session, chair_id: int) -> ChairRecord:
    chair = session.get(ChairRecord, chair_id)
    if chair is None:
        raise NotFoundError(f"chair {chair_id} not found")
    return chair


def current_trip_ids(session: Session, chair_ids: list[int]) -> dict[int, int]:
    """chair id → id of its queued or running trip, for the chairs that have one."""
    if not chair_ids:
        return {}
    rows = session.execute(
        select(TripRecord.chair_id, TripRecord.id).where(
            TripRecord.chair_id.in_(chair_ids), TripRecord.status.in_(ACTIVE_TRIP_STATUSES)
        )
    )
    return {chair_id: trip_id for chair_id, trip_id in rows}


def profile_of(chair: ChairRecord) -> ChairProfile:
    return ChairProfile(
        wheelbase=chair.wheelbase,
        wheel_radius=chair.wheel_radius,
        eta=chair.eta,
        max_wheel_speed=chair.max_wheel_speed,
        comfort=Comfort.model_validate(chair.comfort or {}),
    )


def create_chair(session: Session, data: ChairCreate, control_plane: ControlPlane | None = None) -> ChairRecord:
    """Register a chair; once committed, ``control_plane`` (if given) adds it to its floor's other chairs."""
    plan_record = session.get(FloorPlanRecord, data.floorplan_id)
    if plan_record is None:
        raise InvalidInputError.at(("body", "floorplan_id"), f"no floor plan with id {data.floorplan_id}")
    if session.scalar(select(ChairRecord.id).where(ChairRecord.name == data.name)) is not None:
        raise ConflictError(f"a chair named {data.name!r} already exists")
    if data.driver == "rosbridge" and control_plane is not None:
        if control_plane.settings.time_scale != 1.0:
            raise InvalidInputError.at(("body", "driver"), "a bridged chair drives in real time; this service "
                                       f"runs simulated time ×{control_plane.settings.time_scale:g} "
                                       "(WHEELCHAIR_NAV_TIME_SCALE)")
        assert data.bridge is not None  # the schema's rule
        _check_bridge_host(data.bridge.url, control_plane.settings)
    size, profile = _check_against_plan(plan_record, data)
    # The slow checks against the plan are done; now the floor is held until this request has committed, so
    # that no other chair is registered beside this one (nor the plan replaced) between the checks below and
    # the insert: concurrent registrations of overlapping chairs would otherwise all pass.
    locked_version = lock_floor(session, data.floorplan_id)
    if locked_version is None:
        raise InvalidInputError.at(("body", "floorplan_id"), f"no floor plan with id {data.floorplan_id}")
    if locked_version != plan_record.updated_at:  # replaced meanwhile: check against the plan as it is now
        session.refresh(plan_record)
        size, profile = _check_against_plan(plan_record, data)
    others = session.scalars(select(ChairRecord).where(ChairRecord.floorplan_id == data.floorplan_id)
                             .execution_options(populate_existing=True))
    for other in others:
        gap = math.hypot(other.pose_x - data.pose.x, other.pose_y - data.pose.y) - (
            other.size.protective_radius + size.protective_radius)
        if gap <= 0:
            raise InvalidInputError.at(
                ("body", "pose"),
                f"the chair cannot stand there: chair {other.id} ({other.name!r}) stands at ({other.pose_x:.3g}, "
                f"{other.pose_y:.3g}); their protective disks would overlap by {-gap:.3g} m",
            )
    chair = ChairRecord(
        name=data.name,
        floorplan_id=data.floorplan_id,
        driver=data.driver,
        bridge=None if data.bridge is None else data.bridge.model_dump(),
        wheelbase=size.wheelbase,
        wheel_radius=size.wheel_radius,
        eta=size.eta,
        max_wheel_speed=size.max_wheel_speed,
        comfort=profile.comfort.model_dump(),
        pose_x=data.pose.x,
        pose_y=data.pose.y,
        pose_theta=data.pose.theta,
        status=ChairStatus.IDLE.value,
    )
    session.add(chair)
    session.flush()
    events.chairs_changed(session, [chair.id])
    if control_plane is not None:
        chair_id, floorplan_id, pose = chair.id, chair.floorplan_id, chair.pose
        after_commit(session, lambda: control_plane.place_chair(floorplan_id, chair_id, size, pose))
    return chair


def _check_against_plan(plan_record: FloorPlanRecord, data: ChairCreate) -> tuple[ChairSize, ChairProfile]:
    """The chair's size and profile, once it is known to fit every destination of the plan and to stand clear
    of its obstacles and walls at its pose; 422 naming the field otherwise."""
    plan = plan_record.plan()
    profile = data.profile or plan.chair
    if profile is None:
        raise InvalidInputError.at(("body", "profile"), "required: floor plan has no default chair to take it from")
    size = ChairSize.of(profile.wheelbase, profile.wheel_radius, profile.eta, profile.max_wheel_speed, profile.comfort)
    try:
        size.geometry()
    except InvalidParameter as error:
        raise InvalidInputError.at(("body", "profile", error.field), str(error)) from None
    # Every destination of the plan must stay reachable-standing for every chair registered on it.
    too_close = plan.clearance_problems(size.protective_radius)
    if too_close:
        raise InvalidInputError(
            [(("body", "profile"), f"chair too large for floor plan {plan.name!r}: {p}") for p in too_close]
        )
    outside = outside_floor_problem(plan, data.pose.x, data.pose.y)
    if outside:
        raise InvalidInputError.at(("body", "pose", outside[0]), outside[1])
    problem = position_clearance_problem(plan, size.protective_radius, data.pose.x, data.pose.y)
    if problem:
        raise InvalidInputError.at(("body", "pose"), f"the chair cannot stand there: {problem}")
    return size, profile


def _check_bridge_host(url: str, settings: Settings) -> None:
    """422 unless the URL's host — and its port, where the allow-list names ports for that host — is one
    ``WHEELCHAIR_NAV_BRIDGE_HOSTS`` allows (empty: any)."""
    allowed = settings.bridge_allow_list
    if not allowed:
        return
    parts = urlsplit(url)  # parsed by the schema already
    host = (parts.hostname or "").lower()
    port = parts.port or (443 if parts.scheme == "wss" else 80)
    listed = listed_hosts(settings.bridge_hosts)
    if host not in allowed:
        raise InvalidInputError.at(("body", "bridge", "url"), f"host {host!r} is not one this service may "
                                   f"connect to (WHEELCHAIR_NAV_BRIDGE_HOSTS: {listed})")
    ports = allowed[host]
    if ports is not None and port not in ports:
        raise InvalidInputError.at(("body", "bridge", "url"), f"port {port} of host {host!r} is not one this "
                                   f"service may connect to (WHEELCHAIR_NAV_BRIDGE_HOSTS: {listed})")


def update_bridge(session: Session, chair_id: int, data: ChairUpdate, control_plane: ControlPlane) -> ChairRecord:
    """New link settings of a bridged chair; refused while it is on a trip (its link is in use)."""
    chair = get_chair(session, chair_id)
    if chair.driver != "rosbridge":
        raise InvalidInputError.at(("body", "bridge"), f"chair {chair_id} is a {chair.driver!r} chair; only a "
                                   "'rosbridge' chair has link settings")
    if chair.status == ChairStatus.BUSY or current_trip_ids(session, [chair_id]):
        raise ConflictError(f"chair {chair_id} is on a trip; change its link settings when it has ended")
    _check_bridge_host(data.bridge.url, control_plane.settings)
    chair.bridge = data.bridge.model_dump()
    session.flush()
    floorplan_id = chair.floorplan_id
    after_commit(session, lambda: control_plane.bridge_changed(chair_id, floorplan_id))
    return chair


def release(session: Session, chair_id: int, control_plane: ControlPlane) -> ChairRecord:
    """``stopped``/``offline`` → ``idle``; an offline chair only once its driver reports healthy again — as
    the process driving its floor sees it, when that is another one (its last published link)."""
    chair = get_chair(session, chair_id)
    if chair.status not in (ChairStatus.STOPPED, ChairStatus.OFFLINE):
        raise ConflictError(f"chair {chair_id} is {chair.status}, not stopped; nothing to release")
    seen, published = _link_view(session, control_plane, chair, {}, utcnow())
    if published and seen is not None:
        if seen.state not in ("connected", "idle"):
            raise ConflictError(f"chair {chair_id} is still not healthy: its link is {seen.state} ({seen.detail})")
    else:
        health = control_plane.driver_health(chair_id)
        if not health.ok:
            raise ConflictError(f"chair {chair_id} is still not healthy: {health.detail}")
    chair.status = ChairStatus.IDLE.value
    chair.status_reason = None
    session.flush()
    events.chairs_changed(session, [chair.id])
    return chair


def holder_lapsed(renewed_at: dt.datetime | None, now: dt.datetime, control_plane: ControlPlane) -> bool:
    """Whether a floor's holder has not renewed for longer than a lease: what it published is stale (it is
    dead or cut off; the next owner will publish its own)."""
    return renewed_at is None or (now - renewed_at).total_seconds() > control_plane.settings.floor_lease


FloorLinks = tuple[str | None, dt.datetime | None, dict[str, Any]]


def link_states(session: Session, control_plane: ControlPlane, chairs: list[ChairRecord]) -> dict[int,
                LinkState | None]:
    """Each bridged chair's link: this process's own view where it drives the chair's floor (or nobody does),
    else what the floor's owner wrote with its last lease renewal — the pose's age grown by the time since,
    and ``detail`` saying whose view it is and how old."""
    floors: dict[int, FloorLinks] = {}
    now = utcnow()
    return {chair.id: _link_view(session, control_plane, chair, floors, now)[0] for chair in chairs}


def _link_view(session: Session, control_plane: ControlPlane, chair: ChairRecord, floors: dict[int, FloorLinks],
               now: dt.datetime) -> tuple[LinkState | None, bool]:
    """The chair's link (see ``link_states``), and whether it is the one another process published (its
    floor's live owner) rather than this process's own. ``floors`` caches the floors' rows across chairs."""
    local = control_plane.link_state(chair.id)
    if chair.driver != "rosbridge" or control_plane.owns(chair.floorplan_id):
        return local, False
    if chair.floorplan_id not in floors:
        floors[chair.floorplan_id] = leases.floor_links(session, chair.floorplan_id)
    holder, renewed_at, states = floors[chair.floorplan_id]
    if holder is None or holder == control_plane.owner or holder_lapsed(renewed_at, now, control_plane):
        return local, False  # nobody else drives the floor: this process's view is the only one
    seen = states.get(str(chair.id))
    if seen is None or renewed_at is None:
        return None, True
    age = max(0.0, (now - renewed_at).total_seconds())
    state = LinkState(**seen)
    whose = f"as seen {age:.1f} s ago by the process driving the floor ({holder})"
    return dataclasses.replace(
        state, pose_age_s=None if state.pose_age_s is None else state.pose_age_s + age,
        detail=f"{state.detail}; {whose}" if state.detail else whose), True
