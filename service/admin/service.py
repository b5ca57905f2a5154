"""Administration use cases: fleets, trucks, drivers, assignments, devices and tokens.

The HTTP API (``/v1/admin``) and the CLI (``haulwise admin …``) call these functions. Each takes a
session, validates its input (names and registrations without control characters, ids in range), does
one action, commits, and returns its schema. ``scope`` is the acting admin's fleet: ``None`` for a
global admin (or the CLI), else objects of other fleets are 404 to it. New secrets are returned once in
``secret``; only their digest is stored.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from typing import Any

from sqlalchemy.orm import Session

from pipelines.truck import DAF_CF85, TruckSpec
from service import auth
from service.admin import repository as repo
from service.admin.schemas import (
    AssignmentPublic,
    DevicePublic,
    DriverBrief,
    DriverPublic,
    FleetDetail,
    FleetPublic,
    Revoked,
    TokenPublic,
    TruckBrief,
    TruckPublic,
    WeighbridgePublic,
)
from service.errors import Forbidden, NotFound, Unprocessable
from service.models import ApiToken, Device, Driver, DriverAssignment, Fleet, Role, Truck
from service.params import check_text, parse_id, parse_time
from service.reports import rollup as report_rollup

#: plausible weighbridge gross mass of a truck [kg]
MASS_RANGE_KG = (1000.0, 80000.0)


def fleet(session: Session, ref: str | int, scope: int | None = None) -> Fleet:
    """The fleet ``ref`` (id or name); 404 when missing or outside ``scope``."""
    f = repo.fleet_by_ref(session, ref)
    if f is None or (scope is not None and f.id != scope):
        raise NotFound(f"fleet {ref!r} not found")
    return f


def truck(session: Session, ref: str | int, scope: int | None = None) -> Truck:
    """The truck ``ref`` (id or registration); 404 when missing or outside ``scope``."""
    t = repo.truck_by_ref(session, ref, scope)
    if t is None:
        raise NotFound(f"truck {ref!r} not found")
    return t


def driver(session: Session, ref: str | int, scope: int | None = None) -> Driver:
    """The driver ``ref`` (id or name); 404 when missing or outside ``scope``."""
    d = repo.driver_by_ref(session, ref, scope)
    if d is None:
        raise NotFound(f"driver {ref!r} not found")
    return d


def truck_spec_dict(spec: TruckSpec) -> dict[str, Any]:
    """A TruckSpec as stored JSON (tuples become lists)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(spec).items()}


def spec_from_dict(d: dict[str, Any] | None) -> TruckSpec:
    """A TruckSpec from stored JSON (lists become tuples); unknown keys are an error naming them."""
    d = dict(d or {})
    fields = {f.name for f in dataclasses.fields(TruckSpec)}
    unknown = sorted(set(d) - fields)
    if unknown:
        raise Unprocessable(f"spec: unknown truck parameter(s) {unknown}; expected some of {sorted(fields)}")
    for k, v in list(d.items()):
        if isinstance(v, list):
            d[k] = tuple(v)
    try:
        return DAF_CF85.with_(**d)
    except (TypeError, ValueError) as exc:
        raise Unprocessable(f"spec: {exc}") from None


def check_time_zone(time_zone: str | None) -> str | None:
    """``time_zone`` if it is a known IANA zone (``None`` passes: the setting applies); else a 422."""
    if time_zone is None:
        return None
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

    try:
        ZoneInfo(time_zone)
    except (ZoneInfoNotFoundError, ValueError):
        raise Unprocessable(
            f"time_zone: {time_zone!r} is not an IANA time zone (e.g. Europe/London, UTC)",
            details=[{"field": "time_zone", "reason": "unknown time zone"}],
        ) from None
    return time_zone


def create_fleet(session: Session, name: str, time_zone: str | None = None) -> FleetPublic:
    name = check_text("name", name)
    row = Fleet(name=name, time_zone=check_time_zone(time_zone))
    repo.insert(session, row, unique_what=f"fleet {name!r}")
    session.commit()
    return FleetPublic(id=row.id, name=row.name, time_zone=row.time_zone)


def set_fleet_time_zone(
    session: Session, fleet_ref: str | int, time_zone: str | None, *, scope: int | None = None
) -> FleetPublic:
    """Set (``None``: clear) the fleet's time zone; the report rollup is rebuilt on the new zone's days (in the
    same transaction, so reports never mix two zones' days)."""
    f = fleet(session, fleet_ref, scope)
    old = f.time_zone
    f.time_zone = check_time_zone(time_zone)
    if f.time_zone != old:
        session.flush()
        report_rollup.rebuild(session, f.id)
    session.commit()
    return FleetPublic(id=f.id, name=f.name, time_zone=f.time_zone)


def create_truck(
    session: Session,
    fleet_ref: str | int,
    registration: str,
    spec: dict[str, Any] | None = None,
    *,
    scope: int | None = None,
) -> TruckPublic:
    f = fleet(session, fleet_ref, scope)
    registration = check_text("registration", registration, max_length=64)
    row = Truck(fleet_id=f.id, registration=registration, spec=truck_spec_dict(spec_from_dict(spec)))
    repo.insert(session, row, unique_what=f"truck {registration!r} in fleet {f.name!r}")
    session.commit()
    return TruckPublic(id=row.id, fleet_id=f.id, registration=row.registration, spec=row.spec)


def create_driver(
    session: Session, fleet_ref: str | int, name: str, card_id: str | None = None, *, scope: int | None = None
) -> DriverPublic:
    f = fleet(session, fleet_ref, scope)
    name = check_text("name", name)
    card_id = None if card_id is None else check_text("card_id", card_id, max_length=64)
    row = Driver(fleet_id=f.id, name=name, card_id=card_id)
    repo.insert(session, row)
    session.commit()
    return DriverPublic(id=row.id, fleet_id=f.id, name=row.name, card_id=card_id)


