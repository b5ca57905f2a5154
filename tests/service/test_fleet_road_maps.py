"""A fleet's imported OSM extract is its road map (issues 15 and 16) — SQLite and PostgreSQL.

On the user's path: an emulated trip over Monaco's real roads is posted and processed with no map configured
for the deployment (``HAULWISE_OSM_PATH`` unset): its junctions come from lateral dynamics and it has no OSM
speed limits. The fleet then imports Monaco's extract (``haulwise geofences import-osm``); the trip is
re-queued, re-processed against the stored map (junctions by the graph, the map-matched ``maxspeed`` per
sample), the fleet report's overspeed names the OSM limits, and its trip page draws the map's roads when tiles
are off. A second fleet does not see the first fleet's map.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest

import pipelines
from service.db import session_scope
from service.roadmaps import service as roadmaps
from service.worker import Worker
from tests.conftest import make_fleet
from tests.service.factories import post_trips

MONACO = Path(pipelines.DATA_DIR) / "osm" / "monaco.osm.pbf"
LIECHTENSTEIN = Path(pipelines.DATA_DIR) / "osm" / "liechtenstein.osm.pbf"


@pytest.fixture(scope="module")
def monaco_trip():
    from pipelines.emulator.fleet import FleetConfig, simulate_fleet

    cfg = FleetConfig(trucks=1, days=1, seed=6, osm_path=str(MONACO), trips_per_day=(1, 1), routes=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return next(iter(simulate_fleet(cfg)))


@pytest.fixture
def map_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HAULWISE_ROAD_MAP_CACHE", str(tmp_path / "maps"))
    return tmp_path / "maps"


def _results(client, h, tid):
    return client.get(f"/v1/trips/{tid}/results", headers=h).json()


def test_an_imported_extract_becomes_the_fleets_road_map(
    client, fleet, engine, env_settings, app, monaco_trip, map_cache, capsys
):
    from service.cli import main

    assert env_settings.osm_path is None  # the deployment has no map
    post_trips(client, fleet.device_key, [monaco_trip.raw])
    Worker(engine, poll_s=0.05).run(once=True)
    h = fleet.h(fleet.manager)
    tid = client.get("/v1/trips", headers=h).json()[0]["id"]
    res_before = _results(client, h, tid)
    before = res_before["summary"]
    assert before["junction_method"] == "lateral_dynamics" and before.get("junction_map") is None
    # without a map the count is an estimate, and says why; the map fields of its events are null
    jc = res_before["junction_count"]
    assert jc["status"] == "estimated" and "no road map" in jc["reason"]
    assert jc["value"] == len(res_before["junctions"]) > 0
    assert all(j["junction_id"] is None and j["entry_arm"] is None for j in res_before["junctions"])

    base = app.state.settings
    app.state.settings = base.model_copy(update={"map_tile_url": ""})
    assert client.get(f"/v1/trips/{tid}/track", headers=h).json()["map"]["roads"] == []  # no map anywhere yet
    assert client.get(f"/v1/trips/{tid}/roads", headers=h).json() == {"trip_id": tid, "road_map": None, "roads": []}

    assert main(["geofences", "import-osm", str(MONACO), "--fleet", str(fleet.fleet_id), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["road_map"] == "monaco.osm.pbf" and rep["trips_requeued"] == 1
    Worker(engine, poll_s=0.05).run(once=True)

    res_after = _results(client, h, tid)
    after = res_after["summary"]
    assert after["junction_method"] == "map" and after["junction_map"] == "monaco.osm.pbf"
    jc = res_after["junction_count"]
    assert (
        jc["status"] == "measured" and "monaco.osm.pbf" in jc["reason"] and jc["value"] == len(res_after["junctions"])
    )
    # map-matched events name their junction, its kind and the arms taken
    assert all(j["junction_id"] and j["map_kind"] and j["node_distance_m"] is not None for j in res_after["junctions"])
    assert any(j["entry_arm"] and j["exit_arm"] and j["n_arms"] >= 3 for j in res_after["junctions"])
    cached = list(map_cache.rglob("monaco.osm.pbf"))
    assert len(cached) == 1 and cached[0].read_bytes() == MONACO.read_bytes()  # the stored bytes, whole

    t0 = int(monaco_trip.raw.t_start_s) - 86_400
    r = client.get(f"/v1/drivers/{fleet.driver_id}/report", params={"from": t0, "to": t0 + 3 * 86_400}, headers=h)
    assert r.status_code == 200, r.text
    limit = r.json()["score"]["speed_limit_source"]
    assert limit["source"].startswith("osm_maxspeed") and limit["osm_share"] > 0.9  # overspeed judged the map's limits

    roads = client.get(f"/v1/trips/{tid}/track", headers=h).json()["map"]["roads"]
    assert len(roads) > 5  # the fleet's map, though HAULWISE_OSM_PATH is unset
    app.state.settings = base
    fallback = client.get(f"/v1/trips/{tid}/roads", headers=h).json()  # the map's fallback when tiles fail
    assert fallback["road_map"] == "monaco.osm.pbf" and fallback["roads"] == roads

    other = make_fleet(engine, name="Other Haulage", registration="HW-99")
    assert client.get(f"/v1/trips/{tid}/roads", headers=other.h(other.manager)).status_code == 404
    with session_scope(engine) as s:
        assert roadmaps.road_map_path(s, other.fleet_id, None) is None
        assert roadmaps.road_map_path(s, other.fleet_id, "/deployment.osm.pbf") == "/deployment.osm.pbf"
        assert roadmaps.road_map_path(s, fleet.fleet_id, "/deployment.osm.pbf") == str(cached[0])


def test_a_new_import_replaces_the_map_and_the_cache_is_by_content(engine, env_settings, fleet, map_cache):
    with session_scope(engine) as s:
        assert roadmaps.fleet_map_path(s, fleet.fleet_id) is None
        assert roadmaps.store_fleet_map(s, fleet.fleet_id, str(MONACO)) == "monaco.osm.pbf"
        s.commit()
        first = roadmaps.fleet_map_path(s, fleet.fleet_id)
        assert first is not None and Path(first).name == "monaco.osm.pbf"
        mtime = Path(first).stat().st_mtime_ns
        assert roadmaps.fleet_map_path(s, fleet.fleet_id) == first and Path(first).stat().st_mtime_ns == mtime
        assert roadmaps.store_fleet_map(s, fleet.fleet_id, str(LIECHTENSTEIN)) == "liechtenstein.osm.pbf"
        s.commit()
        second = roadmaps.fleet_map_path(s, fleet.fleet_id)
        assert second is not None and Path(second).read_bytes() == LIECHTENSTEIN.read_bytes()
        assert Path(second).parent != Path(first).parent  # content-addressed


def test_an_extract_too_large_to_keep_is_named_and_the_earlier_map_stays(
    engine, env_settings, fleet, map_cache, monkeypatch, capsys
):
    from service.cli import main

    with session_scope(engine) as s:
        roadmaps.store_fleet_map(s, fleet.fleet_id, str(MONACO))
    monkeypatch.setattr(roadmaps, "MAX_MAP_BYTES", LIECHTENSTEIN.stat().st_size - 1)
    assert main(["geofences", "import-osm", str(LIECHTENSTEIN), "--fleet", str(fleet.fleet_id), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["road_map"] is None and "not kept as the fleet's road map" in rep["warning"]
    assert str(LIECHTENSTEIN) in rep["warning"]
    with session_scope(engine) as s:
        kept = roadmaps.fleet_map_path(s, fleet.fleet_id)
        assert kept is not None and Path(kept).name == "monaco.osm.pbf"
