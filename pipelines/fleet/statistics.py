"""Driver statistics over multiple journeys (thesis §2.3.4, Table 2-8, Figs 2-30…2-38).

"Journey data has been amassed over a significant period of time for each driver ... any differences in routes
or duties should average out over time, leaving the underlying driver behaviour in the statistics" (§2.3.4).
This module computes those figures from 20 Hz samples (arrays in, frozen dataclasses out):

* gross-mass statistics — mean, median, mode, σ (Table 2-8) — and the heteroscedastic (Welch) t-test
  between two drivers (the thesis reports "a t-value of 0.0027 ... significantly different": that number is
  the test's p-value, which is what :class:`WelchTest` calls ``p_value``);
* Group A shares of engine-on time (Fig 2-31) and Group B shares of non-stationary time (Fig 2-32);
* PDFs of speed given non-zero speed (Fig 2-33), acceleration (Fig 2-34), pedal position given non-zero
  pedal (Fig 2-35), the bivariate speed × pedal PDF given non-zero pedal (Fig 2-36), and cruise-control use
  against speed and acceleration given non-zero speed (Figs 2-37/2-38; their area is the cruise share,
  not 1, as the thesis notes);
* harsh acceleration and braking events per 100 km, and idle (stationary, engine on) time — Haulwise
  additions for fleet managers.

Bin edges and thresholds are those of :mod:`pipelines.fleet.report_aggregates`, so a report assembled from
persisted per-trip aggregates and these direct computations agree.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import stats

from pipelines.fleet.report_aggregates import (
    ACCEL_EDGES_MPS2,
    HARSH_ACCEL_MPS2,
    HARSH_BRAKE_MPS2,
    PEDAL_EDGES_PCT,
    SPEED_EDGES_MPS,
    STATES_A,
    STATES_B,
)

FloatArray = npt.NDArray[np.float64]

STATIONARY_MPS = 0.5  # Table 2-5: stationary |v| < 0.5 m/s


class StatisticsInputError(ValueError):
    """Bad arrays or parameters for the driver statistics."""


@dataclass(frozen=True)
class Pdf:
    """A probability-density histogram.

    Attributes
    ----------
    edges : bin edges (one more than ``density``) in the variable's unit
    density : probability density per unit of the variable (integrates to ``mass``)
    n : samples behind it
    mass : integral of the density — 1 for a conditional PDF, the cruise share for Figs 2-37/2-38
    """

    edges: FloatArray
    density: FloatArray
    n: int
    mass: float


@dataclass(frozen=True)
class Pdf2D:
    """A bivariate probability-density histogram (Fig 2-36): ``density[i, j]`` over x bin i and y bin j."""

    x_edges: FloatArray
    y_edges: FloatArray
    density: FloatArray
    n: int


@dataclass(frozen=True)
class MassStatistics:
    """Gross-mass statistics (Table 2-8) [kg]: mean, median, mode (centre of the fullest ``bin_kg`` bin), σ."""

    n: int
    mean_kg: float
    median_kg: float
    mode_kg: float
    std_kg: float
    bin_kg: float


@dataclass(frozen=True)
class WelchTest:
    """Welch's (heteroscedastic) t-test of two means (§2.3.4): statistic, two-sided p-value, dof, mean difference."""

    t_statistic: float
    p_value: float
    dof: float
    mean_difference: float


def _arr(x: npt.ArrayLike, name: str) -> FloatArray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise StatisticsInputError(f"{name} must be 1-D, got shape {a.shape}")
    return a


def _same(**arrays: FloatArray) -> None:
    sizes = {k: v.size for k, v in arrays.items()}
    if len(set(sizes.values())) > 1:
        raise StatisticsInputError(f"arrays must have equal length, got {sizes}")


