"""Report logic on synthetic aggregates generated from known parameters: analytical oracles for the
adjusted fuel figure, the coaching savings, mass statistics and the Welch test; merge properties."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.fleet import report_aggregates as ra
from service.reports import service as svc
from service.reports.repository import TripAggregateRow

BANDS = ("urban", "rural", "motorway")
#: the "true" fuel per tonne-km of average driving in each band [L/(t·km)]
K_TRUE = {"urban": 0.020, "rural": 0.012, "motorway": 0.009}


def synthetic_trip(
    *,
    mass_kg: float,
    band_km: dict[str, float],
    efficiency: float,
    cruise_share: float = 0.0,
    f_cruise_l_per_m: float = 0.0,
    f_manual_l_per_m: float = 0.0,
    idle_s: float = 0.0,
    idle_lph: float = 0.0,
    engine_on_s: float = 3600.0,
    hp_s: float = 0.0,
) -> dict:
    """Aggregates of a trip whose band fuel is ``efficiency × K_TRUE × tonne-km`` (and, when the cruise
    rates are given, whose rural/motorway fuel is split into cruise and manual at those rates)."""
    band_m = {b: 1000.0 * band_km.get(b, 0.0) for b in BANDS}
    fuel = {b: efficiency * K_TRUE[b] * mass_kg / 1000 * band_m[b] / 1000 for b in BANDS}
    cruise_m = {b: (cruise_share * band_m[b] if b != "urban" else 0.0) for b in BANDS}
    cruise_f = {b: 0.0 for b in BANDS}
    if f_manual_l_per_m > 0:
        for b in ("rural", "motorway"):
            cruise_f[b] = f_cruise_l_per_m * cruise_m[b]
            fuel[b] = cruise_f[b] + f_manual_l_per_m * (band_m[b] - cruise_m[b])
    idle_fuel = idle_lph * idle_s / 3600
    dist = sum(band_m.values())
    moving_s = engine_on_s - idle_s
    return {
        "n_samples": 1000,
        "distance_m": dist,
        "fuel_used_l": sum(fuel.values()) + idle_fuel,
        "mass_kg": mass_kg,
        "tonne_km": mass_kg / 1000 * dist / 1000,
        "band_m": band_m,
        "band_fuel_l": fuel,
        "cruise_band_m": cruise_m,
        "cruise_band_fuel_l": cruise_f,
        "idle_s": idle_s,
        "idle_fuel_l": idle_fuel,
        "engine_on_s": engine_on_s,
        "moving_s": moving_s,
        "duration_s": engine_on_s,
        "high_pedal_high_speed_s": hp_s,
        "high_pedal_high_speed_m": 25.0 * hp_s,
        "high_pedal_high_speed_fuel_l": 0.0,
        "state_a_s": {"stationary": idle_s, "constant": moving_s, "accelerating": 0.0, "decelerating": 0.0},
        "state_b_s": {"cruise": 0.0, "accelerator": moving_s, "braking": 0.0, "coasting": 0.0},
    }


def fleet_of(trips_by_driver: dict[int, list[dict]]) -> svc.FleetPeriod:
    rows = [
        TripAggregateRow(i * 100 + k, d, d, 1.47e9 + 86400 * k, g)
        for i, (d, gs) in enumerate(trips_by_driver.items())
        for k, g in enumerate(gs)
    ]
    return svc.build_fleet_period(1, rows, {d: f"D{d}" for d in trips_by_driver}, {}, None, None)


mix = st.fixed_dictionaries({b: st.floats(0.0, 200.0) for b in BANDS}).filter(lambda d: sum(d.values()) > 1.0)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(30_000, 44_000), mix), min_size=2, max_size=6))
def test_equal_efficiency_gives_equal_adjusted_fuel_whatever_the_mass_and_route(work):
    """With every driver driving like the fleet average, the adjusted figure is the fleet's L/100 km for all
    of them, however different their loads and route mixes (the raw L/100 km differ)."""
    fp = fleet_of({d: [synthetic_trip(mass_kg=m, band_km=bk, efficiency=1.0)] for d, (m, bk) in enumerate(work)})
    k = fp.band_k
    used = [b for b in BANDS if fp.total["band_tkm"][b] > 1.0]
    pooled = svc.band_fuel_per_tkm(fp.total)
    assert [pooled[b] for b in used] == pytest.approx([K_TRUE[b] for b in used], rel=1e-9)
    if len(work) >= 3 and np.linalg.matrix_rank(np.array([[bk[b] for b in BANDS] for _, bk in work])) == 3:
        assert [k[b] for b in used] == pytest.approx([K_TRUE[b] for b in used], rel=1e-6)
    fleet_l100 = fp.total["fuel_used_l"] / (fp.total["distance_m"] / 1e5)
    for g in fp.by_driver.values():
        assert svc.adjusted_l_per_100km(g, fp.total, k) == pytest.approx(fleet_l100, rel=1e-9)


def test_adjusted_ranking_sees_through_heavier_urban_work():
    """Driver 0 is 10 % more efficient but mostly hauls 44 t in town; driver 1 mostly hauls 32 t on the
    motorway. Raw L/100 km ranks driver 0 last; the adjusted figure ranks it first, by exactly the ratio of
    the efficiencies (the joint fit sees through the band mix because the drivers' trips overlap)."""
    town = {"urban": 60, "rural": 20}
    road = {"rural": 20, "motorway": 60}
    fp = fleet_of(
        {
            0: [synthetic_trip(mass_kg=44_000, band_km=town, efficiency=0.9)] * 3
            + [synthetic_trip(mass_kg=40_000, band_km=road, efficiency=0.9)],
            1: [synthetic_trip(mass_kg=32_000, band_km=road, efficiency=1.0)] * 3
            + [synthetic_trip(mass_kg=38_000, band_km=town, efficiency=1.0)],
        }
    )
    f0, f1 = (svc.figures(fp.by_driver[d]) for d in (0, 1))
    assert f0["l_per_100km"]["value"] > f1["l_per_100km"]["value"]
    k = fp.band_k
    a0, a1 = (svc.adjusted_l_per_100km(fp.by_driver[d], fp.total, k) for d in (0, 1))
    assert a0 / a1 == pytest.approx(0.9, rel=1e-6)
    # pooling the bands instead (no joint fit) lets the only heavy-urban driver set the urban reference
    pooled = svc.band_fuel_per_tkm(fp.total)
    p0, p1 = (svc.adjusted_l_per_100km(fp.by_driver[d], fp.total, pooled) for d in (0, 1))
    assert abs(p0 / p1 - 0.9) > abs(a0 / a1 - 0.9)


def test_cruise_finding_saving_is_the_fleets_cruise_vs_manual_fuel_difference():
    fc, fm = 0.00028, 0.00036  # fleet fuel per metre with and without cruise [L/m]
    good = [
        synthetic_trip(
            mass_kg=40_000,
            band_km={"urban": 10, "rural": 30, "motorway": 60},
            efficiency=1,
            cruise_share=0.6,
            f_cruise_l_per_m=fc,
            f_manual_l_per_m=fm,
        )
        for _ in range(2)
    ]
    bad = synthetic_trip(
        mass_kg=40_000,
        band_km={"urban": 10, "rural": 30, "motorway": 60},
        efficiency=1,
        cruise_share=0.0,
        f_cruise_l_per_m=fc,
        f_manual_l_per_m=fm,
    )
    fp = fleet_of({0: good[:1], 1: good[1:], 2: [bad]})
    items = {f["kind"]: f for f in svc.findings(fp.by_driver[2], fp)}
    c = items["cruise_control"]
    assert c["evidence"]["driver_share"] == 0.0
    assert c["evidence"]["fleet_median_share"] == pytest.approx(0.6)
    # moving 60 % of 90 km to cruise saves (fm − fc) per metre; per 1,000 km of the driver's 100 km
    expected = (fm - fc) * 0.6 * 90_000 * (1000 / 100)
    assert c["saving_l_per_1000km"] == pytest.approx(expected, rel=1e-9)
    assert "0 %" in c["message"] and "60 %" in c["message"]
    assert svc.findings(fp.by_driver[0], fp) == []


def test_idle_finding_uses_the_fleets_idle_rate():
    rate = 2.5  # L/h
    trips = {
        d: [synthetic_trip(mass_kg=40_000, band_km={"motorway": 100}, efficiency=1, idle_s=s, idle_lph=rate)]
        for d, s in enumerate((300.0, 360.0, 1800.0))
    }
    fp = fleet_of(trips)
    idle = next(f for f in svc.findings(fp.by_driver[2], fp) if f["kind"] == "idling")
    median_share = 360.0 / 3600
    excess_s = (1800.0 / 3600 - median_share) * 3600
    assert idle["saving_l_per_1000km"] == pytest.approx(rate * excess_s / 3600 * 10, rel=1e-9)
    assert idle["evidence"]["fleet_idle_rate_lph"] == pytest.approx(rate)


def test_high_pedal_finding_only_when_above_the_fleet():
    trips = {
        d: [synthetic_trip(mass_kg=40_000, band_km={"motorway": 100}, efficiency=1, hp_s=s)]
        for d, s in enumerate((0.0, 0.0, 300.0))
    }
    fp = fleet_of(trips)
    kinds = {f["kind"] for f in svc.findings(fp.by_driver[2], fp)}
    assert "high_pedal" in kinds
    assert not any(f["kind"] == "high_pedal" for f in svc.findings(fp.by_driver[0], fp))


def test_mass_statistics_table_2_8():
    rng = np.random.default_rng(5)
    m = np.concatenate([np.full(10, 41_200.0), rng.uniform(33_000, 38_000, 6)])
    s = svc.mass_statistics(m.tolist())
    assert s["mode_kg"] == 41_250.0  # centre of the 41.0–41.5 t bin holding 10 of 16 trips
    assert s["mean_kg"] == pytest.approx(m.mean())
    assert s["median_kg"] == pytest.approx(np.median(m))
    assert s["std_kg"] == pytest.approx(m.std(ddof=1))
    assert np.dot(s["pdf"], np.diff(s["edges_kg"])) == pytest.approx(1.0)
    assert svc.mass_statistics([])["n"] == 0


def test_welch_t_test_hand_formula():
    a, b = np.array([40.1, 41.3, 39.8, 42.0, 40.7]), np.array([41.9, 42.4, 41.1, 43.0])
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    w = svc.welch_t_test(a, b)
    assert w["t"] == pytest.approx(t, rel=1e-12)
    assert w["df"] == pytest.approx(df, rel=1e-12)
    assert svc.welch_t_test([1.0], b)["t"] is None


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.tuples(st.floats(30_000, 44_000), mix, st.floats(0.0, 3000.0)), min_size=1, max_size=8),
    st.randoms(use_true_random=False),
)
def test_report_figures_do_not_depend_on_trip_order(work, rnd):
    trips = [synthetic_trip(mass_kg=m, band_km=bk, efficiency=1.0, idle_s=i, idle_lph=2.0) for m, bk, i in work]
    shuffled = trips[:]
    rnd.shuffle(shuffled)
    f1, f2 = (
        svc.figures(ra.merge(map(svc.with_band_tonne_km, trips))),
        svc.figures(ra.merge(map(svc.with_band_tonne_km, shuffled))),
    )
    for key in ("distance_km", "fuel_used_l", "l_per_100km", "l_per_100tkm", "idle_share"):
        assert f1[key]["value"] == pytest.approx(f2[key]["value"], rel=1e-9)
    assert sum(x["value"] for x in f1["state_a_share"].values()) == pytest.approx(1.0)
    assert f1["mass"]["n"] == len(trips)


def test_wide_csv_export_carries_the_json_figures():
    """The report CSV is a wide table (one row per driver) whose cells are the JSON figures' values
    (shares in percent)."""
    from service.tables import table, to_csv

    fp = fleet_of({0: [synthetic_trip(mass_kg=40_000, band_km={"urban": 5, "motorway": 50}, efficiency=1)]})
    rows = svc.report_rows(fp, "driver", 0, "D0")
    header, body = table(rows)
    doc = dict(zip(header, body[0], strict=True))
    fig = svc.figures(fp.by_driver[0])
    assert doc["fuel_used_l [L]"] == pytest.approx(fig["fuel_used_l"]["value"])
    assert doc["state_a_share.stationary [%]"] == pytest.approx(100 * fig["state_a_share"]["stationary"]["value"])
    assert doc["mean_mass_kg [kg]"] == 40_000.0
    assert doc["name"] == "D0" and len(body) == 1
    parsed = list(csv.DictReader(io.StringIO(to_csv(header, body))))
    assert float(parsed[0]["fuel_used_l [L]"]) == pytest.approx(fig["fuel_used_l"]["value"])
