"""Ingest use cases: store one validated packet exactly once, and keep every trip right whatever the order.

:func:`store_packet` runs inside the caller's transaction (the caller commits; the HTTP reply is sent
only after that commit, so a 2xx always means the samples are durable). A retried packet (same
device and ``seq``, same content hash) is a duplicate and stores nothing; the same ``seq`` with
different content is a conflict (409).

Trip attribution (the rules are in :mod:`service.trips.lifecycle`):

* the common case — a packet without ignition events that continues the truck's open trip — appends
  one block and extends the trip (on PostgreSQL in a single pipelined round trip,
  :func:`service.ingest.repository.append_continuing_pg`);
* every other packet re-plans the stretch of the truck's timeline it can affect
  (:func:`_window`): the trips within the idle gap of it, and, for a late ignition event, the rest of
  the ignition cycle it changes. Stored rows are split where a new ignition cut falls inside them,
  the stretch is planned with :func:`~service.trips.lifecycle.plan_trips`, and the plan is written
  back: rows move between trips, trips are created, extended, split, merged and deleted, codes of
  the touched days are renumbered, and the pipelines of changed closed trips are queued again.

Everything happens with the truck's ingest lock held (:func:`~service.ingest.repository.lock_truck`),
so concurrent API processes never plan one truck at the same time.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as dt
import time
from collections.abc import AsyncIterator, Hashable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
import psycopg
from prometheus_client import Counter
from sqlalchemy import Connection
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from pipelines.can.dbc import dbc_version
from pipelines.can.frames import concat_frames
from service import auth, deps, jobs
from service.errors import Conflict, DatabaseUnavailable, Forbidden, HaulwiseError, Overloaded, Unauthorized
from service.ingest import repository as repo
from service.ingest.blocks import decode_block, encode_block
from service.ingest.can import (
    IMPORT_DEVICE_PREFIX,
    DecodedFrames,
    decode,
    decode_stored_frames,
    driver_card,
    encode_frames,
)
from service.ingest.schemas import Columns, DeviceSequence, ParsedPacket
from service.ingest.wire import DecodeLimits, decode_body, parse_packet, values_budget
from service.models import TripStatus
from service.reports import rollup as report_rollup
from service.trips.lifecycle import (
    Ignition,
    Span,
    TripPlan,
    day_codes,
    packet_bounds,
    plan_trips,
    straddling_cuts,
    trip_day,
    unique_events,
)

PIPELINE_JOB = "pipeline"
#: accepted packets by how they were stored: "append" (the hot path) or "plan" (attribution re-planned)
STORE_PATH = Counter("haulwise_ingest_store_path_total", "accepted packets by storage path", ["path"])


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


def cancel_pipelines(session: Session, trip_ids: list[int]) -> None:
    """Cancel the queued or running pipeline jobs of trips that no longer exist (merged into others)."""
    from service.models import Job

    conn = session.connection()
    for job_id, _status in repo.pipeline_jobs(conn, [pipeline_dedupe_key(i) for i in trip_ids]):
        job = session.get(Job, job_id)
        if job is not None:
            jobs.request_cancel(session, job)
    session.flush()


# ---------------------------------------------------------------------------------------- packets


def packet_columns(pkt: ParsedPacket, can: DecodedFrames | None) -> dict[str, Columns]:
    """The packet's sample columns per source: the logger's own signals (plus its ignition events as the
    ``ignition`` signal, 1 = on) and, when it sent raw CAN frames, the signals decoded from them."""
    sources: dict[str, Columns] = {"signals": dict(pkt.signals)}
    if pkt.ignition:
        sources["signals"]["ignition"] = (
            np.array([t for t, _ in pkt.ignition], dtype=np.float64),
            np.array([1.0 if on else 0.0 for _, on in pkt.ignition]),
        )
    if can is not None and can.signals:
        sources["can"] = dict(can.signals)
    return sources


def _n_samples(cols: Columns) -> int:
    return sum(int(t.shape[0]) for name, (t, _v) in cols.items() if name != "ignition")


def _block_row(packet_id: int, source: str, cols: Columns) -> dict[str, Any]:
    return {
        "packet_id": packet_id,
        "source": source,
        "t_first": float(min(t[0] for t, _ in cols.values())),
        "t_last": float(max(t[-1] for t, _ in cols.values())),
        "n": _n_samples(cols),
        "signals": ",".join(sorted(cols)),
        "data": encode_block(cols),
    }


def is_simple_continuation(pkt: ParsedPacket, idle_gap_s: float) -> bool:
    """No ignition events, no CAN frames, and no silence longer than the idle gap inside the packet —
    the only packets the hot path may append (anything else is planned)."""
    if pkt.ignition or pkt.can_frames is not None or not pkt.signals:
        return False
    lo, hi = pkt.time_range
    if hi - lo <= idle_gap_s:
        return True
    t = np.sort(np.concatenate([t for t, _ in pkt.signals.values()]))
    return not bool((np.diff(t) > idle_gap_s).any())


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
    """Store ``pkt`` from device ``device_id`` of truck ``truck_id`` in the session's transaction (raises
    :class:`Conflict` for a reused seq with other content, ``LookupError`` for an unknown truck).

    A new or re-planned trip's ``day`` and code (``YYYY.MM.DD-n``) are in the fleet's time zone, else in
    ``tz`` (the setting ``trip_timezone``).

    ``can`` holds the canonical signals decoded from the packet's raw CAN frames: they are stored as a
    separate ``source="can"`` block next to the raw frames, so a re-decode can replace them.
    """
    conn = session.connection()
    fleet_id = repo.lock_truck(conn, truck_id)
    if fleet_id is None:
        raise LookupError(f"truck {truck_id} does not exist")
    digest = pkt.content_hash()
    sources = packet_columns(pkt, can)
    n_samples = sum(_n_samples(c) for c in sources.values())
    t_first, t_last = pkt.time_range
    n_frames = 0 if pkt.can_frames is None else len(pkt.can_frames)
    packet_id = repo.insert_packet(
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
        return _existing(conn, device_id, pkt.seq, digest)
    if is_simple_continuation(pkt, idle_gap_s):
        trip = _continued_trip(conn, truck_id, t_first, t_last, idle_gap_s)
        if trip is not None:
            repo.append_block(conn, trip, {**_block_row(packet_id, "signals", sources["signals"])}, t_first, t_last)
            STORE_PATH.labels("append").inc()
            return IngestResult(Outcome.ACCEPTED, packet_id, pkt.seq, n_samples, [trip.id])
    trip_ids = attribute_packet(
        session,
        truck_id,
        fleet_id,
        packet_id,
        pkt,
        sources,
        can,
        idle_gap_s=idle_gap_s,
        tz=repo.fleet_time_zone(conn, fleet_id) or tz,  # trip days and codes in the fleet's local time
    )
    STORE_PATH.labels("plan").inc()
    return IngestResult(Outcome.ACCEPTED, packet_id, pkt.seq, n_samples, trip_ids)


def _existing(conn: Connection, device_id: int, seq: int, digest: str) -> IngestResult:
    """A seq that exists already: the same content is a duplicate (stores nothing), other content a 409."""
    existing = repo.packet_by_seq(conn, device_id, seq)
    if existing.content_hash == digest:
        return IngestResult(Outcome.DUPLICATE, existing.id, seq, existing.n_samples)
    raise conflict(seq)


def conflict(seq: int) -> Conflict:
    return Conflict(
        f"seq {seq} of this device was already accepted with different content",
        details=[{"field": "seq", "reason": "sequence number reused with different content"}],
    )


def _continued_trip(conn: Connection, truck_id: int, lo: float, hi: float, idle_gap_s: float) -> repo.TripRow | None:
    """The open trip a simple packet ``[lo, hi]`` continues — the same test as the PostgreSQL hot path."""
    trip = repo.latest_trip_starting_by(conn, truck_id, hi + idle_gap_s)
    if trip is None or trip.status != TripStatus.OPEN or trip.start_s > lo:
        return None
    if trip.ignition_off_s is None:
        return trip if lo <= trip.last_sample_s + idle_gap_s else None
    return trip if hi <= trip.ignition_off_s else None


# ------------------------------------------------------------------------------------ attribution


@dataclass
class _Window:
    trips: dict[int, repo.TripRow]
    rows: dict[Hashable, repo.RowRef]
    events: list[Ignition]


def _trip_events(trip: repo.TripRow) -> list[Ignition]:
    out = []
    if trip.ignition_on_s is not None:
        out.append(Ignition(trip.ignition_on_s, True))
    if trip.ignition_off_s is not None:
        out.append(Ignition(trip.ignition_off_s, False))
    return out


def _window(
    conn: Connection, truck_id: int, lo: float, hi: float, new_events: list[Ignition], idle_gap_s: float
) -> _Window:
    """The trips a packet spanning ``[lo, hi]`` with ``new_events`` can change, their rows and events.

    Trips within the idle gap of the packet; for a new ignition-off, every trip back to the ignition-on
    before it (they may now form one ignition cycle); for a new ignition-on, every trip up to the
    ignition-off after it. Trips outside stay as they are: a silence longer than the idle gap or an
    unchanged cut separates them from everything that changes. Purged trips (samples only in their
    archive) are frozen history and left out.
    """
    w_lo, w_hi = lo - idle_gap_s, hi + idle_gap_s
    for ev in new_events:
        if not ev.on:
            prev = repo.latest_event_trip_by(conn, truck_id, ev.t_s)
            if (
                prev is not None
                and prev.ignition_on_s is not None
                and (prev.ignition_off_s is None or prev.ignition_off_s >= ev.t_s)
            ):
                w_lo = min(w_lo, prev.ignition_on_s)
        else:
            here = repo.latest_trip_starting_by(conn, truck_id, ev.t_s)
            nxt = repo.first_event_trip_from(conn, truck_id, here.start_s if here else -np.inf, ev.t_s)
            if (
                nxt is not None
                and nxt.ignition_off_s is not None
                and (nxt.ignition_on_s is None or nxt.ignition_on_s <= ev.t_s)
            ):
                w_hi = max(w_hi, nxt.ignition_off_s)
    trips = {t.id: t for t in repo.trips_overlapping(conn, truck_id, w_lo, w_hi)}
    refs = repo.rows_of_trips(conn, list(trips))
    with_rows = {r.trip_id for r in refs}
    for tid in [tid for tid, t in trips.items() if tid not in with_rows and t.n_samples > 0]:
        del trips[tid]  # purged: its samples live only in its archive
    events = [e for t in trips.values() for e in _trip_events(t)]
    return _Window(trips, {(r.table, r.id): r for r in refs}, events)


def _split_row(conn: Connection, ref: repo.RowRef, cuts: list[Ignition]) -> list[repo.RowRef]:
    """Replace a stored row that straddles ignition cuts by one row per side (same packet, same trip)."""
    bounds = np.array(sorted(c.cut_s for c in cuts))
    new: list[repo.RowRef] = []
    if ref.table == "sample":
        data, _names, packet_id = repo.sample_block_data(conn, ref.id)
        parts: dict[int, Columns] = {}
        for name, (t, v) in decode_block(data).items():
            idx = np.searchsorted(bounds, t, "right")
            for k in np.unique(idx):
                sel = idx == k
                parts.setdefault(int(k), {})[name] = (t[sel], v[sel])
        rows = [
            {**_block_row(packet_id, ref.source, cols), "trip_id": ref.trip_id} for _k, cols in sorted(parts.items())
        ]
        ids = repo.insert_sample_blocks(conn, rows)
        new = [
            repo.RowRef("sample", i, packet_id, ref.trip_id, r["t_first"], r["t_last"], r["n"], ref.source)
            for i, r in zip(ids, rows, strict=True)
        ]
    else:
        data, version, counts = repo.can_block_data(conn, ref.id)
        frames = decode_stored_frames(data)
        idx = np.searchsorted(bounds, frames.t_s, "right")
        rows = []
        for k in np.unique(idx):
            part = frames.take(np.flatnonzero(idx == k))
            rows.append(
                {
                    "packet_id": ref.packet_id,
                    "trip_id": ref.trip_id,
                    "t_first": float(part.t_s.min()),
                    "t_last": float(part.t_s.max()),
                    "n": len(part),
                    "dbc_version": version,
                    "counts": counts,
                    "data": encode_frames(part),
                }
            )
        ids = repo.insert_can_blocks(conn, rows)
        new = [
            repo.RowRef("can", i, ref.packet_id, ref.trip_id, r["t_first"], r["t_last"], r["n"], "frames")
            for i, r in zip(ids, rows, strict=True)
        ]
    repo.delete_rows(conn, ref.table, [ref.id])
    return new


@dataclass
class _NewRow:
    table: str  # "sample" | "can"
    values: dict[str, Any]


def _new_rows(
    packet_id: int,
    sources: dict[str, Columns],
    frames: Any,
    can: DecodedFrames | None,
    bounds: np.ndarray,
) -> dict[Hashable, _NewRow]:
    """The packet's rows, one per (table, source, piece) — pieces cut at ``bounds``."""
    out: dict[Hashable, _NewRow] = {}
    for source, cols in sources.items():
        pieces: dict[int, Columns] = {}
        for name, (t, v) in cols.items():
            idx = np.searchsorted(bounds, t, "right")
            if idx.size and idx[0] == idx[-1]:
                pieces.setdefault(int(idx[0]), {})[name] = (t, v)
                continue
            for k in np.unique(idx):
                sel = idx == k
                pieces.setdefault(int(k), {})[name] = (t[sel], v[sel])
        for k, piece in pieces.items():
            out[("new", "sample", source, k)] = _NewRow("sample", _block_row(packet_id, source, piece))
    if frames is not None and len(frames) and can is not None:
        idx = np.searchsorted(bounds, frames.t_s, "right")
        for k in np.unique(idx):
            part = frames.take(np.flatnonzero(idx == k))
            out[("new", "can", "frames", int(k))] = _NewRow(
                "can",
                {
                    "packet_id": packet_id,
                    "t_first": float(part.t_s.min()),
                    "t_last": float(part.t_s.max()),
                    "n": len(part),
                    "dbc_version": dbc_version(),
                    "counts": can.counts,
                    "data": encode_frames(part),
                },
            )
    return out


