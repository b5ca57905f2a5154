"""Fitting the driver model to sessions and on-road drives (thesis §3.5, eq 3.46–3.47).

The fitting function compares the model's closed-loop run on the session's own task with the
recorded pedal displacement and speed (drive cycle, Γ_DC eq 3.46) or following distance (car
following, Γ_CF eq 3.47); each squared-error sum is normalised by its value for the all-q-zero run
(the model then stays still), so Γ = 1 for that run and Γ → 0 for a perfect fit. The chosen
weights are optimised within positive bounds with ``r1 = 1`` (§3.5): a coarse scan in log-weight
followed by a bounded local search; the result always carries the optimiser's status.

Two estimators of the weights (:class:`FitMethod`):

* ``output-error`` — the thesis's fit: minimise Γ itself, i.e. the closed-loop run of the whole
  session against the recorded one. Consistent for a deterministic driver, but a noisy driver's
  closed loop drifts from the deterministic model's, so on human-like sessions Γ is nearly flat in
  the weight and its minimum is biased (car following: fitted q1d ≈ 0.2–0.3× planted).
* ``prediction-error`` — the equation-error form of the same law: the MPC law is linear and
  time-invariant, ``f_k = K_x(q) x_k + K_w(q) T_k`` (eq 3.34), so with the state ``x_k`` and preview
  ``T_k`` reconstructed from the *recorded* session at each of the driver's update instants the
  weights minimise ``Σ (f_recorded − max(0, f_model))²``. Sensorimotor noise is zero-mean given the
  state, so this is consistent for a noisy, intermittent driver. Γ (3.46/3.47) is then reported at the
  fitted weights with its sensitivity curve, as for the output-error fit. Needs the recorded force.

``auto`` (the default of :func:`fit_driver`) uses prediction error when the session records the
driver's force and output error otherwise (on-road drives).

Also: sensitivity curves of Γ (Figs 3-33/3-42), weight-combination comparisons (Tables 3-4/3-5),
trade-off sweeps of RMS error vs RMS force (Figs 3-40/3-50), the critical weight at which the
vehicle first moves off (§3.5), and fitting to on-road data (a recorded speed trace as the previewed
target and the recorded pedal as what to reproduce, on the truck's vehicle model).
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize, minimize_scalar

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.mpc import solve_gain
from pipelines.drivermodel.quality import (
    DEFAULT_CRITERIA,
    FitQuality,
    QualityCriteria,
    WeightInterval,
    check_bounds,
    check_gamma,
    check_identifiability,
    check_motion,
    classify,
    effective_sample_size,
    likelihood_interval,
    verdict_of,
)
from pipelines.drivermodel.sessions import Session, estimate_headway
from pipelines.drivermodel.tasks import (
    WEIGHT_NAMES,
    DriverWeights,
    Headway,
    Scenario,
    SimulationOptions,
    SimulationResult,
    TaskKind,
    driver_outputs,
    driver_preview_mode,
    driver_problem,
    feedforward,
    simulate,
)
from pipelines.drivermodel.vehicle import IDX_ONE, IDX_Y, VehiclePedalModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class FitMethod(StrEnum):
    """How the weights are estimated (module docstring): the thesis's closed-loop Γ, or the law's prediction error."""

    OUTPUT_ERROR = "output-error"
    PREDICTION_ERROR = "prediction-error"
    AUTO = "auto"


#: Time constant [s] of the speed observer of the prediction-error fit (:func:`reconstruct_states`).
SPEED_OBSERVER_S = 2.0
#: Time constant [s] of the position-aided observer that replaces it (``None``: the speed observer).
POSITION_OBSERVER_S: float | None = 1.0

#: Start of a session [s] left out of the prediction error: the pedal rate (not logged) and the lead
#: vehicle's perceived rate and acceleration (backward differences) are not yet known there.
PREDICTION_SETTLE_S = 1.0

#: Bounds of the fitted weights in log10 (the thesis's fitted values span 1e-4 … 1e8, Tables 3-4/3-5).
LOG10_BOUNDS = (-3.0, 6.0)

#: The run a fitting function is evaluated on: weights → closed-loop result on the session's task.
Runner = Callable[[DriverWeights], SimulationResult]


@dataclass(frozen=True)
class GammaValue:
    """Γ and its two normalised halves (eq 3.46 / 3.47)."""

    gamma: float
    pedal_term: float
    task_term: float


@dataclass(frozen=True)
class FitStatus:
    """What the optimiser reported; a fit never returns a silent default."""

    converged: bool
    message: str
    n_evaluations: int


@dataclass(frozen=True)
class FitResult:
    """Fitted driver weights.

    Attributes
    ----------
    weights : fitted :class:`DriverWeights` (r1 = 1; unfitted weights at their given values)
    fitted : names of the fitted weights
    gamma : fitting-function value at the fit (Γ_DC or Γ_CF)
    task : the session's task
    headway : the THW target used (car following)
    status : optimiser status
    curve : (log10 weight, Γ) of the coarse scan of the first fitted weight (the sensitivity curve;
        the thesis shows the fit is a lower bound, so the curve is reported with it)
    method : the estimator used (``output-error`` or ``prediction-error``)
    hold_s : the fitted model's intermittent-control interval [s] (0 = continuous)
    prediction_error : normalised prediction error of the force at the fit (prediction-error fits;
        :class:`PredictionErrorProblem`), else None
    objective_curve : (log10 weight, objective) of what was minimised (the prediction error for
        prediction-error fits, with l_THW profiled out), None for output-error fits (``curve`` is it)
    headway_source : how the THW target was set (car following): ``"joint"`` (estimated with the
        weights), ``"given"`` (passed in) or ``"least-squares"`` (the (speed, gap) line, output error)
    interval : likelihood interval of the first fitted weight (:mod:`~pipelines.drivermodel.quality`)
    quality : the verdict (good / weak / failed) with its reasons and checks (:func:`assess_fit`)
    """

    weights: DriverWeights
    fitted: tuple[str, ...]
    gamma: GammaValue
    task: TaskKind
    headway: Headway | None
    status: FitStatus
    curve: tuple[FloatArray, FloatArray] = field(default=(np.empty(0), np.empty(0)))
    method: FitMethod = FitMethod.OUTPUT_ERROR
    hold_s: float = 0.0
    prediction_error: float | None = None
    objective_curve: tuple[FloatArray, FloatArray] | None = None
    headway_source: str | None = None
    interval: WeightInterval | None = None
    quality: FitQuality | None = None

    @property
    def verdict(self) -> str | None:
        return None if self.quality is None else str(self.quality.verdict)

    def as_dict(self) -> dict[str, object]:
        return {
            "weights": self.weights.as_dict(),
            "fitted": list(self.fitted),
            "gamma": self.gamma.gamma,
            "gamma_pedal": self.gamma.pedal_term,
            "gamma_task": self.gamma.task_term,
            "task": str(self.task),
            "headway": None
            if self.headway is None
            else {"t_thw_s": self.headway.t_thw_s, "l_thw_m": self.headway.l_thw_m},
            "converged": self.status.converged,
            "message": self.status.message,
            "n_evaluations": self.status.n_evaluations,
            "curve": {"log10_weight": self.curve[0].tolist(), "gamma": self.curve[1].tolist()},
            "method": str(self.method),
            "hold_s": self.hold_s,
            "prediction_error": self.prediction_error,
            "objective_curve": None
            if self.objective_curve is None
            else {"log10_weight": self.objective_curve[0].tolist(), "value": self.objective_curve[1].tolist()},
            "headway_source": self.headway_source,
            "interval": None if self.interval is None else self.interval.as_dict(),
            "verdict": self.verdict,
            "quality": None if self.quality is None else self.quality.as_dict(),
        }


def _task_signal(r: SimulationResult) -> FloatArray:
    """The second compared signal: speed (drive cycle) or following distance (car following)."""
    if r.lead_position_m is not None:
        return r.lead_position_m - r.position_m
    return r.speed_mps


@dataclass(frozen=True)
class FittingProblem:
    """A session's fitting function Γ as a callable over driver weights (eq 3.46 / 3.47).

    Built by :func:`fitting_problem`; ``measured_pedal``/``measured_task`` are the recorded pedal and
    speed (or gap) on the simulation grid, ``zero_*`` the all-q-zero run's squared-error sums.
    """

    runner: Runner
    measured_pedal: FloatArray
    measured_task: FloatArray
    zero_pedal_sse: float
    zero_task_sse: float
    task: TaskKind
    headway: Headway | None
    hold_s: float = 0.0
    measured_speed_mps: FloatArray | None = None

    def __call__(self, weights: DriverWeights) -> GammaValue:
        r = self.runner(weights)
        ep = float(np.sum((self.measured_pedal - r.pedal_rad) ** 2)) / self.zero_pedal_sse
        et = float(np.sum((self.measured_task - _task_signal(r)) ** 2)) / self.zero_task_sse
        return GammaValue(0.5 * ep + 0.5 * et, 0.5 * ep, 0.5 * et)

    def residual(self, weights: DriverWeights) -> tuple[FloatArray, FloatArray]:
        """The two normalised residual series of Γ at ``weights`` (pedal, task), for the effective sample count."""
        r = self.runner(weights)
        return (
            (self.measured_pedal - r.pedal_rad) / math.sqrt(self.zero_pedal_sse),
            (self.measured_task - _task_signal(r)) / math.sqrt(self.zero_task_sse),
        )


@dataclass(frozen=True)
class PooledFittingProblem:
    """Mean Γ over several sessions of one driver and task (the thesis fitted each driver over three runs)."""

    problems: tuple[FittingProblem, ...]

    @property
    def task(self) -> TaskKind:
        return self.problems[0].task

    @property
    def headway(self) -> Headway | None:
        return self.problems[0].headway

    def __call__(self, weights: DriverWeights) -> GammaValue:
        vals = [p(weights) for p in self.problems]
        return GammaValue(
            float(np.mean([v.gamma for v in vals])),
            float(np.mean([v.pedal_term for v in vals])),
            float(np.mean([v.task_term for v in vals])),
        )


def make_runner(scenario: Scenario, model: VehiclePedalModel, options: SimulationOptions) -> Runner:
    """A deterministic closed-loop runner of the unassisted driver model on ``scenario``."""

    def run(w: DriverWeights) -> SimulationResult:
        return simulate(scenario, w, model, options)

    return run


def fitting_problem(
    session: Session,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    headway: Headway | None = None,
    runner_factory: Callable[[Scenario, VehiclePedalModel, SimulationOptions], Runner] | None = None,
    dt_s: float | None = None,
) -> FittingProblem:
    """Build Γ for ``session`` (eq 3.46 for drive cycles, 3.47 for car following).

    For car following the driver's THW target is estimated from the session (:func:`estimate_headway`,
    §3.5.2) unless ``headway`` is given. ``runner_factory`` lets the assisted frameworks (``aap``)
    reuse the same fitting function; the normalising all-q-zero run is always the unassisted one.
    """
    model = model or VehiclePedalModel()
    options = options or SimulationOptions()
    hw = None
    if session.task is TaskKind.CAR_FOLLOWING:
        hw = headway or estimate_headway(session)
        options = replace(options, headway=hw)
    dt = dt_s or session.dt_s
    scen = session.scenario(dt)
    s = session.resample(dt)
    runner = (runner_factory or make_runner)(scen, model, options)
    measured_task = (s.lead_position_m - s.position_m) if s.lead_position_m is not None else s.speed_mps
    # |…|_0 of eq 3.46/3.47: the all-q-zero *unassisted* run, in which the vehicle stays still (also for the
    # assisted frameworks, so that Γ stays comparable between unassisted and assisted fits, Fig 4-20)
    zero = make_runner(scen, model, options)(DriverWeights())
    zp = float(np.sum((s.pedal_rad - zero.pedal_rad) ** 2))
    zt = float(np.sum((measured_task - _task_signal(zero)) ** 2))
    if zp <= 0 or zt <= 0:
        raise DriverModelError(
            f"{session.name}: the all-q-zero run reproduces the session exactly (driver never "
            "presses the pedal); nothing to fit"
        )
    return FittingProblem(runner, s.pedal_rad, measured_task, zp, zt, session.task, hw, options.hold_s, s.speed_mps)


def default_fit_weights(task: TaskKind) -> tuple[str, ...]:
    """The thesis's chosen cost: speed error only (drive cycle), distance error only (car following)."""
    return ("q1s",) if task is TaskKind.DRIVE_CYCLE else ("q1d",)