def pdf(
    x: npt.ArrayLike, edges: npt.ArrayLike, *, select: npt.ArrayLike | None = None, given: npt.ArrayLike | None = None
) -> Pdf:
    """Density histogram of ``x[select]`` normalised by the count of ``given`` samples.

    With ``given`` = ``select`` (default) the PDF integrates to 1 over the bins (values outside the edges are
    dropped before normalising). With ``given`` a superset (e.g. non-stationary samples) and ``select`` a
    subset (e.g. cruise engaged), it is the joint density P(x, select | given), which integrates to the
    share of ``select`` within ``given`` — the form of Figs 2-37/2-38.
    """
    a = _arr(x, "x")
    e = np.asarray(edges, dtype=float)
    if e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0):
        raise StatisticsInputError(f"edges must be strictly increasing with ≥ 2 values, got {e!r}")
    ok = np.isfinite(a)
    sel = ok if select is None else ok & np.asarray(select, dtype=bool)
    counts = np.histogram(a[sel], bins=e)[0].astype(float)
    if given is None:
        denom = counts.sum()
    else:
        g = np.asarray(given, dtype=bool) & ok
        denom = float(np.count_nonzero(g & (a >= e[0]) & (a <= e[-1])))
    dens = counts / (denom * np.diff(e)) if denom > 0 else np.zeros_like(counts)
    return Pdf(e, dens, int(counts.sum()), float(np.sum(dens * np.diff(e))))


def speed_pdf(
    speed_mps: npt.ArrayLike, edges: npt.ArrayLike = SPEED_EDGES_MPS, stationary_mps: float = STATIONARY_MPS
) -> Pdf:
    """PDF of vehicle speed given non-zero (non-stationary) speed [1/(m/s)] (Fig 2-33)."""
    v = _arr(speed_mps, "speed_mps")
    return pdf(v, edges, select=v >= stationary_mps)


def accel_pdf(
    accel_mps2: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    edges: npt.ArrayLike = ACCEL_EDGES_MPS2,
    stationary_mps: float = STATIONARY_MPS,
) -> Pdf:
    """PDF of acceleration while moving [1/(m/s²)] (Fig 2-34)."""
    a, v = _arr(accel_mps2, "accel_mps2"), _arr(speed_mps, "speed_mps")
    _same(accel_mps2=a, speed_mps=v)
    return pdf(a, edges, select=v >= stationary_mps)


def pedal_pdf(pedal_pct: npt.ArrayLike, edges: npt.ArrayLike = PEDAL_EDGES_PCT) -> Pdf:
    """PDF of pedal position given non-zero pedal position [1/%] (Fig 2-35)."""
    p = _arr(pedal_pct, "pedal_pct")
    return pdf(p, edges, select=p > 0)


def speed_pedal_pdf(
    speed_mps: npt.ArrayLike,
    pedal_pct: npt.ArrayLike,
    speed_edges: npt.ArrayLike = SPEED_EDGES_MPS,
    pedal_edges: npt.ArrayLike = PEDAL_EDGES_PCT,
    stationary_mps: float = STATIONARY_MPS,
) -> Pdf2D:
    """Bivariate PDF of speed × pedal position given non-zero pedal, while moving [1/(m/s·%)] (Fig 2-36)."""
    v, p = _arr(speed_mps, "speed_mps"), _arr(pedal_pct, "pedal_pct")
    _same(speed_mps=v, pedal_pct=p)
    sel = np.isfinite(v) & np.isfinite(p) & (p > 0) & (v >= stationary_mps)
    xe, ye = np.asarray(speed_edges, float), np.asarray(pedal_edges, float)
    h = np.histogram2d(v[sel], p[sel], bins=[xe, ye])[0]
    tot = h.sum()
    area = np.outer(np.diff(xe), np.diff(ye))
    return Pdf2D(xe, ye, h / (tot * area) if tot > 0 else h, int(tot))


def cruise_pdf(
    x: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    cruise: npt.ArrayLike,
    edges: npt.ArrayLike,
    stationary_mps: float = STATIONARY_MPS,
) -> Pdf:
    """Joint density of cruise engaged and ``x`` (speed or acceleration) given non-zero speed (Figs 2-37/2-38).

    Integrates to the share of non-stationary time in cruise control, not to 1 (§2.3.4).
    """
    a, v = _arr(x, "x"), _arr(speed_mps, "speed_mps")
    c = np.asarray(cruise, dtype=bool)
    _same(x=a, speed_mps=v, cruise=c.astype(float))
    moving = v >= stationary_mps
    return pdf(a, edges, select=moving & c, given=moving)


