"""Geofences through the API: crossings matched as trips are processed, route comparison, Table 2-7."""

from __future__ import annotations

import numpy as np
import pytest
from pyproj import Geod

from pipelines.emulator.fleet import FleetConfig, simulate_fleet
from service.worker import Worker
from tests.service.factories import post_trips

GEOD = Geod(ellps="WGS84")
CFG = FleetConfig(
    trucks=1, days=1, seed=21, trips_per_day=(2, 2), motorway_km=1, rural_km=1, urban_features=3, routes=1
)


def ring(lat: float, lon: float, r_m: float, n: int = 48) -> list[list[float]]:
    az = np.linspace(0, 360, n, endpoint=False)
    lons, lats, _ = GEOD.fwd(np.full(n, lon), np.full(n, lat), az, np.full(n, r_m))
    pts = [[float(x), float(y)] for x, y in zip(lons, lats, strict=True)]
    return [*pts, pts[0]]


def junction_geojson(j: dict, border_m: float) -> dict:
    """A circular border around an emulated roundabout with a gate on every arm (names as the truth's)."""
    r = j["radius_m"]
    props = {"role": "border", "id": f"emu-{j['id']}", "name": f"Roundabout {j['id']}"}
    feats = [
        {
            "type": "Feature",
            "properties": props,
            "geometry": {"type": "Polygon", "coordinates": [ring(j["centre_lat"], j["centre_lon"], r + border_m)]},
        },
        {
            "type": "Feature",
            "properties": {"role": "core"},
            "geometry": {"type": "Polygon", "coordinates": [ring(j["centre_lat"], j["centre_lon"], r + 6)]},
        },
    ]
    for a in j["arms"]:
        lon, lat, _ = GEOD.fwd(j["centre_lon"], j["centre_lat"], a["bearing_deg"], r + border_m - 8)
        for role in ("entry", "exit"):
            feats.append(
                {
                    "type": "Feature",
                    "properties": {"role": role, "name": a["name"]},
                    "geometry": {"type": "Point", "coordinates": [lon, lat]},
                }
            )
    return {"type": "FeatureCollection", "features": feats}


@pytest.fixture(scope="module")
def trips():
    return list(simulate_fleet(CFG))


