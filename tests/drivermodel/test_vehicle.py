"""Vehicle and pedal model (eq 3.1–3.20): analytical oracles and exactness of the discretisation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.vehicle import (
    I_PEDAL_THESIS_KGM2,
    TABLE_3_2,
    PedalParams,
    VehicleParams,
    VehiclePedalModel,
    effective_pedal_inertia,
    fit_aero_linearisation,
    initial_state,
)
from pipelines.truck import DAF_CF85


def test_aero_constant_over_0_30_is_22_5() -> None:
    assert fit_aero_linearisation(0.0, 30.0) == pytest.approx(22.5, rel=1e-12)
    # independent check: discrete least squares of v² ≈ k v through the origin on a dense grid
    v = np.linspace(0, 30, 300001)
    assert float(np.sum(v**3) / np.sum(v**2)) == pytest.approx(22.5, rel=1e-4)


@settings(max_examples=30, deadline=None)
@given(lo=st.floats(0, 20), span=st.floats(1, 30))
def test_aero_constant_minimises_squared_error(lo: float, span: float) -> None:
    hi = lo + span
    k = fit_aero_linearisation(lo, hi)
    v = np.linspace(lo, hi, 2001)

    def sse(kk: float) -> float:
        return float(np.trapezoid((v**2 - kk * v) ** 2, v))

    assert sse(k) <= sse(k * 1.01) and sse(k) <= sse(k * 0.99)


def test_eq_3_16_on_table_3_2_gives_0_0114_and_default_is_thesis_value() -> None:
    by_hand = 2.56e-3 + (0.14 / 0.04) ** 2 * 8.53e-5 + 0.14**2 * 0.4
    assert effective_pedal_inertia(**TABLE_3_2) == pytest.approx(by_hand, rel=1e-12)
    assert by_hand == pytest.approx(0.0114, abs=5e-5)
    assert PedalParams().inertia_kgm2 == I_PEDAL_THESIS_KGM2 == 0.0596


def test_continuous_matrices_follow_eq_3_20() -> None:
    m = VehiclePedalModel()
    A, B = m.continuous()
    assert A[1, 0] == pytest.approx(-18.9 / 0.0596)
    assert A[1, 1] == pytest.approx(-0.219 / 0.0596)
    assert B[1] == pytest.approx(0.16 / 0.0596)
    assert A[2, 0] == pytest.approx(2000 * 5.74 * 3.44 / (0.36 * 0.5 * 36600))
    assert A[2, 2] == pytest.approx(-0.5 * 1.225 * 6.62 * 22.5 / 36600)
    assert A[2, 4] == pytest.approx(-9.81 * 0.00662)
    assert A[3, 2] == 1.0 and not np.any(A[4])


@pytest.mark.parametrize("dt", [0.02, 0.1, 0.5])
def test_zoh_discretisation_matches_ode_integration(dt: float) -> None:
    m = VehiclePedalModel(vehicle=VehicleParams(grade_rad=0.02))
    A, B = m.discretise(dt)
    Ac, Bc = m.continuous()
    rng = np.random.default_rng(0)
    for _ in range(5):
        x0 = initial_state(rng.uniform(0, 25), rng.uniform(0, 100), rng.uniform(0, 0.3), rng.uniform(-1, 1))
        f = rng.uniform(0, 60)
        sol = solve_ivp(lambda _t, x, f=f: Ac @ x + Bc * f, (0, dt), x0, rtol=1e-11, atol=1e-12, method="DOP853")
        np.testing.assert_allclose(A @ x0 + B * f, sol.y[:, -1], rtol=1e-8, atol=1e-10)


def test_steady_pedal_and_force_hold_speed() -> None:
    m = VehiclePedalModel()
    phi = m.steady_pedal_rad(15.0)
    A, B = m.continuous()
    x = initial_state(15.0, 0.0, phi)
    xdot = A @ x + B * m.steady_force_n(phi)
    np.testing.assert_allclose(xdot[[0, 1, 2]], 0.0, atol=1e-12)


def test_from_truck_uses_efficiency_and_gear() -> None:
    v = VehicleParams.from_truck(DAF_CF85, gear_index=-1)
    assert v.max_torque_nm == pytest.approx(2100 * 0.92)
    assert v.gear_ratio == 1.0 and v.final_drive == DAF_CF85.final_drive
    assert VehicleParams(traction_n_per_rad=1e5).traction_per_rad(0.36) == 1e5


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"mass_kg": -1.0}, "mass_kg"), ({"cda_m2": 0.0}, "cda_m2"), ({"grade_rad": 1.0}, "grade_rad")],
)
def test_invalid_vehicle_parameters_name_the_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(DriverModelError, match=field):
        VehicleParams(**kwargs)


def test_invalid_pedal_and_step() -> None:
    with pytest.raises(DriverModelError, match="stiffness_nmprad"):
        PedalParams(stiffness_nmprad=0.0)
    with pytest.raises(DriverModelError, match="dt_s"):
        VehiclePedalModel().discretise(0.0)
    with pytest.raises(DriverModelError, match="l_CD_m"):
        effective_pedal_inertia(1e-3, 1e-4, 0.4, 0.14, 0.0)
