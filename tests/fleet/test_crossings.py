"""Tests for pipelines.fleet.crossings against synthetic tracks through the real OSM roundabouts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod
from shapely.geometry import LineString, Point, Polygon

from pipelines.fleet.crossings import (
    CROSSING_COLUMNS,
    CrossingInputError,
    GateRule,
    Track,
    build_index,
    find_crossings,
)
from pipelines.fleet.geofences import (
    Gate,
    GateRole,
    Geofence,
    GeofenceError,
    GeofenceRoad,
    RoadKind,
    geofence_from_geojson,
    geofence_to_geojson,
    local_transformers,
)
from tests.fleet.geofence_synth import gate_pairs, osm_roundabouts, synth_pass

LAT0, LON0 = 43.7384, 7.4246
GEOD = Geod(ellps="WGS84")


def _all_passes(name: str, rng: np.random.Generator, **kw):
    for rb in osm_roundabouts(name):
        for e, x in gate_pairs(rb):
            yield rb, synth_pass(rb, e, x, rng, **kw)


@pytest.mark.parametrize("name", [pytest.param("monaco", marks=pytest.mark.slow), "liechtenstein"])
def test_every_synthetic_pass_found_once_with_true_gates(name):
    """Every (entry arm, exit arm) pair of every OSM roundabout: one crossing each, none missed, true times.

    Exact fixes must give every arm right; with 3 m GPS noise, where two same-role arms run 8–20 m apart at
    the border, the issue's ≥ 98 % applies.
    """
    rbs = osm_roundabouts(name)
    index = build_index([r.geofence for r in rbs])
    rng = np.random.default_rng(6)
    n = {0.0: 0, 3.0: 0}
    n_right = {0.0: 0, 3.0: 0}
    for noise_m in (0.0, 3.0):
        for rb, p in _all_passes(name, rng, noise_m=noise_m):
            df = index.match(p.t_s, p.lat_deg, p.lon_deg)
            mine = df[df.geofence_id == rb.geofence.geofence_id]
            assert len(mine) == 1, (rb.geofence.geofence_id, p.entry_gate, p.exit_gate, mine)
            row = mine.iloc[0]
            n[noise_m] += 1
            n_right[noise_m] += row.entry_gate == p.entry_gate and row.exit_gate == p.exit_gate
            assert row.complete
            if noise_m == 0.0:
                # exact fixes: the border times are where the track's segments cross the border, so they
                # hit the true entry and exit (generator truth to < 1 ms) where the first fix inside would be
                # up to one fix interval (1 s) late (a path grazing a border corner between fixes: later)
                assert abs(row.entry_t_s - p.t_entry_s) <= 0.02
                assert abs(p.t_exit_s - row.exit_t_s) <= 0.02
                assert row.entry_t_s <= p.t_s[row.i_entry] and row.exit_t_s >= p.t_s[row.i_exit]
    assert n[0.0] > 100
    assert n_right[0.0] == n[0.0]  # exact fixes: every arm right
    assert n_right[3.0] >= 0.98 * n[3.0]  # issue 6 acceptance: right entry and exit arm in ≥ 98 % of passes


def test_thesis_first_last_fix_rule_is_available_and_exact_where_arms_are_distinct():
    """Liechtenstein's arms are well separated: the thesis rule gets every gate right too."""
    rbs = osm_roundabouts("liechtenstein")
    index = build_index([r.geofence for r in rbs], gate_rule=GateRule.FIRST_LAST_FIX)
    rng = np.random.default_rng(7)
    for rb, p in _all_passes("liechtenstein", rng):
        df = index.match(p.t_s, p.lat_deg, p.lon_deg)
        row = df[df.geofence_id == rb.geofence.geofence_id].iloc[0]
        assert (row.entry_gate, row.exit_gate) == (p.entry_gate, p.exit_gate)
        # thesis rule: the reported distance is the distance from the first fix inside to the gate
        g = next(x for x in rb.geofence.entries if x.name == row.entry_gate)
        d = GEOD.inv(row.entry_lon_deg, row.entry_lat_deg, g.lon_deg, g.lat_deg)[2]
        assert row.entry_gate_distance_m == pytest.approx(d, rel=1e-9)


