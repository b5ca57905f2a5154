"""Tests of the traction-force map (thesis §2.2.6, eq 2.3, eq 2.4, Table 2-3)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from pipelines import columns as cols
from pipelines.fleet.map_synthetic import synthetic_map_trips
from pipelines.fleet.selection import InsufficientData, MapDataError
from pipelines.fleet.traction_map import (
    TABLE_2_3,
    TRACTION_TERMS,
    TractionMap,
    bin_statistics,
    bootstrap_bin_fit,
    coefficients_from_table,
    first_order_lag,
    fit_bin_means,
    fit_traction_map,
    lag_coefficients,
    polynomial_surface,
    simple_traction_gain_n_per_pct,
    thesis_traction_map,
)
from pipelines.truck import DAF_CF85, THESIS_CH3_TRUCK

TRUE_T = coefficients_from_table(TABLE_2_3, TRACTION_TERMS)


def relative_rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))


@pytest.fixture(scope="module")
def thesis_frames() -> list[pd.DataFrame]:
    """Samples drawn from Table 2-3 with the thesis lag (2.84 Hz) and 20 % noise."""
    return synthetic_map_trips(
        np.random.default_rng(20180101), n_trips=8, duration_s=1800.0, traction_lag_hz=2.84, noise_frac=0.2
    )


@pytest.fixture(scope="module")
def fitted(thesis_frames: list[pd.DataFrame]) -> TractionMap:
    return fit_traction_map(thesis_frames)


# ------------------------------------------------------------------------------------------- lag
@settings(max_examples=25, deadline=None)
@given(f=st.floats(0.05, 20.0), dt=st.sampled_from([0.01, 0.05, 0.1]))
def test_lag_matches_scipy_first_order_hold_and_has_unit_dc_gain(f: float, dt: float) -> None:
    b, a = lag_coefficients(f, dt)
    tau = 1 / (2 * math.pi * f)
    num, den, _ = signal.cont2discrete(([1.0], [tau, 1.0]), dt, method="foh")
    np.testing.assert_allclose(b, np.squeeze(num), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a, np.squeeze(den), rtol=1e-9, atol=1e-12)
    assert b.sum() / a.sum() == pytest.approx(1.0, rel=1e-9)
    assert (b >= 0).all()


@settings(max_examples=20, deadline=None)
@given(f=st.floats(0.3, 10.0), slope=st.floats(1.0, 50.0))
def test_lag_of_a_ramp_trails_by_the_time_constant(f: float, slope: float) -> None:
    """Analytic oracle: a first-order lag's steady response to a ramp r·t is r·(t − τ)."""
    dt = 0.05
    t = np.arange(0, 40 / f + 5, dt)
    y = first_order_lag(slope * t, dt, f)
    tau = 1 / (2 * math.pi * f)
    np.testing.assert_allclose(y[-10:], slope * (t[-10:] - tau), rtol=1e-6)


def test_no_lag_is_identity_and_input_untouched() -> None:
    p = np.linspace(0, 100, 50)
    q = p.copy()
    np.testing.assert_array_equal(first_order_lag(p, 0.05, None), p)
    first_order_lag(p, 0.05, 2.0)
    np.testing.assert_array_equal(p, q)
    with pytest.raises(MapDataError, match="lag_hz"):
        first_order_lag(p, 0.05, -1.0)


