"""All SQL for trips and their raw samples."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from pipelines.tripdata import RawTrip, SignalSeries
from service.ingest.blocks import decode_block
from service.models import SampleBlock, Trip, TripResult, Truck


def list_trips(
    session: Session,
    *,
    fleet_id: int | None,
    truck_id: int | None = None,
    driver_id: int | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
    status: str | None = None,
    limit: int = 100,
    offset: int = 0,
) -> Sequence[Trip]:
    q = select(Trip)
    if fleet_id is not None:
        q = q.where(Trip.fleet_id == fleet_id)
    if truck_id is not None:
        q = q.where(Trip.truck_id == truck_id)
    if driver_id is not None:
        q = q.where(Trip.driver_id == driver_id)
    if from_s is not None:
        q = q.where(Trip.last_sample_s >= from_s)
    if to_s is not None:
        q = q.where(Trip.start_s < to_s)
    if status is not None:
        q = q.where(Trip.status == status)
    return session.scalars(q.order_by(Trip.start_s, Trip.id).limit(limit).offset(offset)).all()


def get_trip(session: Session, trip_id: int) -> Trip | None:
    return session.get(Trip, trip_id)


def wheel_speed_scale(session: Session, trip_id: int) -> float | None:
    """The trip's GPS-calibrated wheel-speed scale from its pipeline results (``None`` before processing or
    without both speeds)."""
    summary = session.scalar(select(TripResult.summary).where(TripResult.trip_id == trip_id))
    k = summary.get("wheel_speed_scale") if isinstance(summary, dict) else None
    return float(k) if isinstance(k, int | float) else None


def read_samples(
    session: Session,
    trip_id: int,
    signals: Sequence[str] | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
) -> dict[str, SignalSeries]:
    """Samples of ``trip_id`` per signal with ``from_s <= t <= to_s``, in time order (stable)."""
    q = select(SampleBlock.signals, SampleBlock.data).where(SampleBlock.trip_id == trip_id)
    if from_s is not None:
        q = q.where(SampleBlock.t_last >= from_s)
    if to_s is not None:
        q = q.where(SampleBlock.t_first <= to_s)
    wanted = set(signals) if signals else None
    parts: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    for names, data in session.execute(q.order_by(SampleBlock.t_first, SampleBlock.id)):
        if wanted is not None and wanted.isdisjoint(names.split(",")):
            continue
        for name, (t, v) in decode_block(data, wanted).items():
            ts, vs = parts.setdefault(name, ([], []))
            ts.append(t)
            vs.append(v)
    out: dict[str, SignalSeries] = {}
    for name in sorted(parts):
        ts, vs = parts[name]
        t = np.concatenate(ts).astype(np.float64)
        v = np.concatenate(vs).astype(np.float64)
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        keep = np.ones(t.shape[0], dtype=bool)
        if from_s is not None:
            keep &= t >= from_s
        if to_s is not None:
            keep &= t <= to_s
        out[name] = SignalSeries(t[keep], v[keep])
    return out


def load_raw_trip(session: Session, trip: Trip) -> RawTrip:
    """The whole trip as a :class:`RawTrip` (for pipelines and archives)."""
    truck = session.get(Truck, trip.truck_id)
    meta = {
        "trip_id": trip.id,
        "trip_code": trip.code,
        "truck": truck.registration if truck else None,
        "truck_id": trip.truck_id,
        "driver_id": trip.driver_id,
        "fleet_id": trip.fleet_id,
        "weighbridge_mass_kg": trip.weighbridge_mass_kg,
    }
    return RawTrip(read_samples(session, trip.id), meta)
