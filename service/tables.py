"""Wide tables for spreadsheet exports (CSV and XLSX): one row per driver, truck or trip.

A row is a mapping of column → cell. A cell that is a report ``Figure`` (``{"value", "status", "reason",
"unit"}``) is written as its value, with the unit in the column header; a missing figure is written as
``not measured`` (never 0), and a figure that is assumed or estimated gets a ``<column> status`` column next
to it. Shares (unit ``fraction``) are written in percent. Nested mappings of figures become
``<column>.<key>`` columns; lists (histograms) are left out.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Literal

ExportFormat = Literal["json", "csv", "xlsx"]
EXPORT_FORMATS: tuple[str, ...] = ("json", "csv", "xlsx")
NOT_MEASURED = "not measured"
XLSX_MEDIA_TYPE = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet"


def is_figure(x: Any) -> bool:
    return isinstance(x, Mapping) and {"value", "status", "unit"} <= set(x)


def _unit(u: str) -> str:
    return "%" if u == "fraction" else u


def flatten(row: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Column → cell (figures kept as figures), nested mappings joined with dots, lists dropped."""
    out: dict[str, Any] = {}
    for k, v in row.items():
        key = f"{prefix}{k}"
        if is_figure(v) or v is None or isinstance(v, str | int | float | bool):
            out[key] = v
        elif isinstance(v, Mapping):
            out |= flatten(v, key + ".")
    return out


def table(rows: Iterable[Mapping[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """Header and rows of the wide table of ``rows`` (see the module docstring)."""
    flat = [flatten(r) for r in rows]
    cols: list[str] = []
    seen: set[str] = set()
    for r in flat:
        for k in r:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    units: dict[str, str] = {}
    flagged: set[str] = set()
    for r in flat:
        for k, v in r.items():
            if is_figure(v):
                units.setdefault(k, _unit(str(v["unit"])))
                if v["status"] in ("assumed", "estimated"):
                    flagged.add(k)
    header: list[str] = []
    for k in cols:
        header.append(f"{k} [{units[k]}]" if units.get(k) and units[k] not in ("", "count") else k)
        if k in flagged:
            header.append(f"{k} status")
    out: list[list[Any]] = []
    for r in flat:
        line: list[Any] = []
        for k in cols:
            c: Any = r.get(k)
            if is_figure(c):
                val = c["value"]
                if val is None:
                    line.append(NOT_MEASURED)
                else:
                    line.append(100.0 * float(val) if c["unit"] == "fraction" else val)
            else:
                line.append("" if c is None else c)
            if k in flagged:
                line.append(c["status"] if is_figure(c) else "")
        out.append(line)
    return header, out


def to_csv(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def to_xlsx(header: Sequence[str], rows: Iterable[Sequence[Any]], sheet: str = "export") -> bytes:
    """An XLSX workbook with one sheet: bold header row, frozen, numbers as numbers."""
    from openpyxl import Workbook
    from openpyxl.styles import Font

    wb = Workbook()
    ws: Any = wb.active
    assert ws is not None
    ws.title = sheet[:31]
    ws.append(list(header))
    for c in ws[1]:
        c.font = Font(bold=True)
    for r in rows:
        ws.append(list(r))
    ws.freeze_panes = "A2"
    buf = io.BytesIO()
    wb.save(buf)
    return buf.getvalue()


def export(rows: Iterable[Mapping[str, Any]], fmt: str, sheet: str) -> tuple[bytes, str]:
    """``(body, media type)`` of ``rows`` as CSV or XLSX."""
    header, body = table(rows)
    if fmt == "xlsx":
        return to_xlsx(header, body, sheet), XLSX_MEDIA_TYPE
    return to_csv(header, body).encode(), "text/csv; charset=utf-8"
