"""AAP frameworks (Chapter 4): equivalences, the cooperative equilibrium, and identification from sessions."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.drivermodel.aap import (
    FeedbackWeights,
    Framework,
    common_costs,
    driver_own_cost,
    fit_assisted,
    framework_matrices,
    identify_framework,
    plan_maps,
    simulate_assisted,
)
from pipelines.drivermodel.cycles import DriveCycle
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.sessions import session_from_result
from pipelines.drivermodel.tasks import (
    DriverWeights,
    Headway,
    SensorimotorNoise,
    SimulationOptions,
    TaskKind,
    car_following_scenario,
    drive_cycle_scenario,
)
from pipelines.drivermodel.vehicle import VehiclePedalModel, initial_state

DT = 0.1
HW = Headway(2.0, 5.0)


def _matrices(kind: TaskKind, rho1: float, w: DriverWeights):  # type: ignore[no-untyped-def]
    return framework_matrices(VehiclePedalModel(), kind, w, FeedbackWeights(), rho1, DT, 4.0, HW)


def _random_problem(kind: TaskKind, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    ny1, ny2 = (3, 2) if kind is TaskKind.DRIVE_CYCLE else (4, 3)
    n_p = 40
    x = initial_state(rng.uniform(2, 20), rng.uniform(0, 100), rng.uniform(0, 0.2), rng.uniform(-0.2, 0.2))
    T1 = np.tile(rng.uniform(0, 30, ny1), n_p)
    T2 = np.tile(rng.uniform(0, 30, ny2), n_p)
    return x, T1, T2


@pytest.mark.parametrize("kind", [TaskKind.DRIVE_CYCLE, TaskKind.CAR_FOLLOWING])
def test_one_sided_at_rho1_one_equals_decentralised(kind: TaskKind, cycle_10hz: DriveCycle) -> None:
    w = DriverWeights(q1s=300.0, q1d=300.0)
    m = _matrices(kind, 1.0, w)
    a, b = plan_maps(m, Framework.ONE_SIDED), plan_maps(m, Framework.DECENTRALISED)
    for name in ("L1", "M11", "M12", "L2", "M22"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9)
    sc = (
        drive_cycle_scenario(cycle_10hz.speed_mps, DT)
        if kind is TaskKind.DRIVE_CYCLE
        else car_following_scenario(cycle_10hz.speed_mps, DT, 5.0)
    )
    opts = SimulationOptions(headway=HW)
    ra = simulate_assisted(sc, w, Framework.ONE_SIDED, 1.0, options=opts)
    rb = simulate_assisted(sc, w, Framework.DECENTRALISED, 1.0, options=opts)
    np.testing.assert_allclose(ra.speed_mps, rb.speed_mps, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ra.feedback_force_n, rb.feedback_force_n, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("kind", [TaskKind.DRIVE_CYCLE, TaskKind.CAR_FOLLOWING])
@pytest.mark.parametrize("rho1", [0.25, 0.5, 0.8])
def test_cooperative_pair_is_an_equilibrium(kind: TaskKind, rho1: float) -> None:
    rng = np.random.default_rng(int(rho1 * 100))
    m = _matrices(kind, rho1, DriverWeights(q1s=200.0, q1d=500.0))
    x, T1, T2 = _random_problem(kind, rng)
    U1, U2 = plan_maps(m, Framework.COOPERATIVE).plans(x, T1, T2)
    Tc = np.concatenate([T1, T2])
    sq = m.sq_c
    # each player's best response given the other's plan, by an independent dense least-squares solve
    for own, other, G, r in ((U1, U2, m.Theta_c, rho1 * m.r1), (U2, U1, m.Omega_c, (1 - rho1) * m.r2)):
        M = np.vstack([sq[:, None] * G, np.sqrt(r) * np.eye(m.n_p)])
        rhs = np.concatenate([sq * (Tc - m.Psi_c @ x - G @ other), np.zeros(m.n_p)])
        best = np.linalg.lstsq(M, rhs, rcond=None)[0]
        np.testing.assert_allclose(own, best, rtol=1e-6, atol=1e-6 * max(1.0, float(np.abs(best).max())))
    v1, v2 = common_costs(m, x, T1, T2, U1, U2)
    for _ in range(10):  # and no unilateral deviation lowers a player's cost
        d = rng.normal(0, 0.5, m.n_p)
        assert common_costs(m, x, T1, T2, U1 + d, U2)[0] > v1
        assert common_costs(m, x, T1, T2, U1, U2 + d)[1] > v2


def test_decentralised_driver_is_optimal_for_own_cost_given_the_feedback_plan() -> None:
    rng = np.random.default_rng(9)
    m = _matrices(TaskKind.DRIVE_CYCLE, 1.0, DriverWeights(q1s=300.0))
    x, T1, T2 = _random_problem(TaskKind.DRIVE_CYCLE, rng)
    U1, U2 = plan_maps(m, Framework.DECENTRALISED).plans(x, T1, T2)
    v = driver_own_cost(m, x, T1, U1, U2)
    for _ in range(10):
        assert driver_own_cost(m, x, T1, U1 + rng.normal(0, 0.5, m.n_p), U2) > v


def test_rho1_zero_ignores_the_drivers_own_target() -> None:
    rng = np.random.default_rng(10)
    x, T1, T2 = _random_problem(TaskKind.DRIVE_CYCLE, rng)
    plans = [
        plan_maps(_matrices(TaskKind.DRIVE_CYCLE, 0.0, DriverWeights(q1s=q)), Framework.ONE_SIDED).plans(x, T1, T2)[0]
        for q in (100.0, 700.0)
    ]
    np.testing.assert_allclose(plans[0], plans[1], rtol=1e-7, atol=1e-7)


def test_feedback_lowers_peak_pedal_with_a_fuel_saving_setting(cycle_10hz: DriveCycle) -> None:
    sc = drive_cycle_scenario(cycle_10hz.speed_mps, DT)
    w = DriverWeights(q1s=300.0)
    none = simulate_assisted(sc, w, Framework.NONE)
    fb = simulate_assisted(sc, w, Framework.DECENTRALISED, feedback=FeedbackWeights(q2s=0.0, q2phi=1e5))
    assert fb.metrics.peak_pedal_rad < 0.95 * none.metrics.peak_pedal_rad
    assert np.all(np.abs(fb.feedback_force_n) <= FeedbackWeights().f2_limit_n)


def test_invalid_rho1_is_rejected() -> None:
    with pytest.raises(DriverModelError, match="rho1"):
        _matrices(TaskKind.DRIVE_CYCLE, 1.5, DriverWeights(q1s=1.0))
    with pytest.raises(DriverModelError, match="rho1"):
        plan_maps(_matrices(TaskKind.DRIVE_CYCLE, 1.0, DriverWeights(q1s=1.0)), Framework.COOPERATIVE)
    with pytest.raises(DriverModelError, match="q2phi"):
        FeedbackWeights(q2phi=-1.0)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("planted", "rho1"), [(Framework.ONE_SIDED, 0.6), (Framework.ONE_SIDED, 0.3), (Framework.DECENTRALISED, 1.0)]
)
def test_assisted_sessions_identify_framework_and_rho1(cycle_10hz: DriveCycle, planted: Framework, rho1: float) -> None:
    rng = np.random.default_rng(int(rho1 * 10))
    opts = SimulationOptions(hold_s=0.2, noise=SensorimotorNoise(additive_n=0.5, relative=0.03))
    sc = drive_cycle_scenario(cycle_10hz.speed_mps, DT)
    r = simulate_assisted(sc, DriverWeights(q1s=300.0), planted, rho1, options=opts, rng=rng)
    s = session_from_result(r, measurement_noise=(0.001, 0.01), rng=rng)
    best, fits = identify_framework(s, margin=0.05)
    assert best is planted
    if planted is Framework.ONE_SIDED:
        assert abs(fits[Framework.ONE_SIDED].rho1 - rho1) <= 0.15


def test_car_following_one_sided_rho1_recovered_from_model_session(cycle_10hz: DriveCycle) -> None:
    sc = car_following_scenario(cycle_10hz.speed_mps, DT, 5.0)
    r = simulate_assisted(sc, DriverWeights(q1d=300.0), Framework.ONE_SIDED, 0.4, options=SimulationOptions(headway=HW))
    fit = fit_assisted(session_from_result(r), Framework.ONE_SIDED, headway=HW)
    assert abs(fit.rho1 - 0.4) <= 0.15
    assert fit.gamma < 0.01


def test_assisted_trade_off_sweep_zero_weight_leaves_the_work_to_the_pedal(cycle_10hz: DriveCycle) -> None:
    from pipelines.drivermodel.aap import assisted_sweep

    sc = drive_cycle_scenario(cycle_10hz.speed_mps, DT)
    res = assisted_sweep(sc, "q1s", [0.0, 100.0, 1000.0], Framework.DECENTRALISED)
    assert res["rms_pedal_force_n"][0] == 0.0 and res["rms_feedback_force_n"][0] > 0.0
    assert res["rms_pedal_force_n"][2] > res["rms_pedal_force_n"][1]
