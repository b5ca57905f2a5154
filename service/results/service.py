"""Per-trip pipeline results: run :func:`pipelines.flows.run_trip` on stored trips and persist them.

:func:`process_trip` serves the worker (a trip closed), the batch runner (``haulwise pipeline run``,
:func:`run_database_batch`) and reruns; results are replaced wholesale, so rerunning a trip is
idempotent. The trip is also written to its MCAP archive (thesis §2.1.2 trip organisation:
``<fleet>/<truck>/<trip code>``) and matched against the fleet's geofences. :func:`run_archive_batch`
runs the same pipeline over a folder of archives (no database). Reads: :func:`trip_results` (HTTP) and
:func:`show_trip_results` (CLI) give the same document.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from pipelines.flows import TripResult as FlowResult
from pipelines.flows import run_trip
from pipelines.jsonsafe import json_clean
from pipelines.truck import TruckSpec
from service.admin import repository as admin_repo
from service.admin.service import spec_from_dict
from service.db import session_scope
from service.deps import User
from service.errors import NotFound, Unprocessable
from service.geofences.service import match_trip
from service.models import Trip, TripResult
from service.params import is_ascii_digits, parse_id
from service.reports import rollup as report_rollup
from service.reports.schemas import Figure
from service.results import repository as repo
from service.results.schemas import JunctionEvent, StateShare, TripResultsPublic
from service.roadmaps.service import road_map_path
from service.settings import get_settings
from service.trips.repository import get_trip, load_raw_trip
from service.trips.service import authorised_trip

log = logging.getLogger("haulwise.results")
#: 2: cruise/high-pedal band keys; 3: signal coverage, PTO/working time, assumed mass; 4: harsh events on the
#: GPS-calibrated wheel speed (summary.wheel_speed_scale)
PIPELINE_VERSION = "4"
JUNCTION_FIELDS = tuple(JunctionEvent.model_fields)


def archive_path(archive_dir: str, trip: Trip, registration: str) -> str:
    safe = registration.replace(" ", "_").replace("/", "_")
    return f"{archive_dir.rstrip('/')}/{trip.fleet_id}/{safe}/{trip.code}_{trip.id}.mcap"


def write_trip_archive(raw: Any, uri: str) -> None:
    from pipelines.archive import write_archive

    if "://" not in uri:
        Path(uri).parent.mkdir(parents=True, exist_ok=True)
    write_archive(raw, uri)


def _aggregates(res: FlowResult) -> dict[str, Any]:
    from pipelines.fleet.report_aggregates import trip_aggregates

    out: dict[str, Any] = json_clean(trip_aggregates(res.frame, res.summary))
    return out


def persist_result(session: Session, trip: Trip, res: FlowResult) -> None:
    """Replace the trip's stored results with ``res`` and refresh the trip's driver-day in the report rollup
    (in the caller's transaction)."""
    d = res.to_dict()
    repo.replace_result(
        session,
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
        ),
    )
    report_rollup.refresh_trip(session, trip.fleet_id, trip.start_s, [trip.driver_id])


def process_trip(
    engine: Engine, trip_id: int, *, progress: Callable[[float], None] | None = None, archive: bool = True
) -> dict[str, Any]:
    """Run the trip pipeline on stored trip ``trip_id``, archive it, persist the results (the ``pipeline`` job)."""
    settings = get_settings()
    with session_scope(engine) as session:
        trip = get_trip(session, trip_id)
        if trip is None:
            raise NotFound(f"trip {trip_id} not found")
        truck = admin_repo.get_truck(session, trip.truck_id)
        assert truck is not None
        spec = spec_from_dict(truck.spec)
        raw = load_raw_trip(session, trip)
        mass = trip.weighbridge_mass_kg
        uri = archive_path(settings.archive_dir, trip, truck.registration)
        osm_path = road_map_path(session, trip.fleet_id, settings.osm_path)  # the fleet's import, else the setting
    if progress:
        progress(0.1)
    res = run_trip(
        raw,
        spec,
        elevation=elevation_source(settings.dem_path),
        weighbridge_mass_kg=mass,
        road_map=road_map(osm_path),
    )
    if progress:
        progress(0.8)
    if archive and raw.n_samples:
        write_trip_archive(raw, uri)
    with session_scope(engine) as session:
        trip = get_trip(session, trip_id)
        if trip is None:  # deleted meanwhile
            raise NotFound(f"trip {trip_id} not found")
        persist_result(session, trip, res)
        if archive and raw.n_samples:
            trip.archive_uri = uri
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


