"""Per-trip pipeline results: run :func:`pipelines.flows.run_trip` on a stored trip and persist them.

The same function serves the worker (a trip closed), the batch runner (``haulwise pipeline run``)
and reruns; results are replaced wholesale, so rerunning a trip is idempotent. The trip is also
written to its MCAP archive (thesis §2.1.2 trip organisation: ``<fleet>/<truck>/<trip code>``).
"""

from __future__ import annotations

import datetime as dt
import logging
import math
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, delete, select
from sqlalchemy.orm import Session

from pipelines.flows import TripResult as FlowResult
from pipelines.flows import run_trip
from service.admin.service import spec_from_dict
from service.db import session_scope
from service.errors import NotFound
from service.models import Trip, TripResult, Truck
from service.settings import get_settings
from service.trips.repository import load_raw_trip

log = logging.getLogger("haulwise.results")
PIPELINE_VERSION = "2"  # 2: report aggregates gained cruise/high-pedal band keys


def archive_path(archive_dir: str, trip: Trip, registration: str) -> str:
    safe = registration.replace(" ", "_").replace("/", "_")
    return f"{archive_dir.rstrip('/')}/{trip.fleet_id}/{safe}/{trip.code}_{trip.id}.mcap"


def write_trip_archive(raw: Any, uri: str) -> None:
    from pipelines.archive import write_archive

    if "://" not in uri:
        Path(uri).parent.mkdir(parents=True, exist_ok=True)
    write_archive(raw, uri)


def json_clean(x: Any) -> Any:
    """JSON-safe copy: NaN/inf → None (PostgreSQL's json rejects them), numpy scalars → Python."""
    if isinstance(x, dict):
        return {str(k): json_clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, str | bytes):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _aggregates(res: FlowResult) -> dict[str, Any]:
    from pipelines.fleet.report_aggregates import trip_aggregates

    return json_clean(trip_aggregates(res.frame, res.summary))  # type: ignore[no-any-return]


def persist_result(session: Session, trip: Trip, res: FlowResult) -> None:
    """Replace the trip's stored results with ``res`` (in the caller's transaction)."""
    d = res.to_dict()
    session.execute(delete(TripResult).where(TripResult.trip_id == trip.id))
    session.add(
        TripResult(
            trip_id=trip.id,
            fleet_id=trip.fleet_id,
            pipeline_version=PIPELINE_VERSION,
            summary=d["summary"],
            steps=d["steps"],
            state_a=d["state_a"],
            state_b=d["state_b"],
            n_segments=d["segment_count"],
            junctions=d["junctions"],
            aggregates=_aggregates(res),
            computed_at=dt.datetime.now(dt.UTC),
        )
    )


def process_trip(
    engine: Engine, trip_id: int, *, progress: Callable[[float], None] | None = None, archive: bool = True
) -> dict[str, Any]:
    """Run the trip pipeline on stored trip ``trip_id``, archive it, persist the results."""
    settings = get_settings()
    with session_scope(engine) as session:
        trip = session.get(Trip, trip_id)
        if trip is None:
            raise NotFound(f"trip {trip_id} not found")
        truck = session.get(Truck, trip.truck_id)
        assert truck is not None
        spec = spec_from_dict(truck.spec)
        raw = load_raw_trip(session, trip)
        mass = trip.weighbridge_mass_kg
        uri = archive_path(settings.archive_dir, trip, truck.registration)
    if progress:
        progress(0.1)
    res = run_trip(
        raw,
        spec,
        elevation=elevation_source(settings.dem_path),
        weighbridge_mass_kg=mass,
        road_map=road_map(settings.osm_path),
    )
    if progress:
        progress(0.8)
    if archive and raw.n_samples:
        write_trip_archive(raw, uri)
    with session_scope(engine) as session:
        trip = session.get(Trip, trip_id)
        if trip is None:  # deleted meanwhile
            raise NotFound(f"trip {trip_id} not found")
        persist_result(session, trip, res)
        if archive and raw.n_samples:
            trip.archive_uri = uri
        from service.geofences.service import match_trip

        n_crossings = match_trip(session, trip, res.frame, res.summary.get("mass_kg"))
    return {
        "trip_id": trip_id,
        "steps": res.steps,
        "distance_m": res.summary.get("distance_m"),
        "fuel_used_l": res.summary.get("fuel_used_l"),
        "archive": uri if archive else None,
        "crossings": n_crossings,
    }


@lru_cache(maxsize=4)
def elevation_source(dem_path: str | None) -> Any:
    """The configured ground-elevation raster, opened once per process (thesis §2.2.3), or None."""
    if not dem_path:
        return None
    from pipelines.trip.elevation import RasterElevation

    return RasterElevation.open(dem_path)


@lru_cache(maxsize=4)
def road_map(osm_path: str | None) -> Any:
    """The configured OSM road map (map-matched junctions, issue 16), read once per process, or None."""
    if not osm_path:
        return None
    from pipelines.roadmap import load_road_map

    return load_road_map(osm_path)


def get_result(session: Session, trip_id: int) -> TripResult | None:
    return session.scalar(select(TripResult).where(TripResult.trip_id == trip_id))


def result_public(trip: Trip, r: TripResult | None, job_status: str | None) -> dict[str, Any]:
    """The results document of ``GET /v1/trips/{id}/results`` and ``haulwise pipeline show``."""
    if r is None:
        return {
            "trip_id": trip.id,
            "trip_code": trip.code,
            "status": "pending" if job_status else "not_computed",
            "job_status": job_status,
            "message": "the pipeline has not run for this trip yet"
            + (f" (job {job_status})" if job_status else "; run haulwise pipeline run"),
        }
    return {
        "trip_id": trip.id,
        "trip_code": trip.code,
        "status": "done",
        "pipeline_version": r.pipeline_version,
        "computed_at": r.computed_at.isoformat() if r.computed_at else None,
        "summary": r.summary,
        "steps": r.steps,
        "state_a": r.state_a,
        "state_b": r.state_b,
        "segment_count": r.n_segments,
        "junctions": [
            {
                k: j.get(k)
                for k in (
                    "t_s",
                    "lat_deg",
                    "lon_deg",
                    "speed_mps",
                    "kind",
                    "detector",
                    "peak_lat_accel",
                    "min_radius_m",
                )
            }
            for j in r.junctions
        ],
    }
