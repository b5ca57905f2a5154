"""All SQL of the ingest domain: packets, raw sample and CAN rows, trip rows, the truck's ingest lock.

Two shapes of the same statements:

* synchronous SQLAlchemy Core on a ``Connection`` (SQLite and PostgreSQL): every use case in
  :mod:`service.ingest.service`, run in the caller's transaction (the service commits);
* one asynchronous psycopg statement for PostgreSQL's hot path, :func:`append_continuing_pg`: the
  packet, its block and the trip update in one round trip, committed before it returns.

Every planning transaction of a truck's packets first takes that truck's ingest lock
(:func:`lock_truck`: a transaction-scoped advisory lock plus a row lock on its latest trip on
PostgreSQL; SQLite's ``BEGIN IMMEDIATE`` already serialises writers), so two API processes never plan
the same truck's trips at once, nor plan while the hot path appends.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy import Connection, Table, delete, func, insert, select, text, update

from service.models import (
    CanBlock,
    Device,
    Driver,
    DriverAssignment,
    Fleet,
    Job,
    JobStatus,
    Packet,
    SampleBlock,
    Trip,
    Truck,
)

P = cast(Table, Packet.__table__)
SB = cast(Table, SampleBlock.__table__)
CB = cast(Table, CanBlock.__table__)
T = cast(Table, Trip.__table__)
TRUCKS = cast(Table, Truck.__table__)
FLEETS = cast(Table, Fleet.__table__)

#: first key of the advisory lock that serialises one truck's ingest (ASCII "HW")
TRUCK_LOCK_NAMESPACE = 0x4857
_INT4 = 2**31


def _is_pg(conn: Connection) -> bool:
    return conn.dialect.name == "postgresql"


def truck_lock_key(truck_id: int) -> int:
    """Second key of the truck's advisory lock (trucks beyond 2^31 share keys: harmless, only slower)."""
    return truck_id % _INT4


# ------------------------------------------------------------------------------------------- devices


@dataclass(frozen=True)
class DeviceRow:
    device_id: int
    truck_id: int
    fleet_id: int
    registration: str
    key_hash: str
    revoked: bool


def device_by_prefix(conn: Connection, prefix: str) -> DeviceRow | None:
    """The device with key prefix ``prefix``, its truck's fleet and registration."""
    d = cast(Table, Device.__table__)
    row = conn.execute(
        select(d.c.id, d.c.truck_id, TRUCKS.c.fleet_id, TRUCKS.c.registration, d.c.key_hash, d.c.revoked_at)
        .join(TRUCKS, TRUCKS.c.id == d.c.truck_id)
        .where(d.c.key_prefix == prefix)
    ).first()
    if row is None:
        return None
    return DeviceRow(row.id, row.truck_id, row.fleet_id, row.registration, row.key_hash, row.revoked_at is not None)


DEVICE_BY_PREFIX_PG = (
    "SELECT d.id, d.truck_id, t.fleet_id, t.registration, d.key_hash, d.revoked_at IS NOT NULL"
    " FROM devices d JOIN trucks t ON t.id = d.truck_id WHERE d.key_prefix = %s"
)


async def device_by_prefix_pg(aconn: Any, prefix: str) -> DeviceRow | None:
    """:func:`device_by_prefix` on an autocommit psycopg ``AsyncConnection``."""
    cur = await aconn.execute(DEVICE_BY_PREFIX_PG, (prefix,))
    row = await cur.fetchone()
    return None if row is None else DeviceRow(row[0], row[1], row[2], row[3], row[4], bool(row[5]))


def fleet_time_zone(conn: Connection, fleet_id: int) -> str | None:
    """The fleet's own IANA time zone (``None``: unset, the setting ``trip_timezone`` applies)."""
    return conn.execute(select(FLEETS.c.time_zone).where(FLEETS.c.id == fleet_id)).scalar()


def truck_registration(conn: Connection, truck_id: int) -> str | None:
    return conn.execute(select(TRUCKS.c.registration).where(TRUCKS.c.id == truck_id)).scalar()


# ------------------------------------------------------------------------------------------- locking