def test_geofence_crossings_route_comparison_and_summary(client, fleet, engine, env_settings, trips):
    route = trips[0].route.geometry()
    rbs = list({j["id"]: j for j in route["junctions"] if j["kind"] == "roundabout"}.values())  # out and back
    assert rbs, "the emulated route has roundabouts"
    h = fleet.h(fleet.analyst)
    truth = [c for t in trips for c in t.truth.summary["crossings"] if c["kind"] == "roundabout"]
    border_m = truth[0]["border_m"]
    for j in rbs:
        r = client.post("/v1/geofences", json=junction_geojson(j, border_m), headers=h)
        assert r.status_code == 201, r.text
    post_trips(client, fleet.device_key, [t.raw for t in trips])
    Worker(engine, poll_s=0.05).run(once=True)

    fences = client.get("/v1/geofences", headers=fleet.h(fleet.manager)).json()
    assert sum(f["n_crossings"] for f in fences) == len(truth)  # every true crossing found, none invented
    by_key = {f["key"]: f for f in fences}
    got = []
    for f in fences:
        log = client.get(f"/v1/geofences/{f['id']}/crossings", headers=fleet.h(fleet.manager)).json()
        got += [(f["key"], c["t_enter_s"], c["entry_gate"], c["exit_gate"]) for c in log["crossings"]]
    right = 0
    for c in truth:
        key = f"emu-{c['id']}"
        # the circular test border is wider than the emulator's along-road border: allow queueing time
        near = [g for g in got if g[0] == key and abs(g[1] - c["t_border_enter_s"]) < 90]
        assert len(near) == 1, (c, near)
        right += (near[0][2], near[0][3]) == (c["entry_arm"], c["exit_arm"])
    assert right / len(truth) >= 0.98

    f = by_key[f"emu-{rbs[0]['id']}"]
    log = client.get(f"/v1/geofences/{f['id']}/crossings", headers=fleet.h(fleet.manager)).json()["crossings"]
    c0 = next(c for c in log if c["complete"])
    cmp = client.get(
        f"/v1/geofences/{f['id']}/routes/{c0['entry_gate']}/{c0['exit_gate']}", headers=fleet.h(fleet.manager)
    ).json()
    assert cmp["drivers"] and cmp["drivers"][0]["n_passes"] >= 1
    assert len(cmp["drivers"][0]["typical_pass"]["speed_mps"]) > 10
    for name in ("states_a", "states_b", "traction", "fuel"):
        png = client.get(
            f"/v1/geofences/{f['id']}/routes/{c0['entry_gate']}/{c0['exit_gate']}/charts/{name}.png",
            headers=fleet.h(fleet.manager),
        )
        assert png.status_code == 200 and png.content[:4] == b"\x89PNG", name
    assert client.get("/v1/geofences/summary/chart.png", headers=fleet.h(fleet.manager)).content[:4] == b"\x89PNG"
    summ = client.get("/v1/geofences/summary", headers=fleet.h(fleet.manager)).json()
    assert summ["rows"] and {"fuel_typical_l", "cruise_pct_mean", "n_passes"} <= set(summ["rows"][0])
    csv = client.get("/v1/geofences/summary?format=csv", headers=fleet.h(fleet.manager)).text
    assert csv.splitlines()[0].startswith("geofence_id,name,lat_deg,lon_deg")
    # the fleet report's roundabout section is the geofence summary (issue 15 item 4), the driver's own rows
    rep = client.get(f"/v1/fleets/{fleet.fleet_id}/report", headers=fleet.h(fleet.manager)).json()["roundabouts"]
    assert rep["available"] is True and rep["message"] is None
    assert rep["rows"] == summ["rows"]
    drep = client.get(f"/v1/drivers/{fleet.driver_id}/report", headers=fleet.h(fleet.manager)).json()["roundabouts"]
    assert drep["available"] and drep["rows"] and {r["driver"] for r in drep["rows"]} == {summ["rows"][0]["driver"]}
    later = client.get(
        f"/v1/fleets/{fleet.fleet_id}/report", params={"from": "2030-01-01"}, headers=fleet.h(fleet.manager)
    ).json()["roundabouts"]
    assert later["available"] is False and later["rows"] == [] and "no complete crossings" in later["message"]
    # proposals from the processed trips' junction detections: clusters already covered are not re-proposed
    from service.cli import main

    assert main(["geofences", "propose", "--fleet", str(fleet.fleet_id), "--min-trips", "2"]) == 0
    proposed = client.get("/v1/geofences?status=proposed", headers=fleet.h(fleet.manager)).json()
    active_keys = {g["key"] for g in fences}
    assert all(p["source"] == "proposal" and p["key"] not in active_keys for p in proposed)
    if proposed:
        acc = client.post(f"/v1/geofences/{proposed[0]['id']}/accept", headers=h)
        assert acc.status_code == 200 and acc.json()["status"] == "active"
        assert client.post(f"/v1/geofences/{proposed[0]['id']}/accept", headers=h).status_code == 422
    # unknown gate, other fleet: 404
    assert (
        client.get(f"/v1/geofences/{f['id']}/routes/nope/{c0['exit_gate']}", headers=fleet.h(fleet.manager)).status_code
        == 404
    )
    from tests.conftest import make_fleet

    other = make_fleet(engine, "Rival", "RV-2")
    assert client.get(f"/v1/geofences/{f['id']}/crossings", headers=other.h(other.manager)).status_code == 404


