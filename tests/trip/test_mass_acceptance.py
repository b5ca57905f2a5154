"""Issue 16 item 3 acceptance through the user's path: the mass estimate and the post-drop force.

``haulwise simulate-fleet --archive`` on default settings (2 trucks × 1 day, generated roads on one terrain,
``dem.tif`` written), then ``haulwise pipeline run --archive … --frames …`` with ``--dem dem.tif`` and without,
scored against the truth files only (``bench/mass/mass_score.py``; ``bench/mass/run.py`` prints the same over
more seeds). The estimator's calibration (``MassModel.se_inflation*``) was set on seeds 1–20; seeds 41–43
checked here were not looked at before. (A first check on seeds 31–32 covered the departure mass on 9 of 9
trips but the mass after the drop on 8 of 9; the calibration was then redone on the larger tuning set.)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "mass"))
from mass_score import MassScore, pipeline, score_mass, simulate

pytestmark = [pytest.mark.slow, pytest.mark.isolated]  # a child beside the in-process tests (tests/isolation.py)

SEEDS = (41, 42, 43)


@pytest.fixture(scope="module")
def scores(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[int, bool], MassScore]:
    out: dict[tuple[int, bool], MassScore] = {}
    for seed in SEEDS:
        base = tmp_path_factory.mktemp(f"mass{seed}")
        root = simulate(base / "fleet", seed)
        for with_dem in (True, False):
            tag = "dem" if with_dem else "nodem"
            res = pipeline(
                root, base / f"{tag}.parquet", base / f"frames-{tag}", dem=str(root / "dem.tif") if with_dem else None
            )
            out[seed, with_dem] = s = score_mass(res)
            print(
                f"seed {seed} DEM {with_dem}: improved {s.median_improved:.2f} % (on eq-2.2 trips "
                f"{s.median_improved_where_eq22:.2f} %) vs eq 2.2 {s.median_eq22:.2f} % (n={s.n_eq22}); cover "
                f"{s.coverage:.0%}; post-drop {MassScore._med(s.post_err_pct):.2f} % cover {s.post_coverage:.0%}; "
                f"force after drop {MassScore._med(s.force_err_pct):.2f} % (departure mass "
                f"{MassScore._med(s.force_err_departure_pct):.1f} %)"
            )
    return out


def test_improved_mass_beats_eq22_on_every_seed_with_and_without_dem(scores: dict) -> None:
    for (seed, with_dem), s in scores.items():
        assert np.isfinite(s.err_improved_pct).all(), (seed, with_dem)  # an estimate on every trip
        assert s.n_eq22 > 0, (seed, with_dem)
        assert s.median_improved_where_eq22 < s.median_eq22, (seed, with_dem)
        assert s.median_improved < s.median_eq22, (seed, with_dem)


def test_interval_covers_the_true_mass_on_90_percent_of_trips(scores: dict) -> None:
    """The 95 % interval covers the truth on ≥ 90 % of trips (departure mass) and of all estimated segments."""
    cover = np.concatenate([s.cover_improved for s in scores.values()])
    post = np.concatenate([s.post_cover[np.isfinite(s.post_err_pct)] for s in scores.values()])
    both = np.concatenate([cover, post])
    print(
        f"departure coverage {cover.mean():.0%} of {cover.size}, after the drop {post.mean():.0%} of {post.size}, "
        f"all {both.mean():.0%} of {both.size} (DEM and no-DEM runs counted separately)"
    )
    assert cover.size >= 12 and cover.mean() >= 0.90
    assert post.size >= 12 and both.mean() >= 0.90


def test_frame_carries_the_new_mass_after_a_payload_drop(scores: dict) -> None:
    """After the drop the frame's traction force uses the new mass: it is close to the true force balance, where
    the departure mass would put it far off (the issue saw 2.4× on one trip)."""
    for key, s in scores.items():
        ok = np.isfinite(s.force_err_pct)
        assert ok.sum() >= 4, key
        assert np.median(np.abs(s.post_err_pct[np.isfinite(s.post_err_pct)])) < 5.0, key
        assert np.median(np.abs(s.force_err_pct[ok])) < 10.0, key
        assert (np.abs(s.force_err_pct[ok]) < np.abs(s.force_err_departure_pct[ok])).all(), key
