"""Analysts' and operators' subcommands of ``haulwise`` beyond serve/worker/db/admin/replay."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
from typing import Any


def cmd_simulate_fleet(args: argparse.Namespace) -> int:
    from pipelines.emulator.fleet import FleetConfig, write_fleet

    if bool(args.archive) == bool(args.post):
        print("simulate-fleet: give exactly one of --archive DIR or --post URL", file=sys.stderr)
        return 2
    if args.post and not args.admin_token:
        print("simulate-fleet: --post needs --admin-token (a global admin token)", file=sys.stderr)
        return 2
    styles = tuple(s.strip() for s in args.styles.split(",") if s.strip())
    try:
        start = dt.date.fromisoformat(args.start_date)
    except ValueError:
        print(f"simulate-fleet: --start-date {args.start_date!r} is not YYYY-MM-DD", file=sys.stderr)
        return 2
    config = FleetConfig(
        trucks=args.trucks,
        days=args.days,
        seed=args.seed,
        styles=styles,
        start_date=start,
        osm_path=args.osm,
        dem_path=args.dem,
        osm_roundabouts=args.osm_roundabouts,
    )
    if args.archive:
        out = write_fleet(config, args.archive, args.format)
        fleet = json.loads((out / "fleet.json").read_text())
        print(
            f"wrote {len(fleet['trips'])} trips of {len(fleet['trucks'])} trucks to {out} ({args.format}, "
            "with .truth.json/.truth.parquet next to each trip)"
        )
        return 0
    from service.fleetsim import post_fleet

    summary = post_fleet(
        args.post, args.admin_token, config, fleet_name=args.fleet_name, flaky_link=not args.reliable_link
    )
    out = summary.as_dict()
    if args.json:
        print(json.dumps(out))
    else:
        print(" ".join(f"{k}={v}" for k, v in out.items()))
    return 1 if summary.report.rejected or summary.report.gave_up else 0


def register_all(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the subcommands of this module (and of the pipelines packages) to the parser."""
    s = sub.add_parser("simulate-fleet", help="emulate a fleet: write trip archives or post to a service")
    s.add_argument("--trucks", type=int, default=2)
    s.add_argument("--days", type=int, default=1)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--styles", default="aggressive,economical", help="comma-separated, assigned round-robin")
    s.add_argument("--start-date", default="2016-09-05", help="first day, YYYY-MM-DD")
    s.add_argument("--osm", help="OSM extract (.osm.pbf): route on its real roads and roundabouts")
    s.add_argument("--dem", help="GeoTIFF ground elevation for --osm routes (e.g. the Monaco SRTM tile)")
    s.add_argument("--osm-roundabouts", type=int, default=4, help="roundabouts per OSM route")
    s.add_argument("--archive", help="write trip archives (and ground truth) to this folder")
    s.add_argument("--format", choices=["mcap", "csv"], default="mcap")
    s.add_argument("--post", metavar="URL", help="post through the ingest API of the service at URL")
    s.add_argument("--admin-token", help="global admin token for --post")
    s.add_argument("--fleet-name", help="name of the fleet to create with --post")
    s.add_argument("--reliable-link", action="store_true", help="no reordering/duplicates on the link")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_simulate_fleet)
    register_pipeline(sub)
    register_can(sub)
    from service.lifecycle import register as register_lifecycle

    register_lifecycle(sub)
    register_geofences(sub)
    register_maps(sub)
    register_drivermodel(sub)


# -- pipeline ------------------------------------------------------------------------------------------


class DbTripTask:
    """Picklable Dask task: run and persist the pipeline of one stored trip (in a worker process)."""

    def __init__(self, url: str) -> None:
        self.url = url

    def __call__(self, trip_id: int) -> dict:
        from service.db import make_engine
        from service.results.service import process_trip

        engine = make_engine(self.url, pool_size=1)
        try:
            return process_trip(engine, trip_id)
        finally:
            engine.dispose()


class SpecByFolder:
    """Picklable truck lookup for archives laid out ``<truck>/<trip>.mcap`` next to a ``fleet.json``."""

    def __init__(self, specs: dict) -> None:
        self.specs = specs

    def __call__(self, path: str):  # type: ignore[no-untyped-def]
        from pathlib import Path

        from pipelines.truck import DAF_CF85

        return self.specs.get(Path(path).parent.name, DAF_CF85)