def lock_truck(conn: Connection, truck_id: int) -> int | None:
    """Take the truck's ingest lock for this transaction; the truck's fleet id (``None``: no such truck).

    On PostgreSQL: the truck's advisory lock (serialises the planning transactions), then a row lock
    on the truck's latest trip — the row the hot path (:data:`APPEND_CONTINUING_PG`, one autocommit
    statement that locks that row) appends to, so a plan and an append never interleave.
    """
    if _is_pg(conn):
        conn.execute(
            text("SELECT pg_advisory_xact_lock(:ns, :k)"), {"ns": TRUCK_LOCK_NAMESPACE, "k": truck_lock_key(truck_id)}
        )
        conn.execute(
            select(T.c.id)
            .where(T.c.truck_id == truck_id)
            .order_by(T.c.start_s.desc(), T.c.id.desc())
            .limit(1)
            .with_for_update()
        )
    return conn.execute(select(TRUCKS.c.fleet_id).where(TRUCKS.c.id == truck_id)).scalar()


# ------------------------------------------------------------------------------------------- packets


def insert_packet(conn: Connection, values: dict[str, Any]) -> int | None:
    """INSERT the packet row unless (device, seq) exists; its id, or None for an existing seq."""
    from sqlalchemy.dialects import postgresql, sqlite

    ins = postgresql.insert(P) if _is_pg(conn) else sqlite.insert(P)
    stmt = (
        ins.values(**values, received_at=dt.datetime.now(dt.UTC))
        .on_conflict_do_nothing(index_elements=["device_id", "seq"])
        .returning(P.c.id)
    )
    return conn.execute(stmt).scalar()


@dataclass(frozen=True)
class StoredPacket:
    id: int
    content_hash: str
    n_samples: int


def packet_by_seq(conn: Connection, device_id: int, seq: int) -> StoredPacket:
    row = conn.execute(
        select(P.c.id, P.c.content_hash, P.c.n_samples).where(P.c.device_id == device_id, P.c.seq == seq)
    ).one()
    return StoredPacket(row.id, row.content_hash, row.n_samples)


def device_sequence(conn: Connection, device_id: int, at_s: float | None) -> tuple[int, int | None, int | None]:
    """(packets stored, highest seq or None, seq of the first packet whose time range holds ``at_s``)."""
    n, top = conn.execute(select(func.count(), func.max(P.c.seq)).where(P.c.device_id == device_id)).one()
    seq_at = None
    if at_s is not None:
        seq_at = conn.execute(
            select(P.c.seq)
            .where(P.c.device_id == device_id, P.c.t_first <= at_s, P.c.t_last >= at_s)
            .order_by(P.c.seq)
            .limit(1)
        ).scalar()
    return int(n), None if top is None else int(top), None if seq_at is None else int(seq_at)


PACKET_BY_SEQ_PG = "SELECT id, content_hash, n_samples FROM packets WHERE device_id = %s AND seq = %s"


# --------------------------------------------------------------------------------------------- trips


@dataclass
class TripRow:
    """The columns of a trip the lifecycle reads and writes."""

    id: int
    fleet_id: int
    driver_id: int | None
    code: str
    day: str
    start_s: float
    end_s: float | None
    first_sample_s: float
    last_sample_s: float
    ignition_on_s: float | None
    ignition_off_s: float | None
    status: str
    n_samples: int
    n_packets: int
    closed_at: dt.datetime | None


_TRIP_COLS = (
    T.c.id,
    T.c.fleet_id,
    T.c.driver_id,
    T.c.code,
    T.c.day,
    T.c.start_s,
    T.c.end_s,
    T.c.first_sample_s,
    T.c.last_sample_s,
    T.c.ignition_on_s,
    T.c.ignition_off_s,
    T.c.status,
    T.c.n_samples,
    T.c.n_packets,
    T.c.closed_at,
)


def _trip(row: Any) -> TripRow:
    return TripRow(*row)


def latest_trip_starting_by(conn: Connection, truck_id: int, t_s: float) -> TripRow | None:
    """The truck's latest trip starting at or before ``t_s``."""
    row = conn.execute(
        select(*_TRIP_COLS)
        .where(T.c.truck_id == truck_id, T.c.start_s <= t_s)
        .order_by(T.c.start_s.desc(), T.c.id.desc())
        .limit(1)
    ).first()
    return None if row is None else _trip(row)


