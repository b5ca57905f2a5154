"""Truck maps (issue 5): fit the traction-force and fuel-rate maps of a truck's trips, version them,
validate them (thesis §2.2.8) and draw their charts (Figs 2-13, 2-14, 2-20).

Fitting re-runs the trip pipeline on the truck's stored trips to get their 20 Hz frames (the frames
are not persisted: they are cheap to recompute and would dominate storage). Trips are split for
validation: every fourth trip is held out and the maps are validated on those, so the reported
errors are out-of-sample (the thesis validated on its fitting data).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from typing import Any

import pandas as pd
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from pipelines.jsonsafe import json_clean
from service import jobs
from service.admin import repository as admin_repo
from service.admin.service import spec_from_dict
from service.db import session_scope
from service.errors import NotFound, Unprocessable
from service.maps import repository as repo
from service.maps.schemas import MapList, MapPublic, MapVersion, RefitAccepted
from service.models import JobStatus, Truck, TruckMap
from service.params import check_period
from service.trips.repository import get_trip, load_raw_trip

FIT_MAPS_JOB = "fit_maps"
CHARTS = ("traction_surface", "traction_std", "fuel_surface", "fuel_std", "fuel_timeseries")


def trip_frames(
    engine: Engine, trip_ids: list[int], progress: Callable[[float], None] | None = None
) -> tuple[list[pd.DataFrame], Any]:
    """20 Hz frames of the trips (the per-trip pipeline, as the worker runs it) and the truck spec."""
    from pipelines.flows import run_trip

    frames, spec = [], None
    for k, tid in enumerate(trip_ids):
        with session_scope(engine) as s:
            trip = get_trip(s, tid)
            assert trip is not None
            truck = admin_repo.get_truck(s, trip.truck_id)
            spec = spec_from_dict(truck.spec if truck else None)
            raw = load_raw_trip(s, trip)
            mass = trip.weighbridge_mass_kg
        frames.append(run_trip(raw, spec, weighbridge_mass_kg=mass).frame)
        if progress:
            progress(0.8 * (k + 1) / len(trip_ids))
    return frames, spec


def fit_truck_maps(
    engine: Engine,
    truck_id: int,
    *,
    from_s: float | None = None,
    to_s: float | None = None,
    mass_band_kg: tuple[float, float] | None = None,
    progress: Callable[[float], None] | None = None,
) -> MapPublic:
    """Fit and store a new map version for the truck; a map without enough data is recorded as such
    (the ``fit_maps`` job and ``haulwise fit maps``). Without ``mass_band_kg`` the fuel map uses the busiest
    200 kg gross-mass band of the truck's own samples (:func:`pipelines.fleet.selection.busiest_mass_band`);
    the band used is in the fuel map (``mass_band_kg``) or in its problem."""
    from pipelines.fleet.fuel_map import fit_fuel_map, fit_power_fuel_map
    from pipelines.fleet.map_validation import validate_fuel
    from pipelines.fleet.selection import MapDataError, busiest_mass_band
    from pipelines.fleet.traction_map import fit_traction_map

    check_period(from_s, to_s)
    with session_scope(engine) as s:
        truck = admin_repo.get_truck(s, truck_id)
        if truck is None:
            raise NotFound(f"truck {truck_id} not found")
        fleet_id = truck.fleet_id
        ids = repo.truck_trip_ids(s, truck_id, from_s, to_s)
    if not ids:
        raise Unprocessable(f"truck {truck_id}: insufficient data: no closed trips in the window")
    frames, _spec = trip_frames(engine, ids, progress)
    held_out = [f for k, f in enumerate(frames) if k % 4 == 3] if len(frames) >= 4 else frames
    fit_on = [f for k, f in enumerate(frames) if k % 4 != 3] if len(frames) >= 4 else frames
    problems: dict[str, str] = {}
    traction = fuel = power = validation = None
    try:
        traction = fit_traction_map(fit_on)
    except MapDataError as exc:
        problems["traction"] = str(exc)
    band_note = "given"
    if mass_band_kg is None:  # issue 18: the busiest band of the truck's own data, not the thesis' fixed one
        mass_band_kg, band_note = busiest_mass_band(fit_on), "the busiest 200 kg band of the truck's data"
    try:
        if mass_band_kg is None:
            raise MapDataError("no sample has a valid mass estimate: no fuel-map mass band (give one)")
        fuel = fit_fuel_map(fit_on, mass_band_kg=mass_band_kg)
    except MapDataError as exc:
        band = (
            "" if mass_band_kg is None else f" (mass band {mass_band_kg[0]:.0f}–{mass_band_kg[1]:.0f} kg, {band_note})"
        )
        problems["fuel"] = f"{exc}{band}"
    try:
        import numpy as np  # the trip bootstrap is the what-if's fuel-map uncertainty (issue 19)

        power = fit_power_fuel_map(fit_on, bootstrap=50, rng=np.random.default_rng([truck_id, len(ids)]))
    except MapDataError as exc:
        problems["power_fuel"] = str(exc)
    if traction is not None and fuel is not None:
        try:
            validation = validate_fuel(held_out, fuel, traction, power).to_dict()
            validation["held_out_trips"] = [ids[k] for k in range(len(ids)) if len(ids) < 4 or k % 4 == 3]
        except MapDataError as exc:
            problems["validation"] = str(exc)
    status = "ok" if not problems else ("partial" if traction or fuel or power else "insufficient_data")
    with session_scope(engine) as s:
        window = repo.trips_window(s, ids)
        row = TruckMap(
            fleet_id=fleet_id,
            truck_id=truck_id,
            version=repo.next_version(s, truck_id),
            window_from_s=window[0],
            window_to_s=window[1],
            trip_ids=ids,
            status=status,
            traction=json_clean(traction.to_dict()) if traction else None,
            fuel=json_clean(fuel.to_dict()) if fuel else None,
            power_fuel=json_clean(power.to_dict()) if power else None,
            validation=json_clean(validation) if validation else None,
            problems=problems,
        )
        s.add(row)
        s.flush()
        out = map_public(row, brief=True)
    if progress:
        progress(1.0)
    return out


def map_public(m: TruckMap, brief: bool = False) -> MapPublic:
    def strip(d: dict[str, Any] | None) -> dict[str, Any] | None:
        if d is None or not brief:
            return d
        return {k: v for k, v in d.items() if k not in ("bins", "bootstrap")}

    return MapPublic(
        truck_id=m.truck_id,
        version=m.version,
        status=m.status,  # type: ignore[arg-type]  # a MapStatus value, validated by pydantic
        problems=m.problems,
        window_from_s=m.window_from_s,
        window_to_s=m.window_to_s,
        n_trips=len(m.trip_ids or []),
        created_at=m.created_at.isoformat() if m.created_at else None,
        traction=strip(m.traction),
        fuel=strip(m.fuel),
        power_fuel=strip(m.power_fuel),
        validation=(m.validation or {}).get("summary") if brief else m.validation,
        charts=[f"/v1/trucks/{m.truck_id}/maps/{m.version}/charts/{c}.png" for c in CHARTS],
    )


def _truck(session: Session, truck_id: int, fleet_id: int | None) -> Truck:
    t = admin_repo.get_truck(session, truck_id)
    if t is None or (fleet_id is not None and t.fleet_id != fleet_id):
        raise NotFound(f"truck {truck_id} not found")
    return t


def list_maps(session: Session, truck_id: int, fleet_id: int | None) -> MapList:
    """The truck's latest map and its version history."""
    _truck(session, truck_id, fleet_id)
    versions = [map_public(m, brief=True) for m in repo.truck_maps(session, truck_id)]
    return MapList(
        truck_id=truck_id,
        latest=versions[0] if versions else None,
        versions=[MapVersion.model_validate(v.model_dump()) for v in versions],
        reason=None if versions else "no maps fitted yet: run `haulwise fit maps --truck …` or POST a refit",
    )