def _archive_specs(root) -> SpecByFolder:  # type: ignore[no-untyped-def]
    from service.admin.service import spec_from_dict

    fleet_json = root / "fleet.json"
    specs = {}
    if fleet_json.exists():
        for t in json.loads(fleet_json.read_text()).get("trucks", []):
            specs[t["registration"].replace(" ", "_")] = spec_from_dict(t.get("spec"))
    return SpecByFolder(specs)


def cmd_pipeline_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipelines.batch import run_batch

    if args.archive:
        import pandas as pd

        from pipelines.batch import run_archives

        root = Path(args.archive)
        if not root.is_dir():
            print(f"pipeline run: --archive {root} is not a folder", file=sys.stderr)
            return 2
        paths = sorted(str(p) for p in root.rglob("*.mcap"))
        if args.truck:
            paths = [p for p in paths if Path(p).parent.name == args.truck.replace(" ", "_")]
        out = Path(args.out) if args.out else None
        done: pd.DataFrame | None = None
        if out is not None and out.exists() and not args.force:
            done = pd.read_parquet(out)
            paths = [p for p in paths if p not in set(done["path"])]
        print(
            f"pipeline run: {len(paths)} archives to process" + (" (others already done)" if done is not None else "")
        )
        tmp = out.with_suffix(".new.parquet") if out is not None else None
        records = (
            run_archives(
                paths, _archive_specs(root), tmp, workers=args.workers, scheduler=args.scheduler, progress=not args.json
            )
            if paths
            else []
        )
        if out is not None and tmp is not None and tmp.exists():
            new = pd.read_parquet(tmp)
            merged = pd.concat([done, new], ignore_index=True) if done is not None else new
            merged.to_parquet(out, index=False)
            tmp.unlink()
        failed = [r for r in records if r.get("error")]
        print(
            json.dumps({"processed": len(records), "failed": len(failed), "out": str(out) if out else None})
            if args.json
            else f"processed {len(records)} trips, {len(failed)} failed" + (f"; summaries in {out}" if out else "")
        )
        for r in failed[:10]:
            print(f"  {r['path']}: {r['error']}", file=sys.stderr)
        return 1 if failed else 0

    from sqlalchemy import select

    from service.db import get_engine, session_scope
    from service.models import Trip, TripResult, TripStatus
    from service.settings import get_settings
    from service.trips import repository as repo
    from service.trips.endpoints import parse_time

    engine = get_engine()
    with session_scope(engine) as s:
        q = select(Trip.id).where(Trip.status == TripStatus.CLOSED)
        if args.fleet:
            from service.admin.service import _fleet

            q = q.where(Trip.fleet_id == _fleet(s, args.fleet).id)
        if args.truck:
            tr = repo.truck_by_ref(s, args.truck, None)
            if tr is None:
                print(f"pipeline run: truck {args.truck!r} not found", file=sys.stderr)
                return 2
            q = q.where(Trip.truck_id == tr.id)
        if args.driver:
            dr = repo.driver_by_ref(s, args.driver, None)
            if dr is None:
                print(f"pipeline run: driver {args.driver!r} not found", file=sys.stderr)
                return 2
            q = q.where(Trip.driver_id == dr.id)
        if args.from_:
            q = q.where(Trip.start_s >= parse_time(args.from_, "--from"))
        if args.to:
            q = q.where(Trip.start_s < parse_time(args.to, "--to"))
        if not args.force:  # done = results of the current pipeline version (older ones are redone)
            from service.results.service import PIPELINE_VERSION

            q = q.where(
                ~select(TripResult.trip_id)
                .where(TripResult.trip_id == Trip.id, TripResult.pipeline_version == PIPELINE_VERSION)
                .exists()
            )
        trip_ids = list(s.scalars(q.order_by(Trip.id)).all())
    print(
        f"pipeline run: {len(trip_ids)} trips to process"
        + ("" if args.force else " (trips done by this pipeline version skipped)")
    )
    results, failed = [], []
    for trip_id, res in run_batch(
        trip_ids,
        DbTripTask(get_settings().database_url),
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.json,
    ):
        (failed if isinstance(res, BaseException) else results).append((trip_id, res))
    if args.out and results:
        import pandas as pd

        pd.DataFrame([{"trip_id": t, **{k: v for k, v in r.items() if k != "steps"}} for t, r in results]).to_parquet(
            args.out, index=False
        )
    print(
        json.dumps({"processed": len(results), "failed": len(failed)})
        if args.json
        else f"processed {len(results)} trips, {len(failed)} failed"
    )
    for t, e in failed[:10]:
        print(f"  trip {t}: {e!r}", file=sys.stderr)
    return 1 if failed else 0


