"""The band fuel model fitted from per-driver sufficient statistics equals the per-trip fit."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.fleet import report_aggregates as ra
from pipelines.fleet import report_rollup as rr


@pytest.mark.parametrize("seed", [1, 2, 3])  # checked seeds, nothing tuned
@pytest.mark.parametrize("empty_band", [False, True])
def test_gram_fit_equals_the_per_trip_fit(seed: int, empty_band: bool) -> None:
    rng = np.random.default_rng(seed)
    n, groups = 400, 6
    x = rng.uniform(0, 100, (n, 3)) * np.array([0.1, 1.0, 2.0])
    if empty_band:
        x[:, 0] = 0.0  # no trip drove the urban band
    g = rng.integers(0, groups, n)
    truth_k, truth_e = np.array([0.03, 0.02, 0.015]), rng.uniform(0.8, 1.2, groups)
    f = truth_e[g] * (x @ truth_k) * rng.uniform(0.95, 1.05, n)
    k, e = ra.fit_band_fuel_model(x, f, g, groups)
    stats = np.array([rr.fit_stats(x[g == i], f[g == i]) for i in range(groups)])
    k2, e2 = rr.fit_band_fuel_model_gram(stats)
    np.testing.assert_allclose(k2, k, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(e2, e, rtol=1e-10)
    # and the fitted model reproduces the trips (generated with ±5 % uniform noise): k and e are identified
    # only up to the normalisation of e, so the check is on the predicted fuel, not on k itself
    rel = np.abs(e[g] * (x @ k) / f - 1)
    assert np.median(rel) < 0.03 and rel.max() < 0.08


def test_parts_add_like_trips() -> None:
    """The part of two trips equals the combination of their parts (counts, masses, weeks, fit statistics)."""
    a = {"n_samples": 10, "distance_m": 1000.0, "fuel_used_l": 0.4, "mass_kg": 40000.0, "band_m": {"rural": 1000.0}}
    b = {"n_samples": 5, "distance_m": 500.0, "fuel_used_l": None, "mass_kg": 30000.0, "band_m": {"urban": 500.0}}
    pa, pb = rr.trip_part(1, 7, 3, 0.0, a), rr.trip_part(2, 7, 3, 3600.0, b)
    both = rr.combine([pa, pb], {"x": [0, 1]})["x"]
    assert both.n_trips == 2 and both.masses == [40000.0, 30000.0]
    assert both.weeks == {rr.week_of(0.0): [1500.0, 0.4, 2.0, 1000.0, 1.0]}
    assert both.n_rows == 2 and both.id_sum == 3 and both.drv_sum == 7 + 14
    assert both.agg["distance_m"] == 1500.0 and both.agg["band_m"] == {"rural": 1000.0, "urban": 500.0}
