"""Raw trip data: per-signal sample series at native rates, and the long CSV trip format.

A :class:`RawTrip` is what the logger sent for one trip (thesis §2.1.2): for each Table 2-1 signal its
own timestamps (epoch seconds) and wire-unit values. It is the unit that the archive (MCAP), the
ingest replay, the emulator and the trip pipelines exchange.

Long CSV format (``time_s,signal,value``): one row per sample, epoch seconds, canonical signal
names; ``ignition`` rows with value 1/0 mark ignition on/off. Rows are sorted by signal then time
when written, and any order is accepted when read.
"""

from __future__ import annotations

import csv
import io
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pipelines.signals import SIGNALS

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SignalSeries:
    """Samples of one signal: ``t_s`` epoch seconds [s] (non-decreasing) and wire-unit ``values``."""

    t_s: FloatArray
    values: FloatArray

    def __post_init__(self) -> None:
        if self.t_s.shape != self.values.shape or self.t_s.ndim != 1:
            raise ValueError(
                f"t_s and values must be 1-D of equal length, got {self.t_s.shape} and {self.values.shape}"
            )

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def window(self, t0_s: float | None = None, t1_s: float | None = None) -> SignalSeries:
        """Samples with ``t0_s <= t < t1_s`` (either bound optional)."""
        lo = 0 if t0_s is None else int(np.searchsorted(self.t_s, t0_s, side="left"))
        hi = len(self) if t1_s is None else int(np.searchsorted(self.t_s, t1_s, side="left"))
        return SignalSeries(self.t_s[lo:hi], self.values[lo:hi])


@dataclass(frozen=True)
class RawTrip:
    """One trip's raw logger data plus identifying metadata.

    ``signals`` maps canonical signal name → :class:`SignalSeries`; ``ignition`` events are stored
    as the ``ignition`` signal (1 = on, 0 = off). ``meta`` holds free-form identifying fields
    (``truck``, ``driver``, ``trip_code``, ``weighbridge_mass_kg`` …).
    """

    signals: Mapping[str, SignalSeries]
    meta: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.signals) - set(SIGNALS))
        if unknown:
            raise KeyError(f"unknown signal(s) {unknown}; see pipelines.signals.SIGNAL_TABLE")

    @property
    def t_start_s(self) -> float:
        """Earliest timestamp over all signals [s]; NaN for an empty trip."""
        starts = [s.t_s[0] for s in self.signals.values() if len(s)]
        return float(min(starts)) if starts else float("nan")

    @property
    def t_end_s(self) -> float:
        """Latest timestamp over all signals [s]; NaN for an empty trip."""
        ends = [s.t_s[-1] for s in self.signals.values() if len(s)]
        return float(max(ends)) if ends else float("nan")

    @property
    def n_samples(self) -> int:
        return sum(len(s) for s in self.signals.values())

    def get(self, name: str) -> SignalSeries | None:
        """The series of ``name`` or ``None`` if the trip has no samples of it."""
        s = self.signals.get(name)
        return s if s is not None and len(s) else None


def from_columns(
    columns: Mapping[str, tuple[Iterable[float], Iterable[float]]], meta: Mapping[str, object] | None = None
) -> RawTrip:
    """Build a :class:`RawTrip` from ``{signal: (t_s, values)}``, sorting each signal by time (stable)."""
    out: dict[str, SignalSeries] = {}
    for name, (t, v) in columns.items():
        t_arr = np.asarray(t, dtype=np.float64)
        v_arr = np.asarray(v, dtype=np.float64)
        order = np.argsort(t_arr, kind="stable")
        out[name] = SignalSeries(t_arr[order], v_arr[order])
    return RawTrip(out, dict(meta or {}))


def write_long_csv(trip: RawTrip, path: str | Path | io.TextIOBase) -> None:
    """Write ``trip`` in the long CSV format (``time_s,signal,value``), values with ``repr`` precision."""
    if isinstance(path, str | Path):
        with open(path, "w", newline="") as fh:
            _write_long_rows(trip, fh)
    else:
        _write_long_rows(trip, path)


def _write_long_rows(trip: RawTrip, fh: typing.TextIO | io.TextIOBase) -> None:
    w = csv.writer(typing.cast(typing.TextIO, fh), lineterminator="\n")
    w.writerow(["time_s", "signal", "value"])
    for name in sorted(trip.signals):
        s = trip.signals[name]
        for t, v in zip(s.t_s.tolist(), s.values.tolist(), strict=True):
            w.writerow([repr(t), name, repr(v)])


def read_long_csv(path: str | Path | io.TextIOBase, meta: Mapping[str, object] | None = None) -> RawTrip:
    """Read a long CSV trip file; raises ``ValueError`` naming the line of a malformed row."""
    import pandas as pd

    try:
        df = pd.read_csv(path, dtype={"time_s": "float64", "signal": "string", "value": "float64"}, engine="c")
    except (ValueError, pd.errors.ParserError) as exc:
        raise ValueError(f"malformed long CSV trip file: {exc}") from exc
    missing = {"time_s", "signal", "value"} - set(df.columns)
    if missing:
        raise ValueError(f"long CSV trip file lacks column(s) {sorted(missing)}; header must be time_s,signal,value")
    unknown = sorted(set(df["signal"].dropna().unique()) - set(SIGNALS))
    if unknown:
        raise ValueError(f"long CSV trip file has unknown signal(s) {unknown}")
    cols: dict[str, tuple[FloatArray, FloatArray]] = {}
    for name, g in df.groupby("signal", sort=True):
        cols[str(name)] = (g["time_s"].to_numpy(np.float64), g["value"].to_numpy(np.float64))
    return from_columns(cols, meta)
