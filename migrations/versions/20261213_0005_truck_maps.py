"""truck maps

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-13 05:43:49.885785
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
    op.create_table(
        "truck_maps",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("fleet_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("truck_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("window_from_s", sa.Double(), nullable=True),
        sa.Column("window_to_s", sa.Double(), nullable=True),
        sa.Column("trip_ids", sa.JSON(), nullable=False),
        sa.Column("status", sa.String(length=32), nullable=False),
        sa.Column("traction", sa.JSON(), nullable=True),
        sa.Column("fuel", sa.JSON(), nullable=True),
        sa.Column("power_fuel", sa.JSON(), nullable=True),
        sa.Column("validation", sa.JSON(), nullable=True),
        sa.Column("problems", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["fleet_id"], ["fleets.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["truck_id"], ["trucks.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("truck_id", "version", name="uq_truck_maps_version"),
    )
    with op.batch_alter_table("truck_maps", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_truck_maps_fleet_id"), ["fleet_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("truck_maps", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_truck_maps_fleet_id"))

    op.drop_table("truck_maps")
