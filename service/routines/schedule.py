"""Schedule arithmetic: a routine's schedule as an APScheduler 3 trigger, and its occurrences.

All calendar and time-zone arithmetic is APScheduler's (``CronTrigger``/``DateTrigger``/``OrTrigger``
with a ``zoneinfo.ZoneInfo``); this module only turns the routine's JSON into triggers, walks them, and
applies two rules on top:

* A wall-clock time fires at most once a day. When clocks go back, APScheduler 3 yields a repeated
  local time twice (01:30 BST, then 01:30 GMT); the second instance is dropped, however many there are
  in the repeated hour. When clocks go forward, a time that does not exist that day (01:30 in London on
  the last Sunday of March) fires once, an hour later by the wall clock (02:30 BST), as APScheduler
  computes it — only the first such time of a trigger, though: APScheduler goes on from there, so
  01:15 and 01:45 of a ``*/15 1 * * *`` are not run that day. ``dst_note`` states what will happen.
* Combined triggers (several ``times``, or crontab's day-of-month *or* weekday) fire at the earliest
  instant of their parts. (APScheduler's ``OrTrigger`` takes the smallest wall-clock value, ignoring
  the fold, so in the repeated hour 01:00 GMT "came before" 01:15 BST and the BST times were lost.)
* Cron strings are read the standard crontab way: weekday 0 and 7 are Sunday (APScheduler 3 takes 0 as
  Monday, so the weekday field is rewritten to names first), and when both day-of-month and weekday are
  restricted the routine runs when either matches. A string whose days of the month fall in none of its
  months (``0 0 31 2,4,6,9,11 *``) is refused as it is built, told from 28 years of calendar rather than by
  searching to 9999; with a weekday too, only the weekday half is kept.

Every datetime returned is timezone-aware UTC; callers convert to the routine's zone for display.
"""

from __future__ import annotations

import datetime as dt
import functools
import json
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from apscheduler.triggers.base import BaseTrigger
from apscheduler.triggers.combining import OrTrigger
from apscheduler.triggers.cron import CronTrigger
from apscheduler.triggers.date import DateTrigger

from floorplans.limits import excerpt

WEEKDAYS = ("mon", "tue", "wed", "thu", "fri", "sat", "sun")  # APScheduler's names, Monday first
_CRON_WEEKDAYS = ("sun", "mon", "tue", "wed", "thu", "fri", "sat")  # crontab numbering: 0 (and 7) = Sunday
_TIME_RE = re.compile(r"^([01]?\d|2[0-3]):([0-5]\d)$")
# A routine walks at most this many occurrences in one go (agenda of one day, catch-up after downtime).
MAX_OCCURRENCES = 2000


def zone(name: str) -> ZoneInfo:
    """The IANA zone ``name``; ValueError with a readable message when it is unknown."""
    try:
        return ZoneInfo(name)
    except (ZoneInfoNotFoundError, ValueError, TypeError, OSError):  # OSError: a name too long for a file name
        raise ValueError(f"unknown time zone {excerpt(name)}: use an IANA name such as 'Europe/London'") from None


def parse_time(text: str) -> tuple[int, int]:
    """``"12:00"`` → (12, 0); ValueError for anything but a 24-hour HH:MM time of day."""
    match = _TIME_RE.match(text.strip())
    if match is None:
        raise ValueError(f"{excerpt(text)} is not a time of day: use HH:MM from 00:00 to 23:59 (24-hour, local time)")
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
    raise ValueError(f"{excerpt(text)} is not a weekday: use one of {', '.join(WEEKDAYS)}")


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
    aware: dt.datetime = DateTrigger(run_date=moment, timezone=tz).run_date
    return aware


