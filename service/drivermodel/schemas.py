"""Schemas of simulator sessions and driver-model fits (issue 8)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from pipelines.drivermodel.tasks import TaskKind
from service.params import Id
from service.schemas import PublicModel, RequestModel

#: the fittable weights of the driver's cost (r1 = 1 is fixed, thesis §3.5)
FittableWeight = Literal["q1s", "q1phi", "q1phidot", "q1d"]
FitStatusName = Literal["queued", "running", "done", "failed", "cancelled"]


class SessionPublic(PublicModel):
    """A stored driving-simulator session with its metrics (RMS pedal force, RMS speed/distance error, THW)."""

    id: int
    driver_id: int
    name: str
    task: TaskKind
    assisted: bool = Field(description="the session had feedback force (an AAP) on")
    n_samples: int
    duration_s: float
    metrics: dict[str, Any]
    created_at: str | None


class FitRequest(RequestModel):
    session_ids: list[Id] | None = Field(default=None, description="simulator sessions of this driver")
    trip_ids: list[Id] | None = Field(default=None, description="on-road trips of this driver (fits q1s)")
    weights: list[str] | None = Field(
        default=None, description="weights to fit (default q1s drive cycle, q1d car following; Tables 3-4/3-5)"
    )


class FitPublic(PublicModel):
    """A driver-model fit: its job, and once done the fitted weights, Γ and the Γ curve (``result``)."""

    id: int
    driver_id: int
    job_id: int | None
    source: Literal["sessions", "assisted", "trips"] = Field(
        description="unassisted simulator sessions, assisted sessions (the driver's adaptation to feedback: "
        "framework, ρ1, weights; thesis §4.5) or on-road trips"
    )
    task: TaskKind
    request: dict[str, Any]
    status: FitStatusName
    verdict: Literal["good", "weak", "failed"] | None = Field(
        default=None,
        description="how far the fit can be trusted (pipelines/drivermodel/quality.py); failed fits "
        "never feed a what-if unless it says allow_unreliable",
    )
    reasons: list[str] | None = Field(default=None, description="the checks behind a weak or failed verdict")
    result: dict[str, Any] | None
    error: str | None
    created_at: str | None
    finished_at: str | None
