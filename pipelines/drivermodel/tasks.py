"""Control tasks of the driver model: drive-cycle following and car following (thesis §3.3, eq 3.35–3.41).

Drive cycle (§3.3.1): outputs speed, pedal angle and pedal rate with weights ``q1s, q1φ, q1φ̇`` and
force weight ``r1`` (eq 3.35–3.37), perfect preview of the cycle. Car following (§3.3.2): outputs
speed, pedal angle, the constant-time-headway distance ``y + v t_THW + l_THW`` whose target is the
lead vehicle's position (eq 3.38), and pedal rate, with weights ``q1s, q1φ, q1d, q1φ̇`` (eq 3.39–3.41);
the lead vehicle is previewed assuming constant acceleration. The extracted eq 3.35/3.39 list the
rows of C in a different order from the weights of eq 3.36/3.40; here outputs and weights share one
order (SPEC §3).

Metrics (§3.4): RMS speed error, RMS pedal force, RMS following-distance error, peak/mean pedal and
the mean time headway over 60–240 s (eq 3.45).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
import numpy.typing as npt

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.mpc import (
    OUTPUT_ROWS,
    ClosedLoopTrace,
    MpcGain,
    MpcProblem,
    constant_acceleration_feedforward,
    distance_row,
    exact_preview_feedforward,
    output_gains,
    simulate_closed_loop,
    solve_gain,
)
from pipelines.drivermodel.vehicle import IDX_PHI, IDX_PHIDOT, IDX_V, IDX_Y, VehiclePedalModel, initial_state

FloatArray = npt.NDArray[np.float64]


class TaskKind(StrEnum):
    """The two driving tasks of §3.3."""

    DRIVE_CYCLE = "drive-cycle"
    CAR_FOLLOWING = "car-following"


class PreviewMode(StrEnum):
    """How a player previews its targets: exactly (drive-cycle driver) or by constant acceleration."""

    EXACT = "exact"
    CONSTANT_ACCELERATION = "constant-acceleration"


@dataclass(frozen=True)
class DriverWeights:
    """Driver cost weights (eq 3.36–3.37 / 3.40–3.41); r1 = 1 in all of the thesis's fits.

    Attributes
    ----------
    q1s : speed-error weight [N²/(m/s)²]
    q1phi : pedal-displacement weight [N²/rad²]
    q1phidot : pedal-rate weight [N²/(rad/s)²]
    q1d : following-distance error weight [N²/m²] (car following only)
    r1 : pedal-force weight [-]
    """

    q1s: float = 0.0
    q1phi: float = 0.0
    q1phidot: float = 0.0
    q1d: float = 0.0
    r1: float = 1.0

    def __post_init__(self) -> None:
        for name in ("q1s", "q1phi", "q1phidot", "q1d", "r1"):
            val = getattr(self, name)
            if not (np.isfinite(val) and val >= 0):
                raise DriverModelError(f"DriverWeights.{name} must be finite and >= 0, got {val!r}")
            if val > 1e9:
                raise DriverModelError(f"DriverWeights.{name} must be <= 1e9, got {val!r}")

    def as_dict(self) -> dict[str, float]:
        return {k: float(getattr(self, k)) for k in ("q1s", "q1phi", "q1phidot", "q1d", "r1")}


WEIGHT_NAMES = ("q1s", "q1phi", "q1phidot", "q1d")


@dataclass(frozen=True)
class Headway:
    """Constant-time-headway target ``x_THW = v t_THW + l_THW`` (eq 3.38)."""

    t_thw_s: float = 2.0
    l_thw_m: float = 5.0

    def __post_init__(self) -> None:
        if not (0 <= self.t_thw_s <= 10):
            raise DriverModelError(f"Headway.t_thw_s must be in [0, 10] s, got {self.t_thw_s!r}")
        if not (0 <= self.l_thw_m <= 200):
            raise DriverModelError(f"Headway.l_thw_m must be in [0, 200] m, got {self.l_thw_m!r}")


@dataclass(frozen=True)
class Scenario:
    """What the vehicle is asked to do, on a uniform grid of ``dt_s``.

    Attributes
    ----------
    kind : drive cycle or car following
    dt_s : step [s]
    target_speed_mps : (n+1,) the cycle speed (drive cycle) or the lead vehicle's speed (car following)
    lead_position_m : (n+1,) lead vehicle position [m] (car following), same frame as the ego position
    x0 : initial ego state ``[φ, φ̇, v, y, 1]``
    """

    kind: TaskKind
    dt_s: float
    target_speed_mps: FloatArray
    lead_position_m: FloatArray | None = None
    x0: FloatArray = field(default_factory=initial_state)

    def __post_init__(self) -> None:
        if not self.dt_s > 0:
            raise DriverModelError(f"Scenario.dt_s must be > 0, got {self.dt_s!r}")
        if self.target_speed_mps.ndim != 1 or self.target_speed_mps.shape[0] < 3:
            raise DriverModelError(f"target_speed_mps must be 1-D with >= 3 samples, got {self.target_speed_mps.shape}")
        if self.kind is TaskKind.CAR_FOLLOWING and (
            self.lead_position_m is None or self.lead_position_m.shape != self.target_speed_mps.shape
        ):
            raise DriverModelError("car-following scenario needs lead_position_m with the shape of target_speed_mps")

    @property
    def n_steps(self) -> int:
        return int(self.target_speed_mps.shape[0] - 1)

    @property
    def t_s(self) -> FloatArray:
        return (self.dt_s * np.arange(self.n_steps + 1)).astype(np.float64)


def drive_cycle_scenario(speed_mps: FloatArray, dt_s: float, start_speed_mps: float | None = None) -> Scenario:
    """Drive-cycle task on a cycle sampled at ``dt_s`` (§3.3.1); the vehicle starts at the cycle's first speed."""
    v = np.asarray(speed_mps, dtype=float)
    v0 = float(v[0]) if start_speed_mps is None else start_speed_mps
    return Scenario(TaskKind.DRIVE_CYCLE, dt_s, v, None, initial_state(speed_mps=v0))