class EarliestOf(OrTrigger):  # type: ignore[misc]  # APScheduler has no type information
    """``OrTrigger`` comparing its parts' fire times as instants, not as wall-clock values."""

    __slots__ = ()

    def get_next_fire_time(self, previous_fire_time: dt.datetime | None, now: dt.datetime) -> dt.datetime | None:
        fire_times = [trigger.get_next_fire_time(previous_fire_time, now) for trigger in self.triggers]
        found = [fire_time for fire_time in fire_times if fire_time is not None]
        return min(found, key=lambda fire_time: fire_time.astimezone(dt.UTC)) if found else None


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


#: Whether a cron string's days of the month fall in its months at all is looked up in these 28 years: they
#: hold every calendar a month can have (the 1st on each weekday, February with 28 and with 29 days: 2000 is
#: a leap year). A cron string names only minutes, hours, days, months and weekdays, so one that matches no
#: time in them matches none ever — found by walking 28 years (about a millisecond) instead of every year
#: up to 9999 (seconds), the walk APScheduler makes for such a trigger on each call.
_EVERY_CALENDAR = (dt.datetime(2000, 1, 1, tzinfo=dt.UTC), dt.datetime(2027, 12, 31, 23, 59, 59, tzinfo=dt.UTC))


def _days_fall_in_months(day: str, month: str) -> bool:
    """Whether the day-of-month field ``day`` names a date of some month of the field ``month``."""
    first, last = _EVERY_CALENDAR
    trigger = CronTrigger(day=day, month=month, hour=0, minute=0, second=0, timezone=dt.UTC, start_date=first,
                          end_date=last)
    return trigger.get_next_fire_time(None, first) is not None


def cron_trigger(
    expression: str, tz: ZoneInfo, start_date: dt.date | None = None, end_date: dt.date | None = None
) -> BaseTrigger:
    """A standard 5-field crontab string as a trigger; ValueError (APScheduler's message) when rejected, or
    when the string never fires (no month it names has a day it names, as ``0 0 31 2,4,6,9,11 *``)."""
    fields = expression.split()
    if len(fields) != 5:
        raise ValueError(f"a cron string has 5 fields (minute hour day month weekday), got {len(fields)}")
    minute, hour, day, month, weekday = fields
    start, end = _date_bounds(tz, start_date, end_date)
    common = {"minute": minute, "hour": hour, "month": month, "second": 0, "timezone": tz}
    common |= {"start_date": start, "end_date": end}
    weekday_names = cron_weekdays(weekday)
    day = "*" if day == "?" else day
    CronTrigger(day=day, day_of_week=weekday_names, **common)  # APScheduler's own checks of every field first
    if day != "*" and not _days_fall_in_months(day, month):
        if weekday_names == "*":
            raise ValueError(f"it never fires: no day {day!r} falls in the months {month!r}")
        # Only the weekday can match (crontab's "either"): the day's half would walk to 9999 on every call.
        return CronTrigger(day="*", day_of_week=weekday_names, **common)
    if day != "*" and weekday_names != "*":
        # crontab: "if both fields are restricted, the command runs when either field matches".
        return EarliestOf(
            [CronTrigger(day=day, day_of_week="*", **common), CronTrigger(day="*", day_of_week=weekday_names, **common)]
        )
    return CronTrigger(day=day, day_of_week=weekday_names, **common)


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
    return triggers[0] if len(triggers) == 1 else EarliestOf(triggers)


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
        # Past every repeated instance of the hour clocks go back (up to one a minute): a cap that gave up
        # sooner would end the routine for good, as "no occurrence left".
        for _ in range(MAX_OCCURRENCES):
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


def spread_fire_times(departures: Mapping[int, dt.datetime], lead: dt.timedelta, spacing: dt.timedelta,
                      max_lead: dt.timedelta) -> dict[int, dt.datetime]:
    """When to make each routine's trip (id → departure given): ``lead`` before its departure, or earlier
    where departures crowd, so that no two are made less than ``spacing`` apart (the pre-flight workers'
    pace) — from the last departure backwards, as a dispatcher books a burst of jobs, each at most
    ``max_lead`` before its departure. Ties go in id order."""
    fires: dict[int, dt.datetime] = {}
    following: dt.datetime | None = None
    for routine_id, departs in sorted(departures.items(), key=lambda item: (item[1], item[0]), reverse=True):
        fire = departs - lead
        if following is not None and spacing > dt.timedelta(0):
            fire = max(min(fire, following - spacing), departs - max(lead, max_lead))
        fires[routine_id] = fire
        following = fire
    return fires


