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
from pipelines.drivermodel.errors import DriverModelError, SimulationSpecError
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
class PowerMapFuel:
    """The truck's fitted power-based fuel map λ(ω, P⁺) (§2.2.8 formulation) as a :class:`FuelModel`.

    The what-if gives engine speed ω [rad/s] and torque T [N m] (``Powertrain.engine_operating_point``);
    the map wants positive traction power at the wheel, ``P⁺ = η T ω`` [W] (η the drivetrain efficiency).

    Attributes
    ----------
    coefficients : q_ij of :data:`pipelines.fleet.fuel_map.POWER_TERMS` (P in units of 100 kW)
    drivetrain_efficiency : η [-] in (0, 1]
    """

    coefficients: tuple[float, ...]
    drivetrain_efficiency: float

    def fuel_rate_lph(self, engine_speed_radps: FloatArray, engine_torque_nm: FloatArray) -> FloatArray:
        from pipelines.fleet.fuel_map import POWER_SCALE_W, POWER_TERMS
        from pipelines.fleet.traction_map import polynomial_surface

        w = np.asarray(engine_speed_radps, float)
        p = np.maximum(self.drivetrain_efficiency * np.asarray(engine_torque_nm, float) * w, 0.0) / POWER_SCALE_W
        return np.maximum(polynomial_surface(self.coefficients, POWER_TERMS, w, p), 0.0)


@dataclass(frozen=True)
class PedalMapFuel:
    """The truck's fitted steady-state fuel map λ(v, φ) of eq 2.5 (Table 2-4 form, §2.2.7) [L/h].

    Fed the simulated speed [m/s] and the pedal position as a percentage of full travel (the map's φ),
    as the thesis uses pedal position as the indicator of fuel use (§3.3.2, Chapter 2).

    Attributes
    ----------
    coefficients : eq 2.5 coefficients in :data:`pipelines.fleet.fuel_map.FUEL_TERMS` order (v in m/s, φ in %)
    """

    coefficients: tuple[float, ...]

    def fuel_rate_lph_speed_pedal(self, speed_mps: FloatArray, pedal_pct: FloatArray) -> FloatArray:
        from pipelines.fleet.fuel_map import FUEL_TERMS
        from pipelines.fleet.traction_map import polynomial_surface

        return np.maximum(
            polynomial_surface(
                self.coefficients,
                FUEL_TERMS,
                np.asarray(speed_mps, float),
                np.clip(np.asarray(pedal_pct, float), 0.0, 100.0),
            ),
            0.0,
        )


