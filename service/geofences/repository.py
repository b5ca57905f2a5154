"""All SQL of geofences and their crossings."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from service.models import Crossing, Driver, GeofenceRow


def key_exists(session: Session, fleet_id: int, key: str) -> bool:
    return (
        session.scalar(select(GeofenceRow.id).where(GeofenceRow.fleet_id == fleet_id, GeofenceRow.key == key))
        is not None
    )


def fleet_keys(session: Session, fleet_id: int) -> set[str]:
    return set(session.scalars(select(GeofenceRow.key).where(GeofenceRow.fleet_id == fleet_id)))


def fleet_geofences(session: Session, fleet_id: int) -> list[GeofenceRow]:
    return list(session.scalars(select(GeofenceRow).where(GeofenceRow.fleet_id == fleet_id)))


def list_geofences(session: Session, fleet_id: int | None, status: str | None = None) -> Sequence[GeofenceRow]:
    q = select(GeofenceRow)
    if fleet_id is not None:
        q = q.where(GeofenceRow.fleet_id == fleet_id)
    if status is not None:
        q = q.where(GeofenceRow.status == status)
    return session.scalars(q.order_by(GeofenceRow.id)).all()


def active_geofences(session: Session, fleet_id: int | None) -> Sequence[GeofenceRow]:
    """Active geofences of the fleet (``None``: of every fleet), by id."""
    return list_geofences(session, fleet_id, "active")


def crossing_counts(session: Session) -> dict[int, int]:
    """Crossings per geofence id."""
    rows = session.execute(select(Crossing.geofence_id, func.count()).group_by(Crossing.geofence_id)).all()
    return {int(g): int(n) for g, n in rows}


def get_geofence(session: Session, geofence_id: int) -> GeofenceRow | None:
    return session.get(GeofenceRow, geofence_id)


def delete_trip_crossings(session: Session, trip_id: int) -> None:
    session.execute(delete(Crossing).where(Crossing.trip_id == trip_id))


def crossings(session: Session, geofence_id: int, limit: int) -> Sequence[Crossing]:
    return session.scalars(
        select(Crossing).where(Crossing.geofence_id == geofence_id).order_by(Crossing.t_enter_s).limit(limit)
    ).all()


def complete_passes(
    session: Session,
    geofence_id: int,
    entry: str | None = None,
    exit_: str | None = None,
    driver_ids: Sequence[int] | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
) -> Sequence[Crossing]:
    """Complete crossings with stored traces, on the route ``entry → exit_`` when given, entered in
    ``[from_s, to_s)`` when given, in time order."""
    q = select(Crossing).where(
        Crossing.geofence_id == geofence_id, Crossing.complete.is_(True), Crossing.pass_data.is_not(None)
    )
    if entry is not None:
        q = q.where(Crossing.entry_gate == entry, Crossing.exit_gate == exit_)
    if driver_ids:
        q = q.where(Crossing.driver_id.in_(list(driver_ids)))
    if from_s is not None:
        q = q.where(Crossing.t_enter_s >= from_s)
    if to_s is not None:
        q = q.where(Crossing.t_enter_s < to_s)
    return session.scalars(q.order_by(Crossing.t_enter_s)).all()


def driver_names(session: Session, ids: Iterable[int | None]) -> dict[int, str]:
    wanted = [i for i in ids if i]
    rows = session.execute(select(Driver.id, Driver.name).where(Driver.id.in_(wanted))).all()
    return {int(i): str(n) for i, n in rows}
