"""Mergeable per-trip aggregates behind the driver reports (thesis §2.3.4, Figs 2-31…2-38).

A driver's report over a period is the sum of its trips' aggregates: every figure is either a
total (seconds, metres, litres, counts) or a histogram with fixed bin edges, so reports are computed
from persisted per-trip numbers — fast, and consistent with the trip results — instead of from raw
samples. :func:`merge` adds aggregates; :func:`shares` and :func:`pdf` turn them into the figures.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, Protocol

import numpy as np
import pandas as pd

from pipelines import columns as C
from pipelines.fleet import difficulty
from pipelines.fleet.overspeed import MAP_MARGIN_KMH

#: Histogram bin edges (SI units). Speed and pedal PDFs exclude zeros, as Figs 2-33/2-35 do.
SPEED_EDGES_MPS = np.arange(0.0, 36.0, 1.0)  # 0…35 m/s
ACCEL_EDGES_MPS2 = np.round(np.arange(-3.0, 3.0001, 0.1), 10)
PEDAL_EDGES_PCT = np.arange(0.0, 102.0, 2.0)  # 0…100 %
SPEED_BANDS_MPS = {"urban": (0.5, 50 / 3.6), "rural": (50 / 3.6, 80 / 3.6), "motorway": (80 / 3.6, 1e9)}
HARSH_ACCEL_MPS2 = 1.5  # a > 1.5 m/s² for ≥ 0.5 s
HARSH_BRAKE_MPS2 = -2.0  # a < −2 m/s² for ≥ 0.5 s
#: a harsh event: the 20 Hz acceleration of the filtered wheel speed (4th-order 1 Hz zero-phase Butterworth,
#: §2.2.1), times the trip's GPS-calibrated wheel-speed scale (pipelines/trip/wheel_speed.py), beyond its
#: threshold for >= HARSH_MIN_S
HARSH_MIN_S = 0.5
HIGH_PEDAL_PCT, HIGH_SPEED_MPS = 90.0, 20.0
#: stationary engine-on time without a PTO signal is *working* (PTO / body equipment) rather than idling
#: where the 10 s rolling median of the fuel rate exceeds WORKING_FUEL_LPH (about twice the warm idle of a
#: heavy-truck diesel, 2–3 L/h) or that of the actual engine torque exceeds WORKING_TORQUE_PCT (idling
#: needs only the engine's own friction); a heuristic, so the idle figures are then marked ``estimated``
WORKING_FUEL_LPH, WORKING_TORQUE_PCT, WORKING_WINDOW_S = 6.0, 12.0, 10.0
#: signals a report figure needs (``summary.missing`` key → raw signal, as pipelines.flows.SIGNAL_RESULTS)
COVERED_SIGNALS = ("pedal", "cruise", "brake", "fuel_rate", "pto", "engine_torque")
STATES_A = ("accelerating", "constant", "decelerating", "stationary")
STATES_B = ("braking", "cruise", "accelerator", "coasting")


def _hist(x: np.ndarray, edges: np.ndarray, weights: np.ndarray | None = None) -> list[float]:
    return np.histogram(x, bins=edges, weights=weights)[0].astype(float).tolist()


def _events(mask: np.ndarray, min_len: int, max_gap: int = 0) -> int:
    """Number of runs of True at least ``min_len`` samples long, after joining runs separated by fewer than
    ``max_gap`` False samples (0: none joined)."""
    if not mask.any():
        return 0
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    if max_gap > 0 and starts.size > 1:
        join = starts[1:] - ends[:-1] < max_gap
        keep_s = np.concatenate([[True], ~join])
        keep_e = np.concatenate([~join, [True]])
        starts, ends = starts[keep_s], ends[keep_e]
    return int(np.count_nonzero(ends - starts >= min_len))


def harsh_events(accel_mps2: np.ndarray, rate_hz: float, kind: str) -> int:
    """Harsh accelerations (``kind="accel"``: a > :data:`HARSH_ACCEL_MPS2`) or brakings (``"brake"``:
    a < :data:`HARSH_BRAKE_MPS2`) lasting at least :data:`HARSH_MIN_S` (NaN accelerations are not events)."""
    a = np.asarray(accel_mps2, float)
    with np.errstate(invalid="ignore"):
        mask = a > HARSH_ACCEL_MPS2 if kind == "accel" else a < HARSH_BRAKE_MPS2
    return _events(mask, round(HARSH_MIN_S * rate_hz))


def _limit_parts(
    limit_mps: np.ndarray, tagged: np.ndarray, v: np.ndarray, moving: np.ndarray, dt: float
) -> dict[str, Any]:
    """Overspeed against the map: moving samples above their map-matched OSM limit by more than
    :data:`~pipelines.fleet.overspeed.MAP_MARGIN_KMH` (``overspeed_map_n``), the speed histogram of the
    moving samples without a map limit (``speed_hist_no_map``, judged against the configured limit at report
    time), and the moving time with a map limit / with a ``maxspeed`` tag (``map_limit_s``,
    ``map_limit_tagged_s``)."""
    lim = np.asarray(limit_mps, float)
    has = moving & np.isfinite(lim)
    tag = np.nan_to_num(np.asarray(tagged, float)) > 0.5
    over = has & (v > np.where(has, lim, np.inf) + MAP_MARGIN_KMH / 3.6)
    return {
        "overspeed_map_n": int(over.sum()),
        "speed_hist_no_map": _hist(v[moving & ~has], SPEED_EDGES_MPS),
        "map_limit_s": float(has.sum() * dt),
        "map_limit_tagged_s": float((has & tag).sum() * dt),
    }


class SummaryLike(Protocol):
    """What the aggregates read of a trip summary: a mapping or the pipeline's ``TripSummary``."""

    def get(self, key: str, default: Any = None) -> Any: ...


