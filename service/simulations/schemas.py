"""Schemas of AAP what-if simulations (issue 9): the HTTP request, one driver's spec, and the results.

:class:`SimulationRequest` is ``POST /v1/simulations``: which drivers, which frameworks, the pedal
setting, the scenario ("cycle:NAME" or the drivers' own trips). The service turns it into one
:class:`SimulationSpec` per driver (their fitted weights, the resolved routes, the truck's fitted maps),
which is what a job stores and runs: :meth:`SimulationSpec.to_whatif` gives the frozen
:class:`pipelines.drivermodel.whatif.WhatIfSpec` the numerics take. Every field is checked here, at
submission, and a bad one is a 422 naming it (``pedal.max_speed_mps``, ``scenarios[0].cycle``, …); numbers
must be JSON numbers (not strings or booleans) and finite, switches JSON booleans.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, NoReturn, Self

import numpy as np
from pydantic import Field, StrictBool, ValidationError, field_validator, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from pipelines.drivermodel.aap import FeedbackWeights, Framework
from pipelines.drivermodel.cycles import CATALOGUE
from pipelines.drivermodel.errors import DriverModelError, SimulationSpecError
from pipelines.drivermodel.fuelmodels import fuel_model_from_maps
from pipelines.drivermodel.nmpc import Powertrain
from pipelines.drivermodel.tasks import DriverWeights, Headway, TaskKind
from pipelines.drivermodel.whatif import (
    ECO_SPEED_MPS,
    FeedbackTargetKind,
    GapModel,
    PedalSetting,
    StrategyLimits,
    StrategySearch,
    WhatIfScenario,
    WhatIfSpec,
    cycle_scenario,
)
from service.models import JobStatus
from service.params import Id
from service.schemas import PublicModel, RequestModel, StrictRequestModel

#: the what-if's drivers under feedback (issue 19): fitted weights held fixed, or adapted to the pedal
CaseName = Literal["fixed", "adapted"]
DEFAULT_CASES: tuple[CaseName, ...] = ("fixed", "adapted")
#: a JSON number (not a string or a boolean), finite
Num = Annotated[float, Field(strict=True)]
Weight = Annotated[float, Field(strict=True, ge=0.0, le=1e6)]


def field_error(loc: tuple[str | int, ...], message: str, value: Any = None) -> NoReturn:
    """Raise a validation error at ``loc`` (relative to the model being validated) with ``message``."""
    raise ValidationError.from_exception_data(
        "simulation",
        [
            InitErrorDetails(
                type=PydanticCustomError("value_error", message.replace("{", "(").replace("}", ")")),
                loc=loc,
                input=value,
            )
        ],
    )


# --- settings shared by the request and the spec ----------------------------------------------------------


class FeedbackSpec(StrictRequestModel):
    """The feedback controller's weights (player 2, §4.4.1); omitted ones keep the thesis defaults
    (q2s 80, q2φ 50, q2d 40, r2 1, f2 limit 100 N, THW 2.5 s + 5 m)."""

    q2s: Weight | None = None
    q2phi: Weight | None = None
    q2d: Weight | None = None
    r2: Annotated[float, Field(strict=True, gt=0.0, le=1e6)] | None = None
    t_thw_s: Annotated[float, Field(strict=True, ge=0.0, le=10.0)] | None = None
    l_thw_m: Annotated[float, Field(strict=True, ge=0.0, le=200.0)] | None = None
    f2_limit_n: Annotated[float, Field(strict=True, gt=0.0, le=1e6)] | None = None

    def to_weights(self) -> FeedbackWeights:
        given = {k: v for k in ("q2s", "q2phi", "q2d", "r2", "f2_limit_n") if (v := getattr(self, k)) is not None}
        hw = FeedbackWeights().headway
        headway = Headway(
            hw.t_thw_s if self.t_thw_s is None else self.t_thw_s, hw.l_thw_m if self.l_thw_m is None else self.l_thw_m
        )
        return FeedbackWeights(**given, headway=headway)


class PedalSpec(StrictRequestModel):
    """The pedal setting (:class:`pipelines.drivermodel.whatif.PedalSetting`): ``target`` "scenario" (the
    thesis: the controller tracks the driver's own target) or "eco" (that target capped at
    ``max_speed_mps``, default 22.2 m/s, accelerations limited to ``max_accel_mps2`` if given);
    ``haptic``: the motor cannot press a released pedal (default false)."""

    target: FeedbackTargetKind = FeedbackTargetKind.SCENARIO
    max_speed_mps: Annotated[float, Field(strict=True, ge=1.0, le=45.0)] | None = None
    max_accel_mps2: Annotated[float, Field(strict=True, ge=0.05, le=3.0)] | None = None
    haptic: StrictBool = False

    @model_validator(mode="after")
    def _eco_only(self) -> Self:
        if self.target is FeedbackTargetKind.SCENARIO:
            for k in ("max_speed_mps", "max_accel_mps2"):
                if getattr(self, k) is not None:
                    field_error((k,), "applies only to target 'eco'", getattr(self, k))
        elif self.max_speed_mps is None:
            self.max_speed_mps = ECO_SPEED_MPS
        return self

    def to_setting(self) -> PedalSetting:
        if self.target is FeedbackTargetKind.SCENARIO:
            return PedalSetting(haptic=self.haptic)
        return PedalSetting(self.target, self.max_speed_mps or ECO_SPEED_MPS, self.max_accel_mps2, self.haptic)


class LimitsSpec(StrictRequestModel):
    """What a driver would accept from the pedal (:class:`pipelines.drivermodel.whatif.StrategyLimits`)."""

    max_rms_feedback_force_n: Weight | None = None
    max_added_time_s: Weight | None = None
    max_speed_error_increase_mps: Weight | None = None

    @model_validator(mode="after")
    def _possible(self) -> Self:
        try:
            self.to_limits()
        except DriverModelError as exc:
            field_error((), str(exc))
        return self

    def to_limits(self) -> StrategyLimits:
        return StrategyLimits(**self.model_dump(exclude_none=True))


Grid = Annotated[list[Weight], Field(min_length=1, max_length=12)]


class OptimiseSpec(StrictRequestModel):
    """The pedal-strategy search (§5.2.5): ``limits`` and the (q2s, q2φ) grids (1–12 weights each)."""

    limits: LimitsSpec = Field(default_factory=LimitsSpec)
    q2s_grid: Grid | None = None
    q2phi_grid: Grid | None = None

    def to_search(self) -> StrategySearch:
        return StrategySearch(
            self.limits.to_limits(),
            None if self.q2s_grid is None else tuple(self.q2s_grid),
            None if self.q2phi_grid is None else tuple(self.q2phi_grid),
        )


# --- one driver's spec (a job's payload) ------------------------------------------------------------------


class DriverWeightsSpec(StrictRequestModel):
    """Fitted weights of the driver's cost (eq 3.36–3.41); omitted ones are 0 (r1: 1)."""

    q1s: Weight = 0.0
    q1phi: Weight = 0.0
    q1phidot: Weight = 0.0
    q1d: Weight = 0.0
    r1: Weight = 1.0


