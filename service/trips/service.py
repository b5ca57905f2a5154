"""Trip read use cases: list and show trips, read a trip's raw samples (JSON columns or long CSV).

Every read is scoped to the caller's fleet; another fleet's trip is 404 (:func:`service.deps.check_fleet`).
Trip opening, closing and attribution is :mod:`service.trips.lifecycle` (ingest calls it).
"""

from __future__ import annotations

import datetime as dt
import io
from pathlib import Path
from typing import Any, Literal
from zoneinfo import ZoneInfo

import numpy as np
from sqlalchemy.orm import Session

from pipelines.fleet.report_aggregates import HARSH_ACCEL_MPS2, HARSH_BRAKE_MPS2
from pipelines.signals import SIGNALS
from pipelines.trip.track import harsh_events, lttb, lttb_track
from pipelines.tripdata import RawTrip, SignalSeries, write_long_csv
from service.admin import repository as admin_repo
from service.deps import User, check_fleet
from service.errors import NotFound, Unprocessable, echo
from service.models import Trip, TripStatus
from service.params import check_period
from service.roadmaps.service import road_map_path
from service.trips import repository as repo
from service.trips.schemas import (
    MapSettings,
    RoadLine,
    SamplesPublic,
    SignalSamples,
    TrackEvent,
    TrackPoints,
    TrackPublic,
    TrackSeries,
    TripPublic,
    TripRoadsPublic,
)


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


#: harsh events on the trip page use the reports' thresholds (pipelines/fleet/report_aggregates.py)
HARSH_MIN_DURATION_S = 0.5
TRACK_SIGNALS = ("latitude", "longitude", "wheel_speed", "gps_speed", "accel_pedal")


def _r(x: np.ndarray, digits: int) -> list[float]:
    return [float(v) for v in np.round(np.asarray(x, float), digits)]


def _fallback_roads(osm_path: str | None, lat: np.ndarray, lon: np.ndarray) -> list[dict[str, Any]]:
    """The OSM extract's roads around the track (the map without tiles); none without an extract or when it
    cannot be read (the track still draws)."""
    if not osm_path:
        return []
    from pipelines.roadmap import load_road_map  # cached per process
    from pipelines.trip.track import roads_near

    try:
        rm = load_road_map(osm_path)
    except Exception:  # noqa: BLE001 - an unreadable extract only loses the background roads
        return []
    return roads_near(rm, lat, lon)


def trip_roads(session: Session, user: User, trip_id: int, osm_path: str | None = None) -> TripRoadsPublic:
    """The roads of the fleet's OSM extract (else the deployment's ``osm_path``) around the trip's GPS track,
    as the trip map's fallback when its tiles fail to load."""
    trip = authorised_trip(session, user, trip_id)
    data = repo.read_samples(session, trip.id, ["latitude", "longitude"])
    lat_s, lon_s = data.get("latitude"), data.get("longitude")
    path = road_map_path(session, trip.fleet_id, osm_path)
    if lat_s is None or lon_s is None or not len(lat_s) or not len(lon_s):
        return TripRoadsPublic(trip_id=trip.id, road_map=Path(path).name if path else None, roads=[])
    lon = np.interp(lat_s.t_s, lon_s.t_s, lon_s.values) if len(lon_s) != len(lat_s) else lon_s.values
    roads = _fallback_roads(path, lat_s.values, lon)
    return TripRoadsPublic(
        trip_id=trip.id, road_map=Path(path).name if path else None, roads=[RoadLine(**r) for r in roads]
    )


