"""ORM model of a stored floor plan: the plan's JSON document plus bookkeeping."""

from __future__ import annotations

import datetime as dt
from functools import lru_cache

from sqlalchemy import String, Text
from sqlalchemy.orm import Mapped, mapped_column

from floorplans import FloorPlan
from floorplans.planning import reachability_warnings
from service.db import Base, UTCDateTime, utcnow
from service.lru import LruCache

#: Parsed plans by document. A plan just stored is put here as it was validated, so that answering its POST
#: or PUT (while the write transaction is open) need not parse the document again: for the largest plan the
#: limits allow that takes seconds, and SQLite's write lock is held meanwhile.
_PLANS: LruCache[str, FloorPlan] = LruCache(32)


def _parsed(document: str) -> FloorPlan:
    plan = _PLANS.get(document)
    if plan is None:
        plan = FloorPlan.model_validate_json(document)
        _PLANS.put(document, plan)
    return plan


@lru_cache(maxsize=32)
def _warnings(document: str) -> tuple[str, ...]:
    return tuple(reachability_warnings(_parsed(document)))


class FloorPlanRecord(Base):
    __tablename__ = "floorplans"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True, comment="the plan's name, unique")
    # The plan exactly as the floorplans package writes it; the format has one owner, not two.
    document: Mapped[str] = mapped_column(Text, comment="floor-plan JSON (floorplans.FloorPlan)")
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow, onupdate=utcnow)

    def plan(self) -> FloorPlan:
        """The parsed plan (parsed once per document: the plan is immutable, and the dashboard asks often)."""
        return _parsed(self.document)

    def warnings(self) -> list[str]:
        """Destinations the plan's chair cannot reach (one flood fill of its clearance grid, cached by content)."""
        return list(_warnings(self.document))

    def store(self, plan: FloorPlan, document: str | None = None) -> None:
        """Take ``plan`` (validated), and work out its warnings now: callers store a plan before they write,
        so the database's write lock is not held while a large plan's reachability is computed. ``document``:
        what ``prepare(plan)`` answered, when the caller prepared it before taking a lock."""
        self.name = plan.name
        self.document = prepare(plan) if document is None else document


def prepare(plan: FloorPlan) -> str:
    """``plan``'s document, with its parse and its warnings cached: the slow part of storing a plan, done
    before a caller holds a lock."""
    document = plan.to_json(indent=None)
    _PLANS.put(document, plan)
    _warnings(document)
    return document
