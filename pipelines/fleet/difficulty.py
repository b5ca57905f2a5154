"""Difficulty adjustment of the driver score for gross mass, urban share and stop density (ours, issue 15).

A sub-score's figure depends on the work as well as on the driver: an urban delivery round has more
stops, more idling at lights and more hard decelerations per 100 km than a motorway trunk; a heavy truck
needs full pedal on more climbs. The adjustment asks what each figure would have been on the fleet's
average work and scores that.

Model
    Every sub-score figure of :mod:`pipelines.fleet.driver_score` is a ratio ``y = num / den`` of sums
    over trips (coasting / (coasting + braking) time, idle / engine-on time, events / 100 km, …). Per trip
    ``t`` of driver ``d`` with difficulty covariates ``z_t`` (:data:`COVARIATES`: the trip's gross mass [t],
    its urban share of distance (speed < 50 km/h) and its stops per km), the figure is modelled with a
    driver fixed effect::

        y_t = α_d + β_f · z_t + ε_t,    weighted by den_t

    ``β_f`` is the within-driver least-squares slope (each driver's trips centred on the driver's own
    weighted mean), so it is estimated from how the *same* driver's figure moves with the work, not from
    the differences between drivers — a style shared by the drivers of heavy trucks is not taken for
    difficulty. The driver's adjusted figure is::

        y_adj,d = y_d − β_f · (z̄_d − z̄_fleet)

    with ``z̄_d`` the driver's ``den``-weighted mean covariates and ``z̄_fleet`` the fleet's, over the trips
    that have every covariate; the adjusted score is the score of the adjusted figures (same best/worst
    values and weights). The slope is solved on covariates scaled to unit within-driver spread with a
    pseudo-inverse (relative singular-value cut-off :data:`RCOND`), so a covariate that does not vary within
    drivers (or one collinear with another) gets no slope in that direction rather than a wild one. (An
    empirical-Bayes shrinkage of each slope, ``max(0, 1 − se²/β²)``, and one of each driver's adjustment were
    tried on the emulated seeds 1–5 and left the bias larger, README.) A driver's difference from the
    fleet's mean covariates is clipped to :data:`REACH_SD` within-driver standard deviations of the fit: where drivers
    always carry different loads (each truck its own work), the slope is known only over the loads a
    driver varies across, and is not extrapolated beyond them (the adjustment is then partial).

Inputs and missing inputs
    A trip contributes only when it has a measured mass (weighbridge or estimate, not the nominal mass) and
    a distance; otherwise its difficulty is unknown and it is left out of the fit and of ``z̄``. The
    adjustment needs :data:`MIN_RESIDUAL_DOF` trips beyond one per driver (the degrees of freedom of the
    within fit); with fewer, or for a driver without such a trip, there is no adjustment and the report
    says why. Gradient is not a covariate (the pipeline's GPS-altitude gradient on roads without a DEM is
    10–14 mrad off, :file:`README.md`).

Per-trip statistics (mergeable sums)
    :func:`trip_stats` returns, per figure, ``[Σw, Σw·z (K), Σw·zzᵀ (K²), Σnum, Σnum·z (K), Σnum²/w]`` with
    ``w = den``, plus for the overspeed figure (whose configured limit is a report-time setting) the weight
    block, the speed histogram of the samples without a map limit times ``[1, z]`` (``(K+1) × bins``) and
    the count of samples over their map limit times ``[1, z]``; sums over trips are a driver's or a
    period's statistics, so the rollup merges them like every other aggregate.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipelines.fleet.overspeed import configured_fraction

#: the covariates of a trip's difficulty, in this order
COVARIATES = ("mass_t", "urban_share", "stops_per_km")
K = len(COVARIATES)
#: ratio figures (``driver_score.SubScoreSpec.figure``) adjusted from scalar per-trip num/den
RATIO_FIGURES = (
    "coasting_vs_braking",
    "high_pedal_high_speed_share",
    "cruise_share_non_urban",
    "idle_share",
    "harsh_per_100km",
)
OVERSPEED = "overspeed_share"
BLOCK = 1 + K + K * K + 1 + K + 1
WEIGHT_BLOCK = 1 + K + K * K
#: a stop: the speed below 0.5 m/s for at least this long after moving [s]
STOP_MIN_S = 2.0
#: the within fit needs at least this many trips beyond one per driver
MIN_RESIDUAL_DOF = 10
#: relative singular-value cut-off of the scaled within scatter matrix
RCOND = 1e-3
#: a driver's difference from the fleet's mean covariates is used up to this many within-driver standard
#: deviations of the fit (a slope is not extrapolated beyond the variation it was estimated on)
REACH_SD = 2.0


def _f(x: Any) -> float:
    return float(x) if x is not None else 0.0


def count_stops(moving: np.ndarray, rate_hz: float) -> int:
    """Stops: runs of not-moving samples at least :data:`STOP_MIN_S` long that follow a moving sample
    (the stationary start of a trip is not a stop)."""
    still = ~np.asarray(moving, bool)
    if still.size == 0 or not still.any():
        return 0
    m = np.concatenate([[False], still, [False]]).astype(np.int8)
    d = np.diff(m)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    keep = (ends - starts >= STOP_MIN_S * rate_hz) & (starts > 0)
    return int(np.count_nonzero(keep))


def covariates(agg: Mapping[str, Any]) -> np.ndarray | None:
    """The trip's covariates (:data:`COVARIATES`) from its aggregates, ``None`` when one is unknown."""
    mass = agg.get("mass_kg")
    dist = _f(agg.get("distance_m"))
    if mass is None or agg.get("mass_method") == "nominal" or agg.get("mass_assumed") or dist <= 0:
        return None
    urban = _f((agg.get("band_m") or {}).get("urban"))
    n_stops = agg.get("n_stops")
    if n_stops is None:
        return None
    return np.array([float(mass) / 1000.0, urban / dist, float(n_stops) / (dist / 1000.0)])


