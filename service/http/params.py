"""Path and query parameter types shared by the routers: ids within the database's range, strict dates.

An id is a SQL BIGINT, so a path id past 2^63 − 1 cannot name anything: it is refused (422, naming the
parameter) before any query is built, instead of overflowing the driver. Dates and times in a query must be
written out in ISO 8601; pydantic would otherwise read ``date=0`` as 1970-01-01. A date and time must also
exist in UTC, where it is compared: ``9999-12-31T23:59:59-00:01`` is in the year 10,000 there (and
``0001-01-01T00:00:00+00:01`` in the year 0), so it is refused (422) instead of overflowing (a 500).
"""

from __future__ import annotations

import datetime as dt
import re
from typing import Annotated

from fastapi import Path
from pydantic import AfterValidator, BeforeValidator

from floorplans.limits import MAX_ID

ChairId = Annotated[int, Path(ge=1, le=MAX_ID, description="chair id")]
TripId = Annotated[int, Path(ge=1, le=MAX_ID, description="trip id")]
FloorPlanId = Annotated[int, Path(ge=1, le=MAX_ID, description="floor plan id")]
RoutineId = Annotated[int, Path(ge=1, le=MAX_ID, description="routine id")]

_ISO_DATE = re.compile(r"\d{4}-\d{2}-\d{2}")
_ISO_DATETIME = re.compile(r"\d{4}-\d{2}-\d{2}[T ]\d{2}:\d{2}(:\d{2}(\.\d{1,6})?)?(Z|[+-]\d{2}:?\d{2})?")


def _iso_date(value: object) -> object:
    if isinstance(value, str) and not _ISO_DATE.fullmatch(value):
        raise ValueError("must be a date written YYYY-MM-DD")
    return value


def _iso_datetime(value: object) -> object:
    if isinstance(value, str) and not _ISO_DATETIME.fullmatch(value):
        raise ValueError("must be a date and time in ISO 8601, e.g. 2026-12-24T12:00:00Z")
    return value


def in_utc_calendar(value: dt.datetime) -> dt.datetime:
    """``value`` when it can be converted to UTC (within years 1 to 9999 there); ValueError otherwise."""
    if value.tzinfo is not None:
        try:
            value.astimezone(dt.UTC)
        except OverflowError:
            raise ValueError(
                "is outside the calendar in UTC: with its offset it falls before 0001-01-01T00:00:00Z or after "
                "9999-12-31T23:59:59Z"
            ) from None
    return value


IsoDate = Annotated[dt.date, BeforeValidator(_iso_date)]
#: A date and time written out in ISO 8601, not yet checked against the calendar in UTC (for types that
#: check a narrower range of their own first, such as a routine's dates).
IsoDateTimeText = Annotated[dt.datetime, BeforeValidator(_iso_datetime)]
IsoDateTime = Annotated[IsoDateTimeText, AfterValidator(in_utc_calendar)]
