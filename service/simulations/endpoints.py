"""``/v1/simulations``: AAP what-if simulations (issue 9), the HTTP face of :mod:`service.simulations.service`."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Query

from service.deps import Analyst, Reader, SessionDep, caller_fleet
from service.models import JobStatus
from service.params import Id
from service.simulations import service as svc
from service.simulations.schemas import SimulationPublic, SimulationRequest

router = APIRouter(prefix="/v1/simulations", tags=["simulations"])


@router.post(
    "",
    status_code=202,
    response_model=SimulationPublic,
    summary="Submit a what-if simulation (jobs per driver); returns its id",
)
def submit(
    session: SessionDep,
    user: Analyst,
    body: Annotated[SimulationRequest, Body()],
    fleet: Annotated[Id | None, Query(description="fleet id (global admins only)")] = None,
) -> SimulationPublic:
    return svc.submit(session, caller_fleet(session, user, fleet), body)


@router.get("", response_model=list[SimulationPublic], summary="List simulations")
def list_(
    session: SessionDep, user: Reader, status: Annotated[JobStatus | None, Query()] = None
) -> list[SimulationPublic]:
    return svc.list_simulations(session, user.fleet_id, status)


@router.get(
    "/{sim_id}",
    response_model=SimulationPublic,
    summary="Status, progress, per-driver results and the fleet summary",
)
def get(sim_id: Id, session: SessionDep, user: Reader) -> SimulationPublic:
    return svc.show(session, sim_id, user.fleet_id)


@router.post(
    "/{sim_id}/cancel", response_model=SimulationPublic, summary="Cancel a simulation's queued and running jobs"
)
def cancel(sim_id: Id, session: SessionDep, user: Analyst) -> SimulationPublic:
    return svc.cancel(session, sim_id, user.fleet_id)
