"""All SQL of raw-sample retention: archived trips past the period, their blocks, and a trip's packets."""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from sqlalchemy import Table, delete, func, select
from sqlalchemy.orm import Session

from service.models import Device, Packet, SampleBlock, Trip, TripStatus


def archived_trips_before(session: Session, cutoff_s: float) -> list[tuple[int, str, int]]:
    """``(trip id, archive URI, samples)`` of closed, archived trips whose last sample is before ``cutoff_s``
    and that still have sample blocks, by id."""
    rows = session.execute(
        select(Trip.id, Trip.archive_uri, Trip.n_samples)
        .where(Trip.archive_uri.is_not(None), Trip.status == TripStatus.CLOSED, Trip.last_sample_s < cutoff_s)
        .where(select(SampleBlock.id).where(SampleBlock.trip_id == Trip.id).exists())
        .order_by(Trip.id)
    ).all()
    return [(int(t), str(u), int(n)) for t, u, n in rows]


def block_counts(session: Session, trip_id: int) -> tuple[int, int]:
    """Sample blocks of the trip and the samples they hold."""
    n_blocks, n_samples = session.execute(
        select(func.count(), func.coalesce(func.sum(SampleBlock.n), 0)).where(SampleBlock.trip_id == trip_id)
    ).one()
    return int(n_blocks), int(n_samples)


def delete_blocks(session: Session, trip_id: int) -> None:
    session.execute(delete(SampleBlock).where(SampleBlock.trip_id == trip_id))


def insert_blocks(session: Session, rows: list[dict[str, Any]]) -> None:
    if rows:  # a Core executemany, as ingest writes blocks
        session.execute(cast(Table, SampleBlock.__table__).insert(), rows)


def trip_packets(session: Session, trip: Trip) -> tuple[np.ndarray, np.ndarray]:
    """Ids and first timestamps of the packets of the trip's truck that overlap the trip, by ``t_first``."""
    rows = session.execute(
        select(Packet.id, Packet.t_first)
        .join(Device, Device.id == Packet.device_id)
        .where(
            Device.truck_id == trip.truck_id, Packet.t_last >= trip.first_sample_s, Packet.t_first <= trip.last_sample_s
        )
        .order_by(Packet.t_first, Packet.id)
    ).all()
    return (np.array([r[0] for r in rows], dtype=np.int64), np.array([r[1] for r in rows], dtype=np.float64))


def get_trip(session: Session, trip_id: int) -> Trip | None:
    return session.get(Trip, trip_id)
