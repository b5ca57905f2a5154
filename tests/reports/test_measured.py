"""Measured / missing / assumed / estimated on every report figure (issue 15 item 1).

An emulated trip (seed 23, not tuned on) is run through the trip pipeline twice: as logged (FMS + phone)
and as a GPS-only phone logger would record it (only the phone's signals). The reports of those trips must
show every figure that needs an FMS signal as ``missing`` with a reason — never 0 — and the nominal mass of
the GPS-only trip as ``assumed`` and out of the per-t·km figures unless asked.
"""

from __future__ import annotations

import csv
import functools
import io

import pytest

from pipelines.emulator.fleet import FleetConfig, simulate_fleet
from pipelines.fleet import report_aggregates as ra
from pipelines.flows import run_trip
from pipelines.tripdata import RawTrip
from pipelines.truck import DAF_CF85
from service.reports import repository as repo
from service.reports import service as svc
from service.reports.schemas import Figure, RankingPublic, ReportPublic
from service.tables import NOT_MEASURED, table, to_csv

PHONE_SIGNALS = ("latitude", "longitude", "altitude", "bearing", "gps_speed", "accel_long", "accel_lat", "accel_vert")
CFG = FleetConfig(trucks=1, days=1, seed=23, trips_per_day=(1, 1), motorway_km=2.5, rural_km=1.5, urban_features=2)


@functools.cache
def _aggregates() -> tuple[dict, dict, float]:
    trip = next(iter(simulate_fleet(CFG)))
    mass = float(trip.truth.summary["weighbridge_mass_kg"])
    full = run_trip(trip.raw, DAF_CF85, weighbridge_mass_kg=mass)
    # a phone logger: the phone's signals only, and no weighbridge ticket (so the mass is the nominal one)
    meta = {k: v for k, v in trip.raw.meta.items() if "mass" not in k}
    phone = RawTrip({k: v for k, v in trip.raw.signals.items() if k in PHONE_SIGNALS}, meta)
    gps = run_trip(phone, DAF_CF85)
    return (
        ra.trip_aggregates(full.frame, full.summary),
        ra.trip_aggregates(gps.frame, gps.summary),
        float(trip.truth.summary["fuel_used_l"]),
    )


def _fleet(by_driver: dict[int, list[dict]], include_assumed: bool = False) -> svc.FleetPeriod:
    rows = [
        repo.TripAggregateRow(k, d, d, 1.5e9 + 3600 * k, g)
        for k, (d, g) in enumerate((d, g) for d, gs in by_driver.items() for g in gs)
    ]
    return svc.build_fleet_period(1, rows, {d: f"D{d}" for d in by_driver}, {}, None, None, include_assumed)


def test_gps_only_trip_figures_are_missing_with_a_reason_never_zero():
    _full, gps, _ = _aggregates()
    assert gps["fuel_used_l"] is None and gps["state_b_s"] is None and gps["cruise_band_m"] is None
    f = svc.figures(ra.merge([svc.with_band_tonne_km(gps)]))
    for key in ("fuel_used_l", "l_per_100km", "co2_kg", "cruise_share_time", "high_pedal_high_speed_share"):
        assert f[key]["value"] is None and f[key]["status"] == "missing", key
        assert f[key]["reason"], key
    assert "fuel" in f["l_per_100km"]["reason"]
    assert "cruise" in f["cruise_share_time"]["reason"]
    for share in (f["state_b_share"], f["cruise_share_by_band"]):
        assert all(v["value"] is None and v["status"] == "missing" for v in share.values())
    assert f["pedal_pdf"] == [] and f["speed_pedal_pdf"] == [] and f["cruise_speed_pdf"] == []
    # what the phone does measure is measured
    assert f["distance_km"]["status"] == "measured" and f["distance_km"]["value"] > 0
    assert f["harsh_brake_per_100km"]["status"] == "measured"
    for k, v in f.items():
        if isinstance(v, dict) and "unit" in v:
            Figure.model_validate(v)
        elif isinstance(v, dict) and k not in ("mass",):
            for x in v.values():
                Figure.model_validate(x)


