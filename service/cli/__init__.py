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
    serve,
)

#: the command groups, in the order of ``haulwise --help``
GROUPS = (serve, admin, replay, fleet, pipeline, report, can, lifecycle, geofences, maps, drivermodel)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="haulwise", description="Haulwise fleet telematics analytics")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from service.errors import HaulwiseError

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
