"""The web dashboard end to end in headless Chromium: sign in, open every page, check the numbers shown
are the API's, save screenshots under ``test-artifacts/``.

The service runs under uvicorn on a random loopback port against a migrated SQLite file holding an
emulated fleet: one trip posted by a logger client and processed by the worker (so the trip page has raw
samples), the others stored through the worker's persistence; plus a phone (GPS-only) truck and driver whose
emulated trip (tests/reports/test_measured.py, seed 23) passes roundabouts that are geofenced before it is
ingested, so the Roundabouts page has rows and the GPS-only pages show "not measured". Basemap tiles are off
(``map_tile_url=""``: the test machine reaches no tile server), so the map shows the no-tiles fallback: the
track, events and the fleet's geofences on a plain background.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from tests.conftest import serve_in_thread
from tests.reports.emulated import LoadedFleet, emulated_fleet, load_fleet
from tests.service.test_trip_track import PLANTED_BRAKES_S

pytestmark = [pytest.mark.browser, pytest.mark.slow]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"


def _need_chromium() -> None:
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not (Path(p).exists() or shutil.which(Path(p).name))]
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"Chromium is required in CI but missing: {missing} (make chromium)")
        pytest.skip(f"Chromium not installed: {missing}")


MONACO = str(Path(__file__).resolve().parents[2] / "pipelines" / "data" / "osm" / "monaco.osm.pbf")
#: a tile server nobody listens on (the discard port): every tile fails to load
TILES_DOWN = "http://127.0.0.1:9/{z}/{x}/{y}.png"


@dataclass
class Site:
    base: str
    loaded: LoadedFleet
    ingested_trip_id: int
    gps_driver_id: int = 0
    gps_trip_id: int = 0
    harsh_trip_id: int = 0
    tiles_down_base: str = ""  # the same service with a basemap tile server that cannot be reached

    def api(self, path: str, **params: object) -> dict:
        r = httpx.get(
            self.base + path, params=params, headers={"Authorization": f"Bearer {self.loaded.manager}"}, timeout=30
        )
        r.raise_for_status()
        return r.json()


@pytest.fixture(scope="module")
def site() -> Iterator[Site]:
    _need_chromium()
    from pipelines.packets import packetize
    from service import migrate
    from service.admin import service as adm
    from service.app import create_app
    from service.db import make_engine, session_scope
    from service.loggerclient import LoggerClient
    from service.settings import Settings, get_settings
    from service.worker import Worker

    tmp = Path(tempfile.mkdtemp(prefix="hw-browser-"))
    url = f"sqlite:///{tmp / 'dash.db'}"
    migrate.upgrade(url)
    trips = emulated_fleet()
    engine = make_engine(url)
    loaded = load_fleet(engine, trips, skip=1)
    from pipelines.emulator.fleet import simulate_fleet
    from pipelines.fleet.geofences import geofence_from_geojson
    from pipelines.tripdata import RawTrip
    from service.geofences import service as gsvc
    from tests.reports.test_measured import CFG as PHONE_CFG
    from tests.reports.test_measured import PHONE_SIGNALS
    from tests.service.test_geofences_api import junction_geojson
    from tests.service.test_trip_track import planted_harsh_trip

    phone_sim = next(iter(simulate_fleet(PHONE_CFG)))
    with session_scope(engine) as s:
        key = adm.create_device(s, loaded.truck_ids[trips[0].truth.truck]).secret
        ph_truck = adm.create_truck(s, loaded.fleet_id, "PHONE-01")
        ph_driver = adm.create_driver(s, loaded.fleet_id, "Phone Driver")
        adm.assign_driver(s, ph_truck.id, ph_driver.id, 0.0)
        phone_key = adm.create_device(s, ph_truck.id).secret
        gps_driver_id = ph_driver.id
        # a generated trip with two planted harsh brakings (tests/service/test_trip_track.py), its own truck
        hz_truck = adm.create_truck(s, loaded.fleet_id, "PLANTED-01")
        hz_driver = adm.create_driver(s, loaded.fleet_id, "Planted Braker")
        adm.assign_driver(s, hz_truck.id, hz_driver.id, 0.0)
        harsh_key = adm.create_device(s, hz_truck.id).secret
        harsh_driver_id = hz_driver.id
    geo = phone_sim.route.geometry()
    rbs = list({j["id"]: j for j in geo["junctions"] if j["kind"] == "roundabout"}.values())
    border_m = next(c["border_m"] for c in phone_sim.truth.summary["crossings"] if c["kind"] == "roundabout")
    assert rbs, "the phone trip's route passes roundabouts"
    settings = Settings(
        database_url=url,
        archive_dir=str(tmp / "archive"),
        log_json=False,
        rate_limit_packets_per_s=1000,
        rate_limit_burst=10000,
        map_tile_url="",
    )
    served = serve_in_thread(create_app(settings))
    base = served.__enter__()
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HAULWISE_DATABASE_URL", url)
        mp.setenv("HAULWISE_ARCHIVE_DIR", str(tmp / "archive"))
        mp.setenv("HAULWISE_PIPELINE_SETTLE_S", "0")
        get_settings.cache_clear()
        rep = LoggerClient(base, key).send_all(packetize(trips[0].raw, 10.0))
        assert rep.rejected == 0 and rep.gave_up == 0
        # geofences stored directly: create_geofence would requeue the stored trips, which have no samples here
        with session_scope(engine) as s:
            for j in rbs:
                s.add(
                    gsvc.to_row(loaded.fleet_id, geofence_from_geojson(junction_geojson(j, border_m)), source="manual")
                )
        meta = {k: v for k, v in phone_sim.raw.meta.items() if "mass" not in k}
        phone = RawTrip({k: v for k, v in phone_sim.raw.signals.items() if k in (*PHONE_SIGNALS, "ignition")}, meta)
        rep = LoggerClient(base, phone_key).send_all(packetize(phone, 10.0))
        assert rep.rejected == 0 and rep.gave_up == 0
        planted, _, _ = planted_harsh_trip(1_472_000_000.0, 43.735, 7.42)  # in Monaco: its extract's roads
        rep = LoggerClient(base, harsh_key).send_all(packetize(planted, 10.0))
        assert rep.rejected == 0 and rep.gave_up == 0
        Worker(engine, poll_s=0.05).run(once=True)
        get_settings.cache_clear()
    # the fleet imports Monaco's extract as its road map after processing (the other trips are elsewhere)
    from service.roadmaps.service import store_fleet_map

    with session_scope(engine) as s:
        store_fleet_map(s, loaded.fleet_id, str(MONACO))
    down = serve_in_thread(create_app(settings.model_copy(update={"map_tile_url": TILES_DOWN})))
    site = Site(base, loaded, 0, gps_driver_id=gps_driver_id, tiles_down_base=down.__enter__())
    ingested = [t for t in site.api("/v1/trips", limit=1000) if t["n_packets"] > 0]
    assert len(ingested) == 3
    site.harsh_trip_id = next(t["id"] for t in ingested if t["driver_id"] == harsh_driver_id)
    site.ingested_trip_id = next(t["id"] for t in ingested if t["driver_id"] not in (gps_driver_id, harsh_driver_id))
    site.gps_trip_id = next(t["id"] for t in ingested if t["driver_id"] == gps_driver_id)
    yield site
    down.__exit__(None, None, None)
    served.__exit__(None, None, None)
    engine.dispose()
    shutil.rmtree(tmp, ignore_errors=True)


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    _need_chromium()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="hw-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={profile}",
        "--window-size=1400,1000",
    ):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})  # console, including CSP violations
    drv = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    drv.set_page_load_timeout(60)
    yield drv
    drv.quit()
    shutil.rmtree(profile, ignore_errors=True)


def _wait_view(drv, name: str, timeout_s: float = 60.0) -> None:
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(drv, timeout_s).until(
        lambda d: (
            d.execute_script("return document.body.dataset.view + ':' + document.body.dataset.ready")
            in (f"{name}:1", "error:1")
        )
    )
    err = drv.execute_script("const e = document.getElementById('error'); return e ? e.textContent : null")
    assert err is None, f"dashboard error on {name}: {err}"


def _shot(drv, name: str) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    h = drv.execute_script("return document.documentElement.scrollHeight")
    drv.set_window_size(1400, max(1000, min(int(h) + 40, 6000)))
    drv.save_screenshot(str(ARTIFACTS / f"dashboard-{name}.png"))
    drv.set_window_size(1400, 1000)


def _kpis(drv) -> dict[str, str]:
    return drv.execute_script(
        "const o = {}; for (const k of document.querySelectorAll('.kpi')) "
        "o[k.dataset.key] = k.querySelector('.value').dataset.value; return o"
    )


def _close(text: str, value: float, digits: int) -> bool:
    return abs(float(text.split()[0]) - value) <= 0.5 * 10**-digits + 1e-9


def test_dashboard_pages_show_the_api_numbers(site, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    drv = browser
    drv.get(site.base + "/dashboard")
    _wait_view(drv, "signin")
    _shot(drv, "signin")
    drv.find_element(By.ID, "token").send_keys("hwt_wrong_token")
    drv.find_element(By.ID, "signin").click()
    WebDriverWait(drv, 30).until(lambda d: d.find_element(By.ID, "signin-error").text)
    assert "invalid" in drv.find_element(By.ID, "signin-error").text
    assert drv.execute_script("return sessionStorage.getItem('haulwise_token')") is None
    tok = drv.find_element(By.ID, "token")
    tok.clear()
    tok.send_keys(site.loaded.manager)
    drv.find_element(By.ID, "signin").click()
    _wait_view(drv, "fleet")
    assert drv.execute_script("return sessionStorage.getItem('haulwise_token')") == site.loaded.manager

    # fleet overview: the ranking table is the ranking endpoint's, in order
    rank = site.api(f"/v1/fleets/{site.loaded.fleet_id}/ranking")
    rows = drv.find_elements(By.CSS_SELECTOR, "#ranking tbody tr")
    assert [int(r.get_attribute("data-driver-id")) for r in rows] == [d["driver_id"] for d in rank["drivers"]]
    for r, d in zip(rows, rank["drivers"], strict=True):
        assert r.find_element(By.CSS_SELECTOR, ".name").text == d["name"]
        adj_score = r.find_element(By.CSS_SELECTOR, ".adjusted-score")  # the difficulty-adjusted score column
        if d["adjusted_score"] is None or d["adjusted_score"]["value"] is None:
            assert adj_score.text in ("not adjusted", "—") and adj_score.get_attribute("data-value") == ""
            if d["adjusted_score"] is not None:
                assert adj_score.get_attribute("title") == d["adjusted_score"]["reason"]
        else:
            assert float(adj_score.get_attribute("data-value")) == d["adjusted_score"]["value"]
            assert adj_score.text.startswith("≈ ")  # estimated, so marked ≈
            assert _close(adj_score.text.removeprefix("≈ "), d["adjusted_score"]["value"], 0)
        adj = r.find_element(By.CSS_SELECTOR, ".adjusted")
        if d["adjusted_l_per_100km"]["value"] is None:  # the phone driver: no fuel signal
            assert adj.text == r.find_element(By.CSS_SELECTOR, ".l100").text == "not measured"
            continue
        assert float(adj.get_attribute("data-value")) == d["adjusted_l_per_100km"]["value"]
        assert _close(adj.text, d["adjusted_l_per_100km"]["value"], 1)
        assert _close(r.find_element(By.CSS_SELECTOR, ".l100").text, d["l_per_100km"]["value"], 1)
    assert drv.find_element(By.ID, "comparability").text == rank["comparability"]["summary"]
    weeks = drv.find_elements(By.CSS_SELECTOR, "#trend circle.week")
    assert [float(w.get_attribute("data-value")) for w in weeks] == [
        w["l_per_100km"]["value"] for w in rank["weekly"] if w["l_per_100km"]["value"] is not None
    ]
    assert float(_kpis(drv)["l_per_100km"]) == rank["fleet_l_per_100km"]["value"]
    _shot(drv, "fleet")

    # driver pages: KPIs, findings and all charts; the best and the worst driver
    fms = [d for d in rank["drivers"] if d["adjusted_l_per_100km"]["value"] is not None]
    assert any(d["driver_id"] == site.gps_driver_id for d in rank["drivers"]) and len(fms) >= 2
    for pos, label in ((0, "best"), (-1, "worst")):
        d = fms[pos]
        drv.get(site.base + f"/dashboard#/driver/{d['driver_id']}")
        _wait_view(drv, "driver")
        rep = site.api(f"/v1/drivers/{d['driver_id']}/report")
        assert drv.find_element(By.ID, "driver-name").text == rep["subject"]["name"]
        k = _kpis(drv)
        for key in ("distance_km", "fuel_used_l", "l_per_100km", "l_per_100tkm", "idle_share", "cruise_share_time"):
            assert float(k[key]) == rep["figures"][key]["value"], key
        assert float(k["adjusted_l_per_100km"]) == rep["adjusted_l_per_100km"]["value"]
        # the score and its change against the previous period
        sc = rep["score"]
        assert float(k["score"]) == sc["score"]["value"] and 0 <= sc["score"]["value"] <= 100
        shown = drv.find_element(By.CSS_SELECTOR, '.kpi[data-key="score_change"] .value').text
        if sc["change"]["value"] is None:
            assert shown == "not measured"
        else:
            assert float(shown) == pytest.approx(sc["change"]["value"], abs=0.5)
        subs = drv.find_elements(By.CSS_SELECTOR, "#sub-scores tbody tr")
        assert len(subs) == len(sc["sub_scores"]) + len(sc["left_out"]) > 0
        kinds = [f.get_attribute("data-kind") for f in drv.find_elements(By.CSS_SELECTOR, "#findings .finding")]
        assert kinds == [f["kind"] for f in rep["findings"]]
        if label == "worst":
            assert {"cruise_control", "high_pedal"} <= set(kinds)
            msgs = [f.text for f in drv.find_elements(By.CSS_SELECTOR, "#findings .message")]
            assert msgs == [f["message"] for f in rep["findings"]]
        imgs = drv.find_elements(By.CSS_SELECTOR, ".charts img")
        assert len(imgs) == 10
        for img in imgs:
            assert img.get_attribute("data-loaded") == "1"
            assert drv.execute_script("return arguments[0].naturalWidth", img) > 100
        _shot(drv, f"driver-{label}")

    # trip page of the ingested trip: the map draws the downsampled track, junction and harsh-event markers,
    # the fleet's geofences (no tiles here); driver, truck, local times; speed in km/h
    tid = site.ingested_trip_id
    drv.get(site.base + f"/dashboard#/trip/{tid}")
    _wait_view(drv, "trip")
    res = site.api(f"/v1/trips/{tid}/results")
    tr = site.api(f"/v1/trips/{tid}/track", max_points=1500)
    n = len(tr["track"]["lat"])
    assert 100 < n <= 1500
    track = drv.find_element(By.CSS_SELECTOR, "#map path.track")
    assert int(track.get_attribute("data-points")) == n and len(track.get_attribute("d")) > 100
    assert drv.find_element(By.ID, "map").get_attribute("data-tiles") == "0"
    assert not drv.find_elements(By.CSS_SELECTOR, "#map .leaflet-tile")
    n_j = sum(1 for j in res["junctions"] if j["lat_deg"] is not None and j["lon_deg"] is not None)
    assert n_j > 0 and len(drv.find_elements(By.CSS_SELECTOR, "#map path.junction")) == n_j
    n_h = sum(1 for h in tr["harsh_events"] if h["lat_deg"] is not None)
    assert len(drv.find_elements(By.CSS_SELECTOR, "#map path.harsh")) == n_h
    assert drv.find_elements(By.CSS_SELECTOR, "#map path.geofence")  # the fleet's roundabouts as the fallback
    assert drv.find_element(By.ID, "trip-driver").text == tr["driver"]
    assert drv.find_element(By.ID, "trip-truck").text == tr["truck"]
    assert drv.find_element(By.ID, "trip-start").get_attribute("data-value") == tr["start_local"]
    assert drv.find_element(By.ID, "trip-end").get_attribute("data-value") == tr["end_local"]
    k = _kpis(drv)
    assert float(k["distance_m"]) == res["summary"]["distance_m"]
    assert float(k["fuel_used_l"]) == res["summary"]["fuel_used_l"]
    assert int(k["harsh_brakes"]) == sum(1 for h in tr["harsh_events"] if h["kind"] == "harsh_brake")
    # the junction count says how it was found: here no road map, so an estimate ("≈ N", reason as tooltip)
    jk = drv.find_element(By.CSS_SELECTOR, '.kpi[data-key="junctions"]')
    jc = res["junction_count"]
    assert jk.get_attribute("data-status") == jc["status"] == "estimated"
    assert jk.find_element(By.CSS_SELECTOR, ".value").text == f"≈ {len(res['junctions'])}"
    assert jk.get_attribute("title") == jc["reason"]
    # the mass says where it came from: a weighbridge / FMS reading is measured, a force-balance figure "≈"
    mk, mf = drv.find_element(By.CSS_SELECTOR, '.kpi[data-key="mass_kg"]'), res["mass"]
    assert mk.get_attribute("data-status") == mf["status"] and mk.get_attribute("title") == mf["reason"]
    shown = f"{mf['value'] / 1000:.1f}"
    assert mk.find_element(By.CSS_SELECTOR, ".value").text == (f"≈ {shown}" if mf["status"] == "estimated" else shown)
    shares = {
        r.get_attribute("data-state"): float(r.find_element(By.CSS_SELECTOR, ".share").get_attribute("data-value"))
        for r in drv.find_elements(By.CSS_SELECTOR, "#trip-states tbody tr")
    }
    assert shares == {
        **{s: v["share"] for s, v in res["state_a"].items()},
        **{s: v["share"] for s, v in res["state_b"].items()},
    }
    assert tr["speed_source"] == "wheel_speed"
    speed = drv.find_element(By.CSS_SELECTOR, "#speed-plot polyline")
    assert int(speed.get_attribute("data-points")) == len(tr["speed_kmh"]["t"]) > 100
    assert "km/h" in drv.find_element(By.CSS_SELECTOR, "#speed-plot .y-label").text
    ticks = [int(t.text) for t in drv.find_elements(By.CSS_SELECTOR, "#speed-plot .y-tick")]
    assert ticks[0] == 0 and ticks[-1] >= max(tr["speed_kmh"]["v"])  # the axis spans the speeds, in km/h
    _shot(drv, "trip")

    # the planted harsh brakings: one red marker each on the map and a mark each on the speed plot
    drv.get(site.base + f"/dashboard#/trip/{site.harsh_trip_id}")
    _wait_view(drv, "trip")
    tr = site.api(f"/v1/trips/{site.harsh_trip_id}/track")
    assert [h["kind"] for h in tr["harsh_events"]] == ["harsh_brake"] * len(PLANTED_BRAKES_S)
    assert len(drv.find_elements(By.CSS_SELECTOR, "#map path.harsh_brake")) == len(PLANTED_BRAKES_S)
    assert len(drv.find_elements(By.CSS_SELECTOR, "#speed-plot line.harsh_brake")) == len(PLANTED_BRAKES_S)
    assert _kpis(drv)["harsh_brakes"] == str(len(PLANTED_BRAKES_S))
    # no tiles: the planted trip (in Monaco) draws over the roads of the fleet's imported extract
    n_roads = len(tr["map"]["roads"])
    assert n_roads > 5 and drv.find_element(By.ID, "map").get_attribute("data-roads") == str(n_roads)
    assert len(drv.find_elements(By.CSS_SELECTOR, "#map path.road")) == n_roads
    assert "roads of the fleet's OSM extract" in drv.find_element(By.ID, "map-note").text
    _shot(drv, "trip-harsh")

    # a configured tile server that cannot be reached: after the failed tiles the map fetches the fleet's roads
    from selenium.webdriver.support.ui import WebDriverWait

    drv.get(site.tiles_down_base + "/dashboard")
    drv.execute_script("sessionStorage.setItem('haulwise_token', arguments[0])", site.loaded.manager)
    drv.get(site.tiles_down_base + f"/dashboard#/trip/{site.harsh_trip_id}")
    drv.refresh()
    _wait_view(drv, "trip")
    assert drv.find_element(By.ID, "map").get_attribute("data-tiles") == "1"
    WebDriverWait(drv, 30).until(lambda d: d.find_element(By.ID, "map").get_attribute("data-roads") is not None)
    roads = site.api(f"/v1/trips/{site.harsh_trip_id}/roads")
    assert roads["road_map"] == "monaco.osm.pbf" and len(roads["roads"]) == n_roads
    assert drv.find_element(By.ID, "map").get_attribute("data-tiles-failed") == "1"
    assert len(drv.find_elements(By.CSS_SELECTOR, "#map path.road")) == n_roads
    assert drv.find_element(By.ID, "map-note").text.startswith("the basemap tiles could not be loaded")
    assert drv.find_elements(By.CSS_SELECTOR, "#map path.track") and not drv.find_elements(
        By.CSS_SELECTOR, "#map img.leaflet-tile-loaded"
    )
    _shot(drv, "trip-tiles-unreachable")  # the next page load is back on the first origin (its token kept)

    # the GPS-only phone trip: speed from GPS (never "no samples"), fuel and pedal not measured
    drv.get(site.base + f"/dashboard#/trip/{site.gps_trip_id}")
    _wait_view(drv, "trip")
    tr = site.api(f"/v1/trips/{site.gps_trip_id}/track")
    assert tr["speed_source"] == "gps_speed"
    speed = drv.find_element(By.CSS_SELECTOR, "#speed-plot polyline")
    assert int(speed.get_attribute("data-points")) == len(tr["speed_kmh"]["t"]) > 100
    assert drv.find_element(By.CSS_SELECTOR, "#speed-plot .y-label").text == "speed (GPS) [km/h]"
    assert "not measured" in drv.find_element(By.ID, "pedal-plot").text
    fuel = drv.find_element(By.CSS_SELECTOR, '.kpi[data-key="fuel_used_l"] .value')
    assert fuel.text == "not measured" and fuel.get_attribute("data-value") == ""
    res = site.api(f"/v1/trips/{site.gps_trip_id}/results")
    assert res["summary"]["mass_method"] == "nominal"  # no weighbridge ticket: the nominal mass is marked
    mass = drv.find_element(By.CSS_SELECTOR, '.kpi[data-key="mass_kg"]')
    assert mass.get_attribute("data-status") == "assumed" and mass.text.endswith("(assumed)")
    assert drv.find_element(By.CSS_SELECTOR, "#map path.track")
    _shot(drv, "trip-gps-only")

    # the GPS-only driver: fuel, cruise, pedal read "not measured", never 0; the score says what it left out
    drv.get(site.base + f"/dashboard#/driver/{site.gps_driver_id}")
    _wait_view(drv, "driver")
    rep = site.api(f"/v1/drivers/{site.gps_driver_id}/report")
    for key in ("fuel_used_l", "l_per_100km", "cruise_share_time"):
        assert rep["figures"][key]["value"] is None
        v = drv.find_element(By.CSS_SELECTOR, f'.kpi[data-key="{key}"] .value')
        assert v.text == "not measured" and v.get_attribute("data-value") == "", key
    left = {r.get_attribute("data-sub") for r in drv.find_elements(By.CSS_SELECTOR, "#sub-scores tr.left-out")}
    assert {"cruise", "pedal_at_speed"} <= left == set(rep["score"]["left_out"])
    _shot(drv, "driver-gps-only")

    # roundabouts: the geofence summary's rows (the phone trip's crossings), fuel not measured on a phone
    drv.get(site.base + "/dashboard#/roundabouts")
    _wait_view(drv, "roundabouts")
    rb = site.api(f"/v1/fleets/{site.loaded.fleet_id}/report")["roundabouts"]
    assert rb["available"] and rb["rows"]
    rows = drv.find_elements(By.CSS_SELECTOR, "#roundabouts tbody tr")
    assert len(rows) == len(rb["rows"])
    for r, row in zip(rows, rb["rows"], strict=True):
        assert r.find_element(By.CSS_SELECTOR, ".name").text == row["name"]
        assert r.find_element(By.CSS_SELECTOR, ".n_passes").text == str(row["n_passes"])
        if row["driver"] == "Phone Driver":
            assert r.find_element(By.CSS_SELECTOR, ".fuel").text == "not measured"
    _shot(drv, "roundabouts")

    # sign out clears the token
    drv.find_element(By.ID, "signout").click()
    _wait_view(drv, "signin")
    assert drv.execute_script("return sessionStorage.getItem('haulwise_token')") is None
    # the dashboard's Content-Security-Policy (service/app.py) blocked nothing it needs
    blocked = [e["message"] for e in drv.get_log("browser") if "Content Security Policy" in e["message"]]
    assert blocked == [], blocked
