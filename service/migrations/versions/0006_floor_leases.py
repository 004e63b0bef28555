"""Several processes on one database: floor leases (who drives a floor's chairs) and control requests
(a stop, cancel, new chair or new link read by one process, for the floor's owner).

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-15
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "floor_leases",
        sa.Column("floorplan_id", sa.Integer(), nullable=False),
        sa.Column("holder", sa.String(length=200), nullable=True,
                  comment="host:pid:token of the process driving the floor; null: nobody"),
        sa.Column("acquired_at", sa.DateTime(), nullable=True),
        sa.Column("renewed_at", sa.DateTime(), nullable=True),
        sa.Column("expires_at", sa.DateTime(), nullable=True,
                  comment="the holder's lease lapses then (UTC) unless renewed"),
        sa.Column("handovers", sa.Integer(), nullable=False, comment="times the floor changed hands"),
        sa.ForeignKeyConstraint(["floorplan_id"], ["floorplans.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("floorplan_id"),
    )
    op.create_table(
        "control_requests",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("floorplan_id", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=20), nullable=False, comment="'stop', 'cancel', 'place' or 'link'"),
        sa.Column("chair_id", sa.Integer(), nullable=True),
        sa.Column("trip_id", sa.Integer(), nullable=True),
        sa.Column("reason", sa.String(length=500), nullable=True),
        sa.Column("sender", sa.String(length=200), nullable=False,
                  comment="host:pid:token of the process that asked"),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.ForeignKeyConstraint(["floorplan_id"], ["floorplans.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_control_requests_floor_id", "control_requests", ["floorplan_id", "id"], unique=False)
    op.create_index("ix_control_requests_created", "control_requests", ["created_at"], unique=False)


def downgrade() -> None:
    op.drop_index("ix_control_requests_created", table_name="control_requests")
    op.drop_index("ix_control_requests_floor_id", table_name="control_requests")
    op.drop_table("control_requests")
    op.drop_table("floor_leases")
