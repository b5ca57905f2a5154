"""Closed-loop behaviour of the driver model on the two tasks (§3.3, §3.5 trade-off behaviour)."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.drivermodel.cycles import DriveCycle
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.fitting import critical_weight, sweep
from pipelines.drivermodel.tasks import (
    DriverWeights,
    Headway,
    SensorimotorNoise,
    SimulationOptions,
    car_following_scenario,
    drive_cycle_scenario,
    mean_time_headway,
    simulate,
    simulate_car_following,
    simulate_drive_cycle,
)


def test_zero_output_weights_keep_the_vehicle_still(cycle_50hz: DriveCycle) -> None:
    r = simulate_drive_cycle(cycle_50hz.speed_mps, 0.02, DriverWeights())
    assert cycle_50hz.speed_mps[0] == 0.0
    assert np.all(r.speed_mps == 0.0) and np.all(r.position_m == 0.0) and np.all(r.driver_force_n == 0.0)
    rms_cycle = float(np.sqrt(np.mean(cycle_50hz.speed_mps**2)))
    assert r.metrics.rms_speed_error_mps == pytest.approx(rms_cycle, rel=1e-12)


def test_critical_speed_weight_is_of_order_one(cycle_10hz: DriveCycle) -> None:
    sc = drive_cycle_scenario(cycle_10hz.speed_mps, 0.1)
    qc = critical_weight(sc, "q1s")
    assert 0.2 < qc < 5.0  # thesis ≈ 1.2
    below = simulate(sc, DriverWeights(q1s=0.8 * qc)).metrics
    above = simulate(sc, DriverWeights(q1s=1.5 * qc)).metrics
    assert below.distance_m <= 1.0 < above.distance_m


def test_trade_off_is_monotone_past_the_critical_weight(cycle_50hz: DriveCycle) -> None:
    sc = drive_cycle_scenario(cycle_50hz.speed_mps, 0.02)
    values = np.logspace(np.log10(2.0), 4, 8)
    res = sweep(sc, "q1s", values)
    assert np.all(np.diff(res.rms_speed_error_mps) < 0)
    assert np.all(np.diff(res.rms_pedal_force_n) > 0)
    stopped = simulate(sc, DriverWeights()).metrics.rms_speed_error_mps
    assert res.rms_speed_error_mps[-1] < 0.05 * stopped  # falls steeply past the critical weight


def test_constraints_hold_in_closed_loop(cycle_10hz: DriveCycle) -> None:
    r = simulate_drive_cycle(cycle_10hz.speed_mps, 0.1, DriverWeights(q1s=5000.0))
    assert np.all(r.driver_force_n >= 0.0)
    assert np.all((r.pedal_rad >= 0.0) & (r.pedal_rad <= 0.36))
    assert np.all(r.speed_mps >= 0.0)


def test_intermittent_control_holds_the_force(cycle_10hz: DriveCycle) -> None:
    opts = SimulationOptions(hold_s=0.5)
    r = simulate_drive_cycle(cycle_10hz.speed_mps, 0.1, DriverWeights(q1s=300.0), options=opts)
    blocks = r.driver_force_n[: (r.driver_force_n.size // 5) * 5].reshape(-1, 5)
    assert np.all(blocks == blocks[:, :1])
    assert np.unique(blocks[:, 0]).size > 10


def test_noise_needs_an_explicit_generator_and_is_reproducible(cycle_10hz: DriveCycle) -> None:
    opts = SimulationOptions(noise=SensorimotorNoise(additive_n=1.0, relative=0.1))
    w = DriverWeights(q1s=300.0)
    with pytest.raises(DriverModelError, match="Generator"):
        simulate_drive_cycle(cycle_10hz.speed_mps, 0.1, w, options=opts)
    a = simulate_drive_cycle(cycle_10hz.speed_mps, 0.1, w, options=opts, rng=np.random.default_rng(7))
    b = simulate_drive_cycle(cycle_10hz.speed_mps, 0.1, w, options=opts, rng=np.random.default_rng(7))
    c = simulate_drive_cycle(cycle_10hz.speed_mps, 0.1, w)
    np.testing.assert_array_equal(a.driver_force_n, b.driver_force_n)
    assert not np.allclose(a.driver_force_n, c.driver_force_n)


def test_car_following_keeps_a_safe_gap_and_zero_weights_stay_still(cycle_10hz: DriveCycle) -> None:
    opts = SimulationOptions(headway=Headway(2.0, 5.0))
    r = simulate_car_following(cycle_10hz.speed_mps, 0.1, DriverWeights(q1d=300.0), options=opts)
    gap = r.lead_position_m - r.position_m
    assert np.all(gap > 0)
    assert r.metrics.mean_thw_s is not None and 1.5 < r.metrics.mean_thw_s < 3.5
    z = simulate_car_following(cycle_10hz.speed_mps, 0.1, DriverWeights(), options=opts)
    assert np.all(z.position_m == 0.0)
    assert r.metrics.rms_distance_error_m < 0.05 * z.metrics.rms_distance_error_m


def test_mean_time_headway_eq_3_45_on_a_constant_headway() -> None:
    t = np.linspace(0, 240, 2401)
    v = 5 + 10 * np.sin(t / 40) ** 2
    gap = 2.0 * v + 5.0
    sel = (t >= 60) & (t <= 240)
    assert mean_time_headway(t, gap, v) == pytest.approx(float(np.mean(2.0 + 5.0 / v[sel])))


def test_scenario_validation() -> None:
    with pytest.raises(DriverModelError, match="dt_s"):
        drive_cycle_scenario(np.ones(10), 0.0)
    with pytest.raises(DriverModelError, match="q1s"):
        DriverWeights(q1s=-1.0)
    with pytest.raises(DriverModelError, match="horizon_s"):
        simulate(
            car_following_scenario(np.ones(50), 0.1), DriverWeights(q1d=1.0), options=SimulationOptions(horizon_s=0.0)
        )
