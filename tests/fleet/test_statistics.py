"""Tests for pipelines.fleet.statistics (thesis §2.3.4): analytical oracles, round trips, properties."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.fleet import report_aggregates as ra
from pipelines.fleet.statistics import (
    StatisticsInputError,
    accel_pdf,
    cruise_pdf,
    driver_statistics,
    event_count,
    group_a_shares,
    group_b_shares,
    harsh_events_per_100km,
    idle_time_s,
    mass_statistics,
    pdf,
    pedal_pdf,
    speed_pdf,
    speed_pedal_pdf,
    welch_t_test,
)


def test_speed_pdf_of_uniform_speeds_is_flat_and_excludes_stationary():
    v = np.r_[np.zeros(500), np.linspace(1.0, 30.0, 29_000, endpoint=False)]  # 1000 samples per 1 m/s bin
    p = speed_pdf(v, edges=np.arange(0.0, 31.0, 1.0))
    np.testing.assert_allclose(p.density[1:30], 1 / 29)
    assert p.density[0] == 0.0 and p.n == 29_000 and p.mass == pytest.approx(1.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(10, 2000))
def test_property_conditional_pdfs_integrate_to_one_and_cruise_pdf_to_cruise_share(seed, n):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0, 34, n)
    a = rng.normal(0, 0.8, n)
    pedal = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0, 100, n))
    cruise = rng.random(n) < 0.4
    for p in (speed_pdf(v), accel_pdf(np.clip(a, -2.99, 2.99), v), pedal_pdf(pedal)):
        if p.n:
            assert np.sum(p.density * np.diff(p.edges)) == pytest.approx(1.0)
    sp = speed_pedal_pdf(v, pedal)
    if sp.n:
        assert np.sum(sp.density * np.outer(np.diff(sp.x_edges), np.diff(sp.y_edges))) == pytest.approx(1.0)
    moving = v >= 0.5
    c = cruise_pdf(v, v, cruise, ra.SPEED_EDGES_MPS)
    share = np.count_nonzero(cruise & moving & (v <= 35)) / max(np.count_nonzero(moving & (v <= 35)), 1)
    assert c.mass == pytest.approx(share)


def test_pdf_rejects_bad_edges_and_shapes():
    with pytest.raises(StatisticsInputError, match="strictly increasing"):
        pdf([1.0, 2.0], [0.0, 0.0, 1.0])
    with pytest.raises(StatisticsInputError, match="equal length"):
        accel_pdf([0.1, 0.2], [1.0])


def test_group_shares_exact():
    sa = np.array(["stationary", "stationary", "accelerating", "constant", "decelerating", "constant"], dtype=object)
    on = np.array([True, False, True, True, True, True])
    shares = group_a_shares(sa, on)
    assert shares == {"accelerating": 0.2, "constant": 0.4, "decelerating": 0.2, "stationary": 0.2}
    sb = np.array(["", "braking", "cruise", "cruise", "coasting", "accelerator"], dtype=object)
    v = np.array([0.0, 5.0, 10.0, 10.0, 10.0, 10.0])
    assert group_b_shares(sb, v) == {"braking": 0.2, "cruise": 0.4, "accelerator": 0.2, "coasting": 0.2}


def test_mass_statistics_oracle_and_round_trip():
    s = mass_statistics([40_000.0, 41_100.0, 41_200.0, 42_000.0])
    assert s.mean_kg == pytest.approx(41_075.0) and s.median_kg == pytest.approx(41_150.0)
    assert s.mode_kg == pytest.approx(41_250.0)  # the 41.0–41.5 t bin holds two trips
    assert s.std_kg == pytest.approx(np.std([40_000.0, 41_100.0, 41_200.0, 42_000.0], ddof=1))
    rng = np.random.default_rng(8)
    mu, sigma, n = 41_530.0, 1_610.0, 4000  # Table 2-8, driver 2
    r = mass_statistics(rng.normal(mu, sigma, n))
    assert abs(r.mean_kg - mu) < 4 * sigma / np.sqrt(n)
    assert r.std_kg == pytest.approx(sigma, rel=0.05)
    assert abs(r.mode_kg - mu) < 0.5 * sigma and abs(r.median_kg - mu) < 4 * 1.25 * sigma / np.sqrt(n)
    with pytest.raises(StatisticsInputError, match="at least one finite mass"):
        mass_statistics([np.nan])


def test_welch_t_test_matches_hand_formula_and_detects_table_2_8_difference():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 4.0, 6.0, 8.0, 10.0])
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    t = (a.mean() - b.mean()) / np.sqrt(va + vb)
    dof = (va + vb) ** 2 / (va**2 / 3 + vb**2 / 4)
    w = welch_t_test(a, b)
    assert w.t_statistic == pytest.approx(t) and w.dof == pytest.approx(dof)
    assert w.mean_difference == pytest.approx(-3.5)
    rng = np.random.default_rng(9)  # Table 2-8 means and σ, a few hundred trips each: significantly different
    w = welch_t_test(rng.normal(40_960, 1_880, 400), rng.normal(41_530, 1_610, 400))
    assert w.p_value < 0.01 and w.t_statistic < 0
    with pytest.raises(StatisticsInputError, match="≥ 2 values"):
        welch_t_test([1.0], [1.0, 2.0])


def test_harsh_events_and_idle_time():
    rate = 20.0
    a = np.zeros(2000)
    for start in (100, 500, 900):
        a[start : start + 20] = 2.0  # 1 s above 1.5 m/s²: harsh acceleration
    a[1300:1304] = 2.0  # 0.2 s: too short
    a[1500:1540] = -3.0  # 2 s of hard braking
    h = harsh_events_per_100km(a, 50_000.0, rate_hz=rate)
    assert h["harsh_accel"] == 3 and h["harsh_brake"] == 1
    assert h["harsh_accel_per_100km"] == pytest.approx(6.0) and h["harsh_brake_per_100km"] == pytest.approx(2.0)
    assert np.isnan(harsh_events_per_100km(a, 0.0)["harsh_brake_per_100km"])
    assert event_count([True, True, False, True], 2) == 1
    v = np.r_[np.zeros(400), np.full(600, 10.0)]
    on = np.r_[np.zeros(100, bool), np.ones(900, bool)]
    assert idle_time_s(v, on, rate_hz=rate) == pytest.approx(15.0)


def test_driver_statistics_agree_with_persisted_trip_aggregates():
    """The direct computation and the report aggregates (same bins) give the same PDFs and shares."""
    rng = np.random.default_rng(10)
    n = 6000
    v = np.clip(np.cumsum(rng.normal(0, 0.05, n)) + 12, 0, 33)
    a = np.gradient(v, 0.05)
    pedal = np.clip(rng.normal(30, 25, n), 0, 100)
    cruise = rng.random(n) < 0.35
    sa = np.select([v < 0.5, a > 0.2, a < -0.2], ["stationary", "accelerating", "decelerating"], "constant")
    sb = np.select([v < 0.5, cruise], ["", "cruise"], "accelerator")
    frame = pd.DataFrame(
        {
            "t_s": np.arange(n) / 20.0,
            "valid": True,
            "speed_mps": v,
            "accel_mps2": a,
            "pedal_pct": pedal,
            "cruise": cruise,
            "engine_on": True,
            "state_a": sa,
            "state_b": sb,
        }
    )
    agg = ra.trip_aggregates(frame, {"distance_m": float(v.sum() / 20)})
    s = driver_statistics(v, a, pedal, cruise, sa, sb, np.ones(n, bool))
    np.testing.assert_allclose(s.speed.density, ra.pdf(agg["speed_hist"], ra.SPEED_EDGES_MPS))
    np.testing.assert_allclose(s.pedal.density, ra.pdf(agg["pedal_hist"], ra.PEDAL_EDGES_PCT))
    for k, share in ra.shares(agg["state_a_s"]).items():
        assert s.group_a[k] == pytest.approx(share)
    assert s.distance_m == pytest.approx(agg["distance_m"])
