"""``haulwise pipeline run|show``: batch trip pipelines (archives or the database) and a trip's results."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from service.cli.common import positive_int, time_value


def _report(rep: Any, as_json: bool, what: str) -> int:
    if as_json:
        doc: dict[str, Any] = {"processed": rep.processed, "failed": len(rep.failed)}
        if what == "archives":
            doc["out"] = rep.out
        print(json.dumps(doc))
    else:
        where = f"; summaries in {rep.out}" if rep.out and what == "archives" else ""
        print(f"processed {rep.processed} trips, {len(rep.failed)} failed{where}")
    for where, err in list(rep.failed.items())[:10]:
        print(f"  {where}: {err}", file=sys.stderr)
    return 1 if rep.failed else 0


def cmd_pipeline_run(args: argparse.Namespace) -> int:
    from service.results import service as svc

    if args.frames and not args.archive:
        print("pipeline run: --frames needs --archive (database results are read with pipeline show)", file=sys.stderr)
        return 2
    if args.archive:
        root = Path(args.archive)
        if not root.is_dir():
            print(f"pipeline run: --archive {root} is not a folder", file=sys.stderr)
            return 2
        paths = svc.archives_to_process(root, truck=args.truck, out=args.out, force=args.force)
        resumed = args.out is not None and Path(args.out).exists() and not args.force
        from service.settings import get_settings

        dem = args.dem or get_settings().dem_path  # --dem, else HAULWISE_DEM_PATH
        osm = args.osm or get_settings().osm_path  # --osm, else HAULWISE_OSM_PATH
        for flag, f in (("--dem", dem), ("--osm", osm)):
            if f and not Path(f).is_file():
                print(f"pipeline run: {flag} {f} is not a readable file", file=sys.stderr)
                return 2
        print(f"pipeline run: {len(paths)} archives to process" + (" (others already done)" if resumed else ""))
        print(f"pipeline run: elevation {dem or 'none (GPS altitude fallback)'}; road map {osm or 'none'}")
        rep = svc.run_archive_batch(
            root,
            paths,
            out=args.out,
            force=args.force,
            dem=dem,
            osm=osm,
            frames_dir=args.frames,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=not args.json,
        )
        return _report(rep, args.json, "archives")

    from service.cli.common import get_engine
    from service.db import session_scope
    from service.params import check_period, parse_time

    from_s, to_s = check_period(parse_time(args.from_, "--from"), parse_time(args.to, "--to"), "--from", "--to")
    with session_scope(get_engine(), write=False) as s:
        trip_ids = svc.trips_to_process(
            s, fleet=args.fleet, truck=args.truck, driver=args.driver, from_s=from_s, to_s=to_s, force=args.force
        )
    print(
        f"pipeline run: {len(trip_ids)} trips to process"
        + ("" if args.force else " (trips done by this pipeline version skipped)")
    )
    rep = svc.run_database_batch(
        trip_ids, out=args.out, workers=args.workers, scheduler=args.scheduler, progress=not args.json
    )
    return _report(rep, args.json, "database")


def cmd_pipeline_show(args: argparse.Namespace) -> int:
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.results.service import show_trip_results

    with session_scope(get_engine(), write=False) as s:
        doc = show_trip_results(s, str(args.trip), truck=args.truck).model_dump(mode="json")
    if args.json:
        print(json.dumps(doc, default=str))
        return 0
    print(f"trip {doc['trip_id']} ({doc['trip_code']}): {doc['status']}")
    if doc["status"] != "done":
        print(f"  {doc['message']}")
        return 0
    sm = doc["summary"]
    missing = sm.get("missing") or {}
    for k in ("distance_m", "duration_s", "engine_on_s", "fuel_used_l", "l_per_100km", "mass_kg", "mass_method"):
        v = sm.get(k)
        if v is None:
            why = (missing.get("fuel") or {}).get("detail") if k in ("fuel_used_l", "l_per_100km") else None
            print(f"  {k}: not measured" + (f" ({why})" if why else ""))
        elif k == "mass_kg" and sm.get("mass_method") == "nominal":
            print(f"  {k}: {v} (assumed: nominal mass, not measured)")
        elif k == "mass_kg" and (doc.get("mass") or {}).get("reason"):
            print(f"  {k}: {v} ({doc['mass']['status']}: {doc['mass']['reason']})")
        else:
            print(f"  {k}: {v}")
    print(f"  gaps: {len(sm.get('gaps') or [])}")
    no_b = [k for k in ("pedal", "brake", "cruise") if k in missing]

    def share(v: dict[str, Any], unmeasured: bool) -> str:
        x = v.get("share")
        return "not measured" if unmeasured or x is None else f"{x:.1%}"

    print("  group A:", ", ".join(f"{k} {share(v, False)}" for k, v in doc["state_a"].items()))
    print(
        "  group B:",
        ", ".join(f"{k} {share(v, bool(no_b))}" for k, v in doc["state_b"].items())
        + (f" (no {', '.join(no_b)} signal)" if no_b else ""),
    )
    for k, m in missing.items():
        print(f"  not measured: {k}: {m.get('detail')}")
    jc = doc.get("junction_count") or {}
    how = f" ({jc['status']}: {jc['reason']})" if jc.get("reason") else ""
    shown = "not measured" if jc.get("status") == "missing" else str(len(doc["junctions"]))
    print(f"  segments: {doc['segment_count']}, junction events: {shown}{how}")
    for step, st in doc["steps"].items():
        print(f"  step {step}: {st}")
    return 0


def register(sub: Any) -> None:
    s = sub.add_parser("pipeline", help="run the trip pipelines (batch) and show results")
    ps = s.add_subparsers(dest="pipeline_cmd", required=True)
    r = ps.add_parser("run", help="run over archives or the database, in parallel with Dask")
    src = r.add_mutually_exclusive_group()
    src.add_argument("--archive", help="folder of MCAP trip archives (e.g. from simulate-fleet --archive)")
    src.add_argument("--database", action="store_true", help="closed trips in the database (default)")
    r.add_argument("--fleet")
    r.add_argument("--truck")
    r.add_argument("--driver")
    r.add_argument("--from", dest="from_", type=time_value, help="trip start on or after (epoch s or ISO 8601)")
    r.add_argument("--to", type=time_value, help="trip start before")
    r.add_argument("--out", help="write per-trip summaries to this Parquet file")
    r.add_argument("--workers", type=positive_int, help="local Dask worker processes (default: CPU count)")
    r.add_argument("--scheduler", help="existing Dask scheduler, tcp://HOST:PORT")
    r.add_argument("--force", action="store_true", help="redo trips already done")
    r.add_argument("--dem", help="GeoTIFF ground elevation for the gradient (default: HAULWISE_DEM_PATH)")
    r.add_argument("--osm", help="OSM extract for map-matched junctions (default: HAULWISE_OSM_PATH)")
    r.add_argument(
        "--frames",
        metavar="DIR",
        help="with --archive: write each trip's 20 Hz result frame to DIR/<truck>/<trip>.parquet",
    )
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_pipeline_run)
    sh = ps.add_parser("show", help="print a trip's results")
    sh.add_argument("trip", help="trip id or trip code (YYYY.MM.DD-n; one per truck and day)")
    sh.add_argument("--truck", help="truck id or registration: picks one of several trips with the same code")
    sh.add_argument("--json", action="store_true")
    sh.set_defaults(func=cmd_pipeline_show)
