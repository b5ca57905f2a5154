"""What-if simulations of an Active Accelerator Pedal for a driver, and pedal-strategy optimisation.

For a driver's fitted weights (from sessions or on-road fitting), a truck and a set of scenarios
(standard cycles, or the speed profiles of their own recorded trips), each scenario is driven without
feedback and with each framework (Chapter 4; ``aap``); predicted fuel comes from the truck's fitted maps
when the spec carries them (:func:`fuel_model_from_maps`: the power-based map through the gear choice,
else the eq 2.5 (v, φ) map), otherwise the VECTO engine map (``nmpc.Powertrain``/``FuelMap``), journey
time from the distance shortfall, and the differences to the unassisted run are summarised with t-based
95 % confidence intervals across scenarios.

What the model can and cannot predict. A what-if holds the driver's fitted weights fixed: it predicts
how the fitted driver (eq 4.4) and the controller (eq 4.5) share the pedal, not how a human would adapt
to feedback over weeks (the thesis's ≈ 20 % lower peak pedal, §4.6, came from humans who changed). On-road
fits track their own recorded trace tightly (q1s ~ 1e3–5e3 against the controller's q2s = 80), so at a
steady cruise the speed moves towards the controller's target by only about q2s / (q1s + q2s) of the gap
(70–80 % of that share; the force costs take the rest; tested). Pedal settings (:class:`PedalSetting`):

* ``target="scenario"`` (the thesis, §4.4.1): the controller's speed reference is the driver's own
  trace, so there is little to push towards; ``target="eco"``: the trace capped at a fleet eco speed
  (default 80 km/h) and optionally acceleration-limited (:func:`eco_speed_profile`): the controller
  pushes back only where the driver is above eco, so a faster driver is pushed more.
* ``haptic``: in the thesis's loop the motor may press a pedal the driver has released. Where the
  controller plans to push, the decentralised driver's best response (eq 4.1 with 4.4) is to push less,
  down to nothing, and the motor alone then drives the truck (6–8 % of the time on emulated trips,
  3 N on average); the prediction is a fuel *increase*. ``haptic=True`` forbids it (``f2 ≤ 0`` while
  ``f1 = 0``): a haptic pedal pushes against the foot, it does not press the pedal for the driver.
  (A counterforce-only motor, ``f2 ≤ 0`` always, was tried and rejected: the two players' loop then
  chatters, ~230 pedal reversals a minute against ~45 unassisted.)
* ``brake`` (a driver-model extension, :class:`~pipelines.drivermodel.tasks.SimulationOptions`): the
  thesis's drivers had no brake (§3.3.1) and its cycles are made coastable (``limit_deceleration``,
  ≈ 0.1 m/s²); recorded trips stop at 1–1.4 m/s², so the brake-less model overshoots them (RMS speed
  error ~4 m/s, 10–34 % more distance than the trip, 14 % on average). With ``brake`` the driver
  brakes to the target when off the accelerator (RMS error 0.02 m/s); braked kinetic energy is lost,
  fairly in both runs.

Measured on an emulated month (2 trucks × 30 days, one trip a day, first 600 s of each; fitted truck maps;
decentralised; mean [95 % CI] over the 30 routes, fleet seed 21 / seed 7): the thesis setting predicts
−0.28 [−0.35, −0.21] % (aggressive) vs −0.09 [−0.12, −0.05] % (economical) / −0.72 vs −0.37 %;
brake + haptic with the scenario target +0.61 [0.52, 0.70] vs +0.28 [0.25, 0.31] / +0.32 vs +0.13;
the eco pedal (80 km/h, haptic, brake) +0.59 [0.47, 0.72] vs +0.27 [0.24, 0.31] / +0.47 [0.37, 0.57]
vs +0.12 [0.06, 0.18]. In traction work per km (the energy the truck must deliver, independent of the
fuel map) the eco cap is what separates the drivers: it cuts the aggressive driver's by 0.3 pp more
than the scenario target (−0.32 → −0.01 %, −0.15 → +0.12 %) and leaves the economical driver's unchanged
(−0.37 → −0.35 %, −0.22 → −0.22 %): only the aggressive driver is above eco. The level of the fuel
saving (how much of it is positive) depends on the fuel map: with the VECTO map the eco savings are
−0.09 vs −0.41 % / +0.04 vs −0.37 % (the same ordering). An acceleration limit costs fuel in this model
(a tight driver fights the pedal and catches up later: −3.7 % with 0.3 m/s² on a synthetic stop-and-go
profile), so it is off by default. Savings from anticipation (coasting into a slow-down instead of
braking) stay out of reach: the fitted driver already previews their trace exactly, and the controller
previews only by constant acceleration. The defaults (``target="scenario"``, ``haptic=False``,
``brake=False``) are the thesis's model.
The non-linear MPC (Appendix 2) is available for unassisted runs where the vehicle's non-linearity matters.

Pedal strategy optimisation (thesis future work §5.2.5): search the feedback controller's weights
(q2s, q2φ) to maximise the predicted fuel saving subject to limits a driver would accept (RMS
feedback force, added journey time, speed-error increase) and report the Pareto front of saving vs
RMS feedback force.

:func:`run_simulation` runs one driver's :class:`WhatIfSpec` for the worker and the CLI; the service
validates requests with its schema (``service/simulations/schemas.py``) at submission and builds the spec.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats

from pipelines.drivermodel.aap import FeedbackWeights, Framework, simulate_assisted
from pipelines.drivermodel.cycles import limit_deceleration, load_cycle, modify_cycle
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.fuelmodels import PedalMapFuel
from pipelines.drivermodel.nmpc import FuelMap, FuelModel, NmpcOptions, Powertrain, simulate_nmpc
from pipelines.drivermodel.tasks import (
    DriverWeights,
    Headway,
    SimulationOptions,
    SimulationResult,
    TaskKind,
    car_following_scenario,
    drive_cycle_scenario,
)
from pipelines.drivermodel.vehicle import VehiclePedalModel

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class WhatIfScenario:
    """A route to drive: a speed profile [m/s] over time [s] (a cycle or a recorded trip)."""

    name: str
    t_s: FloatArray
    speed_mps: FloatArray

    def __post_init__(self) -> None:
        if self.t_s.shape != self.speed_mps.shape or self.t_s.size < 3 or np.any(np.diff(self.t_s) <= 0):
            raise DriverModelError(f"scenario {self.name!r}: t_s and speed_mps must be one length >= 3, t increasing")
        if np.any(self.speed_mps < 0) or np.max(self.speed_mps) > 45:
            raise DriverModelError(f"scenario {self.name!r}: speed_mps must be in [0, 45] m/s")

    def on_grid(self, dt_s: float) -> FloatArray:
        t = np.arange(0.0, self.t_s[-1] - self.t_s[0] + 1e-9, dt_s)
        return np.interp(t + self.t_s[0], self.t_s, self.speed_mps)


def cycle_scenario(
    name: str, modify: bool = True, duration_s: float | None = 240.0, max_decel_mps2: float | None = 0.1
) -> WhatIfScenario:
    """A shipped cycle as a what-if scenario: stop-free (§3.3.1), truncated and coastable by default."""
    c = load_cycle(name)
    if modify:
        c = modify_cycle(c, duration_s=duration_s)
    elif duration_s is not None:
        c = c.truncate(duration_s)
    if max_decel_mps2 is not None:
        c = limit_deceleration(c, max_decel_mps2)
    return WhatIfScenario(c.name, c.t_s, c.speed_mps)


class FeedbackTargetKind(StrEnum):
    """Whose speed profile the feedback controller tracks (the speed entry of its reference r2, eq 4.5)."""

    SCENARIO = "scenario"  # the thesis's experiments (§4.4.1): the same speed profile as the driver
    ECO = "eco"  # an eco target derived from the scenario (:func:`eco_speed_profile`)


#: Default fleet eco speed [m/s] of the ``eco`` pedal setting: 80 km/h, below the 90 km/h truck limiter.
ECO_SPEED_MPS = 80.0 / 3.6


@dataclass(frozen=True)
class PedalSetting:
    """A pedal setting beyond the feedback weights: the controller's speed reference and how its motor acts.

    ``target="scenario"`` is the thesis's setting (§4.4.1): the controller's speed reference r2 (eq 4.5;
    T2 of eq 4.7) is the driver's own target (a cycle or their recorded trip), so it acts mainly through
    the pedal weight q2φ. ``target="eco"`` is a speed-limiting / eco-driving pedal (the haptic
    speed-limiting AAPs of §1.2.2): r2 is the scenario capped at ``max_speed_mps`` with accelerations
    limited to ``max_accel_mps2`` when given (:func:`eco_speed_profile`), so the controller pushes back
    only when the driver is faster, or accelerates harder, than eco; the driver's own target and weights are
    unchanged. ``haptic=True``: the motor only acts through the driver's foot: it cannot press a pedal
    the driver has released (``f2 ≤ 0`` while ``f1 = 0``; :attr:`aap.FeedbackWeights.haptic`). The
    thesis's model (``haptic=False``) lets the motor alone press the pedal and drive the truck.

    Attributes
    ----------
    target : scenario | eco
    max_speed_mps : fleet eco speed [m/s] (eco only), in [1, 45]
    max_accel_mps2 : eco acceleration [m/s²] (eco only), in [0.05, 3]; None (default): no limit. With
        fitted drivers who track their own trace tightly a limit makes them fight the pedal and catch up
        later, which costs fuel in this model (see the module docstring)
    haptic : the motor cannot press a released pedal
    """

    target: FeedbackTargetKind = FeedbackTargetKind.SCENARIO
    max_speed_mps: float = ECO_SPEED_MPS
    max_accel_mps2: float | None = None
    haptic: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_speed_mps) and 1.0 <= self.max_speed_mps <= 45.0):
            raise DriverModelError(f"PedalSetting.max_speed_mps must be in [1, 45] m/s, got {self.max_speed_mps!r}")
        if self.max_accel_mps2 is not None and not (
            math.isfinite(self.max_accel_mps2) and 0.05 <= self.max_accel_mps2 <= 3.0
        ):
            raise DriverModelError(
                f"PedalSetting.max_accel_mps2 must be in [0.05, 3] m/s², got {self.max_accel_mps2!r}"
            )

    def speed_mps(self, t_s: FloatArray, speed_mps: FloatArray) -> FloatArray | None:
        """The controller's speed reference on a scenario (None: the scenario's own, the thesis default)."""
        if self.target is FeedbackTargetKind.SCENARIO:
            return None
        return eco_speed_profile(t_s, speed_mps, self.max_speed_mps, self.max_accel_mps2)

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"target": str(self.target), "haptic": self.haptic}
        if self.target is FeedbackTargetKind.ECO:
            d["max_speed_mps"] = self.max_speed_mps
            if self.max_accel_mps2 is not None:
                d["max_accel_mps2"] = self.max_accel_mps2
        return d


def eco_speed_profile(
    t_s: FloatArray, speed_mps: FloatArray, max_speed_mps: float, max_accel_mps2: float | None = None
) -> FloatArray:
    """The eco target [m/s]: the largest profile under both ``speed_mps`` and ``max_speed_mps`` rising <= ``a``.

    ``w(t) = min_{τ ≤ t} (u(τ) + a (t − τ))`` with ``u = min(v, v_eco)`` (a running minimum, the
    mirror of :func:`pipelines.drivermodel.cycles.limit_deceleration`): where the driver's profile
    accelerates faster than ``a`` the eco target rises at ``a`` and rejoins it later; decelerations are
    kept. Parameters: ``t_s`` [s] increasing, ``speed_mps`` [m/s] of the same shape, ``max_speed_mps``
    [m/s] > 0, ``max_accel_mps2`` (``a``) [m/s²] > 0 or None (only the cap).

    Raises
    ------
    DriverModelError
        On mismatched shapes or non-positive limits.
    """
    t = np.asarray(t_s, float)
    v = np.asarray(speed_mps, float)
    if t.shape != v.shape or t.ndim != 1:
        raise DriverModelError(
            f"eco_speed_profile: t_s and speed_mps must be 1-D of one shape, got {t.shape}, {v.shape}"
        )
    if not (max_speed_mps > 0 and (max_accel_mps2 is None or max_accel_mps2 > 0)):
        raise DriverModelError(f"eco_speed_profile: limits must be > 0, got {max_speed_mps!r}, {max_accel_mps2!r}")
    u = np.minimum(v, max_speed_mps)
    if max_accel_mps2 is None:
        return u
    tau = t - t[0]
    return np.minimum.accumulate(u - max_accel_mps2 * tau) + max_accel_mps2 * tau


@dataclass(frozen=True)
class RunSummary:
    """Predicted outcome of one scenario under one framework."""

    scenario: str
    framework: str
    fuel_l: float
    fuel_l_per_100km: float
    journey_time_s: float
    rms_speed_error_mps: float
    rms_distance_error_m: float | None
    peak_pedal_rad: float
    mean_pedal_rad: float
    rms_driver_force_n: float
    rms_feedback_force_n: float

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Difference:
    """Mean difference (framework − unassisted) across scenarios with a 95 % confidence interval."""

    mean: float
    ci_low: float
    ci_high: float
    n: int

    def as_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


def mean_ci(x: Sequence[float], level: float = 0.95) -> Difference:
    """Mean and t-based confidence interval (degenerate to the mean for one scenario)."""
    a = np.asarray(x, float)
    m = float(np.mean(a))
    if a.size < 2:
        return Difference(m, m, m, int(a.size))
    h = float(stats.t.ppf(0.5 + level / 2, a.size - 1) * np.std(a, ddof=1) / math.sqrt(a.size))
    return Difference(m, m - h, m + h, int(a.size))


@dataclass(frozen=True)
class WhatIfReport:
    """Runs per framework and scenario, and differences to the unassisted runs."""

    runs: dict[str, list[RunSummary]]
    differences: dict[str, dict[str, Difference]]

    def as_dict(self) -> dict[str, Any]:
        return {
            "runs": {k: [r.as_dict() for r in v] for k, v in self.runs.items()},
            "differences": {k: {m: d.as_dict() for m, d in v.items()} for k, v in self.differences.items()},
        }


def summarise_run(
    r: SimulationResult,
    scenario: str,
    framework: str,
    model: VehiclePedalModel,
    powertrain: Powertrain,
    fuel: FuelModel | PedalMapFuel,
    traction_n: FloatArray | None = None,
) -> RunSummary:
    """Fuel (fuel map through the gear choice, or the truck's (v, φ) map), journey time and pedal/force metrics."""
    from pipelines.drivermodel.nmpc import fuel_used_l

    if isinstance(fuel, PedalMapFuel):  # eq 2.5 on speed and pedal % of full travel; engine off at standstill
        rate = fuel.fuel_rate_lph_speed_pedal(r.speed_mps, 100.0 * r.pedal_rad / model.pedal.max_travel_rad)
        fuel_l = float(np.trapezoid(rate * (r.speed_mps > 0.1), r.t_s) / 3600.0)
    else:
        if traction_n is None:  # the linear model's traction (eq 3.1–3.3)
            traction_n = model.vehicle.traction_per_rad(model.pedal.max_travel_rad) * r.pedal_rad
        fuel_l = fuel_used_l(r.t_s, r.speed_mps, traction_n, powertrain, fuel)
    dist = float(r.position_m[-1] - r.position_m[0])
    if r.lead_position_m is not None:
        target_dist = float(r.lead_position_m[-1] - r.lead_position_m[0])
    else:
        target_dist = float(np.trapezoid(r.target_speed_mps, r.t_s))
    v_mean = max(target_dist / max(r.metrics.duration_s, 1e-9), 0.1)
    m = r.metrics
    return RunSummary(
        scenario,
        framework,
        fuel_l,
        100e3 * fuel_l / max(dist, 1.0),
        m.duration_s + (target_dist - dist) / v_mean,
        m.rms_speed_error_mps,
        m.rms_distance_error_m,
        m.peak_pedal_rad,
        m.mean_pedal_rad,
        m.rms_pedal_force_n,
        m.rms_feedback_force_n,
    )


def run_whatif(
    weights: DriverWeights,
    scenarios: Sequence[WhatIfScenario],
    frameworks: Sequence[Framework | str],
    task: TaskKind | str = TaskKind.DRIVE_CYCLE,
    rho1: float = 0.75,
    feedback: FeedbackWeights | None = None,
    model: VehiclePedalModel | None = None,
    powertrain: Powertrain | None = None,
    fuel: FuelModel | PedalMapFuel | None = None,
    dt_s: float = 0.1,
    horizon_s: float = 4.0,
    headway: Headway | None = None,
    nonlinear: bool = False,
    pedal: PedalSetting | None = None,
    brake: bool = False,
) -> WhatIfReport:
    """Simulate every scenario without feedback and with each framework; summarise and difference.

    ``pedal`` is the pedal setting (:class:`PedalSetting`: the controller's speed reference and
    whether its motor is haptic-only; default the thesis's). ``brake=True`` lets the simulated driver
    brake when off the accelerator and faster than their target (``SimulationOptions.brake``; for
    recorded trips with stops, which the thesis's brake-less model cannot follow). ``nonlinear=True``
    drives the unassisted runs with the Appendix 2 controller (speed weight q1s) instead of the linear
    model; frameworks with feedback always use the linear model. ``fuel`` is the fuel model
    (:func:`fuel_model_from_maps`: the truck's fitted maps when it has them), default VECTO.
    """
    kind = TaskKind(task)
    model = model or VehiclePedalModel()
    pt = powertrain or Powertrain()
    fuel = fuel or FuelMap.from_vecto()
    opts = SimulationOptions(horizon_s=horizon_s, headway=headway or Headway(), brake=brake)
    target = pedal or PedalSetting()
    fb0 = feedback or FeedbackWeights()
    feedback = replace(fb0, haptic=fb0.haptic or target.haptic)
    fws = [Framework.NONE] + [Framework(f) for f in frameworks if Framework(f) is not Framework.NONE]
    runs: dict[str, list[RunSummary]] = {str(f): [] for f in fws}
    for sc in scenarios:  # loop over routes and frameworks, not samples
        v = sc.on_grid(dt_s)
        scen = (
            drive_cycle_scenario(v, dt_s)
            if kind is TaskKind.DRIVE_CYCLE
            else car_following_scenario(v, dt_s, opts.headway.l_thw_m)
        )
        v2 = target.speed_mps(scen.t_s, v)
        for fw in fws:
            if fw is Framework.NONE and nonlinear:
                nfuel = fuel if not isinstance(fuel, PedalMapFuel) else FuelMap.from_vecto()  # NMPC cost: engine map
                res, _ = simulate_nmpc(
                    scen.t_s, v, None, model.pedal, pt, NmpcOptions(q_speed=max(weights.q1s, 1.0), dt_s=0.02), nfuel
                )
                s = summarise_run(
                    res,
                    sc.name,
                    str(fw),
                    model,
                    pt,
                    fuel,
                    pt.traction_n(res.speed_mps, res.pedal_rad / model.pedal.max_travel_rad),
                )
            else:
                res = simulate_assisted(scen, weights, fw, rho1, feedback, model, opts, feedback_speed_mps=v2)
                s = summarise_run(res, sc.name, str(fw), model, pt, fuel)
            runs[str(fw)].append(s)
    base = runs[str(Framework.NONE)]
    diffs: dict[str, dict[str, Difference]] = {}
    for fw in fws[1:]:
        rs = runs[str(fw)]
        diffs[str(fw)] = {
            "fuel_saving_pct": mean_ci(
                [
                    100 * (b.fuel_l_per_100km - r.fuel_l_per_100km) / max(b.fuel_l_per_100km, 1e-9)
                    for b, r in zip(base, rs, strict=True)
                ]
            ),
            "added_time_s": mean_ci([r.journey_time_s - b.journey_time_s for b, r in zip(base, rs, strict=True)]),
            "speed_error_increase_mps": mean_ci(
                [r.rms_speed_error_mps - b.rms_speed_error_mps for b, r in zip(base, rs, strict=True)]
            ),
            "peak_pedal_change_pct": mean_ci(
                [
                    100 * (r.peak_pedal_rad - b.peak_pedal_rad) / max(b.peak_pedal_rad, 1e-9)
                    for b, r in zip(base, rs, strict=True)
                ]
            ),
            "mean_pedal_change_pct": mean_ci(
                [
                    100 * (r.mean_pedal_rad - b.mean_pedal_rad) / max(b.mean_pedal_rad, 1e-9)
                    for b, r in zip(base, rs, strict=True)
                ]
            ),
            "rms_feedback_force_n": mean_ci([r.rms_feedback_force_n for r in rs]),
        }
    return WhatIfReport(runs, diffs)


# --- pedal strategy optimisation (§5.2.5) ----------------------------------------------------------------


@dataclass(frozen=True)
class StrategyLimits:
    """What a driver would accept from the pedal."""

    max_rms_feedback_force_n: float = 20.0
    max_added_time_s: float = 10.0
    max_speed_error_increase_mps: float = 0.5

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if not (np.isfinite(v) and v >= 0):
                raise DriverModelError(f"StrategyLimits.{k} must be finite and >= 0, got {v!r}")
        if self.max_rms_feedback_force_n == 0:
            raise DriverModelError(
                "StrategyLimits.max_rms_feedback_force_n = 0 allows no feedback at all: "
                "an impossible limit for a pedal strategy"
            )


@dataclass(frozen=True)
class StrategyPoint:
    """One candidate feedback tuning and its predicted outcome."""

    q2s: float
    q2phi: float
    fuel_saving_pct: float
    rms_feedback_force_n: float
    added_time_s: float
    speed_error_increase_mps: float
    feasible: bool


@dataclass(frozen=True)
class StrategyResult:
    """All candidates, the Pareto front (max saving, min RMS feedback force) and the best feasible point."""

    points: list[StrategyPoint]
    pareto: list[StrategyPoint]
    best: StrategyPoint | None

    def as_dict(self) -> dict[str, Any]:
        return {
            "points": [p.__dict__ for p in self.points],
            "pareto": [p.__dict__ for p in self.pareto],
            "best": None if self.best is None else self.best.__dict__,
        }


def pareto_front(points: Sequence[StrategyPoint]) -> list[StrategyPoint]:
    """Non-dominated points for (maximise fuel saving, minimise RMS feedback force), sorted by force."""
    pts = sorted(points, key=lambda p: (p.rms_feedback_force_n, -p.fuel_saving_pct))
    front: list[StrategyPoint] = []
    best = -np.inf
    for p in pts:
        if p.fuel_saving_pct > best:
            front.append(p)
            best = p.fuel_saving_pct
    return front


def optimise_pedal_strategy(
    weights: DriverWeights,
    scenarios: Sequence[WhatIfScenario],
    framework: Framework | str = Framework.DECENTRALISED,
    rho1: float = 0.75,
    limits: StrategyLimits | None = None,
    q2s_grid: Sequence[float] = (10, 40, 80, 160, 320),
    q2phi_grid: Sequence[float] = (10, 50, 200, 800, 3200),
    task: TaskKind | str = TaskKind.DRIVE_CYCLE,
    base: FeedbackWeights | None = None,
    model: VehiclePedalModel | None = None,
    dt_s: float = 0.1,
    fuel: FuelModel | PedalMapFuel | None = None,
    pedal: PedalSetting | None = None,
    brake: bool = False,
) -> StrategyResult:
    """Grid search of the feedback weights maximising predicted fuel saving within ``limits`` (§5.2.5).

    ``fuel`` is the prediction's fuel model (the truck's fitted maps, :func:`fuel_model_from_maps`), default VECTO;
    ``pedal`` the pedal setting (:class:`PedalSetting`) and ``brake`` as :func:`run_whatif`, kept over the search.
    """
    limits = limits or StrategyLimits()
    base = base or FeedbackWeights()
    fuel = fuel or FuelMap.from_vecto()
    pts = []
    for q2s in q2s_grid:
        for q2phi in q2phi_grid:
            fb = replace(base, q2s=float(q2s), q2phi=float(q2phi))
            rep = run_whatif(
                weights, scenarios, [framework], task, rho1, fb, model, fuel=fuel, dt_s=dt_s, pedal=pedal, brake=brake
            )
            d = rep.differences[str(Framework(framework))]
            p = StrategyPoint(
                float(q2s),
                float(q2phi),
                d["fuel_saving_pct"].mean,
                d["rms_feedback_force_n"].mean,
                d["added_time_s"].mean,
                d["speed_error_increase_mps"].mean,
                False,
            )
            feas = (
                p.rms_feedback_force_n <= limits.max_rms_feedback_force_n
                and p.added_time_s <= limits.max_added_time_s
                and p.speed_error_increase_mps <= limits.max_speed_error_increase_mps
            )
            pts.append(replace(p, feasible=feas))
    feasible = [p for p in pts if p.feasible]
    best = max(feasible, key=lambda p: p.fuel_saving_pct) if feasible else None
    return StrategyResult(pts, pareto_front(pts), best)


# --- the what-if of one driver: a typed spec in, JSON-ready results out ------------------------------------


@dataclass(frozen=True)
class StrategySearch:
    """The pedal-strategy search of a what-if (§5.2.5): the driver's limits and the weight grids
    (``None``: the grids of :func:`optimise_pedal_strategy`)."""

    limits: StrategyLimits = field(default_factory=StrategyLimits)
    q2s_grid: tuple[float, ...] | None = None
    q2phi_grid: tuple[float, ...] | None = None


@dataclass(frozen=True)
class WhatIfSpec:
    """One driver's what-if: their fitted weights (eq 4.4), the routes, the frameworks and the pedal.

    The service builds it from its validated request schema (``service/simulations/schemas.py``, which
    checks every field at submission and names a bad one); the numerics take it as it is.

    Attributes
    ----------
    weights : the driver's fitted weights
    scenarios : the routes to drive (cycles or recorded trips)
    frameworks : feedback frameworks (Ch. 4) besides the unassisted run
    task : drive cycle or car following
    rho1 : driver dominance ρ1 [0, 1] (one-sided cooperative)
    feedback : the controller's weights (q2s 80, q2φ 50, …)
    horizon_s, dt_s : MPC horizon [s] and step [s]
    nonlinear : unassisted runs with the Appendix 2 controller
    pedal : the pedal setting (:class:`PedalSetting`)
    brake : the simulated driver brakes to their target
    maps : the truck's fitted maps (:func:`fuel_model_from_maps`), None: VECTO
    optimise : the pedal-strategy search, None: none
    cases : ``"fixed"`` / ``"adapted"`` drivers under feedback with propagated intervals (issue 19,
        :func:`run_whatif_cases`); empty: the single report only
    interval : the fit's weight interval (:class:`~pipelines.drivermodel.quality.WeightInterval`), None: none
    vehicle : the on-road model the weights were fitted on (:class:`~pipelines.drivermodel.onroad.OnRoadModel`),
        None: the thesis's Chapter 3 truck (session fits)
    hold_s : the driver's intermittent-control interval of the fit [s]
    headway : the driver's own THW target of the fit (car following), None: 2 s + 5 m
    adaptation : the driver's stored assisted fit (framework, rho1, weights, interval), None: the thesis prior
    gap_models : the fleet's driver models to re-drive these routes with (the gap to the best driver)
    n_map_draws : fuel-map replicates to propagate; seed : of the draws
    """

    weights: DriverWeights
    scenarios: tuple[WhatIfScenario, ...]
    frameworks: tuple[Framework, ...] = (Framework.DECENTRALISED,)
    task: TaskKind = TaskKind.DRIVE_CYCLE
    rho1: float = 0.75
    feedback: FeedbackWeights = field(default_factory=FeedbackWeights)
    horizon_s: float = 4.0
    dt_s: float = 0.1
    nonlinear: bool = False
    pedal: PedalSetting = field(default_factory=PedalSetting)
    brake: bool = False
    maps: Mapping[str, Any] | None = None
    optimise: StrategySearch | None = None
    cases: tuple[str, ...] = ()
    interval: Any = None
    vehicle: Any = None
    hold_s: float = 0.0
    headway: Headway | None = None
    adaptation: Mapping[str, Any] | None = None
    gap_models: tuple[GapModel, ...] = ()
    n_map_draws: int = 40
    seed: int = 0


@dataclass(frozen=True)
class GapModel:
    """Another driver of the fleet, to re-drive this driver's routes with (the gap to the fleet's best driver)."""

    name: str
    weights: DriverWeights
    interval: Any = None
    hold_s: float = 0.0