def cmd_pipeline_show(args: argparse.Namespace) -> int:
    from service.db import get_engine, session_scope
    from service.models import Trip
    from service.results.endpoints import job_status
    from service.results.service import get_result, result_public

    with session_scope(get_engine()) as s:
        trip = s.get(Trip, int(args.trip)) if str(args.trip).isdigit() else None
        if trip is None:
            from sqlalchemy import select

            trip = s.scalars(select(Trip).where(Trip.code == args.trip).order_by(Trip.id)).first()
        if trip is None:
            print(f"pipeline show: trip {args.trip!r} not found", file=sys.stderr)
            return 2
        doc = result_public(trip, get_result(s, trip.id), job_status(s, trip.id))
    if args.json:
        print(json.dumps(doc, default=str))
        return 0
    print(f"trip {doc['trip_id']} ({doc['trip_code']}): {doc['status']}")
    if doc["status"] != "done":
        print(f"  {doc['message']}")
        return 0
    sm = doc["summary"]
    for k in ("distance_m", "duration_s", "engine_on_s", "fuel_used_l", "l_per_100km", "mass_kg", "mass_method"):
        print(f"  {k}: {sm.get(k)}")
    print(f"  gaps: {len(sm.get('gaps') or [])}")
    print("  group A:", ", ".join(f"{k} {(v.get('share') or 0):.1%}" for k, v in doc["state_a"].items()))
    print("  group B:", ", ".join(f"{k} {(v.get('share') or 0):.1%}" for k, v in doc["state_b"].items()))
    print(f"  segments: {doc['segment_count']}, junction events: {len(doc['junctions'])}")
    for step, st in doc["steps"].items():
        print(f"  step {step}: {st}")
    return 0


def register_pipeline(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    s = sub.add_parser("pipeline", help="run the trip pipelines (batch) and show results")
    ps = s.add_subparsers(dest="pipeline_cmd", required=True)
    r = ps.add_parser("run", help="run over archives or the database, in parallel with Dask")
    src = r.add_mutually_exclusive_group()
    src.add_argument("--archive", help="folder of MCAP trip archives (e.g. from simulate-fleet --archive)")
    src.add_argument("--database", action="store_true", help="closed trips in the database (default)")
    r.add_argument("--fleet")
    r.add_argument("--truck")
    r.add_argument("--driver")
    r.add_argument("--from", dest="from_", help="trip start on or after (epoch s or ISO 8601)")
    r.add_argument("--to", help="trip start before")
    r.add_argument("--out", help="write per-trip summaries to this Parquet file")
    r.add_argument("--workers", type=int, help="local Dask worker processes (default: CPU count)")
    r.add_argument("--scheduler", help="existing Dask scheduler, tcp://HOST:PORT")
    r.add_argument("--force", action="store_true", help="redo trips already done")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_pipeline_run)
    sh = ps.add_parser("show", help="print a trip's results")
    sh.add_argument("trip", help="trip id or trip code")
    sh.add_argument("--json", action="store_true")
    sh.set_defaults(func=cmd_pipeline_show)


# -- CAN -----------------------------------------------------------------------------------------------


def cmd_import_can(args: argparse.Namespace) -> int:
    from pipelines.can.logs import read_can_log_report
    from service.db import get_engine, session_scope
    from service.ingest.service import import_frames
    from service.settings import get_settings
    from service.trips import repository as repo

    frames, report = read_can_log_report(args.file, args.format, args.channel)
    s = get_settings()
    with session_scope(get_engine()) as session:
        truck = repo.truck_by_ref(session, args.truck, None)
        if truck is None:
            print(f"import-can: truck {args.truck!r} not found", file=sys.stderr)
            return 2
        out = import_frames(session, truck.id, frames, idle_gap_s=s.trip_idle_gap_s, tz=s.trip_timezone)
    out["log"] = {"format": report.fmt, "counts": report.counts}
    print(
        json.dumps(out, default=str)
        if args.json
        else f"imported {out['frames']} frames as {out['packets']} packets into "
        f"{len(out['trips'])} trip(s): "
        + ", ".join(f"trip {t['trip_id']} ({t['samples']} samples)" for t in out["trips"])
    )
    return 0


