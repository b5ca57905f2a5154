"""Tests of the fleet-map sample selection (thesis §2.2.6, §2.2.7)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines import columns as cols
from pipelines.fleet.selection import (
    InsufficientData,
    MapDataError,
    SelectionReport,
    pedal_rate_pct_per_s,
    select_samples,
    selection_masks,
)


def _frame(n: int, rng: np.random.Generator, *, p_flag: float = 0.2, mass_kg: float = 41900.0) -> pd.DataFrame:
    """A frame whose flags are random; the expected mask is computed from them in the test."""
    t = np.arange(n) / 20.0
    return pd.DataFrame(
        {
            cols.T_S: 1.7e9 + t,
            cols.VALID: rng.random(n) > p_flag / 2,
            cols.SPEED_MPS: rng.uniform(0.0, 25.0, n),
            cols.PEDAL_PCT: np.full(n, 40.0),  # constant pedal: steady everywhere
            cols.BRAKE: rng.random(n) < p_flag,
            cols.CRUISE: rng.random(n) < p_flag,
            cols.NO_GEAR_CHANGE_2S: rng.random(n) > p_flag,
            cols.GEAR: np.where(rng.random(n) < p_flag / 2, 0, rng.integers(1, 13, n)),
            cols.MASS_VALID: rng.random(n) > p_flag / 2,
            cols.MASS_KG: np.full(n, mass_kg),
            cols.TRACTION_FORCE_N: rng.normal(5000.0, 1000.0, n),
            cols.FUEL_RATE_LPH: rng.uniform(0.0, 50.0, n),
        }
    )


def _expected(f: pd.DataFrame, min_speed: float = 1.0) -> np.ndarray:
    return (
        f[cols.VALID].to_numpy()
        & (f[cols.SPEED_MPS].to_numpy() >= min_speed)
        & ~f[cols.BRAKE].to_numpy()
        & ~f[cols.CRUISE].to_numpy()
        & f[cols.NO_GEAR_CHANGE_2S].to_numpy()
        & (f[cols.GEAR].to_numpy() > 0)
        & f[cols.MASS_VALID].to_numpy()
    )


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 400), p=st.floats(0.0, 0.6))
def test_traction_mask_is_the_conjunction_of_criteria(seed: int, n: int, p: float) -> None:
    f = _frame(n, np.random.default_rng(seed), p_flag=p)
    (mask,), report = selection_masks([f], "traction")
    np.testing.assert_array_equal(mask, _expected(f))
    assert report.n_selected == int(_expected(f).sum())
    assert report.n_cruise == int(f[cols.CRUISE].sum())
    assert report.n_brake == int(f[cols.BRAKE].sum())
    assert report.n_gear_change == int((~f[cols.NO_GEAR_CHANGE_2S] | (f[cols.GEAR] == 0)).sum())
    assert report.n_mass_changed == int((~f[cols.MASS_VALID]).sum())
    assert report.n_total == n


def test_fuel_mass_band_is_inclusive_and_counted() -> None:
    rng = np.random.default_rng(1)
    frames = [_frame(200, rng, p_flag=0.0, mass_kg=m) for m in (41800.0, 41900.0, 42000.0, 42000.5, 39000.0)]
    sel, report = select_samples(frames, "fuel")
    assert set(sel["trip"].unique()) == {0, 1, 2}
    assert report.n_outside_mass_band == 400
    assert report.mass_band_kg == (41800.0, 42000.0)
    _, report2 = select_samples(frames, "fuel", mass_band_kg=(38000.0, 40000.0))
    assert report2.n_selected == int((frames[4][cols.SPEED_MPS] >= 1.0).sum())


def test_traction_selection_ignores_mass_band() -> None:
    frames = [_frame(100, np.random.default_rng(2), p_flag=0.0, mass_kg=30000.0)]
    _, report = select_samples(frames, "traction")
    assert report.n_outside_mass_band == 0
    assert report.n_selected > 0


@settings(max_examples=40, deadline=None)
@given(slope=st.floats(-200.0, 200.0), offset=st.floats(0.0, 50.0))
def test_pedal_rate_of_a_ramp_is_its_slope(slope: float, offset: float) -> None:
    t = np.arange(200) / 20.0
    rate = pedal_rate_pct_per_s(t, offset + slope * t)
    np.testing.assert_allclose(rate, slope, rtol=1e-9, atol=1e-9)


def test_steady_state_drops_pedal_movement_only_for_fuel() -> None:
    n = 400
    f = _frame(n, np.random.default_rng(3), p_flag=0.0)
    t = np.arange(n) / 20.0
    # 0–10 s constant, 10–20 s a 30 %/s ramp (above the 10 %/s default)
    f[cols.PEDAL_PCT] = np.where(t < 10.0, 20.0, 20.0 + 30.0 * (t - 10.0)).clip(0, 100)
    f[cols.SPEED_MPS] = 10.0
    (m_fuel,), rep = selection_masks([f], "fuel")
    (m_dyn,), _ = selection_masks([f], "fuel", steady_state=False)
    (m_trac,), _ = selection_masks([f], "traction")
    ramp = (t > 10.6) & (f[cols.PEDAL_PCT].to_numpy() < 99.0)
    flat = t < 9.4
    assert not m_fuel[ramp].any() and m_fuel[flat].all()
    assert m_dyn.all() and m_trac.all()
    assert rep.steady_state and rep.n_not_steady > 0


def test_selection_returns_copies_and_does_not_mutate_input() -> None:
    f = _frame(300, np.random.default_rng(4))
    before = f.copy(deep=True)
    sel, _ = select_samples([f], "traction")
    sel.loc[:, cols.SPEED_MPS] = -1.0
    pd.testing.assert_frame_equal(f, before)


def test_errors_name_the_problem() -> None:
    f = _frame(10, np.random.default_rng(5)).drop(columns=[cols.CRUISE])
    with pytest.raises(MapDataError, match="cruise"):
        select_samples([f], "traction")
    with pytest.raises(MapDataError, match="sequence"):
        select_samples(_frame(10, np.random.default_rng(5)), "traction")  # type: ignore[arg-type]
    with pytest.raises(MapDataError, match="kind"):
        select_samples([], "speed")  # type: ignore[arg-type]
    with pytest.raises(MapDataError, match="mass_band_kg"):
        select_samples([], "fuel", mass_band_kg=(42000.0, 41000.0))
    assert issubclass(InsufficientData, ValueError)


def test_report_is_json_ready() -> None:
    _, report = select_samples([_frame(50, np.random.default_rng(6))], "fuel")
    d = report.to_dict()
    assert SelectionReport(**{**d, "mass_band_kg": tuple(d["mass_band_kg"])}) == report
    assert "n_selected" in report.summary()


def test_busiest_mass_band_is_chosen_from_the_trucks_own_masses() -> None:
    """Issue 18: a truck loaded at 38.7–41.2 t gets the 200 kg band holding most of its moving samples with a
    valid mass (the truth: 3 trips near 38.7 t, one at 41.2 t), never the thesis' empty 41.8–42.0 t."""
    from pipelines.fleet.selection import busiest_mass_band

    rng = np.random.default_rng(3)
    frames = [_frame(400, rng, p_flag=0.0, mass_kg=m) for m in (38700.0, 38750.0, 38850.0, 41200.0)]
    lo, hi = busiest_mass_band(frames)  # type: ignore[misc]
    assert (lo, hi) == (38700.0, 38900.0)
    _, report = select_samples(frames, "fuel", mass_band_kg=(lo, hi))
    assert report.n_outside_mass_band == 400  # only the 41.2 t trip lies outside
    none = _frame(50, rng, p_flag=0.0)
    none[cols.MASS_VALID] = False
    assert busiest_mass_band([none]) is None and busiest_mass_band([]) is None