_MAP_ONLY_TEXT = ("junction_id", "map_kind", "entry_arm", "exit_arm")


def junction_event(stored: dict[str, Any]) -> JunctionEvent:
    """A stored junction event as published: the map fields the lateral detector leaves empty become null."""
    d = {k: stored.get(k) for k in JUNCTION_FIELDS}
    for k in _MAP_ONLY_TEXT:
        if d[k] == "":
            d[k] = None
    n_arms = d["n_arms"]
    d["n_arms"] = round(n_arms) if isinstance(n_arms, int | float) and math.isfinite(n_arms) else None
    return JunctionEvent(**d)


def junction_count(summary: dict[str, Any], steps: dict[str, str], n_events: int) -> Figure:
    """How many junction events the trip has, and how they were found (issue 16 item 1).

    ``measured`` where the trace was matched to a road map (every junction node the route passes is an
    event); ``estimated`` from the lateral dynamics without one: road bends can look like turns, and
    straight-over crossings and mini-roundabouts are not seen; ``missing`` when the step had no input.
    """
    method = summary.get("junction_method")
    if method == "map":
        return Figure(
            value=n_events,
            status="measured",
            reason=f"matched to the road map {summary.get('junction_map')}",
            unit="events",
        )
    if method == "lateral_dynamics":
        detail = ((summary.get("missing") or {}).get("junctions") or {}).get("detail")
        reason = "no road map: from the lateral dynamics; bends may count, straight-over crossings are missed"
        return Figure(value=n_events, status="estimated", reason=detail or reason, unit="events")
    step = steps.get("junctions", "")
    if step.startswith("skipped"):
        return Figure(value=None, status="missing", reason=step.removeprefix("skipped: "), unit="events")
    return Figure(
        value=n_events,
        status="estimated",
        reason="computed before results said how junctions were found",
        unit="events",
    )


#: mass methods that are readings rather than model estimates (pipelines.trip.mass.MassMethod values)
_MASS_READINGS = {"weighbridge": "the weighbridge ticket", "fms_gross_weight": "the truck's FMS gross-weight reading"}
#: the estimators, as a manager reads them
_MASS_ESTIMATES = {
    "force_balance_posterior": "force-balance estimate with the FMS gross-weight reading as prior",
    "force_balance": "force-balance estimate",
    "joint_ml": "force-balance and gradient estimate (joint ML)",
    "least_squares": "least-squares force-balance estimate",
    "eq2.2": "thesis eq 2.2 estimate from full-power driving",
}


def departure_mass(summary: dict[str, Any]) -> Figure:
    """The departure gross mass the trip's forces used [kg], and where it came from (issue 16 item 3).

    ``measured`` from a weighbridge ticket or the FMS gross-weight reading; ``estimated`` from the force balance
    (posterior, likelihood, least squares, joint ML, eq 2.2), with its 95 % interval; ``assumed`` for the
    nominal mass of a trip with neither; after a payload drop the reason also gives the mass carried after it.
    """
    m, method = summary.get("mass_kg"), str(summary.get("mass_method") or "")
    if m is None:
        return Figure(value=None, status="missing", reason="no mass step result", unit="kg")
    segs = summary.get("mass_segments") or []
    ci = segs[0].get("ci_kg") if segs and isinstance(segs[0], dict) else None
    interval = f", 95 % interval {ci[0] / 1000:.1f}–{ci[1] / 1000:.1f} t" if ci and None not in ci else ""
    after = ""
    if len(segs) > 1 and segs[-1].get("mass_kg") is not None:
        last = str(segs[-1].get("method") or "")
        after = f"; {segs[-1]['mass_kg'] / 1000:.1f} t after the payload change ({_MASS_ESTIMATES.get(last, last)})"
    if method == "nominal":
        return Figure(value=m, status="assumed", reason="nominal mass: no weighbridge ticket or estimate", unit="kg")
    if method in _MASS_READINGS:
        return Figure(value=m, status="measured", reason=f"{_MASS_READINGS[method]}{interval}{after}", unit="kg")
    how = _MASS_ESTIMATES.get(method, method or "estimate")
    return Figure(value=m, status="estimated", reason=f"{how}{interval}{after}", unit="kg")


@lru_cache(maxsize=4)
def road_map(osm_path: str | None) -> Any:
    """The configured OSM road map (map-matched junctions, issue 16), read once per process, or None."""
    if not osm_path:
        return None
    from pipelines.roadmap import load_road_map

    return load_road_map(osm_path)


