"""Issue 7 acceptance: an emulated fleet (two styles, four trucks) through the trip pipeline; every report
figure against a recomputation from the emulator's ground truth.

Tolerances: state shares and driving time as a share of engine-on time ±2 percentage points (pipeline
states come from Douglas-Peucker segments of the filtered measured speed, truth from the true speed —
thesis §2.3.1), fuel and distance ±2 % (FMS
high-resolution counters vs the true integral), cruise and high-pedal shares ±2 points (measured vs
true pedal and speed), masses exact (the trip mass is the weighbridge mass).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from tests.reports.emulated import emulated_fleet, load_fleet

pytestmark = [pytest.mark.slow, pytest.mark.isolated(group="reports-month")]  # with test_endpoints


@pytest.fixture(scope="module")
def trips():
    return emulated_fleet()


@pytest.fixture
def loaded(engine, trips):
    return load_fleet(engine, trips)


def _truth_by_driver(trips):
    out: dict[str, list] = {}
    for t in trips:
        out.setdefault(t.truth.driver, []).append(t.truth)
    return out


def test_driver_reports_match_ground_truth(client, loaded, trips):
    h = {"Authorization": f"Bearer {loaded.manager}"}
    for name, tfs in _truth_by_driver(trips).items():
        rep = client.get(f"/v1/drivers/{loaded.driver_ids[name]}/report", headers=h)
        assert rep.status_code == 200, rep.text
        doc = rep.json()
        f = {k: (v["value"] if isinstance(v, dict) and "unit" in v else v) for k, v in doc["figures"].items()}
        for k in ("state_a_share", "state_b_share"):
            f[k] = {s: v["value"] for s, v in doc["figures"][k].items()}
        assert doc["has_data"] and f["n_trips"] == len(tfs)
        dist = sum(t.distance_m for t in tfs)
        fuel = sum(t.fuel_used_l for t in tfs)
        assert f["distance_km"] * 1000 == pytest.approx(dist, rel=0.02)
        assert f["fuel_used_l"] == pytest.approx(fuel, rel=0.02)
        assert f["l_per_100km"] == pytest.approx(fuel / (dist / 1e5), rel=0.02)
        tkm = sum(t.mass_kg / 1000 * t.distance_m / 1000 for t in tfs)
        assert f["l_per_100tkm"] == pytest.approx(fuel / (tkm / 100), rel=0.02)
        assert f["co2_kg"] == pytest.approx(2.67 * fuel, rel=0.02)
        engine_on = sum(t.engine_on_s for t in tfs)
        moving = sum(t.moving_s for t in tfs)
        assert f["engine_on_s"] == pytest.approx(engine_on, rel=0.02)
        # driving time as a share of engine-on time, ±2 points like the states (the moving/stationary split
        # of the filtered measured speed differs from the truth's while creeping around 0.5 m/s)
        assert f["driving_time_s"] / f["engine_on_s"] == pytest.approx(moving / engine_on, abs=0.02)
        for k in ("accelerating", "constant", "decelerating", "stationary"):
            truth = sum(t.state_a_s[k] for t in tfs) / engine_on
            assert f["state_a_share"][k] == pytest.approx(truth, abs=0.02), (name, k)
        for k in ("braking", "cruise", "accelerator", "coasting"):
            truth = sum(t.state_b_s[k] for t in tfs) / moving
            assert f["state_b_share"][k] == pytest.approx(truth, abs=0.02), (name, k)
        # idling: stationary with the engine on, the delivery's PTO time excluded (FMS PTO state logged)
        idle_truth = sum(t.idle_s for t in tfs) / engine_on
        assert f["idle_share"] == pytest.approx(idle_truth, abs=0.01)
        assert doc["figures"]["idle_share"]["status"] == "measured"
        assert f["high_pedal_high_speed_share"] == pytest.approx(
            sum(t.high_pedal_high_speed_s for t in tfs) / moving, abs=0.02
        )
        cruise_fast = sum(t.cruise_rural_motorway_m for t in tfs) / sum(t.rural_motorway_m for t in tfs)
        got = [e for e in doc["findings"] if e["kind"] == "cruise_control"]
        if got:
            assert got[0]["evidence"]["driver_share"] == pytest.approx(cruise_fast, abs=0.02)
        # Table 2-8 from the trip masses
        m = np.array([t.mass_kg for t in tfs])
        assert f["mass"]["n"] == m.size
        assert f["mass"]["mean_kg"] == pytest.approx(m.mean(), rel=1e-9)
        assert f["mass"]["median_kg"] == pytest.approx(np.median(m), rel=1e-9)
        assert f["mass"]["std_kg"] == pytest.approx(m.std(ddof=1), rel=1e-9)
        # the PDFs integrate to one; the cruise-vs-speed area is the cruise share of moving time
        e = doc["edges"]
        for key, edges in (("speed_pdf", "speed_mps"), ("accel_pdf", "accel_mps2"), ("pedal_pdf", "pedal_pct")):
            assert np.dot(f[key], np.diff(e[edges])) == pytest.approx(1.0, abs=1e-9)
        assert np.dot(f["cruise_speed_pdf"], np.diff(e["speed_mps"])) == pytest.approx(
            sum(t.state_b_s["cruise"] for t in tfs) / moving, abs=0.02
        )
        # mean speed from the speed PDF vs the true mean moving speed (bin width 1 m/s → ±0.5 m/s)
        centres = np.asarray(e["speed_mps"][:-1]) + 0.5
        assert np.dot(f["speed_pdf"], centres) == pytest.approx(dist / moving, abs=0.5)


def test_ranking_and_findings(client, loaded, trips):
    h = {"Authorization": f"Bearer {loaded.manager}"}
    rank = client.get(f"/v1/fleets/{loaded.fleet_id}/ranking", headers=h).json()
    order = [loaded.styles[r["name"]] for r in rank["drivers"]]
    assert order == ["economical", "economical", "aggressive", "aggressive"], rank["drivers"]
    assert rank["comparability"]["mass_spread_kg"] is not None
    # the adjusted figure recovers the fleet's fuel: distance-weighted mean of expected-scaled figures
    for r in rank["drivers"]:
        doc = client.get(f"/v1/drivers/{r['driver_id']}/report", headers=h).json()
        kinds = {f["kind"] for f in doc["findings"]}
        if loaded.styles[r["name"]] == "aggressive":
            assert {"cruise_control", "high_pedal"} <= kinds, doc["findings"]
            # fuel items carry a saving; harsh braking is a safety item without one
            assert all(
                f["saving_l_per_1000km"] > 0 for f in doc["findings"] if f["kind"] not in ("idling", "harsh_braking")
            )
        else:
            assert "high_pedal" not in kinds and "cruise_control" not in kinds
        assert doc["adjusted_l_per_100km"]["value"] == pytest.approx(r["adjusted_l_per_100km"]["value"])


def test_welch_t_test_between_two_drivers(client, loaded, trips):
    h = {"Authorization": f"Bearer {loaded.manager}"}
    by = _truth_by_driver(trips)
    a, b = list(by)[:2]
    doc = client.get(
        f"/v1/drivers/{loaded.driver_ids[a]}/report", params={"compare_to": loaded.driver_ids[b]}, headers=h
    ).json()
    w = doc["comparison"]["mass_welch_t_test"]
    ref = stats.ttest_ind([t.mass_kg for t in by[a]], [t.mass_kg for t in by[b]], equal_var=False)
    assert w["t"] == pytest.approx(ref.statistic, rel=1e-9)
    assert w["p_value"] == pytest.approx(ref.pvalue, rel=1e-9)


def test_fleet_and_truck_reports_add_up(client, loaded, trips):
    h = {"Authorization": f"Bearer {loaded.manager}"}
    fleet = client.get(f"/v1/fleets/{loaded.fleet_id}/report", headers=h).json()
    fuel = fleet["figures"]["fuel_used_l"]["value"]
    assert fuel == pytest.approx(sum(t.truth.fuel_used_l for t in trips), rel=0.02)
    trucks = [client.get(f"/v1/trucks/{tid}/report", headers=h).json() for tid in loaded.truck_ids.values()]
    assert sum(t["figures"]["fuel_used_l"]["value"] for t in trucks) == pytest.approx(fuel)
    assert sum(w["n_trips"] for w in fleet["weekly"]) == len(trips)
