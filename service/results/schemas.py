"""Schemas of per-trip pipeline results (``GET /v1/trips/{id}/results``, ``haulwise pipeline show``)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from service.schemas import PublicModel


class StateShare(PublicModel):
    """Time, share and distance of one Group A or Group B state (thesis §2.3.1)."""

    seconds: float | None = None
    share: float | None = Field(default=None, description="fraction of the group's base time, 0–1")
    distance_m: float | None = None


class JunctionEvent(PublicModel):
    """A junction or roundabout detected on the trip (thesis §2.3.2)."""

    t_s: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    speed_mps: float | None = None
    kind: str | None = None
    detector: str | None = None
    peak_lat_accel: float | None = None
    min_radius_m: float | None = None


class TripResultsPublic(PublicModel):
    """A trip's pipeline results; without results (``pending``/``not_computed``) only the status fields."""

    trip_id: int
    trip_code: str
    status: Literal["done", "pending", "not_computed"]
    job_status: str | None = Field(default=None, description="status of the trip's pipeline job, if any")
    message: str | None = Field(default=None, description="why there are no results yet")
    pipeline_version: str | None = None
    computed_at: str | None = None
    summary: dict[str, Any] | None = Field(
        default=None,
        description="distance_m, duration_s, engine_on_s, fuel_used_l, l_per_100km, mass_kg, mass_method, gaps, …",
    )
    steps: dict[str, str] | None = Field(default=None, description="per step: 'ok' or 'skipped: reason'")
    state_a: dict[str, StateShare] | None = None
    state_b: dict[str, StateShare] | None = None
    segment_count: int | None = None
    junctions: list[JunctionEvent] | None = None