def ratio_parts(agg: Mapping[str, Any]) -> dict[str, tuple[float, float]]:
    """Per ratio figure the trip's ``(num, den)`` (``(0, 0)`` where the figure's signal was not logged),
    the same ratios ``service.reports`` computes from merged aggregates."""
    sb = agg.get("state_b_s")
    coast, brake = (_f(sb.get("coasting")), _f(sb.get("braking"))) if sb else (0.0, 0.0)
    cov_s = agg.get("cov_s") or {}
    hp = agg.get("high_pedal_high_speed_s")
    cb = agg.get("cruise_band_m")
    cov_band = agg.get("cov_band_m") or {}
    idle = agg.get("idle_s")
    return {
        "coasting_vs_braking": (coast, coast + brake),
        "high_pedal_high_speed_share": (_f(hp), _f(cov_s.get("pedal")) if hp is not None else 0.0),
        "cruise_share_non_urban": (
            (
                _f(cb.get("rural")) + _f(cb.get("motorway")),
                _f(cov_band.get("cruise.rural")) + _f(cov_band.get("cruise.motorway")),
            )
            if cb is not None
            else (0.0, 0.0)
        ),
        "idle_share": (_f(idle), _f(agg.get("engine_on_s")) if idle is not None else 0.0),
        "harsh_per_100km": (_f(agg.get("harsh_accel")) + _f(agg.get("harsh_brake")), _f(agg.get("distance_m")) / 1e5),
    }


