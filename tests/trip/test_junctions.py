"""Junction detection (§2.3.2) on paths with known turns: both detectors, GPS only, accelerometer only."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import Transformer

from pipelines.trip.junctions import JunctionParams, detect_junctions, local_xy_m

RATE = 20.0
_INV = Transformer.from_crs("+proj=aeqd +lat_0=51.5 +lon_0=-0.5 +datum=WGS84 +units=m", "EPSG:4326", always_xy=True)


def _path(segments: list[tuple[float, float, float]]):
    """Drive (duration_s, speed_mps, curvature_1pm) segments; returns t, v, a_lat, lat, lon, truth windows."""
    t_parts, v_parts, k_parts = [], [], []
    t0 = 0.0
    windows = []
    for dur, v, k in segments:
        n = int(dur * RATE)
        t_parts.append(t0 + np.arange(n) / RATE)
        v_parts.append(np.full(n, v))
        k_parts.append(np.full(n, k))
        if k and abs(k) > 1 / 100:
            windows.append((t0, t0 + dur))
        t0 += dur
    t, v, k = np.concatenate(t_parts), np.concatenate(v_parts), np.concatenate(k_parts)
    ds = v / RATE
    psi = np.cumsum(k * ds)
    x, y = np.cumsum(ds * np.sin(psi)), np.cumsum(ds * np.cos(psi))
    lon, lat = _INV.transform(x, y)
    return t, v, v * v * k, np.asarray(lat), np.asarray(lon), windows


def test_turn_and_roundabout_found_with_kinds_and_radius() -> None:
    r_turn, r_rb = 15.0, 20.0
    segs = [
        (60, 15, 0),
        (np.pi / 2 * r_turn / 6, 6, 1 / r_turn),
        (40, 15, 0),
        (1.5 * np.pi * r_rb / 7, 7, -1 / r_rb),
        (40, 15, 0),
        (60, 22, 1 / 1000),
    ]  # last: motorway bend
    t, v, a_lat, lat, lon, windows = _path(segs)
    rng = np.random.default_rng(0)
    ev = detect_junctions(t, v, accel_lat_mps2=a_lat + rng.normal(0, 0.05, t.size), lat_deg=lat, lon_deg=lon)
    assert len(ev) == 2
    for (a, b), (_, row) in zip(windows, ev.iterrows(), strict=True):
        assert a - 2 <= row["t_s"] <= b + 2
    assert ev["kind"].tolist() == ["turn", "roundabout"]
    assert ev["detector"].tolist() == ["both", "both"]
    np.testing.assert_allclose(ev["min_radius_m"], [r_turn, r_rb], rtol=0.15)
    np.testing.assert_allclose(ev["turn_deg"], [90, 270], rtol=0.15)


@pytest.mark.parametrize("use", ["gps", "accel"])
def test_single_detector_trips(use: str) -> None:
    segs = [(60, 12, 0), (np.pi / 2 * 15 / 5, 5, -1 / 15), (60, 12, 0)]
    t, v, a_lat, lat, lon, windows = _path(segs)
    if use == "gps":
        ev = detect_junctions(t, v, lat_deg=lat, lon_deg=lon)
    else:
        ev = detect_junctions(t, v, accel_lat_mps2=a_lat)
    assert len(ev) == 1 and ev["detector"].iloc[0] == use
    assert ev["min_radius_m"].iloc[0] == pytest.approx(15.0, rel=0.3)
    assert windows[0][0] - 2 <= ev["t_s"].iloc[0] <= windows[0][1] + 2


def test_straight_road_and_no_inputs_give_no_events() -> None:
    t, v, a_lat, lat, lon, _ = _path([(120, 20, 0)])
    assert len(detect_junctions(t, v, accel_lat_mps2=a_lat, lat_deg=lat, lon_deg=lon)) == 0
    assert len(detect_junctions(t, v)) == 0


def test_thresholds_are_configurable() -> None:
    segs = [(60, 12, 0), (np.pi / 2 * 15 / 5, 5, -1 / 15), (60, 12, 0)]
    t, v, a_lat, *_ = _path(segs)
    strict = JunctionParams(lat_accel_threshold_mps2=5.0)
    assert len(detect_junctions(t, v, accel_lat_mps2=a_lat, params=strict)) == 0


def test_local_projection_is_metric() -> None:
    lat = np.array([51.5, 51.5 + 1 / 111.2])  # ≈ 1 km north
    lon = np.array([-0.5, -0.5])
    x, y = local_xy_m(lat, lon)
    assert np.hypot(x[1] - x[0], y[1] - y[0]) == pytest.approx(1000.0, rel=0.01)
