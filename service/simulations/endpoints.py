"""What-if simulations of an Active Accelerator Pedal (issue 9)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Query
from pydantic import Field

from service.deps import Analyst, Reader, SessionDep, caller_fleet
from service.params import Id
from service.schemas import RequestModel
from service.simulations import service as svc

router = APIRouter(prefix="/v1/simulations", tags=["simulations"])


class SimulationRequest(RequestModel):
    drivers: list[Id] | None = Field(default=None, description="driver ids (default: every fitted driver of the fleet)")
    frameworks: list[Literal["none", "decentralised", "cooperative", "one-sided"]] = Field(
        default=["decentralised", "cooperative", "one-sided"], description="feedback frameworks (Ch. 4)"
    )
    rho1: float = Field(default=0.75, ge=0, le=1, description="driver dominance ρ1 (one-sided cooperative)")
    feedback: dict[str, float] | None = Field(
        default=None,
        description="feedback weights q2s, q2phi, q2d, r2, "
        "t_thw_s, l_thw_m (defaults: q2s 80, q2φ 50, q2d 40, 2.5 s + 5 m)",
    )
    scenario: str = Field(
        default="cycle:cshvr",
        description="'cycle:NAME' (see `haulwise drivermodel cycles`) or 'trips' (the driver's own recorded routes)",
    )
    duration_s: float = Field(default=240.0, gt=0, le=7200)
    max_trips: int = Field(default=5, ge=1, le=50)
    model: Literal["linear", "nonlinear"] = "linear"
    horizon_s: float = Field(default=4.0, gt=0, le=30)
    dt_s: float = Field(default=0.1, ge=0.01, le=0.5)
    task: Literal["drive-cycle", "car-following"] = "drive-cycle"
    maps: Literal["truck", "vecto"] = Field(
        default="truck",
        description="fuel model of the prediction: 'truck' "
        "(the truck's latest fitted fuel map when it has one, else VECTO) or "
        "'vecto' (the VECTO engine map)",
    )
    pedal: dict[str, Any] | None = Field(
        default=None,
        description="pedal setting: {target: 'scenario' (the "
        "thesis: the controller tracks the driver's own target) | 'eco' (the "
        "driver's target capped at max_speed_mps, accelerations limited to "
        "max_accel_mps2 if given; default 22.2 m/s, no acceleration limit), haptic: "
        "bool (the motor "
        "cannot press a released pedal; default false)}",
    )
    brake: bool = Field(
        default=False,
        description="the simulated driver brakes to their target when off the "
        "accelerator (recorded trips with stops); false = the thesis's brake-less model",
    )
    optimise: dict[str, Any] | None = Field(
        default=None,
        description="pedal-strategy search: {limits: "
        "{max_rms_feedback_force_n, max_added_time_s, "
        "max_speed_error_increase_mps}, q2s_grid, q2phi_grid}",
    )


@router.post("", status_code=202, summary="Submit a what-if simulation (jobs per driver); returns its id")
def submit(
    session: SessionDep,
    user: Analyst,
    body: Annotated[SimulationRequest, Body()],
    fleet: Annotated[Id | None, Query(description="fleet id (global admins only)")] = None,
) -> dict[str, Any]:
    fleet_id = caller_fleet(session, user, fleet)
    req = body.model_dump(exclude_none=True)
    out = svc.submit(session, fleet_id, req)
    session.commit()
    return out


@router.get("", summary="List simulations")
def list_(
    session: SessionDep,
    user: Reader,
    status: Annotated[Literal["queued", "running", "done", "failed", "cancelled"] | None, Query()] = None,
) -> list[dict[str, Any]]:
    return svc.list_simulations(session, user.fleet_id, status)


@router.get("/{sim_id}", summary="Status, progress, per-driver results and the fleet summary")
def get(sim_id: Id, session: SessionDep, user: Reader) -> dict[str, Any]:
    return svc.public(session, svc.get(session, sim_id, user.fleet_id))


@router.post("/{sim_id}/cancel", summary="Cancel a simulation's queued and running jobs")
def cancel(sim_id: Id, session: SessionDep, user: Analyst) -> dict[str, Any]:
    out = svc.cancel(session, sim_id, user.fleet_id)
    session.commit()
    return out