def test_multi_pass_track_20hz_finds_all_in_order_and_invents_none():
    rbs = osm_roundabouts("monaco")
    index = build_index([r.geofence for r in rbs])
    rng = np.random.default_rng(8)
    chosen = [rbs[k] for k in rng.choice(len(rbs), 6, replace=False)]
    parts, truth, t0 = [], [], 0.0
    for rb in chosen:
        pairs = gate_pairs(rb)
        if not pairs:
            continue
        e, x = pairs[int(rng.integers(len(pairs)))]
        p = synth_pass(rb, e, x, rng, t0_s=t0, rate_hz=20.0)
        parts.append(p)
        truth.append((rb.geofence.geofence_id, e, x))
        t0 = p.t_s[-1] + 600.0  # ten minutes elsewhere (no fixes): a long data gap between passes
    t = np.concatenate([p.t_s for p in parts])
    lat = np.concatenate([p.lat_deg for p in parts])
    lon = np.concatenate([p.lon_deg for p in parts])
    df = index.match(t, lat, lon, {"trip_id": "T1", "driver": "d1", "mass_kg": 40000.0})
    # passes may also clip neighbouring roundabouts (dense Monaco), but every true one is there, in order
    for p, (gid, e, x) in zip(parts, truth, strict=True):
        got = df[(df.geofence_id == gid) & (df.entry_t_s >= p.t_s[0]) & (df.exit_t_s <= p.t_s[-1])]
        assert list(zip(got.entry_gate, got.exit_gate, strict=True)) == [(e, x)]
    assert (df.trip_id == "T1").all() and (df.mass_kg == 40000.0).all()
    assert set(CROSSING_COLUMNS) <= set(df.columns)
    assert (np.diff(df.entry_t_s.to_numpy()) >= 0).all()
    # none invented: every reported crossing's fixes really are inside that geofence's border
    gf = {r.geofence.geofence_id: r.geofence for r in rbs}
    for row in df.itertuples():
        for lon_, lat_ in ((row.entry_lon_deg, row.entry_lat_deg), (row.exit_lon_deg, row.exit_lat_deg)):
            assert gf[row.geofence_id].border.covers(Point(lon_, lat_))


def test_coarse_to_fine_search_equals_exhaustive_search_at_20hz():
    """The 1 s coarse-to-fine search reports the same passes, times and gates as testing every 20 Hz fix."""
    rbs = osm_roundabouts("liechtenstein")
    gfs = [r.geofence for r in rbs]
    fast, full = build_index(gfs), build_index(gfs, coarse_dt_s=0.0)
    rng = np.random.default_rng(11)
    for rb in rbs[::2]:
        for e, x in gate_pairs(rb)[:3]:
            p = synth_pass(rb, e, x, rng, rate_hz=20.0, t0_s=1e9)
            a, b = fast.match(p.t_s, p.lat_deg, p.lon_deg), full.match(p.t_s, p.lat_deg, p.lon_deg)
            cols = ["geofence_id", "entry_gate", "exit_gate", "entry_t_s", "exit_t_s", "i_entry", "i_exit", "complete"]
            pd.testing.assert_frame_equal(a[cols], b[cols])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), spread_m=st.sampled_from([30.0, 150.0, 800.0]))
def test_grid_point_in_border_equals_strtree_on_every_fix(seed, spread_m):
    """The grid + per-geofence ``intersects_xy`` test gives exactly the (fix, geofence) pairs of a plain
    shapely STRtree ``intersects`` query on point geometries (the reference it replaced), borders included."""
    gfs = [r.geofence for r in osm_roundabouts("monaco")]
    index = build_index(gfs)
    rng = np.random.default_rng(seed)
    centre = gfs[int(rng.integers(len(gfs)))]
    n = 2000
    lat = centre.centre_lat_deg + rng.normal(0, spread_m / 111_320.0, n)
    lon = centre.centre_lon_deg + rng.normal(0, spread_m / (111_320.0 * np.cos(np.radians(LAT0))), n)
    # fixes exactly on border vertices, and NaN fixes
    ring = np.asarray(centre.border.exterior.coords)[:50]
    lon[: ring.shape[0]], lat[: ring.shape[0]] = ring[:, 0], ring[:, 1]
    lat[-5:] = np.nan
    fix, g = index._inside(np.arange(n), lat, lon)
    ref_fix, ref_g = index.tree.query(shapely.points(lon, lat), predicate="intersects")
    assert sorted(zip(fix.tolist(), g.tolist(), strict=True)) == sorted(
        zip(ref_fix.tolist(), ref_g.tolist(), strict=True)
    )
    assert fix.size > 0


