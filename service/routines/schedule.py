"""Schedule arithmetic: a routine's schedule as an APScheduler 3 trigger, and its occurrences.

All calendar and time-zone arithmetic is APScheduler's (``CronTrigger``/``DateTrigger``/``OrTrigger``
with a ``zoneinfo.ZoneInfo``); this module only turns the routine's JSON into triggers, walks them, and
applies two rules on top:

* A wall-clock time fires at most once a day. When clocks go back, APScheduler 3 yields a repeated
  local time twice (01:30 BST, then 01:30 GMT); the second instance is dropped. When clocks go forward,
  a time that does not exist that day (01:30 in London on the last Sunday of March) fires once, an hour
  later by the wall clock (02:30 BST), as APScheduler computes it.
* Cron strings are read the standard crontab way: weekday 0 and 7 are Sunday (APScheduler 3 takes 0 as
  Monday, so the weekday field is rewritten to names first), and when both day-of-month and weekday are
  restricted the routine runs when either matches.

Every datetime returned is timezone-aware UTC; callers convert to the routine's zone for display.
"""

from __future__ import annotations

import datetime as dt
import functools
import json
import re
from collections.abc import Iterator
from dataclasses import dataclass
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from apscheduler.triggers.base import BaseTrigger
from apscheduler.triggers.combining import OrTrigger
from apscheduler.triggers.cron import CronTrigger
from apscheduler.triggers.date import DateTrigger

WEEKDAYS = ("mon", "tue", "wed", "thu", "fri", "sat", "sun")  # APScheduler's names, Monday first
_CRON_WEEKDAYS = ("sun", "mon", "tue", "wed", "thu", "fri", "sat")  # crontab numbering: 0 (and 7) = Sunday
_TIME_RE = re.compile(r"^([01]?\d|2[0-3]):([0-5]\d)$")
# A routine walks at most this many occurrences in one go (agenda of one day, catch-up after downtime).
MAX_OCCURRENCES = 2000


def zone(name: str) -> ZoneInfo:
    """The IANA zone ``name``; ValueError with a readable message when it is unknown."""
    try:
        return ZoneInfo(name)
    except (ZoneInfoNotFoundError, ValueError, TypeError):
        raise ValueError(f"unknown time zone {name!r}: use an IANA name such as 'Europe/London'") from None


def parse_time(text: str) -> tuple[int, int]:
    """``"12:00"`` → (12, 0); ValueError for anything but a 24-hour HH:MM time of day."""
    match = _TIME_RE.match(text.strip())
    if match is None:
        raise ValueError(f"{text!r} is not a time of day: use HH:MM from 00:00 to 23:59 (24-hour, local time)")
    return int(match.group(1)), int(match.group(2))


def normalize_time(text: str) -> str:
    hour, minute = parse_time(text)
    return f"{hour:02d}:{minute:02d}"


_FULL_DAY_NAMES = ("monday", "tuesday", "wednesday", "thursday", "friday", "saturday", "sunday")


def normalize_day(text: str) -> str:
    """``"Mon"``/``"monday"`` → ``"mon"``; ValueError for anything else."""
    day = text.strip().lower()
    if day in WEEKDAYS:
        return day
    if day in _FULL_DAY_NAMES:
        return WEEKDAYS[_FULL_DAY_NAMES.index(day)]
    raise ValueError(f"{text!r} is not a weekday: use one of {', '.join(WEEKDAYS)}")


@dataclass(frozen=True)
class Schedule:
    """Exactly one of ``at`` (once), ``times`` (+ optional ``days``), ``cron``."""

    at: dt.datetime | None = None  # aware once stored; naive input is read in the routine's zone
    times: tuple[str, ...] = ()
    days: tuple[str, ...] = ()
    cron: str | None = None

    @property
    def kind(self) -> str:
        if self.at is not None:
            return "at"
        return "cron" if self.cron is not None else "times"

    @property
    def recurring(self) -> bool:
        return self.at is None

    def to_json(self) -> str:
        if self.at is not None:
            return json.dumps({"at": self.at.isoformat()})
        if self.cron is not None:
            return json.dumps({"cron": self.cron})
        body: dict[str, list[str]] = {"times": list(self.times)}
        if self.days:
            body["days"] = list(self.days)
        return json.dumps(body)

    @classmethod
    def from_json(cls, text: str) -> Schedule:
        data = json.loads(text)
        if "at" in data:
            return cls(at=dt.datetime.fromisoformat(data["at"]))
        if "cron" in data:
            return cls(cron=data["cron"])
        return cls(times=tuple(data["times"]), days=tuple(data.get("days") or ()))