def car_following_scenario(
    lead_speed_mps: FloatArray, dt_s: float, initial_gap_m: float = 5.0, start_speed_mps: float | None = None
) -> Scenario:
    """Car-following task behind a lead vehicle driving ``lead_speed_mps`` (§3.3.2), ``initial_gap_m`` ahead."""
    v = np.asarray(lead_speed_mps, dtype=float)
    pos = initial_gap_m + np.concatenate([[0.0], np.cumsum(v[:-1] * dt_s)])  # exactly invertible (sessions)
    v0 = float(v[0]) if start_speed_mps is None else start_speed_mps
    return Scenario(TaskKind.CAR_FOLLOWING, dt_s, v, pos, initial_state(speed_mps=v0))


# --- outputs, problems and feed-forward -------------------------------------------------------------------


def driver_outputs(kind: TaskKind) -> tuple[str, ...]:
    """Output names of the driver in one consistent order (eq 3.35 / 3.39 with the weight order of 3.36 / 3.40)."""
    if kind is TaskKind.DRIVE_CYCLE:
        return ("speed", "pedal", "pedal_rate")
    return ("speed", "pedal", "distance", "pedal_rate")


def output_matrix(names: tuple[str, ...], headway: Headway) -> FloatArray:
    """Stack the output rows ``C`` for ``names`` (eq 3.35 / 3.39)."""
    rows = [distance_row(headway.t_thw_s, headway.l_thw_m) if n == "distance" else OUTPUT_ROWS[n] for n in names]
    return np.vstack(rows)


def driver_weight_vector(kind: TaskKind, w: DriverWeights) -> FloatArray:
    """Diagonal of ``Q1(i)`` in the order of :func:`driver_outputs`."""
    if kind is TaskKind.DRIVE_CYCLE:
        return np.array([w.q1s, w.q1phi, w.q1phidot])
    return np.array([w.q1s, w.q1phi, w.q1d, w.q1phidot])


def horizon_steps(horizon_s: float, dt_s: float) -> int:
    """Preview horizon in steps; the thesis's driver saw 4 s at 50 Hz (200 steps)."""
    if not (0 < horizon_s <= 30):
        raise DriverModelError(f"horizon_s must be in (0, 30] s, got {horizon_s!r}")
    return max(1, round(horizon_s / dt_s))


