"""Linear model predictive control of the driver (thesis §3.2, eq 3.21–3.34, after Maciejowski 2002, Cole 2006).

Prediction over ``N_p`` steps ``Z(k) = Ψ x(k) + Θ U(k)`` (eq 3.23–3.24), the cost
``V = ‖Z − T‖²_Q + ‖U‖²_R`` (eq 3.25–3.26), its least-squares solution by QR (eq 3.29–3.32) and the
time-invariant receding-horizon law ``f(k) = K_w (T(k) − Ψ x(k))`` (eq 3.33–3.34). Reference and
prediction are aligned: ``T(k)`` stacks ``r(k+1) … r(k+N_p)`` to match ``Z(k)`` (the extracted
definition of ``T_1`` is off by one step).

Also the closed-loop simulator shared by every framework: the plant is the discrete linear model
with the foot unable to pull (force ≥ 0), the pedal held within its travel and the vehicle unable to
roll backwards; optional intermittent control (hold the driver's force between updates) and
sensorimotor noise. The simulator is a sequential state recurrence with clipping, so it loops over
steps (no array form exists); everything that can be precomputed (preview feed-forward) is vectorised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import qr, solve_triangular

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.vehicle import IDX_ONE, IDX_PHI, IDX_PHIDOT, IDX_V, IDX_Y, N_STATES

FloatArray = npt.NDArray[np.float64]


def prediction_matrices(A: FloatArray, B: FloatArray, C: FloatArray, n_p: int) -> tuple[FloatArray, FloatArray]:
    """Prediction matrices ``Ψ`` (n_p·ny × nx) and ``Θ`` (n_p·ny × n_p) of eq 3.24.

    ``Ψ`` stacks ``C A^i`` (i = 1 … n_p); ``Θ`` is block lower-triangular Toeplitz with blocks
    ``C A^(i−j) B`` (eq 3.23–3.24).
    """
    if n_p < 1:
        raise DriverModelError(f"n_p (prediction horizon in steps) must be >= 1, got {n_p}")
    C = np.atleast_2d(C)
    ny, nx = C.shape
    powers = np.empty((n_p + 1, nx, nx))
    powers[0] = np.eye(nx)
    for i in range(1, n_p + 1):  # loop over the horizon (not samples): A^i
        powers[i] = powers[i - 1] @ A
    CA = C @ powers  # (n_p+1, ny, nx)
    Psi = CA[1:].reshape(n_p * ny, nx)
    H = np.concatenate([np.zeros((1, ny)), CA[:-1] @ B], axis=0)  # H[m+1] = C A^m B, H[0] = 0
    row, col = np.meshgrid(np.arange(n_p), np.arange(n_p), indexing="ij")
    lag = np.where(row >= col, row - col + 1, 0)
    Theta = H[lag].transpose(0, 2, 1).reshape(n_p * ny, n_p)
    return Psi, Theta


@dataclass(frozen=True)
class MpcProblem:
    """One player's finite-horizon tracking problem (eq 3.21–3.26).

    Attributes
    ----------
    A, B : discrete model (5×5, 5) from :meth:`VehiclePedalModel.discretise`
    C : output map (ny × 5), e.g. eq 3.35 / 3.39 (outputs in the same order as ``q``)
    q : output weights (ny,), the diagonal of ``Q(i)`` (eq 3.36 / 3.40)
    r : pedal-force weight ``R(i) = r`` (eq 3.37 / 3.41)
    n_p : prediction = control horizon [steps]
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    q: FloatArray
    r: float
    n_p: int

    def __post_init__(self) -> None:
        q = np.asarray(self.q, dtype=float)
        if q.ndim != 1 or q.shape[0] != np.atleast_2d(self.C).shape[0]:
            raise DriverModelError(f"q must have one weight per output row of C, got shape {q.shape}")
        if np.any(q < 0) or not np.all(np.isfinite(q)):
            raise DriverModelError(f"output weights q must be finite and >= 0, got {q.tolist()}")
        if not (self.r >= 0 and np.isfinite(self.r)):
            raise DriverModelError(f"force weight r must be finite and >= 0, got {self.r!r}")
        if self.n_p < 1:
            raise DriverModelError(f"n_p must be >= 1, got {self.n_p}")

    @property
    def ny(self) -> int:
        return int(np.atleast_2d(self.C).shape[0])