def test_nominal_mass_is_assumed_and_left_out_of_tonne_km_unless_asked():
    _full, gps, _ = _aggregates()
    assert gps["mass_assumed"] == 1.0
    fp = _fleet({1: [gps]})
    f = svc.figures(fp.by_driver[1])
    assert f["mass"]["n"] == 0 and f["mass"]["mean_kg"] is None and f["mass"]["status"] == "missing"
    assert f["tonne_km"]["status"] == "missing" and f["l_per_100tkm"]["status"] == "missing"
    fp2 = _fleet({1: [gps]}, include_assumed=True)
    f2 = svc.figures(fp2.by_driver[1])
    assert f2["mass"]["n"] == 1 and f2["mass"]["status"] == "assumed" and f2["mass"]["n_assumed"] == 1
    assert f2["tonne_km"]["status"] == "assumed" and f2["tonne_km"]["value"] > 0
    assert f2["mass"]["mean_kg"] == pytest.approx(DAF_CF85.mass_kg)


def test_mixed_driver_fuel_is_over_the_measured_distance_and_says_so():
    full, gps, truth_fuel = _aggregates()
    fp = _fleet({1: [full, gps]})
    f = svc.figures(fp.by_driver[1])
    own = svc.figures(ra.merge([svc.with_band_tonne_km(full)]))
    # the GPS-only trip's distance does not dilute L/100 km
    assert f["l_per_100km"]["value"] == pytest.approx(own["l_per_100km"]["value"], rel=1e-12)
    assert f["l_per_100km"]["status"] == "measured" and "1 of 2 trips" in f["l_per_100km"]["reason"]
    assert f["fuel_used_l"]["value"] == pytest.approx(truth_fuel, rel=0.02)
    assert f["cruise_share_time"]["value"] == pytest.approx(own["cruise_share_time"]["value"], rel=1e-9)
    assert f["distance_km"]["value"] > own["distance_km"]["value"]
    weeks = fp.weekly
    assert weeks and weeks[0]["l_per_100km"]["value"] == pytest.approx(own["l_per_100km"]["value"], rel=1e-12)


def test_gps_only_driver_gets_no_coaching_from_signals_it_does_not_have():
    full, gps, _ = _aggregates()
    fp = _fleet({1: [full], 2: [full], 3: [gps]})
    kinds = {x["kind"] for x in svc.findings(fp.by_driver[3], fp)}
    assert not kinds & {"cruise_control", "high_pedal"}


def test_report_ranking_and_csv_render_not_measured(tmp_path):
    full, gps, _ = _aggregates()
    fp = _fleet({1: [full], 3: [gps]})
    doc = svc.report_doc(fp, "driver", 3, "D3")
    ReportPublic.model_validate(doc)
    rank = RankingPublic.model_validate(svc.ranking_doc(fp))
    gps_row = next(r for r in rank.drivers if r.driver_id == 3)
    assert gps_row.l_per_100km.value is None and gps_row.l_per_100km.status == "missing"
    assert gps_row.adjusted_l_per_100km.status == "missing"
    assert rank.drivers[-1].driver_id == 3  # not measured ranks last, not first on "0 L/100 km"
    header, body = table(svc.report_rows(fp, "fleet", 1, "F"))
    rows = list(csv.DictReader(io.StringIO(to_csv(header, body))))
    assert [r["name"] for r in rows] == ["D1", "D3", "F"]
    d3 = rows[1]
    for col in ("l_per_100km [L/100 km]", "cruise_share_time [%]", "state_b_share.braking [%]", "fuel_used_l [L]"):
        assert d3[col] == NOT_MEASURED, col
    assert float(rows[0]["l_per_100km [L/100 km]"]) > 0
