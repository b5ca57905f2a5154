"""Issue 19 acceptance through the user's interfaces, on a default ``simulate-fleet`` fleet (issue 9's what-if with it).

``simulate-fleet --trucks 2 --days 2 --seed 33`` (FleetConfig defaults otherwise: both styles, generated roads, no
DEM) goes through the service as a user's fleet does: the logger ingest API (``post_fleet`` against a live
server), the trip pipeline on two workers, each truck's map refit (API), the on-road driver fits
(``POST /v1/drivers/{id}/fits {"trip_ids": …}``), the fleet what-if on the drivers' own routes with the eco pedal
(haptic, braking driver), and the CLI ``whatif --driver`` / ``drivermodel fit --driver`` against the same database.

Seeds: the on-road fit was tuned on seeds 11, 5, 14 and 21 and checked on 27, 33 and 40
(tests/drivermodel/test_onroad.py uses 27 and 40); 33 is used here. Checked: good verdicts for both styles, the
fixed and adapted cases side by side with their source, intervals that carry the fit's weight interval and the
truck map's trip bootstrap, each driver's gap to the fleet's best driver model, and the CLI reading the truck's
fitted map. Printed: the numbers behind the README table.
"""

from __future__ import annotations

import json
import threading

import pytest
from sqlalchemy import select

from pipelines.emulator.fleet import FleetConfig, build_trucks
from service.worker import Worker

pytestmark = [pytest.mark.slow, pytest.mark.isolated, pytest.mark.timeout(1800)]  # ≈ 100 s idle per backend

CFG = FleetConfig(trucks=2, days=2, seed=33)


def _run_two_workers(engine) -> list[Worker]:
    workers = [Worker(engine, poll_s=0.05) for _ in range(2)]
    threads = [threading.Thread(target=w.run, kwargs={"once": True}) for w in workers]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=900)
    assert not any(t.is_alive() for t in threads)
    return workers


