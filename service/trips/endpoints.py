"""``/v1/trips``: trips and their raw samples, scoped to the caller's fleet (:mod:`service.trips.service`)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from service.deps import Reader, SessionDep
from service.models import TripStatus
from service.params import Id, Offset, Ref, parse_time
from service.reports import service as report_svc
from service.schemas import also_as
from service.tables import XLSX_MEDIA_TYPE, export
from service.trips import service as svc
from service.trips.schemas import SamplesPublic, TrackPublic, TripPublic, TripRoadsPublic

router = APIRouter(prefix="/v1/trips", tags=["trips"])

From = Annotated[
    str | None,
    Query(
        alias="from",
        description="trips still running at or after: epoch s or ISO 8601 (without an offset: the fleet's local time)",
    ),
]
To = Annotated[
    str | None,
    Query(description="trips starting before: epoch s or ISO 8601 (without an offset: the fleet's local time)"),
]


@router.get(
    "",
    response_model=list[TripPublic],
    summary="List trips of the caller's fleet",
    responses={
        404: {"description": "unknown truck or driver (named in the message)"},
        422: {"description": "a backwards period ('to' before 'from', both named) or a bad value"},
        200: {
            "content": {
                "text/csv": {"schema": {"type": "string"}},
                XLSX_MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}},
            },
            "description": "JSON, or a CSV / XLSX table with one row per trip",
        },
    },
)
def list_trips(
    session: SessionDep,
    user: Reader,
    truck: Annotated[Ref | None, Query(description="truck id or registration")] = None,
    driver: Annotated[Ref | None, Query(description="driver id or name")] = None,
    from_: From = None,
    to: To = None,
    status: Annotated[TripStatus | None, Query()] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[Offset, Query()] = 0,
    format: Annotated[
        Literal["json", "csv", "xlsx"], Query(description="json (default), or csv / xlsx: one row per trip")
    ] = "json",
) -> Any:
    zone = report_svc.caller_zone(session, user)  # as the reports: 2025-03-01 is the fleet's local midnight
    trips = svc.list_trips(
        session,
        user,
        truck=truck,
        driver=driver,
        from_s=parse_time(from_, "from", zone),
        to_s=parse_time(to, "to", zone),
        status=status,
        limit=limit,
        offset=offset,
    )
    if format == "json":
        return trips
    body, media = export([t.model_dump(mode="json") for t in trips], format, "trips")
    return Response(body, media_type=media, headers={"Content-Disposition": f'attachment; filename="trips.{format}"'})


@router.get("/{trip_id}", response_model=TripPublic, summary="One trip")
def get_trip(trip_id: Id, session: SessionDep, user: Reader) -> TripPublic:
    return svc.get_trip(session, user, trip_id)


@router.get(
    "/{trip_id}/samples",
    summary="Raw samples of a trip (selected signals and time range)",
    response_model=SamplesPublic,
    responses=also_as("text/csv", "JSON columns, or long CSV time_s,signal,value"),
)
def get_samples(
    trip_id: Id,
    session: SessionDep,
    user: Reader,
    signals: Annotated[str | None, Query(description="comma-separated signal names")] = None,
    from_: Annotated[
        str | None, Query(alias="from", description="epoch s or ISO 8601 (without an offset: the fleet's local time)")
    ] = None,
    to: Annotated[
        str | None, Query(description="epoch s or ISO 8601 (without an offset: the fleet's local time)")
    ] = None,
    format: Annotated[Literal["json", "csv"], Query()] = "json",
) -> SamplesPublic | Response:
    zone = report_svc.caller_zone(session, user)  # one reading of a naive time across the API
    from_s, to_s = parse_time(from_, "from", zone), parse_time(to, "to", zone)
    if format == "csv":
        return Response(
            svc.trip_samples_csv(session, user, trip_id, signals, from_s, to_s),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="trip-{trip_id}.csv"'},
        )
    return svc.trip_samples(session, user, trip_id, signals, from_s, to_s)


@router.get(
    "/{trip_id}/roads",
    response_model=TripRoadsPublic,
    summary="The roads of the fleet's OSM extract around the trip's track (the trip map's fallback when its "
    "basemap tiles fail to load)",
)
def get_roads(trip_id: Id, request: Request, session: SessionDep, user: Reader) -> TripRoadsPublic:
    return svc.trip_roads(session, user, trip_id, request.app.state.settings.osm_path)


@router.get(
    "/{trip_id}/track",
    response_model=TrackPublic,
    summary="A trip downsampled for display: track, speed (wheel, else GPS) and pedal by LTTB, harsh events, "
    "driver, truck, local times",
)
def get_track(
    trip_id: Id,
    request: Request,
    session: SessionDep,
    user: Reader,
    max_points: Annotated[int, Query(ge=10, le=20000, description="points per series at most")] = 1500,
) -> TrackPublic:
    s = request.app.state.settings
    return svc.trip_track(
        session,
        user,
        trip_id,
        max_points,
        time_zone=None,
        default_time_zone=s.trip_timezone,
        tile_url=s.map_tile_url,
        osm_path=s.osm_path,
        attribution=s.map_tile_attribution,
    )
