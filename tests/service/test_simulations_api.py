"""What-if simulations through the API and the worker (issue 9)."""

from __future__ import annotations

from service.db import session_scope
from service.models import DriverFit
from service.worker import Worker


def plant_fit(engine, fleet_id: int, driver_id: int, q1s: float) -> None:
    """A completed fit with known weights (the fitting itself is tested in test_drivermodel_api)."""
    with session_scope(engine) as s:
        s.add(
            DriverFit(
                fleet_id=fleet_id,
                driver_id=driver_id,
                source="sessions",
                task="drive-cycle",
                request={},
                status="done",
                result={"weights": {"q1s": q1s, "q1phi": 0.0, "q1phidot": 0.0, "q1d": 0.0, "r1": 1.0}, "gamma": 0.01},
            )
        )


def test_what_if_for_two_drivers_and_bad_requests(client, fleet, engine, env_settings):
    from tests.conftest import make_fleet

    h = fleet.h(fleet.analyst)
    d2 = client.post(
        "/v1/admin/drivers", json={"fleet": str(fleet.fleet_id), "name": "Second"}, headers=fleet.h(fleet.admin)
    ).json()["id"]
    # nobody fitted yet: a clear 422 saying what to do first
    r = client.post("/v1/simulations", json={"scenario": "cycle:cshvr"}, headers=h)
    assert r.status_code == 422 and "fit" in r.json()["message"]
    plant_fit(engine, fleet.fleet_id, fleet.driver_id, 600.0)
    r = client.post("/v1/simulations", json={"drivers": [fleet.driver_id, d2]}, headers=h)
    assert r.status_code == 422 and str(d2) in r.json()["message"]
    plant_fit(engine, fleet.fleet_id, d2, 150.0)
    bad = [
        ({"rho1": 1.5}, "rho1"),
        ({"frameworks": ["telepathic"]}, "frameworks"),
        ({"scenario": "cycle:nope"}, "cycle"),
        ({"scenario": "moon"}, "scenario"),
        ({"horizon_s": 0}, "horizon_s"),
        ({"frameworks": ["cooperative"], "rho1": 1.0}, "rho1"),
        ({"pedal": {"target": "green"}}, "pedal.target"),
        ({"pedal": {"target": "eco", "max_speed_mps": 99}}, "pedal.max_speed_mps"),
        ({"pedal": {"haptic": "sometimes"}}, "pedal.haptic"),
        ({"brake": "banana"}, "brake"),
    ]
    for body, field in bad:
        r = client.post("/v1/simulations", json=body, headers=h)
        assert r.status_code == 422 and field in r.text, (body, r.text)
    other = make_fleet(engine, "Other", "OT-4")
    assert client.post("/v1/simulations", json={"drivers": [other.driver_id]}, headers=h).status_code == 404
    assert client.post("/v1/simulations", json={}, headers=fleet.h(fleet.manager)).status_code == 403

    body = {"frameworks": ["decentralised", "one-sided"], "rho1": 0.5, "scenario": "cycle:cshvr", "duration_s": 60}
    r = client.post("/v1/simulations", json=body, headers=h)
    assert r.status_code == 202, r.text
    sim = r.json()
    assert sim["status"] == "queued" and len(sim["jobs"]) == 2
    # a second one is cancelled before any worker takes it
    r2 = client.post("/v1/simulations", json=body, headers=h).json()
    c = client.post(f"/v1/simulations/{r2['id']}/cancel", headers=h).json()
    assert c["status"] == "cancelled"
    Worker(engine, poll_s=0.05).run(once=True)
    done = client.get(f"/v1/simulations/{sim['id']}", headers=fleet.h(fleet.manager)).json()
    assert done["status"] == "done", done["jobs"]
    assert {x["driver_id"] for x in done["results"]} == {fleet.driver_id, d2}
    rows = done["summary"]
    assert {(x["driver_id"], x["framework"]) for x in rows} == {
        (d, f) for d in (fleet.driver_id, d2) for f in ("decentralised", "one-sided")
    }
    for x in rows:
        assert set(x["fuel_saving_pct"]) >= {"mean", "ci_low", "ci_high", "n"}
    listed = client.get("/v1/simulations?status=done", headers=fleet.h(fleet.manager)).json()
    assert [s["id"] for s in listed] == [sim["id"]]
    assert client.get(f"/v1/simulations/{sim['id']}", headers=other.h(other.manager)).status_code == 404


def test_a_failed_fit_never_feeds_a_simulation_unless_allowed(client, fleet, engine, env_settings):
    """Issue 19: the issue's on-road failure (a cruise-control stretch on the thesis truck: the model never moves)
    gives a real failed fit; the what-if answers 422 naming the fit and its reasons, unless allow_unreliable."""
    import numpy as np

    from pipelines.drivermodel.fitting import fit_on_road
    from pipelines.drivermodel.vehicle import VehiclePedalModel
    from pipelines.jsonsafe import json_clean

    t = np.arange(0.0, 300.0, 0.05)
    v = 19.5 + 2.5 * np.sin(2 * np.pi * t / 120.0)
    failed = fit_on_road(t, v, np.where((t > 100) & (t < 104), 3.0, 0.0), VehiclePedalModel())
    assert failed.verdict == "failed"
    with session_scope(engine) as s:
        row = DriverFit(
            fleet_id=fleet.fleet_id,
            driver_id=fleet.driver_id,
            source="trips",
            task="drive-cycle",
            request={},
            status="done",
            result=json_clean(failed.as_dict()),
        )
        s.add(row)
        s.flush()
        fit_id = row.id
    h = fleet.h(fleet.analyst)
    listed = client.get(f"/v1/drivers/{fleet.driver_id}/fits", headers=fleet.h(fleet.manager)).json()
    assert listed[0]["verdict"] == "failed" and listed[0]["reasons"]
    r = client.post("/v1/simulations", json={"scenario": "cycle:cshvr", "duration_s": 60}, headers=h)
    assert r.status_code == 422, r.text
    msg = r.json()["message"]
    assert f"fit {fit_id}" in msg and "failed" in msg and "allow_unreliable" in msg
    assert ("Γ" in msg) or ("distance" in msg)
    r = client.post(
        "/v1/simulations", json={"scenario": "cycle:cshvr", "duration_s": 60, "allow_unreliable": True}, headers=h
    )
    assert r.status_code == 202, r.text
    Worker(engine, poll_s=0.05).run(once=True)
    done = client.get(f"/v1/simulations/{r.json()['id']}", headers=h).json()
    assert done["status"] == "done" and done["results"][0]["fit"]["verdict"] == "failed"
    assert {x["case"] for x in done["cases"]} == {"fixed", "adapted"}