class IntervalSpec(RequestModel):
    """A fit's likelihood interval of its task weight (:class:`pipelines.drivermodel.quality.WeightInterval`)."""

    name: Literal["q1s", "q1phi", "q1phidot", "q1d"]
    estimate: Annotated[float, Field(strict=True, gt=0.0, le=1e9)]
    low: Annotated[float, Field(strict=True, gt=0.0, le=1e9)]
    high: Annotated[float, Field(strict=True, gt=0.0, le=1e9)]
    level: Annotated[float, Field(strict=True, ge=0.5, le=0.999)] = 0.95

    @model_validator(mode="after")
    def _ordered(self) -> Self:
        if not self.low <= self.estimate <= self.high:
            field_error((), f"needs low <= estimate <= high, got {self.low}, {self.estimate}, {self.high}")
        return self

    def to_interval(self) -> Any:
        from pipelines.drivermodel.quality import Identifiability, WeightInterval

        return WeightInterval(
            self.name, self.estimate, self.low, self.high, False, False, self.level, 0.0, Identifiability.POINT
        )


class VehicleSpec(StrictRequestModel):
    """An on-road fit's vehicle (:class:`pipelines.drivermodel.onroad.OnRoadModel`): the truck's mass, drag,
    rolling resistance and the thesis-equivalent pedal's traction per radian."""

    mass_kg: Annotated[float, Field(strict=True, ge=1000.0, le=80000.0)]
    cda_m2: Annotated[float, Field(strict=True, gt=0.0, le=50.0)]
    crr: Annotated[float, Field(strict=True, ge=0.0, lt=0.1)]
    traction_n_per_rad: Annotated[float, Field(strict=True, gt=0.0, le=1e8)]
    aero_k_mps: Annotated[float, Field(strict=True, ge=0.0, le=100.0)] = 22.5
    drag_offset_n: Annotated[float, Field(strict=True, ge=-1e5, le=1e5)] = 0.0

    def to_model(self) -> Any:
        from pipelines.drivermodel.onroad import OnRoadModel

        return OnRoadModel(**self.model_dump())