def group_shares(states: npt.ArrayLike, within: npt.ArrayLike, names: tuple[str, ...]) -> dict[str, float]:
    """Share of the ``within`` samples in each state of ``names`` (Figs 2-31/2-32); shares sum to ≤ 1."""
    s = np.asarray(states, dtype=object)
    w = np.asarray(within, dtype=bool)
    if s.shape != w.shape:
        raise StatisticsInputError(f"states and within must have equal shape, got {s.shape} and {w.shape}")
    n = int(np.count_nonzero(w))
    return {k: (float(np.count_nonzero(w & (s == k))) / n if n else 0.0) for k in names}


def group_a_shares(state_a: npt.ArrayLike, engine_on: npt.ArrayLike) -> dict[str, float]:
    """Group A (Table 2-5) shares of engine-on time (Fig 2-31)."""
    return group_shares(state_a, engine_on, STATES_A)


def group_b_shares(
    state_b: npt.ArrayLike, speed_mps: npt.ArrayLike, stationary_mps: float = STATIONARY_MPS
) -> dict[str, float]:
    """Group B (Table 2-6) shares of non-stationary time (Fig 2-32)."""
    v = _arr(speed_mps, "speed_mps")
    return group_shares(state_b, v >= stationary_mps, STATES_B)


def mass_statistics(masses_kg: npt.ArrayLike, bin_kg: float = 500.0) -> MassStatistics:
    """Gross-mass statistics of Table 2-8 from per-trip masses [kg].

    The mode of a continuous sample is the centre of the fullest ``bin_kg``-wide histogram bin (the thesis's
    Fig 2-30 histogram); σ is the sample standard deviation (ddof = 1).

    Raises
    ------
    StatisticsInputError
        for no finite masses or a non-positive bin.
    """
    m = _arr(masses_kg, "masses_kg")
    m = m[np.isfinite(m)]
    if m.size == 0:
        raise StatisticsInputError("mass_statistics needs at least one finite mass, got none")
    if not bin_kg > 0:
        raise StatisticsInputError(f"bin_kg must be > 0 [kg], got {bin_kg!r}")
    lo = np.floor(m.min() / bin_kg) * bin_kg
    edges = np.arange(lo, m.max() + bin_kg + 1e-9, bin_kg)
    counts = np.histogram(m, bins=edges)[0]
    k = int(np.argmax(counts))
    std = float(m.std(ddof=1)) if m.size > 1 else float("nan")
    return MassStatistics(
        int(m.size), float(m.mean()), float(np.median(m)), float(0.5 * (edges[k] + edges[k + 1])), std, float(bin_kg)
    )


def welch_t_test(a: npt.ArrayLike, b: npt.ArrayLike) -> WelchTest:
    """Welch's t-test of mean(a) = mean(b) without assuming equal variances (§2.3.4 "heteroscedastic").

    t = (ā − b̄) / √(s_a²/n_a + s_b²/n_b), Welch–Satterthwaite degrees of freedom, two-sided p-value.

    Raises
    ------
    StatisticsInputError
        if either sample has fewer than 2 finite values.
    """
    x, y = _arr(a, "a"), _arr(b, "b")
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    if x.size < 2 or y.size < 2:
        raise StatisticsInputError(f"welch_t_test needs ≥ 2 values per sample, got {x.size} and {y.size}")
    r = stats.ttest_ind(x, y, equal_var=False)
    va, vb = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    dof = (va + vb) ** 2 / (va**2 / (x.size - 1) + vb**2 / (y.size - 1)) if va + vb > 0 else float("nan")
    return WelchTest(float(r.statistic), float(r.pvalue), float(dof), float(x.mean() - y.mean()))


def event_count(mask: npt.ArrayLike, min_samples: int) -> int:
    """Number of runs of consecutive True samples lasting at least ``min_samples``."""
    m = np.asarray(mask, dtype=bool)
    if min_samples < 1:
        raise StatisticsInputError(f"min_samples must be >= 1, got {min_samples!r}")
    d = np.diff(np.r_[0, m.astype(np.int8), 0])
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return int(np.count_nonzero(ends - starts >= min_samples))


