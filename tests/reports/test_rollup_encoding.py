"""The binary layout of rollup rows (migration 0008): aggregates → (layout, float64 bytes) → aggregates is
exact, keeps ints, nulls, flat dicts and array shapes, and merging decoded parts equals merging the
originals. Synthetic aggregates of the stored shapes (no database); the rows' use in reports is checked
against the trips in ``test_rollup.py``."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipelines.fleet import report_aggregates as ra
from pipelines.fleet import report_rollup as rr


def _agg(rng: np.random.Generator, with_fuel: bool) -> dict[str, Any]:
    return {
        "n_samples": int(rng.integers(100, 10_000)),
        "duration_s": float(rng.uniform(100, 1e4)),
        "fuel_used_l": float(rng.uniform(1, 90)) if with_fuel else None,
        "harsh_brake": int(rng.integers(0, 5)),
        "band_m": {b: float(rng.uniform(0, 1e5)) for b in ("urban", "rural", "motorway")},
        "missing_n": {},
        "speed_pedal_hist": rng.uniform(0, 50, (35, 50)).tolist(),
        "speed_hist": rng.uniform(0, 50, 35).tolist(),
        "empty": [],
    }


def test_encode_decode_is_exact_and_keeps_types() -> None:
    rng = np.random.default_rng(5)
    merged = ra.merge_groups([_agg(rng, i % 2 == 0) for i in range(4)], {"all": np.arange(4)})["all"]
    merged |= {"flag": True, "label": "x", "nested": {"a": {"b": 1}}}
    layout, values = rr.encode_agg(merged)
    back = rr.decode_agg(layout, values)
    assert set(back) == set(merged)
    for k, v in merged.items():
        b = back[k]
        if isinstance(b, np.ndarray):
            assert b.shape == np.asarray(v).shape and np.array_equal(b, np.asarray(v)), k
        else:
            assert b == v and type(b) is type(v), k
    # the histograms, band_m, and n_samples, duration_s, fuel_used_l, harsh_brake, n_trips
    assert len(values) == 8 * (35 * 50 + 35 + 3 + 5)


def test_merging_decoded_parts_equals_merging_the_originals() -> None:
    rng = np.random.default_rng(9)
    aggs = [ra.merge_groups([_agg(rng, i % 3 != 0)], {0: np.arange(1)})[0] for i in range(6)]
    for a in aggs:  # as stored: merged parts without the per-trip lists
        a.pop("trip_masses_kg")
        a.pop("n_trips")
    decoded = [rr.decode_agg(*rr.encode_agg(a)) for a in aggs]
    groups = {"all": np.arange(6), "some": np.array([1, 4])}
    assert ra.merge_groups(decoded, groups) == ra.merge_groups(aggs, groups)


def test_parts_written_before_the_binary_layout_are_still_read() -> None:
    p = rr.Part(3, 7, {"n_samples": 5, "distance_m": 12.5}, 1, [40_000.0], {"2025-01-06": [1.0] * 5}, [], 1, 11, 33)
    old = rr.Part.from_json(3, 7, p.to_json(), 1, 11, 33)
    doc, values = p.encode()
    new = rr.Part.from_json(3, 7, doc, 1, 11, 33, values)
    assert old == p and new == p