class HeadwaySpec(StrictRequestModel):
    t_thw_s: Annotated[float, Field(strict=True, ge=0.0, le=10.0)]
    l_thw_m: Annotated[float, Field(strict=True, ge=0.0, le=200.0)]


class DriverSpec(StrictRequestModel):
    """The driver: fitted weights and what else the fit says (issue 19): its interval, the vehicle it was fitted
    on (on-road fits), its hold interval and THW target, which fit it is and its verdict."""

    weights: DriverWeightsSpec
    interval: IntervalSpec | None = None
    vehicle: VehicleSpec | None = None
    hold_s: Annotated[float, Field(strict=True, ge=0.0, le=5.0)] = 0.0
    headway: HeadwaySpec | None = None
    fit_id: int | None = None
    verdict: Literal["good", "weak", "failed", "unassessed"] | None = None

    @model_validator(mode="before")
    @classmethod
    def _bare_weights(cls, v: Any) -> Any:
        # {"weights": {...}} or the weights mapping itself
        if isinstance(v, dict) and "weights" not in v:
            return {"weights": v}
        return v

    @field_validator("weights", mode="before")
    @classmethod
    def _given(cls, v: Any) -> Any:
        if isinstance(v, dict) and not v:
            raise ValueError('required: fitted weights such as {"q1s": 300}')
        return v


class ScenarioSpec(RequestModel):
    """A route: a shipped cycle (``cycle`` with ``modify``, ``duration_s``, ``max_decel_mps2``) or a
    speed profile (``speed_mps`` [m/s] over ``t_s`` [s], e.g. a recorded trip)."""

    cycle: str | None = Field(default=None, description="a cycle of `haulwise drivermodel cycles`")
    modify: bool | None = Field(default=None, description="remove stops (§3.3.1; default true)")
    duration_s: Annotated[float, Field(strict=True, ge=10.0, le=1e6)] | None = None
    max_decel_mps2: Annotated[float, Field(strict=True, ge=0.01, le=10.0)] | None = None
    name: str | None = None
    t_s: list[Num] | None = None
    speed_mps: list[Num] | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> Self:
        if self.cycle is not None:
            if self.cycle not in CATALOGUE:
                field_error(("cycle",), f"unknown cycle {self.cycle!r}; see drivermodel cycles", self.cycle)
            self.modify = True if self.modify is None else self.modify
            self.duration_s = 240.0 if self.duration_s is None else self.duration_s
            self.max_decel_mps2 = 0.1 if self.max_decel_mps2 is None else self.max_decel_mps2
        elif self.speed_mps is not None:
            v = np.asarray(self.speed_mps, float)
            t = np.arange(v.size, dtype=float) if self.t_s is None else np.asarray(self.t_s, float)
            try:
                WhatIfScenario(self.name or "trip", t, v)
            except (DriverModelError, ValueError) as exc:
                field_error(("speed_mps",), str(exc))
            self.t_s = t.tolist()
        else:
            field_error((), "needs 'cycle' or 'speed_mps'")
        return self

    def to_scenario(self, index: int) -> WhatIfScenario:
        if self.cycle is not None:
            return cycle_scenario(self.cycle, bool(self.modify), self.duration_s, self.max_decel_mps2)
        assert self.t_s is not None and self.speed_mps is not None
        return WhatIfScenario(
            self.name or f"trip-{index}", np.asarray(self.t_s, float), np.asarray(self.speed_mps, float)
        )


