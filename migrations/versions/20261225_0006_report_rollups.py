"""report rollups: per-driver-per-day and per-month report parts (issue 15 item 8)

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-25 02:00:00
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
    big = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
    op.create_table(
        "report_rollups",
        sa.Column("id", big, nullable=False),
        sa.Column("fleet_id", big, nullable=False),
        sa.Column("span", sa.String(length=8), nullable=False),
        sa.Column("day", sa.String(length=10), nullable=False),
        sa.Column("month", sa.String(length=10), nullable=False),
        sa.Column("driver_id", big, nullable=True),
        sa.Column("truck_id", big, nullable=False),
        sa.Column("assumed", sa.Boolean(), nullable=False),
        sa.Column("n_rows", sa.Integer(), nullable=False),
        sa.Column("id_sum", sa.BigInteger(), nullable=False),
        sa.Column("drv_sum", sa.BigInteger(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["fleet_id"], ["fleets.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["driver_id"], ["drivers.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["truck_id"], ["trucks.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("report_rollups", schema=None) as batch_op:
        batch_op.create_index("ix_report_rollups_period", ["fleet_id", "span", "assumed", "day"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("report_rollups", schema=None) as batch_op:
        batch_op.drop_index("ix_report_rollups_period")
    op.drop_table("report_rollups")
