"""REST schemas of routines, skips and the agenda."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, field_validator, model_validator

from service.routines.models import OccurrenceStatus, RoutineMode
from service.routines.schedule import WEEKDAYS, cron_trigger, normalize_day, normalize_time, zone
from service.trips.models import TripStatus

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)

TimeOfDay = Annotated[str, AfterValidator(normalize_time)]
Weekday = Annotated[str, AfterValidator(normalize_day)]


def _check_timezone(value: str | None) -> str | None:
    if value is not None:
        zone(value)
    return value


class ScheduleIn(BaseModel):
    """When a routine runs: give exactly one of `at`, `times` (with optional `days`) or `cron`."""

    model_config = _STRICT

    at: dt.datetime | None = Field(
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
        description="weekdays for `times` (mon, tue, wed, thu, fri, sat, sun); omitted = every day",
        examples=[["mon", "tue", "wed", "thu", "fri"]],
    )
    cron: str | None = Field(
        default=None,
        min_length=1,
        max_length=200,
        description="standard 5-field crontab 'minute hour day-of-month month weekday' in the routine's time "
        "zone; weekday 0 and 7 are Sunday, 1-5 Monday to Friday",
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


class RoutineCreate(BaseModel):
    """Take a chair to a destination on a schedule."""

    model_config = _STRICT

    chair_id: int = Field(description="the chair to send")
    destination: str = Field(
        min_length=1, max_length=200, description="destination name on the chair's floor plan (case-insensitive)"
    )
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
    start_date: dt.date | None = Field(default=None, description="first local date it runs on (inclusive)")
    end_date: dt.date | None = Field(default=None, description="last local date it runs on (inclusive)")
    label: str | None = Field(default=None, max_length=200, description="a name for people, e.g. 'Lunch'")


class RoutinePatch(BaseModel):
    """Fields to change; the schedule takes effect at once. `null` clears label, start_date, end_date."""

    model_config = _STRICT

    chair_id: int | None = Field(default=None, description="the chair to send")
    destination: str | None = Field(default=None, min_length=1, max_length=200, description="destination name")
    schedule: ScheduleIn | None = Field(default=None, description="a new schedule")
    timezone: Annotated[str | None, AfterValidator(_check_timezone)] = Field(
        default=None, max_length=64, description="IANA time zone"
    )
    mode: RoutineMode | None = Field(default=None, description="arrive_by or depart_at")
    enabled: bool | None = Field(default=None, description="false stops it at once (a waiting occurrence is skipped)")
    start_date: dt.date | None = Field(default=None, description="first local date (inclusive)")
    end_date: dt.date | None = Field(default=None, description="last local date (inclusive)")
    label: str | None = Field(default=None, max_length=200, description="a name for people")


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


class SkipRequest(BaseModel):
    model_config = _STRICT

    date: dt.date = Field(description="local date (in the routine's time zone) whose occurrence is skipped")
    time: TimeOfDay | None = Field(
        default=None, description="only the occurrence at this local time 'HH:MM'; omitted = every one that day"
    )
    note: str | None = Field(default=None, max_length=500, description="why, for people")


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
    next_offset: int | None = Field(description="the offset of the next page, or null when this is the last")


OUTCOME_OF_STATUS = {
    OccurrenceStatus.PENDING.value: "pending",
    OccurrenceStatus.WAITING.value: "waiting",
    OccurrenceStatus.STARTED.value: "trip",
    OccurrenceStatus.SKIPPED.value: "skipped",
    OccurrenceStatus.MISSED.value: "missed",
}
