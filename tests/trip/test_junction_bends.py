"""Without a map: manoeuvre grouping, turning centre and the bend rules of issue 16 (thesis §2.3.2 signals).

Synthetic paths only (fast). The rules' thresholds were tuned on emulated trips over real OSM roads of Monaco and
Liechtenstein, seed 1 only (``bench/realroads/tune.py``); seeds 2 and 3 of every region and all of Harrisburg are
the check set (README, "Figures"). These tests check the rules' physical meaning, not those figures.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.trip.junctions import (
    JunctionParams,
    ManoeuvreFeatures,
    detect_junctions,
    group_manoeuvres,
    is_bend,
    turning_centre,
)
from tests.trip.test_junctions import RATE, _path


@st.composite
def _runs(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(0, 12))
    starts, sign, t = [], [], 0
    for _ in range(n):
        t += draw(st.integers(-10, 60))  # negative: overlaps the previous run
        length = draw(st.integers(1, 80))
        starts.append((max(t, 0), max(t, 0) + length))
        sign.append(draw(st.sampled_from([1.0, -1.0])))
        t = max(t, 0) + length
    runs = np.array(sorted(starts), dtype=np.int64).reshape(-1, 2)
    return runs, np.array(sign, dtype=np.float64)


@settings(max_examples=200, deadline=None)
@given(_runs(), st.integers(0, 40))
def test_grouping_partitions_the_runs(data: tuple[np.ndarray, np.ndarray], gap: int) -> None:
    runs, sign = data
    out, pieces, flips = group_manoeuvres(runs, sign, gap_samples=gap)
    assert pieces.sum() == len(runs) and (flips <= pieces - 1).all() and (flips >= 0).all()
    if len(out):
        assert (out[1:, 0] >= out[:-1, 1]).all()  # manoeuvres never overlap
        assert (out[:, 1] > out[:, 0]).all()
    for a, b in runs:  # every run lies inside exactly one manoeuvre
        assert int(np.sum((out[:, 0] <= a) & (out[:, 1] >= b))) == 1


def test_ring_pattern_is_one_manoeuvre_and_an_s_is_two() -> None:
    rlr = np.array([[0, 40], [41, 200], [205, 260]])
    out, pieces, flips = group_manoeuvres(rlr, np.array([-1.0, 1.0, -1.0]), gap_samples=20)
    assert out.tolist() == [[0, 260]] and pieces.tolist() == [3] and flips.tolist() == [2]
    s_bend = np.array([[0, 60], [62, 120]])
    out, pieces, _ = group_manoeuvres(s_bend, np.array([1.0, -1.0]), gap_samples=20)
    assert out.tolist() == s_bend.tolist() and pieces.tolist() == [1, 1]
    apart = np.array([[0, 40], [100, 200], [300, 360]])  # the same signs, but straight road in between
    out, *_ = group_manoeuvres(apart, np.array([-1.0, 1.0, -1.0]), gap_samples=20)
    assert len(out) == 3


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 2.0), min_size=2, max_size=200), st.data())
def test_turning_centre_is_where_half_the_turn_is_done(w: list[float], data: st.DataObject) -> None:
    cum = np.concatenate(([0.0], np.cumsum(w)))
    a = data.draw(st.integers(0, len(w) - 1))
    b = data.draw(st.integers(a + 1, len(w)))
    (i,) = turning_centre(cum, np.array([[a, b]]))
    assert a <= i < b
    if cum[b] > cum[a]:
        half = 0.5 * (cum[a] + cum[b])
        assert cum[i] <= half + 1e-12 and cum[i + 1] >= half - 1e-12


def _features(**kw: float) -> ManoeuvreFeatures:
    base = dict(sustained_share=0.3, stop=False, dip_ratio=0.4, approach_turn_deg=5.0, exit_turn_deg=5.0)
    base.update(kw)
    return ManoeuvreFeatures(*(np.array([base[k]]) for k in ManoeuvreFeatures.__dataclass_fields__))


def test_bend_rules_have_their_physical_meaning() -> None:
    p = JunctionParams()
    turn = np.array([90.0])
    no = np.array([False])
    assert not is_bend(_features(), turn, no, p)[0]  # a sharp turn from a street with a deep speed dip: a junction
    assert is_bend(_features(sustained_share=0.9, dip_ratio=0.9), turn, no, p)[0]  # an arc at road speed
    winding = _features(dip_ratio=0.7, exit_turn_deg=120.0)
    assert is_bend(winding, turn, no, p)[0]  # one of a series of curves, taken at the curve speed
    assert not is_bend(_features(dip_ratio=0.4, exit_turn_deg=120.0), turn, no, p)[0]  # slowed hard: next junction
    assert not is_bend(_features(dip_ratio=0.7, exit_turn_deg=120.0, stop=True), turn, no, p)[0]  # it stopped
    assert not is_bend(winding, turn, np.array([True]), p)[0]  # a ring pattern is never a bend
    assert not is_bend(winding, np.array([200.0]), no, p)[0]  # nor a full hairpin / U-turn (not judged)


def test_hairpin_series_is_dropped_and_a_junction_turn_kept() -> None:
    # mountain curves of 110° (radius 10 m), 30 m apart, at 0.69 of the road speed: a dip, but no junction dip
    r, v_curve, v_road = 10.0, 5.5, 8.0
    hairpins = [(60.0, v_road, 0.0)]
    for k in range(4):
        hairpins += [(np.radians(110) * r / v_curve, v_curve, (-1) ** k / r), (30.0 / v_road, v_road, 0.0)]
    hairpins += [(60.0, v_road, 0.0)]
    t, v, a_lat, lat, lon, _ = _path(hairpins)
    assert len(detect_junctions(t, v, accel_lat_mps2=a_lat, lat_deg=lat, lon_deg=lon)) == 0
    junction = [(60.0, 12.0, 0.0), (np.pi / 2 * 10.0 / 4.5, 4.5, 1 / 10.0), (60.0, 12.0, 0.0)]
    t, v, a_lat, lat, lon, windows = _path(junction)
    ev = detect_junctions(t, v, accel_lat_mps2=a_lat, lat_deg=lat, lon_deg=lon)
    assert len(ev) == 1 and ev["kind"].iloc[0] == "turn"
    assert windows[0][0] <= ev["t_s"].iloc[0] <= windows[0][1]


def test_a_ring_pass_is_one_roundabout_event() -> None:
    r_ring, v = 12.0, 5.0
    segs = [
        (60.0, 12.0, 0.0),
        (np.radians(45) * 8.0 / v, v, -1 / 8.0),  # entry deflection (right, right-hand traffic)
        (np.radians(120) * r_ring / v, v, 1 / r_ring),  # circulation (left)
        (np.radians(75) * 8.0 / v, v, -1 / 8.0),  # exit deflection (right): net 0°, straight over
        (60.0, 12.0, 0.0),
    ]
    t, v_, a_lat, lat, lon, windows = _path(segs)
    ev = detect_junctions(t, v_, accel_lat_mps2=a_lat, lat_deg=lat, lon_deg=lon)
    assert len(ev) == 1 and ev["kind"].iloc[0] == "roundabout"
    assert windows[0][0] <= ev["t_s"].iloc[0] <= windows[-1][1]
    assert RATE == 20.0
