"""Schemas of administration: the request bodies of ``/v1/admin`` and the documents the use cases return.

Secrets (device keys, user tokens) appear once, in ``secret`` of the create responses; only their
digests are stored.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from service.models import Role
from service.params import MAX_EPOCH_S, JsonObject, Label, Name, Ref, Registration
from service.schemas import PublicModel, RequestModel

# --- requests -------------------------------------------------------------------------------------------


class FleetCreate(RequestModel):
    name: Name
    time_zone: str | None = Field(
        default=None, max_length=64, description="IANA time zone (e.g. Europe/London); default the setting"
    )


class FleetUpdate(RequestModel):
    time_zone: str | None = Field(
        max_length=64, description="IANA time zone (e.g. Europe/London); null = the setting trip_timezone"
    )


class TruckCreate(RequestModel):
    fleet: Ref = Field(description="fleet id or name")
    registration: Registration
    spec: JsonObject | None = Field(default=None, description="TruckSpec overrides (pipelines.truck)")


class DriverCreate(RequestModel):
    fleet: Ref = Field(description="fleet id or name")
    name: Name
    card_id: Registration | None = Field(default=None, description="tachograph card id")


class AssignmentCreate(RequestModel):
    truck: Ref = Field(description="truck id or registration")
    driver: Ref = Field(description="driver id or name")
    from_s: float | None = Field(default=None, ge=0, le=MAX_EPOCH_S, description="epoch seconds; default now")


class DeviceCreate(RequestModel):
    truck: Ref = Field(description="truck id or registration")


class TokenCreate(RequestModel):
    fleet: Ref | None = Field(default=None, description="omit for a global admin token (global admins only)")
    role: Role
    name: Label = ""


class MassSet(RequestModel):
    mass_kg: float = Field(description="weighbridge gross mass at departure [kg], 1000..80000")


# --- responses ------------------------------------------------------------------------------------------


class FleetPublic(PublicModel):
    id: int
    name: str
    time_zone: str | None = Field(default=None, description="the fleet's IANA time zone (null: the setting)")


class TruckPublic(PublicModel):
    id: int
    fleet_id: int
    registration: str
    spec: dict[str, Any] = Field(description="the truck's TruckSpec (pipelines.truck), SI units")


class DriverPublic(PublicModel):
    id: int
    fleet_id: int
    name: str
    card_id: str | None


class AssignmentPublic(PublicModel):
    id: int
    truck_id: int
    driver_id: int
    valid_from_s: float = Field(description="epoch seconds from which the driver drives the truck")
    trips_updated: int = Field(description="trips already stored that were re-attributed to the driver")


class DevicePublic(PublicModel):
    id: int
    truck_id: int
    fleet_id: int
    secret: str = Field(description="the device key, shown once: send it as X-Device-Key")


class TokenPublic(PublicModel):
    id: int
    fleet_id: int | None
    role: Role
    name: str
    secret: str = Field(description="the token, shown once: send it as Authorization: Bearer")


class Revoked(PublicModel):
    id: int
    revoked: bool


class WeighbridgePublic(PublicModel):
    trip_id: int
    weighbridge_mass_kg: float


class TruckBrief(PublicModel):
    id: int
    registration: str


class DriverBrief(PublicModel):
    id: int
    name: str


class FleetDetail(PublicModel):
    """A fleet with its trucks and drivers."""

    id: int
    name: str
    time_zone: str | None = None
    trucks: list[TruckBrief]
    drivers: list[DriverBrief]
