"""Honest intervals for what-if savings: routes, the driver's fitted weights and the truck's fuel map (issue 19 item 4).

A what-if saving is a difference between two runs of one deterministic model; its interval across
routes alone says nothing about how sure the *model* is. Three sources are propagated here:

* **routes** — the route-to-route spread (bootstrap over routes, and the t-interval of the route means);
* **the driver's weights** — the fit's likelihood interval (:class:`~pipelines.drivermodel.quality.WeightInterval`)
  sampled at fixed quantiles of a split-normal in log10 weight (:func:`weight_draws`), every route
  re-simulated per draw;
* **the truck's fuel map** — replicates of the fitted map (:func:`fuel_ensemble`): the trip bootstrap of
  the power-based map, or the bin bootstrap of the (v, φ) map (the thesis's least-squares units); the
  fuel of every simulated run is re-integrated per replicate (no re-simulation).

:func:`combine_saving` mixes them by Monte Carlo: a weight draw, a map replicate and a bootstrap sample
of routes per sample; the percentile interval of the mean saving is reported with each source's own
spread. An interval that contains 0 is "no effect detectable at this data volume" — the saving is not
distinguishable from nothing with the routes, fits and maps at hand.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.fuelmodels import PedalMapFuel, PowerMapFuel, fuel_model_from_maps
from pipelines.drivermodel.nmpc import FuelMap, Powertrain
from pipelines.drivermodel.quality import WeightInterval
from pipelines.drivermodel.tasks import DriverWeights

FloatArray = npt.NDArray[np.float64]

#: How an interval that contains 0 is reported.
NOT_DETECTABLE = "no effect detectable at this data volume"
#: How a one-route prediction is reported (no route spread: not an interval).
SINGLE_ROUTE = "not assessable from one route (no route-to-route spread)"

#: Quantiles at which the weight interval is sampled (a five-point quadrature of the split normal).
WEIGHT_QUANTILES = (0.1, 0.3, 0.5, 0.7, 0.9)


@dataclass(frozen=True)
class FuelEnsemble:
    """The what-if's fuel model and replicates of it.

    Attributes
    ----------
    point : the fuel model of the point prediction (the truck's fitted map, or VECTO)
    draws : replicates of the map (empty when its uncertainty is unknown)
    description : what the point model is
    uncertainty : where the replicates come from, or why there are none
    """

    point: Any
    draws: tuple[Any, ...]
    description: str
    uncertainty: str

    def as_dict(self) -> dict[str, Any]:
        return {"fuel_model": self.description, "map_uncertainty": self.uncertainty, "n_map_draws": len(self.draws)}


def fuel_ensemble(
    maps: Mapping[str, Any] | None, powertrain: Powertrain, rng: np.random.Generator, n_draws: int = 40
) -> FuelEnsemble:
    """The fuel model of a what-if (:func:`~pipelines.drivermodel.whatif.fuel_model_from_maps`) with its replicates.

    The power-based map's replicates are its trip bootstrap (``maps["power_fuel"]["bootstrap"]``, stored
    by the map fit); the (v, φ) map's are a bin bootstrap of its steady bins
    (``maps["fuel"]["steady"]["bins"]``, :func:`pipelines.fleet.traction_map.bootstrap_bin_fit`). Without
    either the uncertainty is reported as missing, never assumed.
    """

    point, desc = fuel_model_from_maps(maps, powertrain)
    if isinstance(point, PowerMapFuel):
        boot = (maps or {}).get("power_fuel", {}).get("bootstrap") or {}
        reps = boot.get("draws") or []
        if len(reps) >= 2:
            idx = rng.choice(len(reps), size=min(n_draws, len(reps)), replace=False)
            draws = tuple(PowerMapFuel(tuple(float(x) for x in reps[i]), point.drivetrain_efficiency) for i in idx)
            return FuelEnsemble(
                point, draws, desc, f"trip bootstrap of the power-based fuel map ({len(draws)} replicates)"
            )
        return FuelEnsemble(
            point, (), desc, "missing: the power-based map carries no bootstrap (refit the truck's maps)"
        )
    if isinstance(point, PedalMapFuel):
        bins = ((maps or {}).get("fuel", {}).get("steady") or {}).get("bins")
        if bins:
            from pipelines.fleet.fuel_map import FUEL_TERMS
            from pipelines.fleet.selection import MapDataError
            from pipelines.fleet.traction_map import BinStats, bootstrap_bin_fit

            try:
                bs = bootstrap_bin_fit(BinStats.from_dict(bins), FUEL_TERMS, 20, rng, n_boot=max(n_draws, 2))
            except (MapDataError, KeyError, ValueError) as exc:  # a degenerate bin set: say so, invent nothing
                return FuelEnsemble(point, (), desc, f"missing: bin bootstrap of the (v, φ) map failed ({exc})")
            pdraws = tuple(PedalMapFuel(tuple(float(c) for c in d)) for d in bs.draws[:n_draws])
            return FuelEnsemble(point, pdraws, desc, f"bin bootstrap of the (v, φ) fuel map ({len(pdraws)} replicates)")
        return FuelEnsemble(point, (), desc, "missing: the (v, φ) map carries no bins to bootstrap")
    if not isinstance(point, FuelMap):
        return FuelEnsemble(point, (), desc, "missing: unknown fuel model")
    return FuelEnsemble(point, (), desc, "missing: the VECTO engine map is not fitted to this truck (no replicates)")


def fuel_litres(
    t_s: FloatArray,
    speed_mps: FloatArray,
    traction_n: FloatArray,
    pedal_pct: FloatArray,
    models: Sequence[Any],
    powertrain: Powertrain,
) -> FloatArray:
    """Fuel [L] of one run under each of ``models`` (engine off at standstill), vectorised over the power maps.

    The engine operating point (gear choice, eq 3.1–3.3 inverted) is computed once; the power maps'
    polynomials are evaluated for all replicates in one product.
    """

    t = np.asarray(t_s, float)
    moving = np.asarray(speed_mps, float) > 0.1
    dts = np.diff(t)
    wt = np.zeros(t.size)  # trapezoid weights: ∫ r dt = r · wt [h after / 3600]
    wt[:-1] += 0.5 * dts
    wt[1:] += 0.5 * dts
    wt = wt * moving / 3600.0
    out = np.empty(len(models))
    power = [i for i, m in enumerate(models) if isinstance(m, PowerMapFuel)]
    if power:
        from pipelines.fleet.fuel_map import POWER_SCALE_W, POWER_TERMS

        w, T = powertrain.engine_operating_point(speed_mps, traction_n)
        eta = models[power[0]].drivetrain_efficiency
        p = np.maximum(eta * T * w, 0.0) / POWER_SCALE_W
        X = np.stack([w**i * p**j for i, j in POWER_TERMS])  # (k, n)
        C = np.asarray([models[i].coefficients for i in power])  # (m, k)
        out[power] = np.maximum(C @ X, 0.0) @ wt
    w_T: tuple[FloatArray, FloatArray] | None = None
    for i, m in enumerate(models):
        if i in power:
            continue
        if isinstance(m, PedalMapFuel):
            rate = m.fuel_rate_lph_speed_pedal(speed_mps, pedal_pct)
        else:
            w_T = w_T or powertrain.engine_operating_point(speed_mps, traction_n)
            rate = m.fuel_rate_lph(*w_T)
        out[i] = float(rate @ wt)
    return out


def weight_draws(
    weights: DriverWeights, interval: WeightInterval | None, quantiles: Sequence[float] = WEIGHT_QUANTILES
) -> tuple[DriverWeights, ...]:
    """The fitted weights at fixed quantiles of their interval (a split normal in log10, the interval its 95 %).

    The estimate is the median; each side's σ is that side's half-width / 1.96 (likelihood intervals are
    asymmetric in log weight). Without an interval the weights alone.
    """
    if interval is None:
        return (weights,)
    z0 = math.log10(max(interval.estimate, 1e-12))
    zl, zh = math.log10(max(interval.low, 1e-12)), math.log10(max(interval.high, 1e-12))
    k = float(stats.norm.ppf(0.5 + interval.level / 2))
    out = []
    for q in quantiles:
        g = float(stats.norm.ppf(q))
        z = z0 + g * ((z0 - zl) if g < 0 else (zh - z0)) / k
        out.append(replace(weights, **{interval.name: float(min(10.0**z, 1e9))}))
    return tuple(out)


@dataclass(frozen=True)
class SavingInterval:
    """A what-if effect with its propagated interval and each source's share.

    Attributes
    ----------
    mean : the point prediction (point weights, point map, mean over routes)
    low, high : the combined percentile interval at ``level``
    expected : the mean over every weight draw, map replicate and route (the Monte Carlo mean)
    routes, weights, fuel_map : each source's own interval (the others at their point), None when absent
    detectable : the combined interval excludes 0
    reading : "saving" / "cost" / :data:`NOT_DETECTABLE`
    """

    mean: float
    low: float
    high: float
    level: float
    routes: tuple[float, float]
    weights: tuple[float, float] | None
    fuel_map: tuple[float, float] | None
    n_routes: int
    detectable: bool
    reading: str
    expected: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        return {
            "mean": self.mean,
            "expected": self.expected,
            "ci_low": self.low,
            "ci_high": self.high,
            "level": self.level,
            "n": self.n_routes,
            "routes": list(self.routes),
            "weights": None if self.weights is None else list(self.weights),
            "fuel_map": None if self.fuel_map is None else list(self.fuel_map),
            "detectable": self.detectable,
            "reading": self.reading,
        }


def _t_interval(x: FloatArray, level: float) -> tuple[float, float]:
    m = float(np.mean(x))
    if x.size < 2:
        return (m, m)
    h = float(stats.t.ppf(0.5 + level / 2, x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))
    return (m - h, m + h)


def combine_saving(
    values: FloatArray,
    rng: np.random.Generator,
    level: float = 0.95,
    n_samples: int = 4000,
    positive: str = "saving",
    negative: str = "cost",
) -> SavingInterval:
    """Propagate routes, weights and map: ``values[k, m, r]`` for weight draw k, map m (0 = point), route r.

    The point weights are the middle draw (``k = K // 2``, the median of :func:`weight_draws`). Each
    Monte Carlo sample takes a random weight draw, a random map (the replicates; the point map when there
    are none) and a bootstrap sample of the routes, and averages over routes.
    """
    v = np.asarray(values, float)
    if v.ndim != 3 or min(v.shape) < 1:
        raise DriverModelError(f"values must be (weights, maps, routes) with every size >= 1, got {v.shape}")
    K, M, R = v.shape
    k0 = K // 2
    a = (1 - level) / 2
    mean = float(np.mean(v[k0, 0]))
    routes = _t_interval(v[k0, 0], level)
    wq = tuple(float(x) for x in np.quantile(v[:, 0].mean(axis=1), [a, 1 - a])) if K > 1 else None
    mq = tuple(float(x) for x in np.quantile(v[k0, 1:].mean(axis=1), [a, 1 - a])) if M > 1 else None
    ks = rng.integers(0, K, n_samples)
    ms = rng.integers(1, M, n_samples) if M > 1 else np.zeros(n_samples, int)
    rs = rng.integers(0, R, (n_samples, R))
    samples = v[ks[:, None], ms[:, None], rs].mean(axis=1)
    lo, hi = (float(x) for x in np.quantile(samples, [a, 1 - a]))
    lo, hi = min(lo, routes[0]), max(hi, routes[1])  # never narrower than the routes' own interval
    detectable = not (lo <= 0.0 <= hi) and R >= 2
    reading = NOT_DETECTABLE if not detectable else (positive if mean > 0 else negative)
    if R < 2:  # one route: the route-to-route spread is unknown, so no interval can be claimed
        reading = f"{SINGLE_ROUTE}; point {positive if mean > 0 else negative}"
    expected = float(np.mean(v[:, 1:] if M > 1 else v))
    return SavingInterval(mean, lo, hi, level, routes, wq, mq, R, detectable, reading, expected)  # type: ignore[arg-type]
