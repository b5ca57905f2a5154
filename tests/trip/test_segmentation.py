"""Douglas-Peucker speed mode (§2.3.1): properties, agreement with a recursive reference, Group A classes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.trip import TripInputError
from pipelines.trip.segmentation import StateA, classify_segment, douglas_peucker_speed, segment_speed


def reference_dp(t: np.ndarray, v: np.ndarray, tol: float) -> list[int]:
    """Straightforward recursive Douglas-Peucker with the vertical error |v − chord(t)|."""

    def rec(a: int, b: int) -> list[int]:
        if b - a < 2:
            return [a, b]
        errs = [abs(v[i] - (v[a] + (v[b] - v[a]) * (t[i] - t[a]) / (t[b] - t[a]))) for i in range(a + 1, b)]
        k = int(np.argmax(errs))
        if errs[k] > tol:
            i = a + 1 + k
            return rec(a, i)[:-1] + rec(i, b)
        return [a, b]

    return rec(0, len(t) - 1) if len(t) > 1 else list(range(len(t)))


speeds = st.lists(st.floats(0, 30, allow_nan=False), min_size=2, max_size=120)
tols = st.floats(0.0, 3.0, allow_nan=False)


def _trace(vals: list[float], seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 1.0, len(vals)))
    return t, np.asarray(vals, dtype=float)


@settings(max_examples=150, deadline=None)
@given(speeds, tols)
def test_end_points_kept_and_dropped_samples_within_tolerance(vals: list[float], tol: float) -> None:
    t, v = _trace(vals)
    k = douglas_peucker_speed(t, v, tol)
    assert k[0] == 0 and k[-1] == len(v) - 1
    assert np.all(np.diff(k) > 0)
    chord = np.interp(t, t[k], v[k])
    assert np.all(np.abs(v - chord) <= tol + 1e-9)


@settings(max_examples=100, deadline=None)
@given(speeds, tols, tols)
def test_monotone_in_tolerance(vals: list[float], t1: float, t2: float) -> None:
    t, v = _trace(vals)
    lo, hi = sorted((t1, t2))
    k_lo = set(douglas_peucker_speed(t, v, lo).tolist())
    k_hi = set(douglas_peucker_speed(t, v, hi).tolist())
    assert k_hi <= k_lo  # a larger tolerance keeps a subset of the points


@settings(max_examples=150, deadline=None)
@given(speeds, tols, st.integers(0, 1000))
def test_agrees_with_recursive_reference(vals: list[float], tol: float, seed: int) -> None:
    t, v = _trace(vals, seed)
    assert douglas_peucker_speed(t, v, tol).tolist() == reference_dp(t, v, tol)


def test_recovers_breakpoints_of_piecewise_linear_speed() -> None:
    # truth: accelerate 0→10 m/s in 20 s, hold 30 s, brake to 0 in 10 s, stand 10 s (noise below tolerance)
    t = np.arange(0, 70, 0.05)
    v_true = np.interp(t, [0, 20, 50, 60, 70], [0, 10, 10, 0, 0])
    rng = np.random.default_rng(3)
    v = v_true + rng.uniform(-0.05, 0.05, t.size)
    seg = segment_speed(t, v, 0.2)
    assert 4 <= len(seg) <= 6
    kept = seg["t_end_s"].to_numpy()
    for corner in (20, 50, 60):
        assert np.min(np.abs(kept - corner)) < 0.5
    for t_mid, state, acc in (
        (10, "accelerating", 0.5),
        (35, "constant", 0.0),
        (55, "decelerating", -1.0),
        (65, "stationary", 0.0),
    ):
        row = seg[(seg["t_start_s"] <= t_mid) & (seg["t_end_s"] > t_mid)].iloc[0]
        assert row["state_a"] == state
        assert row["mean_accel_mps2"] == pytest.approx(acc, abs=0.03)


def test_classify_segment_table_2_5() -> None:
    got = classify_segment([0.3, 0.1, -0.1, -0.5, 0.0], [5, 5, 5, 5, 0.1], [6, 5, 5, 4, 0.2])
    assert got.tolist() == [
        StateA.ACCELERATING,
        StateA.CONSTANT,
        StateA.CONSTANT,
        StateA.DECELERATING,
        StateA.STATIONARY,
    ]


@pytest.mark.parametrize(
    "bad",
    [
        dict(t=[0, 1, 1], v=[0, 1, 2], tol=0.1),
        dict(t=[0, 1, 2], v=[0, np.nan, 2], tol=0.1),
        dict(t=[0, 1, 2], v=[0, 1, 2], tol=-1.0),
        dict(t=[0, 1], v=[0, 1, 2], tol=0.1),
    ],
)
def test_bad_input_raises(bad: dict) -> None:
    with pytest.raises(TripInputError):
        douglas_peucker_speed(np.asarray(bad["t"], float), np.asarray(bad["v"], float), bad["tol"])


def test_degenerate_sizes() -> None:
    assert douglas_peucker_speed(np.zeros(0), np.zeros(0), 0.1).tolist() == []
    assert douglas_peucker_speed(np.array([1.0]), np.array([2.0]), 0.1).tolist() == [0]
    assert len(segment_speed(np.array([1.0]), np.array([2.0]), 0.1)) == 0


def test_simplify_track_in_metres() -> None:
    from pyproj import Transformer

    from pipelines.trip.segmentation import simplify_track

    inv = Transformer.from_crs("+proj=aeqd +lat_0=51.5 +lon_0=-0.5 +datum=WGS84 +units=m", "EPSG:4326", always_xy=True)
    # an L-shaped track: 1 km east then 1 km north, 1 m steps, ±0.3 m noise, one NaN fix
    rng = np.random.default_rng(0)
    x = np.concatenate((np.arange(0, 1000.0), np.full(1000, 1000.0)))
    y = np.concatenate((np.zeros(1000), np.arange(0, 1000.0)))
    lon, lat = inv.transform(x + rng.uniform(-0.3, 0.3, x.size), y + rng.uniform(-0.3, 0.3, y.size))
    lat = np.asarray(lat)
    lat[500] = np.nan
    k = simplify_track(lat, np.asarray(lon), 2.0)
    assert k[0] == 0 and k[-1] == x.size - 1 and 500 not in k
    assert len(k) <= 6
    assert np.min(np.abs(k - 1000)) <= 2  # the corner is kept
