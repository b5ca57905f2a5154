"""Request values shared by every domain: database ids, id-or-name references, times and free text.

Client input never reaches SQL unchecked, so no value a client sends can make the database fail (a 5xx):

* :data:`Id` — every id the API takes in a path, a query or a body: an integer in ``1..2^63−1`` (the
  range of the BIGINT/INTEGER primary keys on PostgreSQL and SQLite). Beyond it is a 422 naming the
  parameter on both databases, instead of SQLite's ``OverflowError`` or PostgreSQL's out-of-range error.
* :func:`parse_ref` — "truck id or registration" style references: only ASCII digits are an id
  (``"²"`` or ``"١٢"`` are names, not numbers: ``str.isdigit`` is true for them but ``int`` fails), and an
  all-digit reference beyond the id range is a 422.
* :func:`check_text` / :data:`Name` — names and registrations: no control characters (a NUL byte is
  stored by SQLite and refused by PostgreSQL), so both databases answer the same clear 422.
* :func:`parse_time` — epoch seconds or ISO 8601, finite and within years 1970–9999.
"""

from __future__ import annotations

import datetime as dt
import math
import unicodedata
from collections.abc import Callable
from typing import Annotated, Any
from zoneinfo import ZoneInfo

from pydantic import AfterValidator, Field

from service.errors import Unprocessable, echo

#: The largest id the databases store (signed 64-bit).
MAX_ID = 2**63 - 1
#: Epoch seconds accepted for times: 1970-01-01 … 9999-12-31 (what ISO 8601 and ``datetime`` can show).
MAX_EPOCH_S = 253_402_300_799.0

#: A database id (path, query or body): 1..2^63−1.
Id = Annotated[int, Field(ge=1, le=MAX_ID, description="database id, 1..2^63-1")]
#: A row offset for paging: 0..2^63−1.
Offset = Annotated[int, Field(ge=0, le=MAX_ID, description="rows to skip")]


def _control_character(value: str) -> int | None:
    """Index of the first control character (Unicode category Cc, e.g. NUL, newline) in ``value``."""
    for i, ch in enumerate(value):
        if unicodedata.category(ch) == "Cc":
            return i
    return None


def check_text(field: str, value: str, *, max_length: int = 200, allow_empty: bool = False) -> str:
    """``value`` stripped; 422 naming ``field`` when it is empty, too long or holds a control character."""
    i = _control_character(value)
    if i is not None:
        raise Unprocessable(
            f"{field}: must not contain control characters; found {value[i]!r} at index {i}",
            details=[{"field": field, "index": i, "reason": "control character"}],
        )
    out = value.strip()
    if not out and not allow_empty:
        raise Unprocessable(f"{field}: must not be empty", details=[{"field": field, "reason": "empty"}])
    if len(out) > max_length:
        raise Unprocessable(
            f"{field}: at most {max_length} characters, got {len(out)}",
            details=[{"field": field, "reason": f"longer than {max_length} characters"}],
        )
    return out


def _no_control_characters(value: str) -> str:
    i = _control_character(value)
    if i is not None:
        raise ValueError(f"must not contain control characters; found {value[i]!r} at index {i}")
    return value


#: A name, registration or other short label: 1..200 characters, no control characters.
Name = Annotated[str, Field(min_length=1, max_length=200), AfterValidator(_no_control_characters)]
#: A registration: 1..64 characters, no control characters.
Registration = Annotated[str, Field(min_length=1, max_length=64), AfterValidator(_no_control_characters)]
#: A free label (a token's name): 0..200 characters, no control characters.
Label = Annotated[str, Field(max_length=200), AfterValidator(_no_control_characters)]
#: A reference to an object by id or by name (``"12"`` or ``"HW16 ABC"``): 1..200 characters.
Ref = Annotated[
    str,
    Field(min_length=1, max_length=200, description="id (ASCII digits) or name"),
    AfterValidator(_no_control_characters),
]


def is_ascii_digits(value: str) -> bool:
    """True for a non-empty string of ASCII ``0``–``9`` only (unlike ``str.isdigit``, which accepts ``"²"``)."""
    return value.isascii() and value.isdigit()


def parse_id(value: str | int, field: str) -> int:
    """An id from a string of ASCII digits (or an int) within 1..2^63−1; 422 naming ``field`` otherwise."""
    if isinstance(value, bool):
        raise Unprocessable(f"{field}: expected an id, got {value!r}")
    if isinstance(value, int):
        n = value
    elif is_ascii_digits(value):
        n = int(value)
    else:
        raise Unprocessable(
            f"{field}: expected an id of ASCII digits, got {echo(value)}",
            details=[{"field": field, "reason": "not an id"}],
        )
    if not 1 <= n <= MAX_ID:
        raise Unprocessable(
            f"{field}: ids are 1..2^63-1, got {echo(str(n))}", details=[{"field": field, "reason": "id out of range"}]
        )
    return n


