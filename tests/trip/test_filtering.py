"""Butterworth low-pass per gap-free run and derivative (§2.2.1): analytical oracles and properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.trip import TripInputError
from pipelines.trip.filtering import butter_sos, derivative, lowpass_runs


@settings(max_examples=50, deadline=None)
@given(st.floats(-1e3, 1e3, allow_nan=False), st.integers(2, 400))
def test_unit_dc_gain(c: float, n: int) -> None:
    y = lowpass_runs(np.full(n, c))
    np.testing.assert_allclose(y, c, rtol=1e-9, atol=1e-9 * max(1.0, abs(c)))


def test_gain_at_cutoff_is_one_half_zero_phase() -> None:
    # one-way Butterworth |H(fc)| = 1/√2 (bilinear transform pre-warped at fc); filtfilt squares it
    rate, fc = 20.0, 1.0
    t = np.arange(0, 120, 1 / rate)
    x = np.sin(2 * np.pi * fc * t)
    y = lowpass_runs(x, cutoff_hz=fc, rate_hz=rate)
    mid = slice(400, -400)
    amp = np.sqrt(2 * np.mean(y[mid] ** 2))
    assert amp == pytest.approx(0.5, rel=0.01)
    # zero phase: the output is in phase with the input
    assert np.corrcoef(x[mid], y[mid])[0, 1] > 0.999


def test_stop_band_and_pass_band() -> None:
    t = np.arange(0, 60, 0.05)
    slow = np.sin(2 * np.pi * 0.1 * t)
    fast = np.sin(2 * np.pi * 5.0 * t)
    y = lowpass_runs(slow + fast)
    mid = slice(200, -200)
    # |H(0.1 Hz)|² = 1/(1+0.1^8) ≈ 1 ; |H(5 Hz)|² ≈ 1/(1+5^8) (analogue prototype) → negligible
    np.testing.assert_allclose(y[mid], slow[mid], atol=2e-3)


def test_runs_are_filtered_separately() -> None:
    x = np.concatenate((np.zeros(100), [np.nan] * 10, np.full(100, 5.0)))
    y = lowpass_runs(x)
    np.testing.assert_allclose(y[:100], 0.0, atol=1e-12)
    np.testing.assert_allclose(y[110:], 5.0, atol=1e-9)
    assert np.isnan(y[100:110]).all()


def test_valid_mask_and_input_untouched() -> None:
    x = np.arange(50.0)
    x0 = x.copy()
    valid = np.ones(50, bool)
    valid[20] = False
    y = lowpass_runs(x, valid=valid)
    assert np.isnan(y[20]) and np.isfinite(y[:20]).all()
    np.testing.assert_array_equal(x, x0)


def test_derivative_of_quadratic_exact() -> None:
    rate = 20.0
    t = np.arange(0, 5, 1 / rate)
    d = derivative(3 * t**2 + 2 * t, rate)
    np.testing.assert_allclose(d[1:-1], 6 * t[1:-1] + 2, atol=1e-9)
    assert np.isfinite(d).all()


def test_bad_filter_parameters() -> None:
    with pytest.raises(TripInputError):
        butter_sos(4, 15.0, 20.0)
    with pytest.raises(TripInputError):
        butter_sos(0, 1.0, 20.0)
