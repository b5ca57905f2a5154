"""The web dashboard end to end in headless Chromium: sign in, open every page, check the numbers shown
are the API's, save screenshots under ``test-artifacts/``.

The service runs under uvicorn on a random loopback port against a migrated SQLite file holding an
emulated fleet: one trip posted by a logger client and processed by the worker (so the trip page has raw
samples), the others stored through the worker's persistence.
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

pytestmark = [pytest.mark.browser, pytest.mark.slow]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"


def _need_chromium() -> None:
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not (Path(p).exists() or shutil.which(Path(p).name))]
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"Chromium is required in CI but missing: {missing} (make chromium)")
        pytest.skip(f"Chromium not installed: {missing}")


@dataclass
class Site:
    base: str
    loaded: LoadedFleet
    ingested_trip_id: int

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
    with session_scope(engine) as s:
        key = adm.create_device(s, loaded.truck_ids[trips[0].truth.truck]).secret
    settings = Settings(
        database_url=url,
        archive_dir=str(tmp / "archive"),
        log_json=False,
        rate_limit_packets_per_s=1000,
        rate_limit_burst=10000,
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
        Worker(engine, poll_s=0.05).run(once=True)
        get_settings.cache_clear()
    site = Site(base, loaded, 0)
    ingested = [t for t in site.api("/v1/trips", limit=1000) if t["n_packets"] > 0]
    assert len(ingested) == 1
    site.ingested_trip_id = ingested[0]["id"]
    yield site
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
        adj = r.find_element(By.CSS_SELECTOR, ".adjusted")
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
    for pos, label in ((0, "best"), (-1, "worst")):
        d = rank["drivers"][pos]
        drv.get(site.base + f"/dashboard#/driver/{d['driver_id']}")
        _wait_view(drv, "driver")
        rep = site.api(f"/v1/drivers/{d['driver_id']}/report")
        assert drv.find_element(By.ID, "driver-name").text == rep["subject"]["name"]
        k = _kpis(drv)
        for key in ("distance_km", "fuel_used_l", "l_per_100km", "l_per_100tkm", "idle_share", "cruise_share_time"):
            assert float(k[key]) == rep["figures"][key]["value"], key
        assert float(k["adjusted_l_per_100km"]) == rep["adjusted_l_per_100km"]["value"]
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

    # trip page of the ingested trip: the track is the samples' lat/lon, junctions from the results
    tid = site.ingested_trip_id
    drv.get(site.base + f"/dashboard#/trip/{tid}")
    _wait_view(drv, "trip")
    res = site.api(f"/v1/trips/{tid}/results")
    sam = site.api(f"/v1/trips/{tid}/samples", signals="latitude,longitude")
    n = min(len(sam["signals"]["latitude"]["v"]), len(sam["signals"]["longitude"]["v"]))
    assert n > 100
    assert int(drv.find_element(By.ID, "track").get_attribute("data-points")) == n
    n_j = sum(1 for j in res["junctions"] if j["lat_deg"] is not None and j["lon_deg"] is not None)
    assert n_j > 0 and len(drv.find_elements(By.CSS_SELECTOR, "#map circle.junction")) == n_j
    k = _kpis(drv)
    assert float(k["distance_m"]) == res["summary"]["distance_m"]
    assert float(k["fuel_used_l"]) == res["summary"]["fuel_used_l"]
    shares = {
        r.get_attribute("data-state"): float(r.find_element(By.CSS_SELECTOR, ".share").get_attribute("data-value"))
        for r in drv.find_elements(By.CSS_SELECTOR, "#trip-states tbody tr")
    }
    assert shares == {
        **{s: v["share"] for s, v in res["state_a"].items()},
        **{s: v["share"] for s, v in res["state_b"].items()},
    }
    assert int(drv.find_element(By.CSS_SELECTOR, "#speed-plot polyline").get_attribute("data-points")) > 1000
    _shot(drv, "trip")

    # roundabouts: says there is no analysis yet, with the API's message
    drv.get(site.base + "/dashboard#/roundabouts")
    _wait_view(drv, "roundabouts")
    msg = site.api(f"/v1/fleets/{site.loaded.fleet_id}/report")["roundabouts"]["message"]
    assert drv.find_element(By.ID, "roundabouts-message").text == msg
    _shot(drv, "roundabouts")

    # sign out clears the token
    drv.find_element(By.ID, "signout").click()
    _wait_view(drv, "signin")
    assert drv.execute_script("return sessionStorage.getItem('haulwise_token')") is None
    # the dashboard's Content-Security-Policy (service/app.py) blocked nothing it needs
    blocked = [e["message"] for e in drv.get_log("browser") if "Content Security Policy" in e["message"]]
    assert blocked == [], blocked
