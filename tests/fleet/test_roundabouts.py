"""Tests for pipelines.fleet.roundabouts: cross-correlation oracles, most-typical pass, engine contours, Table 2-7."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from pipelines.fleet.geofences import Geofence
from pipelines.fleet.roundabouts import (
    TABLE_COLUMNS,
    RoundaboutInputError,
    compare_route,
    extract_passes,
    max_traction_force_n,
    most_frequent_route,
    most_typical_pass,
    peak_xcorr_matrix,
    ratio_interval_pct,
    roundabout_table,
    state_runs,
    t_interval,
    table_2_7,
)
from pipelines.truck import DAF_CF85
from tests.fleet.geofence_synth import osm_geofences

RATE = 20.0


# --------------------------------------------------------------------------- cross-correlation


@settings(max_examples=40, deadline=None)
@given(n=st.integers(50, 400), shift=st.integers(0, 40), seed=st.integers(0, 2**31))
def test_property_shifted_copy_has_peak_coefficient_one(n, shift, seed):
    """A zero-mean signal and its delayed copy (zero margins: the shift is exact, the means stay 0) correlate
    perfectly at the lag."""
    rng = np.random.default_rng(seed)
    core = rng.normal(0, 1, n)
    core -= core.mean()
    x = np.r_[core, np.zeros(shift)]
    y = np.r_[np.zeros(shift), core]
    M = peak_xcorr_matrix([x, y])
    assert M[0, 1] == pytest.approx(1.0, abs=1e-9)


@settings(max_examples=30, deadline=None)
@given(k=st.integers(2, 6), seed=st.integers(0, 2**31))
def test_property_matrix_is_symmetric_bounded_with_unit_diagonal(k, seed):
    rng = np.random.default_rng(seed)
    sigs = [rng.normal(0, 1, int(rng.integers(5, 200))) for _ in range(k)]
    M = peak_xcorr_matrix(sigs)
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    np.testing.assert_allclose(np.diag(M), 1.0)
    assert np.all(M <= 1.0) and np.all(M >= -1.0)
    # oracle: the brute-force maximum over lags of the normalised correlation
    a, b = sigs[0] - sigs[0].mean(), sigs[1] - sigs[1].mean()
    brute = np.correlate(a, b, mode="full").max() / (np.linalg.norm(a) * np.linalg.norm(b))
    assert M[0, 1] == pytest.approx(brute, abs=1e-9)


def test_constant_signal_has_no_shape():
    M = peak_xcorr_matrix([np.ones(50), np.arange(50.0)])
    assert M[0, 1] == 0.0 and M[0, 0] == 0.0 and M[1, 1] == 1.0


# --------------------------------------------------------------------------- synthetic passes


def _template_speed(t: np.ndarray, stop_at_s: float) -> np.ndarray:
    """Approach at 12 m/s, brake to a stop at ``stop_at_s`` for 8 s, accelerate away (a smooth profile)."""
    v = 12.0 - 12.0 * np.clip((t - (stop_at_s - 8.0)) / 8.0, 0, 1)
    v = np.where(t > stop_at_s + 8.0, np.clip(0.8 * (t - stop_at_s - 8.0), 0, 14.0), v)
    return v


def _pass_frame(v: np.ndarray, cruise_share: float, fuel_l: float, rng: np.random.Generator) -> pd.DataFrame:
    """A 20 Hz frame segment with the given speed, cruise on the last ``cruise_share`` of distance, total fuel."""
    n = v.size
    t = np.arange(n) / RATE
    d = np.cumsum(v) / RATE
    cruise = d > (1.0 - cruise_share) * d[-1] if cruise_share > 0 else np.zeros(n, dtype=bool)
    fuel = fuel_l * np.linspace(0, 1, n) ** 1.5
    a = np.gradient(v, 1.0 / RATE)
    state_a = np.select([v < 0.5, a > 0.2, a < -0.2], ["stationary", "accelerating", "decelerating"], "constant")
    state_b = np.where(v < 0.5, "", np.where(cruise, "cruise", "accelerator"))
    return pd.DataFrame(
        {
            "t_s": t,
            "distance_m": d,
            "speed_mps": v,
            "state_a": state_a,
            "state_b": state_b,
            "cruise": cruise,
            "fuel_used_l": fuel,
            "traction_force_n": rng.normal(2e4, 1e3, n),
            "gear": np.clip((v / 2).astype(int), 0, 12),
            "lat_deg": 0.0,
            "lon_deg": 0.0,
        }
    )


def _fleet(
    rng: np.random.Generator,
    *,
    n_per_driver: int = 12,
    fuel_a: float = 1.0,
    fuel_b: float = 0.93,
    cruise_b: float = 0.4,
    geofence_id: str = "g1",
    stop_jitter_s: float = 3.0,
):
    """Passes of two drivers on one route; the truth is the fuel ratio, B's cruise share and the cleanest pass."""
    frames, rows = {}, []
    clean = {}
    for driver, f0, cs in (("d1", fuel_a, 0.0), ("d2", fuel_b, cruise_b)):
        noise = rng.permutation(np.geomspace(0.05, 3.0, n_per_driver))  # per-pass speed noise [m/s]
        clean[driver] = int(np.argmin(noise))
        for k in range(n_per_driver):
            t = np.arange(0, 60.0, 1 / RATE)
            stop = 25.0 + rng.uniform(-stop_jitter_s, stop_jitter_s)
            v = np.clip(_template_speed(t, stop) + rng.normal(0, noise[k], t.size), 0, None)
            fuel = f0 * (1 + rng.normal(0, 0.03))
            f = _pass_frame(v, cs, fuel, rng)
            pre = f.iloc[:40].assign(t_s=lambda x: x.t_s - 2.0)  # 2 s before the border, dropped by i_entry
            trip = f"{driver}-{k}"
            frames[trip] = pd.concat([pre, f], ignore_index=True)
            rows.append(
                {
                    "geofence_id": geofence_id,
                    "entry_gate": "A",
                    "exit_gate": "B",
                    "i_entry": 40,
                    "i_exit": 40 + len(f) - 1,
                    "complete": True,
                    "trip_id": trip,
                    "driver": driver,
                }
            )
    # some passes on another route, and incomplete ones, which must be ignored
    rows.append({**rows[0], "exit_gate": "C"})
    rows.append({**rows[1], "complete": False})
    return pd.DataFrame(rows), frames, clean


