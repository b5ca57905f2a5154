"""Fixed and adapted drivers with propagated uncertainty (issue 19 items 3–4): the what-if run with the
driver's fitted weights held fixed and with the weights the driver adapts to under feedback (thesis §4.4),
over weight draws and fuel-map replicates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

import numpy as np

from pipelines.drivermodel.aap import FeedbackWeights, Framework, simulate_assisted
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.nmpc import FuelMap, Powertrain
from pipelines.drivermodel.tasks import (
    DriverWeights,
    Headway,
    SimulationOptions,
    SimulationResult,
    TaskKind,
    car_following_scenario,
    drive_cycle_scenario,
)
from pipelines.drivermodel.uncertainty import FuelEnsemble, combine_saving, fuel_litres, weight_draws
from pipelines.drivermodel.vehicle import VehiclePedalModel
from pipelines.drivermodel.whatif import FloatArray, PedalSetting, RunSummary, WhatIfScenario, summarise_run

# --- fixed and adapted drivers with propagated uncertainty (issue 19 items 3–4) ------------------------------


class WhatIfCase(StrEnum):
    """Which driver the what-if runs with feedback (the unassisted baseline is the fitted driver either way)."""

    FIXED = "fixed"  # the fitted weights held fixed under feedback (how the driver and controller share the pedal)
    ADAPTED = "adapted"  # the driver adapted to feedback: their own assisted fit, else the thesis Chapter 4 prior


@dataclass(frozen=True)
class DriverModel:
    """The driver a what-if simulates: fitted weights, their interval, and the vehicle they were fitted on.

    Attributes
    ----------
    weights : the fitted weights (r1 = 1)
    interval : their likelihood interval (:class:`~pipelines.drivermodel.quality.WeightInterval`), or None
    vehicle : the vehicle and pedal model of the fit (the thesis's for sessions; the truck's on-road model)
    hold_s : the driver's intermittent-control interval [s] of the fit
    adapted : the adapted driver (:func:`~pipelines.drivermodel.adaptation.adapted_case`), or None
    """

    weights: DriverWeights
    interval: Any = None
    vehicle: VehiclePedalModel = field(default_factory=VehiclePedalModel)
    hold_s: float = 0.0
    adapted: Any = None


@dataclass(frozen=True)
class CaseResult:
    """One case's differences to the unassisted baseline, per framework, with propagated intervals.

    ``samples`` keeps, per framework and metric, the ``(weights, maps, routes)`` value arrays behind the
    intervals (for the fleet gap); it is not serialised.
    """

    case: str
    source: str
    differences: dict[str, dict[str, Any]]
    detail: dict[str, Any]
    samples: dict[str, dict[str, FloatArray]]

    def as_dict(self) -> dict[str, Any]:
        return {
            "case": self.case,
            "source": self.source,
            "detail": self.detail,
            "differences": {fw: {k: v.as_dict() for k, v in d.items()} for fw, d in self.differences.items()},
        }


@dataclass(frozen=True)
class WhatIfCases:
    """Both cases side by side, the fuel model and its uncertainty, the baseline and the simulation count."""

    cases: dict[str, CaseResult]
    fuel: dict[str, Any]
    baseline: list[RunSummary]
    weight_draws: int
    n_simulations: int
    baseline_samples: dict[str, FloatArray]

    def as_dict(self) -> dict[str, Any]:
        return {
            "cases": {k: v.as_dict() for k, v in self.cases.items()},
            "fuel": self.fuel,
            "baseline": [r.as_dict() for r in self.baseline],
            "weight_draws": self.weight_draws,
            "n_simulations": self.n_simulations,
        }


def _scenario_of(sc: WhatIfScenario, kind: TaskKind, dt_s: float, headway: Headway) -> Any:
    v = sc.on_grid(dt_s)
    if kind is TaskKind.DRIVE_CYCLE:
        return drive_cycle_scenario(v, dt_s), v
    return car_following_scenario(v, dt_s, headway.l_thw_m), v


def _run_values(
    r: SimulationResult, model: VehiclePedalModel, powertrain: Powertrain, models: Sequence[Any]
) -> tuple[FloatArray, float, float, float, float, float]:
    """Fuel [L] per fuel model, distance [m], journey time [s], peak and mean pedal [rad], RMS feedback [N]."""

    travel = model.pedal.max_travel_rad
    traction = model.vehicle.traction_per_rad(travel) * r.pedal_rad
    fuel = fuel_litres(r.t_s, r.speed_mps, traction, 100.0 * r.pedal_rad / travel, models, powertrain)
    dist = float(r.position_m[-1] - r.position_m[0])
    target = (
        float(r.lead_position_m[-1] - r.lead_position_m[0])
        if r.lead_position_m is not None
        else float(np.trapezoid(r.target_speed_mps, r.t_s))
    )
    v_mean = max(target / max(r.metrics.duration_s, 1e-9), 0.1)
    time_s = r.metrics.duration_s + (target - dist) / v_mean
    return fuel, dist, time_s, r.metrics.peak_pedal_rad, r.metrics.mean_pedal_rad, r.metrics.rms_feedback_force_n


def run_whatif_cases(
    driver: DriverModel,
    scenarios: Sequence[WhatIfScenario],
    frameworks: Sequence[Framework | str],
    task: TaskKind | str = TaskKind.DRIVE_CYCLE,
    rho1: float = 0.75,
    feedback: FeedbackWeights | None = None,
    powertrain: Powertrain | None = None,
    ensemble: Any = None,
    dt_s: float = 0.1,
    horizon_s: float = 4.0,
    headway: Headway | None = None,
    pedal: PedalSetting | None = None,
    brake: bool = False,
    cases: Sequence[WhatIfCase | str] = (WhatIfCase.FIXED, WhatIfCase.ADAPTED),
    rng: np.random.Generator | None = None,
    level: float = 0.95,
) -> WhatIfCases:
    """The what-if of :func:`run_whatif` for a ``fixed`` and an ``adapted`` driver, intervals propagated.

    Baseline: the fitted driver without feedback, at each weight draw (:func:`~pipelines.drivermodel.
    uncertainty.weight_draws` of ``driver.interval``). ``fixed``: the same draws under feedback in each
    of ``frameworks`` (ρ1 = ``rho1`` for one-sided/cooperative). ``adapted``: ``driver.adapted``'s
    framework, weights and ρ1 (its own assisted fit, else the thesis prior; one draw per baseline draw,
    paired), so its interval carries the adaptation's spread. Every run's fuel is integrated under the
    point fuel model and each replicate of ``ensemble`` (:func:`~pipelines.drivermodel.uncertainty.
    fuel_ensemble`); savings are combined over weights, maps and routes
    (:func:`~pipelines.drivermodel.uncertainty.combine_saving`).

    Raises
    ------
    DriverModelError
        ``adapted`` requested without ``driver.adapted``; an unknown case or framework.
    """

    kind = TaskKind(task)
    want = [WhatIfCase(c) for c in cases]
    if WhatIfCase.ADAPTED in want and driver.adapted is None:
        raise DriverModelError("cases: 'adapted' needs the adapted driver (adaptation.adapted_case)")
    rng = rng or np.random.default_rng(0)
    pt = powertrain or Powertrain()
    ens = ensemble or FuelEnsemble(FuelMap.from_vecto(), (), "VECTO engine map (no fitted truck map)", "missing")
    models = (ens.point, *ens.draws)
    target = pedal or PedalSetting()
    fb0 = feedback or FeedbackWeights()
    fb = replace(fb0, haptic=fb0.haptic or target.haptic)
    hw = headway or Headway()
    opts = SimulationOptions(horizon_s=horizon_s, headway=hw, brake=brake, hold_s=driver.hold_s)
    fws = [Framework(f) for f in frameworks if Framework(f) is not Framework.NONE]
    draws = weight_draws(driver.weights, driver.interval)
    K = len(draws)
    n_sim = 0
    built = [_scenario_of(sc, kind, dt_s, hw) for sc in scenarios]
    v2s = [target.speed_mps(s.t_s, v) for s, v in built]

    def values(runs: list[list[tuple[FloatArray, float, float, float, float, float]]]) -> dict[str, FloatArray]:
        fuel = np.array([[r[0] for r in row] for row in runs])  # (K, R, M)
        dist = np.array([[r[1] for r in row] for row in runs])
        l100 = 100e3 * fuel / np.maximum(dist, 1.0)[..., None]
        return {
            "l_per_100km": np.transpose(l100, (0, 2, 1)),  # (K, M, R)
            "time_s": np.array([[r[2] for r in row] for row in runs])[:, None, :],
            "peak_pedal_rad": np.array([[r[3] for r in row] for row in runs])[:, None, :],
            "mean_pedal_rad": np.array([[r[4] for r in row] for row in runs])[:, None, :],
            "rms_feedback_force_n": np.array([[r[5] for r in row] for row in runs])[:, None, :],
        }

    base_runs = []
    base_summary: list[RunSummary] = []
    for k, w in enumerate(draws):
        row = []
        for (sc, _), src in zip(built, scenarios, strict=True):
            r = simulate_assisted(sc, w, Framework.NONE, 1.0, fb, driver.vehicle, opts)
            n_sim += 1
            row.append(_run_values(r, driver.vehicle, pt, models))
            if k == K // 2:
                base_summary.append(summarise_run(r, src.name, "none", driver.vehicle, pt, ens.point))
        base_runs.append(row)
    base = values(base_runs)

    def differences(runs_v: dict[str, FloatArray]) -> tuple[dict[str, Any], dict[str, FloatArray]]:
        b, a = base, runs_v
        saving_pct = 100.0 * (b["l_per_100km"] - a["l_per_100km"]) / np.maximum(b["l_per_100km"], 1e-9)
        arrays = {
            "fuel_saving_pct": saving_pct,
            "fuel_saving_l_per_100km": b["l_per_100km"] - a["l_per_100km"],
            "added_time_s": a["time_s"] - b["time_s"],
            "peak_pedal_change_pct": 100.0
            * (a["peak_pedal_rad"] - b["peak_pedal_rad"])
            / np.maximum(b["peak_pedal_rad"], 1e-9),
            "mean_pedal_change_pct": 100.0
            * (a["mean_pedal_rad"] - b["mean_pedal_rad"])
            / np.maximum(b["mean_pedal_rad"], 1e-9),
            "rms_feedback_force_n": a["rms_feedback_force_n"],
        }
        names = {"added_time_s": ("later", "earlier"), "peak_pedal_change_pct": ("higher", "lower")}
        out = {
            k: combine_saving(
                v,
                rng,
                level,
                positive=names.get(k, ("saving", "cost"))[0],
                negative=names.get(k, ("saving", "cost"))[1],
            )
            for k, v in arrays.items()
        }
        return out, arrays

    results: dict[str, CaseResult] = {}
    if WhatIfCase.FIXED in want:
        diffs, samples = {}, {}
        for fw in fws:
            runs = []
            for w in draws:
                row = []
                for (sc, _), v2 in zip(built, v2s, strict=True):
                    r = simulate_assisted(sc, w, fw, rho1, fb, driver.vehicle, opts, feedback_speed_mps=v2)
                    n_sim += 1
                    row.append(_run_values(r, driver.vehicle, pt, models))
                runs.append(row)
            diffs[str(fw)], samples[str(fw)] = differences(values(runs))
        results[str(WhatIfCase.FIXED)] = CaseResult(
            str(WhatIfCase.FIXED),
            "fitted weights held fixed under feedback",
            diffs,
            {"frameworks": [str(f) for f in fws], "rho1": rho1},
            samples,
        )
    if WhatIfCase.ADAPTED in want:
        ad = driver.adapted
        adraws = list(ad.draws) or [ad.point]
        runs = []
        for k in range(K):
            wa, rho_a = adraws[k % len(adraws)]
            if ad.source != "own assisted fit":  # the prior's ratio applied to the paired baseline draw
                name = "q1s" if kind is TaskKind.DRIVE_CYCLE else "q1d"
                ratio = getattr(wa, name) / max(getattr(driver.weights, name), 1e-12)
                wa = replace(draws[k], **{name: float(min(getattr(draws[k], name) * ratio, 1e9))})
            row = []
            for (sc, _), v2 in zip(built, v2s, strict=True):
                r = simulate_assisted(sc, wa, ad.framework, rho_a, fb, driver.vehicle, opts, feedback_speed_mps=v2)
                n_sim += 1
                row.append(_run_values(r, driver.vehicle, pt, models))
            runs.append(row)
        d, s = differences(values(runs))
        results[str(WhatIfCase.ADAPTED)] = CaseResult(
            str(WhatIfCase.ADAPTED), ad.source, {str(ad.framework): d}, ad.as_dict(), {str(ad.framework): s}
        )
    return WhatIfCases(results, ens.as_dict(), base_summary, K, n_sim, base)