def _weights_from(base: DriverWeights, names: Sequence[str], log10_values: Sequence[float]) -> DriverWeights:
    return replace(base, **{n: float(10.0**v) for n, v in zip(names, log10_values, strict=True)}, r1=1.0)


def _check_names(task: TaskKind, weights: Sequence[str]) -> tuple[str, ...]:
    names = tuple(weights)
    for n in names:
        if n not in WEIGHT_NAMES:
            raise DriverModelError(f"weights: unknown weight {n!r}, expected a subset of {WEIGHT_NAMES}")
    if not names:
        raise DriverModelError("weights: at least one weight must be fitted")
    if task is TaskKind.DRIVE_CYCLE and "q1d" in names:
        raise DriverModelError("weights: q1d is a car-following weight; the session is a drive cycle")
    return names


@dataclass(frozen=True)
class _Minimum:
    weights: DriverWeights
    status: FitStatus
    grid: FloatArray
    scan: FloatArray


def _minimise_log10(
    objective: Callable[[DriverWeights], float],
    names: tuple[str, ...],
    base: DriverWeights,
    n_scan: int,
    bounds_log10: tuple[float, float],
) -> _Minimum:
    """Bounded minimisation of ``objective`` over the named weights in log10 with r1 = 1 (§3.5).

    A coarse log-spaced scan of the first weight locates the basin; a bounded scalar search (one
    weight) or bounded Powell (several) refines it. The status says when the optimum is at a bound.
    """
    lo, hi = bounds_log10
    n_eval = 0

    def g(z: Sequence[float]) -> float:
        nonlocal n_eval
        n_eval += 1
        return objective(_weights_from(base, names, z))

    grid = np.linspace(lo, hi, n_scan)
    start_rest = [lo] * (len(names) - 1)
    curve = np.array([g([z, *start_rest]) for z in grid])
    i = int(np.argmin(curve))
    if len(names) == 1:
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, n_scan - 1)]
        res = minimize_scalar(lambda z: g([z]), bounds=(a, b), method="bounded", options={"xatol": 1e-3})
        z_best = [float(res.x)]
        ok, msg = bool(res.success), str(res.message)
        if float(res.fun) > curve[i]:
            z_best, msg = [float(grid[i])], msg + "; scan point better than refinement"
    else:
        res = minimize(
            lambda z: g(z),
            x0=np.array([grid[i], *start_rest]),
            method="Powell",
            bounds=[(lo, hi)] * len(names),
            options={"xtol": 1e-3, "ftol": 1e-6, "maxfev": 400},
        )
        z_best, ok, msg = [float(v) for v in res.x], bool(res.success), str(res.message)
    at_bound = [n for n, z in zip(names, z_best, strict=True) if min(z - lo, hi - z) < 1e-2]
    if at_bound:
        msg += f"; at the bound of {', '.join(at_bound)} (the fit is flat there: the value is a bound, not a point)"
    return _Minimum(_weights_from(base, names, z_best), FitStatus(ok, msg, n_eval), grid, curve)


