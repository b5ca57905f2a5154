"""Issue 9 acceptance: a fleet what-if over an emulated month of the two thesis styles, through the API, two workers.

Two trucks (one aggressive, one economical driver, ``pipelines.emulator.drivers``) × 30 days with one short trip a
day (a few km of motorway, rural and urban road each). Everything goes through the service: the logger ingest API
(``post_fleet`` against a live server), the trip pipeline on the worker, the truck map refit, the on-road driver
fits (``POST /v1/drivers/{id}/fits {"trip_ids": …}``) and the fleet what-if on the drivers' own routes (``scenario:
"trips"``, the first 600 s of each of their 30 trips) run by two workers in threads.

The what-if's pedal setting is the eco pedal (``pedal: {"target": "eco", "haptic": true}``: the controller tracks
the driver's own trace capped at 80 km/h, its motor cannot press a released pedal) with a braking driver
(``brake: true``; the recorded trips have stops the thesis's brake-less model cannot follow). The acceptance
ordering must hold with the 95 % confidence intervals apart. The thesis's own setting (controller on the
driver's trace, no brake, motor may press a released pedal) is run too and printed: on these routes it predicts
a fuel *increase*, larger for the aggressive driver (see ``pipelines/drivermodel/whatif.py``).
"""

from __future__ import annotations

import threading

import pytest
from sqlalchemy import select

from pipelines.emulator.fleet import FleetConfig, build_trucks
from service.worker import Worker

pytestmark = [pytest.mark.slow, pytest.mark.isolated, pytest.mark.timeout(1800)]  # ≈ 110 s idle, 340 s under load

CFG = FleetConfig(
    trucks=2,
    days=30,
    seed=21,
    styles=("aggressive", "economical"),
    trips_per_day=(1, 1),
    motorway_km=3,
    rural_km=2,
    urban_features=2,
    routes=1,
)


def _run_two_workers(engine) -> list[Worker]:
    workers = [Worker(engine, poll_s=0.05) for _ in range(2)]
    threads = [threading.Thread(target=w.run, kwargs={"once": True}) for w in workers]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600)
    assert not any(t.is_alive() for t in threads)
    return workers


