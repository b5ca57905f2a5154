"""``bench/mass/mass_score.py: seed_odds`` — the per-seed win rate of the improved mass estimate over eq 2.2.

Checked on generated per-trip errors whose answer is known: an estimator always closer than eq 2.2 wins every
seed, two estimators whose errors are exchangeable win half the resampled seeds, and the observed count is
the number of seeds whose median over the eq-2.2 trips is lower.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "mass"))
from mass_score import MassScore, seed_odds


def _score(improved: list[float], eq22: list[float]) -> MassScore:
    n = len(improved)
    nan = np.full(n, np.nan)
    return MassScore(np.asarray(improved), nan, np.asarray(eq22), np.ones(n, dtype=bool), nan, nan, nan, nan, nan)


def test_observed_wins_are_seeds_whose_median_is_lower() -> None:
    scores = [
        _score([0.5, -1.0, 2.0], [1.0, np.nan, -3.0]),  # eq-2.2 trips: |0.5|,|2.0| vs 1.0, 3.0 -> won
        _score([2.0, 1.0], [0.3, -0.5]),  # lost
        _score([1.0], [np.nan]),  # no eq-2.2 trip: not a seed of the comparison
    ]
    o = seed_odds(scores, draws=2000)
    assert (o.n_seeds, o.n_won, o.n_pairs) == (2, 1, 4)


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=0, max_value=2**31 - 1))
def test_expected_win_rate_matches_known_error_distributions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    better = [_score(list(rng.normal(0, 0.1, 3)), list(rng.normal(0, 10.0, 3))) for _ in range(30)]
    assert seed_odds(better, draws=4000, seed=seed).expected_win > 0.99
    # exchangeable pairs (each trip's two errors also entered the other way round): a fair draw, 50 %
    a, b = rng.normal(0, 1.0, (100, 3)), rng.normal(0, 1.0, (100, 3))
    same = [_score(list(x), list(y)) for x, y in zip(a, b, strict=True)]
    same += [_score(list(y), list(x)) for x, y in zip(a, b, strict=True)]
    assert abs(seed_odds(same, draws=4000, seed=seed).expected_win - 0.5) < 0.05