def fit_weights(
    problem: FittingProblem | PooledFittingProblem,
    weights: Sequence[str],
    base: DriverWeights | None = None,
    n_scan: int = 13,
    bounds_log10: tuple[float, float] = LOG10_BOUNDS,
) -> FitResult:
    """Output-error fit: minimise Γ over the named weights (log10, bounded; r1 = 1) — §3.5, eq 3.46/3.47.

    A coarse log-spaced scan of the first weight locates the basin (and is returned as the
    sensitivity curve); a bounded scalar search (one weight) or bounded Powell (several) refines it.
    """
    names = _check_names(problem.task, weights)
    m = _minimise_log10(lambda w: problem(w).gamma, names, base or DriverWeights(), n_scan, bounds_log10)
    hold = problem.hold_s if isinstance(problem, FittingProblem) else problem.problems[0].hold_s
    return FitResult(
        m.weights,
        names,
        problem(m.weights),
        problem.task,
        problem.headway,
        m.status,
        (m.grid, m.scan),
        FitMethod.OUTPUT_ERROR,
        hold,
        headway_source=None if problem.headway is None else "least-squares",
    )


# --- prediction-error (equation-error) fit -------------------------------------------------------------------


def reconstruct_states(
    session: Session,
    model: VehiclePedalModel,
    speed_observer_s: float = SPEED_OBSERVER_S,
    position_observer_s: float | None = POSITION_OBSERVER_S,
) -> FloatArray:
    """The model's state ``x_k = [φ, φ̇, v, y, 1]`` (eq 3.20) at every sample of a uniformly sampled session.

    Pedal angle and rate: the pedal model (eq 3.18–3.19, exact ZOH, the stops as in the closed loop)
    driven by the recorded pad force (driver + feedback) from the recorded initial angle (the initial
    rate, not logged, from the first two angles); the recorded force is what moved the pedal. Speed: the vehicle model
    (eq 3.1–3.20) driven by that pedal, corrected towards the measured speed by a steady-state
    observer gain ``L = 1 − exp(−dt/τ)`` with ``τ = speed_observer_s`` [s] — a raw speed sample's
    noise would enter the regressors of the prediction-error fit (errors in variables: with
    σ = 0.02 m/s the fitted q1d falls to 0.2×); the observer lowers it ~6× at τ = 2 s while model
    errors (mass, grade) decay within τ. ``speed_observer_s = 0`` uses the measured speed. With
    ``position_observer_s`` set (default), the recorded position corrects the speed instead: an
    alpha-beta observer on the model's (v, y) prediction, both gains from ``τ_y = position_observer_s``
    (``α = 1 − exp(−dt/τ_y)``, ``β = α²/2``). A simulator logs position to far better than its speed
    channel's noise (a car-following session needs it for the gap), so the regressors then carry
    almost no sensor noise; the residual errors-in-variables bias of the τ = 2 s speed observer,
    0.6–0.7× at q1d = 2200 on sessions with little force noise, goes. (A session without a position
    column has it integrated from the measured speed, eq 3.20's ẏ = v, so the observer then averages
    the measured speed.) Position in the state: as recorded.

    Raises
    ------
    DriverModelError
        If ``speed_observer_s`` is negative or ``position_observer_s`` not positive.
    """
    if not speed_observer_s >= 0:
        raise DriverModelError(f"speed_observer_s must be >= 0 s, got {speed_observer_s!r}")
    if position_observer_s is not None and not position_observer_s > 0:
        raise DriverModelError(f"position_observer_s must be > 0 s or None, got {position_observer_s!r}")
    dt = session.dt_s
    A, B = model.discretise(dt)
    f = (np.asarray(session.pedal_force_n, float) + np.asarray(session.feedback_force_n, float)).tolist()
    vm = np.asarray(session.speed_mps, float).tolist()
    n = len(f)
    L = 1.0 - float(np.exp(-dt / speed_observer_s)) if speed_observer_s > 0 else 1.0
    a00, a01, a04, b0 = float(A[0, 0]), float(A[0, 1]), float(A[0, IDX_ONE]), float(B[0])
    a10, a11, a14, b1 = float(A[1, 0]), float(A[1, 1]), float(A[1, IDX_ONE]), float(B[1])
    a20, a21, a22, a24, b2 = (float(A[2, 0]), float(A[2, 1]), float(A[2, 2]), float(A[2, IDX_ONE]), float(B[2]))
    a30, a31, a32, a34, b3 = (
        float(A[IDX_Y, 0]),
        float(A[IDX_Y, 1]),
        float(A[IDX_Y, 2]),
        float(A[IDX_Y, IDX_ONE]),
        float(B[IDX_Y]),
    )
    ym = np.asarray(session.position_m, float).tolist()
    alpha = 1.0 - float(np.exp(-dt / position_observer_s)) if position_observer_s is not None else 0.0
    beta = 0.5 * alpha * alpha
    phimax = float(model.pedal.max_travel_rad)
    f_hold_max = phimax * (1.0 - a00) / b0 if b0 != 0.0 else 0.0
    phi = np.asarray(session.pedal_rad, float)
    p, pd, v, y = float(phi[0]), 0.0, vm[0], ym[0]
    if min(phi[0], phi[1]) > 0.0 and max(phi[0], phi[1]) < phimax and a01 != 0.0:
        pd = (float(phi[1]) - a00 * p - a04 - b0 * f[0]) / a01  # the initial rate that moves φ0 to φ1 (eq 3.21)
    P, PD, V = [p], [pd], [v]
    for k in range(n - 1):  # a sequential recurrence with the pedal stops (as simulate_closed_loop)
        fk = f[k]
        pn = a00 * p + a01 * pd + a04 + b0 * fk
        pdn = a10 * p + a11 * pd + a14 + b1 * fk
        vn = a20 * p + a21 * pd + a22 * v + a24 + b2 * fk
        yn = a30 * p + a31 * pd + a32 * v + y + a34 + b3 * fk
        if pn < 0.0:
            pn, pdn, vn, yn = 0.0, max(pdn, 0.0), a22 * v + a24, a32 * v + y + a34
        elif pn > phimax:
            pn, pdn = phimax, min(pdn, 0.0)
            vn = a20 * phimax + a22 * v + a24 + b2 * f_hold_max
            yn = a30 * phimax + a32 * v + y + a34 + b3 * f_hold_max
        if vn < 0.0:  # stopped (as simulate_closed_loop)
            vn, yn = 0.0, y
        if position_observer_s is not None:  # alpha-beta correction on the recorded position
            e = ym[k + 1] - yn
            yn += alpha * e
            vn += beta * e / dt
        else:
            vn += L * (vm[k + 1] - vn)
        p, pd, v, y = pn, pdn, (vn if vn > 0.0 else 0.0), yn
        P.append(p)
        PD.append(pd)
        V.append(v)
    return np.column_stack([P, PD, V, np.asarray(session.position_m, float), np.ones(n)])


