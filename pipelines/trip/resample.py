"""Resampling raw logger signals onto a common 20 Hz grid (thesis §2.2.1).

The logger records every signal at its own rate (1–100 Hz, Table 2-1). Each signal is brought onto
one uniform grid with the interpolation its kind needs (:class:`pipelines.signals.Interp`: linear for
continuous quantities, previous-value for switches, counters and quantised totals). A grid point that
falls inside a gap of the raw samples longer than a threshold is marked invalid (NaN) — long gaps are
reported, never bridged silently.

Bad raw data is cleaned first and never mutated: non-finite timestamps or values are dropped,
samples are stably sorted (clock jumps backwards), duplicated timestamps keep the last value.
Very long holes in time (e.g. a clock jump forwards of hours) are cut out of the grid rather than
filled with millions of invalid samples: the grid is uniform within each *span* and spans are
concatenated (:func:`build_grid`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pipelines.signals import Interp, signal, to_si
from pipelines.trip import TripInputError
from pipelines.tripdata import RawTrip

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Grid:
    """A time grid: uniform at ``rate_hz`` within each span, spans concatenated in time order.

    Attributes
    ----------
    t_s : grid times, strictly increasing [s]
    rate_hz : sample rate within a span [Hz]
    span_starts : index of the first grid point of each span
    """

    t_s: FloatArray
    rate_hz: float
    span_starts: npt.NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@dataclass(frozen=True)
class Resampled:
    """Signals on a :class:`Grid`, converted to SI (:func:`pipelines.signals.to_si`).

    ``values[name]`` is NaN where the signal has no data or sits inside a gap longer than the
    threshold; ``gaps[name]`` lists those gaps as ``(t_start_s, t_end_s)`` of the raw samples.
    """

    grid: Grid
    values: Mapping[str, FloatArray]
    gaps: Mapping[str, tuple[tuple[float, float], ...]]

    def get(self, name: str) -> FloatArray | None:
        return self.values.get(name)


def clean_series(t_s: npt.ArrayLike, values: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Drop non-finite samples, sort stably by time, keep the last value of duplicated timestamps.

    Returns new arrays; the inputs are not modified.
    """
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if t.shape != v.shape or t.ndim != 1:
        raise TripInputError(f"t_s and values must be 1-D of equal length, got {t.shape} and {v.shape}")
    ok = np.isfinite(t) & np.isfinite(v)
    t, v = t[ok], v[ok]
    if t.size > 1 and np.any(np.diff(t) <= 0):
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        keep = np.ones(t.size, dtype=bool)
        keep[:-1] = t[1:] != t[:-1]  # last of each run of equal timestamps
        t, v = t[keep], v[keep]
    return t, v


def data_spans(series_t_s: Sequence[FloatArray], max_hole_s: float) -> list[tuple[float, float]]:
    """Time spans covered by any of the series, split at holes longer than ``max_hole_s`` [s].

    Each series contributes its own runs (split where its sample spacing exceeds ``max_hole_s``);
    the union of all runs, merged where they overlap or lie closer than ``max_hole_s``, is returned
    sorted. Works per series, so it is linear in the number of samples.
    """
    runs: list[tuple[float, float]] = []
    for t in series_t_s:
        if t.size == 0:
            continue
        cut = np.flatnonzero(np.diff(t) > max_hole_s)
        starts = np.concatenate(([t[0]], t[cut + 1]))
        ends = np.concatenate((t[cut], [t[-1]]))
        runs.extend(zip(starts.tolist(), ends.tolist(), strict=True))
    if not runs:
        return []
    runs.sort()
    merged = [list(runs[0])]
    for a, b in runs[1:]:
        if a - merged[-1][1] <= max_hole_s:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged]


def build_grid(spans: Sequence[tuple[float, float]], rate_hz: float = 20.0) -> Grid:
    """A grid at ``rate_hz`` [Hz] over each span ``(t0_s, t1_s)``, both ends included (thesis §2.2.1: 20 Hz).

    A span of a single instant gives one grid point.
    """
    if not rate_hz > 0:
        raise TripInputError(f"rate_hz must be > 0, got {rate_hz!r}")
    dt = 1.0 / rate_hz
    pieces = []
    starts = []
    n = 0
    for t0, t1 in spans:
        if t1 < t0:
            raise TripInputError(f"span end {t1!r} is before its start {t0!r}")
        k = int(np.floor((t1 - t0) / dt + 1e-9)) + 1
        starts.append(n)
        pieces.append(t0 + dt * np.arange(k))
        n += k
    t = np.concatenate(pieces) if pieces else np.empty(0)
    return Grid(t, float(rate_hz), np.asarray(starts, dtype=np.int64))


