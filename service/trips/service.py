"""Trip read use cases: list and show trips, read a trip's raw samples (JSON columns or long CSV).

Every read is scoped to the caller's fleet; another fleet's trip is 404 (:func:`service.deps.check_fleet`).
Trip opening, closing and attribution is :mod:`service.trips.lifecycle` (ingest calls it).
"""

from __future__ import annotations

import datetime as dt
import io

from sqlalchemy.orm import Session

from pipelines.signals import SIGNALS
from pipelines.tripdata import RawTrip, SignalSeries, write_long_csv
from service.admin import repository as admin_repo
from service.deps import User, check_fleet
from service.errors import NotFound, Unprocessable, echo
from service.models import Trip, TripStatus
from service.params import check_period
from service.trips import repository as repo
from service.trips.schemas import SamplesPublic, SignalSamples, TripPublic


def trip_public(t: Trip) -> TripPublic:
    return TripPublic(
        id=t.id,
        code=t.code,
        fleet_id=t.fleet_id,
        truck_id=t.truck_id,
        driver_id=t.driver_id,
        status=TripStatus(t.status),
        start_s=t.start_s,
        end_s=t.end_s,
        start=dt.datetime.fromtimestamp(t.start_s, dt.UTC).isoformat(),
        first_sample_s=t.first_sample_s,
        last_sample_s=t.last_sample_s,
        ignition_on_s=t.ignition_on_s,
        ignition_off_s=t.ignition_off_s,
        weighbridge_mass_kg=t.weighbridge_mass_kg,
        n_samples=t.n_samples,
        n_packets=t.n_packets,
    )


def authorised_trip(session: Session, user: User, trip_id: int) -> Trip:
    """Trip ``trip_id`` if the caller may see it, else 404 (also for another fleet's trip)."""
    trip = repo.get_trip(session, trip_id)
    check_fleet(user, trip.fleet_id if trip else None, f"trip {trip_id}")
    assert trip is not None
    return trip


def list_trips(
    session: Session,
    user: User,
    *,
    truck: str | None = None,
    driver: str | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
    status: TripStatus | None = None,
    limit: int = 100,
    offset: int = 0,
) -> list[TripPublic]:
    """Trips of the caller's fleet, filtered by truck (id or registration), driver (id or name), the
    period ``[from_s, to_s)`` they overlap and status, in start order. An unknown truck or driver (or one
    of another fleet) is a 404 naming it; a backwards period a 422 naming both bounds (issue 18)."""
    check_period(from_s, to_s)
    truck_id = driver_id = None
    if truck is not None:
        tr = admin_repo.truck_by_ref(session, truck, user.fleet_id, "query parameter 'truck'")
        if tr is None:
            raise NotFound(f"query parameter 'truck': truck {truck!r} not found")
        truck_id = tr.id
    if driver is not None:
        dr = admin_repo.driver_by_ref(session, driver, user.fleet_id, "query parameter 'driver'")
        if dr is None:
            raise NotFound(f"query parameter 'driver': driver {driver!r} not found")
        driver_id = dr.id
    trips = repo.list_trips(
        session,
        fleet_id=user.fleet_id,
        truck_id=truck_id,
        driver_id=driver_id,
        from_s=from_s,
        to_s=to_s,
        status=status,
        limit=limit,
        offset=offset,
    )
    return [trip_public(t) for t in trips]


def get_trip(session: Session, user: User, trip_id: int) -> TripPublic:
    return trip_public(authorised_trip(session, user, trip_id))


def _signal_names(signals: str | None) -> list[str] | None:
    if not signals:
        return None
    names = [s.strip() for s in signals.split(",") if s.strip()]
    unknown = [n for n in names if n not in SIGNALS]
    if unknown:
        raise Unprocessable(
            f"query parameter 'signals': unknown signal(s) {', '.join(echo(n) for n in unknown[:10])}",
            details=[{"parameter": "signals", "reason": f"unknown signal {echo(n)}"} for n in unknown[:10]],
        )
    return names


def _samples(
    session: Session, user: User, trip_id: int, signals: str | None, from_s: float | None, to_s: float | None
) -> tuple[Trip, dict[str, SignalSeries]]:
    trip = authorised_trip(session, user, trip_id)
    check_period(from_s, to_s, allow_equal=True)
    return trip, repo.read_samples(session, trip.id, _signal_names(signals), from_s, to_s)


def trip_samples(
    session: Session,
    user: User,
    trip_id: int,
    signals: str | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
) -> SamplesPublic:
    """Raw samples of ``signals`` (comma-separated; default all) with ``from_s <= t <= to_s``, per signal."""
    trip, data = _samples(session, user, trip_id, signals, from_s, to_s)
    return SamplesPublic(
        trip_id=trip.id,
        signals={
            n: SignalSamples(t=s.t_s.tolist(), v=s.values.tolist(), unit=SIGNALS[n].wire_unit) for n, s in data.items()
        },
    )


def trip_samples_csv(
    session: Session,
    user: User,
    trip_id: int,
    signals: str | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
) -> str:
    """The same samples as long CSV ``time_s,signal,value`` (the replay format)."""
    _trip, data = _samples(session, user, trip_id, signals, from_s, to_s)
    buf = io.StringIO()
    write_long_csv(RawTrip(data), buf)
    return buf.getvalue()