def result_public(trip: Trip, r: TripResult | None, job_status: str | None) -> TripResultsPublic:
    """The results document of ``GET /v1/trips/{id}/results`` and ``haulwise pipeline show``."""
    if r is None:
        return TripResultsPublic(
            trip_id=trip.id,
            trip_code=trip.code,
            status="pending" if job_status else "not_computed",
            job_status=job_status,
            message="the pipeline has not run for this trip yet"
            + (f" (job {job_status})" if job_status else "; run haulwise pipeline run"),
        )
    return TripResultsPublic(
        trip_id=trip.id,
        trip_code=trip.code,
        status="done",
        pipeline_version=r.pipeline_version,
        computed_at=r.computed_at.isoformat() if r.computed_at else None,
        summary=r.summary,
        steps=r.steps,
        state_a={k: StateShare.model_validate(v) for k, v in (r.state_a or {}).items()},
        state_b={k: StateShare.model_validate(v) for k, v in (r.state_b or {}).items()},
        segment_count=r.n_segments,
        mass=departure_mass(r.summary or {}),
        junction_count=junction_count(r.summary or {}, r.steps or {}, len(r.junctions)),
        junctions=[junction_event(j) for j in r.junctions],
    )


def trip_results(session: Session, user: User, trip_id: int) -> TripResultsPublic:
    """A trip's results for a caller who may see the trip (404 otherwise)."""
    trip = authorised_trip(session, user, trip_id)
    return result_public(trip, repo.get_result(session, trip.id), repo.pipeline_job_status(session, trip.id))


def show_trip_results(session: Session, ref: str, truck: str | None = None) -> TripResultsPublic:
    """A trip's results by id or trip code (the CLI: every fleet). A code is a day's ordinal, so several
    trucks can have a trip ``2016.09.05-1``: then ``truck`` (id or registration) picks one, and without it
    the answer is a 422 listing the matches (issue 18)."""
    from service.admin import service as admin

    if is_ascii_digits(ref):
        trip = repo.trip_by_id_or_code(session, parse_id(ref, "trip"))
        if trip is None or (truck is not None and trip.truck_id != admin.truck(session, truck).id):
            raise NotFound(f"trip {ref!r} not found" + (f" for truck {truck!r}" if truck else ""))
    else:
        truck_id = admin.truck(session, truck).id if truck is not None else None
        matches = repo.trips_by_code(session, ref, truck_id)
        if not matches:
            raise NotFound(f"trip {ref!r} not found" + (f" for truck {truck!r}" if truck else ""))
        if len(matches) > 1:
            regs = admin_registrations(session, [t.truck_id for t in matches])
            listing = ", ".join(f"trip {t.id} (truck {regs.get(t.truck_id, t.truck_id)})" for t in matches[:10])
            raise Unprocessable(
                f"trip code {ref!r} is ambiguous: {len(matches)} trips have it ({listing}); "
                "give --truck T or the trip id",
                details=[{"trip_id": t.id, "truck_id": t.truck_id} for t in matches[:100]],
            )
        trip = matches[0]
    return result_public(trip, repo.get_result(session, trip.id), repo.pipeline_job_status(session, trip.id))


def admin_registrations(session: Session, truck_ids: list[int]) -> dict[int, str]:
    """Registration of each truck id (for listing matches)."""
    from service.admin import repository as admin_repo

    out = {}
    for tid in set(truck_ids):
        t = admin_repo.get_truck(session, tid)
        if t is not None:
            out[tid] = t.registration
    return out


# --- batches (``haulwise pipeline run``) -------------------------------------------------------------------


class DbTripTask:
    """Picklable Dask task: run and persist the pipeline of one stored trip (in a worker process)."""

    def __init__(self, url: str) -> None:
        self.url = url

    def __call__(self, trip_id: int) -> dict[str, Any]:
        from service.db import make_engine

        engine = make_engine(self.url, pool_size=1)
        try:
            return process_trip(engine, trip_id)
        finally:
            engine.dispose()


class SpecByFolder:
    """Picklable truck lookup for archives laid out ``<truck>/<trip>.mcap`` next to a ``fleet.json``."""

    def __init__(self, specs: dict[str, TruckSpec]) -> None:
        self.specs = specs

    def __call__(self, path: str) -> TruckSpec:
        from pipelines.truck import DAF_CF85

        return self.specs.get(Path(path).parent.name, DAF_CF85)


