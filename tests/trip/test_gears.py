"""Gear identification from speed ratios (§2.2.2): round trip from known gears, events, ±2 s mask."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.trip.gears import assign_gears, gear_changes, identify_gears, no_event_within, speed_ratio
from pipelines.truck import DAF_CF85


def test_round_trip_from_known_gears_with_noise() -> None:
    rng = np.random.default_rng(0)
    n = 5000
    gear_true = rng.integers(1, 13, n)
    v = rng.uniform(2, 25, n)
    ratios = np.asarray(DAF_CF85.speed_ratios())
    w = ratios[gear_true - 1] * v * (1 + rng.normal(0, 0.02, n))
    g = assign_gears(speed_ratio(w, v), DAF_CF85.speed_ratios())
    assert np.mean(g == gear_true) > 0.999


def test_no_gear_when_stationary_clutched_or_off_ratio() -> None:
    ratios = np.asarray(DAF_CF85.speed_ratios())
    v = np.array([0.2, 10.0, 10.0, 10.0])
    w = np.array([60.0, ratios[5] * 10, ratios[5] * 10, ratios[5] * 10 * 1.13])  # last: between gears
    clutch = np.array([0.0, 0.0, 1.0, 0.0])
    res = identify_gears(w, v, DAF_CF85, clutch=clutch)
    assert res.gear.tolist() == [0, 6, 0, 0]


def test_gear_change_through_neutral_is_one_event() -> None:
    g = np.array([3, 3, 0, 0, 4, 4, 4, 0, 4, 5])
    ev = gear_changes(g)
    assert np.flatnonzero(ev).tolist() == [4, 9]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.booleans(), min_size=0, max_size=300), st.floats(0.0, 3.0))
def test_no_event_within_matches_brute_force(events: list[bool], window_s: float) -> None:
    e = np.asarray(events, dtype=bool)
    got = no_event_within(e, window_s, 20.0)
    k = round(window_s * 20.0)
    idx = np.flatnonzero(e)
    want = np.array([not np.any(np.abs(idx - i) <= k) for i in range(e.size)], dtype=bool)
    np.testing.assert_array_equal(got, want)


def test_shift_holes_filled_with_nearer_gear_but_long_holes_kept() -> None:
    ratios = DAF_CF85.speed_ratios()
    g = np.array([5, 5, 0, 0, 6, 6, 0, 0, 0, 0, 0, 0, 6])
    r = np.full(g.size, np.nan)
    r[2] = ratios[4] * 0.95  # closer to gear 5
    r[3] = ratios[5] * 1.02  # closer to gear 6
    r[6:12] = ratios[5]
    from pipelines.trip.gears import fill_shift_holes

    out = fill_shift_holes(g, r, ratios, max_len=3)
    assert out.tolist() == [5, 5, 5, 6, 6, 6, 0, 0, 0, 0, 0, 0, 6]
    g2 = np.array([5, 0, 6])
    assert fill_shift_holes(g2, np.array([np.nan, np.nan, np.nan]), ratios, max_len=3).tolist() == [5, 6, 6]
