"""Pedal identification (eq 3.17) and static hysteresis (§3.1.2): round trips from known parameters."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.pedal import fit_hysteresis, fit_pedal_dynamics, simulate_pedal
from pipelines.drivermodel.vehicle import PedalParams

DT = 0.02


def _force(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = DT * np.arange(n)
    f = 15 + sum(
        rng.uniform(2, 6) * np.sin(2 * np.pi * rng.uniform(0.1, 2.0) * t + rng.uniform(0, 6)) for _ in range(4)
    )
    return np.clip(f, 0, None)


def test_simulate_pedal_matches_ode_with_held_force() -> None:
    p = PedalParams()
    f = _force(200, 0)
    phi, rate = simulate_pedal(f, DT, p)
    x = np.zeros(2)
    for k in range(50):
        sol = solve_ivp(
            lambda _t, s, fk=f[k]: [
                s[1],
                (p.lever_m * fk - p.damping_nmsprad * s[1] - p.stiffness_nmprad * s[0]) / p.inertia_kgm2,
            ],
            (0, DT),
            x,
            rtol=1e-11,
            atol=1e-13,
        )
        x = sol.y[:, -1]
        assert phi[k + 1] == pytest.approx(x[0], rel=1e-7, abs=1e-12)
        assert rate[k + 1] == pytest.approx(x[1], rel=1e-6, abs=1e-10)


@settings(max_examples=8, deadline=None)
@given(inertia=st.floats(0.005, 0.1), C=st.floats(0.05, 1.0), k=st.floats(5.0, 40.0), seed=st.integers(0, 100))
def test_dynamic_fit_recovers_planted_parameters(inertia: float, C: float, k: float, seed: int) -> None:
    truth = PedalParams(inertia_kgm2=inertia, damping_nmsprad=C, stiffness_nmprad=k)
    f = _force(1500, seed)
    phi, rate = simulate_pedal(f, DT, truth)
    fit = fit_pedal_dynamics(f, phi[:-1], DT, pedal_rate_radps=rate[:-1])
    assert fit.converged
    assert fit.params.inertia_kgm2 == pytest.approx(inertia, rel=1e-3)
    assert fit.params.damping_nmsprad == pytest.approx(C, rel=1e-3)
    assert fit.params.stiffness_nmprad == pytest.approx(k, rel=1e-3)


def test_static_loop_recovers_stiffness_friction_and_preload() -> None:
    k, fr, pre = 4.98, 0.7, 2.2
    up = np.linspace(0.0, 0.36, 40)
    down = up[::-1]
    phi = np.concatenate([up, down])
    torque = np.concatenate([pre + fr + k * up, pre - fr + k * down])
    loading = np.concatenate([np.ones(40, bool), np.zeros(40, bool)])
    h = fit_hysteresis(phi, torque, loading)
    assert h.stiffness_nmprad == pytest.approx(k) and h.friction_torque_nm == pytest.approx(fr)
    assert h.preload_nm == pytest.approx(pre) and h.breakaway_torque_nm == pytest.approx(2.9)


def test_bad_identification_input() -> None:
    with pytest.raises(DriverModelError, match="one length"):
        fit_pedal_dynamics(np.ones(30), np.ones(31), DT)
    with pytest.raises(DriverModelError, match="branch"):
        fit_hysteresis(np.linspace(0, 0.3, 10), np.linspace(0, 1, 10), np.ones(10, bool))
