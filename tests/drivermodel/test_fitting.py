"""Fitting (§3.5): Γ normalisation, identifiability from synthetic sessions with planted weights."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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

#: Human-like sensorimotor noise, calibrated on the thesis's drivers: with it, a synthetic drive-cycle session at
#: the drivers' mean fitted weight (q1s = 380, Table 3-4) leaves the model the residual the thesis's drivers left
#: it, Γ_DC = 0.0134 (Table 3-4) — the drive cycle's target is known exactly, so its Γ is the cleanest measure of
#: what a deterministic model cannot reproduce (noise plus model error, so this is an upper bound on the noise).
#: Checked by test_human_noise_leaves_the_thesis_drivers_residual.
HUMAN_NOISE = SensorimotorNoise(additive_n=0.65, relative=0.065)
#: A stress level: 1 N + 10 %, which leaves 2.2x the thesis's drivers' residual (Γ_DC ≈ 0.030).
NOISY = SensorimotorNoise(additive_n=1.0, relative=0.1)
HUMAN = SimulationOptions(hold_s=0.3, noise=HUMAN_NOISE)


def _dc_session(
    cycle: DriveCycle, dt: float, q1s: float, rng: np.random.Generator | None, options: SimulationOptions = HUMAN
) -> Session:
    r = simulate_drive_cycle(cycle.speed_mps, dt, DriverWeights(q1s=q1s), options=options, rng=rng)
    return session_from_result(r, measurement_noise=(0.002, 0.02) if rng else (0, 0), rng=rng)


def test_gamma_is_one_for_all_zero_weights(cycle_10hz: DriveCycle) -> None:
    s = _dc_session(cycle_10hz, 0.1, 300.0, np.random.default_rng(0))
    assert fitting_problem(s)(DriverWeights()).gamma == pytest.approx(1.0, rel=1e-12)
    r = simulate_car_following(cycle_10hz.speed_mps, 0.1, DriverWeights(q1d=300.0))
    cf = session_from_result(r)
    assert fitting_problem(cf, headway=Headway())(DriverWeights()).gamma == pytest.approx(1.0, rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("q1s", [100.0, 300.0, 750.0])
def test_drive_cycle_fit_recovers_planted_weight_from_human_like_sessions(
    cycle_50hz: DriveCycle, q1s: float, seed: int
) -> None:
    """Issue-8 identifiability, drive cycle at 50 Hz: default (prediction-error) fit within 1.5x, Γ_DC < 0.05."""
    s = _dc_session(cycle_50hz, 0.02, q1s, np.random.default_rng(100 * seed + int(q1s)))
    fit = fit_driver(s)
    assert fit.method == "prediction-error" and fit.status.converged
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
def test_car_following_fit_of_an_intermittent_driver_needs_their_interval(cycle_10hz: DriveCycle, q1d: float) -> None:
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
    continuous = fit_driver(s, headway=hw, method="output-error")
    assert continuous.weights.q1d > 1.5 * q1d
    fit = fit_driver(s, headway=hw, hold_s="auto", method="output-error")
    assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5
    assert fit.gamma.gamma < 0.05


def _cf_session(cycle: DriveCycle, dt: float, q1d: float, seed: int, noise: SensorimotorNoise = NOISY) -> Session:
    """A car-following session of the model itself: 0.3 s hold, force noise (default the stress level), sensor noise."""
    rng = np.random.default_rng(seed)
    opts = SimulationOptions(hold_s=HUMAN.hold_s, noise=noise, headway=Headway(2.0, 5.0))
    r = simulate_car_following(cycle.speed_mps, dt, DriverWeights(q1d=q1d), options=opts, rng=rng)
    return session_from_result(r, measurement_noise=(0.002, 0.02), rng=rng)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("q1d", [25.0, 300.0, 2200.0])
def test_car_following_fit_recovers_planted_weight_from_noisy_sessions(
    cycle_10hz: DriveCycle, q1d: float, seed: int
) -> None:
    """Issue-8 identifiability, car following at the stress noise level (NOISY, over twice the thesis's drivers'
    residual): the default (prediction-error) fit still recovers q1d within 1.5x.

    The output-error fit (minimising Γ_CF itself) gave 0.2-0.3x here: Γ_CF is nearly flat in q1d. The fit
    reaches the Γ_CF of the planted weights (the noise floor), which it cannot beat: see
    test_car_following_gamma_on_human_like_sessions for that floor.
    """
    hw = Headway(2.0, 5.0)
    s = _cf_session(cycle_10hz, 0.1, q1d, 100 * seed + int(q1d))
    fit = fit_driver(s, headway=hw)
    assert fit.method == "prediction-error" and fit.status.converged
    assert fit.hold_s == pytest.approx(0.3, abs=1e-9)
    assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5
    floor = fitting_problem(s, options=SimulationOptions(hold_s=0.3), headway=hw)(DriverWeights(q1d=q1d)).gamma
    assert fit.gamma.gamma <= floor + 0.002
    grid, curve = fit.curve  # the Γ_CF sensitivity curve (Fig 3-42) over log10 q1d: near no-action at 1e-3, ...
    assert grid.shape == curve.shape == (13,) and curve[0] > 0.5
    assert np.min(curve) > fit.gamma.gamma - 0.005  # ... and flat near the fit: Γ_CF is not much lower anywhere


def test_human_noise_leaves_the_thesis_drivers_residual(cycle_50hz: DriveCycle) -> None:
    """The calibration of HUMAN_NOISE: Γ_DC of the planted weight q1s = 380 on five synthetic 50 Hz drive-cycle
    sessions averages the thesis's drivers' 0.0134 (Table 3-4) within 15 %; the stress level leaves over twice it."""

    def floor(noise: SensorimotorNoise, seed: int) -> float:
        rng = np.random.default_rng(seed)
        r = simulate_drive_cycle(
            cycle_50hz.speed_mps,
            0.02,
            DriverWeights(q1s=380.0),
            options=SimulationOptions(hold_s=0.3, noise=noise),
            rng=rng,
        )
        sess = session_from_result(r, measurement_noise=(0.002, 0.02), rng=rng)
        return fitting_problem(sess, options=SimulationOptions(hold_s=0.3))(DriverWeights(q1s=380.0)).gamma

    human = float(np.mean([floor(HUMAN_NOISE, k) for k in range(5)]))
    assert human == pytest.approx(0.0134, rel=0.15)
    assert float(np.mean([floor(NOISY, k) for k in range(5)])) > 2 * human


@pytest.mark.parametrize("q1d", [25.0, 300.0, 2200.0])
def test_car_following_gamma_on_human_like_sessions(cycle_10hz: DriveCycle, q1d: float) -> None:
    """Issue-8 acceptance on human-like car-following sessions (HUMAN_NOISE, 0.3 s hold, sensor noise), 3 seeds:
    q1d within 1.5x and Γ_CF (eq 3.47, as the thesis computes it) < 0.05.

    Measured at the stress level (1 N + 10 %) over 10 seeds, Γ_CF at the *planted* weights is 0.028-0.036
    (q1d = 25), 0.034-0.046 (300), 0.052-0.073 (2200): almost all of it the pedal term ½ Σ(φ_meas − φ_model)² /
    Σφ_meas², the pedal motion the noise and the closed loop's reaction to it caused, which no deterministic
    run reproduces. So Γ < 0.05 needs noise no larger than the thesis's drivers'; the weights are recovered at
    the stress level too (test_car_following_fit_recovers_planted_weight_from_noisy_sessions).
    """
    hw = Headway(2.0, 5.0)
    for seed in range(3):
        fit = fit_driver(_cf_session(cycle_10hz, 0.1, q1d, 100 * seed + int(q1d), HUMAN_NOISE), headway=hw)
        assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5
        assert fit.gamma.gamma < 0.05


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("q1s", [100.0, 300.0, 750.0])
def test_drive_cycle_fit_on_noisy_sessions(cycle_10hz: DriveCycle, q1s: float, seed: int) -> None:
    """The drive cycle at the stress level NOISY (10 Hz): q1s within 1.5x and Γ_DC < 0.05 still."""
    opts = SimulationOptions(hold_s=0.3, noise=NOISY)
    fit = fit_driver(_dc_session(cycle_10hz, 0.1, q1s, np.random.default_rng(10 * seed + int(q1s)), opts))
    assert q1s / 1.5 <= fit.weights.q1s <= q1s * 1.5
    assert fit.gamma.gamma < 0.05


def test_position_aided_observer_removes_the_speed_sensor_bias(cycle_10hz: DriveCycle) -> None:
    """Errors in variables: with no force noise, the speed channel's 0.02 m/s noise alone pulled the fit at
    q1d = 2200 to 0.6x through the speed observer; the recorded position corrects the speed instead (default)."""
    from pipelines.drivermodel import fitting

    hw = Headway(2.0, 5.0)
    rng = np.random.default_rng(5)
    r = simulate_car_following(
        cycle_10hz.speed_mps, 0.1, DriverWeights(q1d=2200.0), options=SimulationOptions(hold_s=0.3, headway=hw), rng=rng
    )
    s = session_from_result(r, measurement_noise=(0.002, 0.02), rng=rng)
    assert fit_driver(s, headway=hw).weights.q1d == pytest.approx(2200.0, rel=0.05)
    x_pos = fitting.reconstruct_states(s, VehiclePedalModel())
    x_spd = fitting.reconstruct_states(s, VehiclePedalModel(), position_observer_s=None)
    err_pos = np.sqrt(np.mean((x_pos[10:, 2] - r.speed_mps[10:]) ** 2))
    err_spd = np.sqrt(np.mean((x_spd[10:, 2] - r.speed_mps[10:]) ** 2))
    assert err_pos < 0.2 * err_spd


@pytest.mark.slow
@pytest.mark.parametrize("q1d", [25.0, 300.0, 2200.0])
def test_car_following_fit_at_the_simulator_rate(cycle_50hz: DriveCycle, q1d: float) -> None:
    """The same identifiability at the simulator's 50 Hz (hold 15 samples, update phase from the force trace)."""
    fit = fit_driver(_cf_session(cycle_50hz, 0.02, q1d, int(q1d)), headway=Headway(2.0, 5.0))
    assert fit.hold_s == pytest.approx(0.3, abs=1e-9)
    assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5