class AdaptationSpec(RequestModel):
    """The driver's own assisted fit for the ``adapted`` case (framework, ρ1, weights, interval; thesis §4.5)."""

    framework: Framework
    rho1: Annotated[float, Field(strict=True, ge=0.0, le=1.0)]
    weights: DriverWeightsSpec
    interval: IntervalSpec | None = None
    fit_id: int | None = None
    verdict: str | None = None


class GapModelSpec(StrictRequestModel):
    """Another driver of the fleet whose model re-drives this driver's routes (the gap to the best driver)."""

    name: str = Field(max_length=100)
    weights: DriverWeightsSpec
    interval: IntervalSpec | None = None
    hold_s: Annotated[float, Field(strict=True, ge=0.0, le=5.0)] = 0.0


class UncertaintySpec(StrictRequestModel):
    """How the intervals are propagated: fuel-map replicates used (0–200) and the seed of the draws."""

    n_map_draws: Annotated[int, Field(strict=True, ge=0, le=200)] = 40
    seed: Annotated[int, Field(strict=True, ge=0, le=2**31)] = 0


class SimulationSpec(StrictRequestModel):
    """One driver's what-if, checked completely (the payload of a ``simulation`` job).

    Unknown keys are an error naming them. Cross-field rules: drive-cycle what-ifs need a fitted
    q1s > 0 and car-following ones q1d > 0 (or q1s); ρ1 strictly inside (0, 1) for the cooperative
    framework; at most 1000 MPC steps (horizon_s / dt_s); the truck's maps must hold the coefficients
    of the fuel model they feed.
    """

    driver: DriverSpec
    task: TaskKind = TaskKind.DRIVE_CYCLE
    frameworks: Annotated[list[Framework], Field(min_length=1)] = Field(
        default_factory=lambda: [Framework.DECENTRALISED]
    )
    rho1: Annotated[float, Field(strict=True, ge=0.0, le=1.0)] = 0.75
    feedback: FeedbackSpec = Field(default_factory=FeedbackSpec)
    scenarios: Annotated[list[ScenarioSpec], Field(min_length=1)] = Field(
        default_factory=lambda: [ScenarioSpec(cycle="cshvr")]
    )
    horizon_s: Annotated[float, Field(strict=True, gt=0.0, le=30.0)] = 4.0
    dt_s: Annotated[float, Field(strict=True, ge=0.01, le=0.5)] = 0.1
    model: Literal["linear", "nonlinear"] = "linear"
    pedal: PedalSpec = Field(default_factory=PedalSpec)
    brake: StrictBool = False
    maps: dict[str, Any] | None = Field(default=None, description="the truck's fitted maps (coefficients)")
    optimise: OptimiseSpec | None = None
    cases: list[CaseName] = Field(default_factory=list)
    adaptation: AdaptationSpec | None = None
    gap_models: list[GapModelSpec] | None = None
    uncertainty: UncertaintySpec = Field(default_factory=UncertaintySpec)

    @model_validator(mode="before")
    @classmethod
    def _single_framework(cls, v: Any) -> Any:
        if isinstance(v, dict) and "framework" in v:
            v = dict(v)
            fw = v.pop("framework")
            v.setdefault("frameworks", [fw])
        return v

    @field_validator("maps")
    @classmethod
    def _maps(cls, mp: dict[str, Any] | None) -> dict[str, Any] | None:
        if mp is None:
            return None
        if not any(isinstance(mp.get(k), dict) for k in ("power_fuel", "fuel")):
            raise ValueError(
                f"must be an object with a 'power_fuel' or 'fuel' map (a truck's fitted maps), got {mp!r:.80}"
            )
        for k in ("power_fuel", "fuel"):
            if mp.get(k) is not None and not isinstance(mp[k], dict):
                field_error((k,), f"must be an object, got {type(mp[k]).__name__}")
        try:
            fuel_model_from_maps(mp, Powertrain())  # raises naming the bad coefficients
        except SimulationSpecError as exc:
            field_error(tuple(exc.field.split(".")[1:]), str(exc))
        return mp

    @model_validator(mode="after")
    def _cross_field(self) -> Self:
        w = self.driver.weights
        if self.task is TaskKind.DRIVE_CYCLE and w.q1s == 0:
            field_error(("driver", "weights", "q1s"), "drive-cycle what-ifs need a fitted q1s > 0", w.q1s)
        if self.task is TaskKind.CAR_FOLLOWING and w.q1d == 0 and w.q1s == 0:
            field_error(("driver", "weights", "q1d"), "car-following what-ifs need a fitted q1d > 0", w.q1d)
        if Framework.COOPERATIVE in self.frameworks and self.rho1 in (0.0, 1.0):
            field_error(("rho1",), "must be strictly between 0 and 1 for the cooperative framework", self.rho1)
        if self.horizon_s / self.dt_s > 1000:
            field_error(("horizon_s",), f"horizon_s / dt_s must be <= 1000 steps, got {self.horizon_s / self.dt_s:.0f}")
        return self

    def to_whatif(self) -> WhatIfSpec:
        """The frozen spec the numerics take (:func:`pipelines.drivermodel.simulation.run_simulation`)."""
        return WhatIfSpec(
            weights=DriverWeights(**self.driver.weights.model_dump()),
            scenarios=tuple(s.to_scenario(i) for i, s in enumerate(self.scenarios)),
            frameworks=tuple(self.frameworks),
            task=self.task,
            rho1=self.rho1,
            feedback=self.feedback.to_weights(),
            horizon_s=self.horizon_s,
            dt_s=self.dt_s,
            nonlinear=self.model == "nonlinear",
            pedal=self.pedal.to_setting(),
            brake=self.brake,
            maps=self.maps,
            optimise=None if self.optimise is None else self.optimise.to_search(),
            cases=tuple(self.cases),
            interval=None if self.driver.interval is None else self.driver.interval.to_interval(),
            vehicle=None if self.driver.vehicle is None else self.driver.vehicle.to_model(),
            hold_s=self.driver.hold_s,
            headway=None if self.driver.headway is None else Headway(**self.driver.headway.model_dump()),
            adaptation=None
            if self.adaptation is None
            else {
                "framework": str(self.adaptation.framework),
                "rho1": self.adaptation.rho1,
                "weights": self.adaptation.weights.model_dump(),
                "interval": None if self.adaptation.interval is None else self.adaptation.interval.model_dump(),
                "fit_id": self.adaptation.fit_id,
                "verdict": self.adaptation.verdict,
            },
            gap_models=tuple(
                GapModel(
                    m.name,
                    DriverWeights(**m.weights.model_dump()),
                    None if m.interval is None else m.interval.to_interval(),
                    m.hold_s,
                )
                for m in self.gap_models or ()
            ),
            n_map_draws=self.uncertainty.n_map_draws,
            seed=self.uncertainty.seed,
        )


