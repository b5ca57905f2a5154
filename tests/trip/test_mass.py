"""Mass: eq 2.2 round trip, log-normal fit, mass-change detection, least squares/RLS and the joint ML fit."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.trip.mass import (
    detect_mass_change,
    fit_lognormal,
    fit_mass_joint,
    fit_mass_least_squares,
    full_load_power_w,
    full_power_mask,
    held_for,
    mass_eq22,
    mass_regression_terms,
    rls_mass_trace,
)
from pipelines.trip.traction import aero_force_n, traction_forces
from pipelines.truck import DAF_CF85, G_MPS2


def test_eq22_round_trip_at_full_power() -> None:
    rng = np.random.default_rng(0)
    m_true = 39100.0
    v = rng.uniform(8, 22, 100)
    th = rng.uniform(-0.02, 0.04, 100)
    p = full_load_power_w(rng.uniform(152, 177, 100), DAF_CF85)
    # the truck at rated power: η P / v = M a + ½ρC_dA v² + M g (θ + C_rr)  (eq 2.2 small-angle form)
    a = (0.92 * p / v - aero_force_n(v, DAF_CF85.cda_m2)) / m_true - G_MPS2 * (th + DAF_CF85.crr)
    np.testing.assert_allclose(mass_eq22(p, v, a, th, DAF_CF85), m_true, rtol=1e-12)


def test_power_bands() -> None:
    p = full_load_power_w(np.array([100.0, 120.0, 160.0, 180.0]), DAF_CF85, "full_load")
    assert np.isnan(p[0]) and p[1] == pytest.approx(2100 * 120) and p[2] == 320e3 and np.isnan(p[3])
    assert np.isnan(full_load_power_w(np.array([140.0]), DAF_CF85)[0])
    with pytest.raises(ValueError, match="band"):
        full_load_power_w(np.array([1.0]), DAF_CF85, "bogus")


def test_full_power_selection_needs_two_seconds_of_pedal() -> None:
    n = 200
    pedal = np.zeros(n)
    pedal[50:150] = 100.0
    ones = np.ones(n)
    sel = full_power_mask(pedal, 0 * ones, 0 * ones, ones.astype(bool), np.full(n, 3e5))
    assert np.flatnonzero(sel).tolist() == list(range(89, 150))  # 40 samples = 2 s at 20 Hz
    brake = np.zeros(n)
    brake[100] = 1
    assert not full_power_mask(pedal, brake, 0 * ones, ones.astype(bool), np.full(n, 3e5))[100]
    assert held_for(np.ones(3, bool), 1.0).tolist() == [False, False, False]


def test_lognormal_fit_recovers_parameters() -> None:
    rng = np.random.default_rng(1)
    m = rng.lognormal(np.log(40000.0), 0.3, 20000)
    fit = fit_lognormal(m)
    assert fit.median_kg == pytest.approx(40000.0, rel=0.01)
    assert fit.sigma == pytest.approx(0.3, rel=0.02)
    assert fit.mode_kg < fit.median_kg < fit.mean_kg
    with pytest.raises(ValueError, match="mass_kg"):
        fit_lognormal([np.nan, 1.0])


def test_mass_change_detection() -> None:
    rng = np.random.default_rng(2)
    w = np.concatenate((np.full(20 * 600, 40000.0), np.full(20 * 600, 30000.0))) + rng.normal(0, 2000, 20 * 1200)
    i = detect_mass_change(w, rate_hz=20.0)
    assert i is not None and 20 * 570 < i < 20 * 600
    assert detect_mass_change(np.full(20 * 600, 40000.0) + rng.normal(0, 2000, 20 * 600)) is None
    assert detect_mass_change(np.full(10, np.nan)) is None


def test_least_squares_and_rls_round_trip() -> None:
    rng = np.random.default_rng(3)
    n = 20 * 600
    m_true = 36000.0
    v = 15 + 5 * np.sin(np.arange(n) / 400)
    a = 0.4 * np.sin(np.arange(n) / 90)
    th = 0.02 * np.sin(np.arange(n) / 1000)
    F = traction_forces(v, a, th, m_true, DAF_CF85).traction_n + rng.normal(0, 2000, n)
    y, phi = mass_regression_terms(F, v, a, th, DAF_CF85)
    fit = fit_mass_least_squares(y, phi, np.ones(n, bool))
    assert fit.ci_kg[0] < m_true < fit.ci_kg[1]
    assert fit.mass_kg == pytest.approx(m_true, rel=0.01)
    yb = y[: n // 20 * 20].reshape(-1, 20).mean(axis=1)
    pb = phi[: n // 20 * 20].reshape(-1, 20).mean(axis=1)
    assert rls_mass_trace(yb, pb)[-1] == pytest.approx(fit.mass_kg, rel=1e-9)
    with pytest.raises(ValueError, match="mask"):
        fit_mass_least_squares(y, phi, np.zeros(n, bool))


def test_joint_fit_recovers_mass_with_grade_unknown() -> None:
    from pipelines.trip.gradient import fusion_loglik_fn

    rng = np.random.default_rng(4)
    n = 20 * 900
    rate = 20.0
    t = np.arange(n) / rate
    m_true = 41000.0
    v = 14 + 4 * np.sin(t / 40)
    a = np.gradient(v, t)
    s = np.cumsum(v) / rate
    th = 0.03 * np.sin(2 * np.pi * s / 1200)
    h = np.cumsum(np.sin(th) * v) / rate
    cells = np.arange(0, s[-1] + 60, 30.0)
    dem = h + np.interp(s, cells, rng.normal(0, 1.0, cells.size))
    F = traction_forces(v, a, th, m_true, DAF_CF85).traction_n * (1 + rng.normal(0, 0.02, n))
    ll = fusion_loglik_fn(t, s, dem_elevation_m=dem)
    fit = fit_mass_joint(F, v, a, F > 0, ll, DAF_CF85)
    assert fit.mass_kg == pytest.approx(m_true, rel=0.03)
    assert fit.ci_kg[0] < fit.mass_kg < fit.ci_kg[1]
