"""All SQL of the driver reports: which fleet a subject belongs to, and a fleet's per-trip aggregates."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import delete, func, or_, select
from sqlalchemy.orm import Session

from service.models import (
    Crossing,
    Driver,
    Fleet,
    GeofenceRow,
    ReportRollup,
    ReportVersion,
    Trip,
    TripResult,
    Truck,
)

_SUBJECTS: dict[str, Any] = {"driver": Driver, "truck": Truck, "fleet": Fleet}
_NAMES: dict[str, Any] = {"driver": Driver.name, "truck": Truck.registration, "fleet": Fleet.name}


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


def report_version(session: Session, fleet_id: int) -> int | None:
    """The fleet's report data version (table ``report_versions``, migration 0008): database triggers raise
    it whenever a trip result is written or deleted, or a trip with a result is deleted or changes fleet,
    driver or start — whoever does it (worker, admin, ingest, a bulk load). ``None`` until the first such
    change after the migration."""
    v = session.scalar(select(ReportVersion.version).where(ReportVersion.fleet_id == fleet_id))
    return None if v is None else int(v)


def report_stamps(
    session: Session, kind: str, subject_id: int
) -> tuple[int | None, int | None, tuple[Any, ...], str | None, str]:
    """In one round trip: the fleet of driver/truck/fleet ``subject_id`` (``None``: no such subject), that
    fleet's :func:`report_version`, a cheap fingerprint of its geofence crossings and active geofences
    (the roundabout section of a report changes with them), the fleet's own time zone (``None``: unset)
    and the subject's display name (driver name, truck registration, fleet name)."""
    model = _SUBJECTS[kind]
    fid = model.id if kind == "fleet" else model.fleet_id
    active = (GeofenceRow.fleet_id == fid) & (GeofenceRow.status == "active")
    row = session.execute(
        select(
            fid,
            select(ReportVersion.version).where(ReportVersion.fleet_id == fid).scalar_subquery(),
            select(func.count(Crossing.id)).where(Crossing.fleet_id == fid).scalar_subquery(),
            select(func.max(Crossing.id)).where(Crossing.fleet_id == fid).scalar_subquery(),
            select(func.count(GeofenceRow.id)).where(active).scalar_subquery(),
            select(func.sum(GeofenceRow.id)).where(active).scalar_subquery(),
            Fleet.time_zone if kind == "fleet" else select(Fleet.time_zone).where(Fleet.id == fid).scalar_subquery(),
            _NAMES[kind],
        ).where(model.id == subject_id)
    ).first()
    if row is None:
        return None, None, (), None, ""
    version = None if row[1] is None else int(row[1])
    return int(row[0]), version, tuple(str(x) for x in row[2:6]), row[6], str(row[7] or "")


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


# --------------------------------------------------------------- report rollup (issue 15 item 8)


def _driver_is(col: Any, driver_id: int | None) -> Any:
    return col.is_(None) if driver_id is None else col == driver_id


def driver_rows(
    session: Session, fleet_id: int, driver_id: int | None, from_s: float, to_s: float
) -> list[TripAggregateRow]:
    """The processed trips of one driver (``None``: unattributed) of ``fleet_id`` starting in ``[from_s, to_s)``."""
    q = select(Trip.id, Trip.driver_id, Trip.truck_id, Trip.start_s, TripResult.aggregates).join(
        TripResult, TripResult.trip_id == Trip.id
    )
    q = _period(q, fleet_id, from_s, to_s).where(_driver_is(Trip.driver_id, driver_id))
    rows = session.execute(q.order_by(Trip.start_s, Trip.id)).all()
    return [TripAggregateRow(r[0], r[1], r[2], float(r[3]), r[4] or {}) for r in rows]


def trip_id_stamp(session: Session, fleet_id: int, from_s: float | None, to_s: float | None) -> tuple[int, int, int]:
    """(count, Σ id, Σ id·driver mod 1000003) of the fleet's processed trips starting in the period."""
    q = select(
        func.count(TripResult.trip_id),
        func.coalesce(func.sum(Trip.id), 0),
        func.coalesce(func.sum(Trip.id * func.coalesce(Trip.driver_id, 0) % 1000003), 0),
    ).join(Trip, Trip.id == TripResult.trip_id)
    n, s, d = session.execute(_period(q, fleet_id, from_s, to_s)).one()
    return int(n), int(s), int(d)