def _coefficients(table: object, terms_name: str, field: str) -> tuple[float, ...]:
    from pipelines.fleet import fuel_map as fm
    from pipelines.fleet.traction_map import coefficients_from_table

    terms = getattr(fm, terms_name)
    if not isinstance(table, Mapping):
        raise SimulationSpecError(field, f"must be an object of coefficients, got {type(table).__name__}")
    try:  # the power map names its terms q_ij (PowerFuelMap.to_dict), the eq 2.5 map p_ij (Table 2-4)
        c = (
            tuple(float(table[f"q{i}{j}"]) for i, j in terms)
            if terms_name == "POWER_TERMS"
            else coefficients_from_table(table, terms)
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise SimulationSpecError(field, f"needs coefficients {sorted(table)} to cover the map's terms: {exc}") from exc
    if not all(math.isfinite(x) for x in c):
        raise SimulationSpecError(field, "coefficients must be finite numbers")
    return tuple(float(x) for x in c)


def fuel_model_from_maps(
    maps: Mapping[str, Any] | None, powertrain: Powertrain
) -> tuple[FuelModel | PedalMapFuel, str]:
    """The fuel model of a what-if: the truck's fitted maps when given, else the VECTO engine map.

    Preference: the power-based map (consistent with the simulated traction force whatever the pedal
    calibration), then the steady (v, φ) surface of eq 2.5, then the VECTO engine map through the gear
    choice. ``maps`` is the spec's ``maps`` object: ``{"power_fuel": {"coefficients": {...}}, "fuel":
    {"steady": {"coefficients": {...}}} | {"coefficients": {...}}, "truck_id": .., "version": ..}``.
    Returns the model and a description of it.
    """
    if maps:
        tag = f"truck {maps.get('truck_id')} map v{maps.get('version')}"
        if maps.get("power_fuel"):
            c = _coefficients(maps["power_fuel"].get("coefficients"), "POWER_TERMS", "maps.power_fuel.coefficients")
            return PowerMapFuel(c, powertrain.truck.drivetrain_efficiency), f"{tag}: power-based fuel map"
        if maps.get("fuel"):
            f = maps["fuel"]
            steady = (f.get("steady") or {}).get("coefficients")
            c = _coefficients(steady if steady else f.get("coefficients"), "FUEL_TERMS", "maps.fuel.coefficients")
            return PedalMapFuel(c), f"{tag}: (speed, pedal) fuel map (eq 2.5)"
    return FuelMap.from_vecto(), "VECTO engine map (no fitted truck map)"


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


def run_simulation(spec: WhatIfSpec) -> dict[str, Any]:
    """The what-if of ``spec`` (and its pedal-strategy search) as JSON-ready dicts, for the worker and the CLI:
    ``{"fuel_model": description, "whatif": WhatIfReport.as_dict(), "strategy": StrategyResult.as_dict()?}``."""
    pt = Powertrain()
    fuel, fuel_desc = fuel_model_from_maps(spec.maps, pt)
    rep = run_whatif(
        spec.weights,
        spec.scenarios,
        spec.frameworks,
        spec.task,
        spec.rho1,
        spec.feedback,
        powertrain=pt,
        fuel=fuel,
        dt_s=spec.dt_s,
        horizon_s=spec.horizon_s,
        nonlinear=spec.nonlinear,
        pedal=spec.pedal,
        brake=spec.brake,
    )
    out: dict[str, Any] = {"fuel_model": fuel_desc, "whatif": rep.as_dict()}
    if spec.cases:
        out.update(run_cases(spec))
    if spec.optimise is not None:
        o = spec.optimise
        fw = next((f for f in spec.frameworks if f is not Framework.NONE), Framework.DECENTRALISED)
        grids: dict[str, Any] = {
            k: v for k, v in (("q2s_grid", o.q2s_grid), ("q2phi_grid", o.q2phi_grid)) if v is not None
        }
        res = optimise_pedal_strategy(
            spec.weights,
            spec.scenarios,
            fw,
            spec.rho1,
            o.limits,
            task=spec.task,
            base=spec.feedback,
            dt_s=spec.dt_s,
            fuel=fuel,
            pedal=spec.pedal,
            brake=spec.brake,
            **grids,
        )
        out["strategy"] = res.as_dict()
    return out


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
    from pipelines.drivermodel.uncertainty import fuel_litres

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
    from pipelines.drivermodel.uncertainty import FuelEnsemble, combine_saving, weight_draws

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


def run_cases(spec: WhatIfSpec) -> dict[str, Any]:
    """The issue-19 part of :func:`run_simulation`: the fixed/adapted cases with propagated intervals, and the fuel
    of the fleet's driver models on this driver's routes (for the gap to the best driver, ``fleetgap``)."""
    from pipelines.drivermodel.adaptation import adapted_case, adapted_case_from_fit
    from pipelines.drivermodel.fleetgap import FleetDriver, fuel_table
    from pipelines.drivermodel.uncertainty import fuel_ensemble, weight_draws

    rng = np.random.default_rng(spec.seed)
    vehicle = spec.vehicle.vehicle_pedal_model() if spec.vehicle is not None else VehiclePedalModel()
    n_w = len(weight_draws(spec.weights, spec.interval))
    adapted = (
        adapted_case_from_fit(dict(spec.adaptation), spec.task, rng, n_w)
        if spec.adaptation
        else adapted_case(spec.weights, spec.task, None, rng, n_w)
    )
    driver = DriverModel(spec.weights, spec.interval, vehicle, spec.hold_s, adapted)
    pt = Powertrain()
    ens = fuel_ensemble(spec.maps, pt, rng, spec.n_map_draws)
    wc = run_whatif_cases(
        driver,
        spec.scenarios,
        spec.frameworks,
        spec.task,
        spec.rho1,
        spec.feedback,
        pt,
        ens,
        spec.dt_s,
        spec.horizon_s,
        spec.headway,
        spec.pedal,
        spec.brake,
        spec.cases,
        rng,
    )
    out: dict[str, Any] = {
        "cases": wc.as_dict(),
        "savings_l_per_100km": {
            f"{c}/{fw}": cr.samples[fw]["fuel_saving_l_per_100km"].tolist()
            for c, cr in wc.cases.items()
            for fw in cr.samples
        },
    }
    if spec.gap_models:
        me = FleetDriver("self", driver, tuple(spec.scenarios), ens, pt)
        cands = {m.name: DriverModel(m.weights, m.interval, vehicle, m.hold_s) for m in spec.gap_models}
        table, n = fuel_table(me, cands, spec.task, spec.dt_s, spec.horizon_s, spec.headway, spec.brake)
        out["gap_fuel_l_per_100km"] = {k: v.tolist() for k, v in table.items()}
        out["cases"]["n_simulations"] += n
    return out
