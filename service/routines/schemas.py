"""REST schemas of routines, skips and the agenda."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, TypeVar

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StringConstraints,
    field_validator,
    model_validator,
)

from floorplans.limits import Id, Label, Name, Reason
from service.http.params import IsoDate, IsoDateTimeText, in_utc_calendar
from service.routines.models import OccurrenceStatus, RoutineMode
from service.routines.schedule import WEEKDAYS, cron_trigger, normalize_day, normalize_time, zone
from service.trips.models import TripStatus

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)

# Bounded before they are parsed, so a huge string is refused by its length and never quoted whole.
TimeOfDay = Annotated[str, StringConstraints(max_length=16), AfterValidator(normalize_time)]
Weekday = Annotated[str, StringConstraints(max_length=16), AfterValidator(normalize_day)]


def _date_text(value: object) -> object:
    # pydantic reads a JSON number as a Unix time (0 = 1970-01-01): a date must be written out.
    if not isinstance(value, str | dt.date):
        raise ValueError("must be a date written YYYY-MM-DD")
    return value


def _datetime_text(value: object) -> object:
    if not isinstance(value, str | dt.datetime):
        raise ValueError("must be a date and time in ISO 8601, e.g. 2026-12-24T12:00:00Z")
    return value


#: The dates a routine may name. Within them a year of look-ahead (DST notes), the duplicate window and any
#: UTC offset stay inside Python's calendar (years 1 to 9999) instead of overflowing it (a 500).
MIN_DATE = dt.date(1970, 1, 1)
MAX_DATE = dt.date(9998, 12, 31)
_Day = TypeVar("_Day", bound=dt.date)


def _in_calendar(value: _Day) -> _Day:
    day = value.date() if isinstance(value, dt.datetime) else value
    if not MIN_DATE <= day <= MAX_DATE:
        raise ValueError(f"must be between {MIN_DATE.isoformat()} and {MAX_DATE.isoformat()}")
    return value


#: Dates and times in a request body: ISO 8601 text only, as in a query (``service.http.params``), within the calendar.
BodyDate = Annotated[IsoDate, BeforeValidator(_date_text), AfterValidator(_in_calendar)]
BodyDateTime = Annotated[
    IsoDateTimeText, BeforeValidator(_datetime_text), AfterValidator(_in_calendar), AfterValidator(in_utc_calendar)
]
#: A date in a query or path (the agenda's day, a skip to undo).
RoutineDate = Annotated[IsoDate, AfterValidator(_in_calendar)]


def _check_timezone(value: str | None) -> str | None:
    if value is not None:
        zone(value)
    return value


class ScheduleIn(BaseModel):
    """When a routine runs: give exactly one of `at`, `times` (with optional `days`) or `cron`."""

    model_config = _STRICT

    at: BodyDateTime | None = Field(
        default=None,
        description="once, at this ISO 8601 date-time; without a UTC offset it is read in the routine's time "
        "zone (e.g. '2026-05-01T12:00' = noon local time). Must be in the future",
        examples=["2026-05-01T12:00:00+01:00"],
    )
    times: list[TimeOfDay] | None = Field(
        default=None,
        min_length=1,
        max_length=48,
        description="local wall-clock times of day, 24-hour 'HH:MM', in the routine's time zone; they keep "
        "their wall-clock time across DST changes",
        examples=[["12:00"]],
    )
    days: list[Weekday] | None = Field(
        default=None,
        min_length=1,
        max_length=7,
        description="weekdays for `times` (mon, tue, wed, thu, fri, sat, sun); omitted = every day",
        examples=[["mon", "tue", "wed", "thu", "fri"]],
    )
    cron: str | None = Field(
        default=None,
        min_length=1,
        max_length=200,
        description="standard 5-field crontab 'minute hour day-of-month month weekday' in the routine's time "
        "zone; weekday 0 and 7 are Sunday, 1-5 Monday to Friday. One that never fires (a day of the month "
        "none of its months has, as '0 0 31 2,4,6,9,11 *') is refused",
        examples=["0 12 * * 1-5"],
    )

    @field_validator("cron")
    @classmethod
    def _cron_parses(cls, value: str | None) -> str | None:
        if value is None:
            return None
        value = " ".join(value.split())
        try:
            cron_trigger(value, zone("UTC"))
        except ValueError as error:
            raise ValueError(f"cron string {value!r} rejected: {error}") from None
        return value

    @field_validator("times")
    @classmethod
    def _unique_times(cls, value: list[str] | None) -> list[str] | None:
        return None if value is None else sorted(set(value))

    @field_validator("days")
    @classmethod
    def _unique_days(cls, value: list[str] | None) -> list[str] | None:
        return None if value is None else [day for day in WEEKDAYS if day in set(value)]

    @model_validator(mode="after")
    def _exactly_one(self) -> ScheduleIn:
        given = [name for name in ("at", "times", "cron") if getattr(self, name) is not None]
        if len(given) != 1:
            raise ValueError(
                "give exactly one of 'at' (once), 'times' (daily or on 'days') or 'cron'"
                + (f"; got {', '.join(given)}" if given else "")
            )
        if self.days is not None and self.times is None:
            raise ValueError("'days' goes with 'times'")
        return self


class ScheduleOut(BaseModel):
    at: dt.datetime | None = Field(default=None, description="once, at this time (in the routine's time zone)")
    times: list[str] | None = Field(default=None, description="local times of day, 'HH:MM'")
    days: list[str] | None = Field(default=None, description="weekdays for `times`; null = every day")
    cron: str | None = Field(default=None, description="crontab string (weekday 0/7 = Sunday), local time")


FORCE_DOC = (
    "store the routine even when no route leads from the chair's pose to the destination (otherwise a 422 "
    "with the router's reason); `eta_problem` then says why it cannot arrive. Not stored; never overrides a "
    "duplicate (409)"
)


class RoutineCreate(BaseModel):
    """Take a chair to a destination on a schedule."""

    model_config = _STRICT

    chair_id: Id = Field(description="the chair to send")
    destination: Name = Field(min_length=1, description="destination name on the chair's floor plan (case-insensitive)")
    schedule: ScheduleIn = Field(description="when: {'at'} once, {'times', 'days'?} or {'cron'}")
    timezone: Annotated[str | None, AfterValidator(_check_timezone)] = Field(
        default=None,
        max_length=64,
        description="IANA time zone the schedule is read in, e.g. 'Europe/London'; default the TIMEZONE setting",
    )
    mode: RoutineMode = Field(
        default=RoutineMode.ARRIVE_BY,
        description="arrive_by: the time is when the rider should be there (the chair sets off earlier by the "
        "pre-flight ETA plus ARRIVE_BY_MARGIN_S); depart_at: the time is when the chair sets off",
    )
    enabled: bool = Field(default=True, description="false = stored but not run")
    start_date: BodyDate | None = Field(default=None, description="first local date it runs on (inclusive)")
    end_date: BodyDate | None = Field(default=None, description="last local date it runs on (inclusive)")
    label: Label | None = Field(default=None, description="a name for people, e.g. 'Lunch'")
    force: bool = Field(default=False, description=FORCE_DOC)


class RoutinePatch(BaseModel):
    """Fields to change; the schedule takes effect at once. `null` clears label, start_date, end_date."""

    model_config = _STRICT

    chair_id: Id | None = Field(default=None, description="the chair to send")
    destination: Name | None = Field(default=None, min_length=1, description="destination name")
    schedule: ScheduleIn | None = Field(default=None, description="a new schedule")
    timezone: Annotated[str | None, AfterValidator(_check_timezone)] = Field(
        default=None, max_length=64, description="IANA time zone"
    )
    mode: RoutineMode | None = Field(default=None, description="arrive_by or depart_at")
    enabled: bool | None = Field(default=None, description="false stops it at once (a waiting occurrence is skipped)")
    start_date: BodyDate | None = Field(default=None, description="first local date (inclusive)")
    end_date: BodyDate | None = Field(default=None, description="last local date (inclusive)")
    label: Label | None = Field(default=None, description="a name for people")
    force: bool = Field(default=False, description=FORCE_DOC)


class RoutineRead(BaseModel):
    id: int = Field(description="routine id")
    chair_id: int = Field(description="the chair it sends")
    destination: str = Field(description="destination name on the chair's floor plan")
    schedule: ScheduleOut = Field(description="when it runs")
    timezone: str = Field(description="IANA time zone the schedule is read in")
    mode: RoutineMode = Field(description="arrive_by (be there at the time) or depart_at (set off at the time)")
    enabled: bool = Field(description="whether it runs")
    start_date: dt.date | None = Field(description="first local date it runs on (inclusive)")
    end_date: dt.date | None = Field(description="last local date it runs on (inclusive)")
    label: str | None = Field(description="a name for people")
    next_run_at: dt.datetime | None = Field(
        description="the next occurrence's scheduled time (for arrive_by: the arrival time), ISO 8601 with the "
        "routine's UTC offset; null when disabled or no occurrence is left"
    )
    expected_departure: dt.datetime | None = Field(
        description="when the chair is expected to set off for that occurrence, ISO 8601 with offset"
    )
    eta_s: float | None = Field(
        description="pre-flight estimate of the trip from the chair's latest pose, wall-clock seconds"
    )
    eta_problem: str | None = Field(description="why there is no estimate (e.g. no route from the chair's pose)")
    margin_s: float = Field(description="extra seconds an arrive_by routine sets off early (ARRIVE_BY_MARGIN_S)")
    revision: int = Field(description="bumped on every change")
    created_at: dt.datetime = Field(description="when it was created (UTC)")
    updated_at: dt.datetime = Field(description="when it was last changed (UTC)")
    note: str | None = Field(
        default=None,
        description="only in the answer to the POST or PATCH that set the schedule: what happens to a local "
        "time that falls in a DST gap (does not exist) or overlap (happens twice) within the coming year, e.g. "
        "'01:30 does not exist on 2027-03-28 in Europe/London; it will run at 02:30'; null otherwise",
    )


class DuplicateRoutine(BaseModel):
    """409: the chair already has an enabled routine at one of the same minutes — or, without `routine_id`,
    the change conflicted with another made at the same moment (read the current state and try again)."""

    detail: str = Field(description="which routine, at what time, and when both would run; or what conflicted")
    routine_id: int | None = Field(default=None, description="the existing routine: edit or delete it instead "
                                   "(absent when the conflict was with a change made at the same moment)")


class SkipRequest(BaseModel):
    model_config = _STRICT

    date: BodyDate = Field(description="local date (in the routine's time zone) whose occurrence is skipped")
    time: TimeOfDay | None = Field(
        default=None, description="only the occurrence at this local time 'HH:MM'; omitted = every one that day"
    )
    note: Reason | None = Field(default=None, description="why, for people")


class SkipRead(BaseModel):
    routine_id: int = Field(description="the routine")
    date: dt.date = Field(description="local date skipped")
    time: str | None = Field(description="local time skipped, or null: the whole day")
    note: str | None = Field(description="why")
    skipped: list[dt.datetime] = Field(description="the scheduled times skipped, ISO 8601 with offset")


class RunAccepted(BaseModel):
    routine_id: int = Field(description="the routine")
    occurrence_id: int = Field(description="the occurrence recorded for this run")
    trip_id: int = Field(description="the trip started; follow it at GET /trips/{trip_id}")
    trip_url: str = Field(description="path of the trip resource")


class AgendaItem(BaseModel):
    routine_id: int = Field(description="the routine")
    routine_name: str = Field(description="its label, or 'routine <id>'")
    label: str | None = Field(description="the routine's label")
    chair_id: int = Field(description="the chair")
    destination: str = Field(description="destination name")
    mode: RoutineMode = Field(description="arrive_by or depart_at")
    scheduled_at: dt.datetime = Field(
        description="the occurrence's scheduled time (for arrive_by: the arrival time), with the agenda's offset"
    )
    expected_departure: dt.datetime = Field(description="when the chair sets off (planned), with offset")
    outcome: str = Field(
        description="planned (still to come), pending (due now), waiting (chair busy/stopped, retried until the "
        "grace period ends), trip (a trip was made: see trip_status), skipped, missed"
    )
    reason: str | None = Field(
        description="why there was no trip: skipped, routine disabled, routine deleted, chair busy, chair "
        "stopped, chair offline, service down, cannot run; for waiting: what it waits for"
    )
    detail: str | None = Field(description="the reason in words")
    occurrence_id: int | None = Field(description="the recorded occurrence (null for ones still to come)")
    manual: bool = Field(description="true for a POST /routines/{id}/run")
    trip_id: int | None = Field(description="the trip it made")
    trip_status: TripStatus | None = Field(description="how that trip stands or ended")
    trip_reason: str | None = Field(description="why the trip failed or was cancelled")
    trip_started_at: dt.datetime | None = Field(description="when the chair started moving (UTC)")
    trip_finished_at: dt.datetime | None = Field(description="when the trip ended (UTC)")


class Agenda(BaseModel):
    date: dt.date = Field(description="the local day")
    timezone: str = Field(description="the IANA time zone the day is read in")
    items: list[AgendaItem] = Field(description="that day's occurrences of every routine, in time order (a page)")
    limit: int = Field(description="page size asked for")
    offset: int = Field(description="occurrences skipped before this page")
    has_more: bool = Field(description="whether more occurrences follow this page")
    next_offset: int | None = Field(
        description="the offset of the next page; null when this is the last, or when the next would start past "
        "the window (`offset` + `limit` at most AGENDA_WINDOW, 2,000 occurrences: then `has_more` is still true, "
        "and the rest of the day is read a chair at a time)"
    )


OUTCOME_OF_STATUS = {
    OccurrenceStatus.PENDING.value: "pending",
    OccurrenceStatus.WAITING.value: "waiting",
    OccurrenceStatus.STARTED.value: "trip",
    OccurrenceStatus.SKIPPED.value: "skipped",
    OccurrenceStatus.MISSED.value: "missed",
}
