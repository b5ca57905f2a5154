"""Round-trip fit of the joint band-fuel / driver-efficiency model (report_aggregates.fit_band_fuel_model)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.fleet.report_aggregates import fit_band_fuel_model


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 6))
def test_recovers_band_rates_and_efficiencies(seed, n_drivers):
    rng = np.random.default_rng(seed)
    k_true = rng.uniform(0.005, 0.025, 3)
    e_true = rng.uniform(0.8, 1.2, n_drivers)
    n = 8 * n_drivers
    group = np.repeat(np.arange(n_drivers), 8)
    bias = rng.dirichlet(np.ones(3), n_drivers)  # each driver's typical band mix
    x = rng.uniform(20, 2000, (n, 1)) * rng.dirichlet(np.ones(3), n) * 0.3 + bias[group] * 500
    w = np.bincount(group, x.sum(axis=1), n_drivers)
    e_true = e_true / (w @ e_true / w.sum())  # the fit's normalisation: tonne-km-weighted mean 1
    fuel = e_true[group] * (x @ k_true)
    k, e = fit_band_fuel_model(x, fuel, group, n_drivers)
    assert k == pytest.approx(k_true, rel=1e-5)
    assert e == pytest.approx(e_true, rel=1e-5)


def test_bad_input_names_the_problem():
    with pytest.raises(ValueError, match="must agree"):
        fit_band_fuel_model(np.ones((3, 3)), np.ones(2), np.zeros(3, int), 1)
    with pytest.raises(ValueError, match="group indices"):
        fit_band_fuel_model(np.ones((2, 3)), np.ones(2), np.array([0, 4]), 2)
    with pytest.raises(ValueError, match=">= 0"):
        fit_band_fuel_model(-np.ones((2, 3)), np.ones(2), np.array([0, 1]), 2)
    k, e = fit_band_fuel_model(np.zeros((0, 3)), np.zeros(0), np.zeros(0, int), 2)
    assert k.tolist() == [0.0, 0.0, 0.0] and e.tolist() == [1.0, 1.0]
