"""Pure schedule arithmetic with explicit datetimes: APScheduler triggers in Europe/London and elsewhere.

2026 DST changes in the UK: clocks go forward on Sunday 29 March (01:00 GMT → 02:00 BST) and back on
Sunday 25 October (02:00 BST → 01:00 GMT).
"""

from __future__ import annotations

import datetime as dt
import itertools
import time
from zoneinfo import ZoneInfo

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from service.routines.schedule import (
    Occurrences,
    Schedule,
    cron_trigger,
    cron_weekdays,
    departure,
    local_day_bounds,
    localize,
    normalize_day,
    normalize_time,
    spread_fire_times,
    zone,
)

LONDON = ZoneInfo("Europe/London")
UTC = dt.UTC


def utc(*args: int) -> dt.datetime:
    return dt.datetime(*args, tzinfo=UTC)


def london(*args: int) -> dt.datetime:
    return dt.datetime(*args, tzinfo=LONDON)


def walk(schedule: Schedule, start: dt.datetime, count: int, tz: str = "Europe/London", **dates: dt.date) -> list:
    occurrences = Occurrences.of(schedule, tz, dates.get("start_date"), dates.get("end_date"))
    found: list[dt.datetime] = []
    moment = occurrences.first_at_or_after(start)
    while moment is not None and len(found) < count:
        found.append(moment)
        moment = occurrences.next_after(moment)
    return found


def wall(moments: list[dt.datetime], tz: ZoneInfo = LONDON) -> list[str]:
    return [moment.astimezone(tz).strftime("%Y-%m-%d %H:%M %Z") for moment in moments]


# ----- daily times across both DST changes ------------------------------------------------------------


def test_daily_noon_stays_at_noon_local_when_clocks_go_forward() -> None:
    noon = Schedule(times=("12:00",))
    found = walk(noon, utc(2026, 3, 27, 13, 0), 4)
    assert wall(found) == [
        "2026-03-28 12:00 GMT",
        "2026-03-29 12:00 BST",
        "2026-03-30 12:00 BST",
        "2026-03-31 12:00 BST",
    ]
    assert found[0] == utc(2026, 3, 28, 12, 0)
    assert found[1] == utc(2026, 3, 29, 11, 0)  # one hour earlier in UTC
    assert found[1] - found[0] == dt.timedelta(hours=23)


def test_daily_noon_stays_at_noon_local_when_clocks_go_back() -> None:
    found = walk(Schedule(times=("12:00",)), utc(2026, 10, 24, 0, 0), 3)
    assert wall(found) == ["2026-10-24 12:00 BST", "2026-10-25 12:00 GMT", "2026-10-26 12:00 GMT"]
    assert [moment.hour for moment in found] == [11, 12, 12]  # UTC hours
    assert found[1] - found[0] == dt.timedelta(hours=25)


def test_a_repeated_local_time_fires_once_when_clocks_go_back() -> None:
    # 01:30 happens twice on 25 October (BST, then GMT); the routine runs at the first one only.
    found = walk(Schedule(times=("01:30",)), utc(2026, 10, 24, 12, 0), 3)
    assert wall(found) == ["2026-10-25 01:30 BST", "2026-10-26 01:30 GMT", "2026-10-27 01:30 GMT"]
    assert found[0] == utc(2026, 10, 25, 0, 30)


def test_a_missing_local_time_fires_once_an_hour_later_when_clocks_go_forward() -> None:
    # 01:30 does not exist on 29 March; APScheduler fires at 01:30 UTC = 02:30 BST, once.
    found = walk(Schedule(times=("01:30",)), utc(2026, 3, 28, 12, 0), 3)
    assert wall(found) == ["2026-03-29 02:30 BST", "2026-03-30 01:30 BST", "2026-03-31 01:30 BST"]


@pytest.mark.parametrize(
    ("day", "hours", "count"),
    [(dt.date(2026, 3, 29), 23, 46), (dt.date(2026, 10, 25), 25, 48), (dt.date(2026, 6, 1), 24, 48)],
)
def test_every_half_hour_gives_each_wall_clock_time_once_on_dst_days(day: dt.date, hours: int, count: int) -> None:
    start, end = local_day_bounds(day, LONDON)
    assert end - start == dt.timedelta(hours=hours)
    found = list(Occurrences.of(Schedule(cron="*/30 * * * *"), "Europe/London").between(start, end))
    assert len(found) == count
    assert len(set(wall(found))) == count  # no wall-clock time twice
    assert found == sorted(found) and len(set(found)) == count


