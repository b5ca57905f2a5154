"""Harsh-event counts against the emulator's truth (issue 15 item 3), on a generator whose truth has
enough events to check a 10 % target: a hard-braking driver on an urban round (tests/reports/
difficulty_fleet.py:HarshConfig), 6 trips ≈ 72–80 km, ≈ 105 true harsh brakings and 80–90 true harsh
accelerations per seed.

The truth applies the counter's own definition (pipelines/fleet/report_aggregates.py:harsh_events, a < −2
m/s² or a > 1.5 m/s² for ≥ 0.5 s, a the derivative of the 1 Hz Butterworth-filtered speed) to the emulator's
true speed; the count judges the logged wheel speed times its GPS-calibrated scale (pipelines/trip/
wheel_speed.py). The generator was set up on seed 1; the truth's definition and the calibration were chosen
from the pipeline's filter and the tyre model, looked at on seeds 1–6 (README), and seeds 7 and 8 were first
run in this test.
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
@pytest.mark.parametrize("seed", [1, 2, 7, 8])
def test_harsh_event_counts_within_10_percent_of_truth(seed):
    from tests.reports.difficulty_fleet import HarshConfig, harsh_trips

    trips = harsh_trips(HarshConfig(seed=seed))
    km = sum(t.distance_m for t in trips) / 1000
    brk, brk_true = sum(t.harsh_brake for t in trips), sum(t.true_brake for t in trips)
    acc, acc_true = sum(t.harsh_accel for t in trips), sum(t.true_accel for t in trips)
    print(
        f"seed {seed}: {km:.0f} km, harsh brakings {brk} vs {brk_true} true ({100 * (brk / brk_true - 1):+.1f} %), "
        f"harsh accelerations {acc} vs {acc_true} true ({100 * (acc / acc_true - 1):+.1f} %)"
    )
    assert brk_true >= 50 and acc_true >= 50  # the check has enough events
    assert abs(brk - brk_true) <= 0.10 * brk_true
    assert abs(acc - acc_true) <= 0.10 * acc_true