# --- the HTTP request and the documents -------------------------------------------------------------------


class SimulationRequest(RequestModel):
    """``POST /v1/simulations``: one what-if per driver, from their latest fitted weights."""

    drivers: list[Id] | None = Field(default=None, description="driver ids (default: every fitted driver of the fleet)")
    frameworks: Annotated[list[Framework], Field(min_length=1)] = Field(
        default_factory=lambda: [Framework.DECENTRALISED, Framework.COOPERATIVE, Framework.ONE_SIDED],
        description="feedback frameworks (Ch. 4)",
    )
    rho1: float = Field(default=0.75, ge=0, le=1, description="driver dominance ρ1 (one-sided cooperative)")
    feedback: FeedbackSpec | None = Field(
        default=None,
        description="feedback weights q2s, q2phi, q2d, r2, t_thw_s, l_thw_m, f2_limit_n "
        "(defaults: q2s 80, q2φ 50, q2d 40, 2.5 s + 5 m)",
    )
    scenario: str = Field(
        default="cycle:cshvr",
        max_length=200,
        description="'cycle:NAME' (see `haulwise drivermodel cycles`) or 'trips' (the driver's own recorded routes)",
    )
    duration_s: float = Field(default=240.0, gt=0, le=7200)
    max_trips: int = Field(default=5, ge=1, le=50)
    model: Literal["linear", "nonlinear"] = "linear"
    horizon_s: float = Field(default=4.0, gt=0, le=30)
    dt_s: float = Field(default=0.1, ge=0.01, le=0.5)
    task: TaskKind = TaskKind.DRIVE_CYCLE
    maps: Literal["truck", "vecto"] = Field(
        default="truck",
        description="fuel model of the prediction: 'truck' (the truck's latest fitted fuel map when it has one, "
        "else VECTO) or 'vecto' (the VECTO engine map)",
    )
    pedal: PedalSpec | None = Field(default=None, description="the pedal setting (see PedalSpec)")
    brake: StrictBool = Field(
        default=False,
        description="the simulated driver brakes to their target when off the accelerator (recorded trips with "
        "stops); false = the thesis's brake-less model",
    )
    optimise: OptimiseSpec | None = Field(default=None, description="pedal-strategy search (§5.2.5)")
    cases: list[CaseName] = Field(
        default_factory=lambda: list(DEFAULT_CASES),
        description="drivers under feedback: 'fixed' (the fitted weights held fixed) and/or 'adapted' (the "
        "driver's own assisted fit where one exists, else the thesis Chapter 4 prior); each reported with "
        "intervals over routes, the fit's weight interval and the truck's fuel-map replicates",
    )
    allow_unreliable: StrictBool = Field(
        default=False, description="simulate drivers whose latest fit is 'failed' (otherwise 422 naming the fit)"
    )
    gap_to_best: StrictBool | None = Field(
        default=None,
        description="re-drive each driver's routes with every driver's model: the fuel gap to the fleet's best "
        "driver and the share each case closes (default: on for scenario 'trips' with two or more drivers)",
    )


