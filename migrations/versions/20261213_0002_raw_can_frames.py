"""raw can frames

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13 05:26:32.243432
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "can_blocks",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("packet_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("trip_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("t_first", sa.Double(), nullable=False),
        sa.Column("t_last", sa.Double(), nullable=False),
        sa.Column("n", sa.Integer(), nullable=False),
        sa.Column("dbc_version", sa.String(length=64), nullable=False),
        sa.Column("counts", sa.JSON(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["packet_id"], ["packets.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("can_blocks", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_can_blocks_packet_id"), ["packet_id"], unique=False)
        batch_op.create_index("ix_can_blocks_trip_t", ["trip_id", "t_first"], unique=False)
    if op.get_bind().dialect.name == "postgresql":
        op.execute("ALTER TABLE can_blocks ALTER COLUMN data SET STORAGE EXTERNAL")

    with op.batch_alter_table("sample_blocks", schema=None) as batch_op:
        batch_op.add_column(sa.Column("source", sa.String(length=8), server_default="signals", nullable=False))


def downgrade() -> None:
    with op.batch_alter_table("sample_blocks", schema=None) as batch_op:
        batch_op.drop_column("source")

    with op.batch_alter_table("can_blocks", schema=None) as batch_op:
        batch_op.drop_index("ix_can_blocks_trip_t")
        batch_op.drop_index(batch_op.f("ix_can_blocks_packet_id"))

    op.drop_table("can_blocks")
