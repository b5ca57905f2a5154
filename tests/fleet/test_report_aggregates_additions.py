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


def _agg(rng: np.random.Generator, with_fuel: bool) -> dict:
    from pipelines.fleet import report_aggregates as ra

    g = {
        "n_samples": int(rng.integers(1, 1000)),
        "distance_m": float(rng.uniform(0, 1e5)),
        "fuel_used_l": float(rng.uniform(0, 50)) if with_fuel else None,
        "mass_kg": float(rng.uniform(3e4, 4.4e4)),
        "mass_method": "weighbridge",
        "harsh_brake": int(rng.integers(0, 5)),
        "state_a_s": {s: float(rng.uniform(0, 100)) for s in ra.STATES_A},
        "band_fuel_l": {b: float(rng.uniform(0, 5)) for b in ra.SPEED_BANDS_MPS} if with_fuel else {},
        "speed_hist": rng.integers(0, 50, ra.SPEED_EDGES_MPS.size - 1).astype(float).tolist(),
        "speed_pedal_hist": rng.integers(0, 5, (ra.SPEED_EDGES_MPS.size - 1, ra.PEDAL_EDGES_PCT.size - 1))
        .astype(float)
        .tolist(),
    }
    if rng.random() < 0.3:
        g["idle_fuel_l"] = float(rng.uniform(0, 2))  # a key only some trips have
    return g


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12))
def test_merge_groups_equals_merge_per_group(seed, n):
    from pipelines.fleet.report_aggregates import merge, merge_groups

    rng = np.random.default_rng(seed)
    aggs = [_agg(rng, bool(rng.random() < 0.8)) if rng.random() < 0.9 else {"n_samples": 0} for _ in range(n)]
    groups = {"all": np.arange(n), "some": np.flatnonzero(rng.random(n) < 0.5), "none": np.array([], np.int64)}
    got = merge_groups(aggs, groups)
    for key, idx in groups.items():
        want = merge([aggs[i] for i in idx])
        assert set(got[key]) >= set(want), key
        assert all(got[key][k] is None for k in set(got[key]) - set(want))  # absent in the group ≡ null
        for k, v in want.items():
            if isinstance(v, list) and v and not isinstance(v[0], str):
                assert np.asarray(got[key][k], float) == pytest.approx(np.asarray(v, float)), k
            elif isinstance(v, dict):
                assert got[key][k] == pytest.approx(v), k
            else:
                assert got[key][k] == pytest.approx(v) if isinstance(v, float) else got[key][k] == v, k