def test_most_typical_pass_is_the_least_noisy_copy():
    """Copies of one profile with different noise: the expected peak coefficient with the others falls with a
    pass's own noise, so the least noisy copy is the most typical."""
    rng = np.random.default_rng(1)
    cr, frames, clean = _fleet(rng, stop_jitter_s=0.0)
    passes = [p for p in extract_passes(cr[cr.exit_gate == "B"], frames) if p.driver == "d1"]
    k, scores = most_typical_pass(passes)
    assert passes[k].trip_id == f"d1-{clean['d1']}"
    assert scores.shape == (len(passes),) and np.all(scores <= len(passes) - 1)


def test_extract_passes_cuts_the_crossing_and_rebases():
    rng = np.random.default_rng(2)
    cr, frames, _ = _fleet(rng, n_per_driver=3)
    ps = extract_passes(cr, frames)
    assert len(ps) == len(cr) - 1  # the incomplete one is skipped
    p = ps[0]
    f = frames[p.trip_id]
    assert p.t_s[0] == 0.0 and p.distance_m[0] == 0.0 and p.fuel_l[0] == 0.0
    assert p.fuel_used_l == pytest.approx(f.fuel_used_l.iloc[-1] - f.fuel_used_l.iloc[40])
    assert p.time_s == pytest.approx((len(f) - 41) / RATE)


