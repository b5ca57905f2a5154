"""Gear identification from speed ratios (thesis §2.2.2, Fig 2-6).

The speed ratio ω_engine / v [rad/m] is compared with the truck's specified ratios
(``G_gear G_FD / r_wheel``, :meth:`pipelines.truck.TruckSpec.speed_ratios`) and every sample is
allotted to the nearest one (nearest in log-ratio, since gear steps are geometric). Samples that are
stationary, clutched or too far from every ratio get gear 0. Gear-change events and the
"no gear change within ±2 s" mask feed the selections of §2.2.5 and §2.2.6.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pipelines.truck import TruckSpec

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class GearResult:
    """Per-sample gear (1 = lowest, 0 = none), speed ratio [rad/m], change events and the ±window mask."""

    gear: IntArray
    speed_ratio_radpm: FloatArray
    gear_change: BoolArray
    no_gear_change: BoolArray


def speed_ratio(engine_speed_radps: npt.ArrayLike, speed_mps: npt.ArrayLike, min_speed_mps: float = 1.0) -> FloatArray:
    """Speed ratio ω_e / v [rad/m] (§2.2.2); NaN where ``v < min_speed_mps`` or data are missing."""
    w = np.asarray(engine_speed_radps, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r = w / v
    r[~(v >= min_speed_mps) | ~(w > 0)] = np.nan
    return r


def assign_gears(ratio_radpm: npt.ArrayLike, spec_ratios_radpm: tuple[float, ...], tolerance: float = 0.08) -> IntArray:
    """Nearest specified gear for each speed ratio (§2.2.2, Fig 2-6); 0 if none within ``tolerance``.

    Parameters
    ----------
    ratio_radpm : measured ω_e / v [rad/m]
    spec_ratios_radpm : the truck's ratios per gear, lowest gear (largest ratio) first [rad/m]
    tolerance : largest accepted relative mismatch |ln(r / r_gear)| [-] (gear steps are ≈ 25 %)
    """
    r = np.asarray(ratio_radpm, dtype=np.float64)
    lr = np.log(np.asarray(spec_ratios_radpm, dtype=np.float64))
    order = np.argsort(lr)
    lrs = lr[order]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        lx = np.log(r)
    ok = np.isfinite(lx)
    lx_ok = np.where(ok, lx, lrs[0])
    pos = np.searchsorted((lrs[1:] + lrs[:-1]) / 2.0, lx_ok)  # nearest in log space
    gear = (order[pos] + 1).astype(np.int64)
    gear[~ok | ~(np.abs(lx_ok - lrs[pos]) <= tolerance)] = 0
    return gear


def fill_shift_holes(
    gear: npt.ArrayLike, ratio_radpm: npt.ArrayLike, spec_ratios_radpm: tuple[float, ...], max_len: int = 10
) -> IntArray:
    """Assign short runs of gear 0 between two identified gears, where a speed ratio exists, to the nearer one.

    While the automated gearbox shifts, engine speed moves between the two gears' ratios for a few
    tenths of a second, so the ratio matches neither within tolerance; the driveline is still in the
    old or the new gear. Holes of at most ``max_len`` samples are given the neighbouring gear
    (previous or next) whose ratio is closer in log space, or the next gear where no ratio exists (the
    clutch switch lags the end of the shift). Longer holes (clutch, coasting in neutral, standstill)
    stay 0.
    """
    g = np.asarray(gear, dtype=np.int64).copy()
    r = np.asarray(ratio_radpm, dtype=np.float64)
    n = g.size
    if n == 0:
        return g
    i = np.arange(n)
    nz = g > 0
    prev_i = np.maximum.accumulate(np.where(nz, i, -1))
    next_i = np.minimum.accumulate(np.where(nz, i, n)[::-1])[::-1]
    hole = ~nz & (prev_i >= 0) & (next_i < n) & (next_i - prev_i - 1 <= max_len)
    if not hole.any():
        return g
    lr = np.log(np.asarray(spec_ratios_radpm, dtype=np.float64))
    gp = g[prev_i[hole]]
    gn = g[next_i[hole]]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        lx = np.log(r[hole])
    # no ratio (clutch switch still reporting open as the shift ends): the new gear is engaged
    g[hole] = np.where(np.isfinite(lx) & (np.abs(lx - lr[gp - 1]) <= np.abs(lx - lr[gn - 1])), gp, gn)
    return g


def gear_changes(gear: npt.ArrayLike) -> BoolArray:
    """True at the first sample of a new gear: the gear differs from the previous *identified* gear.

    Samples with gear 0 (shift in progress, clutch, standstill) are skipped, so a shift through
    neutral gives one event at re-engagement.
    """
    g = np.asarray(gear, dtype=np.int64)
    nz = np.flatnonzero(g > 0)
    ev = np.zeros(g.shape, dtype=bool)
    if nz.size > 1:
        gv = g[nz]
        ev[nz[1:][gv[1:] != gv[:-1]]] = True
    return ev


def no_event_within(events: npt.ArrayLike, window_s: float = 2.0, rate_hz: float = 20.0) -> BoolArray:
    """True where no event lies within ±``window_s`` [s] (the "no gear change within 2 s" mask, §2.2.5)."""
    e = np.asarray(events, dtype=bool)
    k = round(window_s * rate_hz)
    c = np.concatenate(([0], np.cumsum(e, dtype=np.int64)))
    i = np.arange(e.size)
    lo = np.clip(i - k, 0, e.size)
    hi = np.clip(i + k + 1, 0, e.size)
    return (c[hi] - c[lo]) == 0


def identify_gears(
    engine_speed_radps: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    truck: TruckSpec,
    *,
    clutch: npt.ArrayLike | None = None,
    min_speed_mps: float = 1.0,
    tolerance: float = 0.08,
    window_s: float = 2.0,
    rate_hz: float = 20.0,
    fill_s: float = 1.0,
) -> GearResult:
    """Gears, gear changes and the no-change mask for a trip on a uniform grid (thesis §2.2.2).

    Parameters
    ----------
    engine_speed_radps : engine speed [rad/s]
    speed_mps : vehicle speed [m/s] (filtered)
    truck : supplies the ratios ``TruckSpec.speed_ratios()`` [rad/m]
    clutch : optional clutch switch; clutched samples get gear 0
    min_speed_mps : below this speed [m/s] no gear is assigned (ratio ill-conditioned)
    tolerance : see :func:`assign_gears`
    window_s : half-width of the no-gear-change window [s] (§2.2.5: 2 s)
    fill_s : shift holes up to this long [s] get the nearer neighbouring gear (:func:`fill_shift_holes`)
    """
    r = speed_ratio(engine_speed_radps, speed_mps, min_speed_mps)
    if clutch is not None:
        c = np.asarray(clutch, dtype=np.float64)
        r = np.where(c > 0.5, np.nan, r)
    g = fill_shift_holes(
        assign_gears(r, truck.speed_ratios(), tolerance), r, truck.speed_ratios(), max_len=round(fill_s * rate_hz)
    )
    ev = gear_changes(g)
    return GearResult(g, r, ev, no_event_within(ev, window_s, rate_hz))