def trips_overlapping(conn: Connection, truck_id: int, lo_s: float, hi_s: float) -> list[TripRow]:
    """The truck's trips whose extent ``[start_s, last_sample_s]`` meets ``[lo_s, hi_s]``, in start order.

    Trips never overlap each other, so only the latest trip starting before ``lo_s`` can reach into
    the window from the left; the rest start inside it (both found through ``ix_trips_truck_start``).
    """
    first = latest_trip_starting_by(conn, truck_id, lo_s)
    rows = conn.execute(
        select(*_TRIP_COLS)
        .where(T.c.truck_id == truck_id, T.c.start_s > lo_s, T.c.start_s <= hi_s)
        .order_by(T.c.start_s, T.c.id)
    ).all()
    out = [first] if first is not None and first.last_sample_s >= lo_s else []
    return out + [_trip(r) for r in rows]


def latest_event_trip_by(conn: Connection, truck_id: int, t_s: float) -> TripRow | None:
    """The latest trip starting at or before ``t_s`` that has an ignition event (its start or end)."""
    row = conn.execute(
        select(*_TRIP_COLS)
        .where(
            T.c.truck_id == truck_id,
            T.c.start_s <= t_s,
            (T.c.ignition_on_s.is_not(None)) | (T.c.ignition_off_s.is_not(None)),
        )
        .order_by(T.c.start_s.desc(), T.c.id.desc())
        .limit(1)
    ).first()
    return None if row is None else _trip(row)


def first_event_trip_from(conn: Connection, truck_id: int, start_s: float, after_s: float) -> TripRow | None:
    """The first trip starting at or after ``start_s`` with an ignition-on after ``after_s`` or an
    ignition-off at or after it."""
    row = conn.execute(
        select(*_TRIP_COLS)
        .where(
            T.c.truck_id == truck_id,
            T.c.start_s >= start_s,
            (T.c.ignition_on_s > after_s) | (T.c.ignition_off_s >= after_s),
        )
        .order_by(T.c.start_s, T.c.id)
        .limit(1)
    ).first()
    return None if row is None else _trip(row)


def has_trip_starting_after(conn: Connection, truck_id: int, t_s: float) -> bool:
    return conn.execute(select(T.c.id).where(T.c.truck_id == truck_id, T.c.start_s > t_s).limit(1)).first() is not None


def insert_trip(conn: Connection, truck_id: int, values: dict[str, Any]) -> int:
    return int(
        conn.execute(
            insert(T).values(truck_id=truck_id, created_at=dt.datetime.now(dt.UTC), **values).returning(T.c.id)
        ).scalar_one()
    )


def update_trip(conn: Connection, trip_id: int, values: dict[str, Any]) -> None:
    if values:
        conn.execute(update(T).where(T.c.id == trip_id).values(**values))


def delete_trips(conn: Connection, trip_ids: Iterable[int]) -> None:
    ids = list(trip_ids)
    if ids:
        conn.execute(delete(T).where(T.c.id.in_(ids)))


def trips_of_day(conn: Connection, truck_id: int, day: str) -> list[tuple[int, str]]:
    """``(id, code)`` of the truck's trips of ``day`` in start order."""
    rows = conn.execute(
        select(T.c.id, T.c.code).where(T.c.truck_id == truck_id, T.c.day == day).order_by(T.c.start_s, T.c.id)
    ).all()
    return [(r.id, r.code) for r in rows]


def set_trip_code(conn: Connection, trip_id: int, code: str) -> None:
    conn.execute(update(T).where(T.c.id == trip_id).values(code=code))


def driver_at(conn: Connection, truck_id: int, t_s: float) -> int | None:
    """The driver assigned to ``truck_id`` at ``t_s`` (latest assignment starting at or before it)."""
    a = cast(Table, DriverAssignment.__table__)
    return conn.execute(
        select(a.c.driver_id)
        .where(a.c.truck_id == truck_id, a.c.valid_from_s <= t_s)
        .order_by(a.c.valid_from_s.desc(), a.c.id.desc())
        .limit(1)
    ).scalar()


def close_open_trips_before(conn: Connection, truck_id: int, start_s: float) -> list[tuple[int, int]]:
    """Close the truck's open trips starting before ``start_s`` (a later trip exists); ``(id, fleet_id)``."""
    rows = conn.execute(
        select(T.c.id, T.c.fleet_id).where(T.c.truck_id == truck_id, T.c.status == "open", T.c.start_s < start_s)
    ).all()
    if rows:
        conn.execute(
            update(T)
            .where(T.c.id.in_([r.id for r in rows]))
            .values(
                status="closed",
                end_s=func.coalesce(T.c.ignition_off_s, T.c.last_sample_s),
                closed_at=dt.datetime.now(dt.UTC),
            )
        )
    return [(r.id, r.fleet_id) for r in rows]