def local_day_bounds(day: dt.date, tz: ZoneInfo) -> tuple[dt.datetime, dt.datetime]:
    """[start, end) of the local calendar day ``day`` in ``tz``, as UTC instants (23 h or 25 h on DST days)."""
    start = dt.datetime.combine(day, dt.time(0, 0), tzinfo=tz).astimezone(dt.UTC)
    end = dt.datetime.combine(day + dt.timedelta(days=1), dt.time(0, 0), tzinfo=tz).astimezone(dt.UTC)
    return start, end


# ----- two routines of one chair at the same minute ---------------------------------------------------

#: Two routines are compared over this long from the later of their first occurrences.
CLASH_HORIZON = dt.timedelta(days=14)


def _minute(moment: dt.datetime) -> dt.datetime:
    return moment.replace(second=0, microsecond=0)


def first_clash(
    one: Occurrences, other: Occurrences, now: dt.datetime, horizon: dt.timedelta = CLASH_HORIZON
) -> dt.datetime | None:
    """The first occurrence of ``other`` in the same minute as one of ``one``'s, or None.

    Both are walked from ``now`` over ``horizon`` from the later of their first occurrences (so two routines
    starting next July are compared in July), in step, stopping at the first shared minute.
    """
    first_one, first_other = one.first_at_or_after(now), other.first_at_or_after(now)
    if first_one is None or first_other is None:
        return None
    start = _minute(max(first_one, first_other))
    mine, theirs = one.between(start, start + horizon), other.between(start, start + horizon)
    a, b = next(mine, None), next(theirs, None)
    while a is not None and b is not None:
        if _minute(a) == _minute(b):
            return b
        if _minute(a) < _minute(b):
            a = next(mine, None)
        else:
            b = next(theirs, None)
    return None


def cadence(schedule: Schedule) -> str:
    """How often a schedule runs, for messages: 'every day', 'on mon, fri', "by cron '0 12 * * 1-5'", 'once'."""
    if schedule.at is not None:
        return "once"
    if schedule.cron is not None:
        return f"by cron {schedule.cron!r}"
    if not schedule.days or len(schedule.days) == len(WEEKDAYS):
        return "every day"
    return f"on {', '.join(schedule.days)}"


# ----- local times in a DST gap or overlap ------------------------------------------------------------

#: How far ahead (days) a schedule is looked over for local times that do not exist or happen twice.
DST_HORIZON_DAYS = 366
#: The scheduler's own occurrences this close to a clock change are compared with the times asked for.
_AROUND = dt.timedelta(hours=3)
#: More times than this in one gap or overlap are summed up as a range.
_LISTED = 4


@functools.lru_cache(maxsize=256)
def _transitions(tz_name: str, day: dt.date) -> tuple[tuple[dt.datetime, dt.timedelta, dt.timedelta], ...]:
    """(instant UTC, offset before, offset after) of every change of ``tz_name``'s UTC offset in the
    DST_HORIZON_DAYS from ``day``: a day-by-day scan, then bisection to the second."""
    tz = zone(tz_name)

    def offset(timestamp: int) -> dt.timedelta:
        offset = dt.datetime.fromtimestamp(timestamp, tz).utcoffset()
        assert offset is not None
        return offset

    found = []
    low = int(dt.datetime.combine(day, dt.time(), tzinfo=dt.UTC).timestamp())
    for _ in range(DST_HORIZON_DAYS):
        high = low + 86_400
        before, after = offset(low), offset(high)
        if before != after:
            start, end = low, high
            while end - start > 1:
                middle = (start + end) // 2
                start, end = (middle, end) if offset(middle) == before else (start, middle)
            found.append((dt.datetime.fromtimestamp(end, dt.UTC), before, offset(end)))
        low = high
    return tuple(found)


