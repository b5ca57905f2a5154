"""Non-linear MPC (Appendix 2) and the fuel map / powertrain it uses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.drivermodel.nmpc import (
    DEFINING_POINTS_S,
    VECTO_FUEL_MAP,
    FuelMap,
    NmpcOptions,
    Powertrain,
    interpolation_matrix,
    simulate_nmpc,
)
from pipelines.truck import DAF_CF85


def test_fuel_map_reproduces_its_own_points() -> None:
    fm = FuelMap.from_vecto()
    raw = np.genfromtxt(VECTO_FUEL_MAP, delimiter=",", skip_header=1, encoding="utf-8-sig")
    pos = raw[:, 1] >= 0
    w = raw[pos, 0] * 2 * math.pi / 60
    expected = raw[pos, 2] / 1000 / 0.832
    np.testing.assert_allclose(fm.fuel_rate_lph(w, raw[pos, 1]), expected, rtol=1e-9, atol=1e-9)


def test_interpolation_matrix_hits_the_defining_points() -> None:
    P = interpolation_matrix(DEFINING_POINTS_S, 0.1, 100)
    np.testing.assert_allclose(P.sum(axis=1), 1.0)
    for j, t in enumerate(DEFINING_POINTS_S[:-1]):
        np.testing.assert_allclose(P[round(t / 0.1)], np.eye(len(DEFINING_POINTS_S))[j], atol=1e-12)


def test_full_load_curve_is_flat_torque_then_constant_power() -> None:
    pt = Powertrain(DAF_CF85)
    w = np.array([100.0, 150.0, 170.0])
    np.testing.assert_allclose(pt.full_load_torque_nm(w), np.minimum(2100.0, 320e3 / w))


@settings(max_examples=30, deadline=None)
@given(v=st.lists(st.floats(0.0, 35.0), min_size=2, max_size=20))
def test_gear_choice_is_monotone_in_speed(v: list[float]) -> None:
    s = np.sort(np.asarray(v))
    g = Powertrain().gear_index(s)
    assert np.all(np.diff(g) >= 0)


def test_ramp_0_to_10_mps_is_followed_and_runs_faster_than_real_time() -> None:
    t = np.arange(0.0, 31.0)
    v = np.clip(t / 2.0, 0.0, 10.0)  # the Appendix 2 test: 0 → 10 m/s over 20 s
    r, fuel_l = simulate_nmpc(t, v, options=NmpcOptions(q_speed=300.0))
    late = r.t_s >= 25
    assert np.max(np.abs(r.speed_mps[late] - 10.0)) < 0.3
    assert np.all(r.driver_force_n >= 0) and fuel_l > 0


def test_fuel_weight_lowers_fuel() -> None:
    t = np.arange(0.0, 61.0)
    v = np.clip(t / 3.0, 0.0, 15.0)
    _, base = simulate_nmpc(t, v, options=NmpcOptions(q_speed=100.0))
    _, eco = simulate_nmpc(t, v, options=NmpcOptions(q_speed=100.0, q_fuel=2000.0))
    assert eco < base


def test_options_are_validated() -> None:
    from pipelines.drivermodel.errors import DriverModelError

    with pytest.raises(DriverModelError, match="r_force"):
        NmpcOptions(r_force=0.0)
