"""Roundabout analysis: most-typical passes, per-route driver comparison and the multi-roundabout table (§2.3.3).

The thesis compares drivers on a route across a roundabout (entry → exit) not by averaging passes — stops at
different lights make an average unrepresentative — but through the *most typical* pass of each driver: "by
using the cross correlation function between every set of pairings of journeys for each driver
individually, a 'most typical' journey ... can be identified by summing the peak cross correlation
coefficients for each journey. The journey with the highest sum ... is marked as the most typical" (§2.3.3).
For each pass it then shows Group A/B states along the way (Figs 2-25/2-26), traction force against speed
by gear with the engine's maximum-torque and maximum-power contours (Fig 2-28, as Fig 2-8), cumulative fuel
(Fig 2-29) and the time taken, and tabulates cruise use and fuel per roundabout (Table 2-7).

Beyond the thesis, every figure carries the number of passes behind it and a confidence interval from all
passes (Student t for means; a delta-method interval for the ratio of mean fuel between drivers).

Inputs are the crossing log of :mod:`pipelines.fleet.crossings` (``i_entry``/``i_exit`` index the trip
frame) and the 20 Hz trip frames of :func:`pipelines.flows.run_trip` (:mod:`pipelines.columns`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import stats

from pipelines import columns as C
from pipelines.fleet.geofences import Geofence
from pipelines.truck import DAF_CF85, TruckSpec

FloatArray = npt.NDArray[np.float64]

_PASS_COLUMNS = (
    C.T_S,
    C.DISTANCE_M,
    C.SPEED_MPS,
    C.STATE_A,
    C.STATE_B,
    C.CRUISE,
    C.FUEL_USED_L,
    C.TRACTION_FORCE_N,
    C.GEAR,
)


class RoundaboutInputError(ValueError):
    """Bad crossing log, frames or parameters for the roundabout analysis."""


@dataclass(frozen=True)
class Pass:
    """One pass of a driver through a geofence from an entry to an exit gate, cut from the trip frame.

    Attributes
    ----------
    geofence_id, entry_gate, exit_gate : the route
    driver, trip_id : who and which trip
    t_s : time since entering the border [s]
    distance_m : distance since entering [m]
    speed_mps : speed [m/s]
    state_a, state_b : Group A / Group B states per sample (Tables 2-5/2-6)
    cruise : cruise control engaged per sample
    fuel_l : fuel used since entering [L]
    traction_force_n : estimated traction force [N] (§2.2.6)
    gear : identified gear (0 = none)
    """

    geofence_id: str
    entry_gate: str
    exit_gate: str
    driver: str
    trip_id: str
    t_s: FloatArray
    distance_m: FloatArray
    speed_mps: FloatArray
    state_a: npt.NDArray[np.object_]
    state_b: npt.NDArray[np.object_]
    cruise: npt.NDArray[np.bool_]
    fuel_l: FloatArray
    traction_force_n: FloatArray
    gear: npt.NDArray[np.int64]

    @property
    def time_s(self) -> float:
        """Time taken from entry to exit [s]."""
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def length_m(self) -> float:
        """Distance from entry to exit [m]."""
        return float(self.distance_m[-1] - self.distance_m[0])

    @property
    def fuel_used_l(self) -> float:
        """Fuel used from entry to exit [L]."""
        return float(self.fuel_l[-1] - self.fuel_l[0])

    @property
    def cruise_distance_share(self) -> float:
        """Share of the pass's distance covered with cruise control engaged [-] (Table 2-7)."""
        ds = np.diff(self.distance_m)
        total = float(ds.sum())
        return float(np.sum(ds * self.cruise[1:])) / total if total > 0 else float("nan")