def _square_geofence(core: bool) -> Geofence:
    _, inv = local_transformers(LAT0, LON0)

    def poly(h):
        lon, lat = inv.transform(np.array([-h, h, h, -h]), np.array([-h, -h, h, h]))
        return Polygon(np.c_[lon, lat])

    def gate(name, role, x, y):
        lon, lat = inv.transform(x, y)
        return Gate(name, role, float(lat), float(lon))

    gates = (
        gate("W", GateRole.ENTRY, -45, 0),
        gate("E", GateRole.EXIT, 45, 0),
        gate("S", GateRole.ENTRY, 0, -45),
        gate("N", GateRole.EXIT, 0, 45),
    )
    return Geofence("sq", "square", poly(50), gates, core=poly(10) if core else None)


def _line_track(x0, y0, x1, y1, speed_mps=10.0, rate_hz=1.0, t0_s=0.0):
    _, inv = local_transformers(LAT0, LON0)
    n = int(np.hypot(x1 - x0, y1 - y0) / speed_mps * rate_hz) + 1
    u = np.linspace(0, 1, n)
    lon, lat = inv.transform(x0 + u * (x1 - x0), y0 + u * (y1 - y0))
    return t0_s + np.arange(n) / rate_hz, np.asarray(lat), np.asarray(lon)


def test_straight_west_east_oracle():
    """A straight track along y = 0 enters at W and leaves at E; gate distances are geodesic."""
    g = _square_geofence(core=True)
    t, lat, lon = _line_track(-200, 0, 200, 0)
    df = find_crossings(t, lat, lon, [g], gate_rule=GateRule.FIRST_LAST_FIX)
    assert len(df) == 1
    row = df.iloc[0]
    assert (row.entry_gate, row.exit_gate) == ("W", "E")
    # fixes every 10 m from x = -200: first inside at x = -50 (on the border), last at x = +50
    assert row.entry_t_s == pytest.approx(15.0) and row.exit_t_s == pytest.approx(25.0)
    assert row.entry_gate_distance_m == pytest.approx(5.0, abs=0.01)
    assert row.n_fixes == 11 and row.i_entry == 15 and row.i_exit == 25


def test_pass_that_misses_the_core_is_not_a_crossing():
    t, lat, lon = _line_track(-200, 30, 200, 30)  # through the border, 20 m off the 10 m core
    assert len(find_crossings(t, lat, lon, [_square_geofence(core=True)])) == 0
    assert len(find_crossings(t, lat, lon, [_square_geofence(core=False)])) == 1


def _roads_geofence(with_roads: bool = True) -> Geofence:
    """A hand-drawn roundabout: ring r = 6 m, entry arms W and S, exit arms E and N (gates 45 m out), a 15 m
    core; a street along y = −12 m meeting arm S, and a side road from (−10, −50) joining arm W at x = −20."""
    _, inv = local_transformers(LAT0, LON0)

    def line(xy):
        lon, lat = inv.transform(*np.asarray(xy, dtype=float).T)
        return LineString(np.c_[lon, lat])

    def gate(name, role, x, y):
        lon, lat = inv.transform(x, y)
        return Gate(name, role, float(lat), float(lon))

    a = np.linspace(0, 2 * np.pi, 25)
    ring = np.c_[6 * np.cos(a), 6 * np.sin(a)]
    roads = (
        GeofenceRoad(RoadKind.RING, line(ring)),
        GeofenceRoad(RoadKind.ARM, line([(-6, 0), (-50, 0)]), "W", None),
        GeofenceRoad(RoadKind.ARM, line([(0, -6), (0, -50)]), "S", None),
        GeofenceRoad(RoadKind.ARM, line([(6, 0), (50, 0)]), None, "E"),
        GeofenceRoad(RoadKind.ARM, line([(0, 6), (0, 50)]), None, "N"),
        GeofenceRoad(RoadKind.ROAD, line([(-50, -12), (0, -12), (50, -12)])),
        GeofenceRoad(RoadKind.ROAD, line([(-10, -50), (-20, 0)])),
    )
    sq = _square_geofence(core=False)
    core = Polygon(np.c_[inv.transform(np.array([-15, 15, 15, -15]), np.array([-15, -15, 15, 15]))])
    gates = (
        gate("W", GateRole.ENTRY, -45, 0),
        gate("S", GateRole.ENTRY, 0, -45),
        gate("E", GateRole.EXIT, 45, 0),
        gate("N", GateRole.EXIT, 0, 45),
    )
    return Geofence("rb", "roundabout", sq.border, gates, core=core, roads=roads if with_roads else ())


