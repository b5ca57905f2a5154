"""Road gradient: eq 2.1 oracle and the fused RTS estimate vs a known profile (§2.2.3, §5.2.2)."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.trip.gradient import FusionParams, fuse_gradient, fusion_loglik_fn, grade_eq21


def test_eq21_constant_slope() -> None:
    rate = 20.0
    v = np.full(400, 15.0)
    s = np.arange(400) * 15.0 / rate
    h = 10.0 + 0.03 * s
    th = grade_eq21(h, v, rate, filter_cutoff_hz=None)
    np.testing.assert_allclose(th, 0.03, atol=1e-12)


def test_eq21_holds_below_min_speed() -> None:
    v = np.concatenate((np.full(100, 10.0), np.zeros(50), np.full(100, 10.0)))
    s = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1])) / 20.0))  # trapezoid, as eq 2.1's v·t_s
    th = grade_eq21(0.02 * s, v, 20.0, filter_cutoff_hz=None)
    assert np.isfinite(th).all()
    np.testing.assert_allclose(th, 0.02, atol=1e-9)


def _profile(rng: np.random.Generator, n: int = 20 * 900):
    rate = 20.0
    t = np.arange(n) / rate
    v = 12 + 4 * np.sin(2 * np.pi * t / 200)
    s = np.cumsum(v) / rate
    grade = 0.03 * np.sin(2 * np.pi * s / 1500) + 0.015 * np.sin(2 * np.pi * s / 400 + 1)
    h = np.cumsum(np.sin(grade) * v) / rate + 50
    # DEM: 30 m cells with 1 m noise, linear between cell centres; GPS: bias + 3 m noise at 1 Hz (held)
    cells = np.arange(0, s[-1] + 60, 30.0)
    h_cells = np.interp(cells, s, h) + rng.normal(0, 1.0, cells.size)
    dem = np.interp(s, cells, h_cells)
    gps = h + 12 + np.repeat(rng.normal(0, 3.0, n // 20 + 1), 20)[:n]
    fb = grade + rng.normal(0, 0.01, n)
    return t, v, s, grade, dem, gps, fb


def test_fused_beats_dem_only_and_reports_calibrated_uncertainty() -> None:
    rng = np.random.default_rng(5)
    t, v, s, grade, dem, gps, fb = _profile(rng)
    eq21 = grade_eq21(dem, v)
    rms_dem = np.sqrt(np.mean((eq21 - grade) ** 2))
    fused = fuse_gradient(t, s, dem_elevation_m=dem, gps_altitude_m=gps, fb_grade_rad=fb)
    rms_fused = np.sqrt(np.mean((fused.grade_rad - grade) ** 2))
    assert fused.method == "fused:dem+gps_altitude+force_balance"
    assert rms_fused < 0.5 * rms_dem
    z = (fused.grade_rad - grade) / fused.grade_std_rad
    assert np.mean(np.abs(z) < 2.0) > 0.6  # roughly calibrated: most errors within 2σ
    no_fb = fuse_gradient(t, s, dem_elevation_m=dem, gps_altitude_m=gps)
    assert np.sqrt(np.mean((no_fb.grade_rad - grade) ** 2)) < rms_dem
    assert np.nanmean(no_fb.grade_std_rad) > np.nanmean(fused.grade_std_rad)


def test_no_observations_and_single_sample() -> None:
    g = fuse_gradient(np.arange(10.0), np.arange(10.0))
    assert g.method == "none" and np.all(g.grade_rad == 0) and np.isnan(g.grade_std_rad).all()
    one = fuse_gradient(np.array([0.0]), np.array([0.0]), gps_altitude_m=np.array([10.0]))
    assert one.grade_rad.shape == (1,)


def test_likelihood_prefers_the_true_force_balance() -> None:
    rng = np.random.default_rng(2)
    t, _v, s, grade, dem, gps, _fb = _profile(rng, 20 * 300)
    ll = fusion_loglik_fn(t, s, dem_elevation_m=dem, gps_altitude_m=gps, params=FusionParams())
    assert ll(grade) > ll(grade * 1.5) and ll(grade) > ll(grade + 0.02)
    assert np.isfinite(ll(grade))
    assert ll(np.full(t.size, np.nan)) == pytest.approx(ll(np.full(t.size, np.nan)))


def test_fused_beats_dem_on_the_real_e4_profile() -> None:
    """A drive along the real E4 Södertälje–Norrköping slope profile (pipelines/data/roads) with a 90 m DEM."""
    from pipelines.flows import run_trip
    from pipelines.truck import DAF_CF85
    from tests.trip.evaluate import grade_rms
    from tests.trip.synth import SynthConfig, generate

    st = generate(SynthConfig(duration_s=600, terrain="e4", n_junctions=2), DAF_CF85, np.random.default_rng(8))
    res = run_trip(st.raw, DAF_CF85, elevation=st.dem)
    f = res.frame
    dem = st.dem.elevation_m(f["lat_deg"].to_numpy(), f["lon_deg"].to_numpy())
    rms_dem = grade_rms(grade_eq21(dem, f["speed_mps"].to_numpy()), res, st.truth.samples)
    rms_fused = grade_rms(f["grade_rad"].to_numpy(), res, st.truth.samples)
    assert rms_fused < 0.5 * rms_dem
