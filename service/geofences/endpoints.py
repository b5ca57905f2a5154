"""``/v1/geofences``: geofences, crossings, per-route comparison and the Table 2-7 summary (issue 6)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Body, Query
from fastapi.responses import Response

from service.deps import Analyst, Reader, SessionDep, caller_fleet
from service.geofences import service as svc
from service.geofences.schemas import (
    CrossingLog,
    GeofencePublic,
    GeofenceStatus,
    RouteComparison,
    SummaryPublic,
)
from service.params import Id, JsonObject, parse_ids
from service.schemas import also_as, file_response

router = APIRouter(prefix="/v1/geofences", tags=["geofences"])

GEOJSON_DOC = (
    'A GeoJSON FeatureCollection: one Polygon feature with `properties.role = "border"` (and `id`, '
    '`name`), optionally one Polygon with role `"core"` (the roundabout ring), and Point features '
    'with role `"entry"` or `"exit"` and a `name`. WGS84 (lon, lat).'
)
PNG = file_response("image/png", description="the chart")
Drivers = Annotated[str | None, Query(description="comma-separated driver ids")]
MinPasses = Annotated[int, Query(ge=1, le=1_000_000)]


@router.get("", response_model=list[GeofencePublic], summary="List the fleet's geofences (active and proposed)")
def list_geofences(
    session: SessionDep, user: Reader, status: Annotated[GeofenceStatus | None, Query()] = None
) -> list[GeofencePublic]:
    return svc.list_geofences(session, user.fleet_id, status)


@router.post(
    "",
    status_code=201,
    response_model=GeofencePublic,
    summary="Create a geofence from GeoJSON",
    description=GEOJSON_DOC,
)
def create_geofence(
    session: SessionDep,
    user: Analyst,
    body: Annotated[JsonObject, Body()],
    fleet: Annotated[Id | None, Query(description="fleet id (global admins only)")] = None,
) -> GeofencePublic:
    return svc.create_geofence(session, caller_fleet(session, user, fleet), body)


@router.get(
    "/summary",
    response_model=SummaryPublic,
    summary="Multi-roundabout table (thesis Table 2-7) with pass counts and intervals",
    responses=also_as("text/csv", "JSON rows, or CSV with format=csv"),
)
def summary(
    session: SessionDep,
    user: Reader,
    drivers: Drivers = None,
    min_passes: MinPasses = 1,
    format: Annotated[Literal["json", "csv"], Query()] = "json",
) -> SummaryPublic | Response:
    ids = parse_ids(drivers, "drivers")
    if format == "csv":
        return Response(svc.summary_csv(session, user.fleet_id, ids, min_passes), media_type="text/csv")
    return svc.summary(session, user.fleet_id, ids, min_passes)


@router.get("/summary/chart.png", response_class=Response, summary="Table 2-7 as a chart", responses=PNG)
def summary_chart(session: SessionDep, user: Reader, drivers: Drivers = None, min_passes: MinPasses = 1) -> Response:
    png = svc.summary_chart(session, user.fleet_id, parse_ids(drivers, "drivers"), min_passes)
    return Response(png, media_type="image/png")


@router.get("/{geofence_id}", response_model=GeofencePublic, summary="A geofence")
def get_geofence(geofence_id: Id, session: SessionDep, user: Reader) -> GeofencePublic:
    return svc.show_geofence(session, geofence_id, user.fleet_id)


@router.post(
    "/{geofence_id}/accept", response_model=GeofencePublic, summary="Accept a proposed geofence (it becomes active)"
)
def accept(geofence_id: Id, session: SessionDep, user: Analyst) -> GeofencePublic:
    return svc.accept_proposal(session, geofence_id, user.fleet_id)


@router.get("/{geofence_id}/crossings", response_model=CrossingLog, summary="Crossing log of a geofence")
def crossings(
    geofence_id: Id, session: SessionDep, user: Reader, limit: Annotated[int, Query(ge=1, le=10000)] = 1000
) -> CrossingLog:
    return svc.crossing_log(session, geofence_id, user.fleet_id, limit)


@router.get(
    "/{geofence_id}/routes/{entry}/{exit}",
    response_model=RouteComparison,
    summary="Per-route comparison of drivers (most typical passes)",
)
def route(
    geofence_id: Id, entry: str, exit: str, session: SessionDep, user: Reader, drivers: Drivers = None
) -> RouteComparison:
    return svc.route_comparison(session, geofence_id, entry, exit, user.fleet_id, parse_ids(drivers, "drivers"))


@router.get(
    "/{geofence_id}/routes/{entry}/{exit}/charts/{name}.png",
    response_class=Response,
    summary="Route charts: states_a, states_b (along distance), traction (Fig 2-28), fuel (Fig 2-29)",
    responses=PNG,
)
def route_chart(
    geofence_id: Id,
    entry: str,
    exit: str,
    name: str,
    session: SessionDep,
    user: Reader,
    drivers: Annotated[str | None, Query()] = None,
) -> Response:
    png = svc.route_chart(session, geofence_id, entry, exit, name, user.fleet_id, parse_ids(drivers, "drivers"))
    return Response(png, media_type="image/png")
