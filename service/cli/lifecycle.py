"""``haulwise lifecycle purge|restore``: retention of archived raw samples (:mod:`service.retention.service`)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from service.cli.common import db_id, non_negative_float

#: service.retention.service.DEFAULT_RETENTION_DAYS (kept here so ``--help`` imports nothing; tested equal)
DEFAULT_RETENTION_DAYS = 90.0


def cmd_purge(args: argparse.Namespace) -> int:
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.retention.service import purge_archived_samples, retention_days_default

    days = args.older_than_days if args.older_than_days is not None else retention_days_default()
    with session_scope(get_engine()) as session:
        rep = purge_archived_samples(session, older_than_days=days, dry_run=args.dry_run, verify=not args.no_verify)
    if args.json:
        print(json.dumps(rep.as_dict()))
    else:
        verb = "would delete" if rep.dry_run else "deleted"
        print(
            f"{verb} {rep.samples_deleted} samples in {rep.blocks_deleted} blocks of {len(rep.trips_purged)} "
            f"archived trips older than {days:g} days"
        )
        for tid, why in rep.skipped.items():
            print(f"  kept trip {tid}: {why}", file=sys.stderr)
    return 0


def cmd_restore(args: argparse.Namespace) -> int:
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.params import parse_id
    from service.retention.service import restore_trip

    with session_scope(get_engine()) as session:
        out = restore_trip(session, parse_id(args.trip, "trip"), uri=args.archive)
    print(
        json.dumps(out)
        if args.json
        else f"trip {out['trip_id']}: restored {out['samples']} samples in {out['blocks']} blocks "
        f"from {out['archive_uri']}"
    )
    return 0


def register(sub: Any) -> None:
    s = sub.add_parser("lifecycle", help="retention of archived raw samples; restore a trip from its archive")
    ls = s.add_subparsers(dest="lifecycle_cmd", required=True)
    p = ls.add_parser("purge", help="delete raw sample blocks of archived trips older than the retention period")
    p.add_argument(
        "--older-than-days",
        type=non_negative_float,
        help=f"days; 0 = every archived trip (default {DEFAULT_RETENTION_DAYS:g}, HAULWISE_RAW_RETENTION_DAYS)",
    )
    p.add_argument("--dry-run", action="store_true", help="report what would be deleted")
    p.add_argument("--no-verify", action="store_true", help="skip opening each archive before deleting")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_purge)
    r = ls.add_parser("restore", help="write a trip's raw samples back from its MCAP archive")
    r.add_argument("trip", type=db_id, help="trip id")
    r.add_argument("--archive", help="archive path or URL (default: the trip's archive_uri)")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_restore)
