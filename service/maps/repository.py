"""All SQL of truck maps: the trips they are fitted on and the stored map versions."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.models import Trip, TripStatus, TruckMap


def truck_trip_ids(session: Session, truck_id: int, from_s: float | None, to_s: float | None) -> list[int]:
    """Closed trips of the truck starting in ``[from_s, to_s)``, in start order."""
    q = select(Trip.id).where(Trip.truck_id == truck_id, Trip.status == TripStatus.CLOSED)
    if from_s is not None:
        q = q.where(Trip.start_s >= from_s)
    if to_s is not None:
        q = q.where(Trip.start_s < to_s)
    return list(session.scalars(q.order_by(Trip.start_s)))


def next_version(session: Session, truck_id: int) -> int:
    latest = session.scalar(select(func.coalesce(func.max(TruckMap.version), 0)).where(TruckMap.truck_id == truck_id))
    return int(latest or 0) + 1


def trips_window(session: Session, trip_ids: list[int]) -> tuple[float | None, float | None]:
    """First start and last sample [epoch s] of the trips."""
    lo, hi = session.execute(
        select(func.min(Trip.start_s), func.max(Trip.last_sample_s)).where(Trip.id.in_(trip_ids))
    ).one()
    return lo, hi


def truck_maps(session: Session, truck_id: int) -> Sequence[TruckMap]:
    """The truck's map versions, newest first."""
    return session.scalars(
        select(TruckMap).where(TruckMap.truck_id == truck_id).order_by(TruckMap.version.desc())
    ).all()


def get_map(session: Session, truck_id: int, version: int) -> TruckMap | None:
    return session.scalar(select(TruckMap).where(TruckMap.truck_id == truck_id, TruckMap.version == version))


def latest_map(session: Session, truck_id: int) -> TruckMap | None:
    return session.scalars(
        select(TruckMap).where(TruckMap.truck_id == truck_id).order_by(TruckMap.version.desc())
    ).first()
