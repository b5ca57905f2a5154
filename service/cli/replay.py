"""``haulwise replay FILE``: post a long-CSV or MCAP trip to a running service as a logger would."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from service.cli.common import non_negative_int, positive_float
from service.cli.output import emit


def cmd_replay(args: argparse.Namespace) -> int:
    from pipelines.packets import packetize
    from service.loggerclient import LoggerClient

    path = Path(args.file)
    if not path.exists():
        print(f"replay: file {path} does not exist", file=sys.stderr)
        return 2
    if path.suffix.lower() == ".mcap":
        from pipelines.archive import read_archive

        trip = read_archive(path)
    else:
        from pipelines.tripdata import read_long_csv

        trip = read_long_csv(path)
    packets = packetize(trip, args.packet_s, first_seq=args.first_seq)
    with LoggerClient(
        args.url, args.device_key, max_retries=args.max_retries, encoding=args.encoding, compress=args.gzip
    ) as client:
        rep = client.send_all(packets)
    out = {
        "packets": len(packets),
        "accepted": rep.accepted,
        "duplicate": rep.duplicate,
        "rejected": rep.rejected,
        "gave_up": rep.gave_up,
        "retries": rep.retries,
        "samples": rep.samples,
    }
    emit(out, args.json, " ".join(f"{k}={v}" for k, v in out.items()))
    for r in rep.rejections[:10]:
        print(f"rejected seq {r.get('seq')}: HTTP {r.get('status')} {r.get('message')}", file=sys.stderr)
    return 1 if rep.rejected or rep.gave_up else 0


def register(sub: Any) -> None:
    s = sub.add_parser("replay", help="post a trip file to a running service as a logger would")
    s.add_argument("file", help="long CSV (time_s,signal,value) or .mcap trip archive")
    s.add_argument("--url", required=True, help="service base URL, e.g. http://127.0.0.1:8000")
    s.add_argument("--device-key", required=True)
    s.add_argument("--packet-s", type=positive_float, default=10.0, help="seconds of data per packet")
    s.add_argument("--first-seq", type=non_negative_int, default=0)
    s.add_argument("--max-retries", type=non_negative_int, default=8)
    s.add_argument("--encoding", choices=["msgpack", "json"], default="msgpack")
    s.add_argument("--gzip", action="store_true")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_replay)
