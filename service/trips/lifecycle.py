"""Trip lifecycle: which trip a packet's samples belong to, opening and closing trips, trip codes.

Rules (thesis §2.1.2, issue 2):

* a trip opens on ignition-on, or on the first data of a truck with no trip covering that time;
* it closes on ignition-off, or once no data arrived for ``idle_gap_s`` (closed lazily when later data
  comes, or by the worker's sweep);
* packets may arrive late and out of order: data that falls inside an existing trip's span (or
  within the idle gap after its last sample, unless ignition-off ended it) joins that trip; a late
  ignition-on just before a trip that started without one moves that trip's start back;
* trip codes ``YYYY.MM.DD-t`` count per truck per day in start order and are renumbered when a late
  packet creates an earlier trip on the same day;
* the driver is the one assigned to the truck at the trip's start.

All changes happen in the caller's transaction, with the truck's row locked.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from zoneinfo import ZoneInfo

import numpy as np
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from service.models import DriverAssignment, Trip, TripStatus, Truck


@dataclass(frozen=True)
class Segment:
    """A slice of one packet's timeline that belongs to one trip."""

    t_start_s: float  # first sample or ignition-on time
    t_end_s: float  # last sample or event time
    ignition_on: bool  # the segment starts with an ignition-on event
    ignition_off_s: float | None  # ignition-off inside the segment


def split_timeline(sample_times: np.ndarray, ignition: list[tuple[float, bool]]) -> list[Segment]:
    """Cut a packet's timeline at its ignition-on events (pure function).

    ``sample_times`` are all of the packet's sample timestamps (any order); samples at or after an
    ignition-on belong to the trip that it starts.
    """
    times = np.sort(np.asarray(sample_times, dtype=np.float64))
    ons = sorted(t for t, on in ignition if on)
    offs = sorted(t for t, on in ignition if not on)
    cuts = [-np.inf, *ons, np.inf]
    segs: list[Segment] = []
    for k in range(len(cuts) - 1):
        lo, hi = cuts[k], cuts[k + 1]
        ts = times[(times >= lo) & (times < hi)]
        seg_offs = [t for t in offs if lo <= t < hi]
        starts_on = k > 0
        if not len(ts) and not starts_on and not seg_offs:
            continue
        t0 = float(lo) if starts_on else float(ts[0]) if len(ts) else float(seg_offs[0])
        t1_candidates = [float(ts[-1])] if len(ts) else []
        t1_candidates += seg_offs
        t1 = max(t1_candidates) if t1_candidates else t0
        segs.append(Segment(t0, t1, starts_on, max(seg_offs) if seg_offs else None))
    return segs


def trip_day(t_s: float, tz: str) -> str:
    return dt.datetime.fromtimestamp(t_s, ZoneInfo(tz)).date().isoformat()


def _trip_covers(trip: Trip, t: float, idle_gap_s: float) -> bool:
    if t < trip.start_s:
        return False
    if trip.ignition_off_s is not None:
        return t <= trip.ignition_off_s
    return t <= trip.last_sample_s + idle_gap_s


def driver_at(session: Session, truck_id: int, t_s: float) -> int | None:
    """The driver assigned to ``truck_id`` at time ``t_s`` (latest assignment starting at or before it)."""
    return session.scalar(
        select(DriverAssignment.driver_id)
        .where(DriverAssignment.truck_id == truck_id, DriverAssignment.valid_from_s <= t_s)
        .order_by(DriverAssignment.valid_from_s.desc(), DriverAssignment.id.desc())
        .limit(1)
    )


def renumber_day(session: Session, truck_id: int, day: str) -> None:
    """Give the truck's trips of ``day`` the codes ``YYYY.MM.DD-1, -2, …`` in start order."""
    trips = session.scalars(
        select(Trip).where(Trip.truck_id == truck_id, Trip.day == day).order_by(Trip.start_s, Trip.id)
    ).all()
    prefix = day.replace("-", ".")
    for k, trip in enumerate(trips, start=1):
        code = f"{prefix}-{k}"
        if trip.code != code:
            trip.code = code


def lock_truck(session: Session, truck_id: int) -> Truck:
    """Lock the truck row for the transaction (PostgreSQL ``FOR UPDATE``; SQLite holds a write lock)."""
    truck = session.scalar(select(Truck).where(Truck.id == truck_id).with_for_update())
    if truck is None:
        raise LookupError(f"truck {truck_id} does not exist")
    return truck