def extract_passes(
    crossings: pd.DataFrame,
    frames: Mapping[str, pd.DataFrame],
    *,
    trip_col: str = "trip_id",
    driver_col: str = "driver",
    complete_only: bool = True,
) -> list[Pass]:
    """Cut every crossing out of its trip frame as a :class:`Pass`.

    Parameters
    ----------
    crossings : crossing log (:mod:`pipelines.fleet.crossings`) with ``trip_col`` and ``driver_col`` columns;
        ``i_entry``/``i_exit`` index the rows of the trip's frame
    frames : trip id → 20 Hz trip frame (:mod:`pipelines.columns`)
    complete_only : skip passes whose entry or exit is unknown (``complete`` False)

    Raises
    ------
    RoundaboutInputError
        for missing columns, unknown trips or indices outside the frame.
    """
    need = {"geofence_id", "entry_gate", "exit_gate", "i_entry", "i_exit", trip_col, driver_col}
    missing = sorted(need - set(crossings.columns))
    if missing:
        raise RoundaboutInputError(f"crossings lack column(s) {missing}")
    rows = crossings[crossings["complete"]] if complete_only and "complete" in crossings else crossings
    out: list[Pass] = []
    for r in rows.itertuples(index=False):  # one iteration per pass, not per sample
        trip = str(getattr(r, trip_col))
        if trip not in frames:
            raise RoundaboutInputError(f"crossing of trip {trip!r} has no frame; known trips: {sorted(frames)[:5]}…")
        f = frames[trip]
        lack = [c for c in _PASS_COLUMNS if c not in f.columns]
        if lack:
            raise RoundaboutInputError(f"frame of trip {trip!r} lacks column(s) {lack}")
        a, b = int(r.i_entry), int(r.i_exit)
        if not 0 <= a < b < len(f):
            raise RoundaboutInputError(
                f"crossing of trip {trip!r}: i_entry={a}, i_exit={b} outside the frame "
                f"(0 … {len(f) - 1}) or not increasing"
            )
        seg = f.iloc[a : b + 1]
        t = seg[C.T_S].to_numpy(float)
        d = seg[C.DISTANCE_M].to_numpy(float)
        fuel = seg[C.FUEL_USED_L].to_numpy(float)
        out.append(
            Pass(
                str(r.geofence_id),
                str(r.entry_gate),
                str(r.exit_gate),
                str(getattr(r, driver_col)),
                trip,
                t - t[0],
                d - d[0],
                seg[C.SPEED_MPS].to_numpy(float),
                seg[C.STATE_A].to_numpy(object),
                seg[C.STATE_B].to_numpy(object),
                seg[C.CRUISE].to_numpy(bool),
                fuel - fuel[0],
                seg[C.TRACTION_FORCE_N].to_numpy(float),
                seg[C.GEAR].to_numpy(np.int64),
            )
        )
    return out


# --------------------------------------------------------------------------- most typical pass


def _resampled_speed(p: Pass, rate_hz: float) -> FloatArray:
    t = np.arange(0.0, p.t_s[-1] + 1e-9, 1.0 / rate_hz)
    v = np.interp(t, p.t_s, np.nan_to_num(p.speed_mps, nan=0.0))
    return v


def peak_xcorr_matrix(signals: Sequence[npt.ArrayLike]) -> FloatArray:
    """Peak normalised cross-correlation coefficient of every pair of signals (§2.3.3).

    For mean-removed signals x̃, ỹ the normalised cross-correlation at lag k is
    ``c(k) = Σ_n x̃[n] ỹ[n + k] / (‖x̃‖ ‖ỹ‖)`` (MATLAB's ``xcorr(..., 'coeff')`` of the mean-removed signals),
    bounded by ±1 (Cauchy–Schwarz); the peak over all lags measures shape similarity regardless of when a
    stop happened. Signals may differ in length. A constant signal has no shape: its coefficients are 0.

    Parameters
    ----------
    signals : 1-D arrays (e.g. speed [m/s] on a common sample rate)

    Returns
    -------
    (n, n) symmetric matrix, 1 on the diagonal (0 for constant signals).
    """
    xs = [np.asarray(s, dtype=float) for s in signals]
    n = len(xs)
    if n == 0:
        return np.zeros((0, 0))
    L = max(x.size for x in xs)
    nfft = 1 << int(np.ceil(np.log2(max(2 * L - 1, 2))))
    Z = np.zeros((n, nfft))
    norms = np.zeros(n)
    for i, x in enumerate(xs):  # one row per signal
        xc = x - x.mean()
        norms[i] = np.linalg.norm(xc)
        Z[i, : x.size] = xc
    F = np.fft.rfft(Z, axis=1)
    M = np.zeros((n, n))
    for i in range(n):  # one vectorised FFT product per signal against all others
        cc = np.fft.irfft(F[i][None, :] * np.conj(F), n=nfft, axis=1)
        denom = norms[i] * norms
        with np.errstate(invalid="ignore", divide="ignore"):
            M[i] = np.where(denom > 1e-12, cc.max(axis=1) / denom, 0.0)
    M = 0.5 * (M + M.T)  # symmetric up to FFT round-off
    np.fill_diagonal(M, np.where(norms > 1e-12, 1.0, 0.0))
    return np.clip(M, -1.0, 1.0)


