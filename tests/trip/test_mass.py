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


# ------------------------------------------------------------------ force-balance posterior (issue 16 item 3)
def _drive(rng: np.random.Generator, m_true: float, n_s: int = 900, wind_mps: float = 4.0) -> dict[str, np.ndarray]:
    """A synthetic drive at 20 Hz: speed, heading, wind, grade; the wheel force of the exact balance (Fig 2-10)."""
    rate = 20.0
    n = int(n_s * rate)
    t = np.arange(n) / rate
    v = 15 + 5 * np.sin(t / 60) + 2 * np.sin(t / 13)
    a = np.gradient(v, t)
    heading = np.degrees(np.cumsum(rng.normal(0, 0.02, n))) % 360
    w = wind_mps * np.cos(np.radians(heading - 40.0))  # head-wind of a steady wind from 40°
    th = 0.03 * np.sin(t / 150)
    F = m_true * (a + G_MPS2 * (np.sin(th) + DAF_CF85.crr * np.cos(th))) + aero_force_n(v, DAF_CF85.cda_m2, wind_mps=w)
    return {"t": t, "v": v, "a": a, "h": heading, "th": th, "F": F + rng.normal(0, 200, n)}


def test_force_balance_likelihood_recovers_mass_with_wind_bias_and_unknown_rolling() -> None:
    """Round trip: wind, an accelerometer mounting bias and C_rr are unknown to the fit; the interval covers M."""
    from pipelines.trip.mass import MassModel, fit_mass_force_balance

    rng = np.random.default_rng(5)
    covered = []
    for m_true in (15000.0, 28000.0, 41000.0, 44000.0):
        for _ in range(5):
            d = _drive(rng, m_true)
            # the phone: specific force a + g sin θ plus a pitch bias and white noise, averaged to 20 Hz
            z = d["a"] + G_MPS2 * np.sin(d["th"]) + 0.12 + rng.normal(0, 0.1, d["t"].size)
            fit = fit_mass_force_balance(d["F"], d["v"], z, d["F"] > 0, DAF_CF85, heading_deg=d["h"])
            mf = fit.mass_fit()
            assert mf.mass_kg == pytest.approx(m_true, rel=0.03)
            covered.append(mf.ci_kg[0] <= m_true <= mf.ci_kg[1])
            assert fit.wind_fitted and fit.regressor == "accelerometer"
    assert np.mean(covered) >= 0.9
    # without the wind terms the steady wind biases the mass (what the thesis's eq 2.2 needs weather logs for)
    d = _drive(np.random.default_rng(6), 41000.0, wind_mps=6.0)
    z = d["a"] + G_MPS2 * np.sin(d["th"])
    no_wind = fit_mass_force_balance(d["F"], d["v"], z, d["F"] > 0, DAF_CF85).mass_fit()
    with_wind = fit_mass_force_balance(d["F"], d["v"], z, d["F"] > 0, DAF_CF85, heading_deg=d["h"]).mass_fit()
    assert abs(with_wind.mass_kg - 41000) < abs(no_wind.mass_kg - 41000)
    with pytest.raises(ValueError, match="usable"):
        fit_mass_force_balance(d["F"], d["v"], z, np.zeros(d["t"].size, bool), DAF_CF85)
    with pytest.raises(ValueError, match="se_inflation"):
        MassModel(se_inflation=0.0)


def test_posterior_is_the_prior_alone_and_narrows_with_data() -> None:
    """Analytical oracles: prior only → its normal quantiles; prior × likelihood lies between and is narrower."""
    from pipelines.trip.mass import ForceBalanceFit, MassPrior, mass_posterior

    prior = MassPrior(40000.0, 2000.0, "fms_gross_weight")
    p = mass_posterior(None, prior)
    assert p.mass_kg == pytest.approx(40000.0, abs=30)
    assert p.ci_kg[0] == pytest.approx(40000 - 1.96 * 2000, abs=60) and p.ci_kg[1] == pytest.approx(
        40000 + 1.96 * 2000, abs=60
    )
    lik = ForceBalanceFit(1 / 38000.0, 0.01 / 38000.0, 500, 1000, 40, "accelerometer", True)  # ±1 %
    alone = mass_posterior(lik, None)
    assert alone.mass_kg == pytest.approx(38000.0, rel=0.002)
    both = mass_posterior(lik, prior)
    assert 38000.0 < both.mass_kg < 38100.0  # a 1 % likelihood outweighs a 5 % prior
    assert both.ci_kg[1] - both.ci_kg[0] < alone.ci_kg[1] - alone.ci_kg[0]
    with pytest.raises(ValueError, match="likelihood or a prior"):
        mass_posterior(None, None)


def test_fms_prior_mean_and_uncertainty() -> None:
    from pipelines.trip.mass import MassModel, fms_mass_prior

    rng = np.random.default_rng(7)
    w = 30000.0 + rng.normal(0, 1500, 20 * 1200)
    pr = fms_mass_prior(w, np.ones(w.size, bool), model=MassModel(fms_calibration_rel=0.05))
    assert pr is not None and pr.mean_kg == pytest.approx(30000.0, rel=0.002)
    assert pr.std_kg == pytest.approx(0.05 * 30000.0, rel=0.05)  # calibration dominates the statistical error
    assert fms_mass_prior(np.full(10, np.nan), np.ones(10, bool)) is None