def update_instants(force_n: FloatArray, hold_steps: int) -> IntArray:
    """Sample indices at which an intermittent driver updates the force (§3.6), every ``hold_steps`` samples.

    The update phase is the residue class (modulo ``hold_steps``) holding most of the force changes
    (see :func:`estimate_hold_s`); ``hold_steps = 1`` is a continuous driver (every sample).
    """
    if hold_steps < 1:
        raise DriverModelError(f"hold_steps must be >= 1, got {hold_steps}")
    f = np.asarray(force_n, float)
    n = f.size - 1  # the last sample carries no step
    phase = 0
    if hold_steps > 1:
        tol_n = 1e-6 + 1e-9 * float(np.max(np.abs(f), initial=0.0))
        k = np.flatnonzero(np.abs(np.diff(f)) > tol_n) + 1
        if k.size:
            phase = int(np.argmax(np.bincount(k % hold_steps, minlength=hold_steps)))
    return np.arange(phase, n, hold_steps, dtype=np.int64)


@dataclass(frozen=True)
class PredictionErrorProblem:
    """The driver's law (eq 3.34) in equation-error form on one recorded session.

    ``__call__(w)`` is the normalised prediction error ``Σ (f_k − max(0, K_x x_k + K_w T_k))² / Σ f_k²``
    over the driver's update instants ``k`` (:func:`update_instants`; from ``PREDICTION_SETTLE_S``), with ``x_k`` from
    :func:`reconstruct_states` and the preview ``T_k`` of the task built from the recorded targets
    (the drive cycle exactly; the lead vehicle by constant acceleration from its recorded position,
    §3.3.2). It is 1 at all-q-zero (the model exerts no force), like Γ, and 0 for a noise-free
    session of the model itself at its weights.
    """

    scenario: Scenario
    model: VehiclePedalModel
    options: SimulationOptions
    states: FloatArray
    index: IntArray
    force_n: FloatArray
    task: TaskKind
    headway: Headway | None

    def unclipped(self, weights: DriverWeights, headway: Headway | None = None) -> FloatArray:
        """The law's force [N] at the update instants, before the foot's limits (eq 3.34), at ``headway``."""
        sc, o = self.scenario, self.options
        hw = headway or o.headway
        gain = solve_gain(driver_problem(self.model, sc.kind, weights, sc.dt_s, o.horizon_s, hw))
        g = feedforward(gain.K_w, driver_outputs(sc.kind), sc, driver_preview_mode(sc.kind))
        return np.asarray(self.states @ gain.K_x + g[self.index], dtype=float)

    def offset_slope(self, weights: DriverWeights, t_thw_s: float) -> tuple[FloatArray, float]:
        """``(f0, S)`` with the law's force ``f = f0 − l_THW · S`` for every standstill offset ``l_THW`` (eq 3.38–3.39).

        ``l_THW`` sits in the distance row's constant column (eq 3.39), so it enters only ``Ψ``'s constant
        column, never ``Θ`` (the constant state has no input): the gain is the one for ``l = 0`` and
        ``K_x[1] = −K_w Ψ[:, 1]`` falls by ``l`` times the sum of the first-move gains on the distance rows.
        """
        sc, o = self.scenario, self.options
        gain = solve_gain(driver_problem(self.model, sc.kind, weights, sc.dt_s, o.horizon_s, Headway(t_thw_s, 0.0)))
        names = driver_outputs(sc.kind)
        g = feedforward(gain.K_w, names, sc, driver_preview_mode(sc.kind))
        f0 = np.asarray(self.states @ gain.K_x + g[self.index], dtype=float)
        slope = float(np.sum(gain.K_w.reshape(-1, len(names))[:, names.index("distance")]))
        return f0, slope

    def predict(self, weights: DriverWeights, headway: Headway | None = None) -> FloatArray:
        """The model's force [N] at the update instants from the recorded state and preview (eq 3.34)."""
        return np.clip(self.unclipped(weights, headway), 0.0, self.options.f1_max_n)

    def sse(self, weights: DriverWeights, headway: Headway | None = None) -> float:
        return float(np.sum((self.force_n - self.predict(weights, headway)) ** 2))

    @property
    def force_ss(self) -> float:
        return float(np.sum(self.force_n**2))

    def __call__(self, weights: DriverWeights, headway: Headway | None = None) -> float:
        return self.sse(weights, headway) / self.force_ss


@dataclass(frozen=True)
class PooledPredictionErrorProblem:
    """Prediction error pooled over several sessions of one driver and task (sums of squares added)."""

    problems: tuple[PredictionErrorProblem, ...]

    @property
    def task(self) -> TaskKind:
        return self.problems[0].task

    def __call__(self, weights: DriverWeights, headway: Headway | None = None) -> float:
        return sum(p.sse(weights, headway) for p in self.problems) / sum(p.force_ss for p in self.problems)


def prediction_error_problem(
    session: Session,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    headway: Headway | None = None,
    speed_observer_s: float = SPEED_OBSERVER_S,
) -> PredictionErrorProblem:
    """Build the prediction-error problem of ``session`` (eq 3.34 on the recorded state and preview).

    The driver's update interval is ``options.hold_s`` (pass the session's, e.g. from
    :func:`estimate_hold_s`); for car following the THW target is estimated (:func:`estimate_headway`)
    unless ``headway`` is given.

    Raises
    ------
    DriverModelError
        If the session records (almost) no driver force: there is nothing to predict.
    """
    model = model or VehiclePedalModel()
    options = options or SimulationOptions()
    hw = None
    if session.task is TaskKind.CAR_FOLLOWING:
        hw = headway or estimate_headway(session)
        options = replace(options, headway=hw)
    s = session.resample(session.dt_s)
    scen = s.scenario(s.dt_s)
    hold = max(1, round(options.hold_s / s.dt_s)) if options.hold_s > 0 else 1
    idx = update_instants(s.pedal_force_n, hold)
    idx = idx[idx * s.dt_s >= PREDICTION_SETTLE_S]
    f = np.asarray(s.pedal_force_n, float)[idx]
    if np.count_nonzero(f > 0) < 10:
        raise DriverModelError(
            f"{session.name}: pedal_force_n is zero at (nearly) every update instant; "
            "a prediction-error fit needs the recorded driver force (use method='output-error')"
        )
    x = reconstruct_states(s, model, speed_observer_s)[idx]
    return PredictionErrorProblem(scen, model, options, x, idx, f, session.task, hw)


