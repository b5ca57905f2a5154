"""Truck maps (issue 5): versions, coefficients, lag, r², bins, validation errors and charts."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from service.deps import Analyst, Reader, SessionDep
from service.maps import service as svc
from service.params import Id, parse_time

router = APIRouter(prefix="/v1/trucks", tags=["maps"])


@router.get("/{truck_id}/maps", summary="Latest map of a truck with its version history")
def list_maps(truck_id: Id, session: SessionDep, user: Reader) -> dict[str, Any]:
    return svc.list_maps(session, truck_id, user.fleet_id)


@router.post("/{truck_id}/maps/refit", status_code=202, summary="Refit the truck's maps (a worker job)")
def refit(
    truck_id: Id,
    session: SessionDep,
    user: Analyst,
    from_: Annotated[str | None, Query(alias="from")] = None,
    to: Annotated[str | None, Query()] = None,
) -> dict[str, Any]:
    out = svc.submit_refit(session, truck_id, user.fleet_id, parse_time(from_, "from"), parse_time(to, "to"))
    session.commit()
    return out


@router.get("/{truck_id}/maps/{version}", summary="One map version: coefficients, lag, r², bins, validation")
def get_map(truck_id: Id, version: Id, session: SessionDep, user: Reader) -> dict[str, Any]:
    return svc.map_public(svc.get_map(session, truck_id, version, user.fleet_id))


@router.get(
    "/{truck_id}/maps/{version}/charts/{name}.png",
    summary="Map charts (Figs 2-13, 2-14, 2-18, 2-20)",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
async def chart(truck_id: Id, version: Id, name: str, request: Request, session: SessionDep, user: Reader) -> Response:
    m = svc.get_map(session, truck_id, version, user.fleet_id)
    png = await run_in_threadpool(svc.chart_png, request.app.state.engine, m, name)
    return Response(png, media_type="image/png")
