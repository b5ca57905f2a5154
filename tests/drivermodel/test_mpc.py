"""Linear MPC (eq 3.21–3.34): prediction matrices, the QR gain against OSQP and against finite-horizon LQR."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
from scipy import sparse

from pipelines.drivermodel.mpc import MpcProblem, cost, prediction_matrices, solve_gain
from pipelines.drivermodel.tasks import Headway, TaskKind, driver_outputs, output_matrix
from pipelines.drivermodel.vehicle import VehiclePedalModel, initial_state

DT = 0.02


def _problem(kind: TaskKind, q: np.ndarray, r: float, n_p: int) -> MpcProblem:
    A, B = VehiclePedalModel().discretise(DT)
    return MpcProblem(A, B, output_matrix(driver_outputs(kind), Headway(2.0, 5.0)), q, r, n_p)


def test_prediction_matrices_equal_iterating_the_model() -> None:
    p = _problem(TaskKind.CAR_FOLLOWING, np.ones(4), 1.0, 30)
    Psi, Theta = prediction_matrices(p.A, p.B, p.C, p.n_p)
    rng = np.random.default_rng(1)
    x = initial_state(5.0, 10.0, 0.05, 0.1)
    U = rng.uniform(0, 50, p.n_p)
    Z, xi = [], x.copy()
    for u in U:
        xi = p.A @ xi + p.B * u
        Z.append(p.C @ xi)
    np.testing.assert_allclose(Psi @ x + Theta @ U, np.concatenate(Z), rtol=1e-10, atol=1e-10)


def _osqp_first_move(p: MpcProblem, x: np.ndarray, T: np.ndarray) -> float:
    Psi, Theta = prediction_matrices(p.A, p.B, p.C, p.n_p)
    Qd = np.tile(p.q, p.n_p)
    H = Theta.T @ (Qd[:, None] * Theta) + p.r * np.eye(p.n_p)
    g = Theta.T @ (Qd * (Psi @ x - T))
    solver = osqp.OSQP()
    solver.setup(
        P=sparse.csc_matrix(np.triu(2 * H)),
        q=2 * g,
        A=sparse.identity(p.n_p, format="csc"),
        l=-1e12 * np.ones(p.n_p),
        u=1e12 * np.ones(p.n_p),
        eps_abs=1e-13,
        eps_rel=1e-13,
        max_iter=200000,
        polishing=True,
        verbose=False,
    )
    res = solver.solve(raise_error=True)
    return float(res.x[0])


@pytest.mark.parametrize("kind", [TaskKind.DRIVE_CYCLE, TaskKind.CAR_FOLLOWING])
def test_first_move_equals_generic_qp_solver(kind: TaskKind) -> None:
    rng = np.random.default_rng(2)
    ny = len(driver_outputs(kind))
    for _ in range(4):
        q = 10.0 ** rng.uniform(-1, 3, ny)
        r = 10.0 ** rng.uniform(-1, 1)
        p = _problem(kind, q, r, 60)
        x = initial_state(rng.uniform(0, 20), rng.uniform(0, 50), rng.uniform(0, 0.3), rng.uniform(-0.5, 0.5))
        T = np.tile(rng.uniform(0, 30, ny), p.n_p) + rng.normal(0, 1, p.n_p * ny)
        ours = solve_gain(p).first_move(x, T)
        ref = _osqp_first_move(p, x, T)
        assert abs(ours - ref) <= 1e-6 * max(abs(ref), 1e-3)


def _lqr_tracking_first_move(p: MpcProblem, x0: np.ndarray, T: np.ndarray) -> tuple[float, np.ndarray]:
    """Finite-horizon LQ tracking by backward dynamic programming (independent of Ψ, Θ and QR)."""
    A, B, C, Q = p.A, p.B[:, None], p.C, np.diag(p.q)
    r = T.reshape(p.n_p, -1)
    P = C.T @ Q @ C
    s = C.T @ Q @ r[-1]
    K = np.zeros((1, 5))
    for i in range(p.n_p - 1, 0, -1):  # value at step i+1 → step i
        S = p.r + (B.T @ P @ B).item()
        K = (B.T @ P @ A) / S
        s = (A - B @ K).T @ s + C.T @ Q @ r[i - 1]
        P = A.T @ P @ A - A.T @ P @ B @ K + C.T @ Q @ C
    S = p.r + (B.T @ P @ B).item()
    K0 = (B.T @ P @ A) / S
    u0 = (-(K0 @ x0) + (B.T @ s) / S).item()
    return u0, -K0.ravel()


def test_unconstrained_gain_equals_finite_horizon_lqr_tracking() -> None:
    rng = np.random.default_rng(3)
    p = _problem(TaskKind.DRIVE_CYCLE, np.array([300.0, 5.0, 0.1]), 1.0, 200)
    g = solve_gain(p)
    x = initial_state(8.0, 0.0, 0.1)
    T = np.tile([12.0, 0.0, 0.0], p.n_p) + np.repeat(rng.normal(0, 0.5, p.n_p), 3) * np.tile([1, 0, 0], p.n_p)
    u_lqr, kx_lqr = _lqr_tracking_first_move(p, x, T)
    assert g.first_move(x, T) == pytest.approx(u_lqr, rel=1e-7)
    np.testing.assert_allclose(g.K_x, kx_lqr, rtol=1e-6, atol=1e-9)


def test_plan_minimises_the_cost() -> None:
    p = _problem(TaskKind.CAR_FOLLOWING, np.array([10.0, 1.0, 50.0, 0.1]), 1.0, 40)
    g = solve_gain(p)
    x = initial_state(10.0, 0.0, 0.05)
    T = np.tile([11.0, 0.0, 40.0, 0.0], p.n_p)
    U = g.plan(x, T)
    best = cost(p, x, T, U)
    rng = np.random.default_rng(4)
    for _ in range(20):
        assert cost(p, x, T, U + rng.normal(0, 0.5, U.size)) > best


def test_zero_output_weights_give_zero_gain() -> None:
    g = solve_gain(_problem(TaskKind.DRIVE_CYCLE, np.zeros(3), 1.0, 50))
    assert not np.any(g.K_full) and not np.any(g.K_x)


def test_invalid_problem_is_rejected() -> None:
    from pipelines.drivermodel.errors import DriverModelError

    with pytest.raises(DriverModelError, match="q"):
        _problem(TaskKind.DRIVE_CYCLE, np.array([-1.0, 0, 0]), 1.0, 10)
    with pytest.raises(DriverModelError, match="n_p"):
        _problem(TaskKind.DRIVE_CYCLE, np.ones(3), 1.0, 0)