def trip_stats(agg: Mapping[str, Any]) -> dict[str, Any]:
    """The mergeable difficulty statistics of one trip's aggregates (empty when a covariate is unknown):
    ``difficulty_n`` (1), ``difficulty_stats`` (``len(RATIO_FIGURES) · BLOCK + WEIGHT_BLOCK`` numbers) and
    ``difficulty_speed_hist`` (``(K+1) × bins``: the speed histogram without a map limit times ``[1, z]``)
    and ``difficulty_overspeed_map`` (``[n, n·z]`` of the samples over their map limit)."""
    z = covariates(agg)
    hist = agg.get("speed_hist_no_map")
    if z is None or hist is None or agg.get("speed_hist") is None:
        return {}
    zz = np.outer(z, z).ravel()
    out: list[float] = []
    for name in RATIO_FIGURES:
        num, den = ratio_parts(agg)[name]
        if den <= 0:
            num = den = 0.0
        out += [den, *(den * z), *(den * zz), num, *(num * z), num * num / den if den > 0 else 0.0]
    h = np.asarray(hist, float)
    w = float(np.sum(agg["speed_hist"]))
    m = float(agg.get("overspeed_map_n") or 0)
    out += [w, *(w * z), *(w * zz)]
    return {
        "difficulty_n": 1,
        "difficulty_stats": [float(x) for x in out],
        "difficulty_speed_hist": np.vstack([h, np.outer(z, h)]).tolist(),
        "difficulty_overspeed_map": [m, *(m * z)],
    }


@dataclass(frozen=True)
class Block:
    """Weighted sums of one figure over a set of trips: ``w`` Σw, ``z`` Σw·z, ``zz`` Σw·zzᵀ, ``y`` Σnum,
    ``zy`` Σnum·z, ``yy`` Σnum²/w (``nan`` for overspeed)."""

    w: float
    z: np.ndarray
    zz: np.ndarray
    y: float
    zy: np.ndarray
    yy: float


def blocks(g: Mapping[str, Any], limit_mps: float, edges_mps: np.ndarray) -> dict[str, Block] | None:
    """The per-figure sums of merged aggregates ``g`` (``None``: no trip with difficulty statistics); the
    overspeed figure's at ``limit_mps``."""
    s = g.get("difficulty_stats")
    h = g.get("difficulty_speed_hist")
    if not s or not g.get("difficulty_n") or h is None:
        return None
    a = np.asarray(s, float)
    out = {}
    for i, name in enumerate(RATIO_FIGURES):
        b = a[i * BLOCK : (i + 1) * BLOCK]
        out[name] = Block(
            float(b[0]),
            b[1 : 1 + K],
            b[1 + K : 1 + K + K * K].reshape(K, K),
            float(b[1 + K + K * K]),
            b[2 + K + K * K : 2 + 2 * K + K * K],
            float(b[-1]),
        )
    b = a[len(RATIO_FIGURES) * BLOCK :]
    hz = np.asarray(h, float)
    yz = hz @ configured_fraction(limit_mps, edges_mps) + np.asarray(
        g.get("difficulty_overspeed_map") or np.zeros(K + 1)
    )
    out[OVERSPEED] = Block(float(b[0]), b[1 : 1 + K], b[1 + K :].reshape(K, K), float(yz[0]), yz[1:], float("nan"))
    return out


@dataclass(frozen=True)
class FigureModel:
    """The fitted difficulty slope of one figure: ``beta`` per covariate (per unit of the covariate),
    ``cov`` its covariance (``nan`` where the residual variance is unknown), ``z_ref`` the fleet's mean
    covariates (weighted as the figure)."""

    beta: np.ndarray
    cov: np.ndarray
    z_ref: np.ndarray
    #: the covariates' within-driver standard deviation in the fit (the adjustment's reach: :data:`REACH_SD`)
    sd_within: np.ndarray


@dataclass(frozen=True)
class DifficultyModel:
    """Per figure its :class:`FigureModel` (``None`` with ``reason`` when the fleet's data cannot fit it)."""

    figures: dict[str, FigureModel]
    n_trips: int
    n_drivers: int
    reason: str | None = None