def _rolling_median(x: np.ndarray, n: int) -> np.ndarray:
    from scipy.ndimage import median_filter

    if x.size == 0 or n <= 1:
        return x
    return np.asarray(median_filter(np.nan_to_num(x), size=n, mode="nearest"), float)


def _logged(frame: pd.DataFrame, missing: Mapping[str, Any], key: str, column: str) -> bool:
    """Whether the trip logged the signal behind ``key``: not when the frame lacks ``column`` or
    ``summary.missing`` names it; otherwise (older results, before the signal entries existed) when the
    column has a finite sample."""
    if key in missing or column not in frame:
        return False
    if any(k in missing for k in COVERED_SIGNALS) or frame[column].dtype == bool:
        return True
    return bool(np.isfinite(frame[column].to_numpy(dtype=float)).any())


def trip_aggregates(frame: pd.DataFrame, summary: SummaryLike, rate_hz: float = C.RATE_HZ) -> dict[str, Any]:
    """Aggregates of one trip's 20 Hz frame (columns of :mod:`pipelines.columns`).

    Samples outside gap-free runs (``valid`` false) are left out of every figure. A figure whose signal the
    trip did not log (``summary["missing"]``: pedal, cruise, brake, fuel rate, PTO) is ``None`` — never 0 —
    and ``cov_s`` / ``cov_m`` hold the time and distance over which each signal *was* logged, so a report
    divides by the covered time only. The assumed (nominal) mass is kept apart: ``mass_assumed``.

    Idle time is stationary engine-on time that is not PTO/working time: with the FMS PTO state (``pto``
    column) the engaged time is ``pto_s``; without it, stationary engine-on time is classified by fuel rate
    and engine torque (:data:`WORKING_FUEL_LPH`, :data:`WORKING_TORQUE_PCT`) into idle and ``working_s``,
    and ``idle_estimated_s`` says how much of the idle time is so estimated.
    """
    dt = 1.0 / rate_hz
    n = len(frame)
    empty = {"n_samples": 0, "duration_s": 0.0}
    if n == 0 or C.SPEED_MPS not in frame:
        return empty

    def col(name: str, default: float = np.nan) -> np.ndarray:
        return frame[name].to_numpy() if name in frame else np.full(n, default)

    valid = col(C.VALID, True).astype(bool) & np.isfinite(col(C.SPEED_MPS))
    v = col(C.SPEED_MPS)[valid]
    a = col(C.ACCEL_MPS2)[valid]
    # harsh thresholds are absolute: judge the truck's acceleration, not the tyre's programmed radius
    k_wheel = float(summary.get("wheel_speed_scale") or 1.0)
    pedal = col(C.PEDAL_PCT)[valid]
    cruise = np.nan_to_num(col(C.CRUISE, 0.0)[valid]).astype(bool)
    engine_on = np.nan_to_num(col(C.ENGINE_ON, 1.0)[valid]).astype(bool)
    sa = frame[C.STATE_A].to_numpy()[valid] if C.STATE_A in frame else np.full(valid.sum(), "")
    sb = frame[C.STATE_B].to_numpy()[valid] if C.STATE_B in frame else np.full(valid.sum(), "")
    moving = v >= 0.5
    dist_step = np.nan_to_num(v) * dt
    mass = summary.get("mass_kg")
    distance_m = float(summary.get("distance_m") or dist_step.sum())
    fuel = summary.get("fuel_used_l")
    out: dict[str, Any] = {
        "n_samples": int(valid.sum()),
        "duration_s": float(summary.get("duration_s") or n * dt),
        "engine_on_s": float(engine_on.sum() * dt),
        "moving_s": float(moving.sum() * dt),
        "idle_s": float((engine_on & ~moving).sum() * dt),
        "distance_m": distance_m,
        "fuel_used_l": float(fuel) if fuel is not None else None,
        "mass_kg": float(mass) if mass is not None else None,
        "mass_method": summary.get("mass_method"),
        "tonne_km": float(mass) / 1000 * distance_m / 1000 if mass is not None else None,
        "state_a_s": {s: float(np.count_nonzero((sa == s) & engine_on) * dt) for s in STATES_A},
        "state_b_s": {s: float(np.count_nonzero((sb == s) & moving) * dt) for s in STATES_B},
        "state_b_m": {s: float(dist_step[(sb == s) & moving].sum()) for s in STATES_B},
        "speed_hist": _hist(v[moving], SPEED_EDGES_MPS),
        "accel_hist": _hist(a[moving & np.isfinite(a)], ACCEL_EDGES_MPS2),
        "pedal_hist": _hist(pedal[np.isfinite(pedal) & (pedal > 0)], PEDAL_EDGES_PCT),
        "speed_pedal_hist": np.histogram2d(
            v[moving & np.isfinite(pedal)], pedal[moving & np.isfinite(pedal)], bins=[SPEED_EDGES_MPS, PEDAL_EDGES_PCT]
        )[0]
        .astype(float)
        .tolist(),
        **_limit_parts(col(C.SPEED_LIMIT_MPS)[valid], col(C.SPEED_LIMIT_TAGGED, 0.0)[valid], v, moving, dt),
        "cruise_by_speed": _hist(v[moving & cruise], SPEED_EDGES_MPS),
        "cruise_by_accel": _hist(a[moving & cruise & np.isfinite(a)], ACCEL_EDGES_MPS2),
        "harsh_accel": harsh_events(a * k_wheel, rate_hz, "accel"),
        "harsh_brake": harsh_events(a * k_wheel, rate_hz, "brake"),
        "high_pedal_high_speed_s": float(np.count_nonzero((pedal > HIGH_PEDAL_PCT) & (v > HIGH_SPEED_MPS)) * dt),
        "band_m": {b: float(dist_step[(v >= lo) & (v < hi)].sum()) for b, (lo, hi) in SPEED_BANDS_MPS.items()},
        "band_fuel_l": {},
    }
    fuel_rate = col(C.FUEL_RATE_LPH)[valid]
    if np.isfinite(fuel_rate).any():
        fr = np.nan_to_num(fuel_rate) * dt / 3600.0
        out["band_fuel_l"] = {b: float(fr[(v >= lo) & (v < hi)].sum()) for b, (lo, hi) in SPEED_BANDS_MPS.items()}
        out["idle_fuel_l"] = float(fr[engine_on & ~moving].sum())
        # coaching evidence (service/reports): fuel and distance with cruise engaged per band, and while
        # the pedal is above HIGH_PEDAL_PCT at speeds above HIGH_SPEED_MPS
        out["cruise_band_fuel_l"] = {
            b: float(fr[cruise & (v >= lo) & (v < hi)].sum()) for b, (lo, hi) in SPEED_BANDS_MPS.items()
        }
        hp = (pedal > HIGH_PEDAL_PCT) & (v > HIGH_SPEED_MPS)
        out["high_pedal_high_speed_fuel_l"] = float(fr[hp].sum())
    out["cruise_band_m"] = {
        b: float(dist_step[cruise & (v >= lo) & (v < hi)].sum()) for b, (lo, hi) in SPEED_BANDS_MPS.items()
    }
    nz = moving & np.isfinite(pedal) & (pedal > 0)  # Fig 2-36 is given non-zero pedal position
    out["speed_pedal_nonzero_hist"] = (
        np.histogram2d(v[nz], pedal[nz], bins=[SPEED_EDGES_MPS, PEDAL_EDGES_PCT])[0].astype(float).tolist()
    )
    out["high_pedal_high_speed_m"] = float(dist_step[(pedal > HIGH_PEDAL_PCT) & (v > HIGH_SPEED_MPS)].sum())
    _coverage(out, frame, summary, valid, v, moving, engine_on, cruise, dist_step, rate_hz)
    out["n_stops"] = difficulty.count_stops(moving, rate_hz)
    out.update(difficulty.trip_stats(out))
    return out


