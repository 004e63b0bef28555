"""The control plane on its own: telemetry samples a trip lost while the database lagged behind, and the
time a trip made ahead of its departure (a routine's pre-flight) leaves.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("trips", schema=None) as batch_op:
        batch_op.add_column(sa.Column("telemetry_shed", sa.Integer(), nullable=False, server_default="0",
                                      comment="samples not stored because the database fell behind"))
        batch_op.add_column(sa.Column("depart_at", sa.DateTime(), nullable=True,
                                      comment="the chair does not move before this (UTC); null: at once"))
        batch_op.add_column(sa.Column("owner", sa.String(length=100), nullable=True,
                                      comment="the service process driving the trip (host:pid:token)"))
        # A floor's trips, newest first (the dashboard's live view, every second) and by status.
        batch_op.create_index("ix_trips_floor_id", ["floorplan_id", "id"], unique=False)
        batch_op.create_index("ix_trips_floor_status", ["floorplan_id", "status"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("trips", schema=None) as batch_op:
        batch_op.drop_index("ix_trips_floor_status")
        batch_op.drop_index("ix_trips_floor_id")
        batch_op.drop_column("owner")
        batch_op.drop_column("depart_at")
        batch_op.drop_column("telemetry_shed")
