"""``/v1/admin``: the HTTP face of :mod:`service.admin.service` (the same use cases as ``haulwise admin``).

A global admin token (no fleet) may act on any fleet; a fleet admin only on its own fleet (``scope``),
and another fleet's objects are 404 to it.
"""

from __future__ import annotations

from fastapi import APIRouter

from service.admin import service as svc
from service.admin.schemas import (
    AssignmentCreate,
    AssignmentPublic,
    DeviceCreate,
    DevicePublic,
    DriverCreate,
    DriverPublic,
    FleetCreate,
    FleetDetail,
    FleetPublic,
    FleetUpdate,
    MassSet,
    Revoked,
    TokenCreate,
    TokenPublic,
    TruckCreate,
    TruckPublic,
    WeighbridgePublic,
)
from service.deps import Admin, SessionDep
from service.errors import Forbidden
from service.params import Id, Ref

router = APIRouter(prefix="/v1/admin", tags=["admin"])


@router.post("/fleets", status_code=201, response_model=FleetPublic, summary="Create a fleet (global admin)")
def create_fleet(body: FleetCreate, session: SessionDep, user: Admin) -> FleetPublic:
    if user.fleet_id is not None:
        raise Forbidden("only a global admin may create fleets")
    return svc.create_fleet(session, body.name, body.time_zone)


@router.patch("/fleets/{fleet}", response_model=FleetPublic, summary="Set a fleet's time zone")
def update_fleet(fleet: Ref, body: FleetUpdate, session: SessionDep, user: Admin) -> FleetPublic:
    return svc.set_fleet_time_zone(session, fleet, body.time_zone, scope=user.fleet_id)


@router.get("/fleets/{fleet}", response_model=FleetDetail, summary="A fleet with its trucks and drivers")
def get_fleet(fleet: Ref, session: SessionDep, user: Admin) -> FleetDetail:
    return svc.show_fleet(session, fleet, scope=user.fleet_id)


@router.post("/trucks", status_code=201, response_model=TruckPublic, summary="Create a truck")
def create_truck(body: TruckCreate, session: SessionDep, user: Admin) -> TruckPublic:
    return svc.create_truck(session, body.fleet, body.registration, body.spec, scope=user.fleet_id)


@router.post("/drivers", status_code=201, response_model=DriverPublic, summary="Create a driver")
def create_driver(body: DriverCreate, session: SessionDep, user: Admin) -> DriverPublic:
    return svc.create_driver(session, body.fleet, body.name, body.card_id, scope=user.fleet_id)


@router.post(
    "/assignments",
    status_code=201,
    response_model=AssignmentPublic,
    summary="Assign a driver to a truck from a time on",
)
def assign_driver(body: AssignmentCreate, session: SessionDep, user: Admin) -> AssignmentPublic:
    return svc.assign_driver(session, body.truck, body.driver, body.from_s, scope=user.fleet_id)


@router.post(
    "/devices", status_code=201, response_model=DevicePublic, summary="Register a logger for a truck (key shown once)"
)
def create_device(body: DeviceCreate, session: SessionDep, user: Admin) -> DevicePublic:
    return svc.create_device(session, body.truck, scope=user.fleet_id)


@router.post("/devices/{device_id}/revoke", response_model=Revoked, summary="Revoke a device key")
def revoke_device(device_id: Id, session: SessionDep, user: Admin) -> Revoked:
    return svc.revoke_device(session, device_id, scope=user.fleet_id)


@router.post("/tokens", status_code=201, response_model=TokenPublic, summary="Create a user token (shown once)")
def create_token(body: TokenCreate, session: SessionDep, user: Admin) -> TokenPublic:
    return svc.create_token(session, body.fleet, body.role, body.name, scope=user.fleet_id)


@router.post("/tokens/{token_id}/revoke", response_model=Revoked, summary="Revoke a user token")
def revoke_token(token_id: Id, session: SessionDep, user: Admin) -> Revoked:
    return svc.revoke_token(session, token_id, scope=user.fleet_id)


@router.put(
    "/trips/{trip_id}/weighbridge", response_model=WeighbridgePublic, summary="Record the weighbridge mass of a trip"
)
def set_mass(trip_id: Id, body: MassSet, session: SessionDep, user: Admin) -> WeighbridgePublic:
    return svc.set_weighbridge_mass(session, trip_id, body.mass_kg, scope=user.fleet_id)