def assign_segments(
    session: Session, truck: Truck, segments: list[Segment], *, idle_gap_s: float, tz: str
) -> tuple[list[tuple[Segment, Trip]], set[int]]:
    """Find or create the trip of every segment.

    Returns the ``(segment, trip)`` pairs and the ids of trips this packet closed (ignition-off, or an
    earlier open trip made obsolete by later data) — the caller enqueues their pipeline runs.
    """
    out: list[tuple[Segment, Trip]] = []
    closed_ids: set[int] = set()
    lo = min(s.t_start_s for s in segments) - idle_gap_s
    hi = max(s.t_end_s for s in segments) + idle_gap_s
    nearby = list(
        session.scalars(
            select(Trip)
            .where(
                Trip.truck_id == truck.id,
                Trip.start_s <= hi,
                func.coalesce(Trip.ignition_off_s, Trip.last_sample_s + idle_gap_s) >= lo,
            )
            .order_by(Trip.start_s)
        ).all()
    )
    touched_days: set[str] = set()
    for seg in segments:
        trip: Trip | None = None
        if seg.ignition_on:
            existing = [t for t in nearby if t.ignition_on_s == seg.t_start_s]
            later = [
                t
                for t in nearby
                if t.ignition_on_s is None and seg.t_start_s <= t.start_s <= seg.t_start_s + idle_gap_s
            ]
            if existing:
                trip = existing[0]
            elif later:
                trip = later[0]
                trip.start_s = seg.t_start_s
                trip.ignition_on_s = seg.t_start_s
                new_day = trip_day(seg.t_start_s, tz)
                touched_days.update({trip.day, new_day})
                trip.day = new_day
        else:
            covering = [t for t in nearby if _trip_covers(t, seg.t_start_s, idle_gap_s)]
            if covering:
                trip = covering[-1]
            else:
                later = [
                    t
                    for t in nearby
                    if t.ignition_on_s is None and seg.t_start_s < t.start_s <= seg.t_end_s + idle_gap_s
                ]
                if later:
                    trip = later[0]
                    trip.start_s = seg.t_start_s
                    new_day = trip_day(seg.t_start_s, tz)
                    touched_days.update({trip.day, new_day})
                    trip.day = new_day
        if trip is None:
            day = trip_day(seg.t_start_s, tz)
            trip = Trip(
                fleet_id=truck.fleet_id,
                truck_id=truck.id,
                driver_id=driver_at(session, truck.id, seg.t_start_s),
                code="",
                day=day,
                start_s=seg.t_start_s,
                first_sample_s=seg.t_start_s,
                last_sample_s=seg.t_end_s,
                ignition_on_s=seg.t_start_s if seg.ignition_on else None,
                status=TripStatus.OPEN,
                n_samples=0,
                n_packets=0,
            )
            session.add(trip)
            session.flush()
            nearby.append(trip)
            nearby.sort(key=lambda t: t.start_s)
            touched_days.add(day)
        trip.first_sample_s = min(trip.first_sample_s, seg.t_start_s)
        trip.last_sample_s = max(trip.last_sample_s, seg.t_end_s)
        if seg.ignition_off_s is not None and trip.ignition_off_s is None:
            trip.ignition_off_s = seg.ignition_off_s
            trip.end_s = seg.ignition_off_s
            if trip.status != TripStatus.CLOSED:
                trip.status = TripStatus.CLOSED
                trip.closed_at = dt.datetime.now(dt.UTC)
            closed_ids.add(trip.id)
        out.append((seg, trip))
    # an open trip that ended before a later trip began is over: close it by its idle gap
    for t in nearby:
        if t.status == TripStatus.OPEN and any(o.start_s > t.last_sample_s and o.id != t.id for o in nearby):
            t.status = TripStatus.CLOSED
            t.end_s = t.last_sample_s
            t.closed_at = dt.datetime.now(dt.UTC)
            closed_ids.add(t.id)
    for day in touched_days:
        renumber_day(session, truck.id, day)
    return out, closed_ids


def close_idle_trips(session: Session, now_s: float, idle_gap_s: float) -> list[int]:
    """Close every open trip whose last sample is older than ``idle_gap_s``; returns their ids."""
    ids = list(
        session.scalars(
            select(Trip.id).where(Trip.status == TripStatus.OPEN, Trip.last_sample_s < now_s - idle_gap_s)
        ).all()
    )
    if ids:
        session.execute(
            update(Trip)
            .where(Trip.id.in_(ids))
            .values(status=TripStatus.CLOSED, end_s=Trip.last_sample_s, closed_at=dt.datetime.now(dt.UTC))
        )
    return ids