def parse_ref(value: str | int, field: str) -> int | str:
    """An id-or-name reference: ASCII digits → the id (422 beyond 1..2^63−1), anything else → the name.

    Names are checked like :func:`check_text` (no control characters), so a NUL byte is a 422 on
    both databases.
    """
    if isinstance(value, int) and not isinstance(value, bool):
        return parse_id(value, field)
    text = str(value)
    if is_ascii_digits(text):
        return parse_id(text, field)
    return check_text(field, text)


def parse_ids(value: str | None, field: str) -> list[int] | None:
    """Comma-separated ids (``"3,5"``) → ``[3, 5]``; ``None``/empty → None; 422 naming ``field`` otherwise."""
    if not value:
        return None
    parts = [p.strip() for p in value.split(",") if p.strip()]
    if not all(is_ascii_digits(p) for p in parts):
        raise Unprocessable(
            f"query parameter '{field}': expected comma-separated ids, got {echo(value)}",
            details=[{"parameter": field, "reason": "not integers"}],
        )
    return [parse_id(p, f"query parameter '{field}'") for p in parts]


def parse_time(value: str | float | None, name: str, local_zone: Callable[[], str] | None = None) -> float | None:
    """Epoch seconds or ISO 8601 date/time → epoch seconds; 422 naming ``name``. A date or time without an
    offset is in the zone ``local_zone()`` names (the reports: the fleet's, so ``2025-03-01`` is its local
    midnight), else UTC.

    Times must be finite and within 1970-01-01 … 9999-12-31 (``nan``, ``inf`` and ``1e300`` are refused:
    they would break ISO formatting and the period arithmetic downstream).
    """
    if value is None or value == "":
        return None
    t: float | None
    if isinstance(value, int | float) and not isinstance(value, bool):
        t = float(value)
    else:
        text = str(value)
        try:
            t = float(text)
        except ValueError:
            t = None
        if t is None:
            try:
                d = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
            except ValueError:
                raise Unprocessable(
                    f"query parameter '{name}': {echo(text)} is neither epoch seconds nor ISO 8601",
                    details=[{"parameter": name, "reason": "expected epoch seconds or ISO 8601"}],
                ) from None
            if d.tzinfo is None:
                d = d.replace(tzinfo=ZoneInfo(local_zone()) if local_zone is not None else dt.UTC)
            t = d.timestamp()
    if not (math.isfinite(t) and 0.0 <= t <= MAX_EPOCH_S):
        raise Unprocessable(
            f"query parameter '{name}': {echo(str(value))} is outside 1970-01-01 … 9999-12-31 "
            f"(epoch 0..{MAX_EPOCH_S:.0f} s)",
            details=[{"parameter": name, "reason": "time out of range"}],
        )
    return t


def _iso(t: float) -> str:
    return dt.datetime.fromtimestamp(t, dt.UTC).isoformat().replace("+00:00", "Z")


def check_period(
    from_s: float | None,
    to_s: float | None,
    from_name: str = "from",
    to_name: str = "to",
    *,
    allow_equal: bool = False,
) -> tuple[float | None, float | None]:
    """The one rule for time ranges (issue 18), in the API and the CLI alike: a backwards range is a 422
    naming both bounds (``to`` must be after ``from``; equal bounds only where ``allow_equal``, e.g. the
    closed sample window). Either bound may be open (None)."""
    if from_s is None or to_s is None or to_s > from_s or (allow_equal and to_s == from_s):
        return from_s, to_s
    what = "at or after" if allow_equal else "after"
    raise Unprocessable(
        f"backwards time range: '{to_name}' ({_iso(to_s)}) must be {what} '{from_name}' ({_iso(from_s)}); swap them",
        details=[
            {"parameter": from_name, "value": _iso(from_s), "reason": f"after '{to_name}'"},
            {"parameter": to_name, "value": _iso(to_s), "reason": f"must be {what} '{from_name}'"},
        ],
    )


def _finite_json(value: Any, path: str = "") -> Any:
    """Reject NaN/inf and integers beyond 64 bits anywhere in a JSON value (``json.loads`` accepts ``NaN``,
    PostgreSQL's json does not; a 400-digit integer overflows every float conversion downstream)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{path or 'value'}: must be a finite number, got {value!r}")
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_ID:
        raise ValueError(f"{path or 'value'}: integers are at most 2^63-1 in magnitude")
    if isinstance(value, dict):
        for k, v in value.items():
            _finite_json(v, f"{path}.{k}" if path else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _finite_json(v, f"{path}[{i}]")
    return value


#: A JSON object whose numbers are all finite (free-form bodies: GeoJSON, truck-spec overrides).
JsonObject = Annotated[dict[str, Any], AfterValidator(_finite_json)]