def _coverage(
    out: dict[str, Any],
    frame: pd.DataFrame,
    summary: SummaryLike,
    valid: np.ndarray,
    v: np.ndarray,
    moving: np.ndarray,
    engine_on: np.ndarray,
    cruise: np.ndarray,
    dist_step: np.ndarray,
    rate_hz: float,
) -> None:
    """Signal coverage, not-measured figures as ``None``, PTO/working time apart from idling (in place)."""
    dt = 1.0 / rate_hz
    missing = summary.get("missing") or {}
    has = {
        "pedal": _logged(frame, missing, "pedal", C.PEDAL_PCT),
        "cruise": _logged(frame, missing, "cruise", C.CRUISE),
        "brake": _logged(frame, missing, "brake", C.BRAKE),
        "fuel_rate": _logged(frame, missing, "fuel_rate", C.FUEL_RATE_LPH),
        "pto": C.PTO in frame and bool(np.isfinite(frame[C.PTO].to_numpy(dtype=float)).any()),
        "engine_torque": _logged(frame, missing, "engine_torque", C.ENGINE_TORQUE_PCT),
    }
    engine_measured = summary.get("engine_on_source") not in ("valid_speed",)
    moving_s = float(moving.sum() * dt)
    out["signals"] = {k: 1.0 for k, ok in has.items() if ok}
    out["missing_n"] = {k: 1.0 for k, ok in has.items() if not ok}
    if out["fuel_used_l"] is None:
        out["missing_n"]["fuel"] = 1.0
    if not engine_measured:
        out["missing_n"]["engine_on"] = 1.0
    out["cov_s"] = {k: (moving_s if ok else 0.0) for k, ok in has.items() if k not in ("pto", "engine_torque")}
    out["cov_m"] = {"fuel": out["distance_m"] if out["fuel_used_l"] is not None else 0.0}
    bm = out["band_m"]
    out["cov_band_m"] = {f"cruise.{b}": (bm[b] if has["cruise"] else 0.0) for b in bm} | {
        f"fuel_rate.{b}": (bm[b] if has["fuel_rate"] else 0.0) for b in bm
    }
    mass_assumed = summary.get("mass_method") == "nominal"
    out["mass_assumed"] = 1.0 if mass_assumed else 0.0
    out["n_mass_assumed"] = 1 if mass_assumed else 0
    out["fuel_with_mass_l"] = out["fuel_used_l"] if not mass_assumed else None
    if not (has["pedal"] and has["brake"] and has["cruise"]):
        out["state_b_s"] = None
        out["state_b_m"] = None
    if not has["pedal"]:
        for k in ("pedal_hist", "speed_pedal_hist", "speed_pedal_nonzero_hist", "high_pedal_high_speed_s"):
            out[k] = None
        out["high_pedal_high_speed_m"] = None
        out["high_pedal_high_speed_fuel_l"] = None
    brake = np.nan_to_num(frame[C.BRAKE].to_numpy()[valid]).astype(bool) if C.BRAKE in frame else np.zeros(v.size, bool)
    if has["cruise"]:
        out["cruise_s"] = float((moving & cruise & ~brake).sum() * dt)
    else:
        for k in ("cruise_by_speed", "cruise_by_accel", "cruise_band_m", "cruise_band_fuel_l"):
            out[k] = None
    if not has["fuel_rate"]:
        out["band_fuel_l"] = None
    # stationary engine-on time: PTO (signal) / working (estimated) / idle
    stat_on = engine_on & ~moving
    win = max(int(WORKING_WINDOW_S * rate_hz), 1)
    if has["pto"]:
        pto = np.nan_to_num(frame[C.PTO].to_numpy(dtype=float)[valid]) > 0.5
        working = stat_on & pto
        out["pto_s"] = float(working.sum() * dt)
        out["working_s"] = 0.0
        method = "pto_signal"
    else:
        fr = frame[C.FUEL_RATE_LPH].to_numpy(dtype=float)[valid] if has["fuel_rate"] else np.full(v.size, np.nan)
        tq = (
            frame[C.ENGINE_TORQUE_PCT].to_numpy(dtype=float)[valid] if has["engine_torque"] else np.full(v.size, np.nan)
        )
        busy = np.zeros(v.size, bool)
        if has["fuel_rate"]:
            busy |= _rolling_median(fr, win) > WORKING_FUEL_LPH
        if has["engine_torque"]:
            busy |= _rolling_median(tq, win) > WORKING_TORQUE_PCT
        working = stat_on & busy
        out["pto_s"] = None
        out["working_s"] = float(working.sum() * dt)
        method = "estimated" if (has["fuel_rate"] or has["engine_torque"]) else "unclassified"
    idle = stat_on & ~working
    out["stationary_on_s"] = float(stat_on.sum() * dt)
    out["idle_s"] = float(idle.sum() * dt) if engine_measured else None
    out["idle_estimated_s"] = float(idle.sum() * dt) if engine_measured and method != "pto_signal" else 0.0
    out["idle_unclassified_s"] = float(idle.sum() * dt) if engine_measured and method == "unclassified" else 0.0
    out["cov_s"]["engine_on"] = out["engine_on_s"] if engine_measured else 0.0
    if has["fuel_rate"]:
        frate = np.nan_to_num(frame[C.FUEL_RATE_LPH].to_numpy(dtype=float)[valid]) * dt / 3600.0
        out["idle_fuel_l"] = float(frate[idle].sum())
        out["working_fuel_l"] = float(frate[working].sum())
        out["cov_s"]["idle_fuel"] = out["idle_s"] or 0.0
    else:
        out["idle_fuel_l"] = None
        out["working_fuel_l"] = None


