"""what-if simulations and geofences

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-13 05:37:38.268027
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
    op.create_table(
        "geofences",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("fleet_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("key", sa.String(length=100), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("lat_deg", sa.Double(), nullable=False),
        sa.Column("lon_deg", sa.Double(), nullable=False),
        sa.Column("geojson", sa.JSON(), nullable=False),
        sa.Column("info", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["fleet_id"], ["fleets.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("fleet_id", "key", name="uq_geofences_fleet_key"),
    )
    with op.batch_alter_table("geofences", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_geofences_fleet_id"), ["fleet_id"], unique=False)

    op.create_table(
        "simulations",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("fleet_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("request", sa.JSON(), nullable=False),
        sa.Column("job_ids", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["fleet_id"], ["fleets.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("simulations", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_simulations_fleet_id"), ["fleet_id"], unique=False)

    op.create_table(
        "crossings",
        sa.Column("id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("fleet_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("geofence_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("trip_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("driver_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=True),
        sa.Column("truck_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("t_enter_s", sa.Double(), nullable=False),
        sa.Column("t_exit_s", sa.Double(), nullable=False),
        sa.Column("entry_gate", sa.String(length=100), nullable=True),
        sa.Column("exit_gate", sa.String(length=100), nullable=True),
        sa.Column("entry_lat_deg", sa.Double(), nullable=True),
        sa.Column("entry_lon_deg", sa.Double(), nullable=True),
        sa.Column("exit_lat_deg", sa.Double(), nullable=True),
        sa.Column("exit_lon_deg", sa.Double(), nullable=True),
        sa.Column("complete", sa.Boolean(), nullable=False),
        sa.Column("mass_kg", sa.Double(), nullable=True),
        sa.Column("time_s", sa.Double(), nullable=True),
        sa.Column("length_m", sa.Double(), nullable=True),
        sa.Column("fuel_l", sa.Double(), nullable=True),
        sa.Column("cruise_share", sa.Double(), nullable=True),
        sa.Column("pass_data", sa.LargeBinary(), nullable=True),
        sa.ForeignKeyConstraint(["driver_id"], ["drivers.id"], ondelete="SET NULL"),
        sa.ForeignKeyConstraint(["fleet_id"], ["fleets.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["geofence_id"], ["geofences.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["trip_id"], ["trips.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["truck_id"], ["trucks.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    with op.batch_alter_table("crossings", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_crossings_driver_id"), ["driver_id"], unique=False)
        batch_op.create_index(batch_op.f("ix_crossings_fleet_id"), ["fleet_id"], unique=False)
        batch_op.create_index("ix_crossings_geofence_route", ["geofence_id", "entry_gate", "exit_gate"], unique=False)
        batch_op.create_index(batch_op.f("ix_crossings_trip_id"), ["trip_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("crossings", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_crossings_trip_id"))
        batch_op.drop_index("ix_crossings_geofence_route")
        batch_op.drop_index(batch_op.f("ix_crossings_fleet_id"))
        batch_op.drop_index(batch_op.f("ix_crossings_driver_id"))

    op.drop_table("crossings")
    with op.batch_alter_table("simulations", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_simulations_fleet_id"))

    op.drop_table("simulations")
    with op.batch_alter_table("geofences", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_geofences_fleet_id"))

    op.drop_table("geofences")
