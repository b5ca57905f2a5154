"""Administration: fleets, trucks, drivers, assignments, devices and tokens (CLI and HTTP share it).

Functions take a session and return plain dicts; the caller commits. New secrets are returned once
in ``secret`` and only their hash is stored.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from typing import Any

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from pipelines.truck import DAF_CF85, TruckSpec
from service import auth
from service.errors import Conflict, NotFound, Unprocessable
from service.models import ApiToken, Device, Driver, DriverAssignment, Fleet, Role, Trip, Truck
from service.params import check_text, parse_id, parse_ref, parse_time
from service.trips import repository as trips_repo


def _fleet(session: Session, ref: str | int) -> Fleet:
    key = parse_ref(ref, "fleet")
    q = select(Fleet).where(Fleet.id == key) if isinstance(key, int) else select(Fleet).where(Fleet.name == key)
    fleet = session.scalar(q)
    if fleet is None:
        raise NotFound(f"fleet {ref!r} not found")
    return fleet


def _truck(session: Session, ref: str | int, fleet_id: int | None = None) -> Truck:
    truck = trips_repo.truck_by_ref(session, str(ref), fleet_id)
    if truck is None:
        raise NotFound(f"truck {ref!r} not found")
    return truck


def _driver(session: Session, ref: str | int, fleet_id: int | None = None) -> Driver:
    driver = trips_repo.driver_by_ref(session, str(ref), fleet_id)
    if driver is None:
        raise NotFound(f"driver {ref!r} not found")
    return driver


def _flush_unique(session: Session, what: str) -> None:
    try:
        with session.begin_nested():
            session.flush()
    except IntegrityError:
        raise Conflict(f"{what} already exists") from None


def create_fleet(session: Session, name: str) -> dict[str, Any]:
    name = check_text("name", name)
    fleet = Fleet(name=name)
    session.add(fleet)
    _flush_unique(session, f"fleet {name!r}")
    return {"id": fleet.id, "name": fleet.name}


def truck_spec_dict(spec: TruckSpec) -> dict[str, Any]:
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


def create_truck(
    session: Session, fleet: str | int, registration: str, spec: dict[str, Any] | None = None
) -> dict[str, Any]:
    f = _fleet(session, fleet)
    registration = check_text("registration", registration, max_length=64)
    truck = Truck(fleet_id=f.id, registration=registration, spec=truck_spec_dict(spec_from_dict(spec)))
    session.add(truck)
    _flush_unique(session, f"truck {registration!r} in fleet {f.name!r}")
    return {"id": truck.id, "fleet_id": f.id, "registration": truck.registration, "spec": truck.spec}


def create_driver(session: Session, fleet: str | int, name: str, card_id: str | None = None) -> dict[str, Any]:
    f = _fleet(session, fleet)
    name = check_text("name", name)
    card_id = None if card_id is None else check_text("card_id", card_id, max_length=64)
    driver = Driver(fleet_id=f.id, name=name, card_id=card_id)
    session.add(driver)
    session.flush()
    return {"id": driver.id, "fleet_id": f.id, "name": driver.name, "card_id": card_id}


def assign_driver(
    session: Session, truck: str | int, driver: str | int, from_s: float | None = None, fleet_id: int | None = None
) -> dict[str, Any]:
    """Driver drives truck from ``from_s`` (default: now); trips starting later get this driver."""
    tr = _truck(session, truck, fleet_id)
    dr = _driver(session, driver, tr.fleet_id)
    t0 = dt.datetime.now(dt.UTC).timestamp() if from_s is None else parse_time(from_s, "from_s")
    assert t0 is not None
    a = DriverAssignment(truck_id=tr.id, driver_id=dr.id, valid_from_s=t0)
    session.add(a)
    session.flush()
    # trips that already started in the assignment's validity get re-attributed
    nxt = session.scalar(
        select(DriverAssignment.valid_from_s)
        .where(DriverAssignment.truck_id == tr.id, DriverAssignment.valid_from_s > t0)
        .order_by(DriverAssignment.valid_from_s)
        .limit(1)
    )
    q = select(Trip).where(Trip.truck_id == tr.id, Trip.start_s >= t0)
    if nxt is not None:
        q = q.where(Trip.start_s < nxt)
    n = 0
    for trip in session.scalars(q):
        trip.driver_id = dr.id
        n += 1
    return {"id": a.id, "truck_id": tr.id, "driver_id": dr.id, "valid_from_s": t0, "trips_updated": n}


def create_device(session: Session, truck: str | int, fleet_id: int | None = None) -> dict[str, Any]:
    tr = _truck(session, truck, fleet_id)
    s = auth.mint(auth.DEVICE_KIND)
    dev = Device(truck_id=tr.id, key_prefix=s.prefix, key_hash=s.digest)
    session.add(dev)
    session.flush()
    return {"id": dev.id, "truck_id": tr.id, "fleet_id": tr.fleet_id, "secret": s.plaintext}


def create_token(session: Session, fleet: str | int | None, role: str, name: str = "") -> dict[str, Any]:
    try:
        r = Role(role)
    except ValueError:
        raise Unprocessable(f"role: {role!r} is not one of {[x.value for x in Role]}") from None
    name = check_text("name", name, allow_empty=True)
    fleet_id = None
    if fleet is not None:
        fleet_id = _fleet(session, fleet).id
    elif r != Role.ADMIN:
        raise Unprocessable("fleet: a manager or analyst token needs a fleet")
    s = auth.mint(auth.TOKEN_KIND)
    tok = ApiToken(fleet_id=fleet_id, role=r.value, name=name, token_prefix=s.prefix, token_hash=s.digest)
    session.add(tok)
    session.flush()
    return {"id": tok.id, "fleet_id": fleet_id, "role": r.value, "name": name, "secret": s.plaintext}


def revoke_token(session: Session, token_id: int, fleet_id: int | None = None) -> dict[str, Any]:
    tok = session.get(ApiToken, parse_id(token_id, "token_id"))
    if tok is None or (fleet_id is not None and tok.fleet_id != fleet_id):
        raise NotFound(f"token {token_id} not found")
    tok.revoked_at = dt.datetime.now(dt.UTC)
    return {"id": tok.id, "revoked": True}


def revoke_device(session: Session, device_id: int, fleet_id: int | None = None) -> dict[str, Any]:
    dev = session.get(Device, parse_id(device_id, "device_id"))
    if dev is None or (fleet_id is not None and _truck(session, dev.truck_id).fleet_id != fleet_id):
        raise NotFound(f"device {device_id} not found")
    dev.revoked_at = dt.datetime.now(dt.UTC)
    return {"id": dev.id, "revoked": True}


def set_weighbridge_mass(session: Session, trip_id: int, mass_kg: float, fleet_id: int | None = None) -> dict:
    trip = session.get(Trip, parse_id(trip_id, "trip_id"))
    if trip is None or (fleet_id is not None and trip.fleet_id != fleet_id):
        raise NotFound(f"trip {trip_id} not found")
    if not 1000 <= mass_kg <= 80000:
        raise Unprocessable(f"mass_kg: {mass_kg!r} outside the plausible range 1000..80000 kg")
    trip.weighbridge_mass_kg = float(mass_kg)
    return {"trip_id": trip.id, "weighbridge_mass_kg": trip.weighbridge_mass_kg}


def list_fleet(session: Session, fleet: str | int) -> dict[str, Any]:
    f = _fleet(session, fleet)
    trucks = session.scalars(select(Truck).where(Truck.fleet_id == f.id).order_by(Truck.id)).all()
    drivers = session.scalars(select(Driver).where(Driver.fleet_id == f.id).order_by(Driver.id)).all()
    return {
        "id": f.id,
        "name": f.name,
        "trucks": [{"id": t.id, "registration": t.registration} for t in trucks],
        "drivers": [{"id": d.id, "name": d.name} for d in drivers],
    }
