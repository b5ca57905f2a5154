"""From ingest to pipeline results: an emulated trip posted like a logger, processed by the worker."""

from __future__ import annotations

import pytest

from pipelines.emulator.fleet import FleetConfig, simulate_fleet
from pipelines.packets import packetize
from service.loggerclient import LoggerClient
from service.worker import Worker

CFG = FleetConfig(trucks=1, days=1, seed=3, trips_per_day=(1, 1), motorway_km=2, rural_km=1, urban_features=2, routes=1)


@pytest.fixture(scope="module")
def emulated_trip():
    return next(iter(simulate_fleet(CFG)))


def test_closed_trip_is_processed_by_worker_and_results_served(
    client, fleet, engine, env_settings, emulated_trip, tmp_path, capsys
):
    lc = LoggerClient("http://testserver", fleet.device_key, client=client)
    rep = lc.send_all(packetize(emulated_trip.raw, 10.0))
    assert rep.rejected == 0 and rep.gave_up == 0
    trips = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()
    assert len(trips) == 1 and trips[0]["status"] == "closed"
    trip_id = trips[0]["id"]
    pending = client.get(f"/v1/trips/{trip_id}/results", headers=fleet.h(fleet.manager)).json()
    assert pending["status"] == "pending" and pending["job_status"] == "queued"

    Worker(engine, poll_s=0.05).run(once=True)

    res = client.get(f"/v1/trips/{trip_id}/results", headers=fleet.h(fleet.manager)).json()
    assert res["status"] == "done", res
    truth = emulated_trip.truth.summary
    sm = res["summary"]
    # the emulated wheel-based odometer carries a per-trip tyre scale error (σ = 1 %): allow 3.5 σ
    assert sm["distance_m"] == pytest.approx(truth["distance_m"], rel=0.035)
    assert sm["fuel_used_l"] == pytest.approx(truth["fuel_used_l"], rel=0.02)
    assert set(res["steps"]) >= {"resample", "gears", "segmentation", "junctions"}
    assert res["segment_count"] > 0
    # no road map configured: the junction count is an estimate from the lateral dynamics, with its reason
    jc = res["junction_count"]
    assert jc["status"] == "estimated" and jc["value"] == len(res["junctions"]) and jc["reason"]
    # pipeline show prints both with how they were found
    from service.cli import main

    capsys.readouterr()
    assert main(["pipeline", "show", str(trip_id)]) == 0
    out = capsys.readouterr().out
    mass_line = next(line for line in out.splitlines() if line.strip().startswith("mass_kg:"))
    assert f"({res['mass']['status']}: {res['mass']['reason']})" in mass_line or "(assumed: nominal mass" in mass_line
    assert f"junction events: {len(res['junctions'])} (estimated: {jc['reason']})" in out
    shares = sum(v["share"] for v in res["state_a"].values())
    assert shares == pytest.approx(1.0, abs=1e-6)
    # the trip was archived and the archive reads back the stored samples
    from pipelines.archive import read_archive
    from service.db import session_scope
    from service.models import Trip

    with session_scope(engine) as s:
        uri = s.get(Trip, trip_id).archive_uri
    assert uri.startswith(str(tmp_path))
    back = read_archive(uri)
    assert back.n_samples == emulated_trip.raw.n_samples
    # rerunning replaces, not duplicates
    from service.results.service import process_trip

    process_trip(engine, trip_id)
    again = client.get(f"/v1/trips/{trip_id}/results", headers=fleet.h(fleet.manager)).json()
    assert again["summary"]["distance_m"] == sm["distance_m"]
    other = client.get(f"/v1/trips/{trip_id}/results", headers={"Authorization": "Bearer hwt_x_y"})
    assert other.status_code == 401


@pytest.mark.parametrize(
    ("summary", "steps", "n", "status", "value", "in_reason"),
    [
        ({"junction_method": "map", "junction_map": "monaco.osm.pbf"}, {}, 7, "measured", 7, "monaco.osm.pbf"),
        (
            {"junction_method": "lateral_dynamics", "missing": {"junctions": {"detail": "no road map given: …"}}},
            {},
            3,
            "estimated",
            3,
            "no road map given",
        ),
        (
            {"junction_method": None},
            {"junctions": "skipped: no lateral acceleration and no GPS position"},
            0,
            "missing",
            None,
            "no lateral acceleration",
        ),
    ],
)
def test_junction_count_says_how_the_events_were_found(summary, steps, n, status, value, in_reason):
    from service.results.service import junction_count

    f = junction_count(summary, steps, n)
    assert (f.status, f.value, f.unit) == (status, value, "events") and in_reason in (f.reason or "")


def test_departure_mass_says_where_it_came_from():
    from service.results.service import departure_mass

    segs = [
        {"mass_kg": 40100.0, "ci_kg": [39900.0, 40300.0], "method": "weighbridge"},
        {"mass_kg": 15000.0, "ci_kg": [14400.0, 15600.0], "method": "force_balance_posterior"},
    ]
    wb = departure_mass({"mass_kg": 40100.0, "mass_method": "weighbridge", "mass_segments": segs})
    assert wb.status == "measured" and "weighbridge" in wb.reason and "15.0 t after the payload change" in wb.reason
    fb = departure_mass(
        {
            "mass_kg": 39000.0,
            "mass_method": "force_balance_posterior",
            "mass_segments": [{"mass_kg": 39000.0, "ci_kg": [37000.0, 41000.0], "method": "force_balance_posterior"}],
        }
    )
    assert fb.status == "estimated" and fb.reason.startswith("force-balance estimate with the FMS")
    assert "95 % interval 37.0–41.0 t" in fb.reason
    nominal = departure_mass({"mass_kg": 40000.0, "mass_method": "nominal"})
    assert nominal.status == "assumed" and nominal.value == 40000.0
    assert departure_mass({}).status == "missing"


def test_a_stored_event_without_map_fields_publishes_nulls():
    from service.results.service import junction_event

    e = junction_event({"t_s": 1.0, "kind": "turn", "junction_id": "", "entry_arm": "", "n_arms": float("nan")})
    assert (e.junction_id, e.entry_arm, e.n_arms, e.kind) == (None, None, None, "turn")
    assert junction_event({"n_arms": 4.0, "junction_id": "osm-1"}).n_arms == 4
