"""``haulwise report``: a driver, truck or fleet report, or the fleet's ranking, in manager units
(:mod:`service.reports.service`). A figure that was not measured prints ``not measured`` (never 0); assumed and
estimated figures are marked."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from service.cli.common import db_id, time_value

#: report figures printed in text form: key, label, scale, digits, unit
TEXT_FIGURES = (
    ("distance_km", "distance", 1.0, 0, "km"),
    ("fuel_used_l", "fuel", 1.0, 0, "L"),
    ("l_per_100km", "fuel consumption", 1.0, 1, "L/100 km"),
    ("l_per_100tkm", "fuel per load", 1.0, 2, "L/100 t·km"),
    ("co2_kg", "CO2", 1.0, 0, "kg"),
    ("idle_share", "idling (PTO excluded)", 100.0, 1, "% of engine time"),
    ("pto_s", "PTO work", 1 / 3600, 1, "h"),
    ("cruise_share_time", "cruise control", 100.0, 0, "% of driving time"),
    ("high_pedal_high_speed_share", "full pedal above 72 km/h", 100.0, 1, "% of driving time"),
    ("harsh_brake_per_100km", "harsh brakings", 1.0, 2, "per 100 km"),
    ("harsh_accel_per_100km", "harsh accelerations", 1.0, 2, "per 100 km"),
)


def show(fig: Any, scale: float = 1.0, digits: int = 1, unit: str = "") -> str:
    """A ``Figure`` as text: ``not measured`` when missing, ``(assumed)`` / ``≈`` when assumed / estimated."""
    if not isinstance(fig, dict) or fig.get("value") is None:
        why = fig.get("reason") if isinstance(fig, dict) else None
        return "not measured" + (f" ({why})" if why else "")
    text = f"{fig['value'] * scale:.{digits}f} {unit}".rstrip()
    if fig["status"] == "assumed":
        return f"{text} (assumed: {fig.get('reason') or 'assumed input'})"
    if fig["status"] == "estimated":
        return f"≈ {text} (estimated)"
    return text


def _print_report(doc: dict[str, Any]) -> None:
    s = doc["subject"]
    print(f"{s['kind']} {s['id']} {s['name']}: {doc['figures']['n_trips']} trips")
    if not doc["has_data"]:
        print(f"  {doc['message']}")
        return
    f = doc["figures"]
    for key, label, scale, digits, unit in TEXT_FIGURES:
        print(f"  {label}: {show(f[key], scale, digits, unit)}")
    print(f"  adjusted fuel consumption: {show(doc['adjusted_l_per_100km'], 1.0, 1, 'L/100 km')}")
    m = f["mass"]
    mass = {"value": m["mean_kg"], "status": m["status"], "reason": m["reason"]} if m["n"] else {"reason": m["reason"]}
    print(f"  mean gross mass: {show(mass, 1 / 1000, 1, 't')}")
    sc = doc.get("score")
    if sc:
        print(f"  driver score: {show(sc['score'], 1.0, 0, '/ 100')}, change {show(sc['change'], 1.0, 0, 'points')}")
        for k, sub in sc["sub_scores"].items():
            print(f"    {k}: {show(sub['score'], 1.0, 0)}")
        for k, why in sc["left_out"].items():
            print(f"    {k}: not measured ({why})")
    for x in doc["findings"]:
        print(f"  coaching: {x['message']}")
    rb = doc["roundabouts"]
    print(f"  roundabouts: {len(rb['rows'])} rows" if rb["available"] else f"  roundabouts: {rb['message']}")


def cmd_report(args: argparse.Namespace) -> int:
    from service.admin.service import fleet as fleet_of
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.deps import User
    from service.models import Role
    from service.params import check_period, parse_time
    from service.reports import service as svc
    from service.tables import export

    check_period(parse_time(args.from_, "--from"), parse_time(args.to, "--to"), "--from", "--to")  # mistakes first
    with session_scope(get_engine(), write=False) as session:
        fid = fleet_of(session, args.fleet).id
        user = User(0, Role.ADMIN, fid)
        zone = svc.caller_zone(session, user)  # a time without an offset is the fleet's local time, as in the API
        from_s, to_s = check_period(
            parse_time(args.from_, "--from", zone), parse_time(args.to, "--to", zone), "--from", "--to"
        )
        kind: svc.SubjectKind = "driver" if args.driver else "truck" if args.truck else "fleet"
        sid = int(args.driver or args.truck or fid)
        if args.ranking:
            doc = svc.ranking(session, user, fid, from_s, to_s, args.include_assumed_mass, args.sort)
            rows = svc.ranking_rows(doc)
        else:
            doc = svc.report(session, user, kind, sid, from_s, to_s, None, args.include_assumed_mass)
            rows = []
        if args.format in ("csv", "xlsx") and not args.ranking:
            body, _ = svc.report_export(session, user, kind, sid, from_s, to_s, args.format, args.include_assumed_mass)
    if args.format == "json":
        print(json.dumps(doc, default=str))
    elif args.format in ("csv", "xlsx"):
        if args.ranking:
            body, _ = export(rows, args.format, "ranking")
        sys.stdout.buffer.write(body)
    elif args.ranking:
        for r in doc["drivers"]:
            print(
                f"{r['rank']:>3} {r['name'][:24]:<24} score {show(r['score'], 1.0, 0):<14} "
                f"adjusted {show(r['adjusted_l_per_100km'], 1.0, 1, 'L/100 km'):<16} "
                f"cruise {show(r['cruise_share_time'], 100.0, 0, '%')}"
            )
        print(doc["comparability"]["summary"])
    else:
        _print_report(doc)
    return 0


def register(sub: Any) -> None:
    s = sub.add_parser("report", help="a driver, truck or fleet report, or the ranking, in manager units")
    s.add_argument("--fleet", required=True, help="fleet id or name")
    who = s.add_mutually_exclusive_group()
    who.add_argument("--driver", type=db_id, help="driver id (default: the fleet report)")
    who.add_argument("--truck", type=db_id, help="truck id")
    who.add_argument("--ranking", action="store_true", help="the fleet's ranking instead of a report")
    s.add_argument(
        "--from", dest="from_", type=time_value, help="period start, epoch s or ISO 8601 (no offset: fleet local time)"
    )
    s.add_argument("--to", type=time_value, help="period end, epoch s or ISO 8601 (no offset: fleet local time)")
    s.add_argument("--sort", choices=["adjusted_fuel", "score"], default="adjusted_fuel")
    s.add_argument("--include-assumed-mass", action="store_true", help="include nominal masses (marked assumed)")
    s.add_argument("--format", choices=["text", "json", "csv", "xlsx"], default="text")
    s.set_defaults(func=cmd_report)
