"""Acceptance of the trip pipelines against the emulator's ground truth (issue 4), over 20 emulated trips.

Two trucks (one per driving style: aggressive and economical) for five days, two short depot round
trips a day (urban junctions and roundabouts, a little rural road and motorway, a delivery with its
payload drop). Each trip runs through :func:`pipelines.flows.run_trip` with the route's DEM, once as
logged and once without the phone accelerometer (GPS-only junctions). The figures asserted are those
of the issue; they are printed too (``pytest -s``) for the report.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipelines.emulator.fleet import FleetConfig, SimulatedTrip, simulate_fleet
from pipelines.flows import TripResult, run_trip
from pipelines.trip.gradient import grade_eq21
from pipelines.tripdata import RawTrip
from pipelines.truck import DAF_CF85
from tests.trip.evaluate import truth_on_grid

pytestmark = pytest.mark.slow

SLACK_S = 5.0  # a detection matches a crossing if within [enter − 5 s, exit + 5 s]
MIN_TURN_DEG = 30.0  # crossings that turn the truck less than this are straight-through (no lateral manoeuvre)


@pytest.fixture(scope="module")
def fleet() -> list[tuple[SimulatedTrip, TripResult, TripResult]]:
    cfg = FleetConfig(trucks=2, days=5, seed=11, motorway_km=2.0, rural_km=2.0, urban_features=3, trips_per_day=(2, 2))
    out = []
    for trip in simulate_fleet(cfg):
        res = run_trip(trip.raw, DAF_CF85, elevation=trip.route.dem)
        no_imu = RawTrip({k: s for k, s in trip.raw.signals.items() if not k.startswith("accel_")}, trip.raw.meta)
        res_gps = run_trip(no_imu, DAF_CF85, elevation=trip.route.dem)
        out.append((trip, res, res_gps))
    assert len(out) == 20 and {t.style for t, _, _ in out} == {"aggressive", "economical"}
    return out


def _turning_crossings(trip: SimulatedTrip) -> list[dict]:
    S = trip.truth.samples
    t = S["t_s"].to_numpy()
    turn = np.abs(S["curvature_1pm"].to_numpy()) * np.gradient(S["distance_m"].to_numpy())
    cum = np.concatenate(([0.0], np.cumsum(turn)))
    out = []
    for c in trip.truth.summary["crossings"]:
        a, b = np.searchsorted(t, c["t_enter_s"]), np.searchsorted(t, c["t_exit_s"], side="right")
        out.append({**c, "turn_deg": float(np.degrees(cum[b] - cum[a]))})
    return out


def _junction_scores(trip: SimulatedTrip, res: TripResult) -> tuple[int, int, int, int]:
    """(true turning crossings found, turning crossings, detections matching any crossing, detections)."""
    det = res.junctions["t_s"].to_numpy()
    cr = _turning_crossings(trip)
    lo = np.array([c["t_enter_s"] - SLACK_S for c in cr])
    hi = np.array([c["t_exit_s"] + SLACK_S for c in cr])
    turning = np.array([c["turn_deg"] >= MIN_TURN_DEG for c in cr])
    hit = (det[:, None] >= lo[None, :]) & (det[:, None] <= hi[None, :]) if len(cr) else np.zeros((det.size, 0), bool)
    found = int(np.sum(hit.any(axis=0) & turning))
    return found, int(turning.sum()), int(np.sum(hit.any(axis=1))), int(det.size)


def _table(fleet: list[tuple[SimulatedTrip, TripResult, TripResult]]) -> pd.DataFrame:
    rows = []
    for trip, res, res_gps in fleet:
        S = trip.truth.samples
        f = res.frame
        t = f["t_s"].to_numpy()
        g_true = truth_on_grid(S, t, "gear", "previous").astype(int)
        moving = (truth_on_grid(S, t, "speed_mps") > 1.0) & ~truth_on_grid(S, t, "clutch_open", "previous").astype(bool)
        moving &= (g_true > 0) & f["valid"].to_numpy()  # logger outages (reported gaps) have no data to judge
        gear_ok = float(np.mean(f["gear"].to_numpy()[moving] == g_true[moving]))
        fj, nj, md, nd = _junction_scores(trip, res)
        fg, ng, mg, ngd = _junction_scores(trip, res_gps)
        grade_true = truth_on_grid(S, t, "grade_rad")
        lat, lon = f["lat_deg"].to_numpy(), f["lon_deg"].to_numpy()
        ok = np.isfinite(lat) & np.isfinite(lon)
        dem = np.full(t.size, np.nan)
        dem[ok] = trip.route.dem.elevation_m(lat[ok], lon[ok])
        eq21 = grade_eq21(dem, f["speed_mps"].to_numpy())
        sel = (f["speed_mps"].to_numpy() > 2.0) & np.isfinite(grade_true) & np.isfinite(eq21)
        # truth shares over the time the logger recorded (outages are reported as gaps, not classified)
        st_a = pd.Series(truth_on_grid(S, t, "state_a", "previous")[f["valid"].to_numpy()])
        st_b = pd.Series(truth_on_grid(S, t, "state_b", "previous")[f["valid"].to_numpy()])
        ta = st_a.value_counts(normalize=True)
        tb = st_b[st_b != ""].value_counts(normalize=True)
        m_true = trip.truth.summary["weighbridge_mass_kg"]
        s = res.summary
        rows.append(
            {
                "style": trip.style,
                "trip": trip.trip_code,
                "gear_ok": gear_ok,
                "j_found": fj,
                "j_true": nj,
                "j_match": md,
                "j_det": nd,
                "g_found": fg,
                "g_true": ng,
                "g_match": mg,
                "g_det": ngd,
                "rms_dem": float(np.sqrt(np.mean((eq21[sel] - grade_true[sel]) ** 2))),
                "rms_fused": float(np.sqrt(np.mean((f["grade_rad"].to_numpy()[sel] - grade_true[sel]) ** 2))),
                "err_eq22_kg": (s["eq22_mass_kg"] or np.nan) - m_true,
                "err_improved_kg": (s["improved_mass_kg"] if s["improved_mass_kg"] is not None else np.nan) - m_true,
                "err_joint_kg": (s["joint_mass_kg"] if s["joint_mass_kg"] is not None else np.nan) - m_true,
                "err_ls_kg": (s["ls_mass_kg"] or np.nan) - m_true,
                "ci_covers": bool(s["mass_ci_kg"] and s["mass_ci_kg"][0] <= m_true <= s["mass_ci_kg"][1]),
                "dA_pp": 100 * max(abs(res.state_a[k]["share"] - ta.get(k, 0.0)) for k in res.state_a),
                "dB_pp": 100 * max(abs(res.state_b[k]["share"] - tb.get(k, 0.0)) for k in res.state_b),
            }
        )
    df = pd.DataFrame(rows)
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print("\n", df.round(4).to_string())
    return df


@pytest.fixture(scope="module")
def table(fleet: list[tuple[SimulatedTrip, TripResult, TripResult]]) -> pd.DataFrame:
    return _table(fleet)


def test_gear_identification(table: pd.DataFrame) -> None:
    print("gear accuracy per trip: min", table["gear_ok"].min())
    assert (table["gear_ok"] >= 0.98).all()


@pytest.mark.parametrize("prefix", ["j", "g"], ids=["accel+gps", "gps_only"])
def test_junction_recall_and_precision(table: pd.DataFrame, prefix: str) -> None:
    recall = table[f"{prefix}_found"].sum() / table[f"{prefix}_true"].sum()
    precision = table[f"{prefix}_match"].sum() / table[f"{prefix}_det"].sum()
    n = table[f"{prefix}_true"].sum()
    print(f"{prefix}: recall {recall:.3f} precision {precision:.3f} over {n} turning crossings")
    assert recall >= 0.95 and precision >= 0.90


def test_mass_improved_beats_eq22(table: pd.DataFrame) -> None:
    mae_22 = float(np.nanmedian(np.abs(table["err_eq22_kg"])))
    mae_imp = float(np.nanmedian(np.abs(table["err_improved_kg"])))
    mae_ls = float(np.nanmedian(np.abs(table["err_ls_kg"])))
    mae_joint = float(np.nanmedian(np.abs(table["err_joint_kg"])))
    print(
        f"mass median |error|: eq 2.2 {mae_22:.0f} kg ({table['err_eq22_kg'].notna().sum()} trips with full-power "
        f"samples), improved {mae_imp:.0f} kg (joint ML {mae_joint:.0f} kg, least squares {mae_ls:.0f} kg); "
        f"its 95 % CI covers the truth in {table['ci_covers'].mean():.0%} of trips"
    )
    assert table["err_improved_kg"].notna().all()
    assert mae_imp < mae_22


def test_gradient_fused_beats_dem(table: pd.DataFrame) -> None:
    dem, fused = float(np.median(table["rms_dem"])), float(np.median(table["rms_fused"]))
    print(f"gradient RMS error: DEM eq 2.1 {dem:.4f} rad, fused {fused:.4f} rad")
    assert (table["rms_fused"] < table["rms_dem"]).all()


def test_state_shares_within_two_points(table: pd.DataFrame) -> None:
    print(f"Group A max |Δshare| {table['dA_pp'].max():.2f} pp, Group B {table['dB_pp'].max():.2f} pp")
    assert (table["dA_pp"] <= 2.0).all() and (table["dB_pp"] <= 2.0).all()
