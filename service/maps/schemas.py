"""Schemas of truck maps (issue 5): map versions with coefficients, lag, r², bins and validation."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from service.models import JobStatus
from service.schemas import PublicModel

MapStatus = Literal["ok", "partial", "insufficient_data"]


class MapPublic(PublicModel):
    """One fitted map version of a truck: traction force (eq 2.3/2.4), fuel rate (eq 2.5) and the
    power-based fuel map, validated on held-out trips (§2.2.8). In listings the bins and bootstrap
    samples are left out and ``validation`` is its summary."""

    truck_id: int
    version: int
    status: MapStatus
    problems: dict[str, str] = Field(description="per map: why it could not be fitted")
    window_from_s: float | None
    window_to_s: float | None
    n_trips: int
    created_at: str | None
    traction: dict[str, Any] | None
    fuel: dict[str, Any] | None
    power_fuel: dict[str, Any] | None
    validation: dict[str, Any] | None
    charts: list[str] = Field(description="chart URLs")


class MapVersion(PublicModel):
    version: int
    status: MapStatus
    created_at: str | None
    n_trips: int
    window_from_s: float | None
    window_to_s: float | None


class MapList(PublicModel):
    truck_id: int
    latest: MapPublic | None
    versions: list[MapVersion]
    reason: str | None = Field(description="why there is no map yet")


class RefitAccepted(PublicModel):
    job_id: int
    status: JobStatus
    truck_id: int
    submitted_at: str