@dataclass(frozen=True)
class MpcGain:
    """The solved gains of eq 3.31–3.34.

    Attributes
    ----------
    K_full : (n_p × n_p·ny) map from predicted error ε = T − Ψx to the optimal plan U (eq 3.31–3.32)
    Psi, Theta : prediction matrices (eq 3.24)
    K_w : first row of ``K_full`` (eq 3.33)
    K_x : state gain ``−K_w Ψ`` (5,), the first block of ``K_p`` (eq 3.34)
    ny, n_p : outputs per step and horizon
    """

    K_full: FloatArray
    Psi: FloatArray
    Theta: FloatArray
    K_w: FloatArray
    K_x: FloatArray
    ny: int
    n_p: int

    def plan(self, x: FloatArray, T: FloatArray) -> FloatArray:
        """Optimal force plan ``U = K_full (T − Ψ x)`` [N] (eq 3.31)."""
        return self.K_full @ (np.asarray(T, dtype=float) - self.Psi @ x)

    def first_move(self, x: FloatArray, T: FloatArray) -> float:
        """Receding-horizon force ``f(k) = K_p [x; T]`` [N] (eq 3.34)."""
        return float(self.K_x @ x + self.K_w @ np.asarray(T, dtype=float))


def least_squares_gain(SQ_Theta: FloatArray, sr: FloatArray, sq: FloatArray) -> FloatArray:
    """``[S_Q Θ; S_R] \\ [S_Q; 0]`` by QR (eq 3.32) for diagonal ``S_Q = diag(sq)``, ``S_R = diag(sr)``.

    With ``[S_Q Θ; S_R] = Q R`` the solution is ``R⁻¹ Q_topᵀ S_Q`` (``Q_top``: the rows facing ``S_Q``).
    Falls back to minimum-norm least squares if the stacked matrix is rank-deficient (e.g. ``r = 0``).
    """
    M = np.vstack([SQ_Theta, np.diag(sr)])
    Qm, Rm = qr(M, mode="economic", check_finite=False)
    d = np.abs(np.diag(Rm))
    if d.size and d.min() > 1e-10 * max(d.max(), 1e-300):
        return solve_triangular(Rm, Qm[: sq.shape[0]].T * sq, check_finite=False)
    rhs = np.vstack([np.diag(sq), np.zeros((sr.shape[0], sq.shape[0]))])
    return np.linalg.lstsq(M, rhs, rcond=None)[0]


def solve_gain(problem: MpcProblem) -> MpcGain:
    """Solve the unconstrained finite-horizon problem for its time-invariant gain (eq 3.29–3.34).

    With ``S_Qᵀ S_Q = Q`` and ``S_Rᵀ S_R = R`` the minimiser of eq 3.29 is the least-squares solution
    of eq 3.30, ``U = K_full ε`` with ``K_full = [S_Q Θ; S_R] \\ [S_Q; 0]`` (eq 3.32, QR).
    """
    Psi, Theta = prediction_matrices(problem.A, problem.B, problem.C, problem.n_p)
    q = np.asarray(problem.q, dtype=float)
    ny, n_p = problem.ny, problem.n_p
    rows = np.flatnonzero(np.tile(q > 0, n_p))  # zero-weight outputs add only zero rows to eq 3.30
    sq = np.sqrt(np.tile(q, n_p))[rows]
    sr = np.full(n_p, np.sqrt(problem.r))
    K_full = np.zeros((n_p, n_p * ny))
    if rows.size:
        K_full[:, rows] = least_squares_gain(sq[:, None] * Theta[rows], sr, sq)
    K_w = K_full[0].copy()
    return MpcGain(K_full=K_full, Psi=Psi, Theta=Theta, K_w=K_w, K_x=-K_w @ Psi, ny=problem.ny, n_p=problem.n_p)


def cost(problem: MpcProblem, x: FloatArray, T: FloatArray, U: FloatArray) -> float:
    """Value of the cost eq 3.26, ``‖Ψx + ΘU − T‖²_Q + ‖U‖²_R`` (for checks)."""
    Psi, Theta = prediction_matrices(problem.A, problem.B, problem.C, problem.n_p)
    e = Psi @ x + Theta @ U - T
    return float(e @ (np.tile(problem.q, problem.n_p) * e) + problem.r * U @ U)


# --- previews ---------------------------------------------------------------------------------------------


def exact_preview_feedforward(K_o: FloatArray, ref: FloatArray, n_steps: int) -> FloatArray:
    """``g_k = Σ_i K_o[i] r(k+1+i)`` for k = 0 … n_steps−1: perfect preview of a known reference (vectorised).

    ``ref`` holds r(0), r(1), …; beyond its end the last value is held.
    """
    n_p = K_o.shape[0]
    need = n_steps + n_p
    r = np.asarray(ref, dtype=float)
    if r.shape[0] < need:
        r = np.concatenate([r, np.full(need - r.shape[0], r[-1])])
    return np.correlate(r[1:need], K_o, mode="valid")[:n_steps]