def test_fleet_whatif_over_an_emulated_month_of_both_styles(live_url, global_admin, engine, env_settings):
    import httpx

    from service.admin import service as svc
    from service.db import session_scope
    from service.fleetsim import post_fleet
    from service.models import Driver, Job, Trip, Truck

    # one logger packet a minute (the same samples as 10 s packets, a sixth of the requests: 2.5x faster here)
    summary = post_fleet(
        live_url, global_admin, CFG, fleet_name="What-if fleet", threads=1, flaky_link=False, packet_s=60.0
    )
    assert summary.report.rejected == 0 and summary.report.gave_up == 0
    assert len(summary.trip_ids) == CFG.trucks * CFG.days
    with session_scope(engine) as s:
        analyst = svc.create_token(s, summary.fleet_id, "analyst").secret
        styles = {t.driver: t.style.name for t in build_trucks(CFG)}
        drivers = {styles[d.name]: d.id for d in s.scalars(select(Driver).where(Driver.fleet_id == summary.fleet_id))}
        trucks = list(s.scalars(select(Truck.id).where(Truck.fleet_id == summary.fleet_id)))
    assert set(drivers) == {"aggressive", "economical"}

    _run_two_workers(engine)  # the trip pipeline of every trip
    h = {"Authorization": f"Bearer {analyst}"}
    with httpx.Client(base_url=live_url, headers=h, timeout=120) as c:
        trips = c.get("/v1/trips").json()
        assert len(trips) == len(summary.trip_ids)
        for tr in trips:
            assert c.get(f"/v1/trips/{tr['id']}/results").json()["status"] == "done"
        # each truck's maps, so the what-if predicts fuel with the truck's own fitted map
        for tid in trucks:
            assert c.post(f"/v1/trucks/{tid}/maps/refit").status_code == 202
        # on-road fits of each driver to their own trips
        fit_ids = {}
        for style, did in drivers.items():
            with session_scope(engine) as s:
                ids = list(s.scalars(select(Trip.id).where(Trip.driver_id == did)))
            r = c.post(f"/v1/drivers/{did}/fits", json={"trip_ids": ids})
            assert r.status_code == 202, r.text
            fit_ids[style] = r.json()["fit_id"] if "fit_id" in r.json() else r.json()["id"]
        _run_two_workers(engine)
        weights = {}
        for style, did in drivers.items():
            f = c.get(f"/v1/drivers/{did}/fits/{fit_ids[style]}").json()
            assert f["status"] == "done", f
            weights[style] = f["result"]["weights"]
        maps = {tid: c.get(f"/v1/trucks/{tid}/maps").json()["latest"] for tid in trucks}
        assert all(m is not None for m in maps.values())

        eco = {
            "scenario": "trips",
            "frameworks": ["decentralised", "one-sided"],
            "rho1": 0.75,
            "duration_s": 600,
            "max_trips": CFG.days,
            "pedal": {"target": "eco", "haptic": True},
            "brake": True,
        }
        thesis = {k: v for k, v in eco.items() if k not in ("pedal", "brake")}
        sims = {}
        for name, body in (("eco", eco), ("thesis", thesis)):
            r = c.post("/v1/simulations", json=body)
            assert r.status_code == 202, r.text
            sims[name] = r.json()
            assert len(sims[name]["jobs"]) == 2
        workers = _run_two_workers(engine)
        done = c.get(f"/v1/simulations/{sims['eco']['id']}").json()
        done_thesis = c.get(f"/v1/simulations/{sims['thesis']['id']}").json()
    sim = sims["eco"]
    assert done_thesis["status"] == "done", done_thesis["jobs"]
    assert done["status"] == "done", done["jobs"]
    assert len(done["results"]) == 2 and {x["driver_id"] for x in done["results"]} == set(drivers.values())
    with session_scope(engine) as s:  # one simulation job per driver, each run once, shared by the two workers
        rows = s.scalars(select(Job).where(Job.id.in_([j["job_id"] for j in sim["jobs"]]))).all()
        assert all(j.attempts == 1 for j in rows)
        assert all(j.payload["spec"]["pedal"]["target"] == "eco" and j.payload["spec"]["brake"] for j in rows)
    assert len(workers) == 2
    by = {(x["driver_id"], x["framework"]): x for x in done["summary"]}
    for res in done["results"]:
        assert res["fuel_model"].endswith("fuel map") or "fuel map (eq 2.5)" in res["fuel_model"], res["fuel_model"]
        assert len(res["whatif"]["runs"]["none"]) == CFG.days  # a month of the driver's own routes
    fws = ("decentralised", "one-sided")
    saving = {(style, fw): by[(did, fw)]["fuel_saving_pct"] for style, did in drivers.items() for fw in fws}
    by_t = {(x["driver_id"], x["framework"]): x for x in done_thesis["summary"]}
    saving_t = {(style, fw): by_t[(did, fw)]["fuel_saving_pct"] for style, did in drivers.items() for fw in fws}

    def fmt(d):  # type: ignore[no-untyped-def]
        return {
            f"{k[0]}/{k[1]}": f"{v['mean']:+.3f} [{v['ci_low']:+.3f}, {v['ci_high']:+.3f}] (n={v['n']})"
            for k, v in d.items()
        }

    print("\non-road weights", {k: round(v["q1s"]) for k, v in weights.items()})
    print("eco pedal + brake, predicted fuel saving % (mean [95 % CI])", fmt(saving))
    print("thesis setting, predicted fuel saving % (mean [95 % CI])", fmt(saving_t))
    for fw in fws:
        agg, eco_ = saving[("aggressive", fw)], saving[("economical", fw)]
        print(f"{fw}: margin {agg['mean'] - eco_['mean']:+.3f} pp, CI gap {agg['ci_low'] - eco_['ci_high']:+.3f} pp")
        # the acceptance ordering (issue 9), with the confidence intervals apart
        assert agg["ci_low"] > eco_["ci_high"], (fw, agg, eco_)
