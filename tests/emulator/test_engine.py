"""Engine model: the VECTO 40 t map scaled to thesis Table 2-2."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipelines.emulator.engine import DIESEL_DENSITY_KGPL, build_engine_map, read_vecto_engine
from pipelines.truck import DAF_CF85

ENG = build_engine_map(DAF_CF85)
RPM = 2 * np.pi / 60


def test_full_load_is_table_2_2_inside_the_bands():
    lo, hi = DAF_CF85.torque_band_radps[0], DAF_CF85.power_band_radps[1]
    w = ENG.speed_radps[(ENG.speed_radps >= lo + 2) & (ENG.speed_radps <= hi)]
    expected = np.minimum(DAF_CF85.max_torque_nm, DAF_CF85.max_power_w / w)
    np.testing.assert_allclose(ENG.full_torque(w), expected, rtol=1e-9)
    assert ENG.full_torque(DAF_CF85.max_engine_speed_radps + 1) == 0.0


def test_fuel_is_the_vecto_map_scaled_by_the_torque_ratio():
    fmap, fld = read_vecto_engine()
    k = DAF_CF85.max_torque_nm / fld[:, 1].max()
    # on VECTO grid points inside the map: fuel(w, k T) = k · fuel_vecto(w, T)
    pts = fmap[(fmap[:, 1] >= 0) & (fmap[:, 0] >= 800) & (fmap[:, 0] <= 1800)]
    got = ENG.fuel_rate_gph(pts[:, 0] * RPM, pts[:, 1] * k)
    np.testing.assert_allclose(got, k * pts[:, 2], rtol=0.03, atol=30.0)


@given(w=st.floats(70.0, 185.0), t1=st.floats(0.0, 2000.0), t2=st.floats(0.0, 2000.0))
def test_fuel_rate_increases_with_torque(w, t1, t2):
    lo, hi = sorted((t1, t2))
    assert ENG.fuel_rate_gph(w, hi) >= ENG.fuel_rate_gph(w, lo) - 1e-9


def test_best_bsfc_is_that_of_a_modern_diesel():
    w = np.linspace(90, 170, 41)[:, None]
    t = np.linspace(600, 2000, 29)[None, :]
    bsfc = ENG.fuel_rate_gph(w, t) / (w * t / 1000.0)  # g/kWh
    assert 180.0 < bsfc.min() < 205.0
    assert ENG.fuel_rate_gph(130.0, -50.0) == 0.0  # overrun fuel cut-off
    idle_lph = ENG.fuel_rate_lph(ENG.idle_radps, 0.0)
    assert 1.0 < idle_lph < 3.0
    gph = ENG.fuel_rate_gph(130.0, 1000.0)
    assert ENG.fuel_rate_lph(130.0, 1000.0) == pytest.approx(gph / (1000 * DIESEL_DENSITY_KGPL))
