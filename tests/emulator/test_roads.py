"""Generated routes: junction geometry, curvature vs heading, road vs DEM elevation, VECTO legs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines import DATA_DIR
from pipelines.emulator.roads import (
    DemRaster,
    Terrain,
    Zone,
    generate_route,
    load_dem_geotiff,
    read_vdri,
    to_local,
    to_wgs84,
)


@pytest.fixture(scope="module")
def route():
    return generate_route(np.random.default_rng(11), motorway_km=3.0, rural_km=2.0, urban_features=4)


def test_route_has_every_road_feature(route):
    kinds = {j.kind for j in route.junctions}
    assert {"roundabout"} <= kinds and kinds & {"t_junction", "crossroads"}
    zones = set(np.unique(route.zone).tolist())
    assert {Zone.URBAN, Zone.MOTORWAY, Zone.DUAL, Zone.SLIP, Zone.ROUNDABOUT, Zone.YARD} <= zones
    assert any(s.kind == "delivery" for s in route.stops)
    assert np.all(np.diff(route.s_m) == 1.0)


def test_roundabouts_have_realistic_geometry(route):
    from pipelines.emulator.roads import to_local as tl

    for j in (j for j in route.junctions if j.kind == "roundabout"):
        assert 15 <= j.radius_m <= 40 and 3 <= len(j.arms) <= 5
        assert j.entry_arm != j.exit_arm
        # the circulating path keeps about radius − 3.5 m from the centre, clockwise (negative curvature)
        k = (route.s_m >= j.s_enter_m + 3) & (route.s_m <= j.s_exit_m - 3)
        if k.sum() < 10:
            continue
        cx, cy = tl(j.centre_lat_deg, j.centre_lon_deg, route.origin_lat_deg, route.origin_lon_deg)
        d = np.hypot(route.x_m[k] - cx, route.y_m[k] - cy)
        assert np.median(d) == pytest.approx(j.radius_m - 3.5, abs=2.5)
        assert np.median(route.curvature_1pm[k]) < 0


def test_curvature_matches_heading_rate(route):
    h = np.unwrap(np.radians(90.0 - route.bearing_deg))
    rate = np.gradient(h)  # per metre
    np.testing.assert_allclose(
        np.convolve(rate, np.ones(9) / 9, "same")[20:-20],
        np.convolve(route.curvature_1pm, np.ones(9) / 9, "same")[20:-20],
        atol=0.01,
    )


def test_road_runs_in_cuttings_and_on_embankments_so_the_dem_disagrees(route):
    dz = route.road_elevation_m - route.ground_elevation_m
    assert np.abs(dz).max() > 2.0  # cuttings / embankments of metres
    assert np.abs(np.tan(route.grade_rad)).max() <= 0.07 + 1e-9  # gradient cap
    dem = route.dem.elevation_m(route.lat_deg, route.lon_deg)
    g_dem = np.gradient(dem)
    g_true = np.tan(route.grade_rad)
    assert np.sqrt(np.mean((g_dem - g_true) ** 2)) > 0.003


def test_true_grade_is_the_gradient_of_the_true_road_profile(route):
    s, z = route.elevation_profile()
    np.testing.assert_allclose(np.tan(route.grade_rad), np.gradient(z, s), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(lat=st.floats(-60, 60), lon=st.floats(-170, 170), dx=st.floats(-5e4, 5e4), dy=st.floats(-5e4, 5e4))
def test_local_projection_round_trip(lat, lon, dx, dy):
    la, lo = to_wgs84([dx], [dy], lat, lon)
    x, y = to_local(la, lo, lat, lon)
    assert x[0] == pytest.approx(dx, abs=1e-3) and y[0] == pytest.approx(dy, abs=1e-3)


def test_dem_bilinear_is_exact_on_a_plane():
    lats = np.linspace(51.0, 51.1, 12)
    lons = np.linspace(0.0, 0.2, 15)
    glon, glat = np.meshgrid(lons, lats)
    plane = 10 + 300 * (glat - 51) + 50 * glon
    dem = DemRaster(lats, lons, plane, 90.0)
    rng = np.random.default_rng(0)
    la, lo = rng.uniform(51.0, 51.1, 50), rng.uniform(0.0, 0.2, 50)
    np.testing.assert_allclose(dem.elevation_m(la, lo), 10 + 300 * (la - 51) + 50 * lo, atol=1e-9)


def test_terrain_slope_scale():
    t = Terrain.random(np.random.default_rng(3))
    x = np.linspace(0, 20000, 20001)
    g = np.gradient(t.height_m(x, np.zeros_like(x)), x)
    assert 0.005 < np.sqrt(np.mean(g**2)) < 0.2


def test_vecto_cycle_and_monaco_dem_load():
    s, v, _grad, _stop = read_vdri("LongHaul")
    assert s[-1] > 50_000 and v.max() <= 90 and np.all(np.diff(s) >= 0)
    dem = load_dem_geotiff(DATA_DIR / "dem" / "monaco_srtm3.tif")
    z = dem.elevation_m(43.74, 7.42)
    assert -10 < float(z) < 1200
    with pytest.raises(FileNotFoundError, match="Nowhere"):
        read_vdri("Nowhere")


def test_generate_route_rejects_negative_lengths():
    with pytest.raises(ValueError, match="motorway_km"):
        generate_route(np.random.default_rng(0), motorway_km=-1.0)


def test_vecto_landscape_integrates_the_mission_gradient():
    from pipelines.emulator.roads import vecto_landscape

    n, L, A = 6000, 2000.0, 0.03
    ground = np.zeros(n)
    vg = np.full(n, np.nan)
    s = np.arange(1000, 1000 + int(L))
    vg[s] = A * np.sin(2 * np.pi * (s - 1000) / L)
    delta = vecto_landscape(ground, vg)
    expected = A * L / (2 * np.pi) * (1 - np.cos(2 * np.pi * (s - 1000) / L))  # ∫ θ ds (eq. 2.1 inverted)
    np.testing.assert_allclose(delta[s][200:-200], expected[200:-200], atol=0.3)
    assert np.abs(delta[:600]).max() < 1e-3  # zero off the leg (beyond the 60 m taper)


def test_motorway_legs_carry_vecto_gradients(route):
    mw = route.zone == Zone.MOTORWAY
    assert np.std(np.tan(route.grade_rad[mw])) > 0.005