def constant_acceleration_feedforward(
    K_o: FloatArray, dt_s: float, value: FloatArray, rate: FloatArray, accel: FloatArray | None = None
) -> FloatArray:
    """Feed-forward of a constant-acceleration preview ``r(k+i) = p + v τ + ½ a τ²``, τ = i dt (vectorised).

    Used for the lead vehicle in car following (§3.3.2) and for the feedback controller's previews
    (§4.4.1): ``value``/``rate``/``accel`` are the current value and its first/second derivatives.
    """
    tau = dt_s * np.arange(1, K_o.shape[0] + 1)
    g = K_o.sum() * np.asarray(value, dtype=float) + (K_o @ tau) * np.asarray(rate, dtype=float)
    if accel is not None:
        g = g + 0.5 * (K_o @ tau**2) * np.asarray(accel, dtype=float)
    return g


def output_gains(K_w: FloatArray, ny: int) -> FloatArray:
    """Split a first-row gain ``K_w`` (n_p·ny) into per-output gains (ny × n_p)."""
    return K_w.reshape(-1, ny).T


# --- closed loop --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClosedLoopTrace:
    """States and inputs of one closed-loop run.

    Attributes
    ----------
    x : states (n+1 × 5) ``[φ, φ̇, v, y, 1]``
    f1_n : driver force per step [N] (n,)
    f2_n : feedback force per step [N] (n,)
    """

    x: FloatArray
    f1_n: FloatArray
    f2_n: FloatArray


