"""The catalogue of alerts: what in the stored state raises each type, and what resolves it.

One ``Catalogue.evaluate`` is one look: it reads the trips, chairs, links, routine occurrences and floor
leases as the control plane and the scheduler stored them, and answers which alerts to raise and which open
ones to resolve. It writes nothing (``service.alerts.monitor`` does), so a look costs a few indexed reads and
a look that finds nothing new writes nothing. Everything it needs is in the database except two things only
this process can know: how long a waiting chair has gone without advancing (tracked from look to look) and
whether this process's control plane can write (``/readyz``).

Texts name the chair and the floor as a caregiver knows them, and say what to do.
"""

from __future__ import annotations

import datetime as dt
import logging
import math
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from floorplans import FloorPlan
from service.alerts.models import AlertRecord, AlertType, Severity
from service.alerts.service import Cause, causes_seen
from service.chairs.models import ChairRecord, ChairStatus
from service.cluster.leases import holder_is_dead_here, host_part
from service.cluster.models import ClusterMemberRecord, FloorLeaseRecord
from service.control.client import ControlPlaneExit
from service.floorplans.models import FloorPlanRecord
from service.routines.models import OccurrenceReason, OccurrenceRecord, OccurrenceStatus, RoutineRecord
from service.routines.schedule import zone
from service.settings import Settings
from service.trips.models import ACTIVE_TRIP_STATUSES, TripRecord, TripStatus

log = logging.getLogger(__name__)

#: Trips that ended, and routine occurrences missed, longer ago than this raise no alert any more: a monitor
#: started on an old database does not alert a caregiver about last month. A chair still stopped is alerted
#: whatever its age (its emergency stop, or the trip whose ending stopped it, if that ended within it).
HORIZON = dt.timedelta(hours=24)
#: A chair standing this close to a destination's point or one of its spots is at that place (m).
AT_PLACE_M = 0.5
#: Within this of a destination a place is described as near it (m).
NEAR_PLACE_M = 5.0
#: A waiting chair has advanced when its distance to go has fallen this much since it was last seen to (m):
#: a chair inching through a door advances; odometry jitter of a few centimetres does not.
ADVANCE_M = 0.1
#: Chair statuses that keep a chair where it is until a caregiver releases it.
HELD_STATUSES = (ChairStatus.STOPPED.value, ChairStatus.OFFLINE.value)
_EMERGENCY = "emergency stop"
#: A stopped chair's stop ended the trip that was cancelled with its reason within this of it (s).
STOP_MATCH_S = 10.0

TRIP_TYPES = (AlertType.TRIP_FAILED, AlertType.TRIP_STALLED, AlertType.TRIP_TIMED_OUT, AlertType.TRIP_INTERRUPTED)


@dataclass
class Findings:
    """What one look found: alerts to raise, and open alerts to resolve (id, why)."""

    raised: list[Cause] = field(default_factory=list)
    resolved: list[tuple[int, str]] = field(default_factory=list)


@dataclass(frozen=True)
class Chair:
    id: int
    name: str
    floorplan_id: int
    status: str
    status_reason: str | None
    x: float
    y: float
    updated_at: dt.datetime | None


@dataclass
class _WriteEpisode:
    """Database writes of this process's control plane failing, since when, and whether its alert is stored."""

    since: dt.datetime
    error: str | None
    recorded: bool = False