def _polyline_track(xy, speed_mps=8.0, rate_hz=1.0):
    _, inv = local_transformers(LAT0, LON0)
    xy = np.asarray(xy, dtype=float)
    cum = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
    s = np.arange(0.0, cum[-1], speed_mps / rate_hz)
    lon, lat = inv.transform(np.interp(s, cum, xy[:, 0]), np.interp(s, cum, xy[:, 1]))
    return s / speed_mps, np.asarray(lat), np.asarray(lon)


def test_ring_way_rule_a_street_through_the_core_past_the_ring_is_no_crossing():
    """A street 12 m from the centre of a 6 m ring runs 3 s through the core: without the roads that counts
    (the core rule alone), with them the map-matched track never uses the ring, so it is no crossing."""
    t, lat, lon = _line_track(-200, -12, 200, -12)
    assert len(find_crossings(t, lat, lon, [_roads_geofence(with_roads=False)])) == 1
    assert len(find_crossings(t, lat, lon, [_roads_geofence()])) == 0
    # turning off arm W onto the side road before the ring: no crossing either
    t, lat, lon = _polyline_track([(-150, 0), (-20, 0), (-10, -50), (-5, -150)])
    assert len(find_crossings(t, lat, lon, [_roads_geofence()])) == 0


def test_matched_arm_a_side_road_joining_an_arm_inside_the_border():
    """The track comes up a side road past gate S, joins arm W inside the border and enters the ring from W:
    the nearest-gate rules say S, the map-matched arm says W (as the track really did)."""
    a = np.linspace(np.pi, 2 * np.pi, 12)  # anticlockwise from W (180°) via S to E (360°)
    path = [(-5, -150), (-10, -50), (-20, 0), (-6, 0), *zip(6 * np.cos(a), 6 * np.sin(a), strict=True), (150, 0)]
    t, lat, lon = _polyline_track(path)
    g = _roads_geofence()
    for rule, entry in ((GateRule.MATCHED_ARM, "W"), (GateRule.CLOSEST_APPROACH, "S"), (GateRule.FIRST_LAST_FIX, "S")):
        df = find_crossings(t, lat, lon, [g], gate_rule=rule)
        assert list(zip(df.entry_gate, df.exit_gate, strict=True)) == [(entry, "E")], rule
    # the roads survive GeoJSON, and so does the match
    back = geofence_from_geojson(geofence_to_geojson(g))
    assert back.roads == g.roads
    pd.testing.assert_frame_equal(find_crossings(t, lat, lon, [back]), find_crossings(t, lat, lon, [g]))


def test_matched_arm_a_track_ending_on_the_ring_left_on_the_arm_nearest_its_last_fix():
    """The logger stops on the ring just before exit E's ring node (a depot right off the roundabout): the
    pass is incomplete and its exit is the outbound arm whose ring node is nearest the last fix."""
    a = np.linspace(np.pi, 2 * np.pi - 0.2, 12)
    t, lat, lon = _polyline_track([(-150, 0), (-6, 0), *zip(6 * np.cos(a), 6 * np.sin(a), strict=True)], 4.0)
    df = find_crossings(t, lat, lon, [_roads_geofence()])
    assert list(zip(df.entry_gate, df.exit_gate, df.complete, strict=True)) == [("W", "E", False)]