def most_typical_pass(passes: Sequence[Pass], *, rate_hz: float = 5.0) -> tuple[int, FloatArray]:
    """Index of the "most typical" pass: the highest sum of peak normalised cross-correlation coefficients of
    speed against all other passes (thesis §2.3.3), and the sums.

    Parameters
    ----------
    passes : passes of one driver on one route
    rate_hz : common sample rate the speeds are resampled to [Hz] (speed is low-passed at 1 Hz, §2.2.1)

    Raises
    ------
    RoundaboutInputError
        for no passes or a non-positive rate.
    """
    if not passes:
        raise RoundaboutInputError("most_typical_pass needs at least one pass, got none")
    if not rate_hz > 0:
        raise RoundaboutInputError(f"rate_hz must be > 0 [Hz], got {rate_hz!r}")
    M = peak_xcorr_matrix([_resampled_speed(p, rate_hz) for p in passes])
    scores = M.sum(axis=1) - np.diag(M)
    return int(np.argmax(scores)), scores


# --------------------------------------------------------------------------- engine limits (Fig 2-28)


def max_traction_force_n(speed_mps: npt.ArrayLike, gear: int, truck: TruckSpec = DAF_CF85) -> FloatArray:
    """Maximum traction force in ``gear`` at ``speed_mps``: the max-torque line and max-power contour (Fig 2-8/2-28).

    Engine speed ω = v · G_gear G_FD / r_wheel (§2.2.2); available torque T = min(T_max, P_max / ω)
    (Table 2-2); traction F = η T G_gear G_FD / r_wheel (eqs 3.2–3.3 with drivetrain efficiency η).
    NaN where ω is outside idle … governed speed (the gear cannot be used).

    Parameters
    ----------
    speed_mps : vehicle speed [m/s]
    gear : 1 = lowest
    truck : engine and driveline (Table 2-2)

    Raises
    ------
    RoundaboutInputError
        for a gear outside 1 … number of gears.
    """
    if not 1 <= gear <= len(truck.gear_ratios):
        raise RoundaboutInputError(f"gear must be in 1 … {len(truck.gear_ratios)}, got {gear!r}")
    v = np.asarray(speed_mps, dtype=float)
    ratio = truck.gear_ratios[gear - 1] * truck.final_drive
    w = v * ratio / truck.wheel_radius_m
    with np.errstate(divide="ignore", invalid="ignore"):
        torque = np.minimum(truck.max_torque_nm, truck.max_power_w / w)
    f = truck.drivetrain_efficiency * torque * ratio / truck.wheel_radius_m
    return np.where((w >= truck.idle_speed_radps) & (w <= truck.max_engine_speed_radps), f, np.nan)


def state_runs(distance_m: npt.ArrayLike, states: npt.ArrayLike) -> pd.DataFrame:
    """Runs of equal state along distance (for Figs 2-25/2-26 and the JSON API): start_m, end_m, state."""
    d = np.asarray(distance_m, dtype=float)
    s = np.asarray(states, dtype=object)
    if d.size == 0:
        return pd.DataFrame({"start_m": [], "end_m": [], "state": []})
    change = np.flatnonzero(s[1:] != s[:-1]) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, d.size - 1]
    return pd.DataFrame({"start_m": d[starts], "end_m": d[ends], "state": s[starts]})


