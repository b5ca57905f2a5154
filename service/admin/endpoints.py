"""Admin-only endpoints: the HTTP face of ``service.admin.service`` (same functions as the CLI).

A global admin token (no fleet) may act on any fleet; a fleet admin only on its own fleet, and
another fleet's objects are 404 to it.
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter
from pydantic import Field

from service.admin import service as svc
from service.deps import Admin, SessionDep, User
from service.errors import Forbidden, NotFound
from service.params import MAX_EPOCH_S, Id, JsonObject, Label, Name, Ref, Registration
from service.schemas import RequestModel

router = APIRouter(prefix="/v1/admin", tags=["admin"])


class FleetCreate(RequestModel):
    name: Name


class TruckCreate(RequestModel):
    fleet: Ref = Field(description="fleet id or name")
    registration: Registration
    spec: JsonObject | None = Field(default=None, description="TruckSpec overrides (pipelines.truck)")


class DriverCreate(RequestModel):
    fleet: Ref
    name: Name
    card_id: Registration | None = None


class AssignmentCreate(RequestModel):
    truck: Ref
    driver: Ref
    from_s: float | None = Field(default=None, ge=0, le=MAX_EPOCH_S, description="epoch seconds; default now")


class DeviceCreate(RequestModel):
    truck: Ref


class TokenCreate(RequestModel):
    fleet: Ref | None = Field(default=None, description="omit for a global admin token (global admins only)")
    role: Literal["manager", "analyst", "admin"]
    name: Label = ""


class MassSet(RequestModel):
    mass_kg: float = Field(description="weighbridge gross mass at departure [kg]")


def _own_fleet(session: SessionDep, user: User, fleet_ref: str | None) -> None:
    if user.fleet_id is None:
        return
    if fleet_ref is None:
        raise Forbidden("only a global admin may create global tokens")
    f = svc._fleet(session, fleet_ref)
    if f.id != user.fleet_id:
        raise NotFound(f"fleet {fleet_ref!r} not found")


def _commit(session: SessionDep, out: dict[str, Any]) -> dict[str, Any]:
    session.commit()
    return out


@router.post("/fleets", status_code=201, summary="Create a fleet (global admin)")
def create_fleet(body: FleetCreate, session: SessionDep, user: Admin) -> dict[str, Any]:
    if user.fleet_id is not None:
        raise Forbidden("only a global admin may create fleets")
    return _commit(session, svc.create_fleet(session, body.name))


@router.get("/fleets/{fleet}", summary="A fleet with its trucks and drivers")
def get_fleet(fleet: Ref, session: SessionDep, user: Admin) -> dict[str, Any]:
    _own_fleet(session, user, fleet)
    return svc.list_fleet(session, fleet)


@router.post("/trucks", status_code=201, summary="Create a truck")
def create_truck(body: TruckCreate, session: SessionDep, user: Admin) -> dict[str, Any]:
    _own_fleet(session, user, body.fleet)
    return _commit(session, svc.create_truck(session, body.fleet, body.registration, body.spec))


@router.post("/drivers", status_code=201, summary="Create a driver")
def create_driver(body: DriverCreate, session: SessionDep, user: Admin) -> dict[str, Any]:
    _own_fleet(session, user, body.fleet)
    return _commit(session, svc.create_driver(session, body.fleet, body.name, body.card_id))


@router.post("/assignments", status_code=201, summary="Assign a driver to a truck from a time on")
def assign_driver(body: AssignmentCreate, session: SessionDep, user: Admin) -> dict[str, Any]:
    return _commit(session, svc.assign_driver(session, body.truck, body.driver, body.from_s, user.fleet_id))


@router.post("/devices", status_code=201, summary="Register a logger for a truck (key shown once)")
def create_device(body: DeviceCreate, session: SessionDep, user: Admin) -> dict[str, Any]:
    return _commit(session, svc.create_device(session, body.truck, user.fleet_id))


@router.post("/devices/{device_id}/revoke", summary="Revoke a device key")
def revoke_device(device_id: Id, session: SessionDep, user: Admin) -> dict[str, Any]:
    return _commit(session, svc.revoke_device(session, device_id, user.fleet_id))


@router.post("/tokens", status_code=201, summary="Create a user token (shown once)")
def create_token(body: TokenCreate, session: SessionDep, user: Admin) -> dict[str, Any]:
    _own_fleet(session, user, body.fleet)
    return _commit(session, svc.create_token(session, body.fleet, body.role, body.name))


@router.post("/tokens/{token_id}/revoke", summary="Revoke a user token")
def revoke_token(token_id: Id, session: SessionDep, user: Admin) -> dict[str, Any]:
    return _commit(session, svc.revoke_token(session, token_id, user.fleet_id))


@router.put("/trips/{trip_id}/weighbridge", summary="Record the weighbridge mass of a trip")
def set_mass(trip_id: Id, body: MassSet, session: SessionDep, user: Admin) -> dict[str, Any]:
    return _commit(session, svc.set_weighbridge_mass(session, trip_id, body.mass_kg, user.fleet_id))