def driver_problem(
    model: VehiclePedalModel, kind: TaskKind, weights: DriverWeights, dt_s: float, horizon_s: float, headway: Headway
) -> MpcProblem:
    """The driver's MPC problem for a task (eq 3.21–3.26 with eq 3.35–3.41)."""
    A, B = model.discretise(dt_s)
    names = driver_outputs(kind)
    return MpcProblem(
        A,
        B,
        output_matrix(names, headway),
        driver_weight_vector(kind, weights),
        weights.r1,
        horizon_steps(horizon_s, dt_s),
    )


def backward_rate(x: FloatArray, dt_s: float) -> FloatArray:
    """Causal first difference ``(x_k − x_{k−1}) / dt`` (0 at k = 0): what a previewing player can perceive."""
    d = np.empty_like(x)
    d[0] = 0.0
    d[1:] = np.diff(x) / dt_s
    return d


def feedforward(K_w: FloatArray, names: tuple[str, ...], scenario: Scenario, mode: PreviewMode) -> FloatArray:
    """Preview feed-forward ``g_k = K_w T(k)`` for every step (vectorised over steps; eq 3.34's ``K_w T``).

    Targets: "speed" → the scenario's target speed; "distance" → the lead position; "pedal" and
    "pedal_rate" → 0. ``EXACT`` previews the true future; ``CONSTANT_ACCELERATION`` extrapolates the
    current value with its perceived rate (and acceleration, for positions).
    """
    n = scenario.n_steps
    Ko = output_gains(K_w, len(names))
    g = np.zeros(n)
    for o, name in enumerate(names):  # loop over a handful of outputs, not samples
        if name == "speed":
            ref = scenario.target_speed_mps
            if mode is PreviewMode.EXACT:
                g += exact_preview_feedforward(Ko[o], ref, n)
            else:
                g += constant_acceleration_feedforward(
                    Ko[o], scenario.dt_s, ref[:n], backward_rate(ref, scenario.dt_s)[:n]
                )
        elif name == "distance":
            if scenario.lead_position_m is None:
                raise DriverModelError("output 'distance' needs a car-following scenario with lead_position_m")
            pos = scenario.lead_position_m
            if mode is PreviewMode.EXACT:
                g += exact_preview_feedforward(Ko[o], pos, n)
            else:
                v = scenario.target_speed_mps
                g += constant_acceleration_feedforward(
                    Ko[o], scenario.dt_s, pos[:n], v[:n], backward_rate(v, scenario.dt_s)[:n]
                )
    return g


# --- simulation and metrics ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorimotorNoise:
    """Human-like force noise: ``f (1 + ε_rel) + ε_abs`` with ε ~ N(0, σ) drawn per driver update (§3.6).

    Attributes
    ----------
    additive_n : σ of the additive noise [N]
    relative : σ of the signal-dependent (multiplicative) noise [-]
    """

    additive_n: float = 0.0
    relative: float = 0.0

    def __post_init__(self) -> None:
        if self.additive_n < 0 or self.relative < 0:
            raise DriverModelError(
                f"noise levels must be >= 0, got additive_n={self.additive_n}, relative={self.relative}"
            )


@dataclass(frozen=True)
class SimulationOptions:
    """Numerical and human-likeness options of a closed-loop run.

    Attributes
    ----------
    horizon_s : preview horizon [s] (thesis: 4 s)
    headway : the driver's THW target (car following)
    hold_s : intermittent control: the driver updates every ``hold_s`` seconds and holds (0 = every step)
    noise : sensorimotor noise (needs ``rng``)
    f1_max_n : maximum driver force [N]
    brake : the driver also brakes: off the accelerator and faster than the task's target speed (the
        cycle, or the lead vehicle's speed), they brake towards it (``mpc.simulate_closed_loop``). An
        extension for recorded routes with stops; the thesis's drivers had no brake (§3.3.1), the default.
    max_brake_mps2 : the brake's largest deceleration beyond coasting [m/s²]
    """

    horizon_s: float = 4.0
    headway: Headway = Headway()
    hold_s: float = 0.0
    noise: SensorimotorNoise | None = None
    f1_max_n: float = 400.0
    brake: bool = False
    max_brake_mps2: float = 3.0

    def __post_init__(self) -> None:
        if not (0 <= self.hold_s <= 5):
            raise DriverModelError(f"hold_s must be in [0, 5] s, got {self.hold_s!r}")
        if not self.f1_max_n > 0:
            raise DriverModelError(f"f1_max_n must be > 0, got {self.f1_max_n!r}")
        if not (np.isfinite(self.max_brake_mps2) and 0 < self.max_brake_mps2 <= 10):
            raise DriverModelError(f"max_brake_mps2 must be in (0, 10] m/s², got {self.max_brake_mps2!r}")

    def brake_kwargs(self, scenario: Scenario) -> dict[str, Any]:
        """Keyword arguments of :func:`~pipelines.drivermodel.mpc.simulate_closed_loop` for the brake."""
        if not self.brake:
            return {}
        return {
            "brake_target_mps": scenario.target_speed_mps,
            "max_brake_mps2": self.max_brake_mps2,
            "dt_s": scenario.dt_s,
        }