def simulate_closed_loop(
    A: FloatArray,
    B: FloatArray,
    x0: FloatArray,
    k1_x: FloatArray,
    g1: FloatArray,
    k2_x: FloatArray | None = None,
    g2: FloatArray | None = None,
    *,
    max_travel_rad: float,
    hold_steps: int = 1,
    noise1_n: FloatArray | None = None,
    noise1_rel: FloatArray | None = None,
    f1_max_n: float = np.inf,
    f2_limit_n: float = np.inf,
    brake_target_mps: FloatArray | None = None,
    max_brake_mps2: float = 3.0,
    dt_s: float | None = None,
    f2_needs_foot: bool = False,
) -> ClosedLoopTrace:
    """Run the linear plant under ``f1 = K1x·x + g1[k]`` (and optionally ``f2 = K2x·x + g2[k]``).

    Constraints of the physical loop: ``0 ≤ f1 ≤ f1_max`` (the foot cannot pull, eq 3.19 note),
    ``|f2| ≤ f2_limit`` (motor), pedal travel ``0 ≤ φ ≤ φ_max`` (the stop zeroes the rate into it),
    and the vehicle cannot roll backwards (speed clipped at 0, position held). A step that would take
    the pedal through a stop is propagated with the pedal held at the stop (``φ = φ_stop``, ``φ̇ = 0``,
    the force holding it there): the traction of eq 3.1–3.3 never sees a pedal angle outside its
    travel, so a pull on a released pedal (the feedback motor's ``f2 < 0``) cannot brake the vehicle
    and a push beyond full travel cannot add traction. Intermittent control:
    the driver's force is updated every ``hold_steps`` steps and held between. Noise: the driver's
    command becomes ``f (1 + noise1_rel[k]) + noise1_n[k]`` at each update.

    ``f2_needs_foot``: the feedback motor acts only through the driver's foot: while the driver's
    force is 0 (foot off, or lifting) the motor cannot push (``f2 ≤ 0``), so it cannot press a
    released pedal and drive the vehicle on its own (a haptic pedal; the thesis's loop allows it).

    Brake (an extension; the thesis's drivers had no brake pedal, §3.3.1, so its cycles are made
    coastable): with ``brake_target_mps`` ((n+1,) [m/s], the driver's target speed) and the step
    ``dt_s`` [s], a step in which the driver is off the accelerator (``f1 = 0``) and the vehicle would
    end faster than the target is braked towards it, at most ``max_brake_mps2`` [m/s²] below the
    coasting speed; the position follows the mean speed over the step. Kinetic energy braked away is
    lost (no traction, so no fuel is credited for it), as in a truck's service brake or retarder.

    The loop is a sequential recurrence; it runs on Python floats (faster than small numpy ops).
    """
    n = int(g1.shape[0])
    if hold_steps < 1:
        raise DriverModelError(f"hold_steps must be >= 1, got {hold_steps}")
    a = [[float(A[i, j]) for j in range(N_STATES)] for i in range(4)]
    b = [float(B[i]) for i in range(4)]
    k1 = [float(v) for v in k1_x[:4]]
    g1v = (np.asarray(g1, dtype=float) + float(k1_x[IDX_ONE])).tolist()
    two = k2_x is not None and g2 is not None
    if two:
        k2 = [float(v) for v in k2_x[:4]]  # type: ignore[index]
        g2v = (np.asarray(g2, dtype=float) + float(k2_x[IDX_ONE])).tolist()  # type: ignore[index]
    na = noise1_n.tolist() if noise1_n is not None else None
    nr = noise1_rel.tolist() if noise1_rel is not None else None
    p, pd, v, y = (float(x0[i]) for i in range(4))
    P, PD, V, Y = [p], [pd], [v], [y]
    F1: list[float] = []
    F2: list[float] = []
    a0, a1, a2, a3 = a
    a00, a01, a02, a03, a04 = a0
    a10, a11, a12, a13, a14 = a1
    a20, a21, a22, a23, a24 = a2
    a30, a31, a32, a33, a34 = a3
    b0, b1, b2, b3 = b
    c0, c1, c2, c3 = k1
    if two:
        d0, d1, d2, d3 = k2
    f1 = 0.0
    phimax = float(max_travel_rad)
    # the pad force that holds the pedal at full travel: φmax = a00 φmax + b0 f_hold (a ZOH equilibrium)
    f_hold_max = phimax * (1.0 - a00) / b0 if b0 != 0.0 else 0.0
    brake = brake_target_mps is not None
    if brake:
        if not max_brake_mps2 > 0:
            raise DriverModelError(f"max_brake_mps2 must be > 0, got {max_brake_mps2!r}")
        vb = np.asarray(brake_target_mps, dtype=float)
        if vb.shape != (n + 1,):
            raise DriverModelError(f"brake_target_mps must have shape ({n + 1},), got {vb.shape}")
        if dt_s is None or not dt_s > 0:
            raise DriverModelError(f"braking needs the step dt_s > 0, got {dt_s!r}")
        vbl = vb.tolist()
        dv_brake = float(max_brake_mps2) * float(dt_s)
        half_dt = 0.5 * float(dt_s)
    for k in range(n):
        if k % hold_steps == 0:
            f1 = c0 * p + c1 * pd + c2 * v + c3 * y + g1v[k]
            if nr is not None:
                f1 *= 1.0 + nr[k]
            if na is not None:
                f1 += na[k]
            f1 = 0.0 if f1 < 0.0 else (f1_max_n if f1 > f1_max_n else f1)
        f = f1
        if two:
            f2 = d0 * p + d1 * pd + d2 * v + d3 * y + g2v[k]
            f2 = -f2_limit_n if f2 < -f2_limit_n else (f2_limit_n if f2 > f2_limit_n else f2)
            if f2_needs_foot and f1 == 0.0 and f2 > 0.0:  # a haptic motor cannot press a released pedal
                f2 = 0.0
            F2.append(f2)
            f += f2
        F1.append(f1)
        pn = a00 * p + a01 * pd + a02 * v + a03 * y + a04 + b0 * f
        pdn = a10 * p + a11 * pd + a12 * v + a13 * y + a14 + b1 * f
        vn = a20 * p + a21 * pd + a22 * v + a23 * y + a24 + b2 * f
        yn = a30 * p + a31 * pd + a32 * v + a33 * y + a34 + b3 * f
        if pn < 0.0:  # at the released stop over the step: no traction from a pedal angle below 0
            pn = 0.0
            if pdn < 0.0:
                pdn = 0.0
            vn = a22 * v + a23 * y + a24
            yn = a32 * v + a33 * y + a34
        elif pn > phimax:  # at the full-travel stop over the step
            pn = phimax
            if pdn > 0.0:
                pdn = 0.0
            vn = a20 * phimax + a22 * v + a23 * y + a24 + b2 * f_hold_max
            yn = a30 * phimax + a32 * v + a33 * y + a34 + b3 * f_hold_max
        if brake and f1 == 0.0 and vn > vbl[k + 1]:  # off the accelerator and too fast: service brake
            vb_n = vn - dv_brake if vn - dv_brake > vbl[k + 1] else vbl[k + 1]
            yn -= half_dt * (vn - vb_n)
            vn = vb_n
        if vn < 0.0:
            vn = 0.0
            yn = y
        p, pd, v, y = pn, pdn, vn, yn
        P.append(p)
        PD.append(pd)
        V.append(v)
        Y.append(y)
    xs = np.column_stack([P, PD, V, Y, np.ones(n + 1)])
    f1s = np.array(F1)
    f2s = np.array(F2) if two else np.zeros(n)
    return ClosedLoopTrace(x=xs, f1_n=f1s, f2_n=f2s)


#: Output rows available to a task (eq 3.35 / 3.39), keyed by name; "distance" is built per task.
OUTPUT_ROWS = {
    "speed": np.eye(N_STATES)[IDX_V],
    "pedal": np.eye(N_STATES)[IDX_PHI],
    "pedal_rate": np.eye(N_STATES)[IDX_PHIDOT],
}


def distance_row(t_thw_s: float, l_thw_m: float) -> FloatArray:
    """Output row ``y + v t_THW + l_THW`` whose target is the lead vehicle's position (eq 3.38–3.39)."""
    row = np.zeros(N_STATES)
    row[IDX_Y] = 1.0
    row[IDX_V] = t_thw_s
    row[IDX_ONE] = l_thw_m
    return row