# --------------------------------------------------------------------------- per-route comparison


@dataclass(frozen=True)
class DriverRoute:
    """One driver on one route: the most typical pass and statistics over all passes.

    Attributes
    ----------
    driver : driver id
    n_passes : passes behind the figures
    typical : the most typical :class:`Pass`; ``typical_score`` its sum of peak coefficients
    fuel_typical_l, time_typical_s, cruise_pct_typical : the typical pass's fuel [L], time [s], cruise share
        of distance [%]
    fuel_mean_l, fuel_ci_l : mean fuel per pass [L] and its confidence interval (Student t; NaN for n < 2)
    time_mean_s : mean time per pass [s]
    cruise_pct_mean, cruise_pct_ci : distance-weighted cruise share over all passes [%] and the t interval of
        the per-pass shares
    """

    driver: str
    n_passes: int
    typical: Pass
    typical_score: float
    fuel_typical_l: float
    time_typical_s: float
    cruise_pct_typical: float
    fuel_mean_l: float
    fuel_ci_l: tuple[float, float]
    time_mean_s: float
    cruise_pct_mean: float
    cruise_pct_ci: tuple[float, float]


@dataclass(frozen=True)
class RouteComparison:
    """Drivers compared on one route (thesis §2.3.3, Figs 2-25…2-29).

    ``fuel_diff_pct[d]`` = 100 (F_d − F_ref) / F_ref for the typical passes (the thesis's "percentage
    difference ... of Driver 1's fuel use"), ``time_diff_pct`` likewise; ``fuel_mean_diff_pct[d]`` and
    ``fuel_mean_diff_ci_pct[d]`` compare mean fuel over all passes with a delta-method interval.
    """

    geofence_id: str
    entry_gate: str
    exit_gate: str
    reference_driver: str
    drivers: tuple[DriverRoute, ...]
    fuel_diff_pct: Mapping[str, float]
    time_diff_pct: Mapping[str, float]
    fuel_mean_diff_pct: Mapping[str, float]
    fuel_mean_diff_ci_pct: Mapping[str, tuple[float, float]]

    def driver(self, name: str) -> DriverRoute:
        """The :class:`DriverRoute` of ``name``."""
        for d in self.drivers:
            if d.driver == name:
                return d
        raise RoundaboutInputError(
            f"driver {name!r} has no passes on this route; drivers: {[d.driver for d in self.drivers]}"
        )