def test_border_times_on_the_segments_between_fixes():
    """Fixes 10 m apart at 1 Hz from x = −205: the border (x = ±50) is crossed half-way between two fixes,
    at t = 15.5 s and 25.5 s; the first and last fixes inside are at 16 s and 25 s."""
    g = _square_geofence(core=False)
    t, lat, lon = _line_track(-205, 0, 205, 0, speed_mps=10.0)
    row = find_crossings(t, lat, lon, [g]).iloc[0]
    assert (row.i_entry, row.i_exit) == (16, 25)
    assert row.entry_t_s == pytest.approx(15.5, abs=1e-6) and row.exit_t_s == pytest.approx(25.5, abs=1e-6)
    assert row.duration_s == pytest.approx(10.0, abs=1e-6)
    # a pass starting inside has no entry crossing: the first fix's time
    t2, lat2, lon2 = _line_track(0, 0, 205, 0)
    assert find_crossings(t2, lat2, lon2, [g]).entry_t_s.iloc[0] == 0.0


def test_far_away_track_gives_empty_log_with_columns():
    t, lat, lon = _line_track(5000, 5000, 6000, 6000)
    df = find_crossings(t, lat, lon, [_square_geofence(core=True)], trip_id="x")
    assert len(df) == 0 and set(CROSSING_COLUMNS) | {"trip_id"} <= set(df.columns)


def test_data_gaps_inside_are_bridged_but_excursions_and_long_gaps_split():
    g = _square_geofence(core=False)
    t, lat, lon = _line_track(-200, 0, 200, 0, speed_mps=1.0)
    inside = np.flatnonzero((t > 170) & (t < 230))  # 59 s without fixes in the middle of the pass
    lat_gap, lon_gap = lat.copy(), lon.copy()
    lat_gap[inside], lon_gap[inside] = np.nan, np.nan
    df = find_crossings(t, lat_gap, lon_gap, [g])
    assert len(df) == 1 and df.complete.iloc[0]
    assert df.bridged_gap_s.iloc[0] == pytest.approx(60.0)
    # the same outage longer than bridge_gap_s: two passes, each with an unknown end
    df = build_index([g], bridge_gap_s=30.0).match(t, lat_gap, lon_gap)
    assert len(df) == 2 and not df.complete.any()
    # fixes outside for 20 s in the middle (the truck really left and came back): two complete passes
    lat_out = lat.copy()
    lat_out[inside[:20]] += 0.01
    df = find_crossings(t, lat_out, lon, [g])
    assert len(df) == 2 and df.complete.all() and (df.bridged_gap_s == 0).all()


def test_short_jitter_outside_is_merged_and_start_inside_is_incomplete():
    g = _square_geofence(core=False)
    t, lat, lon = _line_track(-200, 0, 200, 0, speed_mps=1.0)
    lat = lat.copy()
    lat[200] = lat[200] + 0.01  # one fix ~1 km away (GPS glitch) in the middle of the pass
    assert len(find_crossings(t, lat, lon, [g])) == 1
    t2, lat2, lon2 = _line_track(0, 0, 200, 0)
    df = find_crossings(t2, lat2, lon2, [g])
    assert len(df) == 1 and not df.complete.iloc[0]


@settings(max_examples=25, deadline=None)
@given(shift=st.floats(-1e9, 2e9), k=st.integers(0, 50))
def test_property_time_shift_equivariance(shift, k):
    """Shifting all times shifts entry/exit times by the same amount and changes nothing else."""
    rbs = osm_roundabouts("liechtenstein")
    index = build_index([r.geofence for r in rbs])
    rb = rbs[k % len(rbs)]
    pairs = gate_pairs(rb)
    p = synth_pass(rb, *pairs[k % len(pairs)], np.random.default_rng(k))
    a = index.match(p.t_s, p.lat_deg, p.lon_deg)
    b = index.match(p.t_s + shift, p.lat_deg, p.lon_deg)
    pd.testing.assert_frame_equal(a.drop(columns=["entry_t_s", "exit_t_s"]), b.drop(columns=["entry_t_s", "exit_t_s"]))
    np.testing.assert_allclose(b.entry_t_s - a.entry_t_s, shift, atol=1e-6 * max(1.0, abs(shift)))


def test_match_tracks_concatenates_with_meta_and_frames_work():
    rbs = osm_roundabouts("liechtenstein")
    index = build_index([r.geofence for r in rbs])
    rng = np.random.default_rng(3)
    tracks = []
    for i, rb in enumerate(rbs[:4]):
        p = synth_pass(rb, *gate_pairs(rb)[0], rng)
        tracks.append(Track(p.t_s, p.lat_deg, p.lon_deg, {"trip_id": f"t{i}"}))
    df = index.match_tracks(tracks)
    assert list(df.trip_id) == ["t0", "t1", "t2", "t3"]
    frame = pd.DataFrame({"t_s": tracks[0].t_s, "lat_deg": tracks[0].lat_deg, "lon_deg": tracks[0].lon_deg})
    pd.testing.assert_frame_equal(index.match_frame(frame, trip_id="t0"), df.iloc[:1])


