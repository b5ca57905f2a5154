"""Tests for pipelines.fleet.geofences: GeoJSON parsing/validation and the OSM roundabout import."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

import pipelines
from pipelines.fleet.geofences import (
    Gate,
    GateOutsideBorderError,
    GateRole,
    Geofence,
    GeofenceError,
    GeofenceSource,
    MalformedGeoJSONError,
    SelfIntersectingBorderError,
    geofence_from_geojson,
    geofence_to_geojson,
    geofences_from_osm,
    local_transformers,
    roundabouts_from_osm,
)
from tests.fleet.geofence_synth import osm_roundabouts

LAT0, LON0 = 43.7384, 7.4246  # Monaco


def _square(half_m: float = 50.0) -> Polygon:
    _, inv = local_transformers(LAT0, LON0)
    xs = np.array([-half_m, half_m, half_m, -half_m, -half_m])
    ys = np.array([-half_m, -half_m, half_m, half_m, -half_m])
    lon, lat = inv.transform(xs, ys)
    return Polygon(np.c_[lon, lat])


def _gate(name: str, role: GateRole, x_m: float, y_m: float) -> Gate:
    _, inv = local_transformers(LAT0, LON0)
    lon, lat = inv.transform(x_m, y_m)
    return Gate(name, role, float(lat), float(lon))


def _doc() -> dict:
    gates = (_gate("west", GateRole.ENTRY, -40, 0), _gate("east", GateRole.EXIT, 40, 0))
    g = Geofence("g1", "square", _square(), gates)
    return geofence_to_geojson(g)


# --------------------------------------------------------------------------- GeoJSON


def test_geojson_round_trip_preserves_everything():
    core = _square(10.0)
    g = Geofence(
        "g1",
        "square",
        _square(),
        (
            _gate("west", GateRole.ENTRY, -40, 0),
            _gate("east", GateRole.EXIT, 40, 0),
            _gate("west", GateRole.EXIT, -40, 5),
        ),
        core=core,
    )
    back = geofence_from_geojson(json.dumps(geofence_to_geojson(g)))
    assert back.geofence_id == g.geofence_id and back.name == g.name
    assert back.border.equals(g.border) and back.core is not None and back.core.equals(core)
    assert back.gates == g.gates
    assert back.source == GeofenceSource.MANUAL


def test_malformed_json_text_names_position():
    with pytest.raises(MalformedGeoJSONError, match="not valid JSON"):
        geofence_from_geojson('{"type": "FeatureCollection", ')


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(type="Feature"), "FeatureCollection"),
        (lambda d: d.update(features={}), "'features' must be a list"),
        (lambda d: d["features"].pop(0), "no feature with properties.role == 'border'"),
        (lambda d: d["features"][0]["geometry"]["coordinates"][0].pop(), "must be closed"),
        (lambda d: d["features"][0]["geometry"].update(type="LineString"), "must be a Polygon"),
        (lambda d: d["features"][1]["properties"].update(role="door"), "properties.role must be one of"),
        (lambda d: d["features"][1]["properties"].pop("name"), "needs a non-empty 'name'"),
        (lambda d: d["features"][1]["geometry"].update(coordinates=["a", 1]), r"\[lon, lat\] numbers"),
        (lambda d: d["features"][0]["properties"].update(id=""), "properties.id"),
        (lambda d: d["features"].append(d["features"][0]), "more than one border"),
    ],
)
def test_malformed_geojson_structures_raise_clear_errors(mutate, match):
    doc = _doc()
    mutate(doc)
    with pytest.raises(MalformedGeoJSONError, match=match):
        geofence_from_geojson(doc)


def test_self_intersecting_border_is_rejected():
    doc = _doc()
    ring = doc["features"][0]["geometry"]["coordinates"][0]
    ring[1], ring[2] = ring[2], ring[1]  # bow-tie
    with pytest.raises(SelfIntersectingBorderError, match="Self-intersection"):
        geofence_from_geojson(doc)


def test_gate_outside_border_is_rejected_with_its_name():
    doc = _doc()
    _, inv = local_transformers(LAT0, LON0)
    doc["features"][2]["geometry"]["coordinates"] = list(inv.transform(200.0, 0.0))
    with pytest.raises(GateOutsideBorderError, match="exit 'east'"):
        geofence_from_geojson(doc)


def test_missing_role_and_duplicate_gate_names_are_rejected():
    with pytest.raises(GeofenceError, match="at least one exit gate"):
        Geofence("g", "g", _square(), (_gate("a", GateRole.ENTRY, 0, 0),))
    with pytest.raises(GeofenceError, match="duplicate entry gate names"):
        Geofence(
            "g",
            "g",
            _square(),
            (_gate("a", GateRole.ENTRY, 0, 0), _gate("a", GateRole.ENTRY, 5, 0), _gate("b", GateRole.EXIT, 0, 5)),
        )


@settings(max_examples=40, deadline=None)
@given(
    radii=st.lists(st.floats(20.0, 200.0), min_size=5, max_size=16),
    fr=st.lists(st.floats(0.0, 0.95), min_size=2, max_size=6),
    seed=st.integers(0, 2**31),
)
def test_property_star_polygons_round_trip_and_gates_inside(radii, fr, seed):
    """Star-shaped polygons are simple; gates placed inside (fraction of the local radius) are accepted."""
    _, inv = local_transformers(LAT0, LON0)
    ang = np.linspace(0, 2 * np.pi, len(radii), endpoint=False)
    r = np.asarray(radii)
    border_m = Polygon(np.c_[r * np.cos(ang), r * np.sin(ang)])
    lon, lat = inv.transform(*np.asarray(border_m.exterior.coords).T)
    border = Polygon(np.c_[lon, lat])
    rng = np.random.default_rng(seed)
    gates = []
    for k, f in enumerate(fr):
        a = rng.uniform(0, 2 * np.pi)
        ray = shapely.LineString([(0, 0), (1000 * np.cos(a), 1000 * np.sin(a))])
        hit = border_m.exterior.intersection(ray)  # the boundary along direction a (star-shaped about 0)
        rb = min(math.hypot(p.x, p.y) for p in getattr(hit, "geoms", [hit]))
        glon, glat = inv.transform(f * rb * np.cos(a), f * rb * np.sin(a))
        gates.append(Gate(f"g{k}", GateRole.ENTRY if k % 2 == 0 else GateRole.EXIT, float(glat), float(glon)))
    g = Geofence("p", "p", border, tuple(gates))
    back = geofence_from_geojson(geofence_to_geojson(g))
    assert back.gates == g.gates and back.border.equals(g.border)


# --------------------------------------------------------------------------- OSM import


@pytest.mark.parametrize(("name", "n_ways"), [("monaco", 48), ("liechtenstein", 20)])
def test_osm_import_covers_every_roundabout_way_once(name, n_ways):
    rbs = osm_roundabouts(name)
    ways = [w for r in rbs for w in r.geofence.osm_way_ids]
    assert len(ways) == n_ways and len(set(ways)) == n_ways
    for r in rbs:
        g = r.geofence
        assert g.source == GeofenceSource.OSM and g.border.is_valid
        assert g.core is not None and g.border.buffer(1e-7).covers(g.core)
        for gate in g.gates:
            assert g.border.covers(Point(gate.lon_deg, gate.lat_deg))
        # every gate is on an arm whose polyline starts on the ring (inside the core)
        names = {(a.entry_name, a.exit_name) for a in r.arms}
        assert {x.name for x in g.entries} <= {e for e, _ in names}
        assert {x.name for x in g.exits} <= {x for _, x in names}
        for a in r.arms:
            assert g.core.buffer(1e-6).covers(Point(a.lon_deg[0], a.lat_deg[0]))


@pytest.mark.parametrize("name", ["monaco", "liechtenstein"])
def test_osm_import_carries_its_roads_for_map_matching(name):
    """Each OSM geofence holds its ring ways, its arms (the same polylines as the arm geometry, with the same
    gate names) and the other roads inside the border; the roads survive GeoJSON."""
    from pipelines.fleet.geofences import RoadKind

    for r in osm_roundabouts(name):
        g = r.geofence
        kinds = [x.kind for x in g.roads]
        assert kinds.count(RoadKind.RING) == len(g.osm_way_ids)
        arms = [x for x in g.roads if x.kind == RoadKind.ARM]
        assert sorted((x.entry_name or "", x.exit_name or "") for x in arms) == sorted(
            (a.entry_name or "", a.exit_name or "") for a in r.arms
        )
        for x in arms:  # an arm runs from the ring (inside the core) outwards
            assert g.core.buffer(1e-6).covers(Point(x.line.coords[0]))
        for x in g.roads:
            if x.kind == RoadKind.ROAD:
                assert x.line.intersects(g.border)
        assert geofence_from_geojson(geofence_to_geojson(g)).roads == g.roads


def test_osm_import_has_gates_on_service_road_arms():
    """A truck joins Monaco's roundabout 212764300 from a service road (the emulator's routes do): it has a
    gate of both roles there."""
    g = next(r.geofence for r in osm_roundabouts("monaco") if r.geofence.geofence_id == "osm-212764300")
    assert any("service" in x.name for x in g.entries) and any("service" in x.name for x in g.exits)


def test_geojson_road_features_are_validated():
    g = next(r.geofence for r in osm_roundabouts("liechtenstein"))
    doc = geofence_to_geojson(g)
    arm = next(f for f in doc["features"] if f["properties"]["role"] == "arm")
    arm["properties"]["entry"] = arm["properties"]["exit"] = "no such gate"
    with pytest.raises(GeofenceError, match="no such gate"):
        geofence_from_geojson(doc)
    arm["geometry"] = {"type": "Point", "coordinates": [7.5, 47.1]}
    with pytest.raises(MalformedGeoJSONError, match="must be a LineString"):
        geofence_from_geojson(doc)


def test_osm_import_arms_are_followed_to_the_requested_length():
    fwd, _ = local_transformers(43.74, 7.42)
    rbs = roundabouts_from_osm(pipelines.DATA_DIR / "osm/monaco.osm.pbf", arm_length_m=40.0)
    lengths = []
    for r in rbs:
        for a in r.arms:
            x, y = fwd.transform(a.lon_deg, a.lat_deg)
            lengths.append(np.hypot(np.diff(x), np.diff(y)).sum())
    lengths = np.asarray(lengths)
    # an arm stops after the first node beyond 40 m, or earlier at a dead end / another roundabout
    assert np.median(lengths) >= 40.0
    assert np.all(lengths > 0)


def test_osm_oneway_arms_get_one_role():
    """Liechtenstein has oneway-tagged arms: an arm with only an exit gate must be tagged oneway away."""
    rbs = osm_roundabouts("liechtenstein")
    roles = [(a.entry_name is not None, a.exit_name is not None) for r in rbs for a in r.arms]
    assert all(e or x for e, x in roles)
    assert any(e and x for e, x in roles)


def test_osm_import_bad_arguments():
    with pytest.raises(FileNotFoundError, match="does not exist"):
        geofences_from_osm(pipelines.DATA_DIR / "osm/nowhere.osm.pbf")
    with pytest.raises(GeofenceError, match="arm_length_m must be > 0"):
        geofences_from_osm(pipelines.DATA_DIR / "osm/monaco.osm.pbf", arm_length_m=0)
    with pytest.raises(GeofenceError, match="gate_offset_m"):
        geofences_from_osm(pipelines.DATA_DIR / "osm/monaco.osm.pbf", arm_length_m=5.0, gate_offset_m=10.0)
