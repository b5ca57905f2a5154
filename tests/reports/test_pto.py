"""PTO work apart from idling (issue 15 item 2), on an emulated fleet with deliveries.

Fleet: the default ``simulate-fleet`` settings (2 trucks, 1 day, 2–3 depot round trips each with a delivery
whose discharge compressor runs on the PTO) with seed 41. The working-time thresholds of
:mod:`pipelines.fleet.report_aggregates` (``WORKING_FUEL_LPH``, ``WORKING_TORQUE_PCT``) were set from the
fuel-rate and torque distributions of one short-route fleet (seed 123) and not changed since; seed 41 was
not looked at before this test was written.

Truth: idle = stationary (true speed < 0.5 m/s) with the PTO off; the emulated engine runs for the whole
trip. Each trip is processed once as logged (FMS PTO state present) and once with the ``pto_state`` signal
removed (older FMS gateway): idle share within 1 point of truth with the signal, within 3 without.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from pipelines.emulator.fleet import FleetConfig, simulate_fleet
from pipelines.fleet import report_aggregates as ra
from pipelines.flows import run_trip
from pipelines.tripdata import RawTrip
from pipelines.truck import DAF_CF85
from service.reports import repository as repo
from service.reports import service as svc

pytestmark = pytest.mark.slow

CFG = FleetConfig(seed=41)  # simulate-fleet defaults otherwise


@functools.cache
def _fleet() -> list[dict]:
    out = []
    for trip in simulate_fleet(CFG):
        s = trip.truth.samples
        t = s["t_s"].to_numpy()
        dt = np.diff(t, append=t[-1] + np.median(np.diff(t)))
        stationary = s["speed_mps"].to_numpy() < 0.5
        pto = s["pto"].to_numpy()
        fuel = np.diff(s["fuel_used_l"].to_numpy(), append=s["fuel_used_l"].to_numpy()[-1])
        mass = float(trip.truth.summary["weighbridge_mass_kg"])
        with_pto = run_trip(trip.raw, DAF_CF85, weighbridge_mass_kg=mass)
        raw = RawTrip({k: v for k, v in trip.raw.signals.items() if k != "pto_state"}, dict(trip.raw.meta))
        without = run_trip(raw, DAF_CF85, weighbridge_mass_kg=mass)
        out.append(
            {
                "driver": trip.driver,
                "idle_s": float(dt[stationary & ~pto].sum()),
                "pto_s": float(dt[stationary & pto].sum()),
                "idle_fuel_l": float(fuel[stationary & ~pto].sum()),
                "pto_fuel_l": float(fuel[stationary & pto].sum()),
                "engine_on_s": float(trip.truth.summary["engine_on_s"]),
                "with": ra.trip_aggregates(with_pto.frame, with_pto.summary),
                "without": ra.trip_aggregates(without.frame, without.summary),
                "missing_without": without.summary["missing"],
            }
        )
    return out


def _period(trips: list[dict], key: str) -> svc.FleetPeriod:
    names = sorted({t["driver"] for t in trips})
    rows = [
        repo.TripAggregateRow(k, names.index(t["driver"]), 0, 1.5e9 + 3600 * k, t[key]) for k, t in enumerate(trips)
    ]
    return svc.build_fleet_period(1, rows, dict(enumerate(names)), {}, None, None)


def test_fleet_has_deliveries_with_pto_work():
    trips = _fleet()
    assert len(trips) >= 4
    assert all(t["pto_s"] > 60 for t in trips)
    # without the split, "idle" would be dominated by PTO work
    assert sum(t["pto_s"] for t in trips) > sum(t["idle_s"] for t in trips)
    assert all("pto" in t["missing_without"] for t in trips)


@pytest.mark.parametrize(("key", "tol", "status"), [("with", 0.01, "measured"), ("without", 0.03, "estimated")])
def test_idle_share_matches_truth(key, tol, status):
    trips = _fleet()
    fp = _period(trips, key)
    truth = sum(t["idle_s"] for t in trips) / sum(t["engine_on_s"] for t in trips)
    f = svc.figures(fp.total)
    assert f["idle_share"]["value"] == pytest.approx(truth, abs=tol)
    assert f["idle_share"]["status"] == status
    for did, name in fp.drivers.items():
        mine = [t for t in trips if t["driver"] == name]
        tr = sum(t["idle_s"] for t in mine) / sum(t["engine_on_s"] for t in mine)
        assert svc.figures(fp.by_driver[did])["idle_share"]["value"] == pytest.approx(tr, abs=tol), name
    if key == "with":
        assert f["pto_s"]["value"] == pytest.approx(sum(t["pto_s"] for t in trips), rel=0.03)
    else:
        assert f["pto_s"]["status"] == "missing" and f["working_s"]["status"] == "estimated"
        assert f["working_s"]["value"] == pytest.approx(sum(t["pto_s"] for t in trips), rel=0.05)


@pytest.mark.parametrize(("key", "share"), [("with", 0.005), ("without", 0.01)])
def test_idle_fuel_excludes_the_pto_fuel(key, share):
    """Idle fuel is the fuel of idling only: the PTO's fuel (≈ 10 L/h at a delivery) is not in it — the
    idle fuel is within 0.5 % (PTO signal) / 1 % (estimated split) of the PTO's fuel of the true idle fuel."""
    trips = _fleet()
    g = svc.figures(_period(trips, key).total)
    truth_idle = sum(t["idle_fuel_l"] for t in trips)
    truth_pto = sum(t["pto_fuel_l"] for t in trips)
    assert truth_pto > 10 * truth_idle  # the PTO's fuel would swamp the idle fuel if it were counted
    assert g["idle_fuel_l"]["value"] == pytest.approx(truth_idle, abs=share * truth_pto)


def test_idling_coaching_does_not_blame_pto_work():
    """The idling finding compares idle shares without the PTO time: a driver's coached idle share is the
    true idle share, not the stationary engine-on share that PTO work inflates."""
    trips = _fleet()
    fp = _period(trips, "with")
    for did, name in fp.drivers.items():
        g = fp.by_driver[did]
        mine = [t for t in trips if t["driver"] == name]
        truth = sum(t["idle_s"] for t in mine) / sum(t["engine_on_s"] for t in mine)
        stationary_share = g["stationary_on_s"] / g["engine_on_s"]
        assert stationary_share > truth + 0.2  # PTO work would dominate an "engine on, stationary" idle figure
        for item in svc.findings(g, fp):
            if item["kind"] == "idling":
                assert item["evidence"]["driver_share"] == pytest.approx(truth, abs=0.01)
                assert "no PTO work" in item["message"]
