"""The driver score (issue 15 item 5): formulas, missing sub-scores left out, harsh braking as a coaching
item, and the acceptance — economical drivers score above aggressive ones on emulated fleets.

Seeds: the score's best/worst values (pipelines/fleet/driver_score.py) were written down before any fleet
was scored; the fleets checked are the reports month (seed 11, 4 trucks × 30 days, tests/reports/emulated.py),
the default simulate-fleet settings with seed 41 (tests/reports/test_pto.py) and seed 57 (4 trucks, 3 days,
short routes). None was used to choose a threshold.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from pipelines.emulator.fleet import FleetConfig, simulate_fleet
from pipelines.fleet import driver_score as ds
from pipelines.fleet import report_aggregates as ra
from pipelines.flows import run_trip
from pipelines.truck import DAF_CF85
from service.reports import repository as repo
from service.reports import service as svc
from tests.reports.test_service import fleet_of, synthetic_trip


def test_sub_score_is_linear_between_best_and_worst_and_clipped():
    assert ds.sub_score(0.05, 0.05, 0.25) == 100.0
    assert ds.sub_score(0.15, 0.05, 0.25) == pytest.approx(50.0)
    assert ds.sub_score(0.40, 0.05, 0.25) == 0.0
    assert ds.sub_score(0.3, 0.6, 0.0) == pytest.approx(50.0)  # higher is better (cruise)


def test_score_is_the_weighted_mean_of_measured_sub_scores_and_names_those_left_out():
    x = {
        "coasting_vs_braking": 0.75,  # 50
        "high_pedal_high_speed_share": 0.0,  # 100
        "cruise_share_non_urban": None,  # GPS-only: left out
        "idle_share": 0.15,  # 50
        "harsh_per_100km": 5.0,  # 50
        "overspeed_share": 0.0,  # 100
    }
    sc = ds.driver_score(x, {"cruise_share_non_urban": "no cruise control signal"})
    assert set(sc.sub_scores) == {"anticipation", "pedal_at_speed", "idling", "harsh_events", "overspeed"}
    assert sc.left_out == {"cruise": "no cruise control signal"}
    w = {s.name: s.weight for s in ds.SUB_SCORES}
    expected = (
        50 * w["anticipation"]
        + 100 * w["pedal_at_speed"]
        + 50 * w["idling"]
        + 50 * w["harsh_events"]
        + 100 * w["overspeed"]
    ) / (sum(w.values()) - w["cruise"])
    assert sc.score == pytest.approx(expected)
    assert ds.driver_score(dict.fromkeys(x)).score is None


def test_overspeed_share_from_the_speed_histogram():
    edges = ra.SPEED_EDGES_MPS
    v = np.concatenate([np.full(900, 20.5), np.full(100, 26.5)])  # 10 % of the time above 25 m/s (90 km/h)
    hist = np.histogram(v, edges)[0].tolist()
    assert ds.overspeed_share(hist, edges, 25.0) == pytest.approx(0.10)
    assert ds.overspeed_share(hist, edges, 26.0) == pytest.approx(0.10)  # the whole 26–27 bin is above 26
    assert ds.overspeed_share(hist, edges, 26.5) == pytest.approx(0.05)  # half of it, linearly
    assert ds.overspeed_share(None, edges, 25.0) is None


def test_harsh_braking_becomes_a_coaching_item():
    calm = synthetic_trip(mass_kg=40_000, band_km={"motorway": 100}, efficiency=1) | {"harsh_brake": 0}
    rough = synthetic_trip(mass_kg=40_000, band_km={"motorway": 100}, efficiency=1) | {"harsh_brake": 4}
    fp = fleet_of({0: [calm], 1: [calm], 2: [rough]})
    item = next(f for f in svc.findings(fp.by_driver[2], fp) if f["kind"] == "harsh_braking")
    assert item["evidence"]["driver_per_100km"] == pytest.approx(4.0)
    assert item["evidence"]["fleet_median_per_100km"] == pytest.approx(0.0)
    assert "4.0 harsh brakings per 100 km" in item["message"]
    assert not any(f["kind"] == "harsh_braking" for f in svc.findings(fp.by_driver[0], fp))


def _period(trips: list[tuple[str, dict]]) -> svc.FleetPeriod:
    names = sorted({d for d, _ in trips})
    rows = [repo.TripAggregateRow(k, names.index(d), 0, 1.5e9 + 3600 * k, g) for k, (d, g) in enumerate(trips)]
    return svc.build_fleet_period(1, rows, dict(enumerate(names)), {}, None, None)


def _scores(fp: svc.FleetPeriod) -> dict[str, float]:
    out = {}
    for did, name in fp.drivers.items():
        doc = svc.score_doc(fp.by_driver[did], None, 90.0, None)
        assert doc["score"]["status"] in ("measured", "estimated") and not doc["left_out"], doc
        out[name] = doc["score"]["value"]
    return out


@functools.cache
def _simulated(cfg: FleetConfig) -> tuple[list[tuple[str, dict]], dict[str, str], list[tuple[str, float, float]]]:
    trips, styles, harsh = [], {}, []
    for t in simulate_fleet(cfg):
        res = run_trip(t.raw, DAF_CF85, weighbridge_mass_kg=float(t.truth.summary["weighbridge_mass_kg"]))
        agg = ra.trip_aggregates(res.frame, res.summary)
        trips.append((t.driver, agg))
        styles[t.driver] = t.style
        s = t.truth.samples
        a = s["accel_mps2"].to_numpy()
        from scipy.ndimage import uniform_filter1d

        a1 = uniform_filter1d(a, 5, mode="nearest")  # the truth's acceleration over 0.25 s
        true_brakes = ra._events(a1 < ra.HARSH_BRAKE_MPS2, 10)
        true_accels = ra._events(a1 > ra.HARSH_ACCEL_MPS2, 10)
        harsh.append((t.driver, agg["harsh_brake"] + agg["harsh_accel"], float(true_brakes + true_accels)))
    return trips, styles, harsh


@pytest.mark.slow
@pytest.mark.parametrize(
    "cfg",
    [
        FleetConfig(seed=41),
        FleetConfig(trucks=4, days=3, seed=57, trips_per_day=(1, 1), motorway_km=2.5, rural_km=1.5, urban_features=2),
    ],
    ids=["default-seed41", "seed57"],
)
def test_economical_drivers_score_above_aggressive_ones(cfg):
    trips, styles, _ = _simulated(cfg)
    sc = _scores(_period(trips))
    eco = [v for k, v in sc.items() if styles[k] == "economical"]
    agg = [v for k, v in sc.items() if styles[k] == "aggressive"]
    assert eco and agg
    assert min(eco) > max(agg), sc


@pytest.mark.slow
@pytest.mark.isolated(group="reports-month")
def test_economical_drivers_score_above_aggressive_ones_over_the_month():
    from tests.reports.emulated import emulated_fleet

    trips = [(t.truth.driver, ra.trip_aggregates(t.result.frame, t.result.summary)) for t in emulated_fleet()]
    styles = {t.truth.driver: t.truth.style for t in emulated_fleet()}
    sc = _scores(_period(trips))
    eco = [v for k, v in sc.items() if styles[k] == "economical"]
    agg = [v for k, v in sc.items() if styles[k] == "aggressive"]
    assert len(eco) == len(agg) == 2
    assert min(eco) > max(agg), sc
