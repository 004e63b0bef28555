"""Path and query parameter types shared by the routers: ids within the database's range, strict dates.

An id is a SQL BIGINT, so a path id past 2^63 − 1 cannot name anything: it is refused (422, naming the
parameter) before any query is built, instead of overflowing the driver. Dates and times in a query must be
written out in ISO 8601; pydantic would otherwise read ``date=0`` as 1970-01-01.
"""

from __future__ import annotations

import datetime as dt
import re
from typing import Annotated

from fastapi import Path
from pydantic import BeforeValidator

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


IsoDate = Annotated[dt.date, BeforeValidator(_iso_date)]
IsoDateTime = Annotated[dt.datetime, BeforeValidator(_iso_datetime)]
