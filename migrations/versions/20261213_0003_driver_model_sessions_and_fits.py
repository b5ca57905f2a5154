"""driver model sessions and fits

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 05:32:36.721897
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "driver_fits",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("fleet_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("driver_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("job_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("task", sa.String(length=32), nullable=True),
        sa.Column("request", sa.JSON(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("result", sa.JSON(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(["driver_id"], ["drivers.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["fleet_id"], ["fleets.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("driver_fits", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_driver_fits_driver_id"), ["driver_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_driver_fits_fleet_id"), ["fleet_id"], unique=False)

    op.create_table(
        "simulator_sessions",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("fleet_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("driver_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("task", sa.String(length=32), nullable=False),
        sa.Column("assisted", sa.Boolean(), nullable=False),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("duration_s", sa.Double(), nullable=False),
        sa.Column("metrics", sa.JSON(), nullable=False),
        sa.Column("csv", sa.Text(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["driver_id"], ["drivers.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["fleet_id"], ["fleets.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("simulator_sessions", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_simulator_sessions_driver_id"), ["driver_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_simulator_sessions_fleet_id"), ["fleet_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("simulator_sessions", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_simulator_sessions_fleet_id"))
        batch_op.drop_index(batch_op.f("ix_simulator_sessions_driver_id"))

    op.drop_table("simulator_sessions")
    with op.batch_alter_table("driver_fits", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_driver_fits_fleet_id"))
        batch_op.drop_index(batch_op.f("ix_driver_fits_driver_id"))

    op.drop_table("driver_fits")