def test_weekdays_with_times() -> None:
    schedule = Schedule(times=("08:00", "12:30"), days=("mon", "fri"))
    found = walk(schedule, london(2026, 6, 1, 0, 0), 5)  # 1 June 2026 is a Monday
    assert wall(found) == [
        "2026-06-01 08:00 BST",
        "2026-06-01 12:30 BST",
        "2026-06-05 08:00 BST",
        "2026-06-05 12:30 BST",
        "2026-06-08 08:00 BST",
    ]


def test_other_time_zones_use_their_own_rules() -> None:
    # New York moves its clocks on 8 March 2026; noon stays noon there.
    found = walk(Schedule(times=("12:00",)), utc(2026, 3, 7, 0, 0), 2, tz="America/New_York")
    assert [moment.hour for moment in found] == [17, 16]


# ----- one-shot ---------------------------------------------------------------------------------------


def test_at_without_offset_is_read_in_the_routine_zone() -> None:
    at = localize(dt.datetime(2026, 7, 1, 12, 0), LONDON)
    assert at == utc(2026, 7, 1, 11, 0)
    occurrences = Occurrences.of(Schedule(at=at), "Europe/London")
    assert occurrences.first_at_or_after(utc(2026, 6, 1)) == utc(2026, 7, 1, 11, 0)
    assert occurrences.next_after(utc(2026, 7, 1, 11, 0)) is None
    assert occurrences.first_at_or_after(utc(2026, 7, 1, 11, 0, 1)) is None  # passed


def test_at_with_an_offset_keeps_its_instant() -> None:
    at = dt.datetime.fromisoformat("2026-10-25T01:30:00+00:00")  # the second 01:30 of that night
    occurrences = Occurrences.of(Schedule(at=at), "Europe/London")
    assert occurrences.first_at_or_after(utc(2026, 10, 1)) == utc(2026, 10, 25, 1, 30)


# ----- arrive-by offsets ------------------------------------------------------------------------------


def test_arrive_by_departs_earlier_by_eta_plus_margin() -> None:
    planned = london(2026, 6, 1, 12, 0)
    leaves = departure(planned, True, eta_s=300.0, margin_s=120.0)
    assert leaves.astimezone(LONDON).strftime("%H:%M:%S") == "11:53:00"
    assert departure(planned, False, eta_s=300.0, margin_s=120.0) == planned  # depart_at
    assert departure(planned, True, eta_s=None, margin_s=120.0) == planned - dt.timedelta(minutes=2)


def test_arrive_by_offset_is_an_absolute_duration_across_a_dst_change() -> None:
    # Be there at 02:05 BST on 29 March (01:05 UTC): ten minutes before is 00:55 GMT, not "01:55".
    planned = walk(Schedule(times=("02:05",)), utc(2026, 3, 28, 12, 0), 1)[0]
    assert wall([planned]) == ["2026-03-29 02:05 BST"]
    leaves = departure(planned, True, eta_s=480.0, margin_s=120.0)
    assert leaves == utc(2026, 3, 29, 0, 55)
    assert wall([leaves]) == ["2026-03-29 00:55 GMT"]


# ----- start and end dates ----------------------------------------------------------------------------


def test_start_and_end_dates_are_inclusive_local_dates() -> None:
    found = walk(
        Schedule(times=("12:00",)),
        utc(2026, 1, 1),
        10,
        start_date=dt.date(2026, 5, 1),
        end_date=dt.date(2026, 5, 3),
    )
    assert wall(found) == ["2026-05-01 12:00 BST", "2026-05-02 12:00 BST", "2026-05-03 12:00 BST"]


def test_end_date_covers_the_whole_local_day() -> None:
    # 23:30 in New York on the end date is already the next day in UTC; it still belongs.
    found = walk(
        Schedule(times=("23:30",)),
        utc(2026, 5, 1),
        10,
        tz="America/New_York",
        start_date=dt.date(2026, 5, 1),
        end_date=dt.date(2026, 5, 2),
    )
    assert [moment.astimezone(ZoneInfo("America/New_York")).date() for moment in found] == [
        dt.date(2026, 5, 1),
        dt.date(2026, 5, 2),
    ]
    assert found[-1] == utc(2026, 5, 3, 3, 30)


def test_cron_respects_end_date() -> None:
    found = walk(Schedule(cron="0 12 * * *"), utc(2026, 5, 1), 10, end_date=dt.date(2026, 5, 2))
    assert len(found) == 2