def attribute_packet(
    session: Session,
    truck_id: int,
    fleet_id: int,
    packet_id: int,
    pkt: ParsedPacket,
    sources: dict[str, Columns],
    can: DecodedFrames | None,
    *,
    idle_gap_s: float,
    tz: str,
) -> list[int]:
    """Plan the packet's stretch of the truck's timeline and write the plan; the ids of the trips that
    hold the packet's rows."""
    conn = session.connection()
    own_events = [Ignition(t, on) for t, on in pkt.ignition]
    lo, hi = pkt.time_range
    win = _window(conn, truck_id, lo, hi, own_events, idle_gap_s)
    events = unique_events([*win.events, *own_events])
    times = [t for cols in sources.values() for t, _ in cols.values()]
    if pkt.can_frames is not None and len(pkt.can_frames):
        times.append(pkt.can_frames.t_s)
    bounds = packet_bounds(np.concatenate(times) if times else np.empty(0), events, idle_gap_s)
    new_rows = _new_rows(packet_id, sources, pkt.can_frames, can, bounds)

    # rows that a new ignition cut now falls inside are split first, so that no row straddles a cut
    for key, ref in list(win.rows.items()):
        span = Span(key, ref.t_first, ref.t_last)
        cuts = straddling_cuts(span, events)
        if cuts:
            del win.rows[key]
            for part in _split_row(conn, ref, cuts):
                win.rows[(part.table, part.id)] = part
    spans = [Span(k, r.t_first, r.t_last, r.n, r.packet_id) for k, r in win.rows.items()]
    spans += [Span(k, r.values["t_first"], r.values["t_last"], r.values["n"], packet_id) for k, r in new_rows.items()]
    plans = plan_trips(spans, events, idle_gap_s)
    return _write_plan(session, truck_id, fleet_id, win, plans, new_rows, can, tz=tz)