class Catalogue:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._plans: dict[int, tuple[dt.datetime | None, FloorPlan | None]] = {}
        self._floor_names: dict[int, str] = {}
        #: A waiting trip's best distance to go (m; distance travelled, negated, while it has no route) and
        #: since when it has not bettered it by ADVANCE_M.
        self._waiting: dict[int, tuple[float, dt.datetime]] = {}
        self._writes: _WriteEpisode | None = None
        self._first_look: dt.datetime | None = None

    # ----- one look -------------------------------------------------------------------------------------

    def evaluate(self, session: Session, now: dt.datetime, unresolved: list[AlertRecord], *,
                 writer: tuple[bool, str | None], process: str,
                 exits: list[ControlPlaneExit] | None = None) -> Findings:
        if self._first_look is None:
            self._first_look = now
        found = Findings()
        by_type: dict[str, list[AlertRecord]] = {}
        for alert in unresolved:
            by_type.setdefault(alert.type, []).append(alert)
        chairs = self._chairs(session)
        floors = session.execute(select(FloorPlanRecord.id, FloorPlanRecord.name))
        self._floor_names = {floor_id: name for floor_id, name in floors}
        open_causes = {alert.cause for alert in unresolved}
        self._trips(session, now, chairs, [a for t in TRIP_TYPES for a in by_type.get(t.value, [])], found)
        self._emergency_stops(session, chairs, by_type.get(AlertType.EMERGENCY_STOP.value, []), open_causes, found)
        self._links(session, now, chairs, by_type.get(AlertType.LINK_LOST.value, []), open_causes, found)
        self._waits(session, now, chairs, by_type.get(AlertType.CHAIR_WAITING.value, []), open_causes, found)
        self._routines(session, now, chairs, [*by_type.get(AlertType.ROUTINE_MISSED.value, []),
                                             *by_type.get(AlertType.ROUTINE_REFUSED.value, [])], found)
        self._database_writes(session, now, writer, process,
                              by_type.get(AlertType.DATABASE_WRITES_FAILING.value, []), found)
        self._floors(session, now, by_type.get(AlertType.FLOOR_UNOWNED.value, []), open_causes, found)
        self._control_plane(now, exits or [], by_type.get(AlertType.CONTROL_PLANE_RESTARTED.value, []), found)
        return found

    def recorded(self, causes: list[Cause]) -> None:
        """The look's writes were committed: the causes it raised are stored."""
        if self._writes is None:
            return
        for cause in causes:
            if cause.type is AlertType.DATABASE_WRITES_FAILING:
                if cause.resolved_why is not None:
                    self._writes = None
                elif self._writes is not None:
                    self._writes.recorded = True

    # ----- trips that ended badly -----------------------------------------------------------------------

    def _trips(self, session: Session, now: dt.datetime, chairs: dict[int, Chair], alerts: list[AlertRecord],
               found: Findings) -> None:
        trips = TripRecord
        ended = list(session.scalars(select(trips).where(
            trips.status.in_((TripStatus.FAILED.value, TripStatus.INTERRUPTED.value)),
            trips.finished_at >= now - HORIZON)))
        wanted = {trip.chair_id for trip in ended} | {a.chair_id for a in alerts if a.chair_id is not None}
        latest = self._latest_trips(session, wanted)
        fresh = [trip for trip in ended if latest.get(trip.chair_id) == trip.id and trip.chair_id in chairs]
        if fresh:
            seen = causes_seen(session, [f"trip:{trip.id}" for trip in fresh])
            for trip in fresh:
                if f"trip:{trip.id}" not in seen:
                    found.raised.append(self._trip_cause(session, trip, chairs[trip.chair_id]))
        for alert in alerts:
            chair = chairs.get(alert.chair_id or 0)
            if chair is None:
                found.resolved.append((alert.id, "the chair is no longer registered"))
            elif latest.get(chair.id) != alert.trip_id:
                found.resolved.append((alert.id, f"chair '{chair.name}' was sent on another trip"))
            elif (alert.details or {}).get("chair_status") in HELD_STATUSES and chair.status not in HELD_STATUSES:
                found.resolved.append((alert.id, f"chair '{chair.name}' was released"))

    def _trip_cause(self, session: Session, trip: TripRecord, chair: Chair) -> Cause:
        reason = trip.reason or trip.status
        what = _plain_reason(reason, trip.status)
        goal = _destination(trip)
        place = self._place(session, chair.floorplan_id, chair.x, chair.y)
        moved = trip.started_at is not None
        at_place = self._at_a_place(session, chair.floorplan_id, chair.x, chair.y)
        held = chair.status in HELD_STATUSES
        if trip.status == TripStatus.INTERRUPTED.value:
            kind = AlertType.TRIP_INTERRUPTED
        elif not moved:
            kind = AlertType.TRIP_FAILED
        elif reason.removeprefix("blocked: ").startswith(("timeout after", "waited ")):
            kind = AlertType.TRIP_TIMED_OUT  # its driving time, or its traffic wait, ran out
        elif reason.startswith("blocked:"):
            kind = AlertType.TRIP_STALLED  # no progress far from the goal, or no safe command
        else:
            kind = AlertType.TRIP_FAILED
        release = ", then release the chair" if held else ""
        if not moved:
            severity = Severity.WARNING
            title = f"Chair '{chair.name}' did not set off for {goal}"
            message = (f"Chair '{chair.name}' did not set off for {goal}: {what}. The rider is still {place}: send "
                       f"the chair again or take them yourself{release}.")
        elif at_place is None:
            severity = Severity.CRITICAL
            title = f"Chair '{chair.name}' stopped {place}"
            message = (f"Chair '{chair.name}' stopped {place} on its way to {goal}: {what}. Someone must go to it "
                       f"and check on the rider{release}.")
        else:
            severity = Severity.WARNING
            title = f"Chair '{chair.name}' stopped at {at_place}, not at {goal}"
            message = (f"Chair '{chair.name}' stopped {place} on its way to {goal}: {what}. Check on the "
                       f"rider{release}.")
        if not reason.startswith("pre-flight"):  # quoted in `what` already
            message += f" (The service's reason: {reason}.)"
        details: dict[str, Any] = {
            "trip_status": trip.status, "reason": reason, "destination": trip.destination_name,
            "chair_status": chair.status, "moved": moved, "pose": {"x": chair.x, "y": chair.y},
            "at": at_place, "floor": self._floor_name(chair.floorplan_id),
        }
        return Cause(key=f"trip:{trip.id}", type=kind, severity=severity, title=title, message=message,
                     chair_id=chair.id, trip_id=trip.id, routine_id=trip.routine_id, floorplan_id=chair.floorplan_id,
                     details=details, occurred_at=trip.finished_at, once=True)

    # ----- emergency stops ------------------------------------------------------------------------------

    def _emergency_stops(self, session: Session, chairs: dict[int, Chair], alerts: list[AlertRecord],
                         open_causes: set[str], found: Findings) -> None:
        stopped = {c.id: c for c in chairs.values() if c.status == ChairStatus.STOPPED.value
                   and (c.status_reason or "").startswith(_EMERGENCY)}
        for alert in alerts:
            chair = chairs.get(alert.chair_id or 0)
            if chair is None:
                found.resolved.append((alert.id, "the chair is no longer registered"))
            elif chair.id not in stopped:
                found.resolved.append((alert.id, f"chair '{chair.name}' was released"))
        new = [c for c in stopped.values() if f"emergency-stop:chair:{c.id}" not in open_causes]
        if not new:
            return
        latest = self._latest_trips(session, {c.id for c in new})
        for chair in new:
            trip = session.get(TripRecord, latest[chair.id]) if chair.id in latest else None
            # The trip this stop ended: cancelled with the same reason, at the moment of the stop.
            on_trip = (trip is not None and trip.status == TripStatus.CANCELLED.value
                       and trip.reason == chair.status_reason and trip.finished_at is not None
                       and chair.updated_at is not None
                       and abs((chair.updated_at - trip.finished_at).total_seconds()) <= STOP_MATCH_S)
            place = self._place(session, chair.floorplan_id, chair.x, chair.y)
            why = (chair.status_reason or "")[len(_EMERGENCY):].lstrip(": ").strip()
            during = f" during its trip to {_destination(trip)}" if on_trip and trip is not None else ""
            because = f" (reason given: {why})" if why else ""
            found.raised.append(Cause(
                key=f"emergency-stop:chair:{chair.id}", type=AlertType.EMERGENCY_STOP, severity=Severity.CRITICAL,
                title=f"Chair '{chair.name}' was emergency-stopped",
                message=f"Chair '{chair.name}' was emergency-stopped {place}{during}{because}. Someone must check "
                        "on the rider, then release the chair.",
                chair_id=chair.id, trip_id=trip.id if on_trip and trip is not None else None,
                routine_id=trip.routine_id if on_trip and trip is not None else None,
                floorplan_id=chair.floorplan_id, occurred_at=chair.updated_at,
                details={"reason": chair.status_reason, "pose": {"x": chair.x, "y": chair.y},
                         "floor": self._floor_name(chair.floorplan_id)}))

    # ----- bridged chairs' links ------------------------------------------------------------------------

    def _links(self, session: Session, now: dt.datetime, chairs: dict[int, Chair], alerts: list[AlertRecord],
               open_causes: set[str], found: Findings) -> None:
        """From the links each floor's owner publishes with its lease renewals, the same for every process.
        A floor whose owner stopped renewing has no current links: its alerts wait (the floor's own alert
        says why)."""
        lease_s = self.settings.floor_lease
        live: dict[int, dict[str, Any]] = {}
        for floorplan_id, holder, renewed_at, links in session.execute(select(
                FloorLeaseRecord.floorplan_id, FloorLeaseRecord.holder, FloorLeaseRecord.renewed_at,
                FloorLeaseRecord.links)):
            if holder is not None and renewed_at is not None and (now - renewed_at).total_seconds() <= lease_s:
                live[floorplan_id] = dict(links or {})
        for alert in alerts:
            chair = chairs.get(alert.chair_id or 0)
            if chair is None:
                found.resolved.append((alert.id, "the chair is no longer registered"))
                continue
            if chair.floorplan_id not in live:
                continue
            state = (live[chair.floorplan_id].get(str(chair.id)) or {}).get("state")
            if state == "connected":
                found.resolved.append((alert.id, f"contact with chair '{chair.name}' was restored"))
            elif state in (None, "idle"):
                found.resolved.append((alert.id, f"the service closed chair '{chair.name}''s link (new settings, or "
                                                 "the floor changed hands); it opens again with its next trip"))
        for floorplan_id, links in live.items():
            for key, seen in links.items():
                chair = chairs.get(int(key)) if key.isdigit() else None
                if chair is None or not isinstance(seen, dict) or seen.get("state") != "lost":
                    continue
                if f"link:chair:{chair.id}" in open_causes:
                    continue
                place = self._place(session, chair.floorplan_id, chair.x, chair.y)
                age = seen.get("pose_age_s")
                last = f" its last pose is {_duration(float(age))} old;" if isinstance(age, int | float) else ""
                found.raised.append(Cause(
                    key=f"link:chair:{chair.id}", type=AlertType.LINK_LOST, severity=Severity.WARNING,
                    title=f"Lost contact with chair '{chair.name}'",
                    message=f"The service lost contact with chair '{chair.name}' {place}:{last} it can neither see "
                            "nor drive the chair until the link comes back (it reconnects by itself). If someone "
                            "sits in it, go to it.",
                    chair_id=chair.id, floorplan_id=floorplan_id, occurred_at=now,
                    details={"link": {k: seen.get(k) for k in ("state", "pose_age_s", "losses", "detail")},
                             "pose": {"x": chair.x, "y": chair.y}, "floor": self._floor_name(floorplan_id)}))

    # ----- chairs waiting -------------------------------------------------------------------------------

    def _waits(self, session: Session, now: dt.datetime, chairs: dict[int, Chair], alerts: list[AlertRecord],
               open_causes: set[str], found: Findings) -> None:
        trips = TripRecord
        rows = session.scalars(select(trips).where(trips.status.in_(ACTIVE_TRIP_STATUSES)))
        active = {trip.id: trip for trip in rows}
        for trip_id in set(self._waiting) - set(active):
            del self._waiting[trip_id]
        limit = self.settings.alert_wait_s
        for trip in active.values():
            departing = trip.depart_at is not None and trip.depart_at > now  # ready, waiting for its time
            if trip.waiting_for is None or departing:
                self._waiting.pop(trip.id, None)
                continue
            metric = _to_go(trip)
            best = self._waiting.get(trip.id)
            if best is None or metric < best[0] - ADVANCE_M:
                best = self._waiting[trip.id] = (metric, now)
            waited = (now - best[1]).total_seconds()
            chair = chairs.get(trip.chair_id)
            if waited < limit or chair is None or f"waiting:trip:{trip.id}" in open_causes:
                continue
            place = self._place(session, chair.floorplan_id, chair.x, chair.y)
            goal = _destination(trip)
            found.raised.append(Cause(
                key=f"waiting:trip:{trip.id}", type=AlertType.CHAIR_WAITING, severity=Severity.WARNING,
                title=f"Chair '{chair.name}' has been waiting for {_duration(waited)}",
                message=f"Chair '{chair.name}' has waited {place} for {_duration(waited)} without moving on, on "
                        f"its way to {goal}: {trip.waiting_for}. It goes on by itself once the way is free; if it "
                        "should not wait, help it on or cancel the trip.",
                chair_id=chair.id, trip_id=trip.id, routine_id=trip.routine_id, floorplan_id=chair.floorplan_id,
                occurred_at=best[1],
                details={"waiting_for": trip.waiting_for, "waited_s": round(waited, 1), "to_go_m": round(metric, 3),
                         "pose": {"x": chair.x, "y": chair.y}, "floor": self._floor_name(chair.floorplan_id)}))
        for alert in alerts:
            alerted = active.get(alert.trip_id or 0)
            if alerted is None:
                status = session.scalar(select(trips.status).where(trips.id == alert.trip_id))
                found.resolved.append((alert.id, f"the trip ended ({status or 'removed'})"))
            elif alerted.waiting_for is None or \
                    _to_go(alerted) < float((alert.details or {}).get("to_go_m", math.inf)) - ADVANCE_M:
                found.resolved.append((alert.id, "the chair moved on"))

    # ----- routines -------------------------------------------------------------------------------------

    def _routines(self, session: Session, now: dt.datetime, chairs: dict[int, Chair], alerts: list[AlertRecord],
                  found: Findings) -> None:
        occurrences = OccurrenceRecord
        missed = list(session.scalars(select(occurrences).where(
            occurrences.status == OccurrenceStatus.MISSED.value, occurrences.settled_at >= now - HORIZON)))
        routine_ids = {o.routine_id for o in missed} | {a.routine_id for a in alerts if a.routine_id is not None}
        routines = {r.id: r for r in session.scalars(select(RoutineRecord).where(RoutineRecord.id.in_(routine_ids)))}
        if missed:
            seen = causes_seen(session, [f"occurrence:{o.id}" for o in missed])
            for occurrence in missed:
                routine = routines.get(occurrence.routine_id)
                if f"occurrence:{occurrence.id}" in seen or routine is None:
                    continue
                found.raised.append(self._routine_cause(session, occurrence, routine, chairs.get(occurrence.chair_id)))
        for alert in alerts:
            routine = routines.get(alert.routine_id or 0)
            if routine is None or routine.deleted_at is not None:
                found.resolved.append((alert.id, "the routine was deleted"))
                continue
            if not routine.enabled:
                found.resolved.append((alert.id, "the routine was disabled"))
                continue
            planned = (alert.details or {}).get("planned_at")
            if not isinstance(planned, str):
                continue
            later = session.scalar(select(occurrences.planned_at).where(
                occurrences.routine_id == routine.id, occurrences.status == OccurrenceStatus.STARTED.value,
                occurrences.planned_at > dt.datetime.fromisoformat(planned)).order_by(occurrences.planned_at).limit(1))
            if later is not None:
                local = later.astimezone(zone(routine.timezone))
                found.resolved.append((alert.id, f"the routine ran again ({local:%Y-%m-%d %H:%M} {routine.timezone})"))

    def _routine_cause(self, session: Session, occurrence: OccurrenceRecord, routine: RoutineRecord,
                       chair: Chair | None) -> Cause:
        name = routine.label or f"routine {routine.id}"
        local = occurrence.planned_at.astimezone(zone(routine.timezone))
        when = f"{local:%H:%M} on {local:%Y-%m-%d} ({routine.timezone})"
        chair_text = f"chair '{chair.name}'" if chair is not None else f"chair {occurrence.chair_id}"
        detail = occurrence.detail or occurrence.reason or "no reason recorded"
        where = ""
        if chair is not None:
            where = f" The rider may still be waiting {self._place(session, chair.floorplan_id, chair.x, chair.y)}."
        refused = occurrence.reason == OccurrenceReason.CANNOT_RUN.value
        if refused:
            kind, title = AlertType.ROUTINE_REFUSED, f"Routine '{name}' could not be started"
            message = (f"The routine taking {chair_text} to {occurrence.destination} at {when} could not be started: "
                       f"{detail}. Check the routine.{where}")
        else:
            kind, title = AlertType.ROUTINE_MISSED, f"Routine '{name}' did not run"
            message = (f"The routine taking {chair_text} to {occurrence.destination} at {when} did not run: "
                       f"{detail}.{where}")
        return Cause(
            key=f"occurrence:{occurrence.id}", type=kind, severity=Severity.WARNING, title=title, message=message,
            chair_id=occurrence.chair_id, routine_id=routine.id,
            floorplan_id=chair.floorplan_id if chair is not None else None, occurred_at=occurrence.settled_at,
            details={"occurrence_id": occurrence.id, "planned_at": occurrence.planned_at.isoformat(),
                     "reason": occurrence.reason, "detail": occurrence.detail, "destination": occurrence.destination},
            once=True)

    # ----- database writes ------------------------------------------------------------------------------

    def _database_writes(self, session: Session, now: dt.datetime, writer: tuple[bool, str | None], process: str,
                         alerts: list[AlertRecord], found: Findings) -> None:
        """This process's control plane's writes (what ``/readyz`` reports): known here only, so the cause is
        this process's (``database-writes:<process>``). A failure whose alert could not be stored while it
        lasted is stored when writes work again, already resolved, so it is in the record."""
        healthy, error = writer
        key = f"database-writes:{process}"
        mine = [alert for alert in alerts if alert.cause == key]
        if mine and self._writes is not None:
            self._writes.recorded = True
        if not healthy:
            if self._writes is None:
                self._writes = _WriteEpisode(now, error)
            self._writes.error = error or self._writes.error
            failing_s = (now - self._writes.since).total_seconds()
            if not mine and failing_s >= self.settings.alert_write_failure_s:
                found.raised.append(self._writes_cause(key, self._writes))
        else:
            episode = self._writes
            for alert in mine:
                found.resolved.append((alert.id, "database writes succeed again"))
            if episode is not None and not episode.recorded and not mine:
                if (now - episode.since).total_seconds() >= self.settings.alert_write_failure_s:
                    found.raised.append(self._writes_cause(
                        key, episode, "database writes succeed again (the alert could not be stored while they "
                        "failed)"))
                else:
                    self._writes = None  # a passing failure, shorter than the grace
            elif episode is not None and (episode.recorded or mine):
                self._writes = None
        others = [alert for alert in alerts if alert.cause != key]
        if others:
            members = set(session.scalars(select(ClusterMemberRecord.holder)))
            for alert in others:
                holder = alert.cause.split(":", 1)[1]
                if holder_is_dead_here(holder, host_part(self.settings.node_name)) or holder not in members:
                    found.resolved.append((alert.id, "the service process that reported it has stopped"))

    def _writes_cause(self, key: str, episode: _WriteEpisode, resolved_why: str | None = None) -> Cause:
        since = episode.since.strftime("%H:%M:%S UTC")
        error = f" ({episode.error})" if episode.error else ""
        return Cause(
            key=key, type=AlertType.DATABASE_WRITES_FAILING, severity=Severity.CRITICAL,
            title="The service cannot save to its database",
            message=f"Since {since} the service's database writes have been failing{error}. Chairs keep driving, but "
                    "their progress and how their trips end are not being saved, and what the dashboard shows may be "
                    "out of date. Someone must free disk space or check the database.",
            occurred_at=episode.since, details={"error": episode.error, "process": key.split(":", 1)[1]},
            resolved_why=resolved_why)

    # ----- the control plane restarted -------------------------------------------------------------------

    def _control_plane(self, now: dt.datetime, exits: list[ControlPlaneExit], alerts: list[AlertRecord],
                       found: Findings) -> None:
        """This process's control plane died and was started again (only the process that hosts it knows): once
        per death. Resolved when a caregiver has acknowledged it (the restart itself is over by then; the chairs
        it stopped have alerts of their own)."""
        for alert in alerts:
            if alert.acknowledged_at is not None:
                found.resolved.append((alert.id, "acknowledged; the chairs it stopped have alerts of their own"))
        for died in exits:
            if now - died.died_at > HORIZON:
                continue
            code = "" if died.exit_code is None else f" (exit code {died.exit_code})"
            again = (f"was started again at {died.restarted_at:%H:%M:%S} UTC" if died.restarted_at is not None
                     else "is being started again")
            found.raised.append(Cause(
                key=f"control-plane:{died.owner}", type=AlertType.CONTROL_PLANE_RESTARTED, severity=Severity.WARNING,
                title="The part of the service that drives the chairs restarted",
                message=f"It stopped unexpectedly at {died.died_at:%H:%M:%S} UTC{code} and {again}. Any chair it was "
                        "driving was stopped where it was and has an alert of its own: someone must go to each. Tell "
                        "whoever looks after the service, so they can find out why.",
                occurred_at=died.died_at, once=True,
                details={"process": died.owner, "pid": died.pid, "exit_code": died.exit_code,
                         "restarted_at": None if died.restarted_at is None else died.restarted_at.isoformat()}))

    # ----- floors nobody drives -------------------------------------------------------------------------

    def _floors(self, session: Session, now: dt.datetime, alerts: list[AlertRecord], open_causes: set[str],
                found: Findings) -> None:
        """A floor with queued or running trips whose lease nobody has renewed for twice its length: its owner
        is gone and no process took it over."""
        lease_s = self.settings.floor_lease
        trips = TripRecord
        waiting = {floorplan_id: first for floorplan_id, first in session.execute(
            select(trips.floorplan_id, func.min(trips.created_at))
            .where(trips.status.in_(ACTIVE_TRIP_STATUSES), trips.floorplan_id.is_not(None))
            .group_by(trips.floorplan_id)) if floorplan_id is not None}
        counts = dict(session.execute(select(trips.floorplan_id, func.count()).where(
            trips.status.in_(ACTIVE_TRIP_STATUSES), trips.floorplan_id.is_not(None)).group_by(trips.floorplan_id)
            ).all()) if waiting else {}
        leases = {row.floorplan_id: row for row in session.execute(select(
            FloorLeaseRecord.floorplan_id, FloorLeaseRecord.holder, FloorLeaseRecord.renewed_at,
            FloorLeaseRecord.expires_at))}
        unowned: dict[int, tuple[dt.datetime, str | None]] = {}
        for floorplan_id, first_trip in waiting.items():
            lease = leases.get(floorplan_id)
            if lease is not None and lease.holder is not None and lease.expires_at is not None \
                    and lease.expires_at > now:
                continue  # driven
            if lease is not None and lease.holder is not None:
                since = lease.renewed_at or (lease.expires_at - dt.timedelta(seconds=lease_s)
                                             if lease.expires_at is not None else first_trip)
                holder = lease.holder
            else:
                since, holder = first_trip, None  # released, or never taken: since its oldest trip waits
            if (now - since).total_seconds() > 2 * lease_s:
                unowned[floorplan_id] = (since, holder)
        for alert in alerts:
            if alert.floorplan_id not in unowned:
                lease = leases.get(alert.floorplan_id or 0)
                if alert.floorplan_id not in waiting:
                    found.resolved.append((alert.id, "no trip waits on the floor any more"))
                elif lease is not None and lease.holder is not None:
                    found.resolved.append((alert.id, f"the service process {lease.holder} drives the floor again"))
        assert self._first_look is not None
        if (now - self._first_look).total_seconds() < 2 * lease_s:
            return  # this process may be about to take them: it takes floors with work when it starts
        for floorplan_id, (since, holder) in unowned.items():
            if f"floor:{floorplan_id}" in open_causes:
                continue
            name = self._floor_name(floorplan_id)
            gone = (f"the service process that drove it ({holder}) stopped renewing its lease"
                    if holder else "no service process has taken it")
            lapsed = _duration((now - since).total_seconds())
            n = counts.get(floorplan_id, 0)
            found.raised.append(Cause(
                key=f"floor:{floorplan_id}", type=AlertType.FLOOR_UNOWNED, severity=Severity.CRITICAL,
                title=f"Nobody is driving floor '{name}'",
                message=f"No service process has driven floor '{name}' for {lapsed}: {gone} and none took over. "
                        f"{n} trip{'s' if n != 1 else ''} there cannot go on; a chair that was moving has stopped "
                        "where it was. Someone must check on the riders there and restart the service.",
                floorplan_id=floorplan_id, occurred_at=since,
                details={"holder": holder, "since": since.isoformat(), "trips": n, "lease_s": lease_s,
                         "floor": name}))

    # ----- reading ----------------------------------------------------------------------------------------

    def _chairs(self, session: Session) -> dict[int, Chair]:
        c = ChairRecord
        rows = session.execute(select(c.id, c.name, c.floorplan_id, c.status, c.status_reason, c.pose_x, c.pose_y,
                                      c.updated_at))
        return {row[0]: Chair(*row) for row in rows}

    @staticmethod
    def _latest_trips(session: Session, chair_ids: set[int]) -> dict[int, int]:
        if not chair_ids:
            return {}
        return dict(session.execute(select(TripRecord.chair_id, func.max(TripRecord.id))
                                    .where(TripRecord.chair_id.in_(list(chair_ids))).group_by(TripRecord.chair_id))
                    .all())

    def _floor_name(self, floorplan_id: int | None) -> str:
        return self._floor_names.get(floorplan_id or 0, f"floor {floorplan_id}")

    def _plan(self, session: Session, floorplan_id: int) -> FloorPlan | None:
        """The floor's parsed plan, read again only when it changed (a plan's document may be megabytes)."""
        updated = session.scalar(select(FloorPlanRecord.updated_at).where(FloorPlanRecord.id == floorplan_id))
        cached = self._plans.get(floorplan_id)
        if cached is not None and cached[0] == updated:
            return cached[1]
        record = session.get(FloorPlanRecord, floorplan_id)
        plan = None
        if record is not None:
            try:
                plan = record.plan()
            except Exception:  # a plan stored by an older version that no longer parses: no place names
                log.warning("floor plan %s could not be parsed for an alert's text", floorplan_id, exc_info=True)
        self._plans[floorplan_id] = (updated, plan)
        return plan

    def _nearest(self, session: Session, floorplan_id: int, x: float, y: float) -> tuple[str, float] | None:
        plan = self._plan(session, floorplan_id)
        best: tuple[str, float] | None = None
        for destination in plan.destinations if plan is not None else []:
            for sx, sy, _ in destination.spot_poses():
                distance = math.hypot(x - sx, y - sy)
                if best is None or distance < best[1]:
                    best = (destination.name, distance)
        return best

    def _at_a_place(self, session: Session, floorplan_id: int, x: float, y: float) -> str | None:
        """The destination whose point or spot the chair stands on, if any."""
        nearest = self._nearest(session, floorplan_id, x, y)
        return nearest[0] if nearest is not None and nearest[1] <= AT_PLACE_M else None

    def _place(self, session: Session, floorplan_id: int, x: float, y: float) -> str:
        """Where the chair is, for a caregiver: "at Lounge on 'Ground floor'", "on 'Ground floor', 2.3 m from
        Lounge"."""
        floor = f"'{self._floor_name(floorplan_id)}'"
        nearest = self._nearest(session, floorplan_id, x, y)
        if nearest is None:
            return f"on {floor} at ({x:.1f}, {y:.1f}) m"
        name, distance = nearest
        if distance <= AT_PLACE_M:
            return f"at {name} on {floor}"
        if distance <= NEAR_PLACE_M:
            return f"on {floor}, {distance:.1f} m from {name}"
        return f"on {floor}, {distance:.0f} m from {name}"