def t_interval(x: npt.ArrayLike, level: float = 0.95) -> tuple[float, float]:
    """Student-t confidence interval of the mean of ``x`` (NaN, NaN for fewer than 2 finite values)."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    if a.size < 2:
        return float("nan"), float("nan")
    m, se = float(a.mean()), float(a.std(ddof=1) / np.sqrt(a.size))
    h = float(stats.t.ppf(0.5 + level / 2, a.size - 1)) * se
    return m - h, m + h


def ratio_interval_pct(x: npt.ArrayLike, ref: npt.ArrayLike, level: float = 0.95) -> tuple[float, float, float]:
    """Percentage difference of mean(x) from mean(ref), with a delta-method interval on the log ratio.

    ``var(log(x̄/r̄)) ≈ s_x²/(n_x x̄²) + s_r²/(n_r r̄²)``; the interval ``exp(log ratio ± z·sd) − 1`` (×100).
    Returns (difference, low, high) [%]; NaN bounds when either sample has fewer than 2 values.
    """
    a, b = np.asarray(x, dtype=float), np.asarray(ref, dtype=float)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size == 0 or b.size == 0 or b.mean() <= 0 or a.mean() <= 0:
        return float("nan"), float("nan"), float("nan")
    lr = float(np.log(a.mean() / b.mean()))
    diff = 100.0 * (np.exp(lr) - 1.0)
    if a.size < 2 or b.size < 2:
        return diff, float("nan"), float("nan")
    sd = float(np.sqrt(a.var(ddof=1) / (a.size * a.mean() ** 2) + b.var(ddof=1) / (b.size * b.mean() ** 2)))
    z = float(stats.norm.ppf(0.5 + level / 2))
    return diff, 100.0 * (np.exp(lr - z * sd) - 1.0), 100.0 * (np.exp(lr + z * sd) - 1.0)


def summarise_driver(passes: Sequence[Pass], *, rate_hz: float = 5.0, ci_level: float = 0.95) -> DriverRoute:
    """:class:`DriverRoute` of one driver's passes on one route."""
    k, scores = most_typical_pass(passes, rate_hz=rate_hz)
    typ = passes[k]
    fuel = np.array([p.fuel_used_l for p in passes])
    time = np.array([p.time_s for p in passes])
    share = np.array([p.cruise_distance_share for p in passes])
    length = np.array([p.length_m for p in passes])
    cruise_mean = (
        float(np.nansum(share * length) / np.sum(length[np.isfinite(share)])) if length.sum() > 0 else float("nan")
    )
    lo, hi = t_interval(100.0 * share, ci_level)
    return DriverRoute(
        typ.driver,
        len(passes),
        typ,
        float(scores[k]),
        typ.fuel_used_l,
        typ.time_s,
        100.0 * typ.cruise_distance_share,
        float(fuel.mean()),
        t_interval(fuel, ci_level),
        float(time.mean()),
        100.0 * cruise_mean,
        (lo, hi),
    )


def compare_route(
    passes: Iterable[Pass],
    *,
    reference_driver: str | None = None,
    drivers: Sequence[str] | None = None,
    rate_hz: float = 5.0,
    ci_level: float = 0.95,
) -> RouteComparison:
    """Compare drivers on one route (one geofence, one entry → exit): typical passes and all-pass statistics.

    Parameters
    ----------
    passes : passes of one route (any drivers)
    reference_driver : the driver differences are relative to (default: the first of ``drivers``)
    drivers : drivers to include, in order (default: all, sorted)
    rate_hz : resampling rate for the cross-correlation [Hz]
    ci_level : confidence level of the intervals

    Raises
    ------
    RoundaboutInputError
        for passes of several routes, no passes, or a reference driver without passes.
    """
    ps = list(passes)
    if not ps:
        raise RoundaboutInputError("compare_route needs passes, got none (no crossings on this route)")
    routes = {(p.geofence_id, p.entry_gate, p.exit_gate) for p in ps}
    if len(routes) > 1:
        raise RoundaboutInputError(f"passes of one route expected, got {len(routes)}: {sorted(routes)[:3]}…")
    by: dict[str, list[Pass]] = {}
    for p in ps:
        by.setdefault(p.driver, []).append(p)
    names = list(drivers) if drivers is not None else sorted(by)
    names = [n for n in names if n in by]
    if not names:
        raise RoundaboutInputError(f"none of the drivers {list(drivers or [])} has passes on this route")
    ref = reference_driver if reference_driver is not None else names[0]
    if ref not in by:
        raise RoundaboutInputError(f"reference driver {ref!r} has no passes on this route; drivers: {sorted(by)}")
    summaries = tuple(summarise_driver(by[n], rate_hz=rate_hz, ci_level=ci_level) for n in names)
    r = next(s for s in summaries if s.driver == ref)
    fuel_ref = np.array([p.fuel_used_l for p in by[ref]])
    fd, td, md, mci = {}, {}, {}, {}
    for s in summaries:
        fd[s.driver] = (
            100.0 * (s.fuel_typical_l - r.fuel_typical_l) / r.fuel_typical_l if r.fuel_typical_l > 0 else float("nan")
        )
        td[s.driver] = (
            100.0 * (s.time_typical_s - r.time_typical_s) / r.time_typical_s if r.time_typical_s > 0 else float("nan")
        )
        diff, lo, hi = ratio_interval_pct([p.fuel_used_l for p in by[s.driver]], fuel_ref, ci_level)
        md[s.driver], mci[s.driver] = diff, (lo, hi)
    g, e, x = routes.pop()
    return RouteComparison(g, e, x, ref, summaries, fd, td, md, mci)


