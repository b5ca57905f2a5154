"""``haulwise import-can FILE`` and ``haulwise redecode TRIP``: CAN bus logs as trips, re-decoding raw frames.

Both call the ingest domain's CAN functions (:mod:`service.ingest.can`).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from service.cli.common import db_id, non_negative_int, time_value


def cmd_import_can(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipelines.can.logs import read_can_log_report
    from service.admin.service import truck
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.ingest.service import import_frames
    from service.params import parse_time
    from service.settings import get_settings

    start = parse_time(args.start, "--start")
    if start is None and Path(args.file).is_file():
        start = Path(args.file).stat().st_mtime  # only used for relative candump times, and then said
    frames, report = read_can_log_report(args.file, args.format, args.channel, start_s=start)
    if report.start_s is not None:
        import datetime as dt

        when = dt.datetime.fromtimestamp(report.start_s, dt.UTC).isoformat()
        how = "--start" if args.start else "the file's modification time; --start TIME overrides"
        print(f"import-can: the log's times are relative; first frame at {when} ({how})", file=sys.stderr)
    s = get_settings()
    with session_scope(get_engine()) as session:
        out = import_frames(
            session, truck(session, args.truck).id, frames, idle_gap_s=s.trip_idle_gap_s, tz=s.trip_timezone
        )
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
    from service.cli.common import get_engine
    from service.db import session_scope
    from service.errors import NotFound
    from service.ingest.service import enqueue_pipeline, redecode_trip
    from service.params import parse_id
    from service.trips.repository import get_trip

    with session_scope(get_engine()) as session:
        trip = get_trip(session, parse_id(args.trip, "trip"))
        if trip is None:
            raise NotFound(f"redecode: trip {args.trip} not found")
        out = redecode_trip(session, trip.id)
        if out["frames"] == 0:  # nothing stored raw: the trip came as decoded signals (a logger, replay)
            print(
                json.dumps({**out, "queued": False})
                if args.json
                else f"trip {trip.id}: no raw CAN frames stored, nothing to redecode (its signals came decoded); "
                "nothing queued"
            )
            return 0
        enqueue_pipeline(session, trip.id, trip.fleet_id)
    print(
        json.dumps(out)
        if args.json
        else f"trip {out['trip_id']}: {out['frames']} frames re-decoded with {out['dbc_version']} into "
        f"{out['samples']} samples; pipeline rerun queued"
    )
    return 0


def register(sub: Any) -> None:
    s = sub.add_parser("import-can", help="import a CAN bus log (candump/ASC/BLF/CSV/MF4) as a truck's trips")
    s.add_argument("file")
    s.add_argument("--truck", required=True, help="truck id or registration")
    s.add_argument("--format", choices=["candump", "asc", "blf", "csv", "mf4"], help="default: from the extension")
    s.add_argument("--channel", type=non_negative_int, help="only frames of this bus channel")
    s.add_argument(
        "--start",
        type=time_value,
        help="time of the first frame of a candump log with relative times (-t z/-t d); default: file mtime",
    )
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_import_can)
    s = sub.add_parser("redecode", help="rebuild a trip's signals from its stored raw CAN frames")
    s.add_argument("trip", type=db_id, help="trip id")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_redecode)