def archive_specs(root: Path) -> SpecByFolder:
    """Truck specs of an archive folder written by ``simulate-fleet --archive`` (its ``fleet.json``)."""
    fleet_json = root / "fleet.json"
    specs = {}
    if fleet_json.exists():
        for t in json.loads(fleet_json.read_text()).get("trucks", []):
            specs[t["registration"].replace(" ", "_")] = spec_from_dict(t.get("spec"))
    return SpecByFolder(specs)


@dataclass
class BatchReport:
    """What a batch did: trips processed, failures (trip or archive → error text), where summaries went."""

    to_process: int
    processed: int = 0
    failed: dict[str, str] = field(default_factory=dict)
    out: str | None = None


def trips_to_process(
    session: Session,
    *,
    fleet: str | None = None,
    truck: str | None = None,
    driver: str | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
    force: bool = False,
) -> list[int]:
    """Closed trips matching the filters (fleet/truck/driver by id or name, start in ``[from_s, to_s)``);
    without ``force``, trips with results of the current pipeline version are left out (older ones are redone)."""
    from service.admin import service as admin
    from service.params import check_period

    check_period(from_s, to_s)
    return repo.closed_trip_ids(
        session,
        fleet_id=admin.fleet(session, fleet).id if fleet else None,
        truck_id=admin.truck(session, truck).id if truck else None,
        driver_id=admin.driver(session, driver).id if driver else None,
        from_s=from_s,
        to_s=to_s,
        skip_version=None if force else PIPELINE_VERSION,
    )


def run_database_batch(
    trip_ids: list[int],
    *,
    out: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
) -> BatchReport:
    """Process stored trips on Dask (:func:`pipelines.batch.run_batch`, :class:`DbTripTask`); per-trip
    summaries to the Parquet file ``out`` when given."""
    from pipelines.batch import run_batch

    report = BatchReport(len(trip_ids), out=out)
    results = []
    task = DbTripTask(get_settings().database_url)
    for trip_id, res in run_batch(trip_ids, task, workers=workers, scheduler=scheduler, progress=progress):
        if isinstance(res, BaseException):
            report.failed[f"trip {trip_id}"] = repr(res)
        else:
            results.append((trip_id, res))
    report.processed = len(results)
    if out and results:
        import pandas as pd

        rows = [{"trip_id": t, **{k: v for k, v in r.items() if k != "steps"}} for t, r in results]
        pd.DataFrame(rows).to_parquet(out, index=False)
    return report


def archives_to_process(
    root: Path, *, truck: str | None = None, out: str | None = None, force: bool = False
) -> list[str]:
    """MCAP archives under ``root`` (of ``truck``'s folder when given), without those already in ``out``
    (unless ``force``)."""
    paths = sorted(str(p) for p in root.rglob("*.mcap"))
    if truck:
        paths = [p for p in paths if Path(p).parent.name == truck.replace(" ", "_")]
    if out is not None and Path(out).exists() and not force:
        import pandas as pd

        done = set(pd.read_parquet(out)["path"])
        paths = [p for p in paths if p not in done]
    return paths


def run_archive_batch(
    root: Path,
    paths: list[str],
    *,
    out: str | None = None,
    force: bool = False,
    dem: str | None = None,
    osm: str | None = None,
    frames_dir: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
) -> BatchReport:
    """Run the trip pipeline over archives on Dask (:func:`pipelines.batch.run_archives`); per-trip summaries
    are added to the Parquet file ``out`` (resumable: :func:`archives_to_process` skips what it holds; with
    ``force`` the file is replaced). ``dem`` is a GeoTIFF of ground elevation for the gradient, ``osm`` an OSM
    extract for map-matched junctions (issue 16); with ``frames_dir`` each trip's 20 Hz frame is written there."""
    import pandas as pd

    from pipelines.batch import run_archives

    report = BatchReport(len(paths), out=out)
    out_path = Path(out) if out else None
    tmp = out_path.with_suffix(".new.parquet") if out_path is not None else None
    records = (
        run_archives(
            paths,
            archive_specs(root),
            tmp,
            elevation=dem,
            road_map=osm,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            frames_dir=frames_dir,
        )
        if paths
        else []
    )
    if out_path is not None and tmp is not None and tmp.exists():
        new = pd.read_parquet(tmp)
        keep = out_path.exists() and not force
        merged = pd.concat([pd.read_parquet(out_path), new], ignore_index=True) if keep else new
        merged.to_parquet(out_path, index=False)
        tmp.unlink()
    report.processed = len(records)
    report.failed = {r["path"]: str(r["error"]) for r in records if r.get("error")}
    return report
