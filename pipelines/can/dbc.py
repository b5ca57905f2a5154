"""The project's FMS DBC (``fms.dbc``): loading with ``cantools`` and a frozen bit layout for decoding.

The DBC is written by the project from the public FMS-Standard parameter list (issue 11; no freely
licensed J1939 DBC exists). It covers the FMS parameter groups behind the FMS signals of thesis
Table 2-1 (§2.1.1) plus a few extras (gears, VDC2 accelerations, tachograph).

:func:`load_fms_dbc` returns a fresh ``cantools`` database (for encoding and as the per-frame
reference decoder). :func:`fms_layout` turns it into immutable :class:`MessageLayout` records keyed by
PGN, which the vectorised decoder and encoder use, so the bit positions live in the DBC only.

J1939 value ranges (J1939-71, restated in the FMS-Standard "not available / error" notes): for a
parameter of 1, 2 or 4 bytes, raw values up to ``0xFA``, ``0xFAFF``, ``0xFAFFFFFF`` are valid,
``0xFB..``–``0xFD..`` are reserved / parameter-specific indicators, ``0xFE..`` is an error and
``0xFF..`` not available. For an n-bit discrete field (n < 8) all ones is not available and all ones
minus one is an error (``10``/``11`` for the 2-bit switches).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import cantools
import cantools.database

from pipelines.can.frames import CanFrameError, pgn_of

#: the project-written FMS DBC shipped with the package
FMS_DBC_PATH: Path = Path(__file__).resolve().parent / "fms.dbc"


class DbcError(CanFrameError):
    """The DBC cannot be used for J1939 decoding (e.g. big-endian or non-extended messages)."""


@dataclass(frozen=True)
class J1939Limits:
    """Raw-value thresholds of one J1939 parameter by bit length.

    ``raw <= max_valid`` is a value; ``error_lo <= raw < na_lo`` is an error indicator; ``raw >= na_lo``
    is not available; anything between ``max_valid`` and ``error_lo`` is reserved / a parameter-specific
    indicator (dropped as well).
    """

    max_valid: int
    error_lo: int
    na_lo: int


def j1939_limits(length: int) -> J1939Limits:
    """J1939-71 valid / error / not-available raw ranges for a parameter of ``length`` bits.

    Raises
    ------
    DbcError
        for a length that is neither < 8 (discrete field) nor a whole number of bytes.
    """
    if 1 < length < 8:
        all_ones = (1 << length) - 1
        return J1939Limits(all_ones - 2, all_ones - 1, all_ones)
    if length >= 8 and length % 8 == 0:
        shift = length - 8
        return J1939Limits(((0xFA + 1) << shift) - 1, 0xFE << shift, 0xFF << shift)
    raise DbcError(f"signal length {length} bits: J1939 ranges are defined for 2-7 bit fields and whole bytes")


@dataclass(frozen=True)
class SignalLayout:
    """Where one parameter sits in the 8-byte payload (little-endian) and how it scales.

    ``physical = raw * scale + offset`` in the DBC unit; the ``n_bytes`` first payload bytes must be
    present (``dlc >= n_bytes``) for the value to exist.
    """

    name: str
    start_bit: int
    length: int
    scale: float
    offset: float
    unit: str
    limits: J1939Limits

    @property
    def n_bytes(self) -> int:
        return (self.start_bit + self.length + 7) // 8

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


@dataclass(frozen=True)
class MessageLayout:
    """One parameter group of the DBC: its PGN, name, the identifier used when encoding, signals."""

    pgn: int
    name: str
    frame_id: int
    signals: tuple[SignalLayout, ...]

    def signal(self, name: str) -> SignalLayout:
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(f"message {self.name} has no signal {name!r}; has {[s.name for s in self.signals]}")


def load_fms_dbc(path: str | Path | None = None) -> cantools.database.can.Database:
    """Load the FMS DBC (the project's ``fms.dbc`` by default) with ``cantools`` in strict mode.

    Each call returns a new database object, so callers may not affect each other.
    """
    db = cantools.database.load_file(str(path or FMS_DBC_PATH), database_format="dbc", strict=True)
    assert isinstance(db, cantools.database.can.Database)
    return db


def dbc_version(db: cantools.database.can.Database | None = None) -> str:
    """The DBC's ``VERSION`` string (``"haulwise-fms 1.0"`` for the shipped file), to record with decoded
    data so a re-decode after a DBC change can tell which trips are stale."""
    return str((db or load_fms_dbc()).version or "")


def layout_from_db(db: cantools.database.can.Database) -> dict[int, MessageLayout]:
    """Immutable bit layouts of every message in ``db``, keyed by PGN.

    Raises
    ------
    DbcError
        if a message is not a 29-bit extended frame, a signal is big-endian or signed, or two
        messages share a PGN.
    """
    out: dict[int, MessageLayout] = {}
    for msg in db.messages:
        if not msg.is_extended_frame:
            raise DbcError(f"message {msg.name} ({msg.frame_id:#x}) is not a 29-bit extended J1939 frame")
        pgn = int(pgn_of(msg.frame_id))
        if pgn in out:
            raise DbcError(f"messages {out[pgn].name} and {msg.name} share PGN {pgn:#06x}")
        sigs = []
        for s in msg.signals:
            if s.byte_order != "little_endian" or s.is_signed:
                raise DbcError(f"signal {msg.name}.{s.name}: J1939 parameters are unsigned little-endian")
            sigs.append(
                SignalLayout(
                    s.name,
                    int(s.start),
                    int(s.length),
                    float(s.scale),
                    float(s.offset),
                    s.unit or "",
                    j1939_limits(int(s.length)),
                )
            )
        out[pgn] = MessageLayout(pgn, msg.name, int(msg.frame_id), tuple(sigs))
    return out


@functools.cache
def fms_layout() -> Mapping[int, MessageLayout]:
    """Layouts of the shipped ``fms.dbc`` by PGN (parsed once; a read-only mapping of frozen records)."""
    return MappingProxyType(layout_from_db(load_fms_dbc()))