class SimulationJob(PublicModel):
    job_id: int
    driver_id: int | None
    status: JobStatus
    attempts: int
    error: str | None


class SummaryRow(PublicModel):
    """One driver and framework: predicted differences to the unassisted run, mean and 95 % CI."""

    driver_id: int
    framework: str
    fuel_saving_pct: dict[str, Any] | None = None
    added_time_s: dict[str, Any] | None = None
    peak_pedal_change_pct: dict[str, Any] | None = None
    speed_error_increase_mps: dict[str, Any] | None = None
    rms_feedback_force_n: dict[str, Any] | None = None


class CaseRow(PublicModel):
    """One driver, case and framework: the fuel saving and other differences with their propagated intervals."""

    driver_id: int
    case: str
    source: str | None = None
    framework: str
    fuel_saving_pct: dict[str, Any] | None = None
    fuel_saving_l_per_100km: dict[str, Any] | None = None
    added_time_s: dict[str, Any] | None = None
    peak_pedal_change_pct: dict[str, Any] | None = None


class SimulationPublic(PublicModel):
    """A simulation: status and progress derived from its jobs; with results once read by id."""

    id: int
    status: JobStatus
    request: dict[str, Any]
    progress: float
    jobs: list[SimulationJob]
    created_at: str | None
    results: list[dict[str, Any]] | None = Field(default=None, description="per driver: the what-if results")
    summary: list[SummaryRow] | None = None
    cases: list[CaseRow] | None = Field(
        default=None, description="per driver, case (fixed / adapted) and framework: savings with propagated intervals"
    )
    gap_to_best: dict[str, Any] | None = Field(
        default=None,
        description="each driver's fuel gap to the fleet's best driver model (L/100 km and %, with intervals) and "
        "the share of it each case closes; null until every driver's job is done or without gap_to_best",
    )