def test_output_error_fit_is_biased_on_the_same_sessions(cycle_10hz: DriveCycle) -> None:
    """Why the default changed: the thesis's output-error fit with the driver's interval is ~0.2x at q1d = 2200."""
    fit = fit_driver(
        _cf_session(cycle_10hz, 0.1, 2200.0, 2200), headway=Headway(2.0, 5.0), hold_s="auto", method="output-error"
    )
    assert fit.method == "output-error"
    assert fit.weights.q1d < 2200.0 / 1.5


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    log10_q=st.floats(np.log10(25.0), np.log10(2200.0)),
    hold_steps=st.sampled_from([1, 2, 3, 5]),
    skip=st.integers(0, 4),
    car_following=st.booleans(),
)
def test_prediction_error_fit_is_exact_on_noise_free_sessions(
    cycle_10hz: DriveCycle, log10_q: float, hold_steps: int, skip: int, car_following: bool
) -> None:
    """Round trip: on a noise-free session of the model, at any hold and update phase, the prediction error is 0
    at the planted weight and the fit returns it (the recorded state and preview are the model's own)."""
    from pipelines.drivermodel.fitting import prediction_error_problem

    q = float(10.0**log10_q)
    hw = Headway(2.0, 5.0)
    opts = SimulationOptions(hold_s=0.1 * hold_steps if hold_steps > 1 else 0.0, headway=hw)
    if car_following:
        r = simulate_car_following(cycle_10hz.speed_mps, 0.1, DriverWeights(q1d=q), options=opts)
    else:
        r = simulate_drive_cycle(cycle_10hz.speed_mps, 0.1, DriverWeights(q1s=q), options=opts)
    full = session_from_result(r)
    cut = slice(skip, None)  # a recording that starts mid-hold: the update phase is not the first sample's
    s = Session(
        full.t_s[cut] - full.t_s[skip],
        full.pedal_rad[cut],
        full.pedal_force_n[cut],
        full.feedback_force_n[cut],
        full.speed_mps[cut],
        full.position_m[cut],
        None if full.target_speed_mps is None else full.target_speed_mps[cut],
        None if full.lead_position_m is None else full.lead_position_m[cut],
    )
    fit = fit_driver(s, headway=hw if car_following else None)
    name = "q1d" if car_following else "q1s"
    assert fit.method == "prediction-error"
    assert fit.hold_s == pytest.approx(opts.hold_s, abs=1e-9)
    pe = prediction_error_problem(s, options=replace(opts, hold_s=fit.hold_s), headway=hw)
    assert pe(DriverWeights(**{name: q})) < 1e-12
    assert getattr(fit.weights, name) == pytest.approx(q, rel=1e-3)


