"""All SQL of the driver reports: which fleet a subject belongs to, and a fleet's per-trip aggregates."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.models import Crossing, Driver, Fleet, GeofenceRow, Trip, TripResult, Truck

_SUBJECTS: dict[str, Any] = {"driver": Driver, "truck": Truck, "fleet": Fleet}


@dataclass(frozen=True)
class TripAggregateRow:
    """One processed trip of the period: who drove it, when, and its stored report aggregates."""

    trip_id: int
    driver_id: int | None
    truck_id: int
    start_s: float
    aggregates: dict[str, Any]


def subject_fleet_id(session: Session, kind: str, subject_id: int) -> int | None:
    """The fleet of driver/truck/fleet ``subject_id``, ``None`` when it does not exist."""
    model = _SUBJECTS[kind]
    if kind == "fleet":
        return session.scalar(select(Fleet.id).where(Fleet.id == subject_id))
    return session.scalar(select(model.fleet_id).where(model.id == subject_id))


def _period(q: Any, fleet_id: int, from_s: float | None, to_s: float | None) -> Any:
    q = q.where(Trip.fleet_id == fleet_id)
    if from_s is not None:
        q = q.where(Trip.start_s >= from_s)
    if to_s is not None:
        q = q.where(Trip.start_s < to_s)
    return q


def period_stamp(session: Session, fleet_id: int, from_s: float | None, to_s: float | None) -> tuple[Any, ...]:
    """A cheap fingerprint of the fleet's processed trips in the period (count, last computation, trip and
    driver ids); it changes whenever a trip is added, rerun, deleted or re-attributed to another driver."""
    q = select(
        func.count(TripResult.trip_id),
        func.max(TripResult.computed_at),
        func.sum(Trip.id),
        func.sum(Trip.id * func.coalesce(Trip.driver_id, 0) % 1000003),
    ).join(Trip, Trip.id == TripResult.trip_id)
    row = session.execute(_period(q, fleet_id, from_s, to_s)).one()
    return tuple(str(x) for x in row)


def period_rows(session: Session, fleet_id: int, from_s: float | None, to_s: float | None) -> list[TripAggregateRow]:
    """Every processed trip of ``fleet_id`` starting in ``[from_s, to_s)`` with its aggregates."""
    q = select(Trip.id, Trip.driver_id, Trip.truck_id, Trip.start_s, TripResult.aggregates).join(
        TripResult, TripResult.trip_id == Trip.id
    )
    rows = session.execute(_period(q, fleet_id, from_s, to_s).order_by(Trip.start_s)).all()
    return [TripAggregateRow(r[0], r[1], r[2], float(r[3]), r[4] or {}) for r in rows]


def fleet_drivers(session: Session, fleet_id: int) -> Sequence[tuple[int, str]]:
    """``(id, name)`` of the fleet's drivers."""
    return [
        (int(i), str(n))
        for i, n in session.execute(
            select(Driver.id, Driver.name).where(Driver.fleet_id == fleet_id).order_by(Driver.id)
        ).all()
    ]


def fleet_trucks(session: Session, fleet_id: int) -> Sequence[tuple[int, str]]:
    """``(id, registration)`` of the fleet's trucks."""
    return [
        (int(i), str(n))
        for i, n in session.execute(
            select(Truck.id, Truck.registration).where(Truck.fleet_id == fleet_id).order_by(Truck.id)
        ).all()
    ]


def subject_name(session: Session, kind: str, subject_id: int) -> str:
    """Display name of a subject (driver name, truck registration, fleet name)."""
    col = {"driver": Driver.name, "truck": Truck.registration, "fleet": Fleet.name}[kind]
    model = _SUBJECTS[kind]
    return str(session.scalar(select(col).where(model.id == subject_id)) or "")


def crossing_stamp(session: Session, fleet_id: int) -> tuple[Any, ...]:
    """A cheap fingerprint of the fleet's geofence crossings and active geofences (the roundabout section
    of a report changes with them)."""
    c = session.execute(
        select(func.count(Crossing.id), func.max(Crossing.id)).where(Crossing.fleet_id == fleet_id)
    ).one()
    g = session.execute(
        select(func.count(GeofenceRow.id), func.sum(GeofenceRow.id)).where(
            GeofenceRow.fleet_id == fleet_id, GeofenceRow.status == "active"
        )
    ).one()
    return tuple(str(x) for x in (*c, *g))