# ------------------------------------------------------------------------------------------ bins
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(1, 500))
def test_bin_statistics_match_pandas_groupby(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    v = rng.uniform(-1, 33, n)
    p = rng.uniform(0, 100, n)
    y = rng.normal(0, 1, n)
    ve = np.arange(0, 32.1, 4.0)
    pe = np.arange(0, 100.1, 25.0)
    b = bin_statistics(v, p, y, ve, pe)
    inside = (v >= 0) & (v <= 32)
    df = pd.DataFrame({"iv": np.minimum(np.floor(v / 4), 7), "ip": np.minimum(np.floor(p / 25), 3), "y": y})[inside]
    g = df.groupby(["iv", "ip"])["y"].agg(["mean", "std", "count"])
    assert int(b.count.sum()) == int(inside.sum())
    for (iv, ip), row in g.iterrows():
        assert b.count[int(iv), int(ip)] == row["count"]
        assert b.mean[int(iv), int(ip)] == pytest.approx(row["mean"], abs=1e-12)
        if row["count"] > 1:
            assert b.std[int(iv), int(ip)] == pytest.approx(row["std"], rel=1e-9, abs=1e-12)


def test_least_squares_on_exact_bin_means_recovers_the_polynomial() -> None:
    ve = np.arange(0, 32.1, 2.0)
    pe = np.arange(0, 100.1, 10.0)
    vc, pc = np.meshgrid(0.5 * (ve[1:] + ve[:-1]), 0.5 * (pe[1:] + pe[:-1]), indexing="ij")
    b = bin_statistics(vc.ravel(), pc.ravel(), polynomial_surface(TRUE_T, TRACTION_TERMS, vc, pc).ravel(), ve, pe)
    coef = fit_bin_means(b, TRACTION_TERMS, min_count=1)
    np.testing.assert_allclose(coef, TRUE_T, rtol=1e-8)


# ------------------------------------------------------------------------------------ acceptance
def test_recovers_table_2_3_lag_and_surface(thesis_frames: list[pd.DataFrame], fitted: TractionMap) -> None:
    """Issue acceptance: lag within 10 %, surface within 5 % RMS, from 20 % bin noise."""
    assert fitted.lag_hz == pytest.approx(2.84, rel=0.10)
    ve, pe = fitted.bins.speed_edges_mps, fitted.bins.pedal_edges_pct
    V, P = np.meshgrid(np.linspace(2, 30, 60), np.linspace(pe[0], pe[-1], 60), indexing="ij")
    assert ve[0] <= 2 and ve[-1] >= 30
    assert relative_rms(fitted.predict(V, P), polynomial_surface(TRUE_T, TRACTION_TERMS, V, P)) < 0.05
    # bin std ≈ 20 % of the mean, as the generator's noise (thesis Fig 2-14)
    ok = fitted.bins.filled(200)
    assert np.median(fitted.bins.std[ok] / fitted.bins.mean[ok]) == pytest.approx(0.2, abs=0.05)
    assert 0 < fitted.r2 < 1 and fitted.r2_bins > fitted.r2
    assert fitted.n_trips == 8 and fitted.n_samples == fitted.selection.n_selected


def test_lag_search_beats_no_lag(thesis_frames: list[pd.DataFrame], fitted: TractionMap) -> None:
    unlagged = fit_traction_map(thesis_frames, lag=None)
    assert unlagged.lag_hz is None
    assert fitted.r2 > unlagged.r2
    fixed = fit_traction_map(thesis_frames, lag=2.84)
    assert fixed.lag_hz == 2.84 and fixed.r2 <= fitted.r2 + 1e-12


def test_simple_map_gain_and_score(fitted: TractionMap) -> None:
    # eq 2.4 with the Table 3-1 truck: one gear, so the "mid gear" is 5.74
    assert simple_traction_gain_n_per_pct(THESIS_CH3_TRUCK) == pytest.approx(2000 * 5.74 * 3.44 / 0.5 / 100)
    gain = simple_traction_gain_n_per_pct(DAF_CF85)
    assert fitted.simple_gain_n_per_pct == pytest.approx(gain)
    # eq 2.4 is proportional to pedal only, so it correlates with the bin means but over-predicts
    assert 0 < fitted.simple_r2 < fitted.r2_bins
    assert fitted.simple_r2_det < fitted.simple_r2


# ------------------------------------------------------------------------------------- inversion
@settings(max_examples=60, deadline=None)
@given(v=st.floats(0.0, 30.0), phi=st.floats(0.0, 100.0))
def test_inverse_map_returns_the_pedal_on_the_rising_branch(v: float, phi: float) -> None:
    m = thesis_traction_map()
    _, _, p01, _, p11, p02 = m.coefficients
    slope = p01 + p11 * v + 2 * p02 * phi
    F = m.predict(v, phi)
    back = float(m.invert_pedal(v, F))
    assert float(m.predict(v, back)) == pytest.approx(float(F), rel=1e-9, abs=1e-6) or back in (0.0, 100.0)
    if slope > 1e-6:
        assert back == pytest.approx(phi, abs=1e-6)


def test_inverse_map_clips_unreachable_forces() -> None:
    m = thesis_traction_map()
    assert float(m.invert_pedal(10.0, 1e7)) == 100.0
    assert float(m.invert_pedal(10.0, -1e7)) == 0.0
    assert np.isnan(m.invert_pedal(np.nan, 5000.0))


# -------------------------------------------------------------------------- storage, bootstrap, errors
def test_dict_round_trip_through_json(fitted: TractionMap) -> None:
    m = fitted.with_bootstrap(np.random.default_rng(0), n_boot=100)
    d = json.loads(json.dumps(m.to_dict(), allow_nan=False))
    back = TractionMap.from_dict(d)
    assert back.coefficients == m.coefficients and back.lag_hz == m.lag_hz and back.r2 == m.r2
    np.testing.assert_array_equal(back.bins.count, m.bins.count)
    np.testing.assert_allclose(back.bins.mean, m.bins.mean, equal_nan=True)
    assert back.coefficient_ci == m.coefficient_ci and back.selection == m.selection
    assert back.fit_window_s == m.fit_window_s and back.simple_r2 == m.simple_r2
    np.testing.assert_allclose(back.predict([5.0, 20.0], [30.0, 90.0]), m.predict([5.0, 20.0], [30.0, 90.0]))
    with pytest.raises(MapDataError, match="kind"):
        TractionMap.from_dict({**d, "kind": "fuel"})


def test_bootstrap_matches_ols_standard_errors() -> None:
    """Oracle: pairs bootstrap SEs ≈ classical σ²(XᵀX)⁻¹ SEs for homoscedastic bin noise."""
    rng = np.random.default_rng(7)
    ve = np.arange(0, 32.1, 2.0)
    pe = np.arange(0, 100.1, 5.0)
    vc, pc = np.meshgrid(0.5 * (ve[1:] + ve[:-1]), 0.5 * (pe[1:] + pe[:-1]), indexing="ij")
    sigma = 500.0
    y = polynomial_surface(TRUE_T, TRACTION_TERMS, vc, pc) + rng.normal(0, sigma, vc.shape)
    b = bin_statistics(vc.ravel(), pc.ravel(), y.ravel(), ve, pe)
    bs = bootstrap_bin_fit(b, TRACTION_TERMS, 1, np.random.default_rng(8), n_boot=2000)
    X = np.stack([vc.ravel() ** i * pc.ravel() ** j for i, j in TRACTION_TERMS], axis=1)
    se = np.sqrt(np.diag(sigma**2 * np.linalg.inv(X.T @ X)))
    np.testing.assert_allclose(bs.draws.std(axis=0), se, rtol=0.25)
    assert np.all(bs.lower < bs.upper)


def test_bootstrap_is_reproducible_and_needs_a_generator(fitted: TractionMap) -> None:
    a = fitted.with_bootstrap(np.random.default_rng(3), n_boot=50)
    b = fitted.with_bootstrap(np.random.default_rng(3), n_boot=50)
    assert a.coefficient_ci == b.coefficient_ci
    assert all(lo <= c <= hi for c, (lo, hi) in zip(a.coefficients, a.coefficient_ci, strict=True))
    with pytest.raises(MapDataError, match="Generator"):
        fitted.with_bootstrap(42, n_boot=10)  # type: ignore[arg-type]
    with pytest.raises(MapDataError, match="rng"):
        fit_traction_map([], bootstrap=10)


def test_insufficient_data_names_what_is_missing(thesis_frames: list[pd.DataFrame]) -> None:
    cruising = [f.assign(**{cols.CRUISE: True}) for f in thesis_frames[:1]]
    with pytest.raises(InsufficientData, match="no selected samples") as e:
        fit_traction_map(cruising)
    assert e.value.missing == "selected samples" and e.value.report.n_cruise == len(thesis_frames[0])
    one_speed = [f.assign(**{cols.SPEED_MPS: 11.0}) for f in thesis_frames[:1]]
    with pytest.raises(InsufficientData, match="bins") as e:
        fit_traction_map(one_speed)
    assert e.value.missing == "filled bins"
    few = [thesis_frames[0].iloc[:2000]]
    with pytest.raises(InsufficientData):
        fit_traction_map(few, min_bin_count=200)


def test_fit_does_not_mutate_frames(thesis_frames: list[pd.DataFrame]) -> None:
    f = thesis_frames[0].iloc[:20000].copy()
    before = f.copy(deep=True)
    fit_traction_map([f, thesis_frames[1]], lag=2.0)
    pd.testing.assert_frame_equal(f, before)


def test_large_selections_search_the_lag_on_a_trip_subset(
    thesis_frames: list[pd.DataFrame], fitted: TractionMap
) -> None:
    sub = fit_traction_map(thesis_frames, max_lag_search_samples=fitted.n_samples // 3)
    assert 0 < sub.n_lag_search_samples < sub.n_samples == fitted.n_samples
    assert sub.lag_hz == pytest.approx(2.84, rel=0.10)
    assert fitted.n_lag_search_samples == fitted.n_samples


@settings(max_examples=50, deadline=None)
@given(
    x=st.lists(
        st.one_of(st.floats(-5, 40), st.sampled_from([0.0, 2.0, 4.0, 6.0, 30.0, 32.0])), min_size=1, max_size=50
    ),
    step=st.sampled_from([0.1, 2.0, 10.0 / 3.0]),
)
def test_bin_index_matches_binary_search_with_a_closed_top_edge(x: list[float], step: float) -> None:
    from pipelines.fleet.traction_map import bin_index

    edges = np.arange(0, 32 + 1e-9, step) if step != 10.0 / 3.0 else np.linspace(0, 30, 10)
    xs = np.array(x)
    ref = np.searchsorted(edges, xs, side="right") - 1
    ref = np.where(xs == edges[-1], edges.size - 2, ref)
    ref = np.where((xs >= edges[0]) & (xs <= edges[-1]), ref, -1)
    np.testing.assert_array_equal(bin_index(xs, edges), ref)


def test_bin_means_at_sample_means_remove_the_bin_centre_bias() -> None:
    """Oracle: a linear-in-φ surface sampled only at the bin edges φ ∈ {0, 10, …}: each bin mean is
    exact at the samples' mean location, and biased at the centre; ``location="mean"`` is exact."""
    rng = np.random.default_rng(9)
    coef = (500.0, 300.0, 80.0, 0.0, 2.0, 0.0)  # no v², φ² terms: within a bin the map is linear in v
    v = rng.uniform(0, 32, 50_000)
    phi = rng.choice(np.arange(0.0, 100.0, 10.0), 50_000)  # pedal resting on the lower bin edges
    y = polynomial_surface(coef, TRACTION_TERMS, v, phi)
    b = bin_statistics(v, phi, y)
    exact = fit_bin_means(b, TRACTION_TERMS, 1, location="mean")
    centre = fit_bin_means(b, TRACTION_TERMS, 1)
    np.testing.assert_allclose(exact, coef, rtol=1e-6, atol=1e-6)
    assert abs(centre[0] - coef[0]) > 100.0  # 5 % pedal offset × 80 N/% ≈ 400 N
    with pytest.raises(MapDataError, match="bin_location"):
        fit_bin_means(b, TRACTION_TERMS, 1, location="median")  # type: ignore[arg-type]


def test_mean_location_and_count_weighting_round_trip(thesis_frames: list[pd.DataFrame]) -> None:
    m = fit_traction_map(thesis_frames[:4], lag=2.84, bin_location="mean", weighting="count")
    back = TractionMap.from_dict(json.loads(json.dumps(m.to_dict(), allow_nan=False)))
    assert back.bin_location == "mean" and back.weighting == "count"
    np.testing.assert_allclose(back.bins.pedal_mean_pct, m.bins.pedal_mean_pct, equal_nan=True)
    assert back.with_bootstrap(np.random.default_rng(0), n_boot=20).coefficient_ci is not None