def test_compare_route_recovers_known_fuel_ratio_and_cruise_share():
    rng = np.random.default_rng(3)
    cr, frames, _ = _fleet(rng, n_per_driver=15, fuel_a=1.0, fuel_b=0.93, cruise_b=0.4)
    passes = extract_passes(cr[cr.exit_gate == "B"], frames)
    c = compare_route(passes, reference_driver="d1")
    d1, d2 = c.driver("d1"), c.driver("d2")
    assert d1.n_passes == d2.n_passes == 15
    assert d1.cruise_pct_mean == 0.0
    assert d2.cruise_pct_mean == pytest.approx(40.0, abs=1.0)  # the last 40 % of distance, sampled at 20 Hz
    lo, hi = c.fuel_mean_diff_ci_pct["d2"]
    assert lo < -7.0 < hi  # the true difference is inside the interval
    assert c.fuel_mean_diff_pct["d2"] == pytest.approx(-7.0, abs=3.0)
    assert c.fuel_diff_pct["d1"] == 0.0
    assert d1.fuel_ci_l[0] < 1.0 < d1.fuel_ci_l[1]


def test_roundabout_table_and_table_2_7_layout():
    rng = np.random.default_rng(4)
    g = osm_geofences("liechtenstein")[0]
    cr, frames, _ = _fleet(rng, n_per_driver=6, geofence_id=g.geofence_id)
    other = Geofence("empty", "no crossings", g.border, g.gates)
    long = roundabout_table(cr, frames, [g, other], drivers=["d1", "d2"], reference_driver="d1")
    assert list(long.columns) == list(TABLE_COLUMNS)
    assert list(long.driver) == ["d1", "d2"] and set(long.geofence_id) == {g.geofence_id}
    assert (long.entry_gate == "A").all() and (long.exit_gate == "B").all()  # the most frequent route
    assert long.route_passes.iloc[0] == 12 and (long.n_passes == 6).all()
    assert long.lat_deg.iloc[0] == pytest.approx(g.centre_lat_deg)
    w = table_2_7(long, ["d1", "d2"])
    row = w.iloc[0]
    assert row["fuel_diff_pct"] == pytest.approx(100 * (row["d2 fuel_l"] - row["d1 fuel_l"]) / row["d1 fuel_l"])
    assert long.fuel_diff_typical_pct.iloc[1] == pytest.approx(row["fuel_diff_pct"])
    with pytest.raises(RoundaboutInputError, match="exactly two drivers"):
        table_2_7(long, ["d1"])


def test_most_frequent_route_and_errors():
    cr = pd.DataFrame(
        {
            "geofence_id": ["g"] * 5,
            "entry_gate": ["A", "A", "B", "B", "B"],
            "exit_gate": ["C", "C", "C", "D", "E"],
            "complete": True,
        }
    )
    assert most_frequent_route(cr, "g") == ("A", "C")
    with pytest.raises(RoundaboutInputError, match="no complete crossings"):
        most_frequent_route(cr, "nowhere")
    with pytest.raises(RoundaboutInputError, match="lack column"):
        extract_passes(cr, {})
    with pytest.raises(RoundaboutInputError, match="at least one pass"):
        most_typical_pass([])
    with pytest.raises(RoundaboutInputError, match="needs passes"):
        compare_route([])


# --------------------------------------------------------------------------- engine contours (Fig 2-28)


def test_max_traction_contour_oracle_torque_and_power_regimes():
    truck = DAF_CF85
    g = 12
    ratio = truck.gear_ratios[g - 1] * truck.final_drive
    # torque regime: ω = 130 rad/s (inside 104–151): F = η T_max G / r
    v_t = 130.0 * truck.wheel_radius_m / ratio
    f_t = max_traction_force_n(v_t, g, truck)
    assert f_t == pytest.approx(truck.drivetrain_efficiency * truck.max_torque_nm * ratio / truck.wheel_radius_m)
    # power regime: ω = 170 rad/s: F v = η P_max
    v_p = 170.0 * truck.wheel_radius_m / ratio
    assert max_traction_force_n(v_p, g, truck) * v_p == pytest.approx(truck.drivetrain_efficiency * truck.max_power_w)
    # above the governed speed the gear is unusable
    assert np.isnan(max_traction_force_n(300.0 * truck.wheel_radius_m / ratio, g, truck))
    with pytest.raises(RoundaboutInputError, match="gear must be in 1"):
        max_traction_force_n(10.0, 13, truck)