# --------------------------------------------------------------------------- multi-roundabout table (Table 2-7)


def most_frequent_route(crossings: pd.DataFrame, geofence_id: str, *, complete_only: bool = True) -> tuple[str, str]:
    """The (entry, exit) gates crossed most often through ``geofence_id`` by all drivers (§2.3.3, Table 2-7).

    Ties go to the alphabetically first route. Raises :class:`RoundaboutInputError` if it has no crossings.
    """
    c = crossings[crossings["geofence_id"] == geofence_id]
    if complete_only and "complete" in c:
        c = c[c["complete"]]
    if c.empty:
        raise RoundaboutInputError(f"geofence {geofence_id!r} has no complete crossings")
    counts = c.groupby(["entry_gate", "exit_gate"]).size().reset_index(name="n")
    counts = counts.sort_values(["n", "entry_gate", "exit_gate"], ascending=[False, True, True])
    return str(counts.iloc[0]["entry_gate"]), str(counts.iloc[0]["exit_gate"])


TABLE_COLUMNS: tuple[str, ...] = (
    "geofence_id",
    "name",
    "lat_deg",
    "lon_deg",
    "entry_gate",
    "exit_gate",
    "route_passes",
    "driver",
    "n_passes",
    "cruise_pct_mean",
    "cruise_pct_ci_low",
    "cruise_pct_ci_high",
    "cruise_pct_typical",
    "fuel_typical_l",
    "fuel_mean_l",
    "fuel_ci_low_l",
    "fuel_ci_high_l",
    "time_typical_s",
    "time_mean_s",
    "fuel_diff_typical_pct",
    "fuel_diff_mean_pct",
    "fuel_diff_ci_low_pct",
    "fuel_diff_ci_high_pct",
)


