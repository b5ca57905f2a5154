"""Harsh-event counts against the emulator's truth (issue 15 item 3), on a generator whose truth has
enough events to check a 10 % target: a hard-braking driver on an urban round (tests/reports/
difficulty_fleet.py:HarshConfig), 6 trips ≈ 72–80 km, ≈ 105 true harsh brakings and 80–90 true harsh
accelerations per seed.

The truth applies the counter's own definition (pipelines/fleet/report_aggregates.py:harsh_events, a < −2
m/s² or a > 1.5 m/s² for ≥ 0.5 s) to the emulator's true acceleration averaged over 0.25 s. The generator
was set up on seed 1 and checked on seed 2 (README lists both).
"""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.fleet import report_aggregates as ra


def test_harsh_events_definition():
    a = np.zeros(200)
    a[10:20] = -2.5  # 0.5 s: an event
    a[40:49] = -2.5  # 0.45 s: too short
    a[100:130] = 1.8  # 1.5 s acceleration
    a[150] = np.nan
    assert ra.harsh_events(a, 20.0, "brake") == 1
    assert ra.harsh_events(a, 20.0, "accel") == 1


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_harsh_braking_counts_within_10_percent_of_truth(seed):
    from tests.reports.difficulty_fleet import HarshConfig, harsh_trips

    trips = harsh_trips(HarshConfig(seed=seed))
    counted = sum(t.harsh_brake for t in trips)
    true = sum(t.true_brake for t in trips)
    km = sum(t.distance_m for t in trips) / 1000
    print(
        f"seed {seed}: {km:.0f} km, harsh brakings {counted} vs {true} true ({100 * (counted / true - 1):+.1f} %); "
        f"harsh accelerations {sum(t.harsh_accel for t in trips)} vs {sum(t.true_accel for t in trips)} true"
    )
    assert true >= 50  # the check has enough events
    assert abs(counted - true) <= 0.10 * true
