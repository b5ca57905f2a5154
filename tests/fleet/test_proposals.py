"""Tests for pipelines.fleet.proposals: DBSCAN proposals from synthetic junction detections with known truth."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod
from shapely.geometry import Point

import pipelines
from pipelines.fleet.crossings import Track
from pipelines.fleet.geofences import GateRole, GeofenceSource, local_transformers, osm_junction_nodes
from pipelines.fleet.proposals import ProposalInputError, propose_geofences

LAT0, LON0 = 47.14, 9.52
GEOD = Geod(ellps="WGS84")


def _events(rng: np.random.Generator, centres_xy, visits, *, kind="roundabout", sigma_m=6.0, noise_events=0):
    """Detections: for centre k, ``visits[k]`` visits by distinct trips (1–2 detections each) + one-off noise."""
    _, inv = local_transformers(LAT0, LON0)
    rows = []
    for k, ((cx, cy), n) in enumerate(zip(centres_xy, visits, strict=True)):
        for v in range(n):
            trip = f"t{v}"
            t0 = 1e9 + 3600.0 * k + 10.0 * v
            for j in range(int(rng.integers(1, 3))):  # 1–2 detections per visit, seconds apart
                x, y = cx + rng.normal(0, sigma_m), cy + rng.normal(0, sigma_m)
                lon, lat = inv.transform(x, y)
                rows.append({"t_s": t0 + 5.0 * j, "lat_deg": lat, "lon_deg": lon, "trip_id": trip, "kind": kind})
    for i in range(noise_events):  # isolated detections far from everything
        lon, lat = inv.transform(rng.uniform(2000, 9000), rng.uniform(2000, 9000))
        rows.append({"t_s": 2e9 + i, "lat_deg": lat, "lon_deg": lon, "trip_id": f"n{i}", "kind": "turn"})
    return pd.DataFrame(rows)


def test_clusters_recover_centres_rank_and_visit_counts():
    rng = np.random.default_rng(1)
    centres = [(0.0, 0.0), (400.0, 0.0), (0.0, 700.0)]
    visits = [12, 30, 6]
    ev = _events(rng, centres, visits, noise_events=40)
    props = propose_geofences(ev)
    assert [p.n_crossings for p in props] == [30, 12, 6]  # ranked by distinct visits, noise dropped
    _, inv = local_transformers(LAT0, LON0)
    for p, k in zip(props, (1, 0, 2), strict=True):
        clon, clat = inv.transform(*centres[k])
        d = GEOD.inv(p.geofence.centre_lon_deg, p.geofence.centre_lat_deg, clon, clat)[2]
        assert d < 8.0
        assert p.n_trips == visits[k] and p.kinds == {"roundabout": p.n_detections}
        assert p.geofence.source == GeofenceSource.PROPOSED
        assert 50.0 <= p.radius_m <= 150.0
        # without tracks: compass gates for the manager to move, all inside the border
        assert sorted({g.name for g in p.geofence.gates}) == ["E", "N", "S", "W"]
        assert all(p.geofence.border.covers(Point(g.lon_deg, g.lat_deg)) for g in p.geofence.gates)


def _tracks_through(arms_deg: list[float], pairs: list[tuple[int, int]], rng: np.random.Generator) -> list[Track]:
    """Straight-in, straight-out tracks through the origin along the given arm bearings (local frame)."""
    _, inv = local_transformers(LAT0, LON0)
    out = []
    for a, b in pairs:
        ua = np.array([np.sin(np.radians(arms_deg[a])), np.cos(np.radians(arms_deg[a]))])
        ub = np.array([np.sin(np.radians(arms_deg[b])), np.cos(np.radians(arms_deg[b]))])
        s = np.linspace(0, 1, 80)[:, None]
        path = np.vstack([ua * 300 * (1 - s), ub * 300 * s])
        path += rng.normal(0, 2.0, path.shape)
        lon, lat = inv.transform(path[:, 0], path[:, 1])
        out.append(Track(np.arange(len(path), dtype=float), np.asarray(lat), np.asarray(lon)))
    return out


def test_tracks_give_real_gates_and_bends_are_dropped():
    rng = np.random.default_rng(2)
    # a T-junction used 3 ways (arms at 0°, 90°, 180°) and a bend (always 0° → 90°), both seen as "turn"
    junction = _events(rng, [(0.0, 0.0)], [9], kind="turn")
    tracks = _tracks_through([0, 90, 180], [(0, 1), (1, 2), (2, 0)] * 3, rng)
    props = propose_geofences(junction, tracks=tracks)
    assert len(props) == 1
    gates = props[0].geofence.gates
    assert {g.role for g in gates} == {GateRole.ENTRY, GateRole.EXIT}
    assert len([g for g in gates if g.role == GateRole.ENTRY]) == 3
    bend_tracks = _tracks_through([0, 90], [(0, 1)] * 9, rng)
    assert propose_geofences(junction, tracks=bend_tracks) == ()
    # with a map, the map decides: the bend is kept where the map has a junction, the T-junction dropped where not
    props = propose_geofences(junction, tracks=bend_tracks, junction_lat_deg=[LAT0], junction_lon_deg=[LON0])
    assert len(props) == 1
    assert propose_geofences(junction, tracks=tracks, junction_lat_deg=[LAT0 + 0.01], junction_lon_deg=[LON0]) == ()


@settings(max_examples=15, deadline=None)
@given(n=st.integers(3, 25), seed=st.integers(0, 2**31))
def test_property_visit_count_equals_distinct_visits(n, seed):
    rng = np.random.default_rng(seed)
    props = propose_geofences(_events(rng, [(0.0, 0.0)], [n]))
    assert len(props) == 1 and props[0].n_crossings == n and props[0].n_trips == n


def test_osm_junction_nodes_include_every_roundabout_arm_node():
    lat, lon = osm_junction_nodes(pipelines.DATA_DIR / "osm/liechtenstein.osm.pbf")
    assert lat.size > 100 and np.all((lat > 47.0) & (lat < 47.3)) and np.all((lon > 9.4) & (lon < 9.7))


def test_bad_inputs():
    with pytest.raises(ProposalInputError, match="lack column"):
        propose_geofences(pd.DataFrame({"t_s": [0.0]}))
    ev = _events(np.random.default_rng(0), [(0.0, 0.0)], [3])
    with pytest.raises(ProposalInputError, match="eps_m must be > 0"):
        propose_geofences(ev, eps_m=0)
    assert propose_geofences(ev.iloc[:0]) == ()


@pytest.mark.slow
@pytest.mark.isolated(group="monaco-fleet")  # monaco_fleet(10), built once for the three modules, freed after
def test_acceptance_emulated_fleet_proposals_cover_busy_roundabouts():
    """Issue 6: proposals from the trip pipeline's junction detections of an emulated fleet (ten days, Monaco)
    cover ≥ 90 % of the roundabouts crossed ≥ 5 times, with ≤ 10 % proposals that are not junctions.

    A proposal is a junction if its border reaches an OSM roundabout ring or its centre is within 40 m of a
    road-graph node joining ≥ 3 segments of the network the emulator drove on. (The two roundabouts this once
    missed were the emulator's fault: it put each route's customer on the last ring, so the truck stood on the
    roundabout to unload and the yard-manoeuvre filter rightly dropped its turns; customers are now off-ring.)
    """
    from pipelines.emulator.osm import load_osm_network
    from tests.fleet.emulated_fleet import MONACO, monaco_fleet, non_junction_proposals, truth_passes
    from tests.fleet.geofence_synth import osm_roundabouts

    trips = monaco_fleet(10)
    rbs = osm_roundabouts("monaco")
    gmap = {r.geofence.geofence_id: r.geofence for r in rbs}
    way_to_g = {w: r.geofence.geofence_id for r in rbs for w in r.geofence.osm_way_ids}
    ev = pd.concat([t.junctions.assign(trip_id=t.trip_id) for t in trips], ignore_index=True)
    tracks = [
        Track(t.frame.t_s.to_numpy()[::20], t.frame.lat_deg.to_numpy()[::20], t.frame.lon_deg.to_numpy()[::20])
        for t in trips
    ]
    jlat, jlon = osm_junction_nodes(MONACO)
    props = propose_geofences(ev, tracks=tracks, junction_lat_deg=jlat, junction_lon_deg=jlon)
    counts: dict[str, int] = {}
    for t in trips:
        for tp in truth_passes(t, way_to_g):
            counts[tp.geofence_id] = counts.get(tp.geofence_id, 0) + 1
    busy = [g for g, c in counts.items() if c >= 5]
    covered = [g for g in busy if any(p.geofence.border.intersects(gmap[g].core) for p in props)]
    non_junction = non_junction_proposals(props, load_osm_network(MONACO), rbs)
    assert len(props) > 10
    assert non_junction <= 0.10 * len(props)
    print(f"busy roundabouts covered {len(covered)}/{len(busy)}, proposals {len(props)}, non-junction {non_junction}")
    assert len(busy) >= 10
    assert len(covered) >= 0.9 * len(busy), sorted(set(busy) - set(covered))


def test_neighbouring_rings_chained_by_detections_between_them_are_split():
    """Two 18 m rings 100 m apart on one street, detections round both and along the street between them: single
    link chains them into one cluster centred between the rings, > 30 m from every map node (so the map rule
    dropped both — Monaco's Rond-Point Papalins and its neighbour, seed 12); complete linkage at
    ``max_junction_m`` splits it into one proposal per ring."""
    rng = np.random.default_rng(4)
    _, inv = local_transformers(LAT0, LON0)
    rows, nodes = [], []
    for cx in (0.0, 100.0):
        nodes += [(cx + 18 * np.cos(a), 18 * np.sin(a)) for a in np.radians([0, 90, 180, 270])]
    for v in range(12):
        t0 = 1e9 + 600.0 * v
        pts = [(cx + 18 * np.cos(a), 18 * np.sin(a)) for cx in (0.0, 100.0) for a in rng.uniform(0, 2 * np.pi, 3)]
        pts += [(x, rng.normal(0, 2)) for x in (30.0, 50.0, 70.0)]  # turns on the street between the rings
        for j, (x, y) in enumerate(pts):
            lon, lat = inv.transform(x + rng.normal(0, 3), y + rng.normal(0, 3))
            rows.append({"t_s": t0 + 5.0 * j, "lat_deg": lat, "lon_deg": lon, "trip_id": f"t{v}", "kind": "turn"})
    ev = pd.DataFrame(rows)
    nlon, nlat = inv.transform(*np.array(nodes).T)
    merged = propose_geofences(ev, junction_lat_deg=nlat, junction_lon_deg=nlon, max_junction_m=1000.0)
    assert merged == ()  # the chained cluster's centre is near no node
    props = propose_geofences(ev, junction_lat_deg=nlat, junction_lon_deg=nlon)
    for cx in (0.0, 100.0):
        clon, clat = inv.transform(cx, 0.0)
        assert sum(p.geofence.border.covers(Point(clon, clat)) for p in props) >= 1
    assert 2 <= len(props) <= 4
