"""All SQL of administration: fleets, trucks, drivers, assignments, devices, tokens and principals."""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from typing import Any

from sqlalchemy import Row, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.errors import Conflict
from service.models import ApiToken, Base, Device, Driver, DriverAssignment, Fleet, Trip, Truck
from service.params import parse_ref


def insert(session: Session, row: Base, *, unique_what: str | None = None) -> None:
    """Add ``row`` and flush it (so it has its id); with ``unique_what``, a duplicate is a 409 naming it."""
    session.add(row)
    if unique_what is None:
        session.flush()
        return
    try:
        with session.begin_nested():
            session.flush()
    except IntegrityError:
        raise Conflict(f"{unique_what} already exists") from None


def fleet_by_ref(session: Session, ref: str | int) -> Fleet | None:
    """A fleet by id (ASCII digits) or name (:func:`service.params.parse_ref`)."""
    key = parse_ref(ref, "fleet")
    q = select(Fleet).where(Fleet.id == key) if isinstance(key, int) else select(Fleet).where(Fleet.name == key)
    return session.scalar(q)


def fleet_exists(session: Session, fleet_id: int) -> bool:
    return session.get(Fleet, fleet_id) is not None


def truck_by_ref(session: Session, ref: str | int, fleet_id: int | None, field: str = "truck") -> Truck | None:
    """A truck by id (ASCII digits) or registration, within ``fleet_id`` when given."""
    key = parse_ref(ref, field)
    q = select(Truck)
    q = q.where(Truck.id == key) if isinstance(key, int) else q.where(Truck.registration == key)
    if fleet_id is not None:
        q = q.where(Truck.fleet_id == fleet_id)
    return session.scalars(q.limit(1)).first()


def driver_by_ref(session: Session, ref: str | int, fleet_id: int | None, field: str = "driver") -> Driver | None:
    """A driver by id (ASCII digits) or name, within ``fleet_id`` when given."""
    key = parse_ref(ref, field)
    q = select(Driver)
    q = q.where(Driver.id == key) if isinstance(key, int) else q.where(Driver.name == key)
    if fleet_id is not None:
        q = q.where(Driver.fleet_id == fleet_id)
    return session.scalars(q.limit(1)).first()


def get_truck(session: Session, truck_id: int) -> Truck | None:
    return session.get(Truck, truck_id)


def get_trip(session: Session, trip_id: int) -> Trip | None:
    return session.get(Trip, trip_id)


def get_token(session: Session, token_id: int) -> ApiToken | None:
    return session.get(ApiToken, token_id)


def get_device(session: Session, device_id: int) -> Device | None:
    return session.get(Device, device_id)


def next_assignment_from(session: Session, truck_id: int, after_s: float) -> float | None:
    """Start of the truck's next assignment after ``after_s`` (epoch s), or None."""
    return session.scalar(
        select(DriverAssignment.valid_from_s)
        .where(DriverAssignment.truck_id == truck_id, DriverAssignment.valid_from_s > after_s)
        .order_by(DriverAssignment.valid_from_s)
        .limit(1)
    )


def trips_starting_between(session: Session, truck_id: int, from_s: float, to_s: float | None) -> Sequence[Trip]:
    """The truck's trips starting in ``[from_s, to_s)`` (``to_s`` None: open-ended)."""
    q = select(Trip).where(Trip.truck_id == truck_id, Trip.start_s >= from_s)
    if to_s is not None:
        q = q.where(Trip.start_s < to_s)
    return session.scalars(q).all()


def fleet_trucks(session: Session, fleet_id: int) -> Sequence[Truck]:
    return session.scalars(select(Truck).where(Truck.fleet_id == fleet_id).order_by(Truck.id)).all()


def fleet_drivers(session: Session, fleet_id: int) -> Sequence[Driver]:
    return session.scalars(select(Driver).where(Driver.fleet_id == fleet_id).order_by(Driver.id)).all()


# --- principals (service/deps.py) -------------------------------------------------------------------------


def token_by_prefix(session: Session, prefix: str) -> Row[int, str, int | None, str, dt.datetime | None] | None:
    """The token's ``id, role, fleet_id, token_hash, revoked_at`` (columns, not an ORM object: it is read
    on every authenticated request)."""
    return session.execute(
        select(ApiToken.id, ApiToken.role, ApiToken.fleet_id, ApiToken.token_hash, ApiToken.revoked_at).where(
            ApiToken.token_prefix == prefix
        )
    ).first()


#: :func:`token_by_prefix` as psycopg SQL, for the async autocommit pool (``service.ingest.pgpool``)
TOKEN_BY_PREFIX_PG = "SELECT id, role, fleet_id, token_hash, revoked_at FROM api_tokens WHERE token_prefix = %s"


async def token_by_prefix_pg(aconn: Any, prefix: str) -> tuple[int, str, int | None, str, dt.datetime | None] | None:
    """:func:`token_by_prefix` on an autocommit psycopg ``AsyncConnection``: on PostgreSQL every
    authenticated request reads its token from the event loop, with no worker-thread hop."""
    cur = await aconn.execute(TOKEN_BY_PREFIX_PG, (prefix,))
    row = await cur.fetchone()
    return None if row is None else (int(row[0]), str(row[1]), row[2], str(row[3]), row[4])


def device_by_prefix(session: Session, prefix: str) -> Device | None:
    return session.scalar(select(Device).where(Device.key_prefix == prefix))


def truck_fleet_id(session: Session, truck_id: int) -> int | None:
    return session.scalar(select(Truck.fleet_id).where(Truck.id == truck_id))


def fleet_time_zone(session: Session, fleet_id: int, default: str = "UTC") -> str:
    """The fleet's IANA time zone, else ``default`` (the setting ``trip_timezone``)."""
    f = session.get(Fleet, fleet_id)
    return (f.time_zone if f is not None else None) or default