def cmd_redecode(args: argparse.Namespace) -> int:
    from service.db import get_engine, session_scope
    from service.ingest.service import enqueue_pipeline, redecode_trip
    from service.models import Trip

    with session_scope(get_engine()) as session:
        trip = session.get(Trip, int(args.trip))
        if trip is None:
            print(f"redecode: trip {args.trip} not found", file=sys.stderr)
            return 2
        out = redecode_trip(session, trip.id)
        enqueue_pipeline(session, trip.id, trip.fleet_id)
    print(
        json.dumps(out)
        if args.json
        else f"trip {out['trip_id']}: {out['frames']} frames re-decoded with {out['dbc_version']} into "
        f"{out['samples']} samples; pipeline rerun queued"
    )
    return 0


def register_can(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    s = sub.add_parser("import-can", help="import a CAN bus log (candump/ASC/BLF/CSV/MF4) as a truck's trips")
    s.add_argument("file")
    s.add_argument("--truck", required=True, help="truck id or registration")
    s.add_argument("--format", choices=["candump", "asc", "blf", "csv", "mf4"], help="default: from the extension")
    s.add_argument("--channel", type=int, help="only frames of this bus channel")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_import_can)
    s = sub.add_parser("redecode", help="rebuild a trip's signals from its stored raw CAN frames")
    s.add_argument("trip", help="trip id")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_redecode)


# -- geofences -----------------------------------------------------------------------------------------


def cmd_geofences(args: argparse.Namespace) -> int:
    from service.admin.service import _fleet
    from service.db import get_engine, session_scope
    from service.geofences import service as gsvc

    with session_scope(get_engine()) as session:
        fleet = _fleet(session, args.fleet)
        if args.geofences_cmd == "import-osm":
            out = gsvc.import_osm(session, fleet.id, args.file)
        elif args.geofences_cmd == "propose":
            out = gsvc.propose(session, fleet.id, args.osm, eps_m=args.eps_m, min_trips=args.min_trips)
        else:
            out = {"geofences": gsvc.list_geofences(session, fleet.id)}
            for g in out["geofences"]:
                g.pop("geojson", None)
    if args.json:
        print(json.dumps(out, default=str))
    elif args.geofences_cmd == "list":
        for g in out["geofences"]:
            print(
                f"{g['id']:>5} {g['status']:<9} {g['source']:<8} {g['name'][:40]:<40} "
                f"{g['lat_deg']:.5f},{g['lon_deg']:.5f} crossings={g['n_crossings']}"
            )
    else:
        print(" ".join(f"{k}={v}" for k, v in out.items()))
    return 0


def register_geofences(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    s = sub.add_parser("geofences", help="junction/roundabout geofences: import from OSM, propose, list")
    gs = s.add_subparsers(dest="geofences_cmd", required=True)
    x = gs.add_parser("import-osm", help="import every junction=roundabout way (with its arms) of an OSM extract")
    x.add_argument("file")
    x.add_argument("--fleet", required=True)
    x.add_argument("--json", action="store_true")
    x = gs.add_parser("propose", help="propose geofences by clustering the fleet's junction detections (DBSCAN)")
    x.add_argument("--fleet", required=True)
    x.add_argument("--eps-m", type=float, default=30.0, help="DBSCAN radius in metres")
    x.add_argument("--min-trips", type=int, default=3)
    x.add_argument("--osm", help="OSM extract: keep only clusters at a mapped junction")
    x.add_argument("--json", action="store_true")
    x = gs.add_parser("list", help="list the fleet's geofences")
    x.add_argument("--fleet", required=True)
    x.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_geofences)


# -- maps ----------------------------------------------------------------------------------------------