def idle_open_trips(conn: Connection, cutoff_s: float) -> list[tuple[int, int]]:
    """``(trip id, truck id)`` of open trips whose last data is before ``cutoff_s``."""
    rows = conn.execute(
        select(T.c.id, T.c.truck_id).where(T.c.status == "open", T.c.last_sample_s < cutoff_s).order_by(T.c.truck_id)
    ).all()
    return [(r.id, r.truck_id) for r in rows]


def close_idle_trip(conn: Connection, trip_id: int, cutoff_s: float) -> int | None:
    """Close trip ``trip_id`` if it is still open and idle since before ``cutoff_s``; its fleet id."""
    row = conn.execute(
        select(T.c.fleet_id).where(T.c.id == trip_id, T.c.status == "open", T.c.last_sample_s < cutoff_s)
    ).first()
    if row is None:
        return None
    conn.execute(
        update(T)
        .where(T.c.id == trip_id)
        .values(status="closed", end_s=T.c.last_sample_s, closed_at=dt.datetime.now(dt.UTC))
    )
    return int(row.fleet_id)


# ------------------------------------------------------------------------------------- raw data rows


@dataclass(frozen=True)
class RowRef:
    """A stored raw row of a trip: a sample block (``table="sample"``) or a CAN block (``"can"``)."""

    table: str
    id: int
    packet_id: int
    trip_id: int
    t_first: float
    t_last: float
    n: int
    source: str


def rows_of_trips(conn: Connection, trip_ids: Sequence[int]) -> list[RowRef]:
    """Every sample and CAN block of the trips (without their data)."""
    if not trip_ids:
        return []
    ids = list(trip_ids)
    out = [
        RowRef("sample", r.id, r.packet_id, r.trip_id, r.t_first, r.t_last, r.n, r.source)
        for r in conn.execute(
            select(SB.c.id, SB.c.packet_id, SB.c.trip_id, SB.c.t_first, SB.c.t_last, SB.c.n, SB.c.source).where(
                SB.c.trip_id.in_(ids)
            )
        )
    ]
    out += [
        RowRef("can", r.id, r.packet_id, r.trip_id, r.t_first, r.t_last, r.n, "frames")
        for r in conn.execute(
            select(CB.c.id, CB.c.packet_id, CB.c.trip_id, CB.c.t_first, CB.c.t_last, CB.c.n).where(
                CB.c.trip_id.in_(ids)
            )
        )
    ]
    return out


def sample_block_data(conn: Connection, block_id: int) -> tuple[bytes, str, int]:
    """``(data, signals, packet_id)`` of one sample block."""
    row = conn.execute(select(SB.c.data, SB.c.signals, SB.c.packet_id).where(SB.c.id == block_id)).one()
    return row.data, row.signals, row.packet_id


def can_block_data(conn: Connection, block_id: int) -> tuple[bytes, str, dict[str, Any]]:
    """``(data, dbc_version, counts)`` of one CAN block."""
    row = conn.execute(select(CB.c.data, CB.c.dbc_version, CB.c.counts).where(CB.c.id == block_id)).one()
    return row.data, row.dbc_version, dict(row.counts or {})


def insert_sample_blocks(conn: Connection, rows: list[dict[str, Any]]) -> list[int]:
    """INSERT sample blocks; their ids in order."""
    if not rows:
        return []
    if len(rows) == 1:
        return [int(conn.execute(insert(SB).values(**rows[0]).returning(SB.c.id)).scalar_one())]
    res = conn.execute(insert(SB).returning(SB.c.id, sort_by_parameter_order=True), rows)
    return [int(r[0]) for r in res]


def insert_can_blocks(conn: Connection, rows: list[dict[str, Any]]) -> list[int]:
    if not rows:
        return []
    res = conn.execute(insert(CB).returning(CB.c.id, sort_by_parameter_order=True), rows)
    return [int(r[0]) for r in res]


def delete_rows(conn: Connection, table: str, ids: Iterable[int]) -> None:
    tbl = SB if table == "sample" else CB
    ids = list(ids)
    if ids:
        conn.execute(delete(tbl).where(tbl.c.id.in_(ids)))


def move_rows(conn: Connection, table: str, ids: Iterable[int], trip_id: int) -> None:
    tbl = SB if table == "sample" else CB
    ids = list(ids)
    if ids:
        conn.execute(update(tbl).where(tbl.c.id.in_(ids)).values(trip_id=trip_id))


