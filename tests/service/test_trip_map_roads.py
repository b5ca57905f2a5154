"""The trip map without tiles draws the roads of the fleet's OSM extract (issue 15 item 6) — SQLite and
PostgreSQL: a short planted trip in Monaco, the service configured with Monaco's extract."""

from __future__ import annotations

import numpy as np

import pipelines
from pipelines.roadmap import load_road_map
from pipelines.trip.track import roads_near
from tests.service.factories import post_trips
from tests.service.test_trip_track import planted_harsh_trip

MONACO = str(pipelines.DATA_DIR / "osm/monaco.osm.pbf")
LAT0, LON0 = 43.735, 7.42


def test_roads_near_the_track_are_those_with_a_node_in_its_box_major_first():
    rm = load_road_map(MONACO)
    lat, lon = np.array([43.735, 43.737]), np.array([7.420, 7.421])
    roads = roads_near(rm, lat, lon, margin_deg=0.002)
    assert roads and all(len(r["lat"]) == len(r["lon"]) >= 2 for r in roads)
    for r in roads:  # every road has a node in the widened box
        la, lo = np.array(r["lat"]), np.array(r["lon"])
        assert ((la >= 43.733 - 1e-5) & (la <= 43.739 + 1e-5) & (lo >= 7.418 - 1e-5) & (lo <= 7.423 + 1e-5)).any()
    n_all = sum(len(r["lat"]) for r in roads)
    capped = roads_near(rm, lat, lon, margin_deg=0.002, max_points=n_all // 2)
    assert sum(len(r["lat"]) for r in capped) <= n_all // 2
    assert roads_near(rm, np.array([np.nan]), np.array([np.nan])) == [] and roads_near(None, lat, lon) == []


def test_track_without_tiles_carries_the_extracts_roads(client, fleet, app):
    raw, _, _ = planted_harsh_trip(1_473_055_700.0, LAT0, LON0)
    post_trips(client, fleet.device_key, [raw])
    h = fleet.h(fleet.manager)
    tid = client.get("/v1/trips", headers=h).json()[0]["id"]
    base = app.state.settings
    app.state.settings = base.model_copy(update={"map_tile_url": "", "osm_path": MONACO})
    doc = client.get(f"/v1/trips/{tid}/track", headers=h).json()
    roads = doc["map"]["roads"]
    assert doc["map"]["tile_url"] is None and len(roads) > 5
    assert {r["highway"] for r in roads} <= set(pipelines.roadmap.DRIVABLE_HIGHWAYS_KMH)
    app.state.settings = base.model_copy(update={"osm_path": MONACO})  # with tiles: no roads sent
    assert client.get(f"/v1/trips/{tid}/track", headers=h).json()["map"]["roads"] == []
    app.state.settings = base.model_copy(update={"map_tile_url": "", "osm_path": None})  # no extract
    assert client.get(f"/v1/trips/{tid}/track", headers=h).json()["map"]["roads"] == []
