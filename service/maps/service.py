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
from sqlalchemy import Engine, func, select
from sqlalchemy.orm import Session

from service.db import session_scope
from service.errors import NotFound, Unprocessable
from service.models import Trip, TripStatus, Truck, TruckMap
from service.results.service import json_clean

FIT_MAPS_JOB = "fit_maps"
CHARTS = ("traction_surface", "traction_std", "fuel_surface", "fuel_std", "fuel_timeseries")


def truck_trip_ids(session: Session, truck_id: int, from_s: float | None, to_s: float | None) -> list[int]:
    q = select(Trip.id).where(Trip.truck_id == truck_id, Trip.status == TripStatus.CLOSED)
    if from_s is not None:
        q = q.where(Trip.start_s >= from_s)
    if to_s is not None:
        q = q.where(Trip.start_s < to_s)
    return list(session.scalars(q.order_by(Trip.start_s)))


def trip_frames(
    engine: Engine, trip_ids: list[int], progress: Callable[[float], None] | None = None
) -> tuple[list[pd.DataFrame], Any]:
    """20 Hz frames of the trips (the per-trip pipeline, as the worker runs it) and the truck spec."""
    from pipelines.flows import run_trip
    from service.admin.service import spec_from_dict
    from service.trips.repository import load_raw_trip

    frames, spec = [], None
    for k, tid in enumerate(trip_ids):
        with session_scope(engine) as s:
            trip = s.get(Trip, tid)
            assert trip is not None
            truck = s.get(Truck, trip.truck_id)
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
) -> dict[str, Any]:
    """Fit and store a new map version for the truck; a map without enough data is recorded as such."""
    from pipelines.fleet.fuel_map import fit_fuel_map, fit_power_fuel_map
    from pipelines.fleet.map_validation import validate_fuel
    from pipelines.fleet.selection import MapDataError
    from pipelines.fleet.traction_map import fit_traction_map

    with session_scope(engine) as s:
        truck = s.get(Truck, truck_id)
        if truck is None:
            raise NotFound(f"truck {truck_id} not found")
        fleet_id = truck.fleet_id
        ids = truck_trip_ids(s, truck_id, from_s, to_s)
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
    kw = {"mass_band_kg": mass_band_kg} if mass_band_kg else {}
    try:
        fuel = fit_fuel_map(fit_on, **kw)
    except MapDataError as exc:
        problems["fuel"] = str(exc)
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
        version = (
            int(
                s.scalar(select(func.coalesce(func.max(TruckMap.version), 0)).where(TruckMap.truck_id == truck_id)) or 0
            )
            + 1
        )
        starts = s.execute(select(func.min(Trip.start_s), func.max(Trip.last_sample_s)).where(Trip.id.in_(ids))).one()
        row = TruckMap(
            fleet_id=fleet_id,
            truck_id=truck_id,
            version=version,
            window_from_s=starts[0],
            window_to_s=starts[1],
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


def map_public(m: TruckMap, brief: bool = False) -> dict[str, Any]:
    def strip(d: dict[str, Any] | None) -> dict[str, Any] | None:
        if d is None or not brief:
            return d
        return {k: v for k, v in d.items() if k not in ("bins", "bootstrap")}

    out = {
        "truck_id": m.truck_id,
        "version": m.version,
        "status": m.status,
        "problems": m.problems,
        "window_from_s": m.window_from_s,
        "window_to_s": m.window_to_s,
        "n_trips": len(m.trip_ids or []),
        "created_at": m.created_at.isoformat() if m.created_at else None,
        "traction": strip(m.traction),
        "fuel": strip(m.fuel),
        "power_fuel": strip(m.power_fuel),
        "validation": (m.validation or {}).get("summary") if brief else m.validation,
        "charts": [f"/v1/trucks/{m.truck_id}/maps/{m.version}/charts/{c}.png" for c in CHARTS],
    }
    return out


def _truck(session: Session, truck_id: int, fleet_id: int | None) -> Truck:
    t = session.get(Truck, truck_id)
    if t is None or (fleet_id is not None and t.fleet_id != fleet_id):
        raise NotFound(f"truck {truck_id} not found")
    return t


def list_maps(session: Session, truck_id: int, fleet_id: int | None) -> dict[str, Any]:
    _truck(session, truck_id, fleet_id)
    rows = session.scalars(select(TruckMap).where(TruckMap.truck_id == truck_id).order_by(TruckMap.version.desc()))
    versions = [map_public(m, brief=True) for m in rows]
    return {
        "truck_id": truck_id,
        "latest": versions[0] if versions else None,
        "versions": [
            {k: v[k] for k in ("version", "status", "created_at", "n_trips", "window_from_s", "window_to_s")}
            for v in versions
        ],
        "reason": None if versions else "no maps fitted yet: run `haulwise fit maps --truck …` or POST a refit",
    }


def get_map(session: Session, truck_id: int, version: int, fleet_id: int | None) -> TruckMap:
    _truck(session, truck_id, fleet_id)
    m = session.scalar(select(TruckMap).where(TruckMap.truck_id == truck_id, TruckMap.version == version))
    if m is None:
        raise NotFound(f"map version {version} of truck {truck_id} not found")
    return m


def latest_map(session: Session, truck_id: int) -> TruckMap | None:
    return session.scalars(
        select(TruckMap).where(TruckMap.truck_id == truck_id).order_by(TruckMap.version.desc())
    ).first()


def chart_png(engine: Engine, m: TruckMap, name: str) -> bytes:
    """One of :data:`CHARTS` for map version ``m``."""
    from pipelines.fleet import map_charts
    from pipelines.fleet.fuel_map import FuelMap, PowerFuelMap
    from pipelines.fleet.map_validation import predict_fuel_rate
    from pipelines.fleet.traction_map import TractionMap
    from service.admin.service import spec_from_dict

    if name not in CHARTS:
        raise NotFound(f"chart {name!r} not found; charts: {', '.join(CHARTS)}")
    with session_scope(engine) as s:
        truck = s.get(Truck, m.truck_id)
        spec = spec_from_dict(truck.spec if truck else None)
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
) -> dict[str, Any]:
    from service import jobs

    t = _truck(session, truck_id, fleet_id)
    job = jobs.enqueue(
        session,
        FIT_MAPS_JOB,
        {"truck_id": t.id, "from_s": from_s, "to_s": to_s},
        fleet_id=t.fleet_id,
        dedupe_key=f"fit_maps:truck:{t.id}",
    )
    return {
        "job_id": job.id,
        "status": job.status,
        "truck_id": t.id,
        "submitted_at": dt.datetime.now(dt.UTC).isoformat(),
    }