def _add(a: Any, b: Any) -> Any:
    if a is None:
        return b
    if b is None:
        return a
    if isinstance(a, dict):
        return {k: _add(a.get(k), b.get(k)) for k in set(a) | set(b)}
    if isinstance(a, list):
        return (np.asarray(a, float) + np.asarray(b, float)).tolist()
    if isinstance(a, int | float) and isinstance(b, int | float):
        return a + b
    return a if a == b else None  # categorical fields (mass_method) survive only when equal


def merge(aggs: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Sum of aggregates (histograms add bin-wise). Trip masses are kept as a list for mass statistics."""
    total: dict[str, Any] = {}
    masses: list[float] = []
    n_trips = 0
    for g in aggs:
        if not g or not g.get("n_samples"):
            continue
        n_trips += 1
        if g.get("mass_kg") is not None:
            masses.append(float(g["mass_kg"]))
        g = {k: v for k, v in g.items() if k not in ("mass_kg", "mass_method")}
        total = dict(g) if not total else {k: _add(total.get(k), g.get(k)) for k in set(total) | set(g)}
    total["trip_masses_kg"] = masses
    total["n_trips"] = n_trips
    return total


def shares(seconds: Mapping[str, float]) -> dict[str, float]:
    """Fractions of the total (Figs 2-31/2-32)."""
    tot = sum(seconds.values())
    return {k: (v / tot if tot > 0 else 0.0) for k, v in seconds.items()}


def pdf(counts: list[float], edges: np.ndarray) -> list[float]:
    """Probability density over bins (integrates to 1), the form of Figs 2-33…2-35."""
    c = np.asarray(counts, float)
    w = np.diff(edges)
    tot = c.sum()
    return (c / (tot * w)).tolist() if tot > 0 else np.zeros_like(c).tolist()


def fit_band_fuel_model(
    tonne_km: np.ndarray,
    fuel_l: np.ndarray,
    group: np.ndarray,
    n_groups: int,
    *,
    max_iter: int = 200,
    tol: float = 1e-12,
) -> tuple[np.ndarray, np.ndarray]:
    """Fleet fuel per tonne-km per speed band and a per-driver efficiency factor, fitted jointly.

    Model (ours, extending the thesis's two-driver comparison of §2.3.4 to a fleet): trip ``t`` driven by
    group ``d`` uses ``fuel_t = e_d · Σ_b k_b · (m·d)_{t,b}``, where ``(m·d)_{t,b}`` is the trip's tonne-km in
    speed band ``b``. Pooling the fleet (``k_b = Σ fuel_b / Σ (m·d)_b``) lets a driver who alone drives a
    band set that band's reference; fitting ``e`` and ``k`` together removes that bias whenever the drivers'
    trips overlap in band mix. Alternating least squares: ``k`` by non-negative least squares given ``e``,
    then ``e_d = Σ fuel·x / Σ x²`` with ``x = Σ_b k_b (m·d)_b`` given ``k``; ``e`` is normalised to a
    tonne-km-weighted mean of 1, so ``k`` is the fuel per tonne-km of the fleet's average driving.

    Parameters
    ----------
    tonne_km : (n, B) tonne-km per trip and band [t·km]
    fuel_l : (n,) fuel of the trip's moving samples [L]
    group : (n,) integer driver index of each trip, ``0 <= group < n_groups``
    n_groups : number of groups

    Returns
    -------
    k : (B,) fuel per tonne-km per band [L/(t·km)]
    e : (n_groups,) efficiency factors (1 = fleet average; 1.0 for groups without trips)

    Raises
    ------
    ValueError
        shapes disagree, a value is negative or not finite, or a group index is out of range.
    """
    from scipy.optimize import nnls

    x = np.asarray(tonne_km, float)
    f = np.asarray(fuel_l, float)
    g = np.asarray(group, np.int64)
    if x.ndim != 2 or f.shape != (x.shape[0],) or g.shape != f.shape:
        raise ValueError(
            f"tonne_km (n, B), fuel_l (n,) and group (n,) must agree, got shapes {x.shape}, {f.shape}, {g.shape}"
        )
    if not (np.isfinite(x).all() and np.isfinite(f).all()) or (x < 0).any() or (f < 0).any():
        raise ValueError("tonne_km and fuel_l must be finite and >= 0")
    if g.size and (g.min() < 0 or g.max() >= n_groups):
        raise ValueError(f"group indices must be in [0, {n_groups}), got {g.min()}…{g.max()}")
    e = np.ones(n_groups)
    if f.size == 0 or x.sum() <= 0:
        return np.zeros(x.shape[1]), e
    w = np.bincount(g, x.sum(axis=1), n_groups)
    k = nnls(x, f)[0]
    for _ in range(max_iter):
        k = nnls(x * e[g][:, None], f)[0]
        pred = x @ k
        num, den = np.bincount(g, f * pred, n_groups), np.bincount(g, pred * pred, n_groups)
        e, done = efficiency_update(num, den, w, e, tol)
        if done:
            break
    return nnls(x * e[g][:, None], f)[0], e


def efficiency_update(
    num: np.ndarray, den: np.ndarray, w: np.ndarray, e: np.ndarray, tol: float
) -> tuple[np.ndarray, bool]:
    """One alternating step of the band-fuel fit: each group's efficiency ``num / den`` (1 where the group
    has no prediction), normalised to a weighted mean of 1 (weights ``w``); and whether it moved < ``tol``."""
    e_new = np.where(den > 0, num / np.where(den > 0, den, 1.0), 1.0)
    scale = float(w @ e_new / w.sum())
    e_new = e_new / scale if scale > 0 else e_new
    return e_new, float(np.max(np.abs(e_new - e))) < tol


def merge_groups(aggs: list[Mapping[str, Any]], groups: Mapping[Any, np.ndarray]) -> dict[Any, dict[str, Any]]:
    """:func:`merge` of many subsets of ``aggs`` at once, vectorised (same result, one pass).

    Every numeric field is gathered once into an array of shape ``(n_trips, …)``, and each group's sum
    is a masked sum over it, so merging a fleet's period per driver, per truck and in total costs one
    conversion of the per-trip lists instead of one per group and trip.

    Parameters
    ----------
    aggs : per-trip aggregates (:func:`trip_aggregates` documents, as stored)
    groups : group key → integer indices into ``aggs`` of that group's trips

    Returns
    -------
    group key → merged aggregates, equal to ``merge([aggs[i] for i in idx])`` except that a field no trip
    of the group has is present as ``None`` (``merge`` leaves it out)
    """
    keep = np.array([bool(g) and bool(g.get("n_samples")) for g in aggs], bool)
    idx_all = np.flatnonzero(keep)
    scalars: dict[str, np.ndarray] = {}
    nested: dict[str, dict[str, np.ndarray]] = {}
    arrays: dict[str, np.ndarray] = {}
    present: dict[str, np.ndarray] = {}
    nulls: set[str] = set()
    keys = {k for i in idx_all for k in aggs[i]} - {"mass_kg", "mass_method"}
    for k in sorted(keys):
        vals = [aggs[i].get(k) for i in idx_all]
        has = np.array([v is not None for v in vals], bool)
        sample = next((v for v in vals if v is not None), None)
        present[k] = has
        if isinstance(sample, dict):
            sub = sorted({s for v in vals if isinstance(v, dict) for s in v})
            nested[k] = {s: np.array([float((v or {}).get(s) or 0.0) for v in vals]) for s in sub}
            present.update(
                {f"{k}.{s}": np.array([isinstance(v, dict) and v.get(s) is not None for v in vals]) for s in sub}
            )
        elif isinstance(sample, list | np.ndarray):
            shape = np.asarray(sample, float).shape
            arrays[k] = np.array([v if v is not None else np.zeros(shape) for v in vals], float)
        elif isinstance(sample, int | float) and not isinstance(sample, bool):
            scalars[k] = np.array([float(v) if v is not None else 0.0 for v in vals])
        elif sample is None:  # null in every trip (e.g. no fuel counter): stays null
            nulls.add(k)
    ints = {k for k in scalars if all(isinstance(aggs[i].get(k), int) for i in idx_all if aggs[i].get(k) is not None)}
    pos = np.full(len(aggs), -1)
    pos[idx_all] = np.arange(idx_all.size)
    masses = [aggs[i].get("mass_kg") for i in idx_all]
    out: dict[Any, dict[str, Any]] = {}
    for gk, idx in groups.items():
        p = pos[np.asarray(idx, np.int64)]
        p = p[p >= 0]
        if p.size == 0:
            out[gk] = {"trip_masses_kg": [], "n_trips": 0}
            continue
        m: dict[str, Any] = {}
        for k, a in scalars.items():
            if present[k][p].any():
                s = float(a[p].sum())
                m[k] = round(s) if k in ints else s
            else:
                m[k] = None
        for k, subs in nested.items():
            if present[k][p].any():
                # only the sub-keys some trip of this group has, as merge() does
                m[k] = {s: float(a[p].sum()) for s, a in subs.items() if present[f"{k}.{s}"][p].any()}
            else:
                m[k] = None
        for k, a in arrays.items():
            m[k] = a[p].sum(axis=0).tolist() if present[k][p].any() else None
        m.update(dict.fromkeys(nulls))
        m["trip_masses_kg"] = [float(masses[i]) for i in p if masses[i] is not None]
        m["n_trips"] = int(p.size)
        out[gk] = m
    return out
