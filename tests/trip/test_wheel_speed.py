"""The wheel-speed scale calibrated against GPS speed (pipelines/trip/wheel_speed.py), on generated speeds whose
true scale the tests know."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.trip.wheel_speed import wheel_speed_scale


def _drive(rng: np.random.Generator, n: int = 20 * 900) -> np.ndarray:
    """A 15-minute speed trace at 20 Hz: random steady cruises joined by ramps, with stops."""
    v = np.empty(n)
    i, cur = 0, 0.0
    while i < n:
        target = float(rng.choice([0.0, rng.uniform(6, 25)]))
        ramp = max(1, int(abs(target - cur) / 1.0 * 20))  # 1 m/s²
        hold = int(rng.uniform(20, 120) * 20)
        seg = np.r_[np.linspace(cur, target, ramp), np.full(hold, target)]
        v[i : i + seg.size] = seg[: n - i]
        i += seg.size
        cur = target
    return v


@settings(max_examples=25, deadline=None)
@given(scale=st.floats(0.95, 1.05), seed=st.integers(0, 2**16))
def test_recovers_the_tyre_scale(scale: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    v = _drive(rng)
    wheel = v / scale + rng.normal(0, 0.08 / 3.6, v.size)  # the logger's CAN noise
    gps = np.repeat(np.maximum(v[::20] + rng.normal(0, 0.15, v[::20].size), 0), 20)[: v.size]  # 1 Hz, held
    k = wheel_speed_scale(wheel, gps)
    if np.count_nonzero(v > 6) < 1200:
        return
    assert k is not None
    assert abs(k - scale) < 0.004


def test_no_scale_without_enough_steady_driving() -> None:
    v = np.r_[np.zeros(2000), np.full(600, 15.0)]  # 30 s of driving: too little
    assert wheel_speed_scale(v, v) is None
    assert wheel_speed_scale(np.full(5000, 15.0), np.full(5000, np.nan)) is None  # no GPS speed
    assert wheel_speed_scale(np.full(5000, 15.0), np.full(4000, 15.0)) is None  # not one grid


def test_an_implausible_ratio_gives_no_scale() -> None:
    v = np.full(5000, 15.0)
    assert wheel_speed_scale(v, 1.3 * v) is None  # a mis-set tachograph or a wrong signal, not a tyre
    assert wheel_speed_scale(v, 1.02 * v) == pytest.approx(1.02)
