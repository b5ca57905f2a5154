"""Tests of the fuel-model validation (thesis §2.2.8) and the map charts."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines import columns as cols
from pipelines.fleet import map_charts
from pipelines.fleet.fuel_map import (
    FUEL_TERMS,
    TABLE_2_4,
    FuelMap,
    fit_fuel_map,
    fit_power_fuel_map,
    thesis_fuel_map,
)
from pipelines.fleet.map_synthetic import synthetic_map_trips
from pipelines.fleet.map_validation import (
    integration_weights_s,
    predict_fuel_rate,
    predicted_fuel_ci,
    validate_fuel,
)
from pipelines.fleet.selection import MapDataError
from pipelines.fleet.traction_map import (
    TABLE_2_3,
    TRACTION_TERMS,
    TractionMap,
    coefficients_from_table,
    fit_traction_map,
    thesis_traction_map,
)

PNG = b"\x89PNG\r\n\x1a\n"


def _true_maps(lag_hz: float) -> tuple[FuelMap, TractionMap]:
    t = thesis_traction_map()
    tm = TractionMap(coefficients_from_table(TABLE_2_3, TRACTION_TERMS), lag_hz, 1.0, 1.0, t.bins, 0, 0, (0.0, 0.0))
    c = coefficients_from_table(TABLE_2_4, FUEL_TERMS)
    fm = FuelMap(c, lag_hz, 1.0, 1.0, t.bins, 0, 0, (0.0, 0.0), steady_coefficients=c)
    return fm, tm


@pytest.fixture(scope="module")
def cruise_frames() -> list[pd.DataFrame]:
    """Map truth, 30 % cruise control, 5 % braking, 20 % noise."""
    return synthetic_map_trips(
        np.random.default_rng(11), n_trips=6, duration_s=1800.0, cruise_fraction=0.3, brake_fraction=0.05
    )


def test_constant_fuel_rate_integrates_to_rate_times_time() -> None:
    n = 20 * 600
    f = pd.DataFrame(
        {
            cols.T_S: np.arange(n) / 20.0,
            cols.VALID: True,
            cols.SPEED_MPS: 15.0,
            cols.PEDAL_PCT: 50.0,
            cols.CRUISE: np.arange(n) >= n // 2,
            cols.FUEL_RATE_LPH: 36.0,
            cols.TRACTION_FORCE_N: 8000.0,
        }
    )
    fm, tm = _true_maps(3.0)
    rep = validate_fuel([f], fm, tm, segment_s=100.0)
    trip = {r.mode: r for r in rep.trips if r.method == "thesis"}
    assert trip["all"].measured_l == pytest.approx(36.0 * 600 / 3600)  # 6 L
    assert trip["pedal"].measured_l == pytest.approx(3.0) and trip["cruise"].measured_l == pytest.approx(3.0)
    assert trip["pedal"].duration_s == pytest.approx(300.0)
    assert len([r for r in rep.segments if r.mode == "all" and r.method == "thesis"]) == 6


def test_gaps_are_not_integrated() -> None:
    t = np.r_[np.arange(100) / 20.0, 100.0 + np.arange(100) / 20.0]
    w = integration_weights_s(t)
    assert w[99] == 0.0 and w.sum() == pytest.approx(199 / 20.0)


def test_exact_maps_predict_exact_fuel_including_cruise() -> None:
    """Oracle: with the generator's own maps and no noise, the thesis method is exact — also under cruise
    control, where the inverse traction map recovers the hidden pedal (speeds where eq 2.3 rises in φ)."""
    lag = 3.0
    frames = synthetic_map_trips(
        np.random.default_rng(12),
        n_trips=3,
        duration_s=1200.0,
        noise_frac=0.0,
        cruise_fraction=0.4,
        traction_lag_hz=lag,
        fuel_lag_hz=lag,
        speed_range_mps=(2.0, 15.0),
    )
    fm, tm = _true_maps(lag)
    rep = validate_fuel(frames, fm, tm)
    for mode in ("pedal", "cruise"):
        np.testing.assert_allclose(rep.trip_errors(mode), 0.0, atol=1e-3)  # type: ignore[arg-type]


def test_modes_partition_and_segments_sum_to_trips(cruise_frames: list[pd.DataFrame]) -> None:
    tm = fit_traction_map(cruise_frames)
    fm = fit_fuel_map(cruise_frames)
    pm = fit_power_fuel_map(cruise_frames)
    rep = validate_fuel(cruise_frames, fm, tm, pm)
    for method in ("thesis", "power"):
        for trip in range(len(cruise_frames)):
            rows = {r.mode: r for r in rep.trips if r.trip == trip and r.method == method}
            assert rows["pedal"].measured_l + rows["cruise"].measured_l == pytest.approx(rows["all"].measured_l)
            assert rows["pedal"].predicted_l + rows["cruise"].predicted_l == pytest.approx(rows["all"].predicted_l)
            seg = [r for r in rep.segments if r.trip == trip and r.method == method and r.mode == "all"]
            assert sum(r.predicted_l for r in seg) == pytest.approx(rows["all"].predicted_l)
    # the fitted maps predict the pedal driving of their own generator well (cf. thesis 4 %)
    assert np.all(np.abs(rep.trip_errors("pedal")) < 0.10)
    d = json.loads(json.dumps(rep.to_dict(), allow_nan=False))
    assert d["thesis_reference"]["cruise_error"] == 0.51
    assert set(d["summary"]) == {"thesis", "power"}


def test_power_map_beats_thesis_method_under_cruise_on_a_power_based_engine() -> None:
    """Fuel from engine power (Willans), traction from Table 2-3: the (v, φ) maps cannot represent the
    gear-dependent fuel, the power map can; it is fitted on pedal driving and tested on cruise."""
    frames = synthetic_map_trips(
        np.random.default_rng(13),
        n_trips=6,
        duration_s=1800.0,
        cruise_fraction=0.3,
        fuel_truth="willans",
        noise_frac=0.2,
    )
    tm, fm, pm = fit_traction_map(frames), fit_fuel_map(frames), fit_power_fuel_map(frames)
    rep = validate_fuel(frames, fm, tm, pm)
    assert abs(rep.pooled_error("cruise", "power")) < abs(rep.pooled_error("cruise", "thesis"))
    assert np.median(np.abs(rep.segment_errors("cruise", "power"))) < np.median(
        np.abs(rep.segment_errors("cruise", "thesis"))
    )


def test_predicted_fuel_ci(cruise_frames: list[pd.DataFrame]) -> None:
    tm = fit_traction_map(cruise_frames)
    fm = fit_fuel_map(cruise_frames)
    a = predicted_fuel_ci(cruise_frames[:2], fm, tm, np.random.default_rng(1), n_boot=200)
    b = predicted_fuel_ci(cruise_frames[:2], fm, tm, np.random.default_rng(1), n_boot=200)
    assert [(x.lower_l, x.upper_l) for x in a] == [(y.lower_l, y.upper_l) for y in b]
    for iv in a:
        assert iv.lower_l < iv.predicted_l < iv.upper_l
    with pytest.raises(MapDataError, match="Generator"):
        predicted_fuel_ci(cruise_frames[:1], fm, tm, 1)  # type: ignore[arg-type]


@settings(max_examples=10, deadline=None)
@given(seg=st.floats(10.0, 2000.0))
def test_segment_count_matches_duration(seg: float) -> None:
    frames = synthetic_map_trips(np.random.default_rng(3), n_trips=1, duration_s=600.0)
    fm, tm = _true_maps(3.0)
    rep = validate_fuel(frames, fm, tm, segment_s=seg)
    n_seg = len({r.segment for r in rep.segments})
    assert n_seg == int(np.floor((600.0 - 0.05) / seg)) + 1


def test_validation_errors() -> None:
    fm, tm = _true_maps(3.0)
    f = synthetic_map_trips(np.random.default_rng(4), n_trips=1, duration_s=60.0)[0]
    with pytest.raises(MapDataError, match="traction_force_n"):
        validate_fuel([f.drop(columns=[cols.TRACTION_FORCE_N])], fm, tm)
    with pytest.raises(MapDataError, match="segment_s"):
        validate_fuel([f], fm, tm, segment_s=0.0)
    with pytest.raises(MapDataError, match="sequence"):
        validate_fuel(f, fm, tm)  # type: ignore[arg-type]


def test_charts_are_png(cruise_frames: list[pd.DataFrame]) -> None:
    tm = fit_traction_map(cruise_frames[:3])
    fm = fit_fuel_map(cruise_frames[:3])
    pred = predict_fuel_rate(cruise_frames[0], fm, tm)
    for png in (
        map_charts.surface_chart_png(tm),
        map_charts.surface_chart_png(fm, steady=True),
        map_charts.bin_std_chart_png(tm),
        map_charts.bin_std_chart_png(fm, relative=True, steady=True),
        map_charts.fuel_timeseries_chart_png(pred, window_s=(0.0, 500.0)),
    ):
        assert png.startswith(PNG) and len(png) > 5000
    with pytest.raises(MapDataError, match="steady"):
        map_charts.surface_chart_png(thesis_traction_map(), steady=True)
    assert thesis_fuel_map().kind == "fuel"


# ------------------------------------------------------------------------------ emulated fleet (issue 5)
def _nan_safe(dem: object):
    def elevation(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        lat = np.asarray(lat, dtype=float)
        lon = np.asarray(lon, dtype=float)
        ok = np.isfinite(lat) & np.isfinite(lon)
        out = np.full(lat.shape, np.nan)
        if ok.any():
            out[ok] = dem.elevation_m(lat[ok], lon[ok])  # type: ignore[attr-defined]
        return out

    return elevation


@pytest.fixture(scope="module")
def emulated_fleet() -> dict[str, list[pd.DataFrame]]:
    """24 emulated trips (2 identical DAF CF85s, one driver each, 6 days × 2 trips) through run_trip."""
    from pipelines.emulator.fleet import FleetConfig, simulate_fleet
    from pipelines.flows import run_trip
    from pipelines.truck import DAF_CF85

    cfg = FleetConfig(
        trucks=2, days=6, seed=5, routes=3, motorway_km=8.0, rural_km=4.0, urban_features=3, trips_per_day=(2, 2)
    )
    out: dict[str, list[pd.DataFrame]] = {}
    for trip in simulate_fleet(cfg):
        res = run_trip(trip.raw, DAF_CF85, elevation=_nan_safe(trip.route.dem))
        out.setdefault(trip.truck, []).append(res.frame)
    return out


@pytest.mark.slow
def test_emulated_fleet_acceptance(emulated_fleet: dict[str, list[pd.DataFrame]]) -> None:
    """Issue 5 acceptance on ≥ 20 emulated trips, validated out of sample (3-fold over each truck's trips).

    Maps per truck (one driver per truck). The emulated gross masses spread over 38–44 t (N(41 t, 1.7 t)),
    so the fuel map's mass band is widened from the thesis's 41.8–42.0 t (114 + 44 days of data) to
    38–44 t for 12 trips a truck. Bin means at their samples' mean (v, φ) (``bin_location="mean"``).
    Asserted: r² of both maps in (0, 1); accelerator-pedal cumulative fuel error ≤ 10 % on every trip;
    under cruise control the power-based formulation's pooled error below the thesis method's.
    """
    assert sum(len(v) for v in emulated_fleet.values()) >= 20
    band = (38000.0, 44000.0)
    k = 3
    errors: dict[tuple[str, str], list[float]] = {}
    totals: dict[tuple[str, str], list[float]] = {}
    lines = []
    for truck, frames in emulated_fleet.items():
        for fold in range(k):
            fit = [f for j, f in enumerate(frames) if j % k != fold]
            val = [f for j, f in enumerate(frames) if j % k == fold]
            tm = fit_traction_map(fit, bin_location="mean")
            fm = fit_fuel_map(fit, mass_band_kg=band, bin_location="mean")
            pm = fit_power_fuel_map(fit)
            assert 0 < tm.r2 < 1 and 0 < fm.r2 < 1 and 0 < fm.r2_steady < 1 and 0 < pm.r2 < 1
            lines.append(
                f"{truck} fold {fold}: traction lag {tm.lag_hz:.2f} Hz r² {tm.r2:.3f} (simple eq 2.4 "
                f"r² {tm.simple_r2:.2f}); fuel lag {fm.lag_hz:.2f} Hz r² {fm.r2:.3f}, steady r² "
                f"{fm.r2_steady:.3f}; power map r² {pm.r2:.3f}"
            )
            rep = validate_fuel(val, fm, tm, pm)
            for mode in ("pedal", "cruise"):
                for method in ("thesis", "power"):
                    errors.setdefault((mode, method), []).extend(rep.trip_errors(mode, method))  # type: ignore[arg-type]
                    rows = [r for r in rep.trips if r.mode == mode and r.method == method]
                    t = totals.setdefault((mode, method), [0.0, 0.0])
                    t[0] += sum(r.measured_l for r in rows)
                    t[1] += sum(r.predicted_l for r in rows)
    pooled = {key: (p - m) / m for key, (m, p) in totals.items()}
    for (mode, method), e in errors.items():
        a = np.abs(e)
        lines.append(
            f"{mode:6s} {method:6s}: pooled {pooled[(mode, method)]:+.3f}, median |trip| {np.median(a):.3f}, "
            f"max |trip| {a.max():.3f} over {a.size} trips"
        )
    print("\n".join(lines))
    assert np.all(np.abs(errors[("pedal", "thesis")]) <= 0.10)
    assert abs(pooled[("cruise", "power")]) < abs(pooled[("cruise", "thesis")])


def test_fit_truck_maps_bundles_and_round_trips(cruise_frames: list[pd.DataFrame]) -> None:
    from pipelines.fleet.map_validation import TruckMaps, fit_truck_maps

    maps = fit_truck_maps(cruise_frames[:3], mass_band_kg=(41000.0, 43000.0))
    d = json.loads(json.dumps(maps.to_dict(), allow_nan=False))
    back = TruckMaps.from_dict(d)
    assert back.traction.coefficients == maps.traction.coefficients
    assert back.fuel.coefficients == maps.fuel.coefficients and back.power is not None
    assert d["validation"]["summary"]["thesis"]["pedal"]["n_trips"] == 3
    no_engine = [f.drop(columns=[cols.ENGINE_SPEED_RADPS]) for f in cruise_frames[:3]]
    assert fit_truck_maps(no_engine, mass_band_kg=(41000.0, 43000.0), validate=False).power is None
