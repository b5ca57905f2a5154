"""Display downsampling and harsh events of the trip page (pipelines/trip/track.py) on generated series whose
truth the tests know: a speed profile with planted harsh brakings/accelerations, a track with planted corners."""

from __future__ import annotations

import numpy as np

from pipelines.trip.track import harsh_events, lttb, lttb_track


def test_lttb_keeps_the_ends_the_peaks_and_at_most_n_points():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 3600.0, 0.05)
    y = 60 + 5 * np.sin(t / 200) + rng.normal(0, 0.3, t.size)
    spikes = [8000, 30000, 61000]
    y[spikes] = [120.0, -10.0, 140.0]
    y[12345] = np.nan
    idx = lttb(t, y, 500)
    assert idx.size <= 500 and idx[0] == 0 and idx[-1] == t.size - 1
    assert np.all(np.diff(idx) > 0) and 12345 not in idx
    assert set(spikes) <= set(idx.tolist())
    # fewer samples than asked: all of them
    assert lttb(t[:100], y[:100], 500).tolist() == list(range(100))


def test_lttb_track_keeps_the_corners_of_a_square_route():
    # a 4 km square walked at 1 m steps: the three inner corners must survive a cut to 50 points
    step = 1.0 / 111_320.0
    n = 1000
    lat0, lon0 = 51.5, 0.3
    c = np.cos(np.radians(lat0))
    legs = [
        (np.full(n, lat0), lon0 + np.arange(n) * step / c),
        (lat0 + np.arange(n) * step, np.full(n, lon0 + n * step / c)),
        (np.full(n, lat0 + n * step), lon0 + (n - np.arange(n)) * step / c),
    ]
    lat = np.concatenate([a for a, _ in legs])
    lon = np.concatenate([b for _, b in legs])
    idx = lttb_track(lat, lon, 50)
    assert idx.size <= 50
    for corner in (n, 2 * n):  # the first sample of legs 2 and 3 is the corner
        assert np.min(np.abs(idx - corner)) <= 1, corner


def test_harsh_events_found_where_planted():
    # 20 Hz wheel speed, cruising at 20 m/s with planted events (truth: kind, start, duration, acceleration)
    rate = 20.0
    t = np.arange(0.0, 600.0, 1 / rate)
    a = np.zeros_like(t)
    planted = [("harsh_brake", 100.0, 2.0, -3.0), ("harsh_accel", 250.0, 3.0, 2.0), ("harsh_brake", 400.0, 1.5, -2.6)]
    mild = [(500.0, 3.0, -1.2)]  # ordinary braking: not harsh
    for _, t0, d, acc in planted:
        a[(t >= t0) & (t < t0 + d)] = acc
    for t0, d, acc in mild:
        a[(t >= t0) & (t < t0 + d)] = acc
    v = 20.0 + np.cumsum(a) / rate
    v += np.random.default_rng(5).normal(0, 0.02, v.size)  # wheel-tick jitter
    ev = harsh_events(t, v, 1.5, -2.0, 0.5)
    assert [e.kind for e in ev] == [k for k, *_ in planted]
    for e, (_, t0, d, acc) in zip(ev, planted, strict=True):
        assert t0 - 1.0 <= e.t_peak_s <= t0 + d + 1.0
        assert abs(e.peak_mps2 - acc) < 0.3
