"""fast reports: rollup numbers as float64 bytes, and a per-fleet report data version kept by triggers
(issue 15 item 8)

* ``report_rollups.agg_f8``: the aggregates' numbers as little-endian float64 bytes (laid out by
  ``data["layout"]``). Rows written before keep their JSON ``data["agg"]`` (``agg_f8`` null) and are still
  read; ``haulwise reports rebuild-rollup`` rewrites them in the binary layout.
* ``report_versions``: one counter per fleet, raised by database triggers whenever a trip result is
  written or deleted, or a trip with a result is deleted or changes fleet, driver or start (a trip
  without results — an open trip being ingested — does not touch it, so ingest does not queue on the
  fleet's counter row). A cached
  report stays valid while its fleet's counter is unchanged (one primary-key read per request instead of
  aggregating the period's trips). The counter is the later of its previous value + 1 and the time in
  microseconds, so it never repeats an earlier value even after the table is emptied (a truncated test
  database, a restored dump) and a process's cache cannot mistake new data for old. No foreign key: a fleet's deletion cascades to its trips, whose
  triggers still write the counter.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-25 05:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_PG_FUNCTION = """
CREATE OR REPLACE FUNCTION report_version_bump() RETURNS trigger LANGUAGE plpgsql AS $$
DECLARE
    now_us bigint := (extract(epoch FROM clock_timestamp()) * 1000000)::bigint;
BEGIN
    -- a trip without results is in no report: its ingest updates and deletions leave the version alone
    -- (a deleted trip's result is deleted by the cascade, whose own trigger raises the version)
    IF TG_TABLE_NAME = 'trips' THEN
        IF NOT EXISTS (SELECT 1 FROM trip_results WHERE trip_id = OLD.id) THEN
            RETURN NULL;
        END IF;
    END IF;
    IF TG_OP <> 'INSERT' THEN
        INSERT INTO report_versions (fleet_id, version) VALUES (OLD.fleet_id, now_us)
        ON CONFLICT (fleet_id) DO UPDATE SET version = greatest(report_versions.version + 1, now_us);
    END IF;
    IF TG_OP = 'INSERT' OR (TG_OP = 'UPDATE' AND NEW.fleet_id IS DISTINCT FROM OLD.fleet_id) THEN
        INSERT INTO report_versions (fleet_id, version) VALUES (NEW.fleet_id, now_us)
        ON CONFLICT (fleet_id) DO UPDATE SET version = greatest(report_versions.version + 1, now_us);
    END IF;
    RETURN NULL;
END $$
"""
_PG_TRIGGERS = (
    "CREATE TRIGGER report_version_trip_results AFTER INSERT OR UPDATE OR DELETE ON trip_results "
    "FOR EACH ROW EXECUTE FUNCTION report_version_bump()",
    "CREATE TRIGGER report_version_trips_delete AFTER DELETE ON trips "
    "FOR EACH ROW EXECUTE FUNCTION report_version_bump()",
    "CREATE TRIGGER report_version_trips_update AFTER UPDATE OF fleet_id, driver_id, start_s ON trips "
    "FOR EACH ROW WHEN (OLD.fleet_id IS DISTINCT FROM NEW.fleet_id OR OLD.driver_id IS DISTINCT FROM "
    "NEW.driver_id OR OLD.start_s IS DISTINCT FROM NEW.start_s) EXECUTE FUNCTION report_version_bump()",
)


_SQLITE_NOW_US = "CAST((julianday('now') - 2440587.5) * 86400000000.0 AS INTEGER)"


def _sqlite_bump(ref: str) -> str:
    return (
        f"INSERT OR IGNORE INTO report_versions (fleet_id, version) VALUES ({ref}.fleet_id, 0); "
        f"UPDATE report_versions SET version = max(version + 1, {_SQLITE_NOW_US}) WHERE fleet_id = {ref}.fleet_id;"
    )


_SQLITE_TRIGGERS = (
    f"CREATE TRIGGER report_version_trip_results_insert AFTER INSERT ON trip_results BEGIN {_sqlite_bump('NEW')} END",
    "CREATE TRIGGER report_version_trip_results_update AFTER UPDATE ON trip_results BEGIN "
    f"{_sqlite_bump('OLD')} {_sqlite_bump('NEW')} END",
    f"CREATE TRIGGER report_version_trip_results_delete AFTER DELETE ON trip_results BEGIN {_sqlite_bump('OLD')} END",
    f"CREATE TRIGGER report_version_trips_delete AFTER DELETE ON trips BEGIN {_sqlite_bump('OLD')} END",
    "CREATE TRIGGER report_version_trips_update AFTER UPDATE OF fleet_id, driver_id, start_s ON trips "
    "WHEN (OLD.fleet_id IS NOT NEW.fleet_id OR OLD.driver_id IS NOT NEW.driver_id OR OLD.start_s IS NOT NEW.start_s) "
    "AND EXISTS (SELECT 1 FROM trip_results WHERE trip_id = OLD.id) "
    f"BEGIN {_sqlite_bump('OLD')} {_sqlite_bump('NEW')} END",
)
_SQLITE_NAMES = (
    "report_version_trip_results_insert",
    "report_version_trip_results_update",
    "report_version_trip_results_delete",
    "report_version_trips_delete",
    "report_version_trips_update",
)


def upgrade() -> None:
    with op.batch_alter_table("report_rollups", schema=None) as batch_op:
        batch_op.add_column(sa.Column("agg_f8", sa.LargeBinary(), nullable=True))
    op.create_table(
        "report_versions",
        sa.Column("fleet_id", sa.BigInteger().with_variant(sa.Integer(), "sqlite"), nullable=False),
        sa.Column("version", sa.BigInteger(), nullable=False),
        sa.PrimaryKeyConstraint("fleet_id"),
    )
    if op.get_bind().dialect.name == "postgresql":
        op.execute(_PG_FUNCTION)
        for ddl in _PG_TRIGGERS:
            op.execute(ddl)
    else:
        for ddl in _SQLITE_TRIGGERS:
            op.execute(ddl)


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("DROP TRIGGER IF EXISTS report_version_trip_results ON trip_results")
        op.execute("DROP TRIGGER IF EXISTS report_version_trips_delete ON trips")
        op.execute("DROP TRIGGER IF EXISTS report_version_trips_update ON trips")
        op.execute("DROP FUNCTION IF EXISTS report_version_bump()")
    else:
        for name in _SQLITE_NAMES:
            op.execute(f"DROP TRIGGER IF EXISTS {name}")
    op.drop_table("report_versions")
    # rows in the binary layout cannot be read without the column: drop them (rebuild-rollup restores them)
    op.execute("DELETE FROM report_rollups WHERE agg_f8 IS NOT NULL")
    with op.batch_alter_table("report_rollups", schema=None) as batch_op:
        batch_op.drop_column("agg_f8")