# ----- cron strings -----------------------------------------------------------------------------------


def test_cron_weekday_1_to_5_is_monday_to_friday_as_in_crontab() -> None:
    found = walk(Schedule(cron="0 12 * * 1-5"), london(2026, 6, 1, 0, 0), 6)  # from Monday 1 June
    assert [moment.astimezone(LONDON).strftime("%a %d") for moment in found] == [
        "Mon 01",
        "Tue 02",
        "Wed 03",
        "Thu 04",
        "Fri 05",
        "Mon 08",
    ]


@pytest.mark.parametrize(
    ("field", "expected"),
    [
        ("*", "*"),
        ("0", "sun"),
        ("7", "sun"),
        ("1-5", "mon,tue,wed,thu,fri"),
        ("5-7", "fri,sat,sun"),
        ("0,6", "sat,sun"),
        ("*/2", "tue,thu,sat,sun"),
        ("mon-wed", "mon,tue,wed"),
        ("SUN,Sat", "sat,sun"),
    ],
)
def test_crontab_weekday_numbering(field: str, expected: str) -> None:
    assert cron_weekdays(field) == expected


def test_cron_day_of_month_or_weekday_as_in_crontab() -> None:
    # "the 13th, or any Friday": both restricted means either matches.
    found = walk(Schedule(cron="0 9 13 * 5"), london(2026, 11, 1, 0, 0), 5)
    assert [moment.astimezone(LONDON).strftime("%a %d") for moment in found] == [
        "Fri 06",
        "Fri 13",
        "Fri 20",
        "Fri 27",
        "Fri 04",
    ]


@pytest.mark.parametrize("expression", ["0 25 * * *", "61 * * * *", "0 12 * *", "foo", "0 12 * * 5-1", "0 12 * * 8"])
def test_cron_strings_apscheduler_or_crontab_rejects(expression: str) -> None:
    with pytest.raises(ValueError):
        cron_trigger(expression, LONDON)


@pytest.mark.parametrize("expression", ["0 0 30 2 *", "0 0 31 2,4,6,9,11 *", "*/5 * 30-31 feb *", "0 0 31 4-6/2 *"])
def test_a_cron_that_never_fires_is_rejected_without_searching_for_years(expression: str) -> None:
    # Searching for its first occurrence walked every year up to 9999 (0.3-5.5 s): it is told from 28 years.
    start = time.perf_counter()
    with pytest.raises(ValueError, match="never fires"):
        cron_trigger(expression, LONDON)
    assert time.perf_counter() - start < 0.5


#: The longest a day of the month can be, by month (February in a leap year).
_LONGEST = {1: 31, 2: 29, 3: 31, 4: 30, 5: 31, 6: 30, 7: 31, 8: 31, 9: 30, 10: 31, 11: 30, 12: 31}


@settings(max_examples=150, deadline=None)
@given(days=st.sets(st.integers(1, 31), min_size=1, max_size=4), months=st.sets(st.integers(1, 12), min_size=1,
                                                                                 max_size=4))
def test_a_cron_is_rejected_exactly_when_no_listed_month_has_a_listed_day(days: set[int], months: set[int]) -> None:
    expression = f"0 0 {','.join(map(str, sorted(days)))} {','.join(map(str, sorted(months)))} *"
    possible = any(day <= _LONGEST[month] for day in days for month in months)
    try:
        trigger = cron_trigger(expression, LONDON)
    except ValueError as error:
        assert not possible, error
        return
    assert possible
    first = trigger.get_next_fire_time(None, london(2026, 1, 1))
    assert first is not None and first.day in days and first.month in months


def test_an_impossible_day_with_a_weekday_runs_on_the_weekday_at_its_pace() -> None:
    # crontab's "either": Mondays in February, or 31 February. The half that never matches walked to 9999 on
    # every step (0.08 s an occurrence: ~12 s for this Monday's 144).
    found = walk(Schedule(cron="0 9 31 2 1"), london(2027, 1, 1), 5)
    assert [moment.astimezone(LONDON).strftime("%Y-%m-%d") for moment in found] == [
        "2027-02-01", "2027-02-08", "2027-02-15", "2027-02-22", "2028-02-07"
    ]
    start = time.perf_counter()
    monday = list(Occurrences.of(Schedule(cron="*/10 * 31 2 1"), "Europe/London").between(
        *local_day_bounds(dt.date(2027, 2, 1), LONDON)))
    assert len(monday) == 144
    assert time.perf_counter() - start < 2.0


