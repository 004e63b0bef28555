"""Several chairs on one floor: a trip's floor, parking spot, final heading, what it waits for, the planner
status of its pre-flight; the active waypoint of every telemetry sample.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_ACTIVE = "status IN ('queued', 'running')"


def upgrade() -> None:
    with op.batch_alter_table("trips", schema=None) as batch_op:
        batch_op.add_column(sa.Column("floorplan_id", sa.Integer(), nullable=True, comment="the chair's floor then"))
        batch_op.add_column(sa.Column("spot_index", sa.Integer(), nullable=True,
                                      comment="index in the destination's spots, null: a point or none yet"))
        batch_op.add_column(sa.Column("goal_theta", sa.Float(), nullable=True, comment="final heading, rad"))
        batch_op.add_column(sa.Column("wait_for_spot", sa.Boolean(), nullable=False, server_default=sa.false(),
                                      comment="queue for a spot or a free goal instead of 409"))
        batch_op.add_column(sa.Column("spot_deadline", sa.DateTime(), nullable=True,
                                      comment="give up waiting for a spot after this (UTC)"))
        batch_op.add_column(sa.Column("goal_pending", sa.Boolean(), nullable=False, server_default=sa.false(),
                                      comment="queued until its spot or point is free"))
        batch_op.add_column(sa.Column("waiting_for", sa.String(length=500), nullable=True))
        batch_op.add_column(sa.Column("waited_s", sa.Float(), nullable=False, server_default="0",
                                      comment="chair-clock s spent waiting for other chairs"))
        batch_op.add_column(sa.Column("preflight_status", sa.String(length=20), nullable=True,
                                      comment="planner status of the pre-flight: arrived, stalled, timeout, rejected"))
        batch_op.add_column(sa.Column("preflight_eta_s", sa.Float(), nullable=True,
                                      comment="chair-clock s the pre-flight with the other chairs took"))
        # A spot is claimed by at most one queued or running trip.
        batch_op.create_index("ix_trips_active_spot", ["floorplan_id", "destination_name", "spot_index"], unique=True,
                              sqlite_where=sa.text(f"{_ACTIVE} AND spot_index IS NOT NULL"),
                              postgresql_where=sa.text(f"{_ACTIVE} AND spot_index IS NOT NULL"))
    op.execute("UPDATE trips SET floorplan_id = (SELECT floorplan_id FROM chairs WHERE chairs.id = trips.chair_id)")
    with op.batch_alter_table("telemetry_samples", schema=None) as batch_op:
        batch_op.add_column(sa.Column("waypoint", sa.Integer(), nullable=False, server_default="0",
                                      comment="index of the route target L was built on"))
        batch_op.add_column(sa.Column("phase", sa.String(length=10), nullable=False, server_default="driving",
                                      comment="driving, waiting or turning"))


def downgrade() -> None:
    with op.batch_alter_table("telemetry_samples", schema=None) as batch_op:
        batch_op.drop_column("phase")
        batch_op.drop_column("waypoint")
    with op.batch_alter_table("trips", schema=None) as batch_op:
        batch_op.drop_index("ix_trips_active_spot")
        for column in ("preflight_eta_s", "preflight_status", "waited_s", "waiting_for", "goal_pending",
                       "spot_deadline", "wait_for_spot", "goal_theta", "spot_index", "floorplan_id"):
            batch_op.drop_column(column)