def test_default_fleet_fits_and_whatif_through_the_api_and_cli(live_url, global_admin, engine, env_settings, capsys):
    import httpx

    from service.admin import service as svc
    from service.cli import main as cli
    from service.db import session_scope
    from service.fleetsim import post_fleet
    from service.models import Driver, Trip, Truck

    summary = post_fleet(live_url, global_admin, CFG, fleet_name="Default fleet", threads=1, packet_s=60.0)
    assert summary.report.rejected == 0 and summary.report.gave_up == 0
    with session_scope(engine) as s:
        analyst = svc.create_token(s, summary.fleet_id, "analyst").secret
        manager = svc.create_token(s, summary.fleet_id, "manager").secret
        styles = {t.driver: t.style.name for t in build_trucks(CFG)}
        drivers = {styles[d.name]: d.id for d in s.scalars(select(Driver).where(Driver.fleet_id == summary.fleet_id))}
        trucks = list(s.scalars(select(Truck.id).where(Truck.fleet_id == summary.fleet_id)))
    _run_two_workers(engine)  # the trip pipeline of every trip
    h = {"Authorization": f"Bearer {analyst}"}
    with httpx.Client(base_url=live_url, headers=h, timeout=300) as c:
        for tid in trucks:
            assert c.post(f"/v1/trucks/{tid}/maps/refit").status_code == 202
        fit_ids = {}
        for style, did in drivers.items():
            with session_scope(engine) as s:
                ids = list(s.scalars(select(Trip.id).where(Trip.driver_id == did)))
            r = c.post(f"/v1/drivers/{did}/fits", json={"trip_ids": ids})
            assert r.status_code == 202, r.text
            fit_ids[style] = r.json()["id"]
        _run_two_workers(engine)
        fits = {}
        for style, did in drivers.items():
            f = c.get(f"/v1/drivers/{did}/fits/{fit_ids[style]}", headers={"Authorization": f"Bearer {manager}"}).json()
            assert f["status"] == "done", f
            assert f["verdict"] == "good", (style, f["reasons"], f["result"]["quality"])
            # the model runs at the median of the fitted stretches' segment masses; this fleet's trucks go out
            # laden (≈ 39–42 t) and come back unladen (15 t) after the payload drop (emulator truth, per-stretch
            # masses against it in tests/drivermodel/test_onroad.py)
            assert 14000.0 <= f["result"]["on_road"]["model"]["mass_kg"] <= 44000.0
            fits[style] = f["result"]
        listed = c.get(f"/v1/drivers/{drivers['aggressive']}/fits").json()
        assert listed[0]["verdict"] == "good"
        maps = {tid: c.get(f"/v1/trucks/{tid}/maps").json()["latest"] for tid in trucks}
        assert all(m is not None for m in maps.values())

        body = {
            "scenario": "trips",
            "frameworks": ["decentralised"],
            "duration_s": 300,
            "max_trips": 4,
            "pedal": {"target": "eco", "haptic": True},
            "brake": True,
        }
        r = c.post("/v1/simulations", json=body)
        assert r.status_code == 202, r.text
        sim = r.json()
        _run_two_workers(engine)
        done = c.get(f"/v1/simulations/{sim['id']}").json()
    assert done["status"] == "done", done["jobs"]
    for res in done["results"]:
        assert res["fit"]["verdict"] == "good"
        fuel = res["cases"]["fuel"]
        assert "fuel map" in fuel["fuel_model"] and fuel["map_uncertainty"].startswith("trip bootstrap"), fuel
        cases = res["cases"]["cases"]
        assert set(cases) == {"fixed", "adapted"}
        assert cases["adapted"]["source"] == "thesis Chapter 4 prior"  # these drivers have no assisted sessions
        d = cases["fixed"]["differences"]["decentralised"]["fuel_saving_pct"]
        assert d["weights"] is not None and d["fuel_map"] is not None and d["ci_low"] <= d["mean"] <= d["ci_high"]
        assert d["reading"] in ("saving", "cost", "no effect detectable at this data volume")
    gap = done["gap_to_best"]
    assert gap is not None and str(gap["best"]) in {str(v) for v in drivers.values()}
    by_driver = {g["driver"]: g for g in gap["gaps"]}
    assert by_driver[str(gap["best"])]["gap_l_per_100km"]["mean"] == 0.0
    rows = {(x["driver_id"], x["case"]): x for x in done["cases"]}

    inv = {v: k for k, v in drivers.items()}
    with capsys.disabled():
        _print_table(fits, rows, gap, inv)

    # the CLI against the same database: the service's own what-if, with the truck's fitted map
    did = drivers["economical"]
    capsys.readouterr()
    assert cli(["whatif", "--driver", str(did), "--scenario", "trips", "--framework", "decentralised", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "fuel map" in out["fuel_model"] and "trip bootstrap" in out["cases"]["fuel"]["map_uncertainty"]
    assert set(out["cases"]["cases"]) == {"fixed", "adapted"}
    assert cli(["drivermodel", "fit", "--driver", str(did), "--max-trips", "3"]) == 0
    line = capsys.readouterr().out
    assert "verdict good" in line, line


def _print_table(fits, rows, gap, inv) -> None:  # type: ignore[no-untyped-def]
    """The numbers behind the README's what-if table (scripts/whatif_table.py prints the same from a fresh fleet)."""
    print(f"\nseed {CFG.seed}: on-road q1s", {k: round(v["weights"]["q1s"]) for k, v in fits.items()})
    for (did, case), x in sorted(rows.items()):
        f = x["fuel_saving_pct"]
        print(
            f"{inv[did]:>10} {case:8} ({x['source']}): fuel saving {f['mean']:+.2f} % "
            f"[{f['ci_low']:+.2f}, {f['ci_high']:+.2f}] {f['reading']}"
        )
    for g in gap["gaps"]:
        gi = g["gap_l_per_100km"]
        print(
            f"gap of {inv[int(g['driver'])]} to the best ({inv[int(g['best'])]}): {gi['mean']:+.3f} L/100 km "
            f"[{gi['ci_low']:+.3f}, {gi['ci_high']:+.3f}] ({gi['reading']}); shares {json.dumps(g['shares_closed'])}"
        )