def _match(plans: list[TripPlan], win: _Window) -> list[int | None]:
    """Which existing trip each planned trip continues: the one contributing most of its samples
    (greedy, ties to the older trip); ``None`` for a new trip."""
    weights: list[tuple[int, int, int]] = []
    for i, plan in enumerate(plans):
        w: dict[int, int] = {}
        for key in plan.members:
            ref = win.rows.get(key)
            if ref is not None:
                w[ref.trip_id] = w.get(ref.trip_id, 0) + ref.n + 1
        for tid, trip in win.trips.items():
            if plan.ignition_on_s is not None and trip.ignition_on_s == plan.ignition_on_s:
                w[tid] = w.get(tid, 0) + 1
            if plan.ignition_off_s is not None and trip.ignition_off_s == plan.ignition_off_s:
                w[tid] = w.get(tid, 0) + 1
        weights += [(-n, tid, i) for tid, n in w.items()]
    out: list[int | None] = [None] * len(plans)
    taken: set[int] = set()
    for _neg, tid, i in sorted(weights):
        if out[i] is None and tid not in taken:
            out[i] = tid
            taken.add(tid)
    return out


def _write_plan(
    session: Session,
    truck_id: int,
    fleet_id: int,
    win: _Window,
    plans: list[TripPlan],
    new_rows: dict[Hashable, _NewRow],
    can: DecodedFrames | None,
    *,
    tz: str,
) -> list[int]:
    conn = session.connection()
    matched = _match(plans, win)
    later_exists = bool(plans) and repo.has_trip_starting_after(conn, truck_id, plans[-1].last_s)
    now = dt.datetime.now(dt.UTC)
    days: set[str] = {t.day for t in win.trips.values()}
    changed: dict[int, bool] = {}
    written: list[tuple[int, bool]] = []
    packet_trips: set[int] = set()
    for i, (plan, old_id) in enumerate(zip(plans, matched, strict=True)):
        old = win.trips.get(old_id) if old_id is not None else None
        is_latest = i == len(plans) - 1 and not later_exists
        # over once ignition went off or a later trip began; the truck's latest trip without an
        # ignition-off is open (reopened if the idle sweep had closed it: the sweep closes it again)
        closed = plan.ignition_off_s is not None or not is_latest
        day = trip_day(plan.first_s, tz)
        days.add(day)
        values: dict[str, Any] = {
            "start_s": plan.first_s,
            "first_sample_s": plan.first_s,
            "last_sample_s": plan.last_s,
            "ignition_on_s": plan.ignition_on_s,
            "ignition_off_s": plan.ignition_off_s,
            "n_samples": plan.n_samples,
            "n_packets": len(plan.packet_ids),
            "day": day,
            "status": TripStatus.CLOSED if closed else TripStatus.OPEN,
            "end_s": (plan.ignition_off_s if plan.ignition_off_s is not None else plan.last_s) if closed else None,
        }
        if old is not None and old.start_s == plan.first_s:
            values["driver_id"] = old.driver_id
        else:
            values["driver_id"] = repo.driver_at(conn, truck_id, plan.first_s)
        if closed:
            values["closed_at"] = old.closed_at if old is not None and old.status == TripStatus.CLOSED else now
        else:
            values["closed_at"] = None
        if old is None:
            trip_id = repo.insert_trip(conn, truck_id, {**values, "fleet_id": fleet_id, "code": ""})
            changed[trip_id] = True
        else:
            trip_id = old.id
            diff = {k: v for k, v in values.items() if getattr(old, k) != v}
            repo.update_trip(conn, trip_id, diff)
            changed[trip_id] = changed.get(trip_id, False) or bool(diff)
        written.append((trip_id, closed))
        # rows: move the stored ones that changed trip, insert the packet's
        moves: dict[str, list[int]] = {}
        inserts: dict[str, list[dict[str, Any]]] = {}
        for key in plan.members:
            ref = win.rows.get(key)
            if ref is not None:
                if ref.trip_id != trip_id:
                    moves.setdefault(ref.table, []).append(ref.id)
                    changed[trip_id] = True
                    changed[ref.trip_id] = True
            else:
                row = new_rows[key]
                inserts.setdefault(row.table, []).append({**row.values, "trip_id": trip_id})
                changed[trip_id] = True
                packet_trips.add(trip_id)
        for table, ids in moves.items():
            repo.move_rows(conn, table, ids, trip_id)
        repo.insert_sample_blocks(conn, inserts.get("sample", []))
        repo.insert_can_blocks(conn, inserts.get("can", []))
    gone = [tid for tid in win.trips if tid not in set(matched)]
    if gone:
        cancel_pipelines(session, gone)
        repo.delete_trips(conn, gone)
        # the report rollup drops the deleted trips' results (each driver-day recomputed from what is left)
        report_rollup.refresh(session, fleet_id, [(win.trips[t].start_s, win.trips[t].driver_id) for t in gone])
    for day in sorted(days):
        trips = repo.trips_of_day(conn, truck_id, day)
        for (tid, code), want in zip(trips, day_codes(day, len(trips)), strict=True):
            if code != want:
                repo.set_trip_code(conn, tid, want)
    if can is not None and can.driver_ids:
        for tid in sorted(packet_trips):
            apply_driver_ids(session, tid, fleet_id, can.driver_ids)
    # an open trip with a later trip after it is over; and queue the pipeline of every changed closed trip
    to_queue: dict[int, int] = {}
    if plans and not later_exists:
        to_queue.update(repo.close_open_trips_before(conn, truck_id, plans[-1].first_s))
    for trip_id, closed in written:
        if closed and changed.get(trip_id):
            to_queue[trip_id] = fleet_id
    for trip_id in sorted(to_queue):
        enqueue_pipeline(session, trip_id, to_queue[trip_id])
    return sorted(packet_trips)


