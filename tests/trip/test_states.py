"""Group A/B states and shares (§2.3.1, Tables 2-5/2-6)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipelines.trip.states import StateB, state_a_per_sample, state_b_per_sample, state_shares


def test_state_b_table_2_6_priorities() -> None:
    brake = np.array([1, 1, 0, 0, 0, 0, np.nan])
    cruise = np.array([1, 0, 1, 0, 0, 0, 0])
    pedal = np.array([50, 50, 50, 50, 3, np.nan, 2])
    moving = np.array([1, 1, 1, 1, 1, 1, 0], bool)
    got = state_b_per_sample(brake, cruise, pedal, moving)
    assert got.tolist() == ["braking", "braking", "cruise", "accelerator", "coasting", "", ""]


def test_state_a_spread_from_segments_and_stationary_override() -> None:
    seg = pd.DataFrame({"i_start": [0, 4], "i_end": [4, 9], "state_a": ["accelerating", "constant"]})
    v = np.array([0.1, 1, 2, 3, 4, 4, 4, 4, 4, 4.0])
    got = state_a_per_sample(10, seg, v)
    assert got.tolist() == ["stationary"] + ["accelerating"] * 3 + ["constant"] * 6


def test_shares_sum_to_one_and_distance() -> None:
    states = np.array(["a", "a", "b", "", "b"], dtype=object)
    base = np.array([1, 1, 1, 1, 0], bool)
    v = np.array([10.0, 10.0, 5.0, 5.0, 5.0])
    sh = state_shares(states, base, v, ["a", "b", "c"], rate_hz=1.0)
    assert sh["a"] == {"seconds": 2.0, "share": pytest.approx(2 / 3), "distance_m": 20.0}
    assert sh["b"]["seconds"] == 1.0 and sh["c"]["seconds"] == 0.0
    assert sum(s["share"] for s in sh.values()) == pytest.approx(1.0)
    assert [s.value for s in StateB] == ["braking", "cruise", "accelerator", "coasting"]