def append_block(conn: Connection, trip: TripRow, block: dict[str, Any], lo_s: float, hi_s: float) -> None:
    """The hot path on a ``Connection``: add one block to ``trip`` and extend the trip by it."""
    conn.execute(insert(SB).values(**block, trip_id=trip.id))
    conn.execute(
        update(T)
        .where(T.c.id == trip.id)
        .values(
            n_samples=T.c.n_samples + block["n"],
            n_packets=T.c.n_packets + 1,
            last_sample_s=max(trip.last_sample_s, hi_s),
            first_sample_s=min(trip.first_sample_s, lo_s),
        )
    )


# ------------------------------------------------------------------------------------------------ jobs


def pipeline_jobs(conn: Connection, dedupe_keys: Sequence[str]) -> list[tuple[int, str]]:
    """``(job id, status)`` of the queued or running jobs with these dedupe keys."""
    if not dedupe_keys:
        return []
    j = cast(Table, Job.__table__)
    rows = conn.execute(
        select(j.c.id, j.c.status).where(
            j.c.dedupe_key.in_(list(dedupe_keys)), j.c.status.in_([JobStatus.QUEUED, JobStatus.RUNNING])
        )
    ).all()
    return [(r.id, r.status) for r in rows]


# ------------------------------------------------------------------------------ PostgreSQL hot path

#: One autocommit statement — its own durable transaction: if the truck's latest trip is open and this
#: packet (no ignition events, no CAN frames, no silence longer than the idle gap inside) simply
#: continues it — it starts at or after the trip's start and within the idle gap of its last data,
#: or inside its ignition cycle — insert the packet, its block and extend the trip; otherwise write
#: nothing (the caller plans the packet). ``packet_id`` is NULL for a seq that exists already.
#:
#: Concurrency: ``FOR UPDATE`` locks the latest trip's row. A planning transaction locks that row
#: first (:func:`lock_truck`) and changes it whenever the trip stops being the open latest one (it
#: closes it when a later trip appears, deletes it when merging, updates it when re-planning), so
#: this statement either runs before the plan reads anything or re-checks the row's committed
#: version after it (READ COMMITTED re-evaluation) and then writes nothing.
APPEND_CONTINUING_PG = """
WITH cur AS (
    SELECT id, fleet_id, start_s, last_sample_s, ignition_off_s, status FROM trips
    WHERE truck_id = %(truck_id)s AND start_s <= %(hi)s + %(gap)s
    ORDER BY start_s DESC, id DESC LIMIT 1
    FOR UPDATE
), ok AS (
    SELECT id, fleet_id FROM cur
    WHERE status = 'open' AND start_s <= %(lo)s AND (
        (ignition_off_s IS NULL AND %(lo)s <= last_sample_s + %(gap)s)
        OR (ignition_off_s IS NOT NULL AND %(hi)s <= ignition_off_s))
), pkt AS (
    INSERT INTO packets (device_id, seq, content_hash, t_first, t_last, n_samples, n_frames, received_at)
    SELECT %(device_id)s, %(seq)s, %(hash)s, %(lo)s, %(hi)s, %(n)s, 0, now() FROM ok
    ON CONFLICT (device_id, seq) DO NOTHING
    RETURNING id
), blk AS (
    INSERT INTO sample_blocks (packet_id, trip_id, t_first, t_last, n, signals, source, data)
    SELECT pkt.id, ok.id, %(lo)s, %(hi)s, %(n)s, %(signals)s, 'signals', %(data)s FROM pkt, ok
    RETURNING trip_id
), upd AS (
    UPDATE trips SET n_samples = trips.n_samples + %(n)s, n_packets = trips.n_packets + 1,
        last_sample_s = GREATEST(trips.last_sample_s, %(hi)s)
    FROM blk WHERE trips.id = blk.trip_id
    RETURNING trips.id
)
SELECT (SELECT id FROM ok), (SELECT fleet_id FROM ok), (SELECT id FROM pkt), (SELECT count(*) FROM upd)
"""


@dataclass(frozen=True)
class AppendOutcome:
    """What :func:`append_continuing_pg` did: ``trip_id`` None = not a continuation (nothing written);
    ``packet_id`` None with a trip = the seq exists already (``existing`` holds it)."""

    trip_id: int | None
    fleet_id: int | None
    packet_id: int | None
    existing: StoredPacket | None


