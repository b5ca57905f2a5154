"""A GPS-only phone trip through the user's path (SQLite and PostgreSQL): ingest, worker, ``haulwise
pipeline show`` and the driver report — every figure the phone cannot measure reads "not measured", never 0
(issue 15 item 1). The trip is the emulated trip of tests/reports/test_measured.py (seed 23) with only the
phone's signals and no weighbridge ticket."""

from __future__ import annotations

import csv
import io

from pipelines.emulator.fleet import simulate_fleet
from pipelines.tripdata import RawTrip
from service.cli import main
from service.worker import Worker
from tests.reports.test_measured import CFG, PHONE_SIGNALS
from tests.service.factories import post_trips


def test_gps_only_trip_is_not_measured_in_pipeline_show_and_the_report(client, fleet, engine, env_settings, capsys):
    trip = next(iter(simulate_fleet(CFG)))
    meta = {k: v for k, v in trip.raw.meta.items() if "mass" not in k}
    # the phone's signals plus the logger's ignition events (they close the trip for the worker)
    keep = (*PHONE_SIGNALS, "ignition")
    phone = RawTrip({k: v for k, v in trip.raw.signals.items() if k in keep}, meta)
    post_trips(client, fleet.device_key, [phone])
    Worker(engine, poll_s=0.05).run(once=True)
    h = fleet.h(fleet.manager)
    tid = client.get("/v1/trips", headers=h).json()[0]["id"]
    capsys.readouterr()
    assert main(["pipeline", "show", str(tid)]) == 0
    out = capsys.readouterr().out
    assert "fuel_used_l: not measured" in out and "l_per_100km: not measured" in out
    group_b = next(line for line in out.splitlines() if line.strip().startswith("group B:"))
    assert "0.0%" not in group_b and "not measured" in group_b
    assert "(assumed: nominal mass" in out
    junctions = next(line for line in out.splitlines() if "junction events:" in line)
    assert "(estimated: no road map given" in junctions  # a phone-only trip, no map: a count from lateral dynamics

    rep = client.get(f"/v1/drivers/{fleet.driver_id}/report", headers=h).json()
    f = rep["figures"]
    for key in ("fuel_used_l", "l_per_100km", "cruise_share_time", "high_pedal_high_speed_share", "l_per_100tkm"):
        assert f[key]["value"] is None and f[key]["status"] == "missing" and f[key]["reason"], key
    assert f["mass"]["n"] == 0  # the nominal mass is not a measurement
    assert rep["weekly"][0]["l_per_100km"]["status"] == "missing"
    assert "cruise" in rep["score"]["left_out"] and "pedal_at_speed" in rep["score"]["left_out"]
    assert not {x["kind"] for x in rep["findings"]} & {"cruise_control", "high_pedal"}
    row = next(
        csv.DictReader(
            io.StringIO(client.get(f"/v1/drivers/{fleet.driver_id}/report", params={"format": "csv"}, headers=h).text)
        )
    )
    assert row["l_per_100km [L/100 km]"] == "not measured" and row["cruise_share_time [%]"] == "not measured"
    with_assumed = client.get(
        f"/v1/drivers/{fleet.driver_id}/report", params={"include_assumed_mass": "true"}, headers=h
    ).json()["figures"]
    assert with_assumed["mass"]["status"] == "assumed" and with_assumed["tonne_km"]["status"] == "assumed"
    # the CLI report renders the same figures in manager units
    capsys.readouterr()
    assert main(["report", "--fleet", str(fleet.fleet_id), "--driver", str(fleet.driver_id)]) == 0
    out = capsys.readouterr().out
    assert "fuel consumption: not measured" in out and "cruise control: not measured" in out
    assert "cruise: not measured" in out  # the score's sub-score left out, said so
    assert "mean gross mass: not measured" in out
    assert main(["report", "--fleet", str(fleet.fleet_id), "--ranking"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert "adjusted not measured" in line and "cruise not measured" in line
    assert main(["report", "--fleet", str(fleet.fleet_id), "--ranking", "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert rows[0]["l_per_100km [L/100 km]"] == "not measured"
