"""Tests of the fuel-rate maps (thesis §2.2.7, eq 2.5, Table 2-4) and the power-based model."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pipelines import columns as cols
from pipelines.fleet.fuel_map import (
    FUEL_TERMS,
    POWER_SCALE_W,
    POWER_TERMS,
    TABLE_2_4,
    FuelMap,
    PowerFuelMap,
    fit_fuel_map,
    fit_power_fuel_map,
    thesis_fuel_map,
)
from pipelines.fleet.map_synthetic import WillansFuel, synthetic_map_trips
from pipelines.fleet.selection import InsufficientData
from pipelines.fleet.traction_map import coefficients_from_table, polynomial_surface
from pipelines.truck import DAF_CF85

TRUE_F = coefficients_from_table(TABLE_2_4, FUEL_TERMS)


def relative_rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))


@pytest.fixture(scope="module")
def thesis_frames() -> list[pd.DataFrame]:
    """Samples drawn from Table 2-4 with the thesis lag (5.0 Hz) and 20 % noise, in the mass band."""
    return synthetic_map_trips(
        np.random.default_rng(20170321), n_trips=8, duration_s=1800.0, fuel_lag_hz=5.0, noise_frac=0.2, mass_kg=41900.0
    )


@pytest.fixture(scope="module")
def fitted(thesis_frames: list[pd.DataFrame]) -> FuelMap:
    return fit_fuel_map(thesis_frames)


def test_table_2_4_is_the_thesis_table() -> None:
    # p00 … p12 as printed in the thesis (Table 2-4), in eq 2.5's term order
    assert TRUE_F == (-1.15, 1.97, 0.052, -0.175, 0.015, 0.0013, 0.0049, -0.00095, 0.00017)
    assert FUEL_TERMS[6:] == ((3, 0), (2, 1), (1, 2))


def test_recovers_table_2_4_lag_and_surfaces(fitted: FuelMap) -> None:
    """Issue acceptance: lag within 10 %, surface within 5 % RMS, from 20 % bin noise."""
    assert fitted.lag_hz == pytest.approx(5.0, rel=0.10)
    V, P = np.meshgrid(np.linspace(2, 30, 60), np.linspace(0, 100, 60), indexing="ij")
    truth = np.maximum(polynomial_surface(TRUE_F, FUEL_TERMS, V, P), 0.0)
    assert relative_rms(fitted.predict(V, P), truth) < 0.05
    assert relative_rms(fitted.predict_steady(V, P), truth) < 0.05
    assert 0 < fitted.r2 < 1 and 0 < fitted.r2_steady < 1
    assert fitted.n_steady_samples < fitted.n_samples  # the steady-state criterion removed pedal movement
    assert fitted.selection.n_not_steady == 0 and fitted.mass_band_kg == (41800.0, 42000.0)


def test_lag_is_not_fitted_on_the_steady_surface(thesis_frames: list[pd.DataFrame]) -> None:
    m = fit_fuel_map(thesis_frames[:4], lag=None)
    assert m.lag_hz is None and m.steady_coefficients is not None


def test_no_samples_in_the_mass_band_is_insufficient(thesis_frames: list[pd.DataFrame]) -> None:
    heavy = [f.assign(**{cols.MASS_KG: 44000.0}) for f in thesis_frames[:2]]
    with pytest.raises(InsufficientData, match="mass band 41800–42000 kg") as e:
        fit_fuel_map(heavy)
    assert "steady-state" in e.value.missing
    assert e.value.report.n_outside_mass_band == sum(len(f) for f in heavy)
    m = fit_fuel_map(heavy, mass_band_kg=(43000.0, 45000.0), lag=5.0)
    assert m.mass_band_kg == (43000.0, 45000.0)


def test_predict_floors_at_zero() -> None:
    m = thesis_fuel_map()
    assert float(m.predict(0.0, 0.0)) == 0.0  # p00 = −1.15 L/h
    assert float(m.predict_steady(0.0, 0.0)) == 0.0
    assert float(m.predict(25.0, 100.0)) == pytest.approx(float(polynomial_surface(TRUE_F, FUEL_TERMS, 25, 100)))


def test_fuel_map_dict_round_trip_through_json(fitted: FuelMap) -> None:
    d = json.loads(json.dumps(fitted.to_dict(), allow_nan=False))
    back = FuelMap.from_dict(d)
    assert back.coefficients == fitted.coefficients and back.steady_coefficients == fitted.steady_coefficients
    assert back.lag_hz == fitted.lag_hz and back.r2_steady == fitted.r2_steady
    assert back.mass_band_kg == fitted.mass_band_kg and back.n_steady_samples == fitted.n_steady_samples
    np.testing.assert_array_equal(back.steady_bins.count, fitted.steady_bins.count)


def test_power_map_recovers_a_willans_engine() -> None:
    """Round trip: fuel = idle + a ω + P/(η_d η_e E) → q00, q10, q01 exactly, other terms 0."""
    w = WillansFuel()
    frames = synthetic_map_trips(
        np.random.default_rng(5), n_trips=2, duration_s=900.0, noise_frac=0.0, fuel_truth="willans"
    )
    pm = fit_power_fuel_map(frames)
    expect = dict.fromkeys(POWER_TERMS, 0.0)
    expect[(0, 0)] = w.idle_lph
    expect[(1, 0)] = w.per_radps_lph
    expect[(0, 1)] = (
        POWER_SCALE_W * 3600 / (DAF_CF85.drivetrain_efficiency * w.engine_efficiency * w.fuel_energy_j_per_l)
    )
    np.testing.assert_allclose(pm.coefficients, [expect[t] for t in POWER_TERMS], rtol=1e-6, atol=1e-9)
    assert pm.r2 == pytest.approx(1.0)
    back = PowerFuelMap.from_dict(json.loads(json.dumps(pm.to_dict(), allow_nan=False)))
    assert back.coefficients == pm.coefficients and back.selection == pm.selection
    assert float(pm.predict(100.0, -5e4)) == pytest.approx(w.idle_lph + 100 * w.per_radps_lph)


def test_power_map_needs_samples() -> None:
    frames = synthetic_map_trips(np.random.default_rng(6), n_trips=1, duration_s=30.0)
    with pytest.raises(InsufficientData, match="power fuel map"):
        fit_power_fuel_map(frames)


def test_power_map_trip_bootstrap() -> None:
    """Trip-bootstrap replicates: exact data give replicates equal to the fit; noisy data spread around it."""
    exact = synthetic_map_trips(
        np.random.default_rng(5), n_trips=3, duration_s=600.0, noise_frac=0.0, fuel_truth="willans"
    )
    pm = fit_power_fuel_map(exact, bootstrap=20, rng=np.random.default_rng(0))
    assert pm.coefficient_draws is not None and len(pm.coefficient_draws) == 20
    np.testing.assert_allclose(
        np.asarray(pm.coefficient_draws), np.tile(pm.coefficients, (20, 1)), rtol=1e-6, atol=1e-9
    )
    noisy = synthetic_map_trips(
        np.random.default_rng(7), n_trips=4, duration_s=600.0, noise_frac=0.1, fuel_truth="willans"
    )
    pn = fit_power_fuel_map(noisy, bootstrap=50, rng=np.random.default_rng(1))
    d = np.asarray(pn.coefficient_draws)
    assert np.all(np.std(d, axis=0) > 0)
    back = PowerFuelMap.from_dict(json.loads(json.dumps(pn.to_dict(), allow_nan=False)))
    assert back.coefficient_draws == pn.coefficient_draws
    assert fit_power_fuel_map(noisy).coefficient_draws is None  # off by default
