"""Difficulty adjustment on emulated drivers of one style (tests/reports/difficulty_fleet.py): per seed, the
easy-work drivers' lead over the hard-work drivers (group means of the score), raw and adjusted.

    .venv/bin/python scripts/difficulty_seeds.py 1 2 3 4 5

Simulates 40 trips per seed (≈ 25 s each seed); set HAULWISE_TEST_FLEET_CACHE to a folder to keep them.
"""

from __future__ import annotations

import sys

import numpy as np

from service.reports import service as svc
from tests.reports.difficulty_fleet import Config, difficulty_trips
from tests.reports.test_score import _period


def gaps(seed: int) -> tuple[float, float]:
    """(raw, adjusted) mean score of the easy-work drivers minus that of the hard-work drivers."""
    trips = difficulty_trips(Config(seed=seed))
    groups = {t.driver: t.group for t in trips}
    fp = _period([(t.driver, t.agg) for t in trips])
    model = svc.difficulty_model(fp, 90.0)
    if model.reason:
        raise RuntimeError(model.reason)
    raw: dict[str, list[float]] = {"hard": [], "easy": []}
    adj: dict[str, list[float]] = {"hard": [], "easy": []}
    for did, g in fp.by_driver.items():
        doc = svc.score_doc(g, None, 90.0, None, model)
        raw[groups[fp.drivers[did]]].append(doc["score"]["value"])
        adj[groups[fp.drivers[did]]].append(doc["difficulty"]["adjusted_score"]["value"])
    return (
        float(np.mean(raw["easy"]) - np.mean(raw["hard"])),
        float(np.mean(adj["easy"]) - np.mean(adj["hard"])),
    )


def main(seeds: list[int]) -> None:
    rows = np.array([gaps(s) for s in seeds])
    for s, (r, a) in zip(seeds, rows, strict=True):
        print(f"seed {s}: easy-work lead raw {r:+.2f}, adjusted {a:+.2f} points")
    print(
        f"mean raw {rows[:, 0].mean():+.2f}, adjusted {rows[:, 1].mean():+.2f}; "
        f"rms raw {np.sqrt((rows[:, 0] ** 2).mean()):.2f}, adjusted {np.sqrt((rows[:, 1] ** 2).mean()):.2f}"
    )


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1, 2, 3, 4, 5])
