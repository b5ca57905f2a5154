"""Geofences, crossings, per-route comparison and the Table 2-7 summary (issue 6)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Query
from fastapi.responses import Response

from service.deps import Analyst, Reader, SessionDep, caller_fleet
from service.geofences import service as svc
from service.params import Id, JsonObject, parse_ids

router = APIRouter(prefix="/v1/geofences", tags=["geofences"])

GEOJSON_DOC = (
    'A GeoJSON FeatureCollection: one Polygon feature with `properties.role = "border"` (and `id`, '
    '`name`), optionally one Polygon with role `"core"` (the roundabout ring), and Point features '
    'with role `"entry"` or `"exit"` and a `name`. WGS84 (lon, lat).'
)


def _drivers(drivers: str | None) -> list[int] | None:
    return parse_ids(drivers, "drivers")


@router.get("", summary="List the fleet's geofences (active and proposed)")
def list_geofences(
    session: SessionDep, user: Reader, status: Annotated[Literal["active", "proposed"] | None, Query()] = None
) -> list[dict[str, Any]]:
    return svc.list_geofences(session, user.fleet_id, status)


@router.post("", status_code=201, summary="Create a geofence from GeoJSON", description=GEOJSON_DOC)
def create_geofence(
    session: SessionDep,
    user: Analyst,
    body: Annotated[JsonObject, Body()],
    fleet: Annotated[Id | None, Query(description="fleet id (global admins only)")] = None,
) -> dict[str, Any]:
    fleet_id = caller_fleet(session, user, fleet)
    out = svc.create_geofence(session, fleet_id, body)
    session.commit()
    return out


@router.get(
    "/summary",
    summary="Multi-roundabout table (thesis Table 2-7) with pass counts and intervals",
    responses={
        200: {
            "content": {"text/csv": {"schema": {"type": "string"}}},
            "description": "JSON rows, or CSV with format=csv",
        }
    },
)
def summary(
    session: SessionDep,
    user: Reader,
    drivers: Annotated[str | None, Query(description="comma-separated driver ids")] = None,
    min_passes: Annotated[int, Query(ge=1)] = 1,
    format: Annotated[Literal["json", "csv"], Query()] = "json",
) -> Any:
    df = svc.summary_table(session, user.fleet_id, _drivers(drivers), min_passes)
    if format == "csv":
        return Response(svc.summary_csv(df), media_type="text/csv")
    from service.results.service import json_clean

    return {
        "rows": json_clean(df.to_dict(orient="records")),
        "reason": None if len(df) else "no complete crossings of active geofences yet",
    }


@router.get(
    "/summary/chart.png",
    summary="Table 2-7 as a chart",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
def summary_chart(
    session: SessionDep,
    user: Reader,
    drivers: Annotated[str | None, Query(description="comma-separated driver ids")] = None,
    min_passes: Annotated[int, Query(ge=1)] = 1,
) -> Response:
    df = svc.summary_table(session, user.fleet_id, _drivers(drivers), min_passes)
    return Response(svc.summary_chart(df), media_type="image/png")


@router.get("/{geofence_id}", summary="A geofence")
def get_geofence(geofence_id: Id, session: SessionDep, user: Reader) -> dict[str, Any]:
    return svc.geofence_public(svc.get_geofence(session, geofence_id, user.fleet_id))


@router.post("/{geofence_id}/accept", summary="Accept a proposed geofence (it becomes active)")
def accept(geofence_id: Id, session: SessionDep, user: Analyst) -> dict[str, Any]:
    out = svc.accept_proposal(session, geofence_id, user.fleet_id)
    session.commit()
    return out


@router.get("/{geofence_id}/crossings", summary="Crossing log of a geofence")
def crossings(
    geofence_id: Id, session: SessionDep, user: Reader, limit: Annotated[int, Query(ge=1, le=10000)] = 1000
) -> dict[str, Any]:
    return svc.crossing_log(session, geofence_id, user.fleet_id, limit)


@router.get("/{geofence_id}/routes/{entry}/{exit}", summary="Per-route comparison of drivers (most typical passes)")
def route(
    geofence_id: Id,
    entry: str,
    exit: str,
    session: SessionDep,
    user: Reader,
    drivers: Annotated[str | None, Query(description="comma-separated driver ids")] = None,
) -> dict[str, Any]:
    return svc.route_comparison(session, geofence_id, entry, exit, user.fleet_id, _drivers(drivers))


@router.get(
    "/{geofence_id}/routes/{entry}/{exit}/charts/{name}.png",
    response_class=Response,
    summary="Route charts: states_a, states_b (along distance), traction (Fig 2-28), fuel (Fig 2-29)",
    responses={200: {"content": {"image/png": {}}}},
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
    png = svc.route_chart(session, geofence_id, entry, exit, name, user.fleet_id, _drivers(drivers))
    return Response(png, media_type="image/png")