@dataclass(frozen=True)
class DriveMetrics:
    """Summary of a run or a session (§3.4; eq 3.45)."""

    rms_speed_error_mps: float
    rms_pedal_force_n: float
    rms_feedback_force_n: float
    rms_distance_error_m: float | None
    peak_pedal_rad: float
    mean_pedal_rad: float
    mean_thw_s: float | None
    distance_m: float
    duration_s: float

    def as_dict(self) -> dict[str, float | None]:
        return {k: (None if v is None else float(v)) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class SimulationResult:
    """Traces and metrics of one closed-loop run.

    Attributes
    ----------
    t_s, pedal_rad, pedal_rate_radps, speed_mps, position_m : (n+1,) traces
    driver_force_n, feedback_force_n : (n,) inputs per step [N]
    target_speed_mps : (n+1,) cycle or lead-vehicle speed
    lead_position_m : (n+1,) or None
    metrics : :class:`DriveMetrics`
    """

    t_s: FloatArray
    pedal_rad: FloatArray
    pedal_rate_radps: FloatArray
    speed_mps: FloatArray
    position_m: FloatArray
    driver_force_n: FloatArray
    feedback_force_n: FloatArray
    target_speed_mps: FloatArray
    lead_position_m: FloatArray | None
    metrics: DriveMetrics


def rms(x: FloatArray) -> float:
    """Root mean square."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else 0.0


def mean_time_headway(
    t_s: FloatArray,
    gap_m: FloatArray,
    speed_mps: FloatArray,
    t_from_s: float = 60.0,
    t_to_s: float = 240.0,
    min_speed_mps: float = 0.5,
) -> float | None:
    """Mean time headway ``gap / v`` over ``[t_from, t_to]`` (eq 3.45), samples with v > min_speed only."""
    sel = (t_s >= t_from_s) & (t_s <= t_to_s) & (speed_mps > min_speed_mps)
    if not np.any(sel):
        return None
    return float(np.mean(gap_m[sel] / speed_mps[sel]))


def drive_metrics(
    t_s: FloatArray,
    speed_mps: FloatArray,
    target_speed_mps: FloatArray,
    pedal_rad: FloatArray,
    driver_force_n: FloatArray,
    feedback_force_n: FloatArray,
    position_m: FloatArray,
    lead_position_m: FloatArray | None,
    headway: Headway,
) -> DriveMetrics:
    """Metrics of §3.4: RMS speed error, RMS forces, RMS distance error about the THW target, pedal, THW (3.45)."""
    dist_err = thw = None
    if lead_position_m is not None:
        gap = lead_position_m - position_m
        dist_err = rms(gap - (speed_mps * headway.t_thw_s + headway.l_thw_m))
        thw = mean_time_headway(t_s, gap, speed_mps)
    return DriveMetrics(
        rms_speed_error_mps=rms(speed_mps - target_speed_mps),
        rms_pedal_force_n=rms(driver_force_n),
        rms_feedback_force_n=rms(feedback_force_n),
        rms_distance_error_m=dist_err,
        peak_pedal_rad=float(np.max(pedal_rad)),
        mean_pedal_rad=float(np.mean(pedal_rad)),
        mean_thw_s=thw,
        distance_m=float(position_m[-1] - position_m[0]),
        duration_s=float(t_s[-1] - t_s[0]),
    )


def noise_arrays(
    n: int, noise: SensorimotorNoise | None, rng: np.random.Generator | None
) -> tuple[FloatArray | None, FloatArray | None]:
    """Draw the per-step noise sequences (only from an explicit generator)."""
    if noise is None or (noise.additive_n == 0 and noise.relative == 0):
        return None, None
    if rng is None:
        raise DriverModelError("noise requested but no np.random.Generator given (rng=None)")
    return noise.additive_n * rng.standard_normal(n), noise.relative * rng.standard_normal(n)


def result_from_trace(trace: ClosedLoopTrace, scenario: Scenario, headway: Headway) -> SimulationResult:
    """Package a closed-loop trace with its metrics."""
    x = trace.x
    t = scenario.t_s
    m = drive_metrics(
        t,
        x[:, IDX_V],
        scenario.target_speed_mps,
        x[:, IDX_PHI],
        trace.f1_n,
        trace.f2_n,
        x[:, IDX_Y],
        scenario.lead_position_m,
        headway,
    )
    return SimulationResult(
        t_s=t,
        pedal_rad=x[:, IDX_PHI].copy(),
        pedal_rate_radps=x[:, IDX_PHIDOT].copy(),
        speed_mps=x[:, IDX_V].copy(),
        position_m=x[:, IDX_Y].copy(),
        driver_force_n=trace.f1_n,
        feedback_force_n=trace.f2_n,
        target_speed_mps=scenario.target_speed_mps,
        lead_position_m=scenario.lead_position_m,
        metrics=m,
    )


def driver_preview_mode(kind: TaskKind) -> PreviewMode:
    """The driver's preview: perfect for a drive cycle, constant acceleration of the lead vehicle (§3.3)."""
    return PreviewMode.EXACT if kind is TaskKind.DRIVE_CYCLE else PreviewMode.CONSTANT_ACCELERATION


def simulate(
    scenario: Scenario,
    weights: DriverWeights,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    rng: np.random.Generator | None = None,
    gain: MpcGain | None = None,
) -> SimulationResult:
    """Closed-loop run of the unassisted driver model on ``scenario`` (eq 3.34 in the loop).

    ``gain`` may be passed to reuse a solved gain (it must match the scenario's task, step and horizon).
    """
    model = model or VehiclePedalModel()
    options = options or SimulationOptions()
    prob = driver_problem(model, scenario.kind, weights, scenario.dt_s, options.horizon_s, options.headway)
    gain = gain or solve_gain(prob)
    names = driver_outputs(scenario.kind)
    g1 = feedforward(gain.K_w, names, scenario, driver_preview_mode(scenario.kind))
    na, nr = noise_arrays(scenario.n_steps, options.noise, rng)
    hold = max(1, round(options.hold_s / scenario.dt_s)) if options.hold_s > 0 else 1
    trace = simulate_closed_loop(
        prob.A,
        prob.B,
        scenario.x0,
        gain.K_x,
        g1,
        max_travel_rad=model.pedal.max_travel_rad,
        hold_steps=hold,
        noise1_n=na,
        noise1_rel=nr,
        f1_max_n=options.f1_max_n,
        **options.brake_kwargs(scenario),
    )
    return result_from_trace(trace, scenario, options.headway)


def simulate_drive_cycle(
    speed_mps: FloatArray,
    dt_s: float,
    weights: DriverWeights,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    rng: np.random.Generator | None = None,
) -> SimulationResult:
    """Drive-cycle following (§3.3.1) of a cycle sampled at ``dt_s`` [s] by the unassisted driver model."""
    return simulate(drive_cycle_scenario(speed_mps, dt_s), weights, model, options, rng)


def simulate_car_following(
    lead_speed_mps: FloatArray,
    dt_s: float,
    weights: DriverWeights,
    model: VehiclePedalModel | None = None,
    options: SimulationOptions | None = None,
    rng: np.random.Generator | None = None,
    initial_gap_m: float | None = None,
) -> SimulationResult:
    """Car following (§3.3.2) behind a lead vehicle driving ``lead_speed_mps`` (constant-acceleration preview)."""
    options = options or SimulationOptions()
    gap = (
        options.headway.l_thw_m + options.headway.t_thw_s * float(lead_speed_mps[0])
        if initial_gap_m is None
        else initial_gap_m
    )
    return simulate(car_following_scenario(lead_speed_mps, dt_s, gap), weights, model, options, rng)
