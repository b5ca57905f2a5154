"""How drivers adapt to pedal feedback: assisted fits and the thesis's Chapter 4 prior (§4.5, Figs 4-18 to 4-28).

With the pedal powered, the thesis fitted each driver's weights again in two frameworks (§4.5): the
*decentralised* driver (eq 4.1–4.7) and the *one-sided cooperative* driver with dominance ρ1 (eq
4.31–4.43; ρ1 = 1 is the decentralised driver, ``aap``). Its findings, the only source of the prior
below (the figures' values are not in the text, so every number of :data:`THESIS_PRIOR` is *assumed*
from the text's statements and labelled so):

* drive cycle (§4.5.1, Fig 4-18, 4-19): the global minimum lies on ρ1 = 1 for all nine drivers
  (decentralised), with speed weights "of similar magnitude" to the unassisted ones;
* car following (§4.5.2, Figs 4-26, 4-27): "in most cases the decentralised cost function weighting is
  lower than the unassisted case, and the one-sided cooperative case frequently produced weightings in
  between"; ρ1 splits the drivers into a cooperative group (ρ1 ≈ 0.5; one driver of nine) and a
  non-cooperative group (high ρ1; eight of nine, "very high" for two); the one-sided framework fits
  best, "the human drivers were adapting their driving styles".

:func:`fit_adaptation` fits a driver's assisted sessions by the prediction error of the driver's law in
each framework (:func:`~pipelines.drivermodel.aap.driver_law`, the Chapter 4 analogue of eq 3.34, on
the state reconstructed from the recorded pad force of driver *and* motor), chooses the framework by a
likelihood-ratio test (the frameworks are nested: one-sided at ρ1 = 1 is decentralised), and reports
the change from the unassisted weights. :func:`adapted_case` then gives the what-if's ``adapted``
driver: the own assisted fit where one exists, else draws from :data:`THESIS_PRIOR`, saying which.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats
from scipy.optimize import minimize

from pipelines.drivermodel.aap import FeedbackWeights, Framework, driver_law, simulate_assisted
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.fitting import (
    LOG10_BOUNDS,
    PREDICTION_SETTLE_S,
    FitMethod,
    FitResult,
    FitStatus,
    PooledFittingProblem,
    Runner,
    _minimise_log10,
    assess_fit,
    default_fit_weights,
    estimate_hold_s,
    fitting_problem,
    reconstruct_states,
    update_instants,
)
from pipelines.drivermodel.quality import effective_sample_size
from pipelines.drivermodel.sessions import Session, estimate_headway
from pipelines.drivermodel.tasks import DriverWeights, Headway, Scenario, SimulationOptions, SimulationResult, TaskKind
from pipelines.drivermodel.vehicle import VehiclePedalModel

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Driver dominance grid of the one-sided scan (ρ1 = 1 is the decentralised driver).
RHO_GRID = tuple(float(x) for x in np.round(np.arange(0.1, 1.0001, 0.1), 2))


@dataclass(frozen=True)
class AssistedPredictionError:
    """The driver's law in a framework, in equation-error form on one assisted session (cf. eq 3.34, 4.43).

    ``states`` are reconstructed from the recorded pad force (driver + motor), ``force_n`` is the
    recorded *driver* force at the driver's update instants ``index``.
    """

    scenario: Scenario
    model: VehiclePedalModel
    options: SimulationOptions
    feedback: FeedbackWeights
    states: FloatArray
    index: IntArray
    force_n: FloatArray
    task: TaskKind

    def predict(self, weights: DriverWeights, framework: Framework, rho1: float) -> FloatArray:
        k_x, g1 = driver_law(self.scenario, weights, framework, rho1, self.feedback, self.model, self.options)
        return np.clip(self.states @ k_x + g1[self.index], 0.0, self.options.f1_max_n)

    def sse(self, weights: DriverWeights, framework: Framework, rho1: float) -> float:
        return float(np.sum((self.force_n - self.predict(weights, framework, rho1)) ** 2))

    @property
    def force_ss(self) -> float:
        return float(np.sum(self.force_n**2))


def assisted_problem(
    session: Session,
    headway: Headway | None,
    feedback: FeedbackWeights | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
) -> AssistedPredictionError:
    """The prediction-error problem of an assisted session (hold interval estimated from the driver's force).

    Raises
    ------
    DriverModelError
        If the session is not assisted or records (almost) no driver force.
    """
    if not session.assisted:
        raise DriverModelError(f"{session.name}: feedback_force_n is zero throughout; not an assisted session")
    model = model or VehiclePedalModel()
    hold = estimate_hold_s(session)
    options = replace(options or SimulationOptions(), hold_s=hold)
    if session.task is TaskKind.CAR_FOLLOWING:
        options = replace(options, headway=headway or estimate_headway(session))
    s = session.resample(session.dt_s)
    scen = s.scenario(s.dt_s)
    steps = max(1, round(hold / s.dt_s)) if hold > 0 else 1
    idx = update_instants(s.pedal_force_n, steps)
    idx = idx[idx * s.dt_s >= PREDICTION_SETTLE_S]
    f = np.asarray(s.pedal_force_n, float)[idx]
    if np.count_nonzero(f > 0) < 10:
        raise DriverModelError(f"{session.name}: pedal_force_n is zero at (nearly) every update instant")
    x = reconstruct_states(s, model)[idx]
    return AssistedPredictionError(scen, model, options, feedback or FeedbackWeights(), x, idx, f, session.task)


@dataclass(frozen=True)
class _FrameworkObjective:
    """Pooled prediction error at a fixed framework and ρ1, shaped like a fitting problem for ``assess_fit``."""

    problems: tuple[AssistedPredictionError, ...]
    framework: Framework
    rho1: float

    @property
    def task(self) -> TaskKind:
        return self.problems[0].task

    @property
    def force_n(self) -> FloatArray:
        return np.concatenate([p.force_n for p in self.problems])

    def predict(self, weights: DriverWeights, headway: Headway | None = None) -> FloatArray:
        return np.concatenate([p.predict(weights, self.framework, self.rho1) for p in self.problems])

    def __call__(self, weights: DriverWeights, headway: Headway | None = None) -> float:
        sse = sum(p.sse(weights, self.framework, self.rho1) for p in self.problems)
        return sse / sum(p.force_ss for p in self.problems)


@dataclass(frozen=True)
class FrameworkFit:
    """One framework's fit to a driver's assisted sessions (weights, ρ1, Γ and verdict in :attr:`fit`)."""

    framework: Framework
    rho1: float
    fit: FitResult

    def as_dict(self) -> dict[str, Any]:
        return {"framework": str(self.framework), "rho1": self.rho1, **self.fit.as_dict()}


@dataclass(frozen=True)
class AdaptationFit:
    """A driver's adaptation to feedback: the fits per framework, the chosen one and the change of weights.

    Attributes
    ----------
    task : the sessions' task
    best : the chosen framework's fit
    fits : every framework's fit
    lr_statistic : ``n_eff · log(J_dec / J_one)``, the likelihood-ratio statistic of one-sided against
        decentralised (χ²₁ under "no cooperation"); None without both fits
    headway : the THW target used (car following: the unassisted fit's, as the thesis, else estimated)
    weight_ratio : the chosen fit's task weight / the unassisted fit's (None without an unassisted fit)
    """

    task: TaskKind
    best: FrameworkFit
    fits: dict[str, FrameworkFit]
    lr_statistic: float | None
    headway: Headway | None
    weight_ratio: float | None = None
    notes: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {
            "task": str(self.task),
            "framework": str(self.best.framework),
            "rho1": self.best.rho1,
            "weights": self.best.fit.weights.as_dict(),
            "verdict": self.best.fit.verdict,
            "lr_statistic": self.lr_statistic,
            "weight_ratio": self.weight_ratio,
            "headway": None
            if self.headway is None
            else {"t_thw_s": self.headway.t_thw_s, "l_thw_m": self.headway.l_thw_m},
            "fits": {k: v.as_dict() for k, v in self.fits.items()},
            "notes": list(self.notes),
        }


def _gamma_problem(
    sessions: Sequence[Session],
    fw: Framework,
    rho1: float,
    feedback: FeedbackWeights,
    model: VehiclePedalModel,
    problems: Sequence[AssistedPredictionError],
) -> PooledFittingProblem:
    """Γ (eq 3.46 / 3.47) of the assisted closed loop in ``fw`` — the thesis's goodness of fit (Figs 4-20, 4-28)."""

    def factory(scen: Scenario, mdl: VehiclePedalModel, opts: SimulationOptions) -> Runner:
        def run(w: DriverWeights) -> SimulationResult:
            return simulate_assisted(scen, w, fw, rho1, feedback, mdl, opts)

        return run

    return PooledFittingProblem(
        tuple(
            fitting_problem(
                s, model, p.options, p.options.headway if s.task is TaskKind.CAR_FOLLOWING else None, factory
            )
            for s, p in zip(sessions, problems, strict=True)
        )
    )


def _fit_framework(
    sessions: Sequence[Session],
    problems: tuple[AssistedPredictionError, ...],
    fw: Framework,
    name: str,
    feedback: FeedbackWeights,
    model: VehiclePedalModel,
    n_scan: int,
    around_log10: float | None = None,
) -> FrameworkFit:
    """One framework's fit; the one-sided scan covers ±1.5 decades around ``around_log10`` (the decentralised fit)."""
    lo, hi = LOG10_BOUNDS
    headway = problems[0].options.headway if problems[0].task is TaskKind.CAR_FOLLOWING else None
    if fw is Framework.DECENTRALISED:
        obj = _FrameworkObjective(problems, fw, 1.0)
        m = _minimise_log10(obj, (name,), DriverWeights(), n_scan, LOG10_BOUNDS)
        w, rho, status, grid, curve = m.weights, 1.0, m.status, m.grid, m.scan
    else:
        grid = (
            np.linspace(lo, hi, n_scan)
            if around_log10 is None
            else np.clip(np.linspace(around_log10 - 1.5, around_log10 + 1.5, 7), lo, hi)
        )
        n_eval = 0

        def J(z: Sequence[float]) -> float:
            nonlocal n_eval
            n_eval += 1
            zq, r = float(np.clip(z[0], lo, hi)), float(np.clip(z[1], 0.02, 1.0))
            pen = (float(z[0]) - zq) ** 2 + (float(z[1]) - r) ** 2
            return _FrameworkObjective(problems, fw, r)(DriverWeights(**{name: 10.0**zq})) + pen

        scan = np.array([[J([g, r]) for r in RHO_GRID] for g in grid])
        i, j = np.unravel_index(int(np.argmin(scan)), scan.shape)
        z0 = np.array([grid[i], RHO_GRID[j]])
        res = minimize(
            J,
            z0,
            method="Nelder-Mead",
            options={
                "initial_simplex": np.vstack([z0, z0 + np.array([0.3, 0.0]), z0 + np.array([0.0, -0.05])]),
                "xatol": 1e-3,
                "fatol": 1e-8,
            },
        )
        zq, rho = float(np.clip(res.x[0], lo, hi)), float(np.clip(res.x[1], 0.02, 1.0))
        w = DriverWeights(**{name: 10.0**zq})
        status = FitStatus(bool(res.success), str(res.message), n_eval)
        curve = scan[:, j]
    gp = _gamma_problem(sessions, fw, rho, feedback, model, problems)
    obj = _FrameworkObjective(problems, fw, rho)
    gcurve = np.array([gp(DriverWeights(**{name: 10.0**z})).gamma for z in grid])
    fit = FitResult(
        w,
        (name,),
        gp(w),
        problems[0].task,
        headway,
        status,
        (grid, gcurve),
        FitMethod.PREDICTION_ERROR,
        float(np.median([p.options.hold_s for p in problems])),
        obj(w),
        objective_curve=(grid, np.asarray(curve, float)),
        headway_source=None if headway is None else "given",
    )
    return FrameworkFit(fw, rho, assess_fit(fit, gp, obj))  # type: ignore[arg-type]


def _joint_headway(
    sessions: Sequence[Session],
    name: str,
    feedback: FeedbackWeights,
    model: VehiclePedalModel,
    options: SimulationOptions | None,
) -> Headway:
    """The THW target of assisted car-following sessions without an unassisted fit: estimated jointly with the
    weight under the decentralised law (the least-squares (speed, gap) line is biased, ``fitting``)."""
    hws = [estimate_headway(s) for s in sessions]
    start = Headway(float(np.mean([h.t_thw_s for h in hws])), float(np.mean([h.l_thw_m for h in hws])))
    base = tuple(assisted_problem(s, start, feedback, model, options) for s in sessions)
    lo, hi = LOG10_BOUNDS

    def J(z: Sequence[float]) -> float:
        t, l_m = float(np.clip(z[1], 0.2, 6.0)), float(np.clip(z[2], 0.0, 40.0))
        pen = (float(z[1]) - t) ** 2 + (float(z[2]) - l_m) ** 2
        probs = tuple(replace(p, options=replace(p.options, headway=Headway(t, l_m))) for p in base)
        w = DriverWeights(**{name: 10.0 ** float(np.clip(z[0], lo, hi))})
        return _FrameworkObjective(probs, Framework.DECENTRALISED, 1.0)(w) + pen

    z_q = _minimise_log10(
        _FrameworkObjective(base, Framework.DECENTRALISED, 1.0), (name,), DriverWeights(), 13, LOG10_BOUNDS
    )
    z0 = np.array([math.log10(getattr(z_q.weights, name)), start.t_thw_s, start.l_thw_m])
    res = minimize(
        J,
        z0,
        method="Nelder-Mead",
        options={
            "initial_simplex": np.vstack([z0, z0 + np.diag([0.3, 0.1, 1.0])]),
            "xatol": 1e-3,
            "fatol": 1e-9,
            "maxfev": 400,
        },
    )
    return Headway(float(np.clip(res.x[1], 0.2, 6.0)), float(np.clip(res.x[2], 0.0, 40.0)))


def fit_adaptation(
    sessions: Sequence[Session],
    unassisted: FitResult | None = None,
    feedback: FeedbackWeights | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    frameworks: tuple[Framework, ...] = (Framework.DECENTRALISED, Framework.ONE_SIDED),
    n_scan: int = 13,
    level: float = 0.95,
) -> AdaptationFit:
    """Fit a driver's assisted sessions in each framework and choose one (§4.5; module docstring).

    The task weight is the thesis's (q1s drive cycle, q1d car following). For car following the THW
    target is the unassisted fit's (§4.5.2: "each driver is given a target THW equal to the observed value
    from the unassisted case"), else estimated jointly with the weight under the decentralised law. One-sided is
    chosen over decentralised when the likelihood-ratio statistic exceeds χ²₁(``level``) and ρ1 < 0.95.

    Raises
    ------
    DriverModelError
        No sessions, mixed tasks, an unassisted session, or nothing to fit.
    """
    if not sessions:
        raise DriverModelError("sessions: at least one assisted session is needed")
    tasks = {s.task for s in sessions}
    if len(tasks) != 1:
        raise DriverModelError(f"sessions: all sessions must be of one task, got {sorted(map(str, tasks))}")
    task = sessions[0].task
    if unassisted is not None and unassisted.task is not task:
        raise DriverModelError(f"unassisted: the unassisted fit is {unassisted.task}, the sessions are {task}")
    model = model or VehiclePedalModel()
    fb = feedback or FeedbackWeights()
    headway = None
    name = default_fit_weights(task)[0]
    notes: list[str] = []
    if task is TaskKind.CAR_FOLLOWING:
        if unassisted is not None and unassisted.headway is not None:
            headway = unassisted.headway
        else:
            headway = _joint_headway(sessions, name, fb, model, options)
            if Framework.ONE_SIDED in frameworks:
                frameworks = tuple(f for f in frameworks if f is not Framework.ONE_SIDED) or (Framework.DECENTRALISED,)
                notes.append(
                    "car following without an unassisted fit: ρ1 is not identifiable (a one-sided driver who "
                    "weighs the controller's 2.5 s target looks like a decentralised driver with another "
                    "headway), so only the decentralised framework was fitted, with the headway estimated "
                    "jointly; fit the driver's unassisted sessions first (thesis §4.5.2 uses their THW)"
                )
    problems = tuple(assisted_problem(s, headway, fb, model, options) for s in sessions)
    fits: dict[str, FrameworkFit] = {}
    around = None
    for fw in sorted(frameworks, key=lambda f: f is not Framework.DECENTRALISED):  # decentralised first
        fits[str(fw)] = _fit_framework(sessions, problems, fw, name, fb, model, n_scan, around)
        if fw is Framework.DECENTRALISED:
            around = math.log10(max(getattr(fits[str(fw)].fit.weights, name), 1e-12))
    best = fits[str(frameworks[0])]
    lr = None
    if str(Framework.DECENTRALISED) in fits and str(Framework.ONE_SIDED) in fits:
        dec, one = fits[str(Framework.DECENTRALISED)], fits[str(Framework.ONE_SIDED)]
        j_dec, j_one = dec.fit.prediction_error or 1.0, max(one.fit.prediction_error or 1.0, 1e-12)
        resid = _FrameworkObjective(problems, Framework.ONE_SIDED, one.rho1)
        n_eff = effective_sample_size(resid.force_n - resid.predict(one.fit.weights))
        lr = float(n_eff * math.log(max(j_dec, 1e-12) / j_one))
        best = one if lr > float(stats.chi2.ppf(level, 1)) and one.rho1 < 0.95 else dec
    ratio = None
    if unassisted is not None:
        ratio = float(getattr(best.fit.weights, name) / max(getattr(unassisted.weights, name), 1e-12))
    return AdaptationFit(task, best, fits, lr, headway, ratio, tuple(notes))


# --- the thesis's Chapter 4 prior -----------------------------------------------------------------------------


@dataclass(frozen=True)
class AdaptationPrior:
    """How an unassisted driver's model changes with feedback, as a distribution (module docstring).

    Attributes
    ----------
    task : drive cycle or car following
    framework : the framework the thesis found best for the task
    weight_ratio_median : median of (assisted task weight / unassisted) [-] (assumed from the text)
    weight_ratio_gsd : geometric standard deviation of that ratio [-] (log-normal; assumed)
    p_cooperative : share of drivers in the cooperative group (ρ1 ≈ 0.5; Fig 4-27: one of nine)
    rho1_cooperative : (mean, sd) of ρ1 in the cooperative group (assumed around the text's "≈ 0.5")
    rho1_noncooperative : (low, high) of a uniform ρ1 in the non-cooperative group ("high", assumed)
    notes : where each number comes from
    """

    task: TaskKind
    framework: Framework
    weight_ratio_median: float
    weight_ratio_gsd: float
    p_cooperative: float
    rho1_cooperative: tuple[float, float] = (0.5, 0.1)
    rho1_noncooperative: tuple[float, float] = (0.85, 1.0)
    notes: tuple[str, ...] = field(default=())

    def draw(self, rng: np.random.Generator, n: int) -> tuple[FloatArray, FloatArray]:
        """``n`` draws of (weight ratio, ρ1) [-]; ρ1 = 1 throughout for a decentralised prior."""
        if n < 1:
            raise DriverModelError(f"n must be >= 1, got {n}")
        ratio = self.weight_ratio_median * np.exp(math.log(self.weight_ratio_gsd) * rng.standard_normal(n))
        if self.framework is not Framework.ONE_SIDED:
            return ratio, np.ones(n)
        coop = rng.random(n) < self.p_cooperative
        m, sd = self.rho1_cooperative
        lo, hi = self.rho1_noncooperative
        rho = np.where(coop, np.clip(m + sd * rng.standard_normal(n), 0.05, 0.95), rng.uniform(lo, hi, n))
        return ratio, rho

    def as_dict(self) -> dict[str, Any]:
        return {
            "task": str(self.task),
            "framework": str(self.framework),
            "weight_ratio_median": self.weight_ratio_median,
            "weight_ratio_gsd": self.weight_ratio_gsd,
            "p_cooperative": self.p_cooperative,
            "rho1_cooperative": list(self.rho1_cooperative),
            "rho1_noncooperative": list(self.rho1_noncooperative),
            "notes": list(self.notes),
        }


#: The prior of an adapted driver without assisted sessions, from thesis §4.5 (module docstring). The
#: figures' values are not in the text: the medians and spreads are *assumed* readings of its statements.
THESIS_PRIOR: dict[TaskKind, AdaptationPrior] = {
    TaskKind.DRIVE_CYCLE: AdaptationPrior(
        TaskKind.DRIVE_CYCLE,
        Framework.DECENTRALISED,
        1.0,
        1.6,
        0.0,
        notes=(
            "framework: decentralised, the global minimum at ρ1 = 1 for all nine drivers (§4.5.1, Fig 4-18)",
            "weight ratio: 'of similar magnitude' to the unassisted (§4.5.1, Fig 4-19); median 1, "
            "geometric sd 1.6 (95 % within ×/÷ 2.5) assumed",
        ),
    ),
    TaskKind.CAR_FOLLOWING: AdaptationPrior(
        TaskKind.CAR_FOLLOWING,
        Framework.ONE_SIDED,
        0.55,
        2.0,
        1.0 / 9.0,
        notes=(
            "framework: one-sided cooperative fits best (§4.5.2, §4.6)",
            "weight ratio: decentralised 'mostly lower' than unassisted, one-sided 'in between' (Fig 4-26): "
            "median 0.55 (between 1 and an assumed decentralised 0.3), geometric sd 2 (95 % within ×/÷ 4) assumed",
            "ρ1 groups (Fig 4-27): cooperative ρ1 ≈ 0.5 for one driver of nine (sd 0.1 assumed), "
            "non-cooperative 'high' ρ1 for eight of nine (uniform 0.85–1.0 assumed)",
        ),
    ),
}


@dataclass(frozen=True)
class AdaptedCase:
    """The ``adapted`` driver of a what-if: draws of (framework, weights, ρ1) and where they come from.

    ``source`` is ``"own assisted fit"`` or ``"thesis Chapter 4 prior"``; ``point`` is the central case
    (the fit itself, or the prior's median ratio with its most likely group's ρ1).
    """

    source: str
    framework: Framework
    point: tuple[DriverWeights, float]
    draws: tuple[tuple[DriverWeights, float], ...]
    detail: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "framework": str(self.framework),
            "weights": self.point[0].as_dict(),
            "rho1": self.point[1],
            "n_draws": len(self.draws),
            "detail": self.detail,
        }


def _scaled(weights: DriverWeights, task: TaskKind, ratio: float) -> DriverWeights:
    name = default_fit_weights(task)[0]
    return replace(weights, **{name: float(min(getattr(weights, name) * ratio, 1e9))})


def adapted_case(
    unassisted: DriverWeights,
    task: TaskKind | str,
    own: AdaptationFit | None = None,
    rng: np.random.Generator | None = None,
    n_draws: int = 8,
    prior: dict[TaskKind, AdaptationPrior] | None = None,
) -> AdaptedCase:
    """The adapted driver: the own assisted fit (draws over its weight interval) or the thesis prior's draws.

    ``rng`` is needed for draws (the prior, or the own fit's interval); with ``n_draws`` draws the
    what-if's interval covers the adaptation's spread.
    """
    kind = TaskKind(task)
    rng = rng or np.random.default_rng(0)
    name = default_fit_weights(kind)[0]
    if own is not None:
        if own.task is not kind:
            raise DriverModelError(f"own: the assisted fit is {own.task}, the what-if is {kind}")
        f = own.best.fit
        w0 = f.weights
        iv = f.interval
        if iv is not None and iv.high > iv.low:
            z = rng.uniform(math.log10(iv.low), math.log10(iv.high), n_draws)
            draws = tuple((replace(w0, **{name: float(10.0**x)}), own.best.rho1) for x in z)
        else:
            draws = ((w0, own.best.rho1),) * n_draws
        return AdaptedCase("own assisted fit", own.best.framework, (w0, own.best.rho1), draws, own.as_dict())
    p = (prior or THESIS_PRIOR)[kind]
    ratios, rhos = p.draw(rng, n_draws)
    draws = tuple((_scaled(unassisted, kind, float(r)), float(h)) for r, h in zip(ratios, rhos, strict=True))
    rho_point = 1.0 if p.framework is not Framework.ONE_SIDED else float(np.mean(p.rho1_noncooperative))
    point = (_scaled(unassisted, kind, p.weight_ratio_median), rho_point)
    return AdaptedCase("thesis Chapter 4 prior", p.framework, point, draws, p.as_dict())


def adapted_case_from_fit(
    fit: dict[str, Any], task: TaskKind | str, rng: np.random.Generator, n_draws: int = 5
) -> AdaptedCase:
    """The ``adapted`` driver from a stored assisted fit (:meth:`AdaptationFit.as_dict` merged into a fit result).

    ``fit`` carries ``framework``, ``rho1``, ``weights`` and optionally ``interval`` (of the task weight); the
    draws span the interval like :func:`adapted_case` does for a fresh fit.

    Raises
    ------
    DriverModelError
        If a field is missing or the framework is unknown.
    """
    kind = TaskKind(task)
    try:
        fw = Framework(fit["framework"])
        rho = float(fit["rho1"])
        w0 = DriverWeights(**{k: float(v) for k, v in fit["weights"].items()})
    except (KeyError, TypeError, ValueError) as exc:
        raise DriverModelError(f"adaptation: needs framework, rho1 and weights ({exc})") from exc
    name = default_fit_weights(kind)[0]
    iv = fit.get("interval") or {}
    lo, hi = iv.get("low"), iv.get("high")
    if lo and hi and hi > lo:
        z = rng.uniform(math.log10(lo), math.log10(hi), n_draws)
        draws = tuple((replace(w0, **{name: float(10.0**x)}), rho) for x in z)
    else:
        draws = ((w0, rho),) * n_draws
    detail: dict[str, Any] = {
        k: fit.get(k) for k in ("fit_id", "framework", "rho1", "verdict", "weight_ratio") if k in fit
    }
    return AdaptedCase("own assisted fit", fw, (w0, rho), draws, detail)
