"""The ``haulwise`` command: one thin module per command group, each calling the service's use cases.

Building the parser imports nothing heavy (no numpy, SQLAlchemy or FastAPI), so ``haulwise --help`` and
``haulwise COMMAND --help`` answer at once; a command imports what it needs when it runs. Every command
parses its arguments, calls the same use-case functions the HTTP API and the worker call, and prints
human output or ``--json``. Exit codes: 0 ok, 1 the command ran but something failed (rejections,
failed trips, a map without data), 2 bad input (with the reason on stderr).

=============================  ==========================================
module                         commands
=============================  ==========================================
:mod:`service.cli.serve`       ``serve``, ``worker``, ``db``
:mod:`service.cli.admin`       ``admin …``
:mod:`service.cli.replay`      ``replay``
:mod:`service.cli.fleet`       ``simulate-fleet``
:mod:`service.cli.pipeline`    ``pipeline run|show``
:mod:`service.cli.report`      ``report`` (driver / truck / fleet report, ranking)
:mod:`service.cli.can`         ``import-can``, ``redecode``
:mod:`service.cli.lifecycle`   ``lifecycle purge|restore``
:mod:`service.cli.geofences`   ``geofences import-osm|propose|list``
:mod:`service.cli.maps`        ``fit maps``
:mod:`service.cli.drivermodel` ``drivermodel simulate|fit|sweep|cycles``, ``whatif``
:mod:`service.cli.reports`     ``reports rebuild-rollup``
=============================  ==========================================
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from service.cli import (
    admin,
    can,
    drivermodel,
    fleet,
    geofences,
    lifecycle,
    maps,
    pipeline,
    replay,
    report,
    reports,
    serve,
)
from service.cli.common import Parser, debug_requested
from service.cli.common import report as report_error

#: the command groups, in the order of ``haulwise --help``
GROUPS = (serve, admin, replay, fleet, pipeline, report, can, lifecycle, geofences, maps, drivermodel, reports)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="haulwise",
        description="Haulwise fleet telematics analytics. A mistake prints one line and exits 2; "
        "--debug (anywhere) shows the traceback instead.",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; every exception ends as one line on stderr (exit 2 for a mistake, 1 for a bug)
    unless ``--debug`` is given (anywhere on the line) or ``HAULWISE_DEBUG=1``."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    debug = debug_requested(args_list)
    args_list = [a for a in args_list if a != "--debug"]
    args = build_parser().parse_args(args_list)
    prog = " ".join(["haulwise", args.cmd, *(v for k, v in vars(args).items() if k.endswith("_cmd") and v)])
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # `haulwise … | head`: the reader left; not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if debug:
            raise
        return report_error(prog, exc)
