"""The DrivePlotR reader (pipelines.iotools.driveplotr): units, signs, ignition, errors, the source's own figures."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.iotools.driveplotr import (
    DRIVEPLOTR_CSV,
    DrivePlotRError,
    drive_references,
    haversine_m,
    read_driveplotr,
    write_drive_csvs,
)
from pipelines.tripdata import read_long_csv


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    return pd.read_csv(DRIVEPLOTR_CSV)


@pytest.fixture(scope="module")
def trips() -> dict:
    return read_driveplotr()


def test_every_drive_is_a_phone_only_trip_in_wire_units(table: pd.DataFrame, trips: dict) -> None:
    assert sorted(trips) == sorted(table["drive"].astype(int).unique()) and len(trips) == 28
    d7 = table[table["drive"] == 7]
    t = trips[7]
    assert set(t.signals) == {
        "latitude", "longitude", "altitude", "bearing", "gps_speed", "accel_long", "accel_lat", "accel_vert", "ignition"
    }  # fmt: skip
    np.testing.assert_allclose(t.signals["gps_speed"].values, d7["speed_mph"].to_numpy() * 0.44704)
    np.testing.assert_allclose(t.signals["accel_long"].values, d7["accel_x"].to_numpy() * 9.80665)
    np.testing.assert_allclose(t.signals["accel_lat"].values, -d7["accel_y"].to_numpy() * 9.80665)  # left positive
    np.testing.assert_array_equal(t.signals["ignition"].values, [1.0, 0.0])
    assert t.signals["ignition"].t_s.tolist() == [d7["time_cst"].iloc[0], d7["time_cst"].iloc[-1]]
    assert t.meta["drive"] == 7
    assert "engine_speed" not in t.signals  # the car's OBD is not a truck's FMS
    assert "engine_speed" in read_driveplotr(obd=True)[5].signals


def test_lateral_sign_matches_the_gps_yaw_rate(trips: dict) -> None:
    """Left-positive lateral acceleration ≈ −v ψ̇ (heading clockwise): the reader's sign flip is right."""
    tr = trips[15]
    t = tr.signals["bearing"].t_s
    psi = np.unwrap(np.radians(tr.signals["bearing"].values))
    v = np.interp(t, tr.signals["gps_speed"].t_s, tr.signals["gps_speed"].values)
    lat = np.interp(t, tr.signals["accel_lat"].t_s, tr.signals["accel_lat"].values)
    ok = np.abs(np.gradient(psi, t)) < 1.0
    assert np.corrcoef(lat[ok], -(v * np.gradient(psi, t))[ok])[0, 1] > 0.5


def test_long_csv_round_trip(trips: dict, tmp_path) -> None:
    paths = write_drive_csvs({k: trips[k] for k in (2, 12)}, tmp_path)
    back = read_long_csv(paths[0])
    for name, s in trips[2].signals.items():
        np.testing.assert_allclose(back.signals[name].values, s.values)
        np.testing.assert_allclose(back.signals[name].t_s, s.t_s)


def test_bad_files_name_the_column(tmp_path) -> None:
    p = tmp_path / "x.csv"
    pd.read_csv(DRIVEPLOTR_CSV, nrows=5).drop(columns=["speed_mph"]).to_csv(p, index=False)
    with pytest.raises(DrivePlotRError, match="speed_mph"):
        read_driveplotr(p)
    df = pd.read_csv(DRIVEPLOTR_CSV, nrows=5).astype({"time_cst": object})
    df.loc[2, "time_cst"] = "yesterday"
    df.to_csv(p, index=False)
    with pytest.raises(DrivePlotRError, match=r"time_cst.*row 4"):
        read_driveplotr(p)


def test_drive_references_are_the_sources_own_figures(table: pd.DataFrame) -> None:
    refs = drive_references()
    d = table[table["drive"] == 10]  # no outage: the per-row distances add up to the cumulative column
    cum = d["cumulative_drive_dist_mi"].to_numpy()
    assert refs[10].distance_m == pytest.approx((cum[-1] - cum[0] + d["distance_miles"].iloc[0]) * 1609.344, rel=1e-6)
    assert refs[10].n_gaps == 0 and refs[30].n_gaps == 7
    assert refs[30].path_m == pytest.approx(refs[30].speed_integral_m, rel=0.01)  # a 225 km drive


@settings(max_examples=50, deadline=None)
@given(
    lat=st.floats(min_value=-80, max_value=80),
    lon=st.floats(min_value=-179, max_value=179),
    dlat=st.floats(min_value=-0.01, max_value=0.01),
    dlon=st.floats(min_value=-0.01, max_value=0.01),
)
def test_haversine_is_symmetric_and_additive_on_a_meridian(lat: float, lon: float, dlat: float, dlon: float) -> None:
    a = haversine_m([lat, lat + dlat], [lon, lon + dlon])[0]
    b = haversine_m([lat + dlat, lat], [lon + dlon, lon])[0]
    assert a == pytest.approx(b, abs=1e-6) and a >= 0
    steps = haversine_m([lat, lat + dlat / 2, lat + dlat], [lon, lon, lon])
    assert steps.sum() == pytest.approx(haversine_m([lat, lat + dlat], [lon, lon])[0], abs=1e-6)
    assert haversine_m([lat, lat + 1.0], [lon, lon])[0] == pytest.approx(6371008.8 * np.pi / 180, rel=1e-9)
