"""``haulwise geofences import-osm|propose|list``: roundabout geofences (:mod:`service.geofences.service`)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from service.cli.common import db_id, positive_float, positive_int


def cmd_geofences(args: argparse.Namespace) -> int:
    from service.admin.service import fleet
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.geofences import service as svc

    with session_scope(get_engine()) as session:
        fleet_id = fleet(session, args.fleet).id
        if args.geofences_cmd == "import-osm":
            out = svc.import_osm(session, fleet_id, args.file).model_dump(mode="json")
        elif args.geofences_cmd == "propose":
            report = svc.propose(session, fleet_id, args.osm, eps_m=args.eps_m, min_trips=args.min_trips)
            out = report.model_dump(mode="json", exclude_none=True)
        elif args.geofences_cmd == "accept":
            out = svc.accept_proposal(session, args.geofence_id, fleet_id).model_dump(mode="json", exclude={"geojson"})
        else:
            fences = svc.list_geofences(session, fleet_id)
            out = {"geofences": [g.model_dump(mode="json", exclude={"geojson"}) for g in fences]}
    if args.json:
        print(json.dumps(out, default=str))
    elif args.geofences_cmd == "list":
        for g in out["geofences"]:
            print(
                f"{g['id']:>5} {g['status']:<9} {g['source']:<8} {g['name'][:40]:<40} "
                f"{g['lat_deg']:.5f},{g['lon_deg']:.5f} crossings={g['n_crossings']}"
            )
    else:
        warning = out.pop("warning", None)
        print(" ".join(f"{k}={v}" for k, v in out.items()))
        if warning:
            print(f"warning: {warning}", file=sys.stderr)
    return 0


def register(sub: Any) -> None:
    s = sub.add_parser("geofences", help="junction/roundabout geofences: import from OSM, propose, accept, list")
    gs = s.add_subparsers(dest="geofences_cmd", required=True)
    x = gs.add_parser("import-osm", help="import every junction=roundabout way (with its arms) of an OSM extract")
    x.add_argument("file")
    x.add_argument("--fleet", required=True)
    x.add_argument("--json", action="store_true")
    x = gs.add_parser("propose", help="propose geofences by clustering the fleet's junction detections (DBSCAN)")
    x.add_argument("--fleet", required=True)
    x.add_argument("--eps-m", type=positive_float, default=30.0, help="DBSCAN radius in metres")
    x.add_argument("--min-trips", type=positive_int, default=3)
    x.add_argument("--osm", help="OSM extract: keep only clusters at a mapped junction")
    x.add_argument("--json", action="store_true")
    x = gs.add_parser("accept", help="accept a proposed geofence (it becomes active; see `geofences list`)")
    x.add_argument("geofence_id", type=db_id, help="id of a proposed geofence")
    x.add_argument("--fleet", required=True)
    x.add_argument("--json", action="store_true")
    x = gs.add_parser("list", help="list the fleet's geofences")
    x.add_argument("--fleet", required=True)
    x.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_geofences)
