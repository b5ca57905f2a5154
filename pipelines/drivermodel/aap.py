"""Active Accelerator Pedal: the driver and a feedback controller as two MPC players (thesis Chapter 4).

Both players push on the same pedal (``f = f1 + f2``) of the Chapter 3 vehicle/pedal model, so both
see the plant through the same input matrix: for player i, ``Z_i = Ψ_i x + Θ_i U1 + Ω_i U2``
(eq 4.1–4.3, 4.8–4.10). Frameworks:

* **decentralised** (§4.1, eq 4.1–4.7): the feedback controller ignores the driver; the driver
  minimises their own cost V1 (eq 4.4) with the feedback's planned forces entering their prediction
  through ``Ω1 U2`` (eq 4.1), without regard for the controller's objective.
* **cooperative** (§4.2, eq 4.8–4.30, Rawlings & Mayne 2009): both minimise the common objective
  ``ρ1 ‖Z1 − T1‖²_Q1 + ρ2 ‖Z2 − T2‖²_Q2`` plus their own effort ``ρi ‖Ui‖²_Ri``, each given the
  other's plan; the pair of plans is the fixed point of eq 4.25–4.26, solved in closed form (4.27–4.28).
* **one-sided cooperative** (§4.3, eq 4.31–4.43): the controller ignores the driver (eq 4.32–4.34);
  the driver minimises the common objective with driver dominance ρ1 (eq 4.35–4.39) given the
  controller's plan.

Here ``ρ2 = 1 − ρ1``. Then ρ1 = 1 makes the one-sided driver's cost exactly V1 with the controller's
plan in the prediction, i.e. the decentralised driver (the thesis: "decentralised (ρ1 = 1)", Fig 4-18),
and ρ1 = 0 removes the driver's own target and force cost (§4.5.1). Reading notes on the extracted
text: ``Θ^one = [Θ1; 0]`` (eq 4.31) would make the driver's cost independent of ρ1, contradicting
Fig 4-18, so the driver's effect on the controller's outputs is kept (``Θ2``); eq 4.6 is written
"as in Chapter 3" but eq 4.1 includes ``Ω1 U2``, which is kept. All gains stay time-invariant, so the
closed loop runs with the same simulator as Chapter 3. A variant, **decentralised-unaware**, reads
eq 4.6 literally: the driver plans as if unassisted (``f1 = K1p [x; T1]``) and meets the feedback
only through the state.

Feedback-controller defaults are the thesis's experiments (§4.4.1): drive cycle q2s = 80, q2φ = 50;
car following adds q2d = 40 with a 2.5 s + 5 m headway target; constant-acceleration previews.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.mpc import least_squares_gain, prediction_matrices, simulate_closed_loop
from pipelines.drivermodel.tasks import (
    DriverWeights,
    Headway,
    PreviewMode,
    Scenario,
    SimulationOptions,
    SimulationResult,
    TaskKind,
    driver_outputs,
    driver_preview_mode,
    driver_weight_vector,
    feedforward,
    horizon_steps,
    noise_arrays,
    output_matrix,
    result_from_trace,
    simulate,
)
from pipelines.drivermodel.vehicle import VehiclePedalModel

FloatArray = npt.NDArray[np.float64]


class Framework(StrEnum):
    """Driver–feedback interaction frameworks of Chapter 4 ("none" = unassisted, Chapter 3)."""

    NONE = "none"
    DECENTRALISED = "decentralised"
    UNAWARE = "decentralised-unaware"
    COOPERATIVE = "cooperative"
    ONE_SIDED = "one-sided"


@dataclass(frozen=True)
class FeedbackWeights:
    """The feedback controller's cost (player 2; §4.4.1).

    Attributes
    ----------
    q2s : speed-error weight (80) [N²/(m/s)²]
    q2phi : pedal-displacement weight (50) [N²/rad²]: the controller pulls the pedal back to save fuel.
        On the pedal angle in radians, as the thesis's state (eq 3.20) and its human fits (Table 3-4:
        q1φ = 0.23 and 5e-4 in the same units, so 50 is the "more focussed on the reduction in pedal
        displacements than the human drivers" of §4.4.1); not a unit error. It is weak next to q2s:
        full travel (0.36 rad) costs 50·0.36² ≈ 6.5, a 0.3 m/s speed error 80·0.3² ≈ 7.
    q2d : following-distance weight (40, car following)
    r2 : feedback-force weight (1)
    headway : the controller's THW target (2.5 s + 5 m)
    f2_limit_n : motor force limit at the pad [N]
    haptic : the motor acts only through the driver's foot: it cannot press a pedal the driver has
        released (``f2 ≤ 0`` while ``f1 = 0``). False (the thesis's loop): the motor alone may press the
        pedal, i.e. drive the vehicle with the driver's foot off.
    """

    q2s: float = 80.0
    q2phi: float = 50.0
    q2d: float = 40.0
    r2: float = 1.0
    headway: Headway = field(default_factory=lambda: Headway(2.5, 5.0))
    f2_limit_n: float = 100.0
    haptic: bool = False

    def __post_init__(self) -> None:
        for name in ("q2s", "q2phi", "q2d"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 <= v <= 1e6):
                raise DriverModelError(f"FeedbackWeights.{name} must be in [0, 1e6], got {v!r}")
        if not (np.isfinite(self.r2) and 0 < self.r2 <= 1e6):
            raise DriverModelError(f"FeedbackWeights.r2 must be in (0, 1e6], got {self.r2!r}")
        if not self.f2_limit_n > 0:
            raise DriverModelError(f"FeedbackWeights.f2_limit_n must be > 0, got {self.f2_limit_n!r}")


def feedback_outputs(kind: TaskKind) -> tuple[str, ...]:
    """The controller's outputs: speed and pedal (drive cycle), plus distance (car following)."""
    return ("speed", "pedal") if kind is TaskKind.DRIVE_CYCLE else ("speed", "pedal", "distance")


def feedback_weight_vector(kind: TaskKind, w: FeedbackWeights) -> FloatArray:
    """Diagonal of ``Q2(i)`` in the order of :func:`feedback_outputs`."""
    return np.array([w.q2s, w.q2phi]) if kind is TaskKind.DRIVE_CYCLE else np.array([w.q2s, w.q2phi, w.q2d])


@dataclass(frozen=True)
class FrameworkMatrices:
    """Prediction matrices and least-squares gains of both players (eq 4.1–4.43).

    ``Psi_c``, ``Theta_c``, ``Omega_c`` stack player 1's then player 2's outputs (eq 4.10); ``sq_c`` is
    the square root of the ρ-weighted common output weight (``Q^coop``, eq 4.13–4.16).
    """

    Psi1: FloatArray
    Theta1: FloatArray
    Psi2: FloatArray
    Theta2: FloatArray
    sq1: FloatArray
    sq2: FloatArray
    r1: float
    r2: float
    rho1: float
    n_p: int

    @property
    def Psi_c(self) -> FloatArray:
        return np.vstack([self.Psi1, self.Psi2])

    @property
    def Theta_c(self) -> FloatArray:
        return np.vstack([self.Theta1, self.Theta2])

    @property
    def Omega_c(self) -> FloatArray:  # same pad, same input matrix: Ω = Θ (eq 4.1–4.2)
        return self.Theta_c

    @property
    def sq_c(self) -> FloatArray:
        return np.concatenate([np.sqrt(self.rho1) * self.sq1, np.sqrt(1.0 - self.rho1) * self.sq2])

    def K2_unaware(self) -> FloatArray:
        """Controller unaware of the driver: ``[S_Q2 Ω2; S_R2] \\ [S_Q2; 0]`` (eq 4.33)."""
        return least_squares_gain(self.sq2[:, None] * self.Theta2, np.full(self.n_p, np.sqrt(self.r2)), self.sq2)

    def K1_own(self) -> FloatArray:
        """Driver minimising their own V1 (eq 4.4): ``[S_Q1 Θ1; S_R1] \\ [S_Q1; 0]``."""
        return least_squares_gain(self.sq1[:, None] * self.Theta1, np.full(self.n_p, np.sqrt(self.r1)), self.sq1)

    def K1_common(self) -> FloatArray:
        """Driver on the common objective: ``[S_Qc Θc; S_R1c] \\ [S_Qc; 0]`` (eq 4.23 / 4.39)."""
        sq = self.sq_c
        return least_squares_gain(sq[:, None] * self.Theta_c, np.full(self.n_p, np.sqrt(self.rho1 * self.r1)), sq)

    def K2_common(self) -> FloatArray:
        """Controller on the common objective: ``[S_Qc Ωc; S_R2c] \\ [S_Qc; 0]`` (eq 4.24)."""
        sq = self.sq_c
        r2c = (1.0 - self.rho1) * self.r2
        return least_squares_gain(sq[:, None] * self.Omega_c, np.full(self.n_p, np.sqrt(r2c)), sq)


@dataclass(frozen=True)
class PlanMaps:
    """Affine plan maps ``U_i = L_i x + M_i1 T1 + M_i2 T2`` of both players (full horizon)."""

    L1: FloatArray
    M11: FloatArray
    M12: FloatArray
    L2: FloatArray
    M21: FloatArray
    M22: FloatArray

    def plans(self, x: FloatArray, T1: FloatArray, T2: FloatArray) -> tuple[FloatArray, FloatArray]:
        return self.L1 @ x + self.M11 @ T1 + self.M12 @ T2, self.L2 @ x + self.M21 @ T1 + self.M22 @ T2


def framework_matrices(
    model: VehiclePedalModel,
    kind: TaskKind,
    driver: DriverWeights,
    feedback: FeedbackWeights,
    rho1: float,
    dt_s: float,
    horizon_s: float,
    driver_headway: Headway,
) -> FrameworkMatrices:
    """Both players' prediction matrices on the shared plant (eq 4.1–4.3)."""
    if not (0.0 <= rho1 <= 1.0):
        raise DriverModelError(f"rho1 (driver dominance) must be in [0, 1], got {rho1!r}")
    A, B = model.discretise(dt_s)
    n_p = horizon_steps(horizon_s, dt_s)
    C1 = output_matrix(driver_outputs(kind), driver_headway)
    C2 = output_matrix(feedback_outputs(kind), feedback.headway)
    Psi1, Theta1 = prediction_matrices(A, B, C1, n_p)
    Psi2, Theta2 = prediction_matrices(A, B, C2, n_p)
    return FrameworkMatrices(
        Psi1,
        Theta1,
        Psi2,
        Theta2,
        np.sqrt(np.tile(driver_weight_vector(kind, driver), n_p)),
        np.sqrt(np.tile(feedback_weight_vector(kind, feedback), n_p)),
        driver.r1,
        feedback.r2,
        rho1,
        n_p,
    )


def plan_maps(m: FrameworkMatrices, framework: Framework) -> PlanMaps:
    """The players' plan maps for a framework (eq 4.6–4.7, 4.27–4.28, 4.32–4.41)."""
    n1, n2 = m.Psi1.shape[0], m.Psi2.shape[0]
    Z = np.zeros
    if framework is Framework.NONE:
        K1 = m.K1_own()
        return PlanMaps(-K1 @ m.Psi1, K1, Z((m.n_p, n2)), Z((m.n_p, m.Psi1.shape[1])), Z((m.n_p, n1)), Z((m.n_p, n2)))
    if framework is Framework.COOPERATIVE:
        if not 0.0 < m.rho1 < 1.0:
            raise DriverModelError(
                f"rho1 must be strictly between 0 and 1 for the cooperative framework, got {m.rho1!r}"
            )
        K1, K2 = m.K1_common(), m.K2_common()
        Th, Om, Ps = m.Theta_c, m.Omega_c, m.Psi_c
        eye = np.eye(m.n_p)
        # eq 4.27–4.28: U1 = (I − K1 Ω K2 Θ)⁻¹ K1 (I − Ω K2) ε,  U2 = (I − K2 Θ K1 Ω)⁻¹ K2 (I − Θ K1) ε
        G1 = np.asarray(np.linalg.solve(eye - K1 @ Om @ K2 @ Th, K1 - K1 @ Om @ K2), dtype=np.float64)
        G2 = np.asarray(np.linalg.solve(eye - K2 @ Th @ K1 @ Om, K2 - K2 @ Th @ K1), dtype=np.float64)
        return PlanMaps(-G1 @ Ps, G1[:, :n1], G1[:, n1:], -G2 @ Ps, G2[:, :n1], G2[:, n1:])
    # decentralised and one-sided: the controller is unaware of the driver (eq 4.32–4.34)
    K2 = m.K2_unaware()
    L2, M22 = -K2 @ m.Psi2, K2
    if framework is Framework.UNAWARE:  # eq 4.6 read literally: the driver plans as if unassisted
        K1 = m.K1_own()
        return PlanMaps(-K1 @ m.Psi1, K1, Z((m.n_p, n2)), L2, Z((m.n_p, n1)), M22)
    if framework is Framework.DECENTRALISED:
        K1 = m.K1_own()
        # U1 = K1 (T1 − Ψ1 x − Ω1 U2)  (eq 4.1 with 4.4)
        W = K1 @ m.Theta1
        return PlanMaps(-K1 @ m.Psi1 - W @ L2, K1, -W @ M22, L2, Z((m.n_p, n1)), M22)
    if framework is Framework.ONE_SIDED:
        K1 = m.K1_common()
        # U1 = K1 (Tc − Ψc x − Ωc U2)  (eq 4.36–4.41)
        W = K1 @ m.Omega_c
        return PlanMaps(-K1 @ m.Psi_c - W @ L2, K1[:, :n1], K1[:, n1:] - W @ M22, L2, Z((m.n_p, n1)), M22)
    raise DriverModelError(f"framework: unknown {framework!r}")


def common_costs(
    m: FrameworkMatrices, x: FloatArray, T1: FloatArray, T2: FloatArray, U1: FloatArray, U2: FloatArray
) -> tuple[float, float]:
    """The cooperative players' costs (V1^coop, V2^coop) of eq 4.11–4.16 for given plans."""
    e = m.Psi_c @ x + m.Theta_c @ U1 + m.Omega_c @ U2 - np.concatenate([T1, T2])
    common = float(np.sum((m.sq_c * e) ** 2))
    return common + m.rho1 * m.r1 * float(U1 @ U1), common + (1 - m.rho1) * m.r2 * float(U2 @ U2)


def driver_own_cost(m: FrameworkMatrices, x: FloatArray, T1: FloatArray, U1: FloatArray, U2: FloatArray) -> float:
    """The driver's own cost V1 (eq 4.4) with the controller's plan in the prediction (eq 4.1)."""
    e = m.Psi1 @ x + m.Theta1 @ (U1 + U2) - T1
    return float(np.sum((m.sq1 * e) ** 2)) + m.r1 * float(U1 @ U1)


def _first_row_feedforward(
    row_T1: FloatArray,
    row_T2: FloatArray,
    kind: TaskKind,
    scenario: Scenario,
    mode1: PreviewMode,
    scenario2: Scenario | None = None,
) -> FloatArray:
    g = np.zeros(scenario.n_steps)
    if np.any(row_T1):
        g += feedforward(row_T1, driver_outputs(kind), scenario, mode1)
    if np.any(row_T2):
        g += feedforward(row_T2, feedback_outputs(kind), scenario2 or scenario, PreviewMode.CONSTANT_ACCELERATION)
    return g


def feedback_scenario(scenario: Scenario, feedback_speed_mps: FloatArray | None) -> Scenario:
    """The task as the feedback controller sees it: its speed reference ``r2`` of eq 4.5 replaced.

    ``feedback_speed_mps`` [m/s] (shape of ``scenario.target_speed_mps``) is the speed entry of the
    controller's targets T2 (eq 4.7); ``None`` keeps the thesis's experiments (§4.4.1), where the
    controller's speed reference is the driver's own target. The distance target (car following) is
    unchanged: the lead vehicle's position.

    Raises
    ------
    DriverModelError
        If the reference has the wrong shape, is not finite or is negative.
    """
    if feedback_speed_mps is None:
        return scenario
    v2 = np.asarray(feedback_speed_mps, dtype=float)
    if v2.shape != scenario.target_speed_mps.shape or not np.all(np.isfinite(v2)) or np.any(v2 < 0):
        raise DriverModelError(
            f"feedback_speed_mps must be finite, >= 0 and of shape "
            f"{scenario.target_speed_mps.shape}, got shape {v2.shape}"
        )
    return replace(scenario, target_speed_mps=v2)


def _laws(
    scenario: Scenario,
    driver: DriverWeights,
    fw: Framework,
    rho1: float,
    feedback: FeedbackWeights,
    model: VehiclePedalModel,
    options: SimulationOptions,
    feedback_speed_mps: FloatArray | None,
) -> tuple[PlanMaps, FloatArray, FloatArray]:
    kind = scenario.kind
    m = framework_matrices(model, kind, driver, feedback, rho1, scenario.dt_s, options.horizon_s, options.headway)
    pm = plan_maps(m, fw)
    mode1 = driver_preview_mode(kind)
    scen2 = feedback_scenario(scenario, feedback_speed_mps)
    g1 = _first_row_feedforward(pm.M11[0], pm.M12[0], kind, scenario, mode1, scen2)
    g2 = _first_row_feedforward(pm.M21[0], pm.M22[0], kind, scenario, mode1, scen2)
    return pm, g1, g2


def driver_law(
    scenario: Scenario,
    driver: DriverWeights,
    framework: Framework | str,
    rho1: float = 1.0,
    feedback: FeedbackWeights | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    feedback_speed_mps: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The driver's receding-horizon law in a framework: ``f1(k) = k_x · x(k) + g1(k)`` (eq 4.6, 4.29, 4.43).

    Returns the state gain ``k_x`` (5,) and the preview feed-forward ``g1`` (n,) on ``scenario`` — what
    :func:`simulate_assisted` runs, for the prediction-error fit of assisted sessions.
    """
    fw = Framework(framework)
    model = model or VehiclePedalModel()
    options = options or SimulationOptions()
    if fw is Framework.NONE:
        from pipelines.drivermodel.mpc import solve_gain
        from pipelines.drivermodel.tasks import driver_problem

        gain = solve_gain(
            driver_problem(model, scenario.kind, driver, scenario.dt_s, options.horizon_s, options.headway)
        )
        g = feedforward(gain.K_w, driver_outputs(scenario.kind), scenario, driver_preview_mode(scenario.kind))
        return gain.K_x, g
    pm, g1, _ = _laws(scenario, driver, fw, rho1, feedback or FeedbackWeights(), model, options, feedback_speed_mps)
    return pm.L1[0], g1


def simulate_assisted(
    scenario: Scenario,
    driver: DriverWeights,
    framework: Framework | str = Framework.DECENTRALISED,
    rho1: float = 1.0,
    feedback: FeedbackWeights | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    rng: np.random.Generator | None = None,
    feedback_speed_mps: FloatArray | None = None,
) -> SimulationResult:
    """Closed-loop run of driver + feedback controller in a framework (Chapter 4).

    ``framework="none"`` runs the unassisted driver (Chapter 3). The driver previews the task as in
    Chapter 3 (exact cycle, constant-acceleration lead); the controller previews by constant
    acceleration (§4.4.1). Driver intermittency and noise options apply to the driver only.
    ``feedback_speed_mps`` [m/s]: the controller's own speed reference (:func:`feedback_scenario`;
    e.g. an eco target), default the driver's target as in the thesis's experiments. In the
    cooperative and one-sided frameworks the driver knows it (T2 enters their plan, eq 4.27, 4.41).
    """
    fw = Framework(framework)
    model = model or VehiclePedalModel()
    options = options or SimulationOptions()
    if fw is Framework.NONE:
        return simulate(scenario, driver, model, options, rng)
    feedback = feedback or FeedbackWeights()
    pm, g1, g2 = _laws(scenario, driver, fw, rho1, feedback, model, options, feedback_speed_mps)
    A, B = model.discretise(scenario.dt_s)
    na, nr = noise_arrays(scenario.n_steps, options.noise, rng)
    hold = max(1, round(options.hold_s / scenario.dt_s)) if options.hold_s > 0 else 1
    trace = simulate_closed_loop(
        A,
        B,
        scenario.x0,
        pm.L1[0],
        g1,
        pm.L2[0],
        g2,
        max_travel_rad=model.pedal.max_travel_rad,
        hold_steps=hold,
        noise1_n=na,
        noise1_rel=nr,
        f1_max_n=options.f1_max_n,
        f2_limit_n=feedback.f2_limit_n,
        f2_needs_foot=feedback.haptic,
        **options.brake_kwargs(scenario),
    )
    return result_from_trace(trace, scenario, options.headway)


# --- fitting with feedback (§4.5) -----------------------------------------------------------------------


@dataclass(frozen=True)
class AssistedFit:
    """A fit of driver weights (and ρ1 for one-sided) in one framework to an assisted session."""

    framework: Framework
    weights: DriverWeights
    rho1: float
    gamma: float
    converged: bool
    message: str
    n_evaluations: int

    def as_dict(self) -> dict[str, object]:
        return {
            "framework": str(self.framework),
            "weights": self.weights.as_dict(),
            "rho1": self.rho1,
            "gamma": self.gamma,
            "converged": self.converged,
            "message": self.message,
            "n_evaluations": self.n_evaluations,
        }


def fit_assisted(
    session: object,
    framework: Framework | str,
    feedback: FeedbackWeights | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    headway: Headway | None = None,
    weight: str | None = None,
    n_scan: int = 7,
    rho_grid: FloatArray | None = None,
) -> AssistedFit:
    """Fit the driver's task weight (and ρ1 for one-sided) to an assisted session (§4.5).

    The fitting function is the Chapter 3 one (eq 3.46 / 3.47) with the model run in ``framework``.
    Search: a coarse grid over log10 weight (× ρ1 for one-sided), then a bounded Powell refinement.
    """
    from scipy.optimize import minimize

    from pipelines.drivermodel.fitting import default_fit_weights, fitting_problem
    from pipelines.drivermodel.sessions import Session

    if not isinstance(session, Session):
        raise DriverModelError("session must be a pipelines.drivermodel.sessions.Session")
    fw = Framework(framework)
    fb = feedback or FeedbackWeights()
    wname = weight or default_fit_weights(session.task)[0]
    rho_state = {"rho1": 1.0}

    def factory(scen: Scenario, mdl: VehiclePedalModel, opts: SimulationOptions):
        def run(w: DriverWeights) -> SimulationResult:
            return simulate_assisted(scen, w, fw, rho_state["rho1"], fb, mdl, opts)

        return run

    prob = fitting_problem(session, model, options, headway, runner_factory=factory)
    n_eval = 0

    def gamma(z: FloatArray) -> float:
        nonlocal n_eval
        n_eval += 1
        rho_state["rho1"] = float(z[1]) if fw is Framework.ONE_SIDED else (0.5 if fw is Framework.COOPERATIVE else 1.0)
        return prob(DriverWeights(**{wname: float(10.0 ** z[0])})).gamma

    lo, hi = -1.0, 5.0
    zs = np.linspace(lo, hi, n_scan)
    rhos = (
        (rho_grid if rho_grid is not None else np.linspace(0.2, 1.0, 5))
        if fw is Framework.ONE_SIDED
        else np.array([1.0])
    )
    scan = np.array([[gamma(np.array([z, r])) for r in rhos] for z in zs])
    i, j = np.unravel_index(int(np.argmin(scan)), scan.shape)
    x0 = np.array([zs[i], rhos[j]])
    if fw is Framework.ONE_SIDED:
        res = minimize(
            gamma,
            x0,
            method="Powell",
            bounds=[(lo, hi), (0.0, 1.0)],
            options={"xtol": 1e-2, "ftol": 1e-6, "maxfev": 120},
        )
        z_best = res.x
    else:
        res = minimize(
            lambda z: gamma(np.array([z[0], 1.0])),
            x0[:1],
            method="Powell",
            bounds=[(lo, hi)],
            options={"xtol": 1e-2, "ftol": 1e-6, "maxfev": 60},
        )
        z_best = np.array([res.x[0], 1.0])
    g_best = gamma(z_best)
    if g_best > scan[i, j]:
        z_best, g_best = x0, gamma(x0)
    rho = float(z_best[1]) if fw is Framework.ONE_SIDED else (0.5 if fw is Framework.COOPERATIVE else 1.0)
    return AssistedFit(
        fw,
        DriverWeights(**{wname: float(10.0 ** z_best[0])}),
        rho,
        float(g_best),
        bool(res.success),
        str(res.message),
        n_eval,
    )


def identify_framework(
    session: object,
    frameworks: tuple[Framework, ...] = (Framework.DECENTRALISED, Framework.ONE_SIDED),
    feedback: FeedbackWeights | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    headway: Headway | None = None,
    margin: float = 0.0,
) -> tuple[Framework, dict[Framework, AssistedFit]]:
    """Fit each framework and return the best (lowest Γ) with all fits (§4.5).

    A one-sided fit with ρ1 ≈ 1 *is* the decentralised model; the one-sided framework is preferred only
    when its Γ is lower by more than ``margin`` (relative) and ρ1 < 0.95.
    """
    fits = {fw: fit_assisted(session, fw, feedback, model, options, headway) for fw in frameworks}
    best = min(fits, key=lambda f: fits[f].gamma)
    if best is Framework.ONE_SIDED and Framework.DECENTRALISED in fits:
        one, dec = fits[Framework.ONE_SIDED], fits[Framework.DECENTRALISED]
        if one.rho1 >= 0.95 or one.gamma > dec.gamma * (1 - margin):
            best = Framework.DECENTRALISED
    return best, fits


def with_feedback(feedback: FeedbackWeights, **changes: object) -> FeedbackWeights:
    """A copy of ``feedback`` with changes (validated)."""
    return replace(feedback, **changes)  # type: ignore[arg-type]


def assisted_sweep(
    scenario: Scenario,
    weight: str,
    values: FloatArray | list[float],
    framework: Framework | str,
    rho1: float = 0.75,
    feedback: FeedbackWeights | None = None,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
) -> dict[str, FloatArray]:
    """Trade-off curves with feedback (Figs 4-25, 4-34): metrics over a sweep of one driver weight.

    Returns arrays keyed ``values``, ``rms_speed_error_mps``, ``rms_distance_error_m``,
    ``rms_pedal_force_n``, ``rms_feedback_force_n`` and ``peak_pedal_rad``.
    """
    from pipelines.drivermodel.tasks import WEIGHT_NAMES

    if weight not in WEIGHT_NAMES:
        raise DriverModelError(f"weight: unknown weight {weight!r}, expected one of {WEIGHT_NAMES}")
    ms = [
        simulate_assisted(
            scenario, DriverWeights(**{weight: float(v)}), framework, rho1, feedback, model, options
        ).metrics
        for v in values
    ]
    return {
        "values": np.asarray(values, dtype=float),
        "rms_speed_error_mps": np.array([m.rms_speed_error_mps for m in ms]),
        "rms_distance_error_m": np.array(
            [np.nan if m.rms_distance_error_m is None else m.rms_distance_error_m for m in ms]
        ),
        "rms_pedal_force_n": np.array([m.rms_pedal_force_n for m in ms]),
        "rms_feedback_force_n": np.array([m.rms_feedback_force_n for m in ms]),
        "peak_pedal_rad": np.array([m.peak_pedal_rad for m in ms]),
    }
