"""``haulwise reports rebuild-rollup``: rebuild the per-driver-per-day report rollup (:mod:`service.reports.rollup`)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from service.cli.common import db_id


def cmd_rebuild_rollup(args: argparse.Namespace) -> int:
    from service.db import get_engine, session_scope
    from service.reports.service import rebuild_rollup

    with session_scope(get_engine()) as session:
        out = rebuild_rollup(session, args.fleet)
    if args.json:
        print(json.dumps({"fleets": {str(k): v for k, v in out.items()}}))
    else:
        for fid, n in out.items():
            print(f"fleet {fid}: {n} rollup rows")
    return 0


def register(sub: Any) -> None:
    s = sub.add_parser("reports", help="report maintenance: rebuild the per-driver-per-day rollup")
    rs = s.add_subparsers(dest="reports_cmd", required=True)
    p = rs.add_parser("rebuild-rollup", help="rebuild the report rollup from the trips' stored aggregates")
    p.add_argument("--fleet", type=db_id, help="fleet id (default: every fleet)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_rebuild_rollup)
