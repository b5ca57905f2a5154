"""Ingest domain logic: store one validated packet exactly once, inside one transaction.

The caller commits after :func:`store_packet` returns; the HTTP reply is sent only after that commit,
so a 2xx always means the samples are durable. A retried packet (same device and ``seq``, same
content hash) is a duplicate and stores nothing; the same ``seq`` with different content is a
conflict (409).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from service import jobs
from service.errors import Conflict
from service.ingest.blocks import encode_block
from service.ingest.wire import ParsedPacket

if TYPE_CHECKING:
    from service.ingest.can import DecodedFrames
from service.models import Packet, SampleBlock, Trip, TripStatus, Truck
from service.trips.lifecycle import Segment, assign_segments, split_timeline

PIPELINE_JOB = "pipeline"


class Outcome(StrEnum):
    ACCEPTED = "accepted"
    DUPLICATE = "duplicate"


@dataclass(frozen=True)
class IngestResult:
    outcome: Outcome
    packet_id: int
    seq: int
    n_samples: int
    trip_ids: list[int] = field(default_factory=list)
    can: dict[str, int] | None = None
    can_rejects: list[dict[str, Any]] | None = None


def pipeline_dedupe_key(trip_id: int) -> str:
    return f"pipeline:trip:{trip_id}"


def enqueue_pipeline(session: Session, trip_id: int, fleet_id: int, settle_s: float | None = None) -> None:
    """Queue the trip's pipeline run once the trip has been quiet for ``settle_s`` (however many packets
    ask for it: a queued run is pushed back, a running one is rerun after it)."""
    if settle_s is None:
        from service.settings import get_settings

        settle_s = get_settings().pipeline_settle_s
    jobs.enqueue(
        session,
        PIPELINE_JOB,
        {"trip_id": trip_id},
        fleet_id=fleet_id,
        dedupe_key=pipeline_dedupe_key(trip_id),
        priority=50,
        run_after_s=time.time() + settle_s,
    )


def _segment_index(t: np.ndarray, segments: list[Segment]) -> np.ndarray:
    """Index of the segment each timestamp belongs to (segments are cut at ignition-on times)."""
    starts = np.array([s.t_start_s for s in segments[1:]], dtype=np.float64)
    return np.searchsorted(starts, t, side="right")


def _insert_packet(conn: Any, values: dict[str, object]) -> int | None:
    """INSERT the packet row unless (device, seq) exists; its id, or None for an existing seq."""
    dialect = conn.dialect.name
    if dialect == "postgresql":
        from sqlalchemy.dialects.postgresql import insert as dialect_insert
    else:
        from sqlalchemy.dialects.sqlite import insert as dialect_insert
    stmt = (
        dialect_insert(Packet.__table__)
        .values(**values)
        .on_conflict_do_nothing(index_elements=["device_id", "seq"])
        .returning(Packet.__table__.c.id)
    )
    return conn.execute(stmt).scalar()  # type: ignore[no-any-return]


def store_packet(
    session: Session,
    device_id: int,
    truck_id: int,
    pkt: ParsedPacket,
    *,
    idle_gap_s: float,
    tz: str,
    can: DecodedFrames | None = None,
) -> IngestResult:
    """Store ``pkt`` from device ``device_id`` of truck ``truck_id`` (raises :class:`Conflict` for a reused
    seq with other content).

    ``can`` holds the canonical signals decoded from the packet's raw CAN frames: they are stored as a
    separate ``source="can"`` block next to the raw frames, so a re-decode can replace them.
    """
    conn = session.connection()
    truck_row = conn.execute(
        select(Truck.__table__.c.id, Truck.__table__.c.fleet_id)
        .where(Truck.__table__.c.id == truck_id)
        .with_for_update()
    ).first()  # serialises this truck's packets
    if truck_row is None:
        raise LookupError(f"truck {truck_id} does not exist")
    digest = pkt.content_hash()

    sources: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {"signals": dict(pkt.signals)}
    if can is not None and can.signals:
        sources["can"] = can.signals
    t_first, t_last = pkt.time_range
    n_frames = 0 if pkt.can_frames is None else len(pkt.can_frames)
    n_samples = sum(int(t.shape[0]) for cols in sources.values() for t, _ in cols.values())
    packet_id = _insert_packet(
        conn,
        {
            "device_id": device_id,
            "seq": pkt.seq,
            "content_hash": digest,
            "t_first": t_first,
            "t_last": t_last,
            "n_samples": n_samples,
            "n_frames": n_frames,
        },
    )
    if packet_id is None:
        existing = session.execute(
            select(Packet.id, Packet.content_hash, Packet.n_samples).where(
                Packet.device_id == device_id, Packet.seq == pkt.seq
            )
        ).one()
        if existing.content_hash == digest:
            return IngestResult(Outcome.DUPLICATE, existing.id, pkt.seq, existing.n_samples)
        raise Conflict(
            f"seq {pkt.seq} of this device was already accepted with different content",
            details=[{"field": "seq", "reason": "sequence number reused with different content"}],
        )

    all_t = [t for cols in sources.values() for t, _ in cols.values()]
    if pkt.can_frames is not None and n_frames:
        all_t.append(pkt.can_frames.t_s)
    times = np.concatenate(all_t) if all_t else np.empty(0)
    segments = split_timeline(times, pkt.ignition)
    fast = None if pkt.can_frames is not None else _continuing_trip(conn, truck_id, segments, idle_gap_s)
    pairs: list[tuple[Segment, Any]]
    if fast is not None:  # the common case: more data of the truck's open trip
        pairs, closed_ids, was_closed = [(segments[0], fast)], set(), {}
    else:
        truck = session.get(Truck, truck_id)
        assert truck is not None
        pairs, closed_ids = assign_segments(session, truck, segments, idle_gap_s=idle_gap_s, tz=tz)
        was_closed = {trip.id: trip.status == TripStatus.CLOSED and trip.id not in closed_ids for _s, trip in pairs}
        session.flush()

    # one block per (packet, trip, source): all signals' samples of that segment
    if pkt.ignition:
        sources["signals"]["ignition"] = (
            np.array([t for t, _ in pkt.ignition], dtype=np.float64),
            np.array([1.0 if on else 0.0 for _, on in pkt.ignition]),
        )
    rows = []
    per_trip: dict[int, int] = {}
    for source, columns in sources.items():
        per_segment: list[dict[str, tuple[np.ndarray, np.ndarray]]] = [{} for _ in segments]
        if len(segments) == 1:
            per_segment[0] = columns
        else:
            for name, (t, v) in columns.items():
                seg_idx = _segment_index(t, segments)
                for k in np.unique(seg_idx):
                    sel = seg_idx == k
                    per_segment[int(k)][name] = (t[sel], v[sel])
        for k, cols in enumerate(per_segment):
            cols = {n: tv for n, tv in cols.items() if len(tv[0])}
            if not cols:
                continue
            trip = pairs[k][1]
            n = sum(int(t.shape[0]) for name, (t, _v) in cols.items() if name != "ignition")
            rows.append(
                {
                    "packet_id": packet_id,
                    "trip_id": trip.id,
                    "source": source,
                    "t_first": float(min(t[0] for t, _ in cols.values())),
                    "t_last": float(max(t[-1] for t, _ in cols.values())),
                    "n": n,
                    "signals": ",".join(sorted(cols)),
                    "data": encode_block(cols),
                }
            )
            per_trip[trip.id] = per_trip.get(trip.id, 0) + n
    if rows:
        conn.execute(SampleBlock.__table__.insert(), rows)
    if pkt.can_frames is not None and n_frames and can is not None:
        from service.ingest.can import apply_driver_ids, store_frames

        seg_idx = _segment_index(pkt.can_frames.t_s, segments)
        store_frames(session, packet_id, seg_idx, [t for _s, t in pairs], pkt.can_frames, can.counts)
        if can.driver_ids:
            for _seg, trip in pairs:
                apply_driver_ids(session, trip, can.driver_ids)

    trips = {trip.id: trip for _seg, trip in pairs}
    t = Trip.__table__
    for trip_id in trips:
        values: dict[str, Any] = {"n_samples": t.c.n_samples + per_trip.get(trip_id, 0), "n_packets": t.c.n_packets + 1}
        if fast is not None:
            values["first_sample_s"] = min(fast.first_sample_s, segments[0].t_start_s)
            values["last_sample_s"] = max(fast.last_sample_s, segments[0].t_end_s)
        conn.execute(t.update().where(t.c.id == trip_id).values(**values))
        if was_closed.get(trip_id):
            closed_ids.add(trip_id)  # late data for a finished trip: rerun its pipeline
    for trip_id in sorted(closed_ids):
        fleet_id = trips[trip_id].fleet_id if trip_id in trips else truck_row.fleet_id
        enqueue_pipeline(session, trip_id, fleet_id)
    return IngestResult(Outcome.ACCEPTED, packet_id, pkt.seq, n_samples, sorted(trips))


@dataclass(frozen=True)
class _OpenTrip:
    id: int
    fleet_id: int
    first_sample_s: float
    last_sample_s: float


def _continuing_trip(conn: Any, truck_id: int, segments: list[Segment], idle_gap_s: float) -> _OpenTrip | None:
    """The open trip a packet without ignition events simply continues, or None (take the general path).

    The latest trip of the truck starting before the packet's end (plus the idle gap) must start at or
    before the packet, be open, and have had data within the idle gap — exactly the trip
    :func:`~service.trips.lifecycle.assign_segments` would choose, found with one indexed query.
    """
    if len(segments) != 1 or segments[0].ignition_on or segments[0].ignition_off_s is not None:
        return None
    seg = segments[0]
    t = Trip.__table__
    row = conn.execute(
        select(t.c.id, t.c.fleet_id, t.c.start_s, t.c.first_sample_s, t.c.last_sample_s, t.c.ignition_off_s, t.c.status)
        .where(t.c.truck_id == truck_id, t.c.start_s <= seg.t_end_s + idle_gap_s)
        .order_by(t.c.start_s.desc(), t.c.id.desc())
        .limit(1)
    ).first()
    if row is None or row.status != TripStatus.OPEN or row.ignition_off_s is not None:
        return None
    if not row.start_s <= seg.t_start_s <= row.last_sample_s + idle_gap_s:
        return None
    return _OpenTrip(row.id, row.fleet_id, row.first_sample_s, row.last_sample_s)