def cmd_fit_maps(args: argparse.Namespace) -> int:
    from service.db import get_engine, session_scope
    from service.maps.service import fit_truck_maps
    from service.trips import repository as repo
    from service.trips.endpoints import parse_time

    engine = get_engine()
    with session_scope(engine) as s:
        truck = repo.truck_by_ref(s, args.truck, None)
        if truck is None:
            print(f"fit maps: truck {args.truck!r} not found", file=sys.stderr)
            return 2
        truck_id = truck.id
    band = tuple(float(x) for x in args.mass_band.split(",")) if args.mass_band else None
    out = fit_truck_maps(
        engine, truck_id, from_s=parse_time(args.from_, "--from"), to_s=parse_time(args.to, "--to"), mass_band_kg=band
    )  # type: ignore[arg-type]
    if args.json:
        print(json.dumps(out, default=str))
        return 0
    print(f"truck {truck_id}: map version {out['version']} ({out['status']}) from {out['n_trips']} trips")
    for name in ("traction", "fuel", "power_fuel"):
        m = out.get(name)
        if m:
            print(f"  {name}: r2={m.get('r2')} lag_hz={m.get('lag_hz')}")
        else:
            print(f"  {name}: {out['problems'].get(name)}")
    if out.get("validation"):
        print(f"  validation: {json.dumps(out['validation'], default=str)[:400]}")
    return 0 if out["status"] != "insufficient_data" else 1


def register_maps(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    s = sub.add_parser("fit", help="fit vehicle models from fleet data")
    fs = s.add_subparsers(dest="fit_cmd", required=True)
    x = fs.add_parser("maps", help="fit a truck's traction-force and fuel-rate maps (eq 2.3-2.5)")
    x.add_argument("--truck", required=True)
    x.add_argument("--from", dest="from_")
    x.add_argument("--to")
    x.add_argument("--mass-band", help="fuel-map mass band in kg, 'LO,HI' (default 41800,42000, §2.2.7)")
    x.add_argument("--json", action="store_true")
    x.set_defaults(func=cmd_fit_maps)


# -- driver model --------------------------------------------------------------------------------------


def _whatif_with_database(local: Any) -> Any:
    """``haulwise whatif``: a ``--driver`` that names a driver in the database (id or name) uses their
    latest fitted weights, and ``--scenario trips`` without ``--trip-file`` uses their recorded trips."""

    def run(args: argparse.Namespace) -> int:
        import tempfile
        from pathlib import Path

        from pipelines.drivermodel.cli import NAMED_DRIVERS

        if Path(args.driver).is_file() or args.driver in NAMED_DRIVERS:
            return int(local(args))
        from service.db import get_engine, session_scope
        from service.drivermodel.service import latest_weights
        from service.simulations.service import trip_speed_profiles
        from service.trips import repository as repo

        with session_scope(get_engine(), write=False) as s:
            driver = repo.driver_by_ref(s, args.driver, None)
            if driver is None:
                print(
                    f"whatif: driver {args.driver!r} is neither a weights file, a named driver "
                    f"({', '.join(NAMED_DRIVERS)}) nor a driver in the database",
                    file=sys.stderr,
                )
                return 2
            fit = latest_weights(s, driver.id)
            if fit is None:
                print(
                    f"whatif: driver {driver.id} ({driver.name}) has no fitted weights; fit first: "
                    "POST /v1/drivers/{id}/fits or haulwise drivermodel fit",
                    file=sys.stderr,
                )
                return 2
            profiles = (
                trip_speed_profiles(s, driver.id, 5, 600.0)
                if "trips" in (args.scenario or []) and not args.trip_file
                else []
            )
        with tempfile.TemporaryDirectory() as tmp:
            wfile = Path(tmp) / "weights.json"
            wfile.write_text(json.dumps({"weights": fit["weights"]}))
            args.driver = str(wfile)
            if profiles:
                args.trip_file = []
                for k, p in enumerate(profiles):
                    f = Path(tmp) / f"trip{k}.csv"
                    f.write_text(
                        "time_s,speed_mps\n"
                        + "\n".join(f"{t},{v}" for t, v in zip(p["t_s"], p["speed_mps"], strict=True))
                    )
                    args.trip_file.append(str(f))
            return int(local(args))

    return run


def register_drivermodel(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from pipelines.drivermodel.cli import register

    register(sub)
    whatif = sub.choices["whatif"]
    whatif.set_defaults(func=_whatif_with_database(whatif.get_default("func")))
