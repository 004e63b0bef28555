"""The links of a floor's bridged chairs, as its owner sees them: written with every lease renewal, so that any
process can show a chair's link (only the owner has it open); and the live service processes (cluster members),
so that floors nobody holds are spread over them.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-19
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("floor_leases") as batch_op:
        batch_op.add_column(sa.Column("links", sa.JSON(), nullable=True,
                                      comment="bridged chairs' links as the holder last saw them, by chair id"))
    op.create_table(
        "cluster_members",
        sa.Column("holder", sa.String(length=200), nullable=False, comment="host:pid:token of the process"),
        sa.Column("started_at", sa.DateTime(), nullable=False),
        sa.Column("seen_at", sa.DateTime(), nullable=False, comment="its last renewal (UTC)"),
        sa.PrimaryKeyConstraint("holder"),
    )


def downgrade() -> None:
    op.drop_table("cluster_members")
    with op.batch_alter_table("floor_leases") as batch_op:
        batch_op.drop_column("links")