@pytest.mark.parametrize("q1d", [25.0, 2200.0])
def test_pooled_prediction_error_fit_of_three_runs(cycle_10hz: DriveCycle, q1d: float) -> None:
    """fit_driver_sessions: one driver's three noisy runs pooled (§3.5 fits over three runs)."""
    from pipelines.drivermodel.fitting import fit_driver_sessions

    runs = [_cf_session(cycle_10hz, 0.1, q1d, 10 + k) for k in range(3)]
    fit = fit_driver_sessions(runs, headway=Headway(2.0, 5.0))
    assert fit.method == "prediction-error" and fit.hold_s == pytest.approx(0.3, abs=1e-9)
    assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5
    assert fit.prediction_error is not None and 0 < fit.prediction_error < 0.1


def test_fit_method_is_validated_and_needs_a_force_for_prediction_error(cycle_10hz: DriveCycle) -> None:
    s = _dc_session(cycle_10hz, 0.1, 300.0, None, SimulationOptions())
    with pytest.raises(DriverModelError, match="method"):
        fit_driver(s, method="closed-loop")
    r = simulate_drive_cycle(cycle_10hz.speed_mps, 0.1, DriverWeights(q1s=300.0))
    on_road = Session(
        r.t_s, r.pedal_rad, np.zeros_like(r.t_s), np.zeros_like(r.t_s), r.speed_mps, r.position_m, r.target_speed_mps
    )
    with pytest.raises(DriverModelError, match="pedal_force_n"):
        fit_driver(on_road, method="prediction-error")
    assert fit_driver(on_road).method == "output-error"  # auto: no recorded force, the thesis's fit


def test_fit_rejects_a_bad_hold(cycle_10hz: DriveCycle) -> None:
    s = _dc_session(cycle_10hz, 0.1, 300.0, None, SimulationOptions())
    for bad in ("sometimes", -1.0, 9.0, True):
        with pytest.raises(DriverModelError, match="hold_s"):
            fit_driver(s, hold_s=bad)
