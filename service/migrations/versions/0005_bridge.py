"""Bridged chairs: the rosbridge link settings of a chair driven over rosbridge.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-15
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("chairs", schema=None) as batch_op:
        batch_op.add_column(sa.Column("bridge", sa.JSON(), nullable=True,
                                      comment="rosbridge link settings (driver 'rosbridge'); null otherwise"))
        batch_op.alter_column("driver", existing_type=sa.String(length=20), existing_nullable=False,
                              comment="driver kind: 'sim' or 'rosbridge'", existing_comment="driver kind: 'sim'")


def downgrade() -> None:
    with op.batch_alter_table("chairs", schema=None) as batch_op:
        batch_op.alter_column("driver", existing_type=sa.String(length=20), existing_nullable=False,
                              comment="driver kind: 'sim'", existing_comment="driver kind: 'sim' or 'rosbridge'")
        batch_op.drop_column("bridge")