@settings(max_examples=50, deadline=None)
@given(v=st.floats(0.5, 40.0), gear=st.integers(1, 12))
def test_property_contour_never_exceeds_torque_or_power_limit(v, gear):
    truck = DAF_CF85
    f = float(max_traction_force_n(v, gear, truck))
    if np.isfinite(f):
        ratio = truck.gear_ratios[gear - 1] * truck.final_drive
        assert f * v <= truck.drivetrain_efficiency * truck.max_power_w * (1 + 1e-9)
        assert f <= truck.drivetrain_efficiency * truck.max_torque_nm * ratio / truck.wheel_radius_m * (1 + 1e-9)


# --------------------------------------------------------------------------- intervals and runs


def test_t_interval_matches_scipy_and_ratio_interval_degenerate_cases():
    rng = np.random.default_rng(5)
    x = rng.normal(3.0, 1.0, 20)
    lo, hi = t_interval(x, 0.9)
    ref = stats.t.interval(0.9, 19, loc=x.mean(), scale=stats.sem(x))
    assert (lo, hi) == pytest.approx(ref)
    assert np.isnan(t_interval([1.0])[0])
    d, lo, hi = ratio_interval_pct([2.0, 2.0], [1.0, 1.0])
    assert d == pytest.approx(100.0) and lo == pytest.approx(100.0) and hi == pytest.approx(100.0)
    assert np.isnan(ratio_interval_pct([1.0], [1.0, 2.0])[1])


def test_state_runs_cover_the_distance():
    d = np.arange(10.0)
    s = np.array(["a", "a", "b", "b", "b", "a", "a", "a", "c", "c"], dtype=object)
    r = state_runs(d, s)
    assert list(r.state) == ["a", "b", "a", "c"]
    assert list(r.start_m) == [0, 2, 5, 8] and list(r.end_m) == [2, 5, 8, 9]


@pytest.mark.slow
@pytest.mark.isolated(group="monaco-fleet")  # monaco_fleet(10), built once for the three modules, freed after
def test_acceptance_emulated_fleet_table_economical_driver_less_fuel_and_true_cruise_share():
    """Issue 6: on the emulated two-style fleet the table shows the economical driver using less fuel per
    crossing (most typical pass) on most roundabouts, and its cruise share near the true share (the emulator's
    cruise flag over the same samples), within 5 points."""
    from pipelines.fleet.crossings import build_index
    from tests.fleet.emulated_fleet import monaco_fleet

    trips = monaco_fleet(10)
    gfs = osm_geofences("monaco")
    index = build_index(gfs)
    frames = {t.trip_id: t.frame for t in trips}
    cr = pd.concat([index.match_frame(t.frame, trip_id=t.trip_id, driver=t.style) for t in trips], ignore_index=True)
    long = roundabout_table(
        cr, frames, gfs, drivers=["aggressive", "economical"], reference_driver="aggressive", min_passes=3
    )
    w = table_2_7(long, ["aggressive", "economical"])
    print(
        f"table rows {len(w)}: economical less fuel on {np.count_nonzero(w['fuel_diff_pct'] < 0)}, "
        f"fuel diff % {np.round(w['fuel_diff_pct'].to_numpy(), 1).tolist()}"
    )
    assert len(w) >= 5
    assert np.count_nonzero(w["fuel_diff_pct"] < 0) > 0.5 * len(w)
    # true cruise share of the economical driver on the same passes (truth samples between entry and exit)
    truth = {t.trip_id: t.truth_samples for t in trips}
    eco = long[long.driver == "economical"]
    for row in eco.itertuples():
        sel = cr[
            (cr.geofence_id == row.geofence_id)
            & (cr.entry_gate == row.entry_gate)
            & (cr.exit_gate == row.exit_gate)
            & (cr.driver == "economical")
            & cr.complete
        ]
        dist = cruise_dist = 0.0
        for c in sel.itertuples():
            ts = truth[c.trip_id]
            s = ts[(ts.t_s >= c.entry_t_s) & (ts.t_s <= c.exit_t_s)]
            ds = np.diff(s.distance_m.to_numpy())
            dist += ds.sum()
            cruise_dist += (ds * s.cruise.to_numpy()[1:]).sum()
        assert row.cruise_pct_mean == pytest.approx(100 * cruise_dist / dist, abs=5.0)