def test_mass_change_points_confirmed_and_repeated() -> None:
    """Two drops at stops are found and settle where the truck moves off; a 12 % wander on a light truck is not."""
    from pipelines.trip.mass import mass_change_points

    rng = np.random.default_rng(8)
    r = 20
    level = np.concatenate([np.full(r * 900, 40000.0), np.full(r * 900, 25000.0), np.full(r * 900, 15000.0)])
    moving = np.ones(level.size, bool)
    for k in (900, 1800):  # a 10-minute stop at each drop, the mass steps half-way through it
        moving[r * (k - 300) : r * (k + 300)] = False
    level[r * 900 - r * 300 : r * 900] = 40000.0
    w = level + rng.normal(0, 800, level.size)
    w[r * 2100 : r * 2160] += 1800.0  # a one-minute excursion of the reading: not a change
    cps = mass_change_points(w, moving)
    assert len(cps) == 2
    (i1, s1), (i2, s2) = cps
    # the centred 60 s average leaves the band up to half a window before the step
    assert r * 870 <= i1 < r * 1000 and s1 == r * 1200
    assert r * 1770 <= i2 < r * 1900 and s2 == r * 2100
    assert mass_change_points(np.full(r * 600, 15000.0) + rng.normal(0, 800, r * 600), np.ones(r * 600, bool)) == []


def _full_power_climbs(rng: np.random.Generator, m_true: float, n_clusters: int, grade_err: float):
    """``n_clusters`` minutes at rated power (20 Hz, 1 min apart), each with its own gradient error (the DEM's,
    correlated along a climb) and white noise in the acceleration; returns eq 2.2's inputs and the mask."""
    k = 20 * 60
    n = 2 * k * n_clusters
    mask = (np.arange(n) // k) % 2 == 0  # a minute at full power, a minute not
    v = rng.uniform(9, 18, n)
    th = rng.uniform(0.01, 0.04, n)
    p = full_load_power_w(rng.uniform(155, 175, n), DAF_CF85)
    a = (DAF_CF85.drivetrain_efficiency * p / v - aero_force_n(v, DAF_CF85.cda_m2)) / m_true - G_MPS2 * (
        th + DAF_CF85.crr
    )
    th_est = th + np.repeat(rng.normal(0, grade_err, n // k), k)
    return p, v, a + rng.normal(0, 0.05, n), th_est, mask


def test_eq22_likelihood_spread_from_its_own_clusters_and_in_the_posterior() -> None:
    """The scatter of eq 2.2's per-minute means gives an interval that covers the truth at about its level when
    the gradient error is independent between minutes; C_dA/C_rr uncertainty only widens it; too few clusters
    raise; in the posterior it narrows the force-balance interval and pulls towards it."""
    from scipy import stats

    from pipelines.trip.mass import (
        Eq22Likelihood,
        ForceBalanceFit,
        MassModel,
        fit_mass_eq22_likelihood,
        mass_posterior,
    )

    rng = np.random.default_rng(11)
    bare = MassModel(cda_rel_std=0.0, eq22_crr_rel_std=0.0, eq22_se_inflation=1.0)
    hits = []
    for _ in range(200):
        p, v, a, th, m = _full_power_climbs(rng, 40000.0, 8, 0.002)
        e = fit_mass_eq22_likelihood(p, v, a, th, m, DAF_CF85, model=bare)
        assert e.n_clusters == 8 and e.dof == 7 and 0.99 * 8 * 1200 <= e.n_samples <= 8 * 1200
        hits.append(abs(np.log(40000.0) - e.log_mass) <= stats.t.ppf(0.975, e.dof) * e.log_se)
    assert 0.90 <= np.mean(hits) <= 0.99
    default = fit_mass_eq22_likelihood(p, v, a, th, m, DAF_CF85)
    assert default.log_se > 1.5 * e.log_se and default.log_mass == pytest.approx(e.log_mass)
    with pytest.raises(ValueError, match="clusters"):
        fit_mass_eq22_likelihood(p, v, a, th, m & (np.arange(m.size) < 2 * 1200), DAF_CF85)
    with pytest.raises(ValueError, match="eq22_min_clusters"):
        MassModel(eq22_min_clusters=1)
    lik = ForceBalanceFit(1 / 41000.0, 0.02 / 41000.0, 500, 1000, 40, "accelerometer", True)  # ±2 %
    e22 = Eq22Likelihood(float(np.log(39000.0)), 0.02, 7, 9600, 8)  # ±2 % too: the posterior lies half-way
    alone, fused = mass_posterior(lik, None), mass_posterior(lik, None, eq22=e22)
    assert 39700.0 < fused.mass_kg < 40300.0
    assert fused.ci_kg[1] - fused.ci_kg[0] < 0.8 * (alone.ci_kg[1] - alone.ci_kg[0])
