"""Fitting (§3.5): Γ normalisation, identifiability from synthetic sessions with planted weights."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.drivermodel.cycles import DriveCycle
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.fitting import (
    compare_weight_sets,
    fit_chart_png,
    fit_driver,
    fit_on_road,
    fitting_problem,
)
from pipelines.drivermodel.sessions import Session, session_from_result
from pipelines.drivermodel.tasks import (
    DriverWeights,
    Headway,
    SensorimotorNoise,
    SimulationOptions,
    drive_cycle_scenario,
    simulate,
    simulate_car_following,
    simulate_drive_cycle,
)
from pipelines.drivermodel.vehicle import VehicleParams, VehiclePedalModel
from pipelines.truck import DAF_CF85

HUMAN = SimulationOptions(hold_s=0.3, noise=SensorimotorNoise(additive_n=1.0, relative=0.1))


def _dc_session(cycle: DriveCycle, dt: float, q1s: float, rng: np.random.Generator | None,
                options: SimulationOptions = HUMAN) -> Session:
    r = simulate_drive_cycle(cycle.speed_mps, dt, DriverWeights(q1s=q1s), options=options, rng=rng)
    return session_from_result(r, measurement_noise=(0.002, 0.02) if rng else (0, 0), rng=rng)


def test_gamma_is_one_for_all_zero_weights(cycle_10hz: DriveCycle) -> None:
    s = _dc_session(cycle_10hz, 0.1, 300.0, np.random.default_rng(0))
    assert fitting_problem(s)(DriverWeights()).gamma == pytest.approx(1.0, rel=1e-12)
    r = simulate_car_following(cycle_10hz.speed_mps, 0.1, DriverWeights(q1d=300.0))
    cf = session_from_result(r)
    assert fitting_problem(cf, headway=Headway())(DriverWeights()).gamma == pytest.approx(1.0, rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("q1s", [100.0, 300.0, 750.0])
def test_drive_cycle_fit_recovers_planted_weight_from_human_like_sessions(cycle_50hz: DriveCycle, q1s: float) -> None:
    s = _dc_session(cycle_50hz, 0.02, q1s, np.random.default_rng(int(q1s)))
    fit = fit_driver(s)
    assert fit.status.converged
    assert q1s / 1.5 <= fit.weights.q1s <= q1s * 1.5
    assert fit.gamma.gamma < 0.05
    assert fit.curve[1][0] == pytest.approx(1.0, abs=0.01)  # the sensitivity curve starts at the no-action fit


@pytest.mark.parametrize("q1d", [25.0, 300.0, 2200.0])
def test_car_following_fit_recovers_planted_weight_from_model_sessions(cycle_10hz: DriveCycle, q1d: float) -> None:
    opts = SimulationOptions(headway=Headway(2.0, 5.0))
    r = simulate_car_following(cycle_10hz.speed_mps, 0.1, DriverWeights(q1d=q1d), options=opts)
    fit = fit_driver(session_from_result(r), headway=Headway(2.0, 5.0))
    assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5
    assert fit.gamma.gamma < 0.05


def test_weight_combinations_and_status_are_reported(cycle_10hz: DriveCycle) -> None:
    s = _dc_session(cycle_10hz, 0.1, 300.0, None, SimulationOptions())
    one, two = compare_weight_sets(s, [("q1s",), ("q1s", "q1phi")])
    assert one.fitted == ("q1s",) and two.fitted == ("q1s", "q1phi")
    assert one.gamma.gamma < 1e-3 and two.gamma.gamma < 1e-3
    assert isinstance(one.status.message, str) and one.status.n_evaluations > 0
    assert fit_chart_png(s, one)[:4] == b"\x89PNG"


def test_fit_rejects_a_driver_who_never_presses(cycle_10hz: DriveCycle) -> None:
    s = _dc_session(cycle_10hz, 0.1, 0.0, None, SimulationOptions())
    with pytest.raises(DriverModelError, match="nothing to fit"):
        fit_driver(s)
    with pytest.raises(DriverModelError, match="q1d"):
        fit_driver(_dc_session(cycle_10hz, 0.1, 300.0, None, SimulationOptions()), weights=("q1d",))


def test_on_road_fit_reproduces_the_pedal_and_ranks_drivers(cycle_10hz: DriveCycle) -> None:
    model = VehiclePedalModel(vehicle=VehicleParams.from_truck(DAF_CF85, gear_index=6))
    sc = drive_cycle_scenario(cycle_10hz.speed_mps, 0.1)
    fitted = []
    for q1s in (50.0, 200.0, 800.0):  # drivers who track their intended speed ever more tightly
        r = simulate(sc, DriverWeights(q1s=q1s), model)
        pedal_pct = 100 * r.pedal_rad / model.pedal.max_travel_rad  # what the FMS port reports
        fit = fit_on_road(r.t_s, r.speed_mps, pedal_pct, model)
        assert fit.gamma.gamma < 0.01
        fitted.append(fit.weights.q1s)
    assert fitted[0] < fitted[1] < fitted[2]


def test_tradeoff_chart_and_car_following_sweep(cycle_10hz: DriveCycle) -> None:
    from pipelines.drivermodel.fitting import sweep, tradeoff_chart_png
    from pipelines.drivermodel.tasks import car_following_scenario

    sc = car_following_scenario(cycle_10hz.speed_mps, 0.1, 5.0)
    res = sweep(sc, "q1d", [0.0, 25.0, 300.0], options=SimulationOptions(headway=Headway(2.0, 5.0)))
    assert res.rms_pedal_force_n[0] == 0.0 and res.distance_m[0] == 0.0
    assert res.rms_distance_error_m[2] < res.rms_distance_error_m[0]
    assert tradeoff_chart_png(res, distance=True)[:4] == b"\x89PNG"


@pytest.mark.parametrize("hold_s", [0.0, 0.2, 0.3, 0.5, 0.8])
def test_hold_interval_is_recovered_from_the_force_trace(cycle_10hz: DriveCycle, hold_s: float) -> None:
    """Round trip: a session simulated with a planted intermittency interval gives that interval back."""
    from pipelines.drivermodel.fitting import estimate_hold_s

    opts = SimulationOptions(hold_s=hold_s, noise=SensorimotorNoise(relative=0.1), headway=Headway(2.0, 5.0))
    rng = np.random.default_rng(7)
    r = simulate_car_following(cycle_10hz.speed_mps, 0.1, DriverWeights(q1d=300.0), options=opts, rng=rng)
    assert estimate_hold_s(session_from_result(r)) == pytest.approx(hold_s, abs=1e-9)


@pytest.mark.parametrize("q1d", [25.0, 300.0, 2200.0])
def test_car_following_fit_of_an_intermittent_driver_needs_their_interval(cycle_10hz: DriveCycle,
                                                                          q1d: float) -> None:
    """Cause of the issue-8 car-following identifiability failure: intermittency, not noise clipping.

    A continuous model fitted to a driver who holds the force 0.3 s overestimates q1d several-fold (the hold
    acts like a lag the fit compensates with gain); fitted with the interval estimated from the session the
    planted weight is recovered within the acceptance factor 1.5 and Γ < 0.05.
    """
    hw = Headway(2.0, 5.0)
    opts = SimulationOptions(hold_s=0.3, headway=hw)
    rng = np.random.default_rng(int(q1d))
    r = simulate_car_following(cycle_10hz.speed_mps, 0.1, DriverWeights(q1d=q1d), options=opts, rng=rng)
    s = session_from_result(r, measurement_noise=(0.002, 0.02), rng=rng)
    continuous = fit_driver(s, headway=hw)
    assert continuous.weights.q1d > 1.5 * q1d
    fit = fit_driver(s, headway=hw, hold_s="auto")
    assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5
    assert fit.gamma.gamma < 0.05


@pytest.mark.xfail(strict=True, reason="open (issue 8): with 1 N additive + 10 % force noise on a 0.3 s hold the "
                   "fit is 0.3x at q1d = 25 and 2200 even with the interval known. Cause: weak identifiability, "
                   "Γ_CF changes <= 0.003 over q1d/3..3 q1d while the noise floor is 0.03-0.06 with +-0.0005 "
                   "random variation; refuted: clipping the noisy force at zero (mean force bias -0.003 N)")
@pytest.mark.parametrize("q1d", [25.0, 2200.0])
def test_car_following_fit_recovers_planted_weight_from_human_like_sessions(cycle_10hz: DriveCycle,
                                                                            q1d: float) -> None:
    hw = Headway(2.0, 5.0)
    rng = np.random.default_rng(int(q1d))
    r = simulate_car_following(cycle_10hz.speed_mps, 0.1, DriverWeights(q1d=q1d),
                               options=SimulationOptions(hold_s=HUMAN.hold_s, noise=HUMAN.noise, headway=hw), rng=rng)
    fit = fit_driver(session_from_result(r, measurement_noise=(0.002, 0.02), rng=rng), headway=hw, hold_s="auto")
    assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5


def test_fit_rejects_a_bad_hold(cycle_10hz: DriveCycle) -> None:
    s = _dc_session(cycle_10hz, 0.1, 300.0, None, SimulationOptions())
    for bad in ("sometimes", -1.0, 9.0, True):
        with pytest.raises(DriverModelError, match="hold_s"):
            fit_driver(s, hold_s=bad)