def roundabout_table(
    crossings: pd.DataFrame,
    frames: Mapping[str, pd.DataFrame],
    geofences: Iterable[Geofence],
    *,
    drivers: Sequence[str] | None = None,
    reference_driver: str | None = None,
    min_passes: int = 1,
    trip_col: str = "trip_id",
    driver_col: str = "driver",
    rate_hz: float = 5.0,
    ci_level: float = 0.95,
) -> pd.DataFrame:
    """The multi-roundabout summary (thesis Table 2-7), one row per (geofence, driver), long format.

    Per geofence with crossings, the most frequent route across all drivers is analysed: each driver's
    most typical pass gives ``fuel_typical_l`` (the thesis's "fuel used"), ``cruise_pct_mean`` is the
    distance-weighted percentage of distance in cruise control over all the driver's passes,
    ``fuel_diff_typical_pct`` the thesis's percentage difference from the reference driver; the pass counts
    and intervals from all passes are Haulwise's additions. Geofences where fewer than ``min_passes`` passes
    of a driver exist leave that driver out; geofences without crossings are left out (see
    :func:`most_frequent_route` for the reason). See :func:`table_2_7` for the thesis's wide layout.

    Returns
    -------
    DataFrame with :data:`TABLE_COLUMNS`, ordered by geofence then driver order.
    """
    if min_passes < 1:
        raise RoundaboutInputError(f"min_passes must be >= 1, got {min_passes!r}")
    rows = []
    done = crossings[crossings["complete"]] if "complete" in crossings else crossings
    for g in geofences:  # one iteration per geofence
        if not (done["geofence_id"] == g.geofence_id).any():
            continue
        entry, exit_ = most_frequent_route(done, g.geofence_id)
        sel = done[
            (done["geofence_id"] == g.geofence_id) & (done["entry_gate"] == entry) & (done["exit_gate"] == exit_)
        ]
        passes = extract_passes(sel, frames, trip_col=trip_col, driver_col=driver_col)
        counts: dict[str, int] = {}
        for p in passes:
            counts[p.driver] = counts.get(p.driver, 0) + 1
        names = [d for d in (drivers if drivers is not None else sorted(counts)) if counts.get(d, 0) >= min_passes]
        if not names:
            continue
        ref = reference_driver if reference_driver in names else names[0]
        cmp_ = compare_route(
            [p for p in passes if p.driver in names],
            reference_driver=ref,
            drivers=names,
            rate_hz=rate_hz,
            ci_level=ci_level,
        )
        for s in cmp_.drivers:
            rows.append(
                {
                    "geofence_id": g.geofence_id,
                    "name": g.name,
                    "lat_deg": g.centre_lat_deg,
                    "lon_deg": g.centre_lon_deg,
                    "entry_gate": entry,
                    "exit_gate": exit_,
                    "route_passes": len(passes),
                    "driver": s.driver,
                    "n_passes": s.n_passes,
                    "cruise_pct_mean": s.cruise_pct_mean,
                    "cruise_pct_ci_low": s.cruise_pct_ci[0],
                    "cruise_pct_ci_high": s.cruise_pct_ci[1],
                    "cruise_pct_typical": s.cruise_pct_typical,
                    "fuel_typical_l": s.fuel_typical_l,
                    "fuel_mean_l": s.fuel_mean_l,
                    "fuel_ci_low_l": s.fuel_ci_l[0],
                    "fuel_ci_high_l": s.fuel_ci_l[1],
                    "time_typical_s": s.time_typical_s,
                    "time_mean_s": s.time_mean_s,
                    "fuel_diff_typical_pct": cmp_.fuel_diff_pct[s.driver] if s.driver != ref else float("nan"),
                    "fuel_diff_mean_pct": cmp_.fuel_mean_diff_pct[s.driver] if s.driver != ref else float("nan"),
                    "fuel_diff_ci_low_pct": cmp_.fuel_mean_diff_ci_pct[s.driver][0]
                    if s.driver != ref
                    else float("nan"),
                    "fuel_diff_ci_high_pct": cmp_.fuel_mean_diff_ci_pct[s.driver][1]
                    if s.driver != ref
                    else float("nan"),
                }
            )
    return pd.DataFrame(rows, columns=list(TABLE_COLUMNS))


def table_2_7(long: pd.DataFrame, drivers: Sequence[str]) -> pd.DataFrame:
    """The thesis's wide Table 2-7 layout from :func:`roundabout_table` for exactly two drivers.

    Columns: latitude, longitude, each driver's percentage distance in cruise control, fuel used in the
    most typical pass [L], the percentage difference (second driver vs first), plus the pass counts.
    Geofences where either driver has no passes are left out.
    """
    if len(drivers) != 2:
        raise RoundaboutInputError(f"table_2_7 compares exactly two drivers, got {list(drivers)}")
    d1, d2 = drivers
    a = long[long["driver"] == d1].set_index("geofence_id")
    b = long[long["driver"] == d2].set_index("geofence_id")
    ids = [g for g in a.index if g in b.index]
    out = pd.DataFrame(
        {
            "geofence_id": ids,
            "lat_deg": a.loc[ids, "lat_deg"].to_numpy(),
            "lon_deg": a.loc[ids, "lon_deg"].to_numpy(),
            f"{d1} cruise_pct": a.loc[ids, "cruise_pct_mean"].to_numpy(),
            f"{d2} cruise_pct": b.loc[ids, "cruise_pct_mean"].to_numpy(),
            f"{d1} fuel_l": a.loc[ids, "fuel_typical_l"].to_numpy(),
            f"{d2} fuel_l": b.loc[ids, "fuel_typical_l"].to_numpy(),
            f"{d1} n_passes": a.loc[ids, "n_passes"].to_numpy(),
            f"{d2} n_passes": b.loc[ids, "n_passes"].to_numpy(),
        }
    )
    out["fuel_diff_pct"] = 100.0 * (out[f"{d2} fuel_l"] - out[f"{d1} fuel_l"]) / out[f"{d1} fuel_l"]
    return out