def test_bad_geojson_is_a_clear_422(client, fleet):
    h = fleet.h(fleet.analyst)
    j = {
        "id": 1,
        "centre_lat": 51.5,
        "centre_lon": 0.3,
        "radius_m": 20.0,
        "arms": [{"name": "a1", "bearing_deg": 0.0}, {"name": "a2", "bearing_deg": 120.0}],
    }
    good = junction_geojson(j, 40.0)
    assert client.post("/v1/geofences", json=good, headers=h).status_code == 201
    assert client.post("/v1/geofences", json=good, headers=h).status_code == 409
    r = client.post("/v1/geofences", json={"type": "FeatureCollection"}, headers=h)
    assert r.status_code == 422 and "geofence" in r.json()["message"]
    bow = {**good, "features": [dict(good["features"][0]), *good["features"][1:]]}
    bow["features"][0] = {
        **bow["features"][0],
        "properties": {"role": "border", "id": "bow"},
        "geometry": {
            "type": "Polygon",
            "coordinates": [[[0.3, 51.5], [0.301, 51.501], [0.301, 51.5], [0.3, 51.501], [0.3, 51.5]]],
        },
    }
    r = client.post("/v1/geofences", json=bow, headers=h)
    assert r.status_code == 422 and ("self" in r.json()["message"].lower() or "valid" in r.json()["message"])
    far = dict(good)
    far["features"] = [
        *good["features"],
        {
            "type": "Feature",
            "properties": {"role": "entry", "name": "far"},
            "geometry": {"type": "Point", "coordinates": [1.0, 52.0]},
        },
    ]
    far["features"][0] = {**far["features"][0], "properties": {"role": "border", "id": "far", "name": "x"}}
    r = client.post("/v1/geofences", json=far, headers=h)
    assert r.status_code == 422 and "outside" in r.json()["message"]
    assert client.post("/v1/geofences", json=good, headers=fleet.h(fleet.manager)).status_code == 403


def _queued_pipelines(engine) -> int:
    from sqlalchemy import func, select

    from service.db import session_scope
    from service.ingest.service import PIPELINE_JOB
    from service.models import Job

    with session_scope(engine) as s:
        return int(s.scalar(select(func.count(Job.id)).where(Job.kind == PIPELINE_JOB, Job.status == "queued")) or 0)


def test_new_geofences_rematch_only_the_trips_near_them_and_warn_when_none_is(
    client, fleet, engine, env_settings, trips, capsys
):
    """Issue 18: a geofence re-queues only the processed trips whose GPS extent passes near it, and importing
    an extract of another region (Monaco, for this fleet near 51.5 N 0.3 E) says so."""
    import json
    from pathlib import Path

    from service.cli import main

    post_trips(client, fleet.device_key, [t.raw for t in trips])
    Worker(engine, poll_s=0.05).run(once=True)
    n_trips = len(client.get("/v1/trips", headers=fleet.h(fleet.manager)).json())
    assert n_trips >= 2 and _queued_pipelines(engine) == 0

    monaco = Path(__file__).resolve().parents[2] / "pipelines" / "data" / "osm" / "monaco.osm.pbf"
    assert main(["geofences", "import-osm", str(monaco), "--fleet", str(fleet.fleet_id), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["added"] > 0 and rep["trips_requeued"] == 0 and _queued_pipelines(engine) == 0
    assert f"none of the fleet's {n_trips} processed trips passes near these {rep['added']} geofences" in rep["warning"]

    h = fleet.h(fleet.analyst)
    far = {"centre_lat": 52.2, "centre_lon": 0.12, "radius_m": 15.0, "id": "far", "arms": []}  # Cambridge: no trip
    far_doc = junction_geojson(far, 30.0)
    far_doc["features"].append(
        {
            "type": "Feature",
            "properties": {"role": "entry", "name": "a"},
            "geometry": {"type": "Point", "coordinates": [0.12, 52.2002]},
        }
    )
    far_doc["features"].append(
        {
            "type": "Feature",
            "properties": {"role": "exit", "name": "a"},
            "geometry": {"type": "Point", "coordinates": [0.12, 52.2002]},
        }
    )
    assert client.post("/v1/geofences", json=far_doc, headers=h).status_code == 201
    assert _queued_pipelines(engine) == 0
    route = trips[0].route.geometry()
    j = next(j for j in route["junctions"] if j["kind"] == "roundabout")
    near = [t for t in trips if any(x["id"] == j["id"] for x in t.route.geometry()["junctions"])]
    assert client.post("/v1/geofences", json=junction_geojson(j, 30.0), headers=h).status_code == 201
    assert _queued_pipelines(engine) == len(near) >= 1