def resample_series(
    t_s: FloatArray, values: FloatArray, grid_t_s: FloatArray, kind: Interp, max_gap_s: float
) -> tuple[FloatArray, tuple[tuple[float, float], ...]]:
    """Interpolate one cleaned series onto ``grid_t_s`` (thesis §2.2.1).

    Parameters
    ----------
    t_s, values : strictly increasing sample times [s] and values (see :func:`clean_series`)
    grid_t_s : target times [s], increasing
    kind : ``LINEAR`` (``np.interp``) or ``PREVIOUS`` (hold the last sample at or before the grid time)
    max_gap_s : a grid point between two samples further apart than this [s] is NaN (gap not bridged)

    Returns
    -------
    values on the grid (NaN outside the samples' time range and inside long gaps) and the list of
    long gaps ``(t_start_s, t_end_s)``.
    """
    out = np.full(grid_t_s.shape, np.nan)
    if t_s.size == 0 or grid_t_s.size == 0:
        return out, ()
    inside = (grid_t_s >= t_s[0]) & (grid_t_s <= t_s[-1])
    if kind is Interp.LINEAR:
        out[inside] = np.interp(grid_t_s[inside], t_s, values)
    else:
        idx = np.searchsorted(t_s, grid_t_s[inside], side="right") - 1
        out[inside] = values[idx]
    gi = np.flatnonzero(np.diff(t_s) > max_gap_s)
    gaps = tuple((float(t_s[i]), float(t_s[i + 1])) for i in gi)
    if gi.size:
        lo = np.searchsorted(grid_t_s, t_s[gi], side="right")
        hi = np.searchsorted(grid_t_s, t_s[gi + 1], side="left")
        mark = np.zeros(grid_t_s.size + 1, dtype=np.int64)
        np.add.at(mark, lo, 1)
        np.add.at(mark, hi, -1)
        out[np.cumsum(mark[:-1]) > 0] = np.nan
    return out, gaps


def resample_trip(
    raw: RawTrip,
    names: Sequence[str],
    *,
    rate_hz: float = 20.0,
    max_gap_s: float = 2.0,
    max_hole_s: float = 300.0,
    span_signals: Sequence[str] | None = None,
) -> Resampled:
    """Resample the ``names`` signals of ``raw`` onto a common grid, converted to SI.

    Parameters
    ----------
    raw : the trip as sent by the logger (wire units)
    names : canonical signal names to resample (missing ones are simply absent from the result)
    rate_hz : grid rate [Hz] (thesis §2.2.1: 20 Hz)
    max_gap_s : a gap in a signal longer than this [s] is marked, not bridged. A signal's own sample
        spacing is allowed: the threshold used is ``max(max_gap_s, 2.5 / rate)`` for its native rate.
    max_hole_s : holes in time longer than this [s] (clock jumps) are cut out of the grid
    span_signals : signals whose times define the grid spans (default: all of ``names`` present)
    """
    cleaned: dict[str, tuple[FloatArray, FloatArray]] = {}
    for name in names:
        s = raw.get(name)
        if s is None:
            continue
        t, v = clean_series(s.t_s, s.values)
        if t.size:
            cleaned[name] = (t, to_si(name, v))
    span_src = [cleaned[n][0] for n in (span_signals or names) if n in cleaned and n != "ignition"]
    if not span_src:
        span_src = [c[0] for c in cleaned.values()]
    grid = build_grid(data_spans(span_src, max_hole_s), rate_hz)
    values: dict[str, FloatArray] = {}
    gaps: dict[str, tuple[tuple[float, float], ...]] = {}
    for name, (t, v) in cleaned.items():
        sig = signal(name)
        thr = max(max_gap_s, 2.5 / sig.rate_hz) if sig.rate_hz > 0 else np.inf
        values[name], gaps[name] = resample_series(t, v, grid.t_s, sig.interp, thr)
    return Resampled(grid, values, gaps)


def valid_runs(valid: BoolArray) -> npt.NDArray[np.int64]:
    """``(start, stop)`` index pairs (stop exclusive) of the runs of True in ``valid``, shape (k, 2)."""
    v = np.concatenate(([False], np.asarray(valid, dtype=bool), [False]))
    d = np.diff(v.astype(np.int8))
    return np.column_stack((np.flatnonzero(d == 1), np.flatnonzero(d == -1))).astype(np.int64)


def gap_intervals(grid: Grid, raw_gaps: Sequence[tuple[float, float]] = ()) -> list[dict[str, float]]:
    """The gap report: intervals ``{t_start_s, t_end_s}`` with no valid data, for the trip summary.

    Combines long gaps of the primary signal (``raw_gaps``) with holes cut out between grid spans.
    """
    out = [(float(a), float(b)) for a, b in raw_gaps]
    t = grid.t_s
    for i in grid.span_starts[1:]:
        out.append((float(t[i - 1]), float(t[i])))
    out.sort()
    return [{"t_start_s": a, "t_end_s": b} for a, b in out]


def bin_mean_series(t_s: npt.ArrayLike, values: npt.ArrayLike, grid_t_s: npt.ArrayLike) -> FloatArray:
    """Mean of the samples falling in each grid cell (±half a grid step around each grid time); NaN if none.

    For a signal logged faster than the grid (the 100 Hz phone accelerometer on the 20 Hz grid) this keeps
    every sample's information — linear interpolation would use 1 in 5 and its white noise would stay 2.2×
    larger — so averages over longer blocks reach the noise of all samples. ``grid_t_s`` must be increasing.
    """
    t, x = clean_series(t_s, values)
    g = np.asarray(grid_t_s, dtype=np.float64)
    out = np.full(g.size, np.nan)
    if g.size < 2 or t.size == 0:
        return out
    step = np.diff(g)
    half = 0.5 * np.minimum(np.concatenate((step[:1], step)), np.concatenate((step, step[-1:])))  # cell half-width
    j = np.clip(np.searchsorted(g, t), 1, g.size - 1)
    i = np.where(t - g[j - 1] <= g[j] - t, j - 1, j)  # nearest grid time
    ok = np.abs(t - g[i]) <= half[i]  # not across a hole cut out of the grid
    cnt = np.bincount(i[ok], minlength=g.size)
    s = np.bincount(i[ok], weights=x[ok], minlength=g.size)
    np.divide(s, cnt, out=out, where=cnt > 0)
    return out