GammaProblem = FittingProblem | PooledFittingProblem


def fit_weights_prediction_error(
    problem: PredictionErrorProblem | PooledPredictionErrorProblem,
    gamma_problem: GammaProblem | Callable[[Headway], GammaProblem],
    weights: Sequence[str],
    base: DriverWeights | None = None,
    n_scan: int = 13,
    bounds_log10: tuple[float, float] = LOG10_BOUNDS,
    headway_start: Headway | None = None,
) -> FitResult:
    """Prediction-error fit: minimise the force prediction error over the named weights (log10, bounded, r1 = 1).

    Same search as :func:`fit_weights` on the objective of :class:`PredictionErrorProblem`; the result
    reports Γ (``gamma_problem``, eq 3.46/3.47) at the fitted weights and the Γ sensitivity curve over
    the same log10 grid (Figs 3-33/3-42), and the prediction error's own curve (what was minimised).
    With ``headway_start`` (car following) the headway target is estimated jointly with the weights
    (:func:`_minimise_with_headway`, from that start) and ``gamma_problem`` is a callable building Γ
    at a headway; otherwise the problem's own headway is used.
    """
    names = _check_names(problem.task, weights)
    base = base or DriverWeights()
    lo = bounds_log10[0]
    if headway_start is not None:
        if problem.task is not TaskKind.CAR_FOLLOWING:
            raise DriverModelError("headway_start: the headway is a car-following parameter")
        jm = _minimise_with_headway(problem, names, base, headway_start, n_scan, bounds_log10)
        w, status, grid, pe_curve = jm.weights, jm.status, jm.grid, jm.scan
        hw: Headway | None = jm.headway
        gp = (
            gamma_problem(jm.headway)
            if callable(gamma_problem) and not isinstance(gamma_problem, GammaProblem)
            else None
        )
        if gp is None:
            raise DriverModelError("gamma_problem must be a callable of the headway when it is estimated jointly")
        source = "joint"
        pe_at = problem(w, jm.headway)
    else:
        if not isinstance(gamma_problem, GammaProblem):
            raise DriverModelError("gamma_problem must be a fitting problem when the headway is given")
        gp = gamma_problem
        m = _minimise_log10(problem, names, base, n_scan, bounds_log10)
        w, status, grid, pe_curve = m.weights, m.status, m.grid, m.scan
        hw, source, pe_at = gp.headway, "given", problem(m.weights)
    curve = np.array([gp(_weights_from(base, names, [z] + [lo] * (len(names) - 1))).gamma for z in grid])
    hold = gp.hold_s if isinstance(gp, FittingProblem) else float(np.median([p.hold_s for p in gp.problems]))
    return FitResult(
        w,
        names,
        gp(w),
        gp.task,
        hw,
        status,
        (grid, curve),
        FitMethod.PREDICTION_ERROR,
        hold,
        pe_at,
        objective_curve=(grid, np.asarray(pe_curve, float)),
        headway_source=source if hw is not None else None,
    )


#: Search range [s] of the jointly estimated time headway t_THW (eq 3.38) and of its standstill offset l_THW [m].
T_THW_BOUNDS_S = (0.2, 6.0)
L_THW_BOUNDS_M = (0.0, 40.0)


def _pooled(problem: PredictionErrorProblem | PooledPredictionErrorProblem) -> tuple[PredictionErrorProblem, ...]:
    return problem.problems if isinstance(problem, PooledPredictionErrorProblem) else (problem,)


def headway_profile(
    problem: PredictionErrorProblem | PooledPredictionErrorProblem, weights: DriverWeights, t_thw_s: float
) -> tuple[float, float]:
    """Normalised prediction error minimised over the standstill offset l_THW for given weights and t_THW.

    ``f = f0 − l S`` (:meth:`PredictionErrorProblem.offset_slope`), so l_THW needs no gain solve: a
    least-squares start on the samples where the recorded foot pushes, then a bounded scalar search of
    the clipped error ``Σ (f − clip(f0 − l S))²`` over :data:`L_THW_BOUNDS_M`. Returns ``(error, l_THW)``.
    """
    parts = [(p, *p.offset_slope(weights, t_thw_s)) for p in _pooled(problem)]
    f_meas = np.concatenate([p.force_n for p, _, _ in parts])
    f0 = np.concatenate([f for _, f, _ in parts])
    sl = np.concatenate([np.full(p.force_n.shape, k) for p, _, k in parts])
    fmax = parts[0][0].options.f1_max_n
    norm = float(np.sum(f_meas**2))
    lo, hi = L_THW_BOUNDS_M

    def err(l_m: float) -> float:
        return float(np.sum((f_meas - np.clip(f0 - l_m * sl, 0.0, fmax)) ** 2)) / norm

    on = f_meas > 0
    den = float(np.sum(sl[on] ** 2))
    l_ls = float(np.clip(np.sum((f0[on] - f_meas[on]) * sl[on]) / den, lo, hi)) if den > 0 else lo
    res = minimize_scalar(err, bounds=(max(lo, l_ls - 10.0), min(hi, l_ls + 10.0)), method="bounded")
    best = (float(res.fun), float(res.x))
    return min(best, (err(l_ls), l_ls))


@dataclass(frozen=True)
class _JointMinimum:
    weights: DriverWeights
    headway: Headway
    status: FitStatus
    grid: FloatArray
    scan: FloatArray