def assign_driver(
    session: Session,
    truck_ref: str | int,
    driver_ref: str | int,
    from_s: float | str | None = None,
    *,
    scope: int | None = None,
) -> AssignmentPublic:
    """Driver drives truck from ``from_s`` (epoch s or ISO 8601; default now); trips starting later get
    this driver, up to the truck's next assignment."""
    tr = truck(session, truck_ref, scope)
    dr = driver(session, driver_ref, tr.fleet_id)
    t0 = dt.datetime.now(dt.UTC).timestamp() if from_s is None else parse_time(from_s, "from_s")
    assert t0 is not None
    row = DriverAssignment(truck_id=tr.id, driver_id=dr.id, valid_from_s=t0)
    repo.insert(session, row)
    # trips that already started in the assignment's validity get re-attributed
    trips = repo.trips_starting_between(session, tr.id, t0, repo.next_assignment_from(session, tr.id, t0))
    touched = [(trip.fleet_id, trip.start_s, trip.driver_id) for trip in trips if trip.driver_id != dr.id]
    for trip in trips:
        trip.driver_id = dr.id
    if touched:  # the report rollup follows the re-attribution (each driver-day and month once)
        starts = [(start_s, d) for _f, start_s, old in touched for d in (old, dr.id)]
        report_rollup.refresh(session, tr.fleet_id, starts)
    session.commit()
    return AssignmentPublic(id=row.id, truck_id=tr.id, driver_id=dr.id, valid_from_s=t0, trips_updated=len(trips))


def create_device(session: Session, truck_ref: str | int, *, scope: int | None = None) -> DevicePublic:
    tr = truck(session, truck_ref, scope)
    s = auth.mint(auth.DEVICE_KIND)
    row = Device(truck_id=tr.id, key_prefix=s.prefix, key_hash=s.digest)
    repo.insert(session, row)
    session.commit()
    return DevicePublic(id=row.id, truck_id=tr.id, fleet_id=tr.fleet_id, secret=s.plaintext)


def create_token(
    session: Session, fleet_ref: str | int | None, role: str, name: str = "", *, scope: int | None = None
) -> TokenPublic:
    """A user token of ``role`` for a fleet; a token without a fleet is a global admin's (only global
    admins, ``scope=None``, may create one)."""
    try:
        r = Role(role)
    except ValueError:
        raise Unprocessable(f"role: {role!r} is not one of {[x.value for x in Role]}") from None
    name = check_text("name", name, allow_empty=True)
    fleet_id = None
    if fleet_ref is not None:
        fleet_id = fleet(session, fleet_ref, scope).id
    elif scope is not None:
        raise Forbidden("only a global admin may create global tokens")
    elif r != Role.ADMIN:
        raise Unprocessable("fleet: a manager or analyst token needs a fleet")
    s = auth.mint(auth.TOKEN_KIND)
    row = ApiToken(fleet_id=fleet_id, role=r.value, name=name, token_prefix=s.prefix, token_hash=s.digest)
    repo.insert(session, row)
    session.commit()
    return TokenPublic(id=row.id, fleet_id=fleet_id, role=r, name=name, secret=s.plaintext)


def revoke_token(session: Session, token_id: int, *, scope: int | None = None) -> Revoked:
    tok = repo.get_token(session, parse_id(token_id, "token_id"))
    if tok is None or (scope is not None and tok.fleet_id != scope):
        raise NotFound(f"token {token_id} not found")
    tok.revoked_at = dt.datetime.now(dt.UTC)
    session.commit()
    return Revoked(id=tok.id, revoked=True)


def revoke_device(session: Session, device_id: int, *, scope: int | None = None) -> Revoked:
    dev = repo.get_device(session, parse_id(device_id, "device_id"))
    owner = repo.get_truck(session, dev.truck_id) if dev is not None else None
    if dev is None or owner is None or (scope is not None and owner.fleet_id != scope):
        raise NotFound(f"device {device_id} not found")
    dev.revoked_at = dt.datetime.now(dt.UTC)
    session.commit()
    return Revoked(id=dev.id, revoked=True)


def set_weighbridge_mass(
    session: Session, trip_id: int, mass_kg: float, *, scope: int | None = None
) -> WeighbridgePublic:
    """Record a trip's weighbridge gross mass [kg] (the pipeline's mass reference, thesis §2.2.6)."""
    trip = repo.get_trip(session, parse_id(trip_id, "trip_id"))
    if trip is None or (scope is not None and trip.fleet_id != scope):
        raise NotFound(f"trip {trip_id} not found")
    lo, hi = MASS_RANGE_KG
    if not lo <= mass_kg <= hi:
        raise Unprocessable(f"mass_kg: {mass_kg!r} outside the plausible range {lo:.0f}..{hi:.0f} kg")
    trip.weighbridge_mass_kg = float(mass_kg)
    session.commit()
    return WeighbridgePublic(trip_id=trip.id, weighbridge_mass_kg=trip.weighbridge_mass_kg)


def show_fleet(session: Session, fleet_ref: str | int, *, scope: int | None = None) -> FleetDetail:
    """A fleet with its trucks and drivers."""
    f = fleet(session, fleet_ref, scope)
    return FleetDetail(
        id=f.id,
        name=f.name,
        time_zone=f.time_zone,
        trucks=[TruckBrief(id=t.id, registration=t.registration) for t in repo.fleet_trucks(session, f.id)],
        drivers=[DriverBrief(id=d.id, name=d.name) for d in repo.fleet_drivers(session, f.id)],
    )
