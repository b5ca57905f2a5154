"""Read endpoints for trips and their raw samples, scoped to the caller's fleet."""

from __future__ import annotations

import datetime as dt
import io
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query
from fastapi.responses import Response
from pydantic import BaseModel, Field

from pipelines.signals import SIGNALS
from pipelines.tripdata import RawTrip, write_long_csv
from service.deps import Reader, SessionDep, check_fleet
from service.errors import Unprocessable, echo
from service.models import Trip
from service.params import Id, Offset, Ref, parse_time
from service.trips import repository as repo

router = APIRouter(prefix="/v1/trips", tags=["trips"])


class TripPublic(BaseModel):
    id: int
    code: str = Field(description="YYYY.MM.DD-t, counted per truck per day")
    fleet_id: int
    truck_id: int
    driver_id: int | None
    status: Literal["open", "closed"]
    start_s: float
    end_s: float | None
    start: str = Field(description="start as ISO 8601 UTC")
    first_sample_s: float
    last_sample_s: float
    ignition_on_s: float | None
    ignition_off_s: float | None
    weighbridge_mass_kg: float | None
    n_samples: int
    n_packets: int


def trip_public(t: Trip) -> TripPublic:
    return TripPublic(
        id=t.id,
        code=t.code,
        fleet_id=t.fleet_id,
        truck_id=t.truck_id,
        driver_id=t.driver_id,
        status=t.status,
        start_s=t.start_s,
        end_s=t.end_s,  # type: ignore[arg-type]
        start=dt.datetime.fromtimestamp(t.start_s, dt.UTC).isoformat(),
        first_sample_s=t.first_sample_s,
        last_sample_s=t.last_sample_s,
        ignition_on_s=t.ignition_on_s,
        ignition_off_s=t.ignition_off_s,
        weighbridge_mass_kg=t.weighbridge_mass_kg,
        n_samples=t.n_samples,
        n_packets=t.n_packets,
    )


def get_trip_for(session: Any, user: Any, trip_id: int) -> Trip:
    trip = session.get(Trip, trip_id)
    check_fleet(user, trip.fleet_id if trip else None, f"trip {trip_id}")
    return trip  # type: ignore[no-any-return]


@router.get("", response_model=list[TripPublic], summary="List trips of the caller's fleet")
def list_trips(
    session: SessionDep,
    user: Reader,
    truck: Annotated[Ref | None, Query(description="truck id or registration")] = None,
    driver: Annotated[Ref | None, Query(description="driver id or name")] = None,
    from_: Annotated[str | None, Query(alias="from", description="epoch s or ISO 8601")] = None,
    to: Annotated[str | None, Query(description="epoch s or ISO 8601")] = None,
    status: Annotated[Literal["open", "closed"] | None, Query()] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[Offset, Query()] = 0,
) -> list[TripPublic]:
    truck_id = driver_id = None
    if truck is not None:
        tr = repo.truck_by_ref(session, truck, user.fleet_id, "query parameter 'truck'")
        if tr is None:
            return []
        truck_id = tr.id
    if driver is not None:
        dr = repo.driver_by_ref(session, driver, user.fleet_id, "query parameter 'driver'")
        if dr is None:
            return []
        driver_id = dr.id
    trips = repo.list_trips(
        session,
        fleet_id=user.fleet_id,
        truck_id=truck_id,
        driver_id=driver_id,
        from_s=parse_time(from_, "from"),
        to_s=parse_time(to, "to"),
        status=status,
        limit=limit,
        offset=offset,
    )
    return [trip_public(t) for t in trips]


@router.get("/{trip_id}", response_model=TripPublic, summary="One trip")
def get_trip(trip_id: Id, session: SessionDep, user: Reader) -> TripPublic:
    return trip_public(get_trip_for(session, user, trip_id))


class SignalSamples(BaseModel):
    t: list[float]
    v: list[float]
    unit: str


class SamplesPublic(BaseModel):
    trip_id: int
    signals: dict[str, SignalSamples]


@router.get(
    "/{trip_id}/samples",
    summary="Raw samples of a trip (selected signals and time range)",
    response_model=SamplesPublic,
    responses={
        200: {
            "content": {"text/csv": {"schema": {"type": "string"}}},
            "description": "JSON columns, or long CSV time_s,signal,value",
        }
    },
)
def get_samples(
    trip_id: Id,
    session: SessionDep,
    user: Reader,
    signals: Annotated[str | None, Query(description="comma-separated signal names")] = None,
    from_: Annotated[str | None, Query(alias="from")] = None,
    to: Annotated[str | None, Query()] = None,
    format: Annotated[Literal["json", "csv"], Query()] = "json",
) -> Any:
    trip = get_trip_for(session, user, trip_id)
    names = None
    if signals:
        names = [s.strip() for s in signals.split(",") if s.strip()]
        unknown = [n for n in names if n not in SIGNALS]
        if unknown:
            raise Unprocessable(
                f"query parameter 'signals': unknown signal(s) {', '.join(echo(n) for n in unknown[:10])}",
                details=[{"parameter": "signals", "reason": f"unknown signal {echo(n)}"} for n in unknown[:10]],
            )
    data = repo.read_samples(session, trip.id, names, parse_time(from_, "from"), parse_time(to, "to"))
    if format == "csv":
        buf = io.StringIO()
        write_long_csv(RawTrip(data), buf)
        return Response(
            buf.getvalue(),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="trip-{trip.id}.csv"'},
        )
    return SamplesPublic(
        trip_id=trip.id,
        signals={
            n: SignalSamples(t=s.t_s.tolist(), v=s.values.tolist(), unit=SIGNALS[n].wire_unit) for n, s in data.items()
        },
    )