def rollup_rows(
    session: Session,
    fleet_id: int,
    assumed: bool,
    months: tuple[str | None, str | None] | None,
    weeks: Sequence[str],
    days: Sequence[str],
) -> list[ReportRollup]:
    """Rollup rows of one variant: the month rows of the months ``[months[0], months[1])`` (``None``:
    unbounded; ``months`` ``None``: no month rows), the week rows of the Mondays ``weeks`` and the day rows
    of ``days``."""
    base = (ReportRollup.fleet_id == fleet_id) & (ReportRollup.assumed == assumed)
    picks = []
    if months is not None:
        m = ReportRollup.span == "month"
        if months[0] is not None:
            m &= ReportRollup.day >= months[0]
        if months[1] is not None:
            m &= ReportRollup.day < months[1]
        picks.append(m)
    if weeks:
        picks.append((ReportRollup.span == "week") & ReportRollup.day.in_(list(weeks)))
    if days:
        picks.append((ReportRollup.span == "day") & ReportRollup.day.in_(list(days)))
    if not picks:
        return []
    q = select(ReportRollup).where(base & or_(*picks))
    return list(session.scalars(q.order_by(ReportRollup.day, ReportRollup.id)))


def day_rollups_between(
    session: Session, fleet_id: int, lo: str, hi: str, driver_id: int | None, every_driver: bool = False
) -> list[ReportRollup]:
    """The day rows of the days ``[lo, hi)`` of one driver (``every_driver``: of all drivers), both variants."""
    q = select(ReportRollup).where(
        ReportRollup.fleet_id == fleet_id, ReportRollup.span == "day", ReportRollup.day >= lo, ReportRollup.day < hi
    )
    if not every_driver:
        q = q.where(_driver_is(ReportRollup.driver_id, driver_id))
    return list(session.scalars(q.order_by(ReportRollup.day, ReportRollup.id)))


def day_rollups_of_month(session: Session, fleet_id: int, month: str, driver_id: int | None) -> list[ReportRollup]:
    """The day rows of one driver's month (both variants)."""
    q = select(ReportRollup).where(
        ReportRollup.fleet_id == fleet_id,
        ReportRollup.span == "day",
        ReportRollup.month == month,
        _driver_is(ReportRollup.driver_id, driver_id),
    )
    return list(session.scalars(q.order_by(ReportRollup.day, ReportRollup.id)))


def delete_rollups(
    session: Session,
    fleet_id: int,
    span: str | None = None,
    day: str | None = None,
    driver: tuple[int | None] | None = None,
) -> None:
    """Delete the fleet's rollup rows (of one span, day and driver when given)."""
    q = delete(ReportRollup).where(ReportRollup.fleet_id == fleet_id)
    if span is not None:
        q = q.where(ReportRollup.span == span)
    if day is not None:
        q = q.where(ReportRollup.day == day)
    if driver is not None:
        q = q.where(_driver_is(ReportRollup.driver_id, driver[0]))
    session.execute(q)


def add_rollups(session: Session, rows: Sequence[ReportRollup]) -> None:
    session.add_all(list(rows))
    session.flush()


def fleet_ids(session: Session) -> list[int]:
    return [int(i) for i in session.scalars(select(Fleet.id).order_by(Fleet.id))]


def trip_start_range(session: Session, fleet_id: int) -> tuple[float | None, float | None]:
    """First and last start of the fleet's processed trips."""
    lo, hi = session.execute(
        select(func.min(Trip.start_s), func.max(Trip.start_s))
        .join(TripResult, TripResult.trip_id == Trip.id)
        .where(Trip.fleet_id == fleet_id)
    ).one()
    return (float(lo) if lo is not None else None, float(hi) if hi is not None else None)