def _minimise_with_headway(
    problem: PredictionErrorProblem | PooledPredictionErrorProblem,
    names: tuple[str, ...],
    base: DriverWeights,
    start: Headway,
    n_scan: int,
    bounds_log10: tuple[float, float],
) -> _JointMinimum:
    """Weights and headway (t_THW, l_THW) minimising the prediction error jointly (car following, eq 3.38–3.41).

    The headway is a parameter of the driver's law like the weights: the least-squares line through
    (speed, gap) (:func:`~pipelines.drivermodel.sessions.estimate_headway`) is biased because the
    driver's gap error is what makes them press (a steady force needs a steady gap error; the weight
    absorbs the bias: 0.03× at q1d = 300). Here l_THW is profiled out in closed form
    (:func:`headway_profile`); the weights and t_THW are searched: a log-spaced scan of the first
    weight at the starting t_THW, a Nelder–Mead refinement of (log10 weights, t_THW), then a rescan
    at the refined headway and a second refinement from the best scan point if it is lower (the
    scan at a biased headway can sit in the wrong basin).
    """
    lo, hi = bounds_log10
    tlo, thi = T_THW_BOUNDS_S
    n_eval = 0
    l_at: dict[tuple[float, ...], float] = {}

    def J(z: Sequence[float]) -> float:
        nonlocal n_eval
        n_eval += 1
        zw = np.clip(np.asarray(z[:-1], float), lo, hi)
        t = float(np.clip(z[-1], tlo, thi))
        pen = float(np.sum((np.asarray(z[:-1], float) - zw) ** 2) + (float(z[-1]) - t) ** 2)
        e, l_m = headway_profile(problem, _weights_from(base, names, zw.tolist()), t)
        l_at[tuple(float(v) for v in z)] = l_m
        return e + pen

    def scan(t: float) -> tuple[FloatArray, FloatArray]:
        grid = np.linspace(lo, hi, n_scan)
        rest = [lo] * (len(names) - 1)
        return grid, np.array([J([g, *rest, t]) for g in grid])

    def refine(z0: Sequence[float]) -> tuple[FloatArray, float, bool, str]:
        steps = np.diag([0.3] * len(names) + [0.1])
        simplex = np.vstack([z0, np.asarray(z0) + steps])
        res = minimize(
            J,
            np.asarray(z0, float),
            method="Nelder-Mead",
            options={"initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-8, "maxfev": 400},
        )
        return np.asarray(res.x, float), float(res.fun), bool(res.success), str(res.message)

    rest = [lo] * (len(names) - 1)
    grid, curve = scan(start.t_thw_s)
    z, fun, ok, msg = refine([grid[int(np.argmin(curve))], *rest, start.t_thw_s])
    grid, curve = scan(float(z[-1]))
    i = int(np.argmin(curve))
    if curve[i] < fun - 1e-9:  # the scan at the refined headway found a better basin
        z2, fun2, ok2, msg2 = refine([grid[i], *rest, float(z[-1])])
        if fun2 < fun:
            z, fun, ok, msg = z2, fun2, ok2, msg2 + "; re-scanned at the refined headway"
    zw = [float(v) for v in np.clip(z[:-1], lo, hi)]
    t = float(np.clip(z[-1], tlo, thi))
    _, l_m = headway_profile(problem, _weights_from(base, names, zw), t)
    at_bound = [n for n, v in zip(names, zw, strict=True) if min(v - lo, hi - v) < 1e-2]
    if at_bound:
        msg += f"; at the bound of {', '.join(at_bound)} (the fit is flat there: the value is a bound, not a point)"
    if min(t - tlo, thi - t) < 1e-3:
        msg += f"; t_thw_s at its search bound {t:.2f} s"
    grid, curve = scan(t)
    return _JointMinimum(_weights_from(base, names, zw), Headway(t, l_m), FitStatus(ok, msg, n_eval), grid, curve)


def _gamma_parts(gp: GammaProblem) -> tuple[FittingProblem, ...]:
    return gp.problems if isinstance(gp, PooledFittingProblem) else (gp,)


def assess_fit(
    fit: FitResult,
    gamma_problem: GammaProblem,
    pe_problem: PredictionErrorProblem | PooledPredictionErrorProblem | None = None,
    criteria: QualityCriteria = DEFAULT_CRITERIA,
    bounds_log10: tuple[float, float] = LOG10_BOUNDS,
) -> FitResult:
    """``fit`` with its weight interval and quality verdict (:mod:`~pipelines.drivermodel.quality`).

    The interval is the likelihood-ratio set of the objective that was minimised (the prediction
    error, with l_THW profiled at the fitted t_THW for a joint headway; else Γ) along the first fitted
    weight, with the effective sample count of its residual at the fit. The motion check replays the
    fitted model on each session's task (the runs Γ compares) against the recorded speed and distance.
    """
    name = fit.fitted[0]
    z_fit = math.log10(max(getattr(fit.weights, name), 1e-12))
    hw = fit.headway

    def w_at(z: float) -> DriverWeights:
        return replace(fit.weights, **{name: float(10.0**z)})

    if fit.method is FitMethod.PREDICTION_ERROR and pe_problem is not None:
        parts = _pooled(pe_problem)
        if fit.headway_source == "joint" and hw is not None:
            t_fit = hw.t_thw_s

            def objective(z: float) -> float:
                return headway_profile(pe_problem, w_at(z), t_fit)[0]

        else:

            def objective(z: float) -> float:
                return float(pe_problem(w_at(z), hw))

        n_eff = effective_sample_size(np.concatenate([p.force_n - p.predict(fit.weights, hw) for p in parts]))
    else:

        def objective(z: float) -> float:
            return gamma_problem(w_at(z)).gamma

        res = [p.residual(fit.weights) for p in _gamma_parts(gamma_problem)]
        # Γ adds a pedal and a task sum of squares: the more autocorrelated of the two bounds the information
        n_eff = min(effective_sample_size(np.concatenate([r[k] for r in res])) for k in (0, 1))
    j_fit = max(objective(z_fit), 1e-12)
    lo, hi, lo_open, hi_open = likelihood_interval(objective, z_fit, j_fit, n_eff, bounds_log10, criteria.level)
    interval = WeightInterval(
        name,
        float(10.0**z_fit),
        float(10.0**lo),
        float(10.0**hi),
        lo_open,
        hi_open,
        criteria.level,
        n_eff,
        classify(lo_open, hi_open),
    )
    lo_b, hi_b = bounds_log10
    at_bound = tuple(
        n
        for n in fit.fitted
        if min(
            math.log10(max(getattr(fit.weights, n), 1e-12)) - lo_b,
            hi_b - math.log10(max(getattr(fit.weights, n), 1e-12)),
        )
        < 1e-2
    )
    v_model, v_rec, d_model, d_rec = [], [], 0.0, 0.0
    for p in _gamma_parts(gamma_problem):
        r = p.runner(fit.weights)
        v_model.append(r.speed_mps)
        d_model += float(r.position_m[-1] - r.position_m[0])
        if p.measured_speed_mps is not None:
            v_rec.append(p.measured_speed_mps[: r.speed_mps.size])
            d_rec += float(np.trapezoid(p.measured_speed_mps, dx=float(r.t_s[1] - r.t_s[0])))
    checks = [
        check_gamma(fit.gamma.gamma, fit.task, criteria),
        check_identifiability(interval, criteria),
        check_bounds(at_bound),
    ]
    if v_rec:
        vm = np.concatenate([v[: r.size] for v, r in zip(v_model, v_rec, strict=True)])
        checks.extend(check_motion(vm, d_model, np.concatenate(v_rec), d_rec, criteria))
    return replace(fit, interval=interval, quality=verdict_of(tuple(checks)))


def estimate_hold_s(session: Session, max_hold_s: float = 1.0, concentration: float = 0.95) -> float:
    """The driver's intermittent-control interval [s] from the session's pedal-force trace (0 = continuous).

    An intermittent driver (§3.6; the thesis's humans held their force up to ~1 s, §4.4.5) updates the
    force every h samples and holds it, so the samples where the force changes (``|Δf| > tol_n``) all
    fall in one residue class of the sample index modulo h. Returns ``h·dt`` for the largest
    h ≤ ``max_hold_s / dt`` whose best residue class holds at least ``concentration`` of the changes
    (multiples of the true h split them between classes; a continuous driver changes at every sample).
    Needs a uniformly sampled force; :func:`update_instants` finds the update phase.
    """
    if not 0 < concentration <= 1:
        raise DriverModelError(f"concentration must be in (0, 1], got {concentration!r}")
    f = np.asarray(session.pedal_force_n, float)
    dt = float(np.median(np.diff(session.t_s)))
    tol_n = 1e-6 + 1e-9 * float(np.max(np.abs(f), initial=0.0))
    k = np.flatnonzero(np.abs(np.diff(f)) > tol_n) + 1  # Δf[j] = f[j+1] − f[j]: an update at sample j + 1
    if k.size < 10 or not dt > 0:
        return 0.0
    best = 1
    for h in range(2, max(2, int(max_hold_s / dt + 1e-9)) + 1):  # candidate intervals, not samples
        if np.bincount(k % h, minlength=h).max() >= concentration * k.size:
            best = h
    return 0.0 if best == 1 else best * dt


def _resolve_method(method: FitMethod | str, sessions: Sequence[Session]) -> FitMethod:
    try:
        m = FitMethod(method)
    except ValueError as exc:
        raise DriverModelError(f"method must be one of {[str(x) for x in FitMethod]}, got {method!r}") from exc
    if m is FitMethod.AUTO:
        has_force = all(np.count_nonzero(np.asarray(s.pedal_force_n) > 0) >= 10 for s in sessions)
        return FitMethod.PREDICTION_ERROR if has_force else FitMethod.OUTPUT_ERROR
    return m


def _resolve_hold(
    session: Session, hold_s: float | str | None, options: SimulationOptions | None, method: FitMethod
) -> SimulationOptions | None:
    if hold_s is None and method is FitMethod.PREDICTION_ERROR:
        hold_s = "auto"  # the prediction error is taken at the driver's update instants
    if hold_s is None:
        return options
    if hold_s == "auto":
        hold_s = estimate_hold_s(session)
    if isinstance(hold_s, str | bool) or not 0 <= float(hold_s) <= 5:
        raise DriverModelError(f"hold_s must be 'auto' or a number of seconds in [0, 5], got {hold_s!r}")
    return replace(options or SimulationOptions(), hold_s=float(hold_s))


def fit_driver(
    session: Session,
    task: TaskKind | str | None = None,
    weights: Sequence[str] | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    headway: Headway | None = None,
    hold_s: float | str | None = None,
    method: FitMethod | str = FitMethod.AUTO,
) -> FitResult:
    """Fit a driver's cost weights to one session (§3.5), r1 = 1; reports Γ_DC (eq 3.46) or Γ_CF (eq 3.47).

    Parameters
    ----------
    session : the recorded session (its task is inferred from its columns)
    task : optional check that the session is of this task
    weights : weights to fit (default: ``("q1s",)`` drive cycle, ``("q1d",)`` car following, Tables 3-4/3-5)
    model, options : the vehicle/pedal model and simulation options of the fitted model
    headway : car-following THW target (default: estimated from the session)
    hold_s : the fitted model's intermittent-control interval [s]; ``"auto"`` estimates it from the
        session (:func:`estimate_hold_s`). A continuous model fitted by output error to an intermittent
        driver's car-following session overestimates q1d 3–450× (the held force acts like a lag the
        fit compensates with gain); with the driver's interval the planted weight is recovered.
        ``None`` keeps ``options.hold_s`` (the thesis's continuous model by default) for an
        output-error fit and means ``"auto"`` for a prediction-error fit (it needs the update instants).
    method : ``"output-error"`` (minimise Γ, the thesis), ``"prediction-error"`` (minimise the force
        prediction error of eq 3.34 on the recorded state; consistent for noisy drivers, module
        docstring) or ``"auto"``: prediction error when the session records the driver's force.

    Raises
    ------
    DriverModelError
        Wrong task, unknown weights or method, a bad ``hold_s``, a session with nothing to fit.
    """
    if task is not None and TaskKind(task) is not session.task:
        raise DriverModelError(f"task: session {session.name!r} is a {session.task} session, not {TaskKind(task)}")
    m = _resolve_method(method, [session])
    options = _resolve_hold(session, hold_s, options, m)
    names = weights or default_fit_weights(session.task)
    joint = session.task is TaskKind.CAR_FOLLOWING and headway is None and m is FitMethod.PREDICTION_ERROR
    if joint:
        start = estimate_headway(session)
        pe = prediction_error_problem(session, model, options, start)
        fit = fit_weights_prediction_error(
            pe, lambda hw: fitting_problem(session, model, options, hw), names, headway_start=start
        )
        return assess_fit(fit, fitting_problem(session, model, options, fit.headway), pe)
    prob = fitting_problem(session, model, options, headway)
    if m is FitMethod.OUTPUT_ERROR:
        fit = fit_weights(prob, names)
        return assess_fit(replace(fit, headway_source="given") if headway is not None else fit, prob)
    pe = prediction_error_problem(session, model, options, prob.headway)
    return assess_fit(fit_weights_prediction_error(pe, prob, names), prob, pe)


def fit_driver_sessions(
    sessions: Sequence[Session],
    weights: Sequence[str] | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    headway: Headway | None = None,
    hold_s: float | str | None = None,
    method: FitMethod | str = FitMethod.AUTO,
) -> FitResult:
    """Fit one driver's weights to several sessions of one task (§3.5 fits per driver over 3 runs).

    Output error minimises the mean Γ; prediction error the pooled force prediction error (each
    session at its own update instants, ``hold_s`` resolved per session as in :func:`fit_driver`), and
    the mean Γ is reported. For car following the THW target is estimated from all sessions pooled
    unless given.
    """
    if not sessions:
        raise DriverModelError("sessions: at least one session is needed")
    tasks = {s.task for s in sessions}
    if len(tasks) != 1:
        raise DriverModelError(f"sessions: all sessions must be of one task, got {sorted(map(str, tasks))}")
    task = sessions[0].task
    given = headway is not None
    if task is TaskKind.CAR_FOLLOWING and headway is None:
        hws = [estimate_headway(s) for s in sessions]
        headway = Headway(float(np.mean([h.t_thw_s for h in hws])), float(np.mean([h.l_thw_m for h in hws])))
    m = _resolve_method(method, sessions)
    opts = [_resolve_hold(s, hold_s, options, m) for s in sessions]
    names = weights or default_fit_weights(task)

    def pooled_at(hw: Headway | None) -> PooledFittingProblem:
        return PooledFittingProblem(
            tuple(fitting_problem(s, model, o, hw) for s, o in zip(sessions, opts, strict=True))
        )

    if m is FitMethod.OUTPUT_ERROR:
        gp = pooled_at(headway)
        fit = fit_weights(gp, names)
        return assess_fit(replace(fit, headway_source="given") if given else fit, gp)
    pe = PooledPredictionErrorProblem(
        tuple(prediction_error_problem(s, model, o, headway) for s, o in zip(sessions, opts, strict=True))
    )
    if task is TaskKind.CAR_FOLLOWING and not given:
        assert headway is not None
        fit = fit_weights_prediction_error(pe, pooled_at, names, headway_start=headway)
        return assess_fit(fit, pooled_at(fit.headway), pe)
    gp = pooled_at(headway)
    return assess_fit(fit_weights_prediction_error(pe, gp, names), gp, pe)


def compare_weight_sets(
    session: Session,
    combinations: Sequence[Sequence[str]],
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
) -> list[FitResult]:
    """Fit each weight combination and report Γ (Tables 3-4 / 3-5)."""
    prob = fitting_problem(session, model, options)
    return [fit_weights(prob, c) for c in combinations]


def sensitivity_curve(
    problem: FittingProblem, weight: str, values: FloatArray, base: DriverWeights | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Γ and its two halves over ``values`` of one weight (Figs 3-33 / 3-42)."""
    base = base or DriverWeights()
    out = np.array(
        [[v.gamma, v.pedal_term, v.task_term] for v in (problem(replace(base, **{weight: float(x)})) for x in values)]
    )
    return out[:, 0], out[:, 1], out[:, 2]


@dataclass(frozen=True)
class SweepResult:
    """A trade-off sweep (Figs 3-40 / 3-50): metrics per weight value."""

    weight: str
    values: FloatArray
    rms_speed_error_mps: FloatArray
    rms_distance_error_m: FloatArray
    rms_pedal_force_n: FloatArray
    peak_pedal_rad: FloatArray
    distance_m: FloatArray

    def as_dict(self) -> dict[str, object]:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}


def sweep(
    scenario: Scenario,
    weight: str,
    values: Sequence[float],
    base: DriverWeights | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
) -> SweepResult:
    """Closed-loop metrics over a sweep of one weight (trade-off curves, Figs 3-40 / 3-50)."""
    if weight not in WEIGHT_NAMES:
        raise DriverModelError(f"weight: unknown weight {weight!r}, expected one of {WEIGHT_NAMES}")
    base = base or DriverWeights()
    ms = [simulate(scenario, replace(base, **{weight: float(v)}), model, options).metrics for v in values]
    return SweepResult(
        weight,
        np.asarray(values, dtype=float),
        np.array([m.rms_speed_error_mps for m in ms]),
        np.array([np.nan if m.rms_distance_error_m is None else m.rms_distance_error_m for m in ms]),
        np.array([m.rms_pedal_force_n for m in ms]),
        np.array([m.peak_pedal_rad for m in ms]),
        np.array([m.distance_m for m in ms]),
    )


def critical_weight(
    scenario: Scenario,
    weight: str = "q1s",
    base: DriverWeights | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    move_off_m: float = 1.0,
    log10_range: tuple[float, float] = (-3.0, 3.0),
    tol_log10: float = 0.01,
) -> float:
    """The weight at which the vehicle first moves off (travels more than ``move_off_m``), by bisection in log10.

    Below it the model's force never overcomes rolling resistance and the vehicle stays still (§3.5,
    thesis ≈ 1.2 for q1s). Raises if the vehicle moves at the lower end or never moves at the upper end.
    """
    base = base or DriverWeights()

    def moves(z: float) -> bool:
        r = simulate(scenario, replace(base, **{weight: float(10.0**z)}), model, options)
        return r.metrics.distance_m > move_off_m

    lo, hi = log10_range
    if moves(lo) or not moves(hi):
        raise DriverModelError(f"{weight}: no move-off threshold inside 10^{lo} … 10^{hi}")
    while hi - lo > tol_log10:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if moves(mid) else (mid, hi)
    return float(10.0 ** (0.5 * (lo + hi)))


def on_road_session(
    t_s: FloatArray, speed_mps: FloatArray, pedal_pct: FloatArray, max_travel_rad: float = 0.36, name: str = "on-road"
) -> Session:
    """A :class:`Session` from an on-road drive: the recorded speed is the previewed target, the pedal is in %.

    The on-road logger has no pedal force, so forces are zero (Γ uses pedal position and speed only).
    """
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    phi = np.clip(np.asarray(pedal_pct, dtype=float), 0, 100) / 100.0 * max_travel_rad
    pos = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    z = np.zeros_like(t)
    return Session(t - t[0], phi, z, z.copy(), v, pos, v.copy(), None, name)


def fit_on_road(
    t_s: FloatArray,
    speed_mps: FloatArray,
    pedal_pct: FloatArray,
    model: VehiclePedalModel,
    options: SimulationOptions | None = None,
    dt_s: float = 0.1,
) -> FitResult:
    """Fit q1s to an on-road drive (issue 8 §6): the driver's own speed trace as the previewed target and
    their pedal trace as what to reproduce, on the given vehicle model (Γ_DC, eq 3.46), with its verdict.

    For a truck's recorded trips use :func:`pipelines.drivermodel.onroad.fit_on_road_stretches`: this
    raw form feeds the recorded pedal percentage to one fixed-gear model (the issue-19 failure).

    Segments where the driver brakes are not modelled (no brake in the model); pass accelerator-only
    stretches for a meaningful fit. The target is the driver's own (realised) speed, so a driver who
    tracks it perfectly fits at ever larger q1s: the fitted value ranks drivers by how tightly they
    control speed rather than estimating the unassisted Γ_DC weight; human noise keeps it finite.
    """
    s = on_road_session(t_s, speed_mps, pedal_pct, model.pedal.max_travel_rad)
    prob = fitting_problem(s, model, options, dt_s=dt_s)
    return assess_fit(fit_weights(prob, ("q1s",)), prob)


def fit_chart_png(
    session: Session, fit: FitResult, model: VehiclePedalModel | None = None, options: SimulationOptions | None = None
) -> bytes:
    """Measured vs modelled speed (or gap), pedal position and force (Figs 3-37–3-39, 3-46–3-49), PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    options = options or SimulationOptions(hold_s=fit.hold_s)
    if fit.headway is not None:
        options = replace(options, headway=fit.headway)
    r = simulate(session.scenario(), fit.weights, model, options)
    s = session.resample(session.dt_s)
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    if s.lead_position_m is not None:
        axes[0].plot(s.t_s, s.lead_position_m - s.position_m, label="measured")
        axes[0].plot(r.t_s, _task_signal(r), label="model")
        axes[0].set_ylabel("gap [m]")
    else:
        axes[0].plot(s.t_s, s.speed_mps, label="measured")
        axes[0].plot(r.t_s, r.speed_mps, label="model")
        axes[0].plot(s.t_s, s.target_speed_mps, "k:", label="target")
        axes[0].set_ylabel("speed [m/s]")
    axes[1].plot(s.t_s, s.pedal_rad)
    axes[1].plot(r.t_s, r.pedal_rad)
    axes[1].set_ylabel("pedal [rad]")
    axes[2].plot(s.t_s, s.pedal_force_n)
    axes[2].plot(r.t_s[:-1], r.driver_force_n)
    axes[2].set_ylabel("force [N]")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(fontsize=7)
    axes[0].set_title(f"{session.name}: Γ = {fit.gamma.gamma:.4f}")
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return buf.getvalue()


def tradeoff_chart_png(result: SweepResult, distance: bool = False) -> bytes:
    """Trade-off curve (Figs 3-40 / 3-50): RMS pedal force against RMS speed (or distance) error over a sweep."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    err = result.rms_distance_error_m if distance else result.rms_speed_error_mps
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(err, result.rms_pedal_force_n, "o-")
    for v, e, f in zip(result.values, err, result.rms_pedal_force_n, strict=True):
        ax.annotate(f"{v:.3g}", (e, f), fontsize=6)
    ax.set_xlabel("RMS following-distance error [m]" if distance else "RMS speed error [m/s]")
    ax.set_ylabel("RMS pedal force [N]")
    ax.set_title(f"trade-off over {result.weight}")
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()