def test_bad_inputs_raise_clear_errors():
    g = _square_geofence(core=False)
    with pytest.raises(CrossingInputError, match="equal length"):
        find_crossings([0, 1], [LAT0], [LON0], [g])
    with pytest.raises(CrossingInputError, match=r"non-decreasing.*t_s\[1\]"):
        find_crossings([1.0, 0.0], [LAT0, LAT0], [LON0, LON0], [g])
    with pytest.raises(GeofenceError, match="at least one geofence"):
        build_index([])
    with pytest.raises(GeofenceError, match="duplicate geofence ids"):
        build_index([g, g])
    with pytest.raises(CrossingInputError, match="merge_gap_s must be > 0"):
        build_index([g], merge_gap_s=0)
    with pytest.raises(CrossingInputError, match="lacks column"):
        build_index([g]).match_frame(pd.DataFrame({"t_s": [0.0]}))


# --------------------------------------------------------------------------- acceptance on the emulated fleet


@pytest.mark.slow
@pytest.mark.isolated(group="monaco-fleet")  # monaco_fleet(10), built once for the three modules, freed after
def test_acceptance_emulated_fleet_every_true_crossing_with_right_arms_none_invented():
    """Issue 6: on an emulated fleet (two drivers, ten days of Monaco round trips through real OSM
    roundabouts, trip frames from the trip pipeline) every true crossing is found, with the right entry and
    exit arm in ≥ 98 % of passes, and no crossing is invented.

    Truth arms are the OSM ring nodes where the emulated truck joined and left the ring; a gate is right if
    its arm meets the ring within 5 m of that node (OSM maps some arms to ring nodes 1 m apart). Crossings
    during a logger outage (no GPS) cannot be found and are not counted.
    """
    from pipelines.emulator.osm import load_osm_network
    from tests.fleet.emulated_fleet import MONACO, monaco_fleet, truth_passes

    rbs = osm_roundabouts("monaco")
    index = build_index([r.geofence for r in rbs])
    way_to_g = {w: r.geofence.geofence_id for r in rbs for w in r.geofence.osm_way_ids}
    arms = {r.geofence.geofence_id: r.arms for r in rbs}
    net = load_osm_network(MONACO)
    node_xy = {int(n): (x, y) for n, x, y in zip(net.node_ids, net.x_m, net.y_m, strict=True)}

    def arm_ok(gid: str, gate: str, node: int | None, role: GateRole) -> bool:
        if node is None:
            return True
        tx, ty = node_xy[node]
        return any(
            np.hypot(node_xy[a.ring_node_id][0] - tx, node_xy[a.ring_node_id][1] - ty) <= 5.0
            for a in arms[gid]
            if (a.entry_name if role == GateRole.ENTRY else a.exit_name) == gate
        )

    n = right = missed = invented = 0
    for trip in monaco_fleet(10):
        df = index.match_frame(trip.frame, trip_id=trip.trip_id)
        used = np.zeros(len(df), dtype=bool)
        for tp in truth_passes(trip, way_to_g):
            sel = (
                (df.geofence_id == tp.geofence_id) & (df.entry_t_s <= tp.t_exit_s) & (df.exit_t_s >= tp.t_enter_s)
            ).to_numpy()
            used |= sel
            if tp.in_gap:
                continue
            n += 1
            m = df[sel]
            if m.empty:
                missed += 1
                continue
            right += (
                len(m) == 1
                and arm_ok(tp.geofence_id, m.entry_gate.iloc[0], tp.entry_node, GateRole.ENTRY)
                and arm_ok(tp.geofence_id, m.exit_gate.iloc[0], tp.exit_node, GateRole.EXIT)
            )
        invented += int(np.count_nonzero(~used & df.complete.to_numpy()))
    print(f"true passes {n}: right arms {right} ({100 * right / n:.1f} %), missed {missed}, invented {invented}")
    assert n > 300
    assert missed == 0
    assert right >= 0.98 * n
    assert invented == 0
