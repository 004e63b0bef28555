"""Routines: schedules, one row per occurrence with its outcome, skipped dates, the scheduler lease.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "routines",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("chair_id", sa.Integer(), nullable=False),
        sa.Column(
            "destination", sa.String(length=200), nullable=False, comment="destination name on the chair's floor plan"
        ),
        sa.Column("schedule", sa.Text(), nullable=False, comment="schedule JSON: {at} | {times, days} | {cron}"),
        sa.Column("timezone", sa.String(length=64), nullable=False, comment="IANA time zone the schedule is read in"),
        sa.Column("mode", sa.String(length=20), nullable=False),
        sa.Column("enabled", sa.Boolean(), nullable=False),
        sa.Column("start_date", sa.Date(), nullable=True, comment="first local date, inclusive"),
        sa.Column("end_date", sa.Date(), nullable=True, comment="last local date, inclusive"),
        sa.Column("label", sa.String(length=200), nullable=True),
        sa.Column("next_planned_at", sa.DateTime(), nullable=True),
        sa.Column("eta_s", sa.Float(), nullable=True, comment="wall-clock s"),
        sa.Column("eta_problem", sa.String(length=1000), nullable=True),
        sa.Column("eta_key", sa.String(length=200), nullable=True, comment="inputs the estimate is for"),
        sa.Column("eta_updated_at", sa.DateTime(), nullable=True),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        sa.Column("deleted_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["chair_id"], ["chairs.id"], ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("routines", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_routines_chair_id"), ["chair_id"], unique=False)

    op.create_table(
        "routine_occurrences",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("routine_id", sa.Integer(), nullable=False),
        sa.Column("chair_id", sa.Integer(), nullable=False),
        sa.Column("destination", sa.String(length=200), nullable=False),
        sa.Column("planned_at", sa.DateTime(), nullable=False, comment="scheduled time (arrival for arrive_by)"),
        sa.Column("due_at", sa.DateTime(), nullable=False, comment="planned departure"),
        sa.Column("deadline_at", sa.DateTime(), nullable=False, comment="due_at + grace: missed after this"),
        sa.Column("eta_s", sa.Float(), nullable=True, comment="wall-clock s used for due_at"),
        sa.Column("manual", sa.Boolean(), nullable=False, comment="POST /routines/{id}/run"),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("reason", sa.String(length=40), nullable=True),
        sa.Column("detail", sa.String(length=1000), nullable=True),
        sa.Column("trip_id", sa.Integer(), nullable=True),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("next_attempt_at", sa.DateTime(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("settled_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["chair_id"], ["chairs.id"], ondelete="RESTRICT"),
        sa.ForeignKeyConstraint(["routine_id"], ["routines.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("routine_occurrences", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_routine_occurrences_chair_id"), ["chair_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_routine_occurrences_trip_id"), ["trip_id"], unique=False)
        batch_op.create_index("ix_occurrences_planned_at", ["planned_at"], unique=False)
        # One row per routine and scheduled time: an occurrence is recorded (and fired) at most once.
        batch_op.create_index("ix_occurrences_routine_planned", ["routine_id", "planned_at", "manual"], unique=True)
        batch_op.create_index("ix_occurrences_status", ["status"], unique=False)

    op.create_table(
        "routine_skips",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("routine_id", sa.Integer(), nullable=False),
        sa.Column("date", sa.Date(), nullable=False, comment="local date in the routine's time zone"),
        sa.Column("time", sa.String(length=5), nullable=True, comment="HH:MM, or null: the whole day"),
        sa.Column("note", sa.String(length=500), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(["routine_id"], ["routines.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("routine_skips", schema=None) as batch_op:
        batch_op.create_index("ix_routine_skips_routine_date", ["routine_id", "date"], unique=False)

    lease = op.create_table(
        "scheduler_lease",
        sa.Column("name", sa.String(length=50), nullable=False),
        sa.Column("holder", sa.String(length=200), nullable=True, comment="host:pid:random of the process"),
        sa.Column("acquired_at", sa.DateTime(), nullable=True),
        sa.Column("renewed_at", sa.DateTime(), nullable=True),
        sa.Column("expires_at", sa.DateTime(), nullable=True),
        sa.PrimaryKeyConstraint("name"),
    )
    # The one lease the routine schedulers compete for, free to start with.
    op.bulk_insert(lease, [{"name": "routines", "holder": None}])


def downgrade() -> None:
    op.drop_table("scheduler_lease")
    with op.batch_alter_table("routine_skips", schema=None) as batch_op:
        batch_op.drop_index("ix_routine_skips_routine_date")
    op.drop_table("routine_skips")
    with op.batch_alter_table("routine_occurrences", schema=None) as batch_op:
        batch_op.drop_index("ix_occurrences_status")
        batch_op.drop_index("ix_occurrences_routine_planned")
        batch_op.drop_index("ix_occurrences_planned_at")
        batch_op.drop_index(batch_op.f("ix_routine_occurrences_trip_id"))
        batch_op.drop_index(batch_op.f("ix_routine_occurrences_chair_id"))
    op.drop_table("routine_occurrences")
    with op.batch_alter_table("routines", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_routines_chair_id"))
    op.drop_table("routines")