# ------------------------------------------------------------------------------------------ sweep


def close_idle_trips(session: Session, now_s: float, idle_gap_s: float) -> list[int]:
    """Close every open trip whose last data is older than ``idle_gap_s`` (each with its truck's ingest
    lock held, so a packet arriving meanwhile is never lost to a stale decision); returns their ids."""
    conn = session.connection()
    cutoff = now_s - idle_gap_s
    closed = []
    locked: set[int] = set()
    for trip_id, truck_id in repo.idle_open_trips(conn, cutoff):
        if truck_id not in locked:
            repo.lock_truck(conn, truck_id)
            locked.add(truck_id)
        if repo.close_idle_trip(conn, trip_id, cutoff) is not None:
            closed.append(trip_id)
    return closed


# -------------------------------------------------------------------------------------------- CAN


def apply_driver_ids(session: Session, trip_id: int, fleet_id: int, driver_ids: list[tuple[float, str]]) -> None:
    """A driver card seen on the bus (DI) names the trip's driver; an unknown card gets a driver record."""
    card = driver_card(driver_ids)
    if card is None:
        return
    conn = session.connection()
    driver_id = repo.driver_by_card(conn, fleet_id, card)
    if driver_id is None:
        driver_id = repo.insert_driver(conn, fleet_id, f"Driver card {card}", card)
    repo.set_trip_driver(conn, trip_id, driver_id)


