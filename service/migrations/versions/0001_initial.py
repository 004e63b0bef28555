"""Initial schema: floor plans, chairs, trips and telemetry samples.

Revision ID: 0001
Revises: (none)
Create Date: 2026-12-12
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:

    op.create_table(
        "floorplans",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False, comment="the plan's name, unique"),
        sa.Column("document", sa.Text(), nullable=False, comment="floor-plan JSON (floorplans.FloorPlan)"),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("name"),
    )
    op.create_table(
        "chairs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=100), nullable=False),
        sa.Column("floorplan_id", sa.Integer(), nullable=False),
        sa.Column("driver", sa.String(length=20), nullable=False, comment="driver kind: 'sim'"),
        sa.Column("wheelbase", sa.Float(), nullable=False, comment="m"),
        sa.Column("wheel_radius", sa.Float(), nullable=False, comment="m"),
        sa.Column("eta", sa.Float(), nullable=False, comment="m, axle centre to centre point"),
        sa.Column("max_wheel_speed", sa.Float(), nullable=False, comment="rad/s"),
        sa.Column("pose_x", sa.Float(), nullable=False, comment="m"),
        sa.Column("pose_y", sa.Float(), nullable=False, comment="m"),
        sa.Column("pose_theta", sa.Float(), nullable=False, comment="rad"),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("status_reason", sa.String(length=500), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(["floorplan_id"], ["floorplans.id"], ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("name"),
    )
    with op.batch_alter_table("chairs", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_chairs_floorplan_id"), ["floorplan_id"], unique=False)

    op.create_table(
        "trips",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("chair_id", sa.Integer(), nullable=False),
        sa.Column("destination_name", sa.String(length=200), nullable=True),
        sa.Column("goal_x", sa.Float(), nullable=False, comment="m"),
        sa.Column("goal_y", sa.Float(), nullable=False, comment="m"),
        sa.Column("status", sa.String(length=20), nullable=False),
        sa.Column("reason", sa.String(length=1000), nullable=True),
        sa.Column("source", sa.String(length=20), nullable=False),
        sa.Column("routine_id", sa.Integer(), nullable=True),
        sa.Column("start_x", sa.Float(), nullable=True),
        sa.Column("start_y", sa.Float(), nullable=True),
        sa.Column("start_theta", sa.Float(), nullable=True),
        sa.Column("pose_x", sa.Float(), nullable=True),
        sa.Column("pose_y", sa.Float(), nullable=True),
        sa.Column("pose_theta", sa.Float(), nullable=True),
        sa.Column("progress", sa.Float(), nullable=False, comment="0..1"),
        sa.Column("distance_travelled", sa.Float(), nullable=False, comment="m"),
        sa.Column("distance_remaining", sa.Float(), nullable=True, comment="m"),
        sa.Column("eta_s", sa.Float(), nullable=True, comment="wall-clock s"),
        sa.Column("preflight_time_s", sa.Float(), nullable=True, comment="chair-clock s"),
        sa.Column("preflight_path_length", sa.Float(), nullable=True, comment="m"),
        sa.Column("preflight_min_clearance", sa.Float(), nullable=True, comment="m"),
        sa.Column("ticks", sa.Integer(), nullable=False),
        sa.Column("late_ticks", sa.Integer(), nullable=False, comment="ticks later than one period"),
        sa.Column("max_tick_lateness_ms", sa.Float(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=True),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.ForeignKeyConstraint(["chair_id"], ["chairs.id"], ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("trips", schema=None) as batch_op:
        batch_op.create_index("ix_trips_chair_status", ["chair_id", "status"], unique=False)
        batch_op.create_index("ix_trips_created_at", ["created_at"], unique=False)
        batch_op.create_index(batch_op.f("ix_trips_routine_id"), ["routine_id"], unique=False)
        batch_op.create_index("ix_trips_status", ["status"], unique=False)

    op.create_table(
        "telemetry_samples",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trip_id", sa.Integer(), nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False, comment="tick number within the trip, from 0"),
        sa.Column("t", sa.Float(), nullable=False, comment="chair-clock s since the trip started"),
        sa.Column("x", sa.Float(), nullable=False),
        sa.Column("y", sa.Float(), nullable=False),
        sa.Column("theta", sa.Float(), nullable=False),
        sa.Column("v_right", sa.Float(), nullable=False, comment="rad/s"),
        sa.Column("v_left", sa.Float(), nullable=False, comment="rad/s"),
        sa.Column("lyapunov", sa.Float(), nullable=False, comment="L"),
        sa.Column("lyapunov_rate", sa.Float(), nullable=False, comment="dL/dt"),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("telemetry_samples", schema=None) as batch_op:
        batch_op.create_index("ix_telemetry_trip_seq", ["trip_id", "seq"], unique=True)


def downgrade() -> None:

    with op.batch_alter_table("telemetry_samples", schema=None) as batch_op:
        batch_op.drop_index("ix_telemetry_trip_seq")

    op.drop_table("telemetry_samples")
    with op.batch_alter_table("trips", schema=None) as batch_op:
        batch_op.drop_index("ix_trips_status")
        batch_op.drop_index(batch_op.f("ix_trips_routine_id"))
        batch_op.drop_index("ix_trips_created_at")
        batch_op.drop_index("ix_trips_chair_status")

    op.drop_table("trips")
    with op.batch_alter_table("chairs", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_chairs_floorplan_id"))

    op.drop_table("chairs")
    op.drop_table("floorplans")
