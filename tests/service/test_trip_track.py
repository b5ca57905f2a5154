"""``GET /v1/trips/{id}/track`` on SQLite and PostgreSQL: an emulated trip of 82 minutes (seed 5, truth from the
emulator) ingested through the API is fetched downsampled for the trip page in ≤ 500 kB (the raw samples of the
same signals are several MB), with the driver, the truck, local times in the fleet's time zone, speed from the
wheel or — on a GPS-only phone trip — from GPS, and the harsh events located on the track.

Tuned on: the route lengths (motorway 14 km, rural 6.5 km, seed 5) were picked to give an ≈ 82-minute trip; the
size limit and the event checks were not tuned."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from pipelines.tripdata import RawTrip
from service.trips.service import TRACK_SIGNALS
from tests.service.factories import post_trips

pytestmark = pytest.mark.slow
LIMIT_BYTES = 500_000


@functools.cache
def _trip() -> RawTrip:
    from pipelines.emulator.fleet import FleetConfig, simulate_fleet

    cfg = FleetConfig(trucks=1, days=1, seed=5, trips_per_day=(1, 1), motorway_km=14, rural_km=6.5, urban_features=4)
    raw = next(iter(simulate_fleet(cfg))).raw
    # only what the trip page reads (the endpoint reads nothing else) plus ignition, which closes the trip
    return RawTrip({k: v for k, v in raw.signals.items() if k in (*TRACK_SIGNALS, "ignition")}, raw.meta)


def _duration_min(raw: RawTrip) -> float:
    ts = [s.t_s for s in raw.signals.values() if len(s)]
    return (max(float(t.max()) for t in ts) - min(float(t.min()) for t in ts)) / 60


@pytest.mark.parametrize("gps_only", [False, True], ids=["fms", "gps-only"])
def test_track_of_an_82_minute_trip_is_small_and_complete(client, fleet, app, gps_only):
    raw = _trip()
    assert 78 <= _duration_min(raw) <= 86, _duration_min(raw)
    if gps_only:
        raw = RawTrip({k: v for k, v in raw.signals.items() if k not in ("wheel_speed", "accel_pedal")}, raw.meta)
    app.state.settings = app.state.settings.model_copy(update={"trip_timezone": "Europe/London"})
    post_trips(client, fleet.device_key, [raw])
    h = fleet.h(fleet.manager)
    tid = client.get("/v1/trips", headers=h).json()[0]["id"]

    r = client.get(f"/v1/trips/{tid}/track", headers=h)
    assert r.status_code == 200, r.text
    size = len(r.content)
    raw_size = len(
        client.get(f"/v1/trips/{tid}/samples", params={"signals": ",".join(TRACK_SIGNALS)}, headers=h).content
    )
    kind = "GPS-only" if gps_only else "FMS"
    print(f"{_duration_min(raw):.1f}-minute {kind} trip: track {size} bytes, raw samples {raw_size} bytes")
    assert size <= LIMIT_BYTES
    if not gps_only:
        assert raw_size > LIMIT_BYTES  # what the page fetched before (issue 15: 7.7 MB)
    doc = r.json()
    assert doc["driver"] == f"Driver of {fleet.registration}" and doc["truck"] == fleet.registration
    assert doc["time_zone"] == "Europe/London" and doc["start_local"].endswith("+01:00")  # 2016-09-05: BST
    n = doc["max_points"]
    assert 100 < len(doc["track"]["lat"]) <= n and len(doc["track"]["lat"]) == len(doc["track"]["lon"])
    lat_truth = raw.signals["latitude"].values
    assert min(doc["track"]["lat"]) == pytest.approx(np.nanmin(lat_truth), abs=1e-5)
    assert max(doc["track"]["lat"]) == pytest.approx(np.nanmax(lat_truth), abs=1e-5)
    sp = doc["speed_kmh"]
    assert 100 < len(sp["v"]) <= n
    if gps_only:
        assert doc["speed_source"] == "gps_speed" and doc["accel_pedal_pct"] is None
        truth_kmh = raw.signals["gps_speed"].values * 3.6
    else:
        assert doc["speed_source"] == "wheel_speed" and 100 < len(doc["accel_pedal_pct"]["v"]) <= n
        truth_kmh = raw.signals["wheel_speed"].values
    assert max(sp["v"]) == pytest.approx(float(np.nanmax(truth_kmh)), abs=0.1)  # LTTB keeps the peak
    assert doc["n_raw"]["latitude"] == len(lat_truth)
    for ev in doc["harsh_events"]:
        assert ev["lat_deg"] is not None and min(lat_truth) - 1e-6 <= ev["lat_deg"] <= max(lat_truth) + 1e-6
        assert (ev["peak_mps2"] > 1.5) if ev["kind"] == "harsh_accel" else (ev["peak_mps2"] < -2.0)
    assert doc["map"]["tile_url"] == "https://tile.openstreetmap.org/{z}/{x}/{y}.png"
    json.dumps(doc)


def test_track_is_fleet_scoped_and_validates_max_points(client, fleet, engine):
    from tests.conftest import make_fleet

    other = make_fleet(engine, "Other Haulage", "OT-01")
    raw = _trip()
    short = RawTrip({k: v.__class__(v.t_s[: len(v) // 20], v.values[: len(v) // 20]) for k, v in raw.signals.items()})
    post_trips(client, fleet.device_key, [short])
    tid = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()[0]["id"]
    assert client.get(f"/v1/trips/{tid}/track", headers=other.h(other.manager)).status_code == 404
    assert (
        client.get(f"/v1/trips/{tid}/track", params={"max_points": 5}, headers=fleet.h(fleet.manager)).status_code
        == 422
    )
    r = client.get(f"/v1/trips/{tid}/track", params={"max_points": 50}, headers=fleet.h(fleet.manager)).json()
    assert len(r["track"]["lat"]) <= 50 and len(r["speed_kmh"]["v"]) <= 50


def test_dashboard_csp_allows_the_tile_server_only_and_leaflet_is_served(client):
    from service.app import dashboard_headers

    csp = client.get("/dashboard").headers["content-security-policy"]
    assert "img-src 'self' https://tile.openstreetmap.org blob: data:;" in csp and "script-src 'self';" in csp
    assert "img-src 'self' blob:" in dashboard_headers("")["Content-Security-Policy"]
    sub = dashboard_headers("https://{s}.tiles.example.org/{z}/{x}/{y}.png")["Content-Security-Policy"]
    assert "img-src 'self' https://*.tiles.example.org blob:" in sub
    bad = dashboard_headers("https://x.org; script-src *")["Content-Security-Policy"]
    assert "script-src 'self';" in bad and "*" not in bad
    js = client.get("/dashboard/static/vendor/leaflet/leaflet.js")
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
    assert "Leaflet 1.9.4" in js.text[:200]
    assert client.get("/dashboard/static/vendor/leaflet/..%2Fapp.js").status_code == 404
    assert client.get("/dashboard/static/vendor/nope/leaflet.js").status_code == 404


PLANTED_BRAKES_S = (200.0, 400.0)  # harsh brakings: −3 m/s² for 2 s; an ordinary one (−1 m/s²) at 300 s


def planted_harsh_trip(t0: float, lat0: float = 51.48, lon0: float = 0.32) -> tuple[RawTrip, np.ndarray, np.ndarray]:
    """A generated 10-minute trip whose truth is known: 20 Hz wheel speed at 72 km/h with the harsh brakings of
    :data:`PLANTED_BRAKES_S` and one ordinary braking, 1 Hz GPS heading north; also the GPS times and latitudes."""
    from pipelines.tripdata import SignalSeries

    t = t0 + np.arange(0.0, 600.0, 0.05)
    a = np.zeros_like(t)
    for start, acc in ((PLANTED_BRAKES_S[0], -3.0), (PLANTED_BRAKES_S[1], -3.0), (300.0, -1.0)):
        a[(t - t0 >= start) & (t - t0 < start + 2.0)] = acc
    v = 20.0 + np.cumsum(a) * 0.05
    tg = t0 + np.arange(0.0, 600.0, 1.0)
    dist = np.interp(tg, t, np.cumsum(v) * 0.05)
    lat = lat0 + dist / 111_320.0
    sig = {
        "wheel_speed": SignalSeries(t, v * 3.6),
        "gps_speed": SignalSeries(tg, np.interp(tg, t, v)),
        "latitude": SignalSeries(tg, lat),
        "longitude": SignalSeries(tg, np.full(tg.size, lon0)),
        "ignition": SignalSeries(np.array([t0, t0 + 600.0]), np.array([1.0, 0.0])),  # off after the last sample
    }
    return RawTrip(sig), tg, lat


def test_planted_harsh_brakings_are_placed_on_the_track(client, fleet):
    t0 = 1_473_055_700.0
    raw, tg, lat = planted_harsh_trip(t0)
    post_trips(client, fleet.device_key, [raw])
    h = fleet.h(fleet.manager)
    trips = client.get("/v1/trips", headers=h).json()
    assert len(trips) == 1
    doc = client.get(f"/v1/trips/{trips[0]['id']}/track", headers=h).json()
    ev = doc["harsh_events"]
    assert [e["kind"] for e in ev] == ["harsh_brake", "harsh_brake"]
    for e, start in zip(ev, PLANTED_BRAKES_S, strict=True):
        assert start - 1 <= e["t_s"] - t0 <= start + 3 and e["peak_mps2"] == pytest.approx(-3.0, abs=0.3)
        assert e["lat_deg"] == pytest.approx(float(np.interp(e["t_s"], tg, lat)), abs=1e-5)
        assert e["lon_deg"] == pytest.approx(0.32, abs=1e-6)