def redecode_trip(session: Session, trip_id: int, idle_gap_s: float | None = None) -> dict[str, Any]:
    """Rebuild the trip's CAN-decoded signals from its stored raw frames with the current DBC.

    Decoding the whole trip at once also reassembles multi-packet messages that were split across
    ingest packets. The decoded samples are stored as one block per stretch without a silence longer
    than the idle gap (so no row bridges a silence, see :mod:`service.trips.lifecycle`).
    """
    if idle_gap_s is None:
        from service.settings import get_settings

        idle_gap_s = get_settings().trip_idle_gap_s
    conn = session.connection()
    version = dbc_version()
    rows = repo.can_rows_of_trip(conn, trip_id)
    if not rows:
        return {"trip_id": trip_id, "frames": 0, "samples": 0, "dbc_version": version}
    frames = concat_frames([decode_stored_frames(data) for _i, _p, data in rows]).sorted_by_time()
    dec = decode(frames)
    repo.delete_can_signal_blocks(conn, trip_id)
    n = sum(int(t.shape[0]) for t, _ in dec.signals.values())
    if n:
        times = np.concatenate([t for t, _ in dec.signals.values()])
        bounds = packet_bounds(times, [], idle_gap_s)
        pieces: dict[int, Columns] = {}
        for name, (t, v) in dec.signals.items():
            idx = np.searchsorted(bounds, t, "right")
            for k in np.unique(idx):
                sel = idx == k
                pieces.setdefault(int(k), {})[name] = (t[sel], v[sel])
        repo.insert_sample_blocks(
            conn, [{**_block_row(rows[0][1], "can", cols), "trip_id": trip_id} for _k, cols in sorted(pieces.items())]
        )
    repo.set_can_dbc_version(conn, [i for i, _p, _d in rows], version)
    fs = repo.trip_fleet_status(conn, trip_id)
    if fs is not None:
        apply_driver_ids(session, trip_id, fs[0], dec.driver_ids)
        repo.update_trip(conn, trip_id, {"n_samples": repo.trip_sample_total(conn, trip_id)})
    return {"trip_id": trip_id, "frames": len(frames), "samples": n, "dbc_version": version, "counts": dec.counts}


