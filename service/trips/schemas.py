"""Schemas of the trips API: a trip, and a trip's raw samples."""

from __future__ import annotations

from pydantic import Field

from service.models import TripStatus
from service.schemas import PublicModel


class TripPublic(PublicModel):
    id: int
    code: str = Field(description="YYYY.MM.DD-t, counted per truck per day")
    fleet_id: int
    truck_id: int
    driver_id: int | None
    status: TripStatus
    start_s: float = Field(description="start, epoch s")
    end_s: float | None = Field(description="end, epoch s (null while open)")
    start: str = Field(description="start as ISO 8601 UTC")
    first_sample_s: float
    last_sample_s: float
    ignition_on_s: float | None
    ignition_off_s: float | None
    weighbridge_mass_kg: float | None
    n_samples: int
    n_packets: int


class SignalSamples(PublicModel):
    t: list[float] = Field(description="timestamps, epoch s")
    v: list[float] = Field(description="values in the wire unit")
    unit: str = Field(description="wire unit (thesis Table 2-1, pipelines/signals.py)")


class SamplesPublic(PublicModel):
    trip_id: int
    signals: dict[str, SignalSamples]
