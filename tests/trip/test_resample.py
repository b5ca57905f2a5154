"""Resampling onto the 20 Hz grid (§2.2.1): identity, interpolation kinds, gaps, messy input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.signals import Interp, from_si
from pipelines.trip import TripInputError
from pipelines.trip.resample import (
    build_grid,
    clean_series,
    data_spans,
    gap_intervals,
    resample_series,
    resample_trip,
    valid_runs,
)
from pipelines.tripdata import from_columns


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=1, max_size=200))
def test_uniform_grid_onto_itself_is_identity(vals: list[float]) -> None:
    t = 1000.0 + np.arange(len(vals)) / 20.0
    v = np.asarray(vals)
    for kind in Interp:
        out, gaps = resample_series(t, v, t, kind, 2.0)
        np.testing.assert_allclose(out, v, rtol=0, atol=1e-9)
        assert gaps == ()


def test_linear_is_exact_on_linear_signal_and_previous_holds() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    grid = np.arange(0, 3.01, 0.05)
    lin, _ = resample_series(t, 2 * t + 1, grid, Interp.LINEAR, 2.0)
    np.testing.assert_allclose(lin, 2 * grid + 1, atol=1e-12)
    prev, _ = resample_series(t, np.array([0.0, 1.0, 0.0, 1.0]), grid, Interp.PREVIOUS, 2.0)
    np.testing.assert_array_equal(prev, np.floor(grid + 1e-9) % 2)


def test_long_gap_is_marked_not_bridged() -> None:
    t = np.concatenate((np.arange(0, 10, 0.05), np.arange(20, 30, 0.05)))
    grid = build_grid([(0.0, 29.95)])
    out, gaps = resample_series(t, np.ones(t.size), grid.t_s, Interp.LINEAR, 2.0)
    inside = (grid.t_s > t[199] + 1e-9) & (grid.t_s < 20 - 1e-9)
    assert np.isnan(out[inside]).all()
    assert np.isfinite(out[~inside]).all()
    assert gaps == ((pytest.approx(9.95), pytest.approx(20.0)),)


def test_clean_series_sorts_dedups_and_drops_nan_without_mutating() -> None:
    t = np.array([3.0, 1.0, 2.0, 2.0, np.nan, 4.0])
    v = np.array([30.0, 10.0, 20.0, 21.0, 5.0, np.nan])
    t0, v0 = t.copy(), v.copy()
    tc, vc = clean_series(t, v)
    np.testing.assert_array_equal(tc, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(vc, [10.0, 21.0, 30.0])  # last value of the duplicated timestamp
    np.testing.assert_array_equal(t, t0)
    np.testing.assert_array_equal(v, v0)
    with pytest.raises(TripInputError):
        clean_series(np.zeros(3), np.zeros(2))


def test_clock_jump_is_cut_out_of_the_grid() -> None:
    t = np.concatenate((np.arange(0, 10, 0.05), 1e6 + np.arange(0, 10, 0.05)))
    spans = data_spans([t], max_hole_s=300.0)
    assert spans == [(0.0, pytest.approx(9.95)), (1e6, pytest.approx(1e6 + 9.95))]
    grid = build_grid(spans, 20.0)
    assert len(grid) == 400
    assert grid.span_starts.tolist() == [0, 200]
    assert gap_intervals(grid) == [{"t_start_s": pytest.approx(9.95), "t_end_s": 1e6}]


def test_resample_trip_converts_to_si_and_keeps_native_spacing() -> None:
    t_fast = np.arange(0, 10, 0.05)
    t_slow = np.arange(0, 10, 1.0)  # 1 Hz signal: 1 s spacing is not a gap
    raw = from_columns(
        {
            "wheel_speed": (t_fast, from_si("wheel_speed", np.full(t_fast.size, 10.0))),
            "engine_speed": (t_slow, from_si("engine_speed", np.full(t_slow.size, 150.0))),
            "latitude": (t_slow, np.full(t_slow.size, 52.0)),
        }
    )
    rs = resample_trip(raw, ["wheel_speed", "engine_speed", "latitude", "gps_speed"], max_gap_s=0.5)
    np.testing.assert_allclose(rs.values["wheel_speed"], 10.0)
    fin = np.isfinite(rs.values["latitude"])
    assert fin.sum() == np.count_nonzero(rs.grid.t_s <= 9.0 + 1e-9)
    np.testing.assert_allclose(rs.values["engine_speed"][np.isfinite(rs.values["engine_speed"])], 150.0)
    assert "gps_speed" not in rs.values


def test_valid_runs() -> None:
    assert valid_runs(np.array([0, 1, 1, 0, 1], bool)).tolist() == [[1, 3], [4, 5]]
    assert valid_runs(np.zeros(0, bool)).shape == (0, 2)


@settings(max_examples=50, deadline=None)
@given(
    n=st.integers(min_value=2, max_value=200),
    k=st.integers(min_value=1, max_value=8),
    c=st.floats(min_value=-50, max_value=50, allow_nan=False),
)
def test_bin_mean_series_keeps_constants_and_the_sum(n: int, k: int, c: float) -> None:
    """Samples k times faster than the grid: a constant stays constant, each cell holds the mean of its own
    samples (so the total is kept), and a series already on the grid is returned unchanged."""
    from pipelines.trip.resample import bin_mean_series

    g = 1000.0 + np.arange(n) * 0.05
    t = 1000.0 - 0.025 + (np.arange(n * k) + 0.5) * 0.05 / k  # k samples inside each grid cell
    x = c + np.sin(np.arange(n * k))
    y = bin_mean_series(t, x, g)
    np.testing.assert_allclose(y, x.reshape(n, k).mean(axis=1), atol=1e-9)
    np.testing.assert_allclose(bin_mean_series(t, np.full(t.size, c), g), c, atol=1e-9)
    np.testing.assert_allclose(bin_mean_series(g, x[:n], g), x[:n], atol=1e-12)


def test_bin_mean_series_does_not_fill_holes() -> None:
    from pipelines.trip.resample import bin_mean_series

    g = np.concatenate((np.arange(0, 1, 0.05), 100 + np.arange(0, 1, 0.05)))  # a hole cut out of the grid
    t = np.arange(0, 101, 0.01)
    y = bin_mean_series(t, t, g)
    assert np.isfinite(y).all() and np.abs(y - g).max() < 0.011  # samples in the hole go nowhere