def import_device(session: Session, truck_id: int) -> int:
    """The truck's import pseudo-device (no usable key) that owns packets made from CAN log files."""
    conn = session.connection()
    prefix = f"{IMPORT_DEVICE_PREFIX}{truck_id}"
    dev = repo.device_id_by_prefix(conn, prefix)
    if dev is None:
        dev = repo.insert_device(conn, truck_id, prefix, "!")  # "!" never matches a sha256 digest
    return dev


def import_frames(
    session: Session, truck_id: int, frames: Any, *, packet_s: float = 10.0, idle_gap_s: float, tz: str
) -> dict[str, Any]:
    """Store a CAN log as the truck's trips: 10 s packets through the ingest path, then each trip
    re-decoded whole (multi-packet messages reassembled) and closed with its pipeline queued."""
    dev = import_device(session, truck_id)
    conn = session.connection()
    seq0 = repo.max_seq(conn, dev)
    frames = frames.sorted_by_time()
    if not len(frames):
        raise ValueError("the CAN log holds no 29-bit frames to import")
    edges = np.arange(frames.t_s[0], frames.t_s[-1] + packet_s, packet_s)
    idx = np.searchsorted(frames.t_s, edges)
    trip_ids: set[int] = set()
    n_packets = 0
    for k in range(len(edges) - 1):
        part = frames.take(np.arange(idx[k], idx[k + 1]))
        if not len(part):
            continue
        n_packets += 1
        pkt = ParsedPacket(seq=seq0 + n_packets, signals={}, can_frames=part)
        res = store_packet(session, dev, truck_id, pkt, idle_gap_s=idle_gap_s, tz=tz, can=decode(part))
        trip_ids.update(res.trip_ids)
    out = []
    for trip_id in sorted(trip_ids):
        fs = repo.trip_fleet_status(conn, trip_id)
        if fs is None:  # merged into another trip by a later packet
            continue
        out.append(redecode_trip(session, trip_id, idle_gap_s))
        if fs[1] != TripStatus.CLOSED:
            repo.close_trip(conn, trip_id)
        enqueue_pipeline(session, trip_id, fs[0])
    return {"truck_id": truck_id, "frames": len(frames), "packets": n_packets, "trips": out}


# ------------------------------------------------------------------------------- request use case


class ClientAborted(HaulwiseError):
    """The client went away before its request was complete (nginx's 499): nothing was stored."""

    status, code = 499, "client_closed_request"


class BodyTimeout(HaulwiseError):
    status, code = 408, "request_timeout"


@dataclass(frozen=True)
class DevicePrincipal:
    """An authenticated logger: its device, the truck it is installed in, that truck's fleet."""

    device_id: int
    truck_id: int
    fleet_id: int
    registration: str


#: bodies up to this size (not gzip) are decoded on the event loop; larger ones in a worker thread
INLINE_DECODE_BYTES = 256 * 1024


