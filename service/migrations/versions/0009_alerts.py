"""Alerts (one open alert per cause: a unique index over the unresolved alerts' causes) and the event log every
alert change is appended to, numbered in commit order from a counter row.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-26
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_UNRESOLVED = sa.text("resolved_at IS NULL")


def upgrade() -> None:
    op.create_table(
        "alerts",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("cause", sa.String(length=200), nullable=False,
                  comment="what the alert is about, e.g. 'trip:12'; one open per cause"),
        sa.Column("type", sa.String(length=40), nullable=False, comment="service.alerts.models.AlertType"),
        sa.Column("severity", sa.String(length=10), nullable=False, comment="info, warning or critical"),
        sa.Column("title", sa.String(length=200), nullable=False),
        sa.Column("message", sa.String(length=1000), nullable=False),
        sa.Column("chair_id", sa.Integer(), nullable=True),
        sa.Column("trip_id", sa.Integer(), nullable=True),
        sa.Column("routine_id", sa.Integer(), nullable=True),
        sa.Column("floorplan_id", sa.Integer(), nullable=True),
        sa.Column("details", sa.JSON(), nullable=True, comment="facts about the cause"),
        sa.Column("occurred_at", sa.DateTime(), nullable=True,
                  comment="when the cause began, as the stored state tells (UTC)"),
        sa.Column("raised_at", sa.DateTime(), nullable=False),
        sa.Column("acknowledged_at", sa.DateTime(), nullable=True),
        sa.Column("acknowledged_by", sa.String(length=40), nullable=True, comment="role of the key"),
        sa.Column("acknowledgement_note", sa.String(length=500), nullable=True),
        sa.Column("escalated", sa.Boolean(), nullable=False),
        sa.Column("escalated_at", sa.DateTime(), nullable=True),
        sa.Column("resolved_at", sa.DateTime(), nullable=True),
        sa.Column("resolution", sa.String(length=500), nullable=True, comment="why it was resolved"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_alerts_open_cause", "alerts", ["cause"], unique=True, sqlite_where=_UNRESOLVED,
                    postgresql_where=_UNRESOLVED)
    op.create_index("ix_alerts_cause", "alerts", ["cause"], unique=False)
    op.create_index("ix_alerts_state", "alerts", ["resolved_at", "acknowledged_at"], unique=False)
    op.create_index("ix_alerts_chair_id", "alerts", ["chair_id"], unique=False)
    op.create_index("ix_alerts_floorplan_id", "alerts", ["floorplan_id"], unique=False)
    op.create_table(
        "events",
        sa.Column("id", sa.BigInteger(), autoincrement=False, nullable=False),
        sa.Column("type", sa.String(length=40), nullable=False, comment="e.g. 'alert.raised'"),
        sa.Column("alert_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False, comment="the thing changed as the API shows it, after the change"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_events_created_at", "events", ["created_at"], unique=False)
    op.create_index("ix_events_alert_id", "events", ["alert_id"], unique=False)
    sequence = op.create_table(
        "event_sequence",
        sa.Column("name", sa.String(length=20), nullable=False),
        sa.Column("last", sa.BigInteger(), nullable=False),
        sa.PrimaryKeyConstraint("name"),
    )
    op.bulk_insert(sequence, [{"name": "events", "last": 0}])


def downgrade() -> None:
    op.drop_table("event_sequence")
    op.drop_index("ix_events_alert_id", table_name="events")
    op.drop_index("ix_events_created_at", table_name="events")
    op.drop_table("events")
    op.drop_index("ix_alerts_floorplan_id", table_name="alerts")
    op.drop_index("ix_alerts_chair_id", table_name="alerts")
    op.drop_index("ix_alerts_state", table_name="alerts")
    op.drop_index("ix_alerts_cause", table_name="alerts")
    op.drop_index("ix_alerts_open_cause", table_name="alerts")
    op.drop_table("alerts")