def fit(drivers: Sequence[Mapping[str, Any]], limit_mps: float, edges_mps: np.ndarray) -> DifficultyModel:
    """The within-driver difficulty slopes of every figure from the drivers' merged aggregates."""
    per: list[tuple[int, dict[str, Block]]] = []
    for g in drivers:
        bl, n = blocks(g, limit_mps, edges_mps), int(g.get("difficulty_n") or 0)
        if bl is not None and n > 0:
            per.append((n, bl))
    n_trips = sum(n for n, _ in per)
    n_drv = len(per)
    if n_trips - n_drv < MIN_RESIDUAL_DOF:
        return DifficultyModel(
            {},
            n_trips,
            n_drv,
            f"too few trips with a measured mass to estimate the difficulty effect: {n_trips} trips of {n_drv} "
            f"drivers, the within-driver fit needs at least {n_drv + MIN_RESIDUAL_DOF}",
        )
    out: dict[str, FigureModel] = {}
    for name in (*RATIO_FIGURES, OVERSPEED):
        W = np.zeros((K, K))
        r = np.zeros(K)
        ssy = 0.0
        sw = 0.0
        sz = np.zeros(K)
        n_f = 0
        g_f = 0
        for n, bl in per:
            b = bl[name]
            if b.w <= 0:
                continue
            W += b.zz - np.outer(b.z, b.z) / b.w
            r += b.zy - b.z * b.y / b.w
            ssy += b.yy - b.y * b.y / b.w
            sw += b.w
            sz += b.z
            n_f += n
            g_f += 1
        if g_f == 0 or n_f - g_f < MIN_RESIDUAL_DOF:
            continue
        d = np.sqrt(np.clip(np.diag(W), 0.0, None))
        ok = d > 1e-12 * max(float(d.max()), 1e-300)
        scale = np.where(ok, d, 1.0)
        Ws = W / np.outer(scale, scale)
        Ws[~ok, :] = 0.0
        Ws[:, ~ok] = 0.0
        P = np.linalg.pinv(Ws, rcond=RCOND, hermitian=True)
        beta = (P @ (r / scale)) / scale
        cov = np.full((K, K), np.nan)
        dof = n_f - g_f - int(np.linalg.matrix_rank(Ws, tol=RCOND * max(float(np.abs(Ws).max()), 1e-300)))
        if np.isfinite(ssy) and dof > 0:
            sigma2 = max(ssy - float(beta @ r), 0.0) / dof
            cov = sigma2 * P / np.outer(scale, scale)
        out[name] = FigureModel(beta, cov, sz / sw, np.sqrt(np.clip(np.diag(W), 0.0, None) / sw))
    return DifficultyModel(out, n_trips, n_drv)


@dataclass(frozen=True)
class Adjustment:
    """One driver's adjustment of one figure: ``delta`` (added to the figure), its standard error, and the
    driver's mean covariates (weighted as the figure)."""

    delta: float
    se: float
    z: np.ndarray


def adjust(
    model: DifficultyModel, g: Mapping[str, Any], limit_mps: float, edges_mps: np.ndarray
) -> dict[str, Adjustment]:
    """The adjustment of each figure of driver aggregates ``g`` (figures the model or the driver lack are
    absent)."""
    bl = blocks(g, limit_mps, edges_mps)
    if bl is None:
        return {}
    out = {}
    for name, fm in model.figures.items():
        b = bl[name]
        if b.w <= 0:
            continue
        z = b.z / b.w
        reach = REACH_SD * fm.sd_within
        dz = np.clip(z - fm.z_ref, -reach, reach)
        var = float(dz @ fm.cov @ dz)
        delta = -float(fm.beta @ dz)
        out[name] = Adjustment(delta, float(np.sqrt(var)) if np.isfinite(var) and var >= 0 else float("nan"), z)
    return out


def mean_covariates(g: Mapping[str, Any]) -> dict[str, float] | None:
    """The distance-weighted mean covariates of merged aggregates ``g`` (``None`` without statistics)."""
    s = g.get("difficulty_stats")
    if not s or not g.get("difficulty_n"):
        return None
    i = RATIO_FIGURES.index("harsh_per_100km") * BLOCK
    w = float(s[i])
    if w <= 0:
        return None
    return {c: float(s[i + 1 + j]) / w for j, c in enumerate(COVARIATES)}
