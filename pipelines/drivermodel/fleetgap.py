"""The number a fleet manager can use: each driver's fuel gap to the fleet's best driver, and the share a pedal closes.

Every driver's recorded routes are re-driven by every fitted driver model of the fleet, each on the
vehicle model of the route's own truck (the weights are on one scale, :mod:`~pipelines.drivermodel.onroad`),
without feedback. The *best* driver is the one whose model uses least fuel per 100 km over all the
fleet's routes. A driver's **gap** is their own model's fuel on their own routes minus the best model's
on the same routes, in L/100 km and per cent of their own, with the interval of
:func:`~pipelines.drivermodel.uncertainty.combine_saving` (both drivers' weight draws, the map
replicates, the routes). The **share closed** by an AAP setting is the driver's predicted saving with
that setting (L/100 km, from the what-if) over their gap, with a Monte Carlo interval that pairs the
two (each sampled as the intervals are); it is reported only where the gap itself is detectable.

What the gap measures: the driver model's part of driving style on the driver's own routes (how
tightly the speed is tracked against the force it costs), not the choice of speed itself (the target is
the route as driven).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pipelines.drivermodel.aap import Framework, simulate_assisted
from pipelines.drivermodel.cases import DriverModel, _run_values, _scenario_of
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.nmpc import FuelMap, Powertrain
from pipelines.drivermodel.tasks import Headway, SimulationOptions, TaskKind
from pipelines.drivermodel.uncertainty import NOT_DETECTABLE, FuelEnsemble, SavingInterval, combine_saving, weight_draws
from pipelines.drivermodel.whatif import WhatIfScenario

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FleetDriver:
    """A driver of the fleet: their fitted model, their recorded routes, their truck's fuel map replicates."""

    name: str
    model: DriverModel
    routes: tuple[WhatIfScenario, ...]
    ensemble: FuelEnsemble | None = None
    powertrain: Powertrain | None = None


@dataclass(frozen=True)
class DriverGap:
    """One driver's gap to the fleet's best driver and the share of it each AAP setting closes."""

    driver: str
    best: str
    own_l_per_100km: float
    best_l_per_100km: float
    gap_l_per_100km: SavingInterval
    gap_pct: SavingInterval
    shares_closed: dict[str, dict[str, Any]]

    def as_dict(self) -> dict[str, Any]:
        return {
            "driver": self.driver,
            "best": self.best,
            "own_l_per_100km": self.own_l_per_100km,
            "best_l_per_100km": self.best_l_per_100km,
            "gap_l_per_100km": self.gap_l_per_100km.as_dict(),
            "gap_pct": self.gap_pct.as_dict(),
            "shares_closed": self.shares_closed,
        }


@dataclass(frozen=True)
class FleetGap:
    """The best driver, the fuel of every model on every driver's routes, and each driver's gap."""

    best: str
    mean_l_per_100km: dict[str, float]
    gaps: tuple[DriverGap, ...]
    n_simulations: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "best": self.best,
            "mean_l_per_100km": self.mean_l_per_100km,
            "gaps": [g.as_dict() for g in self.gaps],
            "n_simulations": self.n_simulations,
        }


def _l100(
    d: FleetDriver,
    candidate: DriverModel,
    task: TaskKind,
    dt_s: float,
    horizon_s: float,
    headway: Headway,
    brake: bool,
) -> tuple[FloatArray, int]:
    """Fuel [L/100 km] of ``candidate``'s weight draws on ``d``'s routes and truck: (K, M, R) and the sim count."""
    ens = d.ensemble or FuelEnsemble(FuelMap.from_vecto(), (), "VECTO", "missing")
    models = (ens.point, *ens.draws)
    pt = d.powertrain or Powertrain()
    opts = SimulationOptions(horizon_s=horizon_s, headway=headway, brake=brake, hold_s=candidate.hold_s)
    built = [_scenario_of(sc, task, dt_s, headway) for sc in d.routes]
    out = []
    n = 0
    for w in weight_draws(candidate.weights, candidate.interval):
        row = []
        for sc, _ in built:
            r = simulate_assisted(sc, w, Framework.NONE, 1.0, None, d.model.vehicle, opts)
            n += 1
            fuel, dist, *_ = _run_values(r, d.model.vehicle, pt, models)
            row.append(100e3 * fuel / max(dist, 1.0))
        out.append(row)
    return np.transpose(np.asarray(out), (0, 2, 1)), n


def fleet_gap(
    drivers: Sequence[FleetDriver],
    savings_l_per_100km: Mapping[str, Mapping[str, FloatArray]] | None = None,
    task: TaskKind | str = TaskKind.DRIVE_CYCLE,
    dt_s: float = 0.1,
    horizon_s: float = 4.0,
    headway: Headway | None = None,
    brake: bool = True,
    rng: np.random.Generator | None = None,
    level: float = 0.95,
) -> FleetGap:
    """Each driver's gap to the fleet's best driver model (module docstring), with shares closed by AAP settings.

    ``savings_l_per_100km[driver][setting]`` are the ``(weights, maps, routes)`` saving samples of the
    driver's what-if (:attr:`~pipelines.drivermodel.whatif.CaseResult.samples`, metric
    ``fuel_saving_l_per_100km``), e.g. keyed ``"fixed/decentralised"``. ``brake`` defaults to True: the
    routes are recorded trips with stops.

    Raises
    ------
    DriverModelError
        Fewer than two drivers, or a driver without routes.
    """
    if len(drivers) < 2:
        raise DriverModelError("drivers: the gap to the best driver needs at least two drivers")
    for fd in drivers:
        if not fd.routes:
            raise DriverModelError(f"drivers: {fd.name} has no recorded routes to re-drive")
    kind = TaskKind(task)
    hw = headway or Headway()
    n_sim = 0
    table: dict[str, dict[str, FloatArray]] = {}  # route owner → model → (K, M, R)
    for fd in drivers:
        table[fd.name], n = fuel_table(fd, {fc.name: fc.model for fc in drivers}, kind, dt_s, horizon_s, hw, brake)
        n_sim += n
    return gaps_from_tables(table, savings_l_per_100km, rng, level, n_sim)


