"""``/v1/trucks/{truck_id}/maps``: truck maps (issue 5), the HTTP face of :mod:`service.maps.service`."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from service.deps import Analyst, Reader, SessionDep
from service.maps import service as svc
from service.maps.schemas import MapList, MapPublic, RefitAccepted
from service.params import Id, parse_time
from service.schemas import file_response

router = APIRouter(prefix="/v1/trucks", tags=["maps"])


@router.get("/{truck_id}/maps", response_model=MapList, summary="Latest map of a truck with its version history")
def list_maps(truck_id: Id, session: SessionDep, user: Reader) -> MapList:
    return svc.list_maps(session, truck_id, user.fleet_id)


@router.post(
    "/{truck_id}/maps/refit",
    status_code=202,
    response_model=RefitAccepted,
    summary="Refit the truck's maps (a worker job)",
)
def refit(
    truck_id: Id,
    session: SessionDep,
    user: Analyst,
    from_: Annotated[str | None, Query(alias="from")] = None,
    to: Annotated[str | None, Query()] = None,
) -> RefitAccepted:
    return svc.submit_refit(session, truck_id, user.fleet_id, parse_time(from_, "from"), parse_time(to, "to"))


@router.get(
    "/{truck_id}/maps/{version}",
    response_model=MapPublic,
    summary="One map version: coefficients, lag, r², bins, validation",
)
def get_map(truck_id: Id, version: Id, session: SessionDep, user: Reader) -> MapPublic:
    return svc.show_map(session, truck_id, version, user.fleet_id)


@router.get(
    "/{truck_id}/maps/{version}/charts/{name}.png",
    summary="Map charts (Figs 2-13, 2-14, 2-18, 2-20)",
    response_class=Response,
    responses=file_response("image/png", description="the chart"),
)
async def chart(truck_id: Id, version: Id, name: str, request: Request, user: Reader) -> Response:
    png = await run_in_threadpool(svc.chart_png, request.app.state.engine, truck_id, version, name, user.fleet_id)
    return Response(png, media_type="image/png")
