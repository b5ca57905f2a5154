"""Drive cycles: loaders, units, the §3.3.1 modification and the coastable limit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.drivermodel.cycles import (
    CATALOGUE,
    DriveCycle,
    distance_profile_to_time,
    limit_deceleration,
    list_cycles,
    load_cycle,
    modify_cycle,
)
from pipelines.drivermodel.errors import CycleError


def test_every_shipped_cycle_loads_with_provenance() -> None:
    infos = list_cycles()
    assert {i.name for i in infos} == set(CATALOGUE)
    for i in infos:
        c = load_cycle(i.name)
        assert i.source and i.licence
        assert c.duration_s > 100 and 0 < c.speed_mps.max() < 40


def test_advisor_cycle_is_converted_from_mph() -> None:
    c = load_cycle("hhddt65")
    assert c.speed_mps.max() == pytest.approx(67.1 * 0.44704, rel=1e-9)


def test_vecto_distance_profile_integrates_to_its_length_and_keeps_stops() -> None:
    s = np.array([0.0, 500.0, 1000.0, 2000.0])
    v = np.array([0.0, 15.0, 0.0, 10.0])
    stop = np.array([5.0, 0.0, 30.0, 0.0])
    t, vv, _ = distance_profile_to_time(s, v, np.zeros(4), stop)
    assert float(np.trapezoid(vv, t)) == pytest.approx(2000.0, rel=0.01)
    assert np.max(vv) <= 15.0 + 1e-9
    dwell = np.diff(t)[(vv[:-1] == 0) & (vv[1:] == 0)].sum()
    assert dwell == pytest.approx(35.0, abs=1e-6)


def _synthetic_cycle(peaks: list[float], dwell: list[float]) -> DriveCycle:
    """Trapezoidal trips (accelerate 0.5 m/s², cruise 20 s, decelerate 0.8 m/s²) separated by stops."""
    v: list[np.ndarray] = [np.zeros(20)]
    for p, d in zip(peaks, dwell, strict=True):
        v += [np.arange(0, p, 0.05), np.full(200, p), np.arange(p, 0, -0.08), np.zeros(int(10 * d) + 1)]
    sp = np.concatenate(v)
    t = 0.1 * np.arange(sp.size)
    return DriveCycle("synthetic", t, sp, np.zeros_like(t))


@settings(max_examples=25, deadline=None)
@given(peaks=st.lists(st.floats(3.0, 25.0), min_size=1, max_size=5), data=st.data())
def test_modified_cycle_starts_at_rest_never_stops_and_is_continuous(peaks: list[float], data: st.DataObject) -> None:
    dwell = data.draw(st.lists(st.floats(1.0, 30.0), min_size=len(peaks), max_size=len(peaks)))
    c = _synthetic_cycle(peaks, dwell)
    m = modify_cycle(c, stop_speed_mps=0.5, dt_s=0.1)
    assert m.speed_mps[0] == 0.0
    first = int(np.argmax(m.speed_mps >= 0.5))
    assert np.all(m.speed_mps[first:] >= 0.5)
    assert np.max(np.abs(np.diff(m.speed_mps))) <= np.max(np.abs(np.diff(c.speed_mps))) + 1e-9
    assert m.speed_mps.max() == pytest.approx(max(peaks), abs=0.06)


@settings(max_examples=25, deadline=None)
@given(d=st.floats(0.02, 1.0))
def test_limit_deceleration_is_the_smallest_coastable_profile(d: float) -> None:
    c = load_cycle("cshvr").resample(0.5)
    lim = limit_deceleration(c, d)
    assert np.all(lim.speed_mps >= c.speed_mps - 1e-12)
    assert np.all(np.diff(lim.speed_mps) / 0.5 >= -d - 1e-9)
    np.testing.assert_allclose(limit_deceleration(lim, d).speed_mps, lim.speed_mps, atol=1e-12)


def test_csv_cycle_file_and_errors(tmp_path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "my.csv"
    f.write_text("time_s,speed_mps\n0,0\n1,1\n2,2\n3,2\n")
    c = load_cycle(f)
    np.testing.assert_array_equal(c.speed_mps, [0, 1, 2, 2])
    with pytest.raises(CycleError, match="neither a shipped cycle"):
        load_cycle("no-such-cycle")
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n0,0\n1,1\n")
    with pytest.raises(CycleError, match="time_s"):
        load_cycle(bad)
    with pytest.raises(CycleError, match="never exceeds"):
        modify_cycle(DriveCycle("flat", np.arange(10.0), np.zeros(10), np.zeros(10)))
