"""The ``haulwise`` command: serve, worker, db, admin, replay and the analysts' subcommands."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

from service.errors import HaulwiseError


def _print(obj: dict[str, Any], as_json: bool, human: str | None = None) -> None:
    if as_json:
        print(json.dumps(obj, indent=None, default=str))
    else:
        print(human if human is not None else "\n".join(f"{k}: {v}" for k, v in obj.items()))


def _with_session(fn: Callable[..., dict[str, Any]]) -> Callable[[argparse.Namespace], dict[str, Any]]:
    def run(args: argparse.Namespace) -> dict[str, Any]:
        from service.db import get_engine, session_scope

        with session_scope(get_engine()) as session:
            return fn(session, args)

    return run


# -- serve / worker / db -------------------------------------------------------------------------------


def cmd_serve(args: argparse.Namespace) -> int:
    from service import server
    from service.observability import configure_logging
    from service.settings import get_settings

    s = get_settings()
    configure_logging(s.log_level, s.log_json)
    server.run(args.host, args.port, args.workers)  # header/connection limits: service/server.py
    return 0


def cmd_worker(args: argparse.Namespace) -> int:
    from service.worker import run_worker

    return run_worker(concurrency=args.concurrency, once=args.once, poll_s=args.poll_s)


def cmd_db(args: argparse.Namespace) -> int:
    from service import migrate
    from service.db import get_engine
    from service.settings import get_settings

    url = get_settings().database_url
    if args.db_cmd == "upgrade":
        migrate.upgrade(url, args.revision)
    elif args.db_cmd == "downgrade":
        migrate.downgrade(url, args.revision)
    elif args.db_cmd == "check":
        migrate.check(url)
    current = migrate.current_revision(get_engine(url))
    print(f"database {url.split('@')[-1]} at revision {current} (head {migrate.head_revision()})")
    return 0


# -- admin ---------------------------------------------------------------------------------------------


def _admin(args: argparse.Namespace) -> int:
    from service.admin import service as svc

    def run(session: Any, a: argparse.Namespace) -> dict[str, Any]:
        match a.admin_cmd:
            case "create-fleet":
                return svc.create_fleet(session, a.name)
            case "create-truck":
                spec = json.loads(a.spec) if a.spec else None
                return svc.create_truck(session, a.fleet, a.registration, spec)
            case "create-driver":
                return svc.create_driver(session, a.fleet, a.name, a.card_id)
            case "assign-driver":
                from service.trips.endpoints import parse_time

                return svc.assign_driver(session, a.truck, a.driver, parse_time(a.from_, "--from"))
            case "create-device":
                return svc.create_device(session, a.truck)
            case "create-token":
                return svc.create_token(session, a.fleet, a.role, a.name or "")
            case "revoke-token":
                return svc.revoke_token(session, a.token_id)
            case "revoke-device":
                return svc.revoke_device(session, a.device_id)
            case "set-mass":
                return svc.set_weighbridge_mass(session, a.trip_id, a.mass_kg)
            case "show-fleet":
                return svc.list_fleet(session, a.fleet)
        raise AssertionError(a.admin_cmd)

    out = _with_session(run)(args)
    human = None
    if "secret" in out:
        human = "\n".join(f"{k}: {v}" for k, v in out.items() if k != "secret")
        human += f"\nsecret (shown once, store it now): {out['secret']}"
    _print(out, args.json, human)
    return 0


# -- replay --------------------------------------------------------------------------------------------


def cmd_replay(args: argparse.Namespace) -> int:
    from pathlib import Path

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
    _print(out, args.json, " ".join(f"{k}={v}" for k, v in out.items()))
    for r in rep.rejections[:10]:
        print(f"rejected seq {r.get('seq')}: HTTP {r.get('status')} {r.get('message')}", file=sys.stderr)
    return 1 if rep.rejected or rep.gave_up else 0


# -- parser --------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="haulwise", description="Haulwise fleet telematics analytics")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    s = sub.add_parser("serve", help="run the HTTP API")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--workers", type=int, default=1, help="API processes")
    s.set_defaults(func=cmd_serve)

    s = sub.add_parser("worker", help="run background jobs (pipelines, fits, simulations)")
    s.add_argument("--concurrency", type=int, default=1, help="jobs run at once by this worker")
    s.add_argument("--once", action="store_true", help="exit when the queue is empty")
    s.add_argument("--poll-s", type=float, default=1.0, help="idle polling interval [s]")
    s.set_defaults(func=cmd_worker)

    s = sub.add_parser("db", help="database migrations")
    dbs = s.add_subparsers(dest="db_cmd", required=True)
    x = dbs.add_parser("upgrade", help="apply migrations")
    x.add_argument("revision", nargs="?", default="head")
    x = dbs.add_parser("downgrade", help="revert migrations")
    x.add_argument("revision", nargs="?", default="base")
    dbs.add_parser("current", help="show the current revision")
    dbs.add_parser("check", help="fail if models and migrations drifted")
    s.set_defaults(func=cmd_db)

    s = sub.add_parser("admin", help="create fleets, trucks, drivers, devices and tokens")
    adm = s.add_subparsers(dest="admin_cmd", required=True)

    def a(name: str, help_: str) -> argparse.ArgumentParser:
        x = adm.add_parser(name, help=help_)
        x.add_argument("--json", action="store_true", help="machine-readable output")
        return x

    a("create-fleet", "create a fleet").add_argument("name")
    x = a("create-truck", "create a truck")
    x.add_argument("--fleet", required=True)
    x.add_argument("--registration", required=True)
    x.add_argument("--spec", help="JSON object of TruckSpec overrides")
    x = a("create-driver", "create a driver")
    x.add_argument("--fleet", required=True)
    x.add_argument("--name", required=True)
    x.add_argument("--card-id")
    x = a("assign-driver", "assign a driver to a truck from a time on")
    x.add_argument("--truck", required=True)
    x.add_argument("--driver", required=True)
    x.add_argument("--from", dest="from_", help="epoch s or ISO 8601 (default now)")
    a("create-device", "register a logger; prints its key once").add_argument("--truck", required=True)
    x = a("create-token", "create a user token; prints it once")
    x.add_argument("--fleet", help="fleet id or name (omit for a global admin)")
    x.add_argument("--role", required=True, choices=["manager", "analyst", "admin"])
    x.add_argument("--name")
    a("revoke-token", "revoke a user token").add_argument("token_id", type=int)
    a("revoke-device", "revoke a device key").add_argument("device_id", type=int)
    x = a("set-mass", "record a trip's weighbridge mass")
    x.add_argument("trip_id", type=int)
    x.add_argument("mass_kg", type=float)
    a("show-fleet", "show a fleet's trucks and drivers").add_argument("fleet")
    s.set_defaults(func=_admin)

    s = sub.add_parser("replay", help="post a trip file to a running service as a logger would")
    s.add_argument("file", help="long CSV (time_s,signal,value) or .mcap trip archive")
    s.add_argument("--url", required=True, help="service base URL, e.g. http://127.0.0.1:8000")
    s.add_argument("--device-key", required=True)
    s.add_argument("--packet-s", type=float, default=10.0, help="seconds of data per packet")
    s.add_argument("--first-seq", type=int, default=0)
    s.add_argument("--max-retries", type=int, default=8)
    s.add_argument("--encoding", choices=["msgpack", "json"], default="msgpack")
    s.add_argument("--gzip", action="store_true")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_replay)

    from service import commands

    commands.register_all(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HaulwiseError as exc:
        print(f"haulwise: {exc.message}", file=sys.stderr)
        for d in exc.details[:10]:
            print(f"  {d}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, KeyError) as exc:
        print(f"haulwise: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