def _clock(wall: dt.datetime) -> str:
    return wall.strftime("%H:%M" if wall.second == 0 else "%H:%M:%S")


def _wall(moment: dt.datetime, tz: ZoneInfo) -> dt.datetime:
    """The naive local wall-clock time of an instant."""
    return moment.astimezone(dt.UTC).astimezone(tz).replace(tzinfo=None)


def _listing(texts: list[str]) -> str:
    if len(texts) > _LISTED:
        return f"{len(texts)} times from {texts[0]} to {texts[-1]}"
    return texts[0] if len(texts) == 1 else f"{', '.join(texts[:-1])} and {texts[-1]}"


def _asked_walls(
    schedule: Schedule, start_date: dt.date | None, end_date: dt.date | None, low: dt.datetime, high: dt.datetime
) -> list[dt.datetime]:
    """The naive wall-clock times in [low, high) that ``schedule`` asks for: its trigger read in UTC, which
    has no clock changes, so every time it names exists exactly once."""
    walk = Occurrences.of(schedule, "UTC", start_date, end_date)
    return [m.replace(tzinfo=None) for m in walk.between(low.replace(tzinfo=dt.UTC), high.replace(tzinfo=dt.UTC))]


def _gap_note(
    schedule: Schedule, tz_name: str, dates: tuple[dt.date | None, dt.date | None], change: dt.datetime,
    before: dt.timedelta, after: dt.timedelta, now: dt.datetime,
) -> str | None:
    """Clocks go forward at ``change``: the asked-for times in the skipped hour, and what the scheduler does."""
    tz = zone(tz_name)
    naive = change.replace(tzinfo=None)
    missing = _asked_walls(schedule, *dates, naive + before, naive + after)
    if not missing:
        return None
    low, high = max(now, change - _AROUND), change + _AROUND
    # The scheduler's occurrences near the change, walked as it walks them; those that are not an asked-for
    # time that exists are where the missing ones went.
    actual = list(Occurrences.of(schedule, tz_name, *dates).between(low, high))
    existing = {
        wall.replace(tzinfo=tz).astimezone(dt.UTC)
        for wall in _asked_walls(schedule, *dates, _wall(low, tz), _wall(high, tz))
        if wall not in missing
    }
    moved = [_clock(_wall(moment, tz)) for moment in actual if moment not in existing]
    one = len(missing) == 1
    head = f"{_listing([_clock(w) for w in missing])} {'does' if one else 'do'} not exist on " \
           f"{missing[0].date().isoformat()} in {tz_name}"
    if len(moved) == len(missing):
        return f"{head}; it will run at {moved[0]}" if one else f"{head}; they will run at {_listing(moved)}"
    if not moved:
        following = next((moment for moment in actual if moment >= change), None)
        then = "" if following is None else f" (the next run is at {_clock(_wall(following, tz))})"
        return f"{head}; {'it' if one else 'they'} will not run that day{then}"
    times = "once" if len(moved) == 1 else "twice" if len(moved) == 2 else f"{len(moved)} times"
    return f"{head}; instead it will run {times}, at {_listing(moved)}"


