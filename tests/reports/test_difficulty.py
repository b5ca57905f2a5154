"""The difficulty adjustment of the driver score (pipelines/fleet/difficulty.py): the within-driver fit on
planted data, missing inputs, and the acceptance on emulated drivers of one style doing work of different
difficulty (tests/reports/difficulty_fleet.py).

Seeds of the acceptance: the method was developed on seeds 1–5 (scripts/difficulty_seeds.py): the reach
limit and the wider trip-to-trip mass spread (3.5 t) came after seeds 1 and 5 with 1.5 t (a mass slope from
1.5 t of within-driver spread extrapolated over the 10 t between the groups over-adjusted); shrinking the
slopes was tried there and dropped. The acceptance criterion was then written and run on seeds 6–8.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.fleet import difficulty as dd
from pipelines.fleet import report_aggregates as ra
from service.reports import service as svc
from tests.reports.test_score import _period

EDGES = ra.SPEED_EDGES_MPS


def _agg(mass_t: float, urban: float, stops_km: float, idle: float, harsh: float, method: str = "weighbridge"):
    """A trip's aggregates with the figures the difficulty statistics read: 10 km, idle share ``idle``,
    ``harsh`` events per 100 km (fractional: planted), no pedal/cruise/brake signal."""
    dist = 10_000.0
    g = {
        "n_samples": 1000,
        "distance_m": dist,
        "mass_kg": mass_t * 1000,
        "mass_method": method,
        "mass_assumed": 1.0 if method == "nominal" else 0.0,
        "band_m": {"urban": urban * dist, "rural": 0.0, "motorway": (1 - urban) * dist},
        "n_stops": stops_km * dist / 1000,
        "state_b_s": None,
        "cov_s": {"pedal": 0.0, "engine_on": 1000.0},
        "moving_s": 900.0,
        "high_pedal_high_speed_s": None,
        "cruise_band_m": None,
        "idle_s": idle * 1000.0,
        "engine_on_s": 1000.0,
        "harsh_accel": 0,
        "harsh_brake": harsh * dist / 1e5,
        "speed_hist": np.histogram(np.full(100, 15.0), EDGES)[0].astype(float).tolist(),
    }
    g["speed_hist_no_map"] = g["speed_hist"]
    return g | dd.trip_stats(g)


def test_within_driver_fit_recovers_planted_slopes_and_equalises_the_drivers():
    rng = np.random.default_rng(0)
    beta_idle = np.array([0.005, 0.20, 0.03])  # per t, per urban share, per stop/km
    beta_harsh = np.array([0.05, 2.0, 1.5])
    alpha = {"A": (0.10, 1.0), "B": (0.15, 2.0)}  # the drivers' own idle share and harsh rate at z = 0
    trips = []
    for d, (a_idle, a_harsh) in alpha.items():
        heavy = d == "A"  # A does the harder work: heavier, more urban, more stops
        for _ in range(12):
            z = np.array(
                [rng.normal(38 if heavy else 34, 3), rng.uniform(0.35, 0.7) if heavy else rng.uniform(0.15, 0.5), 0.0]
            )
            z[2] = 0.5 + 1.5 * z[1] + rng.normal(0, 0.1)
            trips.append((d, _agg(*z, a_idle + beta_idle @ z, a_harsh + beta_harsh @ z)))
    fp = _period(trips)
    model = svc.difficulty_model(fp, 90.0)
    assert model.reason is None and model.n_trips == 24
    np.testing.assert_allclose(model.figures["idle_share"].beta, beta_idle, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(model.figures["harsh_per_100km"].beta, beta_harsh, rtol=1e-6, atol=1e-9)
    # adjusted: each driver's own alpha on the fleet's mean work, so only the drivers' own difference is left
    docs = {fp.drivers[i]: svc.score_doc(g, None, 90.0, None, model) for i, g in fp.by_driver.items()}
    ref = np.array([docs["A"]["difficulty"]["fleet_reference"][c] for c in dd.COVARIATES])
    for d, (a_idle, _) in alpha.items():
        sub = docs[d]["difficulty"]["sub_scores"]["idling"]
        assert sub["adjusted_input"] == pytest.approx(a_idle + beta_idle @ ref, rel=1e-6)
        assert docs[d]["difficulty"]["adjusted_score"]["status"] == "estimated"
    raw_idle = {d: docs[d]["sub_scores"]["idling"]["input"]["value"] for d in docs}
    assert raw_idle["A"] > raw_idle["B"]  # before: A idles more (harder work) although B's own share is higher
    adj_idle = {d: docs[d]["difficulty"]["sub_scores"]["idling"]["adjusted_input"] for d in docs}
    assert adj_idle["A"] < adj_idle["B"]  # after: B's own higher idling shows


def test_no_adjustment_without_measured_masses_and_the_reason_says_so():
    trips = [(d, _agg(40, 0.3, 1.0, 0.1, 1.0, method="nominal")) for d in ("A", "B") for _ in range(10)]
    fp = _period(trips)
    doc = svc.score_doc(fp.by_driver[0], None, 90.0, None, svc.difficulty_model(fp, 90.0))
    adj = doc["difficulty"]["adjusted_score"]
    assert adj["value"] is None and adj["status"] == "missing" and "too few trips with a measured mass" in adj["reason"]
    assert doc["difficulty"]["inputs"]["mass_t"]["value"] is None
    assert doc["score"]["value"] is not None  # the score itself is unchanged


def test_too_few_trips_gives_no_adjustment():
    trips = [(d, _agg(40 + k, 0.3, 1.0, 0.1, 1.0)) for d in ("A", "B") for k in range(3)]
    fp = _period(trips)
    model = svc.difficulty_model(fp, 90.0)
    assert model.reason is not None and "6 trips of 2 drivers" in model.reason


def test_count_stops_skips_the_stationary_start_and_short_halts():
    moving = np.array([0] * 100 + [1] * 100 + [0] * 60 + [1] * 50 + [0] * 20 + [1] * 10 + [0] * 100, bool)
    assert dd.count_stops(moving, 20.0) == 2  # the 3 s halt and the end; not the start, not the 1 s halt


@pytest.mark.slow
def test_adjustment_removes_most_of_the_difficulty_bias_of_one_style_on_harder_work():
    """Same style (the generator's truth), half the drivers on mostly heavy urban work: before adjustment
    they score lower, after it the mean gap over the held-out seeds 6–8 is under 2 points and under half the
    raw one (the emulator's noise between drivers of one style over 10 trips is ≈ 2–8 points per driver, so
    means over seeds are asserted; the criterion was written after seeds 1–5, before running 6–8)."""
    from scripts.difficulty_seeds import gaps

    g = np.array([gaps(seed) for seed in (6, 7, 8)])
    print("raw gaps", np.round(g[:, 0], 2), "adjusted gaps", np.round(g[:, 1], 2))
    raw, adj = g[:, 0].mean(), g[:, 1].mean()
    assert raw > 2.0, g  # the bias: harder work scores lower for the same style
    assert abs(adj) < 2.0, g
    assert abs(adj) < raw / 2, g