def get_map(session: Session, truck_id: int, version: int, fleet_id: int | None) -> TruckMap:
    _truck(session, truck_id, fleet_id)
    m = repo.get_map(session, truck_id, version)
    if m is None:
        raise NotFound(f"map version {version} of truck {truck_id} not found")
    return m


def show_map(session: Session, truck_id: int, version: int, fleet_id: int | None) -> MapPublic:
    """One map version in full: coefficients, lag, r², bins, validation."""
    return map_public(get_map(session, truck_id, version, fleet_id))


def latest_map(session: Session, truck_id: int) -> TruckMap | None:
    return repo.latest_map(session, truck_id)


def chart_png(engine: Engine, truck_id: int, version: int, name: str, fleet_id: int | None) -> bytes:
    """One of :data:`CHARTS` for map ``version`` of the truck (charts of the held-out trips re-run their pipeline)."""
    from pipelines.fleet import map_charts
    from pipelines.fleet.fuel_map import FuelMap, PowerFuelMap
    from pipelines.fleet.map_validation import predict_fuel_rate
    from pipelines.fleet.traction_map import TractionMap

    with session_scope(engine, write=False) as s:
        m = get_map(s, truck_id, version, fleet_id)
        truck = admin_repo.get_truck(s, m.truck_id)
        spec = spec_from_dict(truck.spec if truck else None)
    if name not in CHARTS:
        raise NotFound(f"chart {name!r} not found; charts: {', '.join(CHARTS)}")
    if name.startswith("traction"):
        if not m.traction:
            raise Unprocessable(f"map version {m.version} has no traction map: {m.problems.get('traction')}")
        tm = TractionMap.from_dict(m.traction)
        return (
            map_charts.surface_chart_png(tm, truck=spec)
            if name == "traction_surface"
            else map_charts.bin_std_chart_png(tm)
        )
    if not m.fuel:
        raise Unprocessable(f"map version {m.version} has no fuel map: {m.problems.get('fuel')}")
    fm = FuelMap.from_dict(m.fuel)
    if name == "fuel_surface":
        return map_charts.surface_chart_png(fm, truck=None, steady=True)
    if name == "fuel_std":
        return map_charts.bin_std_chart_png(fm, steady=True)
    if not m.traction:
        raise Unprocessable(f"map version {m.version} has no traction map to predict fuel under cruise control")
    held = (m.validation or {}).get("held_out_trips") or m.trip_ids[-1:]
    frames, _ = trip_frames(engine, [int(held[0])])
    pm = PowerFuelMap.from_dict(m.power_fuel) if m.power_fuel else None
    pred = predict_fuel_rate(frames[0], fm, TractionMap.from_dict(m.traction), pm)
    return map_charts.fuel_timeseries_chart_png(pred)


def submit_refit(
    session: Session, truck_id: int, fleet_id: int | None, from_s: float | None, to_s: float | None
) -> RefitAccepted:
    """Queue a refit of the truck's maps over trips starting in ``[from_s, to_s)`` (one pending per truck)."""
    check_period(from_s, to_s)
    t = _truck(session, truck_id, fleet_id)
    job = jobs.enqueue(
        session,
        FIT_MAPS_JOB,
        {"truck_id": t.id, "from_s": from_s, "to_s": to_s},
        fleet_id=t.fleet_id,
        dedupe_key=f"fit_maps:truck:{t.id}",
    )
    session.commit()
    return RefitAccepted(
        job_id=job.id, status=JobStatus(job.status), truck_id=t.id, submitted_at=dt.datetime.now(dt.UTC).isoformat()
    )