def _overlap_note(
    schedule: Schedule, tz_name: str, dates: tuple[dt.date | None, dt.date | None], change: dt.datetime,
    before: dt.timedelta, after: dt.timedelta, now: dt.datetime,
) -> str | None:
    """Clocks go back at ``change``: the asked-for times in the repeated hour, and which instance runs."""
    tz = zone(tz_name)
    naive = change.replace(tzinfo=None)
    repeated = _asked_walls(schedule, *dates, naive + after, naive + before)
    if not repeated:
        return None
    low, high = max(now, change - (before - after) - _AROUND), change + _AROUND
    actual = set(Occurrences.of(schedule, tz_name, *dates).between(low, high))
    first_name = repeated[0].replace(tzinfo=tz, fold=0).tzname()
    second_name = repeated[0].replace(tzinfo=tz, fold=1).tzname()
    outcomes: dict[str, list[str]] = {}
    for wall in repeated:
        ran = (wall.replace(tzinfo=tz, fold=0).astimezone(dt.UTC) in actual,
               wall.replace(tzinfo=tz, fold=1).astimezone(dt.UTC) in actual)
        outcome = {(True, False): "first", (False, True): "second", (True, True): "both"}.get(ran, "none")
        outcomes.setdefault(outcome, []).append(_clock(wall))
    one = len(repeated) == 1
    head = f"{_listing([_clock(w) for w in repeated])} {'happens' if one else 'happen'} twice on " \
           f"{repeated[0].date().isoformat()} in {tz_name} ({first_name}, then {second_name})"
    phrases = {
        "first": f"will run once, at the first ({first_name})",
        "second": f"will run once, at the second ({second_name})",
        "both": f"will run twice, at both ({first_name} and {second_name})",
        "none": "will not run that day",
    }
    if len(outcomes) == 1:
        [(outcome, _)] = outcomes.items()
        if one and outcome in ("first", "second"):
            name = first_name if outcome == "first" else second_name
            return f"{head}; it will run once, at the {outcome} ({repeated[0]:%H:%M} {name})"
        return f"{head}; {'it' if one else 'they'} {phrases[outcome]}"
    return f"{head}; " + "; ".join(f"{_listing(times)} {phrases[outcome]}" for outcome, times in outcomes.items())


def _at_note(asked: dt.datetime, stored: dt.datetime, tz_name: str) -> str | None:
    """A one-shot's naive wall-clock time that does not exist or happens twice, and when it runs instead."""
    tz = zone(tz_name)
    wall = asked.replace(tzinfo=None)
    run = stored.astimezone(dt.UTC).astimezone(tz)
    day = wall.date().isoformat()
    if _wall(wall.replace(tzinfo=tz), tz) != wall:
        when = _clock(run.replace(tzinfo=None))
        when += "" if run.date() == wall.date() else f" on {run.date().isoformat()}"
        return f"{_clock(wall)} does not exist on {day} in {tz_name}; it will run at {when}"
    first, second = wall.replace(tzinfo=tz, fold=0), wall.replace(tzinfo=tz, fold=1)
    if first.utcoffset() == second.utcoffset():
        return None
    which, name = ("first", first.tzname()) if run == first else ("second", second.tzname())
    return (f"{_clock(wall)} happens twice on {day} in {tz_name} ({first.tzname()}, then {second.tzname()}); "
            f"it will run once, at the {which} ({_clock(wall)} {name})")


def dst_note(
    schedule: Schedule,
    tz_name: str,
    start_date: dt.date | None,
    end_date: dt.date | None,
    now: dt.datetime,
    asked_at: dt.datetime | None = None,
) -> str | None:
    """What happens to the schedule's local times that fall in a DST gap or overlap, or None when none do.

    Recurring schedules are looked over the coming year: the first clock change forward and the first back
    that touch one of its times are described. A one-shot is described when it was asked for as a naive
    ``asked_at`` (read in the zone). The outcome stated is the one the scheduler's own walk of the trigger
    produces (``Occurrences``), not a rule of thumb.
    """
    if schedule.at is not None:
        return None if asked_at is None or asked_at.tzinfo is not None else _at_note(asked_at, schedule.at, tz_name)
    notes: dict[str, str] = {}
    for change, before, after in _transitions(tz_name, now.astimezone(dt.UTC).date()):
        kind = "gap" if after > before else "overlap"
        if change < now or kind in notes:
            continue
        describe = _gap_note if kind == "gap" else _overlap_note
        note = describe(schedule, tz_name, (start_date, end_date), change, before, after, now)
        if note is not None:
            notes[kind] = note
    return ". ".join(notes.values()) or None
