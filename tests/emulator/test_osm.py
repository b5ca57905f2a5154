"""Routes on real OSM road networks through real roundabouts, with the SRTM ground elevation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipelines import DATA_DIR
from pipelines.emulator.fleet import FleetConfig, simulate_fleet
from pipelines.emulator.osm import load_osm_network, osm_route
from pipelines.emulator.roads import load_dem_geotiff, to_local

MONACO = str(DATA_DIR / "osm" / "monaco.osm.pbf")
LIECHTENSTEIN = str(DATA_DIR / "osm" / "liechtenstein.osm.pbf")
HARRISBURG = str(DATA_DIR / "osm" / "harrisburg.osm.pbf")


@pytest.fixture(scope="module")
def monaco():
    return load_osm_network(MONACO)


def test_network_has_the_extract_roundabouts_with_split_rings_merged(monaco):
    # data/README: 48 junction=roundabout ways in Monaco, 20 in Liechtenstein; OSM draws some rings as several
    # ways (Rond-Point du Portier: 7), which are one roundabout (issue 16)
    rm = monaco.road_map
    ring_ways = [w for w in rm.ways if w.ring]
    assert len(ring_ways) == 48
    assert len(monaco.roundabouts) == 42
    assert (
        sum(len({w.way_id for w in ring_ways if set(w.nodes.tolist()) & set(r)}) for _, r, _ in monaco.roundabouts)
        == 48
    )
    assert len(load_osm_network(LIECHTENSTEIN).roundabouts) == 15
    # every ring node belongs to exactly one roundabout
    nodes = [n for _, r, _ in monaco.roundabouts for n in r]
    assert len(nodes) == len(set(nodes))


def test_truth_lists_every_junction_passed_with_turn_and_arms():
    """Issue 16 item 2: on OSM routes the truth has every intersection node passed (kind, turn, arms), and one
    crossing per pass of a ring drawn as several ways (with both arm names)."""
    cfg = FleetConfig(trucks=1, days=1, seed=5, routes=1, osm_path=MONACO, osm_roundabouts=3, trips_per_day=(1, 1))
    trip = next(iter(simulate_fleet(cfg)))
    cr = trip.truth.summary["crossings"]
    kinds = {c["kind"] for c in cr}
    assert {"roundabout", "intersection"} <= kinds
    for c in cr:
        assert {"turn_deg", "abs_turn_deg", "manoeuvre", "arms"} <= set(c)
        assert c["manoeuvre"] in ("left", "right", "straight", "u_turn")
        assert c["arms"]
        if c["kind"] == "roundabout":
            assert c["entry_arm"] and c["exit_arm"]  # merged rings: entry and exit are arms, never ring joints
    rm = load_osm_network(MONACO).road_map
    ids = {j.id for j in rm.junctions}
    assert {c["id"] for c in cr} <= ids
    # the route passes no junction node that the truth leaves out
    route_ids = {j.id for j in trip.route.junctions}
    assert route_ids == {c["id"] for c in cr}


def test_route_on_a_grid_without_roundabouts():
    r = osm_route(load_osm_network(HARRISBURG), np.random.default_rng(0), n_roundabouts=3)
    assert r.source == "osm" and r.length_m > 1000
    assert sum(j.kind == "intersection" for j in r.junctions) >= 10


def test_route_passes_real_roundabouts_on_real_roads(monaco):
    dem = load_dem_geotiff(DATA_DIR / "dem" / "monaco_srtm3.tif")
    r = osm_route(monaco, np.random.default_rng(2), n_roundabouts=3, dem=dem)
    rb = [j for j in r.junctions if j.kind == "roundabout"]
    assert len(rb) >= 3
    ring_ids = {f"osm-{wid}" for wid, _, _ in monaco.roundabouts}
    assert {j.id for j in rb} <= ring_ids
    for j in rb:
        cx, cy = to_local(j.centre_lat_deg, j.centre_lon_deg, r.origin_lat_deg, r.origin_lon_deg)
        k = (r.s_m >= j.s_enter_m) & (r.s_m <= j.s_exit_m)
        d = np.hypot(r.x_m[k] - cx, r.y_m[k] - cy)
        assert np.median(d) < j.radius_m + 8.0  # the path runs on the ring
    # every path point lies within a few metres of the OSM node polyline (smoothing only)
    nodes_xy = np.column_stack([monaco.x_m, monaco.y_m])
    sample = np.column_stack([r.x_m[::50], r.y_m[::50]])
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(nodes_xy).query(sample)
    assert np.percentile(dist, 90) < 60.0
    # ground elevation from SRTM; the road follows it with a gradient cap
    ground = dem.elevation_m(r.lat_deg, r.lon_deg)
    np.testing.assert_allclose(r.ground_elevation_m, ground)
    assert np.abs(np.tan(r.grade_rad)).max() <= 0.12 + 1e-9
    json.dumps(r.geometry())


def test_fleet_on_osm_roads():
    cfg = FleetConfig(
        trucks=1, days=1, seed=3, routes=1, osm_path=LIECHTENSTEIN, osm_roundabouts=2, trips_per_day=(1, 1)
    )
    trip = next(iter(simulate_fleet(cfg)))
    assert trip.route.source == "osm"
    crossings = [c for c in trip.truth.summary["crossings"] if c["kind"] == "roundabout"]
    assert len(crossings) >= 2
    assert trip.truth.summary["distance_m"] == pytest.approx(trip.route.length_m, abs=20)


def test_bad_osm_and_dem_paths(tmp_path):
    bad = tmp_path / "x.tif"
    bad.write_text("not a tiff")
    with pytest.raises(ValueError, match="dem_path"):
        FleetConfig(dem_path=str(bad))
    with pytest.raises(ValueError, match="does not exist"):
        load_osm_network(str(tmp_path / "none.osm.pbf"))
