"""Each chair's speed and comfort limits (speed shaping): the floor-plan format's chair.comfort block.
Chairs registered before get the defaults (the column's null means the defaults too).

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-19
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("chairs") as batch_op:
        batch_op.add_column(sa.Column("comfort", sa.JSON(), nullable=True,
                                      comment="speed and comfort limits (the floor-plan format's chair.comfort); "
                                              "null = defaults"))


def downgrade() -> None:
    with op.batch_alter_table("chairs") as batch_op:
        batch_op.drop_column("comfort")