def _to_go(trip: TripRecord) -> float:
    """How far the trip still has to go (m); without a route yet, the distance travelled, negated."""
    if trip.distance_remaining is not None:
        return float(trip.distance_remaining)
    return -float(trip.distance_travelled or 0.0)


def _destination(trip: TripRecord) -> str:
    if trip.destination_name:
        return trip.destination_name
    return f"the point ({trip.goal_x:.1f}, {trip.goal_y:.1f})"


def _plain_reason(reason: str, status: str) -> str:
    """What ended the trip, in a caregiver's words (the service's own reason is quoted beside it)."""
    if status == TripStatus.INTERRUPTED.value:
        return "the service stopped driving it"
    if reason.startswith("pre-flight"):  # the planner's own words are plain: "destination enclosed: ..."
        why = reason.split(": ", 1)[1] if ": " in reason else reason
        return f"the trip was tried out in simulation first and would not get there ({why})"
    core = reason.removeprefix("blocked: ")  # the planner's status when the fleet ended the trip
    for prefix, words in _PLAIN_REASONS:
        if core.startswith(prefix):
            return words
    return "it could not find a way on" if core != reason else "the trip failed"


_PLAIN_REASONS = (
    ("lost contact", "the service lost contact with it"),
    ("chair driver not healthy", "the chair reported a fault"),
    ("timeout after", "it took far longer than planned"),
    ("waited ", "it waited too long for other chairs"),
    ("stalled", "it got stuck and could not find a way on"),
    ("no route:", "no way leads there"),
    ("its place did not become free", "its place there did not become free in time"),
    ("cannot start", "it could not start"),
    ("the chair moved while waiting", "the chair was moved while it waited to leave"),
    ("internal error", "the service met an internal error"),
)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