class IngestGateway:
    """Everything a packet passes on its way in, in order (issue 17):

    1. :meth:`authenticate` the device key (cached; a miss costs one indexed query) — a client
       without a key never gets further;
    2. :meth:`admit` it against its packet and byte buckets;
    3. the endpoint reads the body with a deadline (``HAULWISE_BODY_TIMEOUT_S``);
    4. :meth:`slot` — only now an in-flight slot (``HAULWISE_MAX_INFLIGHT_REQUESTS``) is taken, so
       slow clients cannot hold slots;
    5. :meth:`store`: decode within the memory budget, charge the sample bucket, store, commit.
    """

    def __init__(self, settings: Any, engine: Any, write_sessions: Any, read_sessions: Any = None) -> None:
        from service.ingest.limits import CostBuckets, Limit
        from service.ingest.pgpool import AsyncPgPool
        from service.observability import InflightLimiter

        s = self.settings = settings
        self.write_sessions = write_sessions
        self.read_sessions = read_sessions or write_sessions  # key lookups need no write lock (SQLite)
        self.pg = AsyncPgPool(s.database_url, s.db_pool_size) if engine.dialect.name == "postgresql" else None
        self.packets = CostBuckets(
            Limit("packets", s.rate_limit_packets_per_s, s.rate_limit_burst, "HAULWISE_RATE_LIMIT_PACKETS_PER_S")
        )
        self.bytes = CostBuckets(
            Limit("bytes", s.rate_limit_bytes_per_s, s.rate_limit_bytes_burst, "HAULWISE_RATE_LIMIT_BYTES_PER_S")
        )
        self.samples = CostBuckets(
            Limit(
                "samples", s.rate_limit_samples_per_s, s.rate_limit_samples_burst, "HAULWISE_RATE_LIMIT_SAMPLES_PER_S"
            )
        )
        self.inflight = InflightLimiter(s.max_inflight_requests)
        self.limits = DecodeLimits(s.max_decompressed_bytes, values_budget(s.max_samples_per_packet))
        self._keys: dict[str, tuple[DevicePrincipal, float]] = {}
        self._heavy: tuple[asyncio.AbstractEventLoop, asyncio.Semaphore] | None = None

    # -- 1. authentication

    async def authenticate(self, credential: str | None) -> DevicePrincipal:
        """The device of ``credential`` (``hwd_<prefix>_<secret>``), or 401."""
        if not credential:
            raise Unauthorized("missing device key: send 'X-Device-Key: <key>'")
        now = time.monotonic()
        hit = self._keys.get(credential)
        if hit is not None and hit[1] > now:
            return hit[0]
        parts = auth.split(credential, auth.DEVICE_KIND)
        if parts is None:
            raise Unauthorized("malformed device key")
        row = await self._device(parts[0])
        if row is None or row.revoked or not auth.verify(parts[1], row.key_hash):
            raise Unauthorized("invalid or revoked device key")
        principal = DevicePrincipal(row.device_id, row.truck_id, row.fleet_id, row.registration)
        if len(self._keys) > 50_000:
            self._keys.clear()
        # a revoked key stops working within service.deps.DEVICE_CACHE_S (one setting for all device auth)
        self._keys[credential] = (principal, now + deps.DEVICE_CACHE_S)
        return principal

    async def sequence(self, principal: DevicePrincipal, at_s: float | None) -> DeviceSequence:
        """Where the device's packet numbering stands (``GET /v1/ingest/sequence``)."""

        def query() -> DeviceSequence:
            with self.read_sessions() as session:
                try:
                    n, top, seq_at = repo.device_sequence(session.connection(), principal.device_id, at_s)
                finally:
                    session.rollback()
            return DeviceSequence(
                device_id=principal.device_id, packets=n, next_seq=0 if top is None else top + 1, seq_at=seq_at
            )

        return await run_in_threadpool(query)

    async def _device(self, prefix: str) -> repo.DeviceRow | None:
        if self.pg is not None:
            try:
                async with self.pg.connection() as aconn:
                    return await repo.device_by_prefix_pg(aconn, prefix)
            except psycopg.OperationalError:
                raise DatabaseUnavailable("the database is unavailable; retry", headers={"Retry-After": "2"}) from None

        def lookup() -> repo.DeviceRow | None:
            with self.read_sessions() as session:
                try:
                    return repo.device_by_prefix(session.connection(), prefix)
                finally:
                    session.rollback()

        return await run_in_threadpool(lookup)

    # -- 2. admission by packets and bytes

    def admit(self, principal: DevicePrincipal, declared_bytes: int | None) -> None:
        who = f"device {principal.device_id}"
        self.packets.admit(principal.device_id, 1, who=who)
        if declared_bytes is not None:
            self.bytes.admit(principal.device_id, declared_bytes, who=who)

    def charge_bytes(self, principal: DevicePrincipal, n: int) -> None:
        """Bytes of a body that declared no length, charged once it has been read."""
        self.bytes.admit(principal.device_id, n, who=f"device {principal.device_id}")

    # -- 4. the in-flight slot

    @contextlib.asynccontextmanager
    async def slot(self) -> AsyncIterator[None]:
        from service.observability import REJECTS

        if not self.inflight.try_enter():
            REJECTS.labels("overloaded").inc()
            raise Overloaded("ingest is at capacity; retry later", headers={"Retry-After": "1"})
        try:
            yield
        finally:
            self.inflight.leave()

    # -- 5. decode and store

    def _heavy_decodes(self) -> asyncio.Semaphore:
        """At most ``HAULWISE_MAX_HEAVY_DECODES`` large or gzip bodies decode at once per process (per
        event loop), so the process's decode memory is bounded by that many request budgets."""
        loop = asyncio.get_running_loop()
        if self._heavy is None or self._heavy[0] is not loop:
            self._heavy = (loop, asyncio.Semaphore(self.settings.max_heavy_decodes))
        return self._heavy[1]

    def decode(self, body: bytes, content_type: str | None, content_encoding: str | None) -> ParsedPacket:
        s = self.settings
        obj = decode_body(
            body,
            content_type,
            content_encoding,
            max_decompressed_bytes=self.limits.max_decompressed_bytes,
            max_values=self.limits.max_values,
            max_objects=self.limits.max_objects,
        )
        return parse_packet(
            obj,
            now_s=time.time(),
            future_tolerance_s=s.future_tolerance_s,
            earliest_s=s.earliest_timestamp_s,
            max_samples=s.max_samples_per_packet,
        )

    async def store(
        self, principal: DevicePrincipal, body: bytes, content_type: str | None, content_encoding: str | None
    ) -> IngestResult:
        """Decode, validate, check and store one packet; durable when it returns."""
        enc = (content_encoding or "").strip().lower()
        if len(body) <= INLINE_DECODE_BYTES and enc in ("", "identity"):
            pkt = self.decode(body, content_type, content_encoding)
        else:  # a heavy decode (up to the per-request budget): a worker thread, a few at a time
            async with self._heavy_decodes():
                pkt = await run_in_threadpool(self.decode, body, content_type, content_encoding)
        n_frames = 0 if pkt.can_frames is None else len(pkt.can_frames)
        self.samples.admit(principal.device_id, pkt.n_samples + n_frames, who=f"device {principal.device_id}")
        if pkt.truck is not None and pkt.truck != principal.registration:
            raise Forbidden(
                f"truck: this device key belongs to truck {principal.registration!r}, not {pkt.truck!r:.80}"
            )
        if self.pg is not None and is_simple_continuation(pkt, self.settings.trip_idle_gap_s):
            result = await self._append_pg(principal, pkt)
            if result is not None:
                return result
        return await run_in_threadpool(self._store_sync, principal, pkt)

    async def _append_pg(self, principal: DevicePrincipal, pkt: ParsedPacket) -> IngestResult | None:
        assert self.pg is not None
        lo, hi = pkt.time_range
        cols = pkt.signals
        digest = pkt.content_hash()
        n = pkt.n_samples
        params = {
            "truck_id": principal.truck_id,
            "device_id": principal.device_id,
            "seq": pkt.seq,
            "hash": digest,
            "lo": lo,
            "hi": hi,
            "n": n,
            "signals": ",".join(sorted(cols)),
            "data": encode_block(cols),
            "gap": self.settings.trip_idle_gap_s,
        }
        try:
            async with self.pg.connection() as aconn:
                out = await repo.append_continuing_pg(aconn, params)
        except psycopg.OperationalError:
            raise DatabaseUnavailable("the database is unavailable; retry", headers={"Retry-After": "2"}) from None
        if out.trip_id is None:
            return None
        if out.packet_id is None:
            if out.existing is not None and out.existing.content_hash == digest:
                return IngestResult(Outcome.DUPLICATE, out.existing.id, pkt.seq, out.existing.n_samples)
            raise conflict(pkt.seq)
        STORE_PATH.labels("append").inc()
        return IngestResult(Outcome.ACCEPTED, out.packet_id, pkt.seq, n, [out.trip_id])

    def _store_sync(self, principal: DevicePrincipal, pkt: ParsedPacket) -> IngestResult:
        s = self.settings
        can = decode(pkt.can_frames, pkt.can_rejects) if pkt.can_frames is not None else None
        with self.write_sessions() as session:
            try:
                result = store_packet(
                    session,
                    principal.device_id,
                    principal.truck_id,
                    pkt,
                    idle_gap_s=s.trip_idle_gap_s,
                    tz=s.trip_timezone,
                    can=can,
                )
                session.commit()
            except BaseException:
                session.rollback()
                raise
        if can is not None:
            return IngestResult(
                result.outcome,
                result.packet_id,
                result.seq,
                result.n_samples,
                result.trip_ids,
                can.counts,
                pkt.can_rejects[:20],
            )
        return result

    async def close(self) -> None:
        if self.pg is not None:
            await self.pg.close()