@pytest.mark.parametrize("expression", ["0 0 29 2 *", "0 0 31 2 1", "0 0 last 2 *", "0 0 30 1-3 *"])
def test_crons_that_fire_rarely_or_on_weekdays_are_kept(expression: str) -> None:
    assert Occurrences.of(Schedule(cron=expression), "Europe/London").first_at_or_after(utc(2026, 1, 1)) is not None


# ----- small parsers ----------------------------------------------------------------------------------


@pytest.mark.parametrize("text", ["25:00", "12:60", "24:00", "noon", "12", "-1:00", "12:00:00"])
def test_times_outside_a_day_are_rejected(text: str) -> None:
    with pytest.raises(ValueError, match="time of day"):
        normalize_time(text)


def test_times_are_normalised() -> None:
    assert normalize_time("9:05") == "09:05"
    assert normalize_time("00:00") == "00:00"
    assert normalize_time("23:59") == "23:59"
    assert normalize_day("Friday") == "fri"
    with pytest.raises(ValueError, match="weekday"):
        normalize_day("funday")


def test_unknown_time_zones_are_rejected() -> None:
    assert zone("Europe/London") == LONDON
    for name in ("Mars/Olympus", "", "../etc/passwd"):
        with pytest.raises(ValueError, match="unknown time zone"):
            zone(name)


# ----- spreading a burst of routines ---------------------------------------------------------

SPREAD_T0 = dt.datetime(2026, 6, 1, 11, 0, tzinfo=dt.UTC)


def test_routines_apart_are_fired_their_lead_ahead() -> None:
    departures = {1: SPREAD_T0, 2: SPREAD_T0 + dt.timedelta(seconds=10)}
    fires = spread_fire_times(departures, dt.timedelta(seconds=30), dt.timedelta(seconds=1), dt.timedelta(minutes=10))
    assert fires == {routine: departs - dt.timedelta(seconds=30) for routine, departs in departures.items()}


def test_a_burst_is_fired_earlier_from_the_last_departure_backwards_in_id_order() -> None:
    departures = {7: SPREAD_T0, 3: SPREAD_T0, 5: SPREAD_T0}
    fires = spread_fire_times(departures, dt.timedelta(seconds=30), dt.timedelta(seconds=2), dt.timedelta(minutes=10))
    lead = SPREAD_T0 - dt.timedelta(seconds=30)
    assert fires == {7: lead, 5: lead - dt.timedelta(seconds=2), 3: lead - dt.timedelta(seconds=4)}


def test_no_routine_is_fired_more_than_the_longest_lead_ahead() -> None:
    departures = dict.fromkeys(range(100), SPREAD_T0)
    fires = spread_fire_times(departures, dt.timedelta(seconds=30), dt.timedelta(seconds=10), dt.timedelta(minutes=5))
    assert min(fires.values()) == SPREAD_T0 - dt.timedelta(minutes=5)
    assert max(fires.values()) == SPREAD_T0 - dt.timedelta(seconds=30)


@settings(max_examples=200, deadline=None)
@given(
    offsets=st.lists(st.floats(min_value=0, max_value=3600, allow_nan=False), min_size=0, max_size=60),
    lead_s=st.floats(min_value=0, max_value=120),
    spacing_s=st.floats(min_value=0, max_value=30),
    max_lead_s=st.floats(min_value=0, max_value=900),
)
def test_spread_fire_times_invariants(offsets: list[float], lead_s: float, spacing_s: float,
                                      max_lead_s: float) -> None:
    departures = {k: SPREAD_T0 + dt.timedelta(seconds=s) for k, s in enumerate(offsets)}
    lead, spacing, max_lead = (dt.timedelta(seconds=v) for v in (lead_s, spacing_s, max_lead_s))
    fires = spread_fire_times(departures, lead, spacing, max_lead)
    assert fires.keys() == departures.keys()
    tolerance = dt.timedelta(microseconds=1)
    for routine, departs in departures.items():
        # Never later than its own lead, never earlier than the longest lead allows.
        assert departs - max(lead, max_lead) - tolerance <= fires[routine] <= departs - lead + tolerance
    ordered = sorted(departures, key=lambda k: (departures[k], k))
    for earlier, later in itertools.pairwise(ordered):
        # Fired in departure order, and spaced unless a routine was held back by the longest lead.
        assert fires[earlier] <= fires[later] + tolerance
        held_back = fires[earlier] == departures[earlier] - max(lead, max_lead)
        assert held_back or fires[later] - fires[earlier] >= spacing - tolerance
