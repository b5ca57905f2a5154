"""``haulwise serve``, ``haulwise worker`` and ``haulwise db``: the processes and the migrations."""

from __future__ import annotations

import argparse
from typing import Any

from service.cli.common import CliError, positive_float, positive_int


def check_port_free(host: str, port: int) -> None:
    """A :class:`CliError` naming the port when another process listens on it (before the app starts)."""
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        raise CliError(f"--host {host!r}: {exc.strerror or exc}") from None
    family, _t, _p, _c, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(addr)
        except OSError as exc:
            raise CliError(
                f"cannot listen on {host}:{port}: {exc.strerror or exc} (another server? `make stop`, "
                "or choose another --port)"
            ) from None


def cmd_serve(args: argparse.Namespace) -> int:
    from service import server
    from service.observability import configure_logging
    from service.settings import get_settings

    check_port_free(args.host, args.port)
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


def register(sub: Any) -> None:
    s = sub.add_parser("serve", help="run the HTTP API")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--workers", type=positive_int, default=1, help="API processes")
    s.set_defaults(func=cmd_serve)

    s = sub.add_parser("worker", help="run background jobs (pipelines, fits, simulations)")
    s.add_argument("--concurrency", type=positive_int, default=1, help="jobs run at once by this worker")
    s.add_argument("--once", action="store_true", help="exit when the queue is empty")
    s.add_argument("--poll-s", type=positive_float, default=1.0, help="idle polling interval [s]")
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