def harsh_events_per_100km(
    accel_mps2: npt.ArrayLike,
    distance_m: float,
    *,
    rate_hz: float = 20.0,
    accel_threshold_mps2: float = HARSH_ACCEL_MPS2,
    brake_threshold_mps2: float = HARSH_BRAKE_MPS2,
    min_duration_s: float = 0.5,
) -> dict[str, float]:
    """Harsh acceleration (a > threshold) and braking (a < threshold) events per 100 km.

    An event is a run of samples beyond the threshold lasting ≥ ``min_duration_s``. Returns counts and rates
    (``harsh_accel``, ``harsh_brake``, ``harsh_accel_per_100km``, ``harsh_brake_per_100km``; rates NaN
    for zero distance).
    """
    a = np.nan_to_num(_arr(accel_mps2, "accel_mps2"), nan=0.0)
    if not rate_hz > 0:
        raise StatisticsInputError(f"rate_hz must be > 0 [Hz], got {rate_hz!r}")
    k = max(round(min_duration_s * rate_hz), 1)
    n_acc, n_brk = event_count(a > accel_threshold_mps2, k), event_count(a < brake_threshold_mps2, k)
    per = 1e5 / distance_m if distance_m > 0 else float("nan")
    return {
        "harsh_accel": float(n_acc),
        "harsh_brake": float(n_brk),
        "harsh_accel_per_100km": n_acc * per,
        "harsh_brake_per_100km": n_brk * per,
    }


def idle_time_s(
    speed_mps: npt.ArrayLike, engine_on: npt.ArrayLike, *, rate_hz: float = 20.0, stationary_mps: float = STATIONARY_MPS
) -> float:
    """Time stationary with the engine on [s] (idling)."""
    v = _arr(speed_mps, "speed_mps")
    on = np.asarray(engine_on, dtype=bool)
    _same(speed_mps=v, engine_on=on.astype(float))
    return float(np.count_nonzero(on & np.isfinite(v) & (v < stationary_mps))) / rate_hz


@dataclass(frozen=True)
class DriverStatistics:
    """All §2.3.4 figures for one driver (or truck, or fleet) over a set of trip frames."""

    n_samples: int
    engine_on_s: float
    idle_s: float
    distance_m: float
    group_a: Mapping[str, float]
    group_b: Mapping[str, float]
    speed: Pdf
    accel: Pdf
    pedal: Pdf
    speed_pedal: Pdf2D
    cruise_by_speed: Pdf
    cruise_by_accel: Pdf
    harsh: Mapping[str, float]


def driver_statistics(
    speed_mps: npt.ArrayLike,
    accel_mps2: npt.ArrayLike,
    pedal_pct: npt.ArrayLike,
    cruise: npt.ArrayLike,
    state_a: npt.ArrayLike,
    state_b: npt.ArrayLike,
    engine_on: npt.ArrayLike,
    *,
    rate_hz: float = 20.0,
) -> DriverStatistics:
    """Every §2.3.4 figure from concatenated 20 Hz samples of a driver's trips (gap samples removed).

    Distance is ∫ v dt over the samples [m].
    """
    v, a, p = _arr(speed_mps, "speed_mps"), _arr(accel_mps2, "accel_mps2"), _arr(pedal_pct, "pedal_pct")
    c = np.asarray(cruise, dtype=bool)
    on = np.asarray(engine_on, dtype=bool)
    _same(speed_mps=v, accel_mps2=a, pedal_pct=p, cruise=c.astype(float), engine_on=on.astype(float))
    dist = float(np.nansum(v) / rate_hz)
    return DriverStatistics(
        int(v.size),
        float(np.count_nonzero(on)) / rate_hz,
        idle_time_s(v, on, rate_hz=rate_hz),
        dist,
        group_a_shares(state_a, on),
        group_b_shares(state_b, v),
        speed_pdf(v),
        accel_pdf(a, v),
        pedal_pdf(p),
        speed_pedal_pdf(v, p),
        cruise_pdf(v, v, c, SPEED_EDGES_MPS),
        cruise_pdf(a, v, c, ACCEL_EDGES_MPS2),
        harsh_events_per_100km(a, dist, rate_hz=rate_hz),
    )