async def append_continuing_pg(aconn: Any, params: dict[str, Any]) -> AppendOutcome:
    """The hot path on an autocommit psycopg ``AsyncConnection``: :data:`APPEND_CONTINUING_PG`, one
    round trip, committed (durable) when it returns.

    ``params`` holds ``truck_id, device_id, seq, hash, lo, hi, n, signals, data, gap``.
    """
    cur = await aconn.execute(APPEND_CONTINUING_PG, params)
    trip_id, fleet_id, packet_id, _n = await cur.fetchone()
    existing = None
    if trip_id is not None and packet_id is None:  # a retry or a conflict: rare, one more query
        cur = await aconn.execute(PACKET_BY_SEQ_PG, (params["device_id"], params["seq"]))
        row = await cur.fetchone()
        existing = None if row is None else StoredPacket(row[0], row[1], row[2])
    return AppendOutcome(trip_id, fleet_id, packet_id, existing)


# ------------------------------------------------------------------------------------------------ CAN


def can_rows_of_trip(conn: Connection, trip_id: int) -> list[tuple[int, int, bytes]]:
    """``(id, packet_id, data)`` of the trip's CAN blocks in time order."""
    rows = conn.execute(
        select(CB.c.id, CB.c.packet_id, CB.c.data).where(CB.c.trip_id == trip_id).order_by(CB.c.t_first, CB.c.id)
    ).all()
    return [(r.id, r.packet_id, r.data) for r in rows]


def delete_can_signal_blocks(conn: Connection, trip_id: int) -> None:
    conn.execute(delete(SB).where(SB.c.trip_id == trip_id, SB.c.source == "can"))


def set_can_dbc_version(conn: Connection, ids: Sequence[int], version: str) -> None:
    if ids:
        conn.execute(update(CB).where(CB.c.id.in_(list(ids))).values(dbc_version=version))


def trip_sample_total(conn: Connection, trip_id: int) -> int:
    return int(conn.execute(select(func.coalesce(func.sum(SB.c.n), 0)).where(SB.c.trip_id == trip_id)).scalar_one())


def driver_by_card(conn: Connection, fleet_id: int, card: str) -> int | None:
    d = cast(Table, Driver.__table__)
    return conn.execute(select(d.c.id).where(d.c.fleet_id == fleet_id, d.c.card_id == card).limit(1)).scalar()


def insert_driver(conn: Connection, fleet_id: int, name: str, card: str) -> int:
    d = cast(Table, Driver.__table__)
    return int(
        conn.execute(
            insert(d)
            .values(fleet_id=fleet_id, name=name, card_id=card, created_at=dt.datetime.now(dt.UTC))
            .returning(d.c.id)
        ).scalar_one()
    )


def set_trip_driver(conn: Connection, trip_id: int, driver_id: int) -> None:
    conn.execute(update(T).where(T.c.id == trip_id).values(driver_id=driver_id))


def device_id_by_prefix(conn: Connection, prefix: str) -> int | None:
    d = cast(Table, Device.__table__)
    return conn.execute(select(d.c.id).where(d.c.key_prefix == prefix)).scalar()


def insert_device(conn: Connection, truck_id: int, prefix: str, key_hash: str) -> int:
    d = cast(Table, Device.__table__)
    return int(
        conn.execute(
            insert(d)
            .values(truck_id=truck_id, key_prefix=prefix, key_hash=key_hash, created_at=dt.datetime.now(dt.UTC))
            .returning(d.c.id)
        ).scalar_one()
    )


def max_seq(conn: Connection, device_id: int) -> int:
    """The device's highest packet seq, -1 when it has none."""
    q = select(func.coalesce(func.max(P.c.seq), -1)).where(P.c.device_id == device_id)
    return int(conn.execute(q).scalar_one())


def trip_fleet_status(conn: Connection, trip_id: int) -> tuple[int, str] | None:
    row = conn.execute(select(T.c.fleet_id, T.c.status).where(T.c.id == trip_id)).first()
    return None if row is None else (int(row.fleet_id), str(row.status))


def close_trip(conn: Connection, trip_id: int) -> None:
    conn.execute(
        update(T)
        .where(T.c.id == trip_id)
        .values(
            status="closed",
            end_s=func.coalesce(T.c.ignition_off_s, T.c.last_sample_s),
            closed_at=dt.datetime.now(dt.UTC),
        )
    )
