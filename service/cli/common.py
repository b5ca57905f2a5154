"""What every ``haulwise`` command shares: the one-line error boundary, argument types and the database check.

The rule (issue 18): a user mistake — a typo'd flag value, an unknown id, a wrong token, an unreachable
URL, an empty file, a backwards date range, a database that is missing or not migrated — prints ONE
line on stderr naming the problem and the fix, and exits 2. A traceback is shown only with ``--debug``
(anywhere on the command line) or ``HAULWISE_DEBUG=1``. Anything else (a bug) prints one line too,
exits 1, and asks for ``--debug``.

This module imports nothing heavy at import time: the argument types run while ``--help`` parses.
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import os
import sys
from typing import TYPE_CHECKING, NoReturn

if TYPE_CHECKING:
    from service.db import Engine

#: Exit codes: 0 ok, 1 the command ran but something failed or a bug, 2 a user mistake.
EXIT_MISTAKE = 2
EXIT_FAILED = 1


class CliError(Exception):
    """A user mistake found by the CLI itself: ``message`` names the problem and the fix."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class Parser(argparse.ArgumentParser):
    """``argparse`` with one-line errors: ``haulwise fit maps: argument --mass-band: … (see … --help)``."""

    def error(self, message: str) -> NoReturn:
        import re

        message = re.sub(r"^argument (\w+_cmd|cmd|COMMAND): ", "", message)
        message = re.sub(r"\b\w+_cmd\b|\bcmd\b", "COMMAND", message)
        self.exit(EXIT_MISTAKE, f"{self.prog}: {message} (see {self.prog} --help)\n")


# ---------------------------------------------------------------------------------------------------------
# argument types (argparse ``type=``): a bad value is a one-line usage error naming the flag


def db_id(text: str) -> int:
    """A database id: ASCII digits, 1..2^63-1."""
    if not (text.isascii() and text.isdigit()) or not 1 <= int(text) <= 2**63 - 1:
        raise argparse.ArgumentTypeError(f"expected an id (a whole number ≥ 1), got {text!r}")
    return int(text)


def positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number ≥ 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number ≥ 1, got {text!r}")
    return n


def non_negative_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number ≥ 0, got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number ≥ 0, got {text!r}")
    return n


def positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return x


def non_negative_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number ≥ 0, got {text!r}") from None
    if not (math.isfinite(x) and x >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number ≥ 0, got {text!r}")
    return x


def iso_date(text: str) -> dt.date:
    """A calendar day ``YYYY-MM-DD``."""
    try:
        return dt.date.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a date YYYY-MM-DD (e.g. 2016-09-05), got {text!r}") from None


def time_value(text: str) -> str:
    """Epoch seconds or an ISO 8601 date/time, checked here (the value is passed on as typed; the service
    converts it with :func:`service.params.parse_time`)."""
    try:
        t = float(text)
    except ValueError:
        try:
            d = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected epoch seconds or an ISO 8601 date/time (e.g. 2016-09-05 or 2016-09-05T08:00), got {text!r}"
            ) from None
        t = (d if d.tzinfo else d.replace(tzinfo=dt.UTC)).timestamp()
    if not (math.isfinite(t) and 0 <= t <= 253_402_300_799):
        raise argparse.ArgumentTypeError(f"time {text!r} is outside 1970-01-01 … 9999-12-31")
    return text


#: a plausible truck mass band [kg]: an empty truck is > 5 t, a road train < 100 t
MASS_BAND_LIMITS_KG = (1_000.0, 100_000.0)


def mass_band(text: str) -> tuple[float, float]:
    """``LO,HI`` in kg with ``LO < HI``, both within 1–100 t (``--mass-band 41800,42000``)."""
    parts = [p.strip() for p in text.split(",")]
    example = "e.g. --mass-band 38000,41000"
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected 'LO,HI' in kg ({example}), got {text!r}")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers 'LO,HI' in kg ({example}), got {text!r}") from None
    a, b = MASS_BAND_LIMITS_KG
    if not (math.isfinite(lo) and math.isfinite(hi) and a <= lo <= b and a <= hi <= b):
        raise argparse.ArgumentTypeError(f"masses are in kg between {a:.0f} and {b:.0f} ({example}), got {text!r}")
    if lo >= hi:
        raise argparse.ArgumentTypeError(f"LO must be below HI, got {text!r} (did you mean {parts[1]},{parts[0]}?)")
    return lo, hi


# ---------------------------------------------------------------------------------------------------------
# the database


def get_engine(url: str | None = None) -> Engine:
    """The configured database's engine, after checking it exists and is migrated (never creates a
    SQLite file: a missing one is a one-line error saying to run ``haulwise db upgrade``)."""
    from service.db import open_migrated

    return open_migrated(url)


# ---------------------------------------------------------------------------------------------------------
# the error boundary


def _first_line(exc: BaseException) -> str:
    text = str(getattr(exc, "orig", None) or exc).strip() or type(exc).__name__
    return text.splitlines()[0][:300]


def describe(exc: BaseException) -> tuple[int, str]:
    """(exit code, one line) for an exception a command raised."""
    from service.errors import HaulwiseError

    if isinstance(exc, CliError):
        return EXIT_MISTAKE, exc.message
    if isinstance(exc, HaulwiseError):
        return EXIT_MISTAKE, exc.message.splitlines()[0] if exc.message else exc.code
    from service.db import explain_database_error

    db_problem = explain_database_error(exc)
    if db_problem:
        return EXIT_MISTAKE, db_problem
    if type(exc).__module__.startswith("httpx"):
        import httpx

        if isinstance(exc, httpx.HTTPStatusError):
            r = exc.response
            return EXIT_MISTAKE, f"{r.request.method} {r.request.url} answered HTTP {r.status_code}: {r.text[:200]}"
        if isinstance(exc, httpx.TransportError):
            url = getattr(getattr(exc, "request", None), "url", "the service")
            return EXIT_MISTAKE, f"cannot reach {url}: {_first_line(exc)}; is `haulwise serve` running there?"
        if isinstance(exc, httpx.InvalidURL | httpx.UnsupportedProtocol):
            return EXIT_MISTAKE, f"bad URL: {_first_line(exc)} (expected e.g. http://127.0.0.1:8000)"
    if type(exc).__module__.startswith("alembic"):  # db upgrade/downgrade REVISION: an unknown revision
        return EXIT_MISTAKE, f"{_first_line(exc)} (`haulwise db current` shows where the database is; 'head' = latest)"
    if isinstance(exc, FileNotFoundError | IsADirectoryError | NotADirectoryError | PermissionError):
        name = exc.filename if exc.filename is not None else ""
        return EXIT_MISTAKE, f"{name}: {exc.strerror or exc}".lstrip(": ")
    if isinstance(exc, ValueError | KeyError | LookupError):
        return EXIT_MISTAKE, _first_line(exc)
    return EXIT_FAILED, f"internal error: {type(exc).__name__}: {_first_line(exc)} (--debug shows the traceback)"


def debug_requested(argv: list[str]) -> bool:
    return "--debug" in argv or os.environ.get("HAULWISE_DEBUG", "") not in ("", "0")


def report(prog: str, exc: BaseException) -> int:
    """Print the one line for ``exc`` on stderr; the exit code."""
    code, line = describe(exc)
    print(f"{prog}: {line}", file=sys.stderr)
    return code