def localize(moment: dt.datetime, tz: ZoneInfo) -> dt.datetime:
    """A naive wall-clock time in ``tz`` made aware (by APScheduler); aware times are kept as they are."""
    if moment.tzinfo is not None:
        return moment
    return DateTrigger(run_date=moment, timezone=tz).run_date


def _cron_weekday_number(token: str) -> int:
    token = token.strip().lower()
    if token.isdigit():
        number = int(token)
        if not 0 <= number <= 7:
            raise ValueError(f"weekday {token!r} is out of range 0-7 (0 and 7 are Sunday)")
        return number
    if token[:3] in _CRON_WEEKDAYS and len(token) >= 3:
        return _CRON_WEEKDAYS.index(token[:3])
    raise ValueError(f"weekday {token!r} is not a number 0-7 or a name sun-sat")


def cron_weekdays(field: str) -> str:
    """A crontab weekday field (0/7 = Sunday) as APScheduler 3 weekday names, e.g. ``"1-5"`` → mon..fri."""
    field = field.strip().lower()
    if field in ("*", "?"):
        return "*"
    days: set[int] = set()
    for part in field.split(","):
        base, slash, step_text = part.partition("/")
        step = 1
        if slash:
            if not step_text.isdigit() or int(step_text) < 1:
                raise ValueError(f"weekday step {step_text!r} must be a positive whole number")
            step = int(step_text)
        if base == "*":
            low, high = 0, 6
        elif "-" in base:
            first, _, last = base.partition("-")
            low, high = _cron_weekday_number(first), _cron_weekday_number(last)
            if low > high:
                raise ValueError(f"weekday range {base!r} runs backwards")
        else:
            low = _cron_weekday_number(base)
            high = 6 if slash else low
        days.update(day % 7 for day in range(low, high + 1, step))
    return ",".join(name for name in WEEKDAYS if _CRON_WEEKDAYS.index(name) in days)


def _date_bounds(
    tz: ZoneInfo, start_date: dt.date | None, end_date: dt.date | None
) -> tuple[dt.datetime | None, dt.datetime | None]:
    start = dt.datetime.combine(start_date, dt.time(0, 0), tzinfo=tz) if start_date else None
    end = dt.datetime.combine(end_date, dt.time(23, 59, 59, 999999), tzinfo=tz) if end_date else None
    return start, end


def cron_trigger(
    expression: str, tz: ZoneInfo, start_date: dt.date | None = None, end_date: dt.date | None = None
) -> BaseTrigger:
    """A standard 5-field crontab string as a trigger; ValueError (APScheduler's message) when rejected."""
    fields = expression.split()
    if len(fields) != 5:
        raise ValueError(f"a cron string has 5 fields (minute hour day month weekday), got {len(fields)}")
    minute, hour, day, month, weekday = fields
    start, end = _date_bounds(tz, start_date, end_date)
    common = {"minute": minute, "hour": hour, "month": month, "second": 0, "timezone": tz}
    common |= {"start_date": start, "end_date": end}
    weekday_names = cron_weekdays(weekday)
    if day not in ("*", "?") and weekday_names != "*":
        # crontab: "if both fields are restricted, the command runs when either field matches".
        return OrTrigger(
            [CronTrigger(day=day, day_of_week="*", **common), CronTrigger(day="*", day_of_week=weekday_names, **common)]
        )
    return CronTrigger(day=day if day != "?" else "*", day_of_week=weekday_names, **common)


