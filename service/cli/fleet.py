"""``haulwise simulate-fleet``: the physics-based fleet emulator, to archives or through the ingest API."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from service.cli.common import iso_date, non_negative_int, positive_int


def cmd_simulate_fleet(args: argparse.Namespace) -> int:
    from pipelines.emulator.fleet import FleetConfig, write_fleet

    if bool(args.archive) == bool(args.post):
        print("simulate-fleet: give exactly one of --archive DIR or --post URL", file=sys.stderr)
        return 2
    if args.post and not args.admin_token:
        print("simulate-fleet: --post needs --admin-token (a global admin token)", file=sys.stderr)
        return 2
    styles = tuple(s.strip() for s in args.styles.split(",") if s.strip())
    start = args.start_date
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
        if fleet.get("dem"):
            print(f"elevation raster of the roads: {out / fleet['dem']} (pipeline run --archive {out} --dem ...)")
        return 0
    from tqdm import tqdm

    from pipelines.emulator.fleet import planned_trip_count
    from service.fleetsim import post_fleet

    total = planned_trip_count(config)
    bar = tqdm(total=total, unit="trip", desc="feeding the fleet", file=sys.stderr, disable=True if args.json else None)
    last_line = [0.0]

    def progress(summary: Any, delivered: int) -> None:
        import time

        if delivered == 0:
            print(
                f"simulate-fleet: fleet {summary.fleet_id} registered with {summary.trucks} trucks; emulating and "
                f"sending ≈ {total} trips (each is simulated first: this takes a while)",
                file=sys.stderr,
                flush=True,
            )
            return
        r = summary.report
        bar.update(1)
        bar.set_postfix_str(
            f"packets={r.accepted + r.duplicate} samples={r.samples} retries={r.retries}", refresh=False
        )
        if bar.disable and (time.monotonic() - last_line[0] > 10 or delivered == total):  # no terminal: a line
            last_line[0] = time.monotonic()
            print(
                f"simulate-fleet: {delivered}/{total} trips sent, {r.accepted + r.duplicate} packets, "
                f"{r.samples} samples, {r.retries} retries",
                file=sys.stderr,
                flush=True,
            )

    try:
        summary = post_fleet(
            args.post,
            args.admin_token,
            config,
            fleet_name=args.fleet_name,
            flaky_link=not args.reliable_link,
            progress=None if args.json else progress,
        )
    finally:
        bar.close()
    doc = summary.as_dict()
    print(json.dumps(doc) if args.json else " ".join(f"{k}={v}" for k, v in doc.items()))
    return 1 if summary.report.rejected or summary.report.gave_up else 0


def register(sub: Any) -> None:
    s = sub.add_parser("simulate-fleet", help="emulate a fleet: write trip archives or post to a service")
    s.add_argument("--trucks", type=positive_int, default=2)
    s.add_argument("--days", type=positive_int, default=1)
    s.add_argument("--seed", type=non_negative_int, default=0)
    s.add_argument("--styles", default="aggressive,economical", help="comma-separated, assigned round-robin")
    s.add_argument("--start-date", type=iso_date, default=iso_date("2016-09-05"), help="first day, YYYY-MM-DD")
    s.add_argument("--osm", help="OSM extract (.osm.pbf): route on its real roads and roundabouts")
    s.add_argument("--dem", help="GeoTIFF ground elevation for --osm routes (e.g. the Monaco SRTM tile)")
    s.add_argument("--osm-roundabouts", type=non_negative_int, default=4, help="roundabouts per OSM route")
    s.add_argument("--archive", help="write trip archives (and ground truth) to this folder")
    s.add_argument("--format", choices=["mcap", "csv"], default="mcap")
    s.add_argument("--post", metavar="URL", help="post through the ingest API of the service at URL")
    s.add_argument("--admin-token", help="global admin token for --post")
    s.add_argument("--fleet-name", help="name of the fleet to create with --post")
    s.add_argument("--reliable-link", action="store_true", help="no reordering/duplicates on the link")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_simulate_fleet)
