"""Benchmark of the MPC driver model (issue 8): gain, 240 s closed loop, one fit, and per-step OSQP baseline.

Run: ``.venv/bin/python bench/drivermodel/run.py``. Prints medians of repeated runs (the OSQP baseline
runs once: 12 000 QPs) and the ratio to the baseline measured in the same run. BLAS is limited to one
thread (small dense solves; threads only add contention).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np
import osqp
from scipy import sparse
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pipelines.drivermodel.cycles import reference_cycle
from pipelines.drivermodel.fitting import fit_driver
from pipelines.drivermodel.mpc import simulate_closed_loop, solve_gain
from pipelines.drivermodel.sessions import session_from_result
from pipelines.drivermodel.tasks import (
    DriverWeights,
    Headway,
    PreviewMode,
    SensorimotorNoise,
    SimulationOptions,
    car_following_scenario,
    drive_cycle_scenario,
    driver_outputs,
    driver_problem,
    feedforward,
    simulate,
)
from pipelines.drivermodel.vehicle import VehiclePedalModel

DT, HORIZON_S, REPEATS = 0.02, 4.0, 7


def median_time(fn, repeats: int = REPEATS) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def osqp_closed_loop(prob, sc, gain) -> tuple[np.ndarray, float]:  # type: ignore[no-untyped-def]
    """The same 240 s with the QP (eq 3.25) solved by OSQP at every step (warm-started, factorisation cached)."""
    Psi, Theta = gain.Psi, gain.Theta
    n_p, ny = prob.n_p, prob.ny
    Qd = np.tile(prob.q, n_p)
    H = Theta.T @ (Qd[:, None] * Theta) + prob.r * np.eye(n_p)
    QT = Theta.T * Qd  # Θᵀ Q
    solver = osqp.OSQP()
    solver.setup(
        P=sparse.csc_matrix(np.triu(2 * H)),
        q=np.zeros(n_p),
        A=sparse.identity(n_p, format="csc"),
        l=-1e12 * np.ones(n_p),
        u=1e12 * np.ones(n_p),
        eps_abs=1e-10,
        eps_rel=1e-10,
        max_iter=100000,
        polishing=False,
        verbose=False,
        warm_starting=True,
    )
    n = sc.n_steps
    ref = np.concatenate([sc.target_speed_mps, np.full(n_p + 1, sc.target_speed_mps[-1])])
    x = sc.x0.copy()
    X = np.empty((n + 1, 5))
    X[0] = x
    t0 = time.perf_counter()
    for k in range(n):
        T = np.zeros(n_p * ny)
        T[0::ny] = ref[k + 1 : k + 1 + n_p]
        solver.update(q=2 * QT @ (Psi @ x - T))
        f = min(max(float(solver.solve(raise_error=True).x[0]), 0.0), 400.0)
        x = prob.A @ x + prob.B * f
        if x[0] < 0:
            x[0], x[1] = 0.0, max(x[1], 0.0)
        elif x[0] > 0.36:
            x[0], x[1] = 0.36, min(x[1], 0.0)
        if x[2] < 0:
            x[2], x[3] = 0.0, X[k, 3]
        X[k + 1] = x
    return X, time.perf_counter() - t0


def main() -> None:
    model = VehiclePedalModel()
    cyc = reference_cycle(DT)
    sc = drive_cycle_scenario(cyc.speed_mps, DT)
    w = DriverWeights(q1s=300.0)
    prob = driver_problem(model, sc.kind, w, DT, HORIZON_S, Headway())
    t_gain, gain = median_time(lambda: solve_gain(prob))

    def sim():  # type: ignore[no-untyped-def]
        g1 = feedforward(gain.K_w, driver_outputs(sc.kind), sc, PreviewMode.EXACT)
        return simulate_closed_loop(prob.A, prob.B, sc.x0, gain.K_x, g1, max_travel_rad=0.36)

    t_sim, trace = median_time(sim)
    rng = np.random.default_rng(1)
    human = SimulationOptions(hold_s=0.3, noise=SensorimotorNoise(additive_n=1.0, relative=0.1))
    session = session_from_result(simulate(sc, w, model, human, rng), measurement_noise=(0.002, 0.02), rng=rng)
    t_fit, fit = median_time(lambda: fit_driver(session), repeats=3)
    # the user's car-following path (issue 19): a session CSV has no headway, so it is estimated with q1d
    cf = car_following_scenario(cyc.speed_mps, DT, 5.0 + 2.0 * float(cyc.speed_mps[0]))
    cf_opts = SimulationOptions(hold_s=0.3, noise=SensorimotorNoise(0.65, 0.065), headway=Headway(2.0, 5.0))
    rng = np.random.default_rng(2)
    cf_session = session_from_result(
        simulate(cf, DriverWeights(q1d=300.0), model, cf_opts, rng), measurement_noise=(0.002, 0.02), rng=rng
    )
    t_cf, cf_fit = median_time(lambda: fit_driver(cf_session), repeats=3)
    X_qp, t_qp = osqp_closed_loop(prob, sc, gain)
    dev = float(np.max(np.abs(X_qp[:, :4] - trace.x[:, :4]) / np.maximum(1.0, np.abs(trace.x[:, :4]))))  # type: ignore[union-attr]

    print(
        f"drive cycle {cyc.name}, {cyc.duration_s:.0f} s at {1 / DT:.0f} Hz, horizon {HORIZON_S} s "
        f"({prob.n_p} steps), q1s = 300, r1 = 1"
    )
    print(f"gain (QR, eq 3.32)            median {t_gain * 1e3:8.2f} ms  ({REPEATS} runs)")
    print(f"240 s closed loop             median {t_sim * 1e3:8.2f} ms  ({REPEATS} runs)")
    print(
        f"gain + simulation             {1e3 * (t_gain + t_sim):8.2f} ms   target <= 50 ms: "
        f"{'met' if t_gain + t_sim <= 0.05 else 'NOT met'}"
    )
    print(
        f"one driver fit (q1s)          median {t_fit:8.3f} s   ({3} runs; {fit.method} fit, "  # type: ignore[union-attr]
        f"{fit.status.n_evaluations} objective evaluations + Γ_DC curve, "  # type: ignore[union-attr]
        f"q1s = {fit.weights.q1s:.0f} planted 300, Γ = {fit.gamma.gamma:.4f}) target <= 5 s: "  # type: ignore[union-attr]
        f"{'met' if t_fit <= 5 else 'NOT met'}"
    )
    hw = cf_fit.headway  # type: ignore[union-attr]
    print(
        f"car-following fit (joint headway) median {t_cf:8.3f} s (3 runs; q1d = {cf_fit.weights.q1d:.0f} planted 300, "  # type: ignore[union-attr]
        f"headway {hw.t_thw_s:.3f} s + {hw.l_thw_m:.2f} m planted 2 s + 5 m, verdict {cf_fit.verdict}) "  # type: ignore[union-attr]
        f"target <= 5 s: {'met' if t_cf <= 5 else 'NOT met'}"
    )
    print(f"per-step OSQP, same 240 s     {t_qp:8.3f} s    (1 run, {sc.n_steps} QPs)")
    ratio = t_qp / (t_gain + t_sim)
    print(f"speed-up vs per-step QP       {ratio:8.0f} x   target >= 100 x: {'met' if ratio >= 100 else 'NOT met'}")
    print(
        f"trajectory deviation vs QP    {dev:.2e} (max relative, states)   target <= 1e-6: "
        f"{'met' if dev <= 1e-6 else 'NOT met'}"
    )


if __name__ == "__main__":
    with threadpool_limits(limits=1):
        main()