@functools.lru_cache(maxsize=1024)
def _trigger(schedule_json: str, tz_name: str, start_date: dt.date | None, end_date: dt.date | None) -> BaseTrigger:
    schedule = Schedule.from_json(schedule_json)
    tz = zone(tz_name)
    if schedule.at is not None:
        return DateTrigger(run_date=localize(schedule.at, tz), timezone=tz)
    if schedule.cron is not None:
        return cron_trigger(schedule.cron, tz, start_date, end_date)
    start, end = _date_bounds(tz, start_date, end_date)
    days = ",".join(schedule.days) if schedule.days else "*"
    triggers: list[BaseTrigger] = []
    for text in schedule.times:
        hour, minute = parse_time(text)
        triggers.append(
            CronTrigger(
                day_of_week=days, hour=hour, minute=minute, second=0, timezone=tz, start_date=start, end_date=end
            )
        )
    return triggers[0] if len(triggers) == 1 else OrTrigger(triggers)


def build_trigger(
    schedule: Schedule, tz_name: str, start_date: dt.date | None = None, end_date: dt.date | None = None
) -> BaseTrigger:
    """The APScheduler trigger of ``schedule`` read in ``tz_name``, limited to the local dates given."""
    return _trigger(schedule.to_json(), tz_name, start_date, end_date)


def is_repeated_instance(moment: dt.datetime, tz: ZoneInfo) -> bool:
    """True for the second of two instants that show the same wall-clock time (clocks going back)."""
    local = moment.astimezone(tz)
    return local.fold == 1 and local.replace(fold=0).utcoffset() != local.utcoffset()


@dataclass(frozen=True)
class Occurrences:
    """Walks a routine's occurrences; every instant returned is aware UTC."""

    trigger: BaseTrigger
    tz: ZoneInfo
    recurring: bool

    @classmethod
    def of(
        cls, schedule: Schedule, tz_name: str, start_date: dt.date | None = None, end_date: dt.date | None = None
    ) -> Occurrences:
        return cls(build_trigger(schedule, tz_name, start_date, end_date), zone(tz_name), schedule.recurring)

    def _settle(self, fire: dt.datetime | None, not_before: dt.datetime | None) -> dt.datetime | None:
        for _ in range(8):
            if fire is None:
                return None
            instant = fire.astimezone(dt.UTC)
            if not_before is not None and instant < not_before:
                return None  # a one-shot whose time has passed
            if not (self.recurring and is_repeated_instance(instant, self.tz)):
                return instant
            fire = self.trigger.get_next_fire_time(fire, fire)
        return None

    def first_at_or_after(self, moment: dt.datetime) -> dt.datetime | None:
        """The first occurrence at or after ``moment``, or None when there is none."""
        local = moment.astimezone(self.tz)
        return self._settle(self.trigger.get_next_fire_time(None, local), moment)

    def next_after(self, occurrence: dt.datetime) -> dt.datetime | None:
        """The occurrence following ``occurrence`` (itself an occurrence), or None."""
        local = occurrence.astimezone(self.tz)
        following = self._settle(self.trigger.get_next_fire_time(local, local), None)
        if following is not None and following <= occurrence:  # never go backwards
            return self.first_at_or_after(occurrence + dt.timedelta(seconds=1))
        return following

    def between(self, start: dt.datetime, end: dt.datetime, limit: int = MAX_OCCURRENCES) -> Iterator[dt.datetime]:
        """Occurrences in [start, end), in time order, at most ``limit`` of them."""
        occurrence = self.first_at_or_after(start)
        count = 0
        while occurrence is not None and occurrence < end and count < limit:
            yield occurrence
            count += 1
            occurrence = self.next_after(occurrence)


def departure(planned: dt.datetime, arrive_by: bool, eta_s: float | None, margin_s: float) -> dt.datetime:
    """When the chair sets off for an occurrence scheduled at ``planned``.

    ``depart_at``: at ``planned``. ``arrive_by``: earlier by the estimated trip time plus the margin (an
    absolute duration, so it is subtracted from the instant, not from the wall clock).
    """
    if not arrive_by:
        return planned
    return planned - dt.timedelta(seconds=(eta_s or 0.0) + margin_s)


def local_day_bounds(day: dt.date, tz: ZoneInfo) -> tuple[dt.datetime, dt.datetime]:
    """[start, end) of the local calendar day ``day`` in ``tz``, as UTC instants (23 h or 25 h on DST days)."""
    start = dt.datetime.combine(day, dt.time(0, 0), tzinfo=tz).astimezone(dt.UTC)
    end = dt.datetime.combine(day + dt.timedelta(days=1), dt.time(0, 0), tzinfo=tz).astimezone(dt.UTC)
    return start, end