def fuel_table(
    owner: FleetDriver,
    candidates: Mapping[str, DriverModel],
    task: TaskKind | str = TaskKind.DRIVE_CYCLE,
    dt_s: float = 0.1,
    horizon_s: float = 4.0,
    headway: Headway | None = None,
    brake: bool = True,
) -> tuple[dict[str, FloatArray], int]:
    """Fuel [L/100 km] of every candidate driver model on ``owner``'s routes and truck, ``(K, M, R)`` each.

    The per-driver half of :func:`fleet_gap` (a driver's simulation job runs it on their own routes).
    """
    kind, hw = TaskKind(task), headway or Headway()
    out, n_sim = {}, 0
    for name, model in candidates.items():
        out[name], n = _l100(owner, model, kind, dt_s, horizon_s, hw, brake)
        n_sim += n
    return out, n_sim


def gaps_from_tables(
    tables: Mapping[str, Mapping[str, FloatArray]],
    savings_l_per_100km: Mapping[str, Mapping[str, FloatArray]] | None = None,
    rng: np.random.Generator | None = None,
    level: float = 0.95,
    n_simulations: int = 0,
) -> FleetGap:
    """The best driver and every driver's gap from the fuel tables of :func:`fuel_table` (one per route owner).

    Raises
    ------
    DriverModelError
        If a table lacks a candidate the others have (every owner's routes must be re-driven by every model).
    """
    rng = rng or np.random.default_rng(0)
    names = list(tables)
    for d in names:
        missing = sorted(set(names) - set(tables[d]))
        if missing:
            raise DriverModelError(f"fuel tables: {d}'s routes were not re-driven by {missing}")
    table = {(d, c): np.asarray(tables[d][c], float) for d in names for c in names}

    def pooled(c: str) -> float:  # the point draw and map, over every route of the fleet
        return float(np.mean(np.concatenate([table[(d, c)][table[(d, c)].shape[0] // 2, 0] for d in names])))

    means = {c: pooled(c) for c in names}
    best = min(names, key=lambda c: means[c])
    gaps = []
    for d in names:
        own, ref = table[(d, d)], table[(d, best)]
        K = min(own.shape[0], ref.shape[0])
        gap = own[:K] - ref[:K]  # paired by weight-draw index and map replicate
        gap_pct = 100.0 * gap / np.maximum(own[:K], 1e-9)
        gi = combine_saving(gap, rng, level, positive="gap", negative="better than the best")
        gp = combine_saving(gap_pct, rng, level, positive="gap", negative="better than the best")
        shares: dict[str, dict[str, Any]] = {}
        for setting, sv in (savings_l_per_100km or {}).get(d, {}).items():
            shares[setting] = _share(np.asarray(sv, float), gap, gi, rng, level)
        gaps.append(
            DriverGap(
                d,
                best,
                float(np.mean(own[own.shape[0] // 2, 0])),
                float(np.mean(ref[ref.shape[0] // 2, 0])),
                gi,
                gp,
                shares,
            )
        )
    return FleetGap(best, means, tuple(gaps), n_simulations)


def _share(
    saving: FloatArray, gap: FloatArray, gi: SavingInterval, rng: np.random.Generator, level: float, n: int = 4000
) -> dict[str, Any]:
    """Saving / gap with a Monte Carlo interval (each side sampled as :func:`combine_saving` does)."""
    if not gi.detectable or gi.mean <= 0:
        return {"share": None, "reading": f"no gap to close: the gap is {gi.reading}"}

    def samples(v: FloatArray) -> FloatArray:
        K, M, R = v.shape
        ks, ms = rng.integers(0, K, n), (rng.integers(1, M, n) if M > 1 else np.zeros(n, int))
        return v[ks[:, None], ms[:, None], rng.integers(0, R, (n, R))].mean(axis=1)

    s, g = samples(saving), samples(gap)
    ok = g > 0
    ratio = s[ok] / g[ok]
    a = (1 - level) / 2
    lo, hi = (float(x) for x in np.quantile(ratio, [a, 1 - a]))
    point = float(np.mean(saving[saving.shape[0] // 2, 0]) / gi.mean)
    if lo <= 0.0 <= hi:
        reading = NOT_DETECTABLE
    elif lo > 1.0:
        reading = "closes all of it (the saving exceeds the gap)"
    elif lo > 0.0:
        reading = "closes part of it"
    else:
        reading = "widens it"
    return {"share": point, "ci_low": lo, "ci_high": hi, "reading": reading}