def trip_track(
    session: Session,
    user: User,
    trip_id: int,
    max_points: int,
    *,
    time_zone: str | None = "UTC",
    tile_url: str | None = None,
    attribution: str | None = None,
    default_time_zone: str = "UTC",
    osm_path: str | None = None,
) -> TrackPublic:
    """The trip downsampled for display: at most ``max_points`` track points (LTTB in the metric plane) and as
    many speed and pedal samples (LTTB on the series), harsh events from the full-rate speed, located on the
    GPS track; speed from wheel speed where logged, else GPS speed (a GPS-only trip has a speed)."""
    trip = authorised_trip(session, user, trip_id)
    data = repo.read_samples(session, trip.id, list(TRACK_SIGNALS))
    n_raw = {k: len(v) for k, v in data.items()}
    lat_s, lon_s = data.get("latitude"), data.get("longitude")
    if lat_s is not None and lon_s is not None and len(lat_s) and len(lon_s):
        # latitude and longitude are logged together; align on the latitude timestamps
        t_gps = lat_s.t_s
        lat = lat_s.values
        lon = np.interp(t_gps, lon_s.t_s, lon_s.values) if len(lon_s) != len(lat_s) else lon_s.values
    else:
        t_gps = lat = lon = np.empty(0)
    ti = lttb_track(lat, lon, max_points)
    track = TrackPoints(t=_r(t_gps[ti], 2), lat=_r(lat[ti], 6), lon=_r(lon[ti], 6))

    ws, gs = data.get("wheel_speed"), data.get("gps_speed")
    source: Literal["wheel_speed", "gps_speed"] | None
    if ws is not None and len(ws) and np.isfinite(ws.values).any():
        # the wire unit of wheel_speed is km/h, of gps_speed m/s (pipelines/signals.py)
        source, sp_t, sp_kmh = "wheel_speed", ws.t_s, ws.values
        scale = repo.wheel_speed_scale(session, trip.id) or 1.0  # the reports' calibrated threshold
    elif gs is not None and len(gs) and np.isfinite(gs.values).any():
        source, sp_t, sp_kmh, scale = "gps_speed", gs.t_s, gs.values * 3.6, 1.0
    else:
        source, sp_t, sp_kmh, scale = None, np.empty(0), np.empty(0), 1.0
    si = lttb(sp_t, sp_kmh, max_points)
    pedal = None
    pd = data.get("accel_pedal")
    if pd is not None and len(pd) and np.isfinite(pd.values).any():
        pi = lttb(pd.t_s, pd.values, max_points)
        pedal = TrackSeries(t=_r(pd.t_s[pi], 2), v=_r(pd.values[pi], 1))

    events = []
    for ev in harsh_events(sp_t, sp_kmh / 3.6, HARSH_ACCEL_MPS2, HARSH_BRAKE_MPS2, HARSH_MIN_DURATION_S, scale):
        has_gps = t_gps.size > 0 and t_gps[0] <= ev.t_peak_s <= t_gps[-1]
        events.append(
            TrackEvent(
                kind="harsh_accel" if ev.kind == "harsh_accel" else "harsh_brake",
                t_s=round(ev.t_peak_s, 2),
                duration_s=round(ev.t_end_s - ev.t_start_s, 2),
                peak_mps2=round(ev.peak_mps2, 2),
                lat_deg=round(float(np.interp(ev.t_peak_s, t_gps, lat)), 6) if has_gps else None,
                lon_deg=round(float(np.interp(ev.t_peak_s, t_gps, lon)), 6) if has_gps else None,
            )
        )
    if time_zone is None:  # the fleet's own time zone, else the setting
        time_zone = admin_repo.fleet_time_zone(session, trip.fleet_id, default_time_zone)
    zone = ZoneInfo(time_zone)
    driver = admin_repo.driver_by_ref(session, trip.driver_id, trip.fleet_id) if trip.driver_id is not None else None
    truck = admin_repo.get_truck(session, trip.truck_id)
    return TrackPublic(
        trip_id=trip.id,
        code=trip.code,
        driver_id=trip.driver_id,
        driver=driver.name if driver is not None else None,
        truck_id=trip.truck_id,
        truck=truck.registration if truck is not None else str(trip.truck_id),
        time_zone=time_zone,
        start_local=dt.datetime.fromtimestamp(trip.first_sample_s, zone).isoformat(timespec="seconds"),
        end_local=dt.datetime.fromtimestamp(trip.last_sample_s, zone).isoformat(timespec="seconds"),
        duration_s=round(trip.last_sample_s - trip.first_sample_s, 2),
        max_points=max_points,
        n_raw=n_raw,
        track=track,
        speed_source=source,
        speed_kmh=TrackSeries(t=_r(sp_t[si], 2), v=_r(sp_kmh[si], 1)),
        accel_pedal_pct=pedal,
        harsh_events=events,
        harsh_thresholds={
            "accel_mps2": HARSH_ACCEL_MPS2,
            "brake_mps2": HARSH_BRAKE_MPS2,
            "min_duration_s": HARSH_MIN_DURATION_S,
        },
        map=MapSettings(
            tile_url=tile_url or None,
            attribution=attribution if tile_url else None,
            roads=[RoadLine(**r) for r in _fallback_roads(road_map_path(session, trip.fleet_id, osm_path), lat, lon)]
            if not tile_url
            else [],
        ),
    )
