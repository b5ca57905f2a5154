"""The per-trip flow (pipelines.flows.run_trip): column contract, JSON results, robustness, truth checks."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import pipelines
from pipelines import columns as C
from pipelines.flows import FRAME_COLUMNS, TripConfig, TripResult, run_trip
from pipelines.status import Reason, StepState
from pipelines.trip import TripInputError
from pipelines.tripdata import RawTrip, SignalSeries, from_columns
from pipelines.truck import DAF_CF85
from tests.trip.evaluate import gear_accuracy, junction_scores
from tests.trip.synth import SynthConfig, SynthTrip, generate


@pytest.fixture(scope="module")
def trip() -> SynthTrip:
    return generate(SynthConfig(duration_s=420, style=2, mass_kg=38000.0), DAF_CF85, np.random.default_rng(12))


@pytest.fixture(scope="module")
def result(trip: SynthTrip) -> TripResult:
    return run_trip(trip.raw, DAF_CF85, elevation=trip.dem)


def _without(raw: RawTrip, *names: str) -> RawTrip:
    return RawTrip({k: v for k, v in raw.signals.items() if k not in names}, raw.meta)


def _check_contract(res: TripResult) -> None:
    assert tuple(res.frame.columns) == FRAME_COLUMNS
    expected = {v for k, v in vars(C).items() if k.isupper() and isinstance(v, str)}
    assert set(res.frame.columns) == expected
    for step in (
        "resample",
        "filter",
        "gears",
        "elevation",
        "gradient",
        "mass",
        "traction",
        "segmentation",
        "states",
        "junctions",
    ):
        assert res.steps[step] == "ok" or res.steps[step].startswith(("ok (", "skipped: "))
    json.dumps(res.to_dict(), allow_nan=False)
    assert list(res.segments.columns[:2]) == ["i_start", "i_end"] or len(res.segments) == 0
    for col in ("t_s", "lat_deg", "lon_deg", "speed_mps", "kind", "peak_lat_accel", "min_radius_m", "detector"):
        assert col in res.junctions.columns


def test_full_trip_contract_and_truth(trip: SynthTrip, result: TripResult) -> None:
    _check_contract(result)
    assert all(s == "ok" for k, s in result.steps.items() if k != "junctions"), result.steps
    # no road map was given: the results say so, with a machine-readable reason (issue 16)
    assert result.status["junctions"].reason is Reason.NO_MAP
    assert result.summary["missing"]["junctions"]["reason"] == "no_map"
    assert result.summary["junction_method"] == "lateral_dynamics" and result.summary["junction_map"] is None
    f = result.frame
    assert np.allclose(np.diff(f[C.T_S]), 0.05)
    assert gear_accuracy(result, trip.truth.samples) > 0.98
    recall, precision = junction_scores(result, trip.truth.junctions)
    assert recall >= 0.95 and precision >= 0.9
    s = result.summary
    assert s["distance_m"] == pytest.approx(trip.truth.samples["distance_m"].iloc[-1], rel=0.01)
    assert s["duration_s"] == pytest.approx(
        trip.truth.samples["t_s"].iloc[-1] - trip.truth.samples["t_s"].iloc[0], abs=0.2
    )
    assert s["mass_method"] == "force_balance_posterior"  # likelihood × FMS gross-weight prior (no weighbridge)
    assert s["mass_kg"] == pytest.approx(38000.0, rel=0.08)
    assert s["gaps"] == []
    share_a = sum(v["share"] for v in result.state_a.values())
    assert share_a == pytest.approx(1.0, abs=1e-9)
    d = result.to_dict()
    assert d["segment_count"] == len(result.segments) > 0


def test_weighbridge_mass_wins(trip: SynthTrip) -> None:
    res = run_trip(trip.raw, DAF_CF85, elevation=trip.dem, weighbridge_mass_kg=37000.0)
    assert res.summary["mass_method"] == "weighbridge" and res.summary["mass_kg"] == 37000.0
    assert (res.frame[C.MASS_KG] == 37000.0).all()
    assert res.summary["eq22_mass_kg"] is not None  # estimators still reported next to it


def test_inputs_are_not_mutated(trip: SynthTrip) -> None:
    before = {k: (s.t_s.copy(), s.values.copy()) for k, s in trip.raw.signals.items()}
    run_trip(trip.raw, DAF_CF85)
    for k, s in trip.raw.signals.items():
        np.testing.assert_array_equal(s.t_s, before[k][0])
        np.testing.assert_array_equal(s.values, before[k][1])


@pytest.mark.parametrize(
    ("drop", "step", "reason"),
    [
        (("latitude", "longitude", "altitude", "bearing", "gps_speed"), "elevation", "no GPS position"),
        (("engine_speed",), "gears", "no engine_speed"),
        (("gross_weight",), None, None),
        (("accel_lat", "latitude", "longitude"), "junctions", "no lateral acceleration and no GPS"),
    ],
)
def test_missing_signals_are_skipped_with_reason(
    trip: SynthTrip, drop: tuple[str, ...], step: str | None, reason: str | None
) -> None:
    res = run_trip(_without(trip.raw, *drop), DAF_CF85, elevation=trip.dem)
    _check_contract(res)
    if step is not None:
        assert res.steps[step].startswith("skipped: ") and reason in res.steps[step]
        assert step in res.summary["missing"]
    else:
        assert res.summary["mass_change_t_s"] is None and res.steps["mass"] == "ok"


def test_no_gps_still_finds_gradient_from_force_balance_and_junctions_from_accel(trip: SynthTrip) -> None:
    res = run_trip(_without(trip.raw, "latitude", "longitude", "altitude"), DAF_CF85, elevation=trip.dem)
    assert res.summary["gradient_method"] == "fused:force_balance"
    assert res.steps["junctions"].startswith("ok (accelerometer only")
    assert len(res.junctions) > 0


def test_gps_only_junctions(trip: SynthTrip) -> None:
    res = run_trip(_without(trip.raw, "accel_lat"), DAF_CF85, elevation=trip.dem)
    assert res.steps["junctions"].startswith("ok (GPS curvature only")
    recall, precision = junction_scores(res, trip.truth.junctions)
    assert recall >= 0.95 and precision >= 0.9


def test_nans_duplicates_clock_jump_and_gap(trip: SynthTrip) -> None:
    rng = np.random.default_rng(0)
    sigs = {}
    for k, s in trip.raw.signals.items():
        t, v = s.t_s.copy(), s.values.copy()
        if len(t) > 10:
            v[rng.random(v.size) < 0.02] = np.nan  # NaNs
            t = np.concatenate((t, t[:5]))  # duplicated timestamps
            v = np.concatenate((v, v[:5]))
        sigs[k] = (t, v)
    # a 30 s gap in the speed signal and a clock jump of +1 day for all signals after 300 s
    t_ws, v_ws = sigs["wheel_speed"]
    keep = (t_ws < t_ws[0] + 100) | (t_ws > t_ws[0] + 130)
    sigs["wheel_speed"] = (t_ws[keep], v_ws[keep])
    t_cut = trip.raw.t_start_s + 300
    sigs = {k: (np.where(t > t_cut, t + 86400.0, t), v) for k, (t, v) in sigs.items()}
    raw = from_columns(sigs, trip.raw.meta)
    res = run_trip(raw, DAF_CF85, elevation=trip.dem)
    _check_contract(res)
    gaps = res.summary["gaps"]
    assert any(g["t_end_s"] - g["t_start_s"] > 25 for g in gaps)  # the 30 s speed gap
    assert any(g["t_end_s"] - g["t_start_s"] > 80000 for g in gaps)  # the clock jump, cut from the grid
    assert len(res.frame) < 20 * 500  # the day is not filled with samples
    assert not res.frame[C.VALID].all()
    assert res.steps["gears"] == "ok" and res.steps["segmentation"] == "ok"


@pytest.mark.parametrize("kind", ["single", "empty", "no_speed", "all_nan"])
def test_degenerate_trips_do_not_crash(kind: str) -> None:
    if kind == "single":
        raw = from_columns({"wheel_speed": ([1e9], [36.0]), "engine_speed": ([1e9], [800.0])})
    elif kind == "empty":
        raw = RawTrip({})
    elif kind == "no_speed":
        raw = from_columns({"engine_speed": (np.arange(0, 10, 0.02), np.full(500, 800.0))})
    else:
        raw = RawTrip({"wheel_speed": SignalSeries(np.arange(10.0), np.full(10, np.nan))})
    res = run_trip(raw, DAF_CF85)
    _check_contract(res)
    assert any(v.startswith("skipped") for v in res.steps.values())


def test_config_validation() -> None:
    with pytest.raises(TripInputError, match="dp_tolerance_mps"):
        TripConfig(dp_tolerance_mps=-1)
    with pytest.raises(TripInputError, match="mass_band"):
        TripConfig(mass_band="bogus")  # type: ignore[arg-type]


def test_pipelines_never_import_service_or_web() -> None:
    root = Path(pipelines.__file__).parent
    for path in [root / "flows.py", root / "batch.py", *sorted((root / "trip").glob("*.py"))]:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else ([node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            )
            for n in names:
                assert not n.startswith(("service", "sqlalchemy", "fastapi", "pipelines.fleet")), (path, n)


def test_frame_dtypes(result: TripResult) -> None:
    f = result.frame
    for col in (C.VALID, C.BRAKE, C.CRUISE, C.CLUTCH, C.GEAR_CHANGE, C.NO_GEAR_CHANGE_2S, C.MASS_VALID, C.ENGINE_ON):
        assert f[col].dtype == bool, col
    assert pd.api.types.is_integer_dtype(f[C.GEAR])
    assert set(f[C.STATE_A].unique()) <= {"accelerating", "constant", "decelerating", "stationary", ""}


def test_missing_raster_or_failing_source_is_skipped(trip: SynthTrip, tmp_path: Path) -> None:
    res = run_trip(trip.raw, DAF_CF85, elevation=tmp_path / "nope.tif")
    assert res.steps["elevation"].startswith("skipped: ") and "elevation_error" in res.summary
    assert res.summary["eq21_source"] == "gps_altitude_fallback"

    def broken(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
        raise RuntimeError("DEM service down")

    res = run_trip(trip.raw, DAF_CF85, elevation=broken)
    assert "DEM service down" in res.steps["elevation"]
    assert res.steps["gradient"] == "ok"


# --------------------------------------------------------------------------------------------- missing reasons
GPS_ONLY = ("latitude", "longitude", "altitude", "bearing", "gps_speed", "accel_lat", "accel_long", "accel_vert")


def test_gps_only_trip_names_every_missing_result(trip: SynthTrip) -> None:
    """Issue 16 item 5: a phone-only trip (GPS and accelerometer) says why fuel, mass, gears, states and
    map-based junctions are not measured, with stable reason codes (no string parsed back)."""
    raw = RawTrip({k: v for k, v in trip.raw.signals.items() if k in GPS_ONLY}, {})
    res = run_trip(raw, DAF_CF85)
    _check_contract(res)
    miss = res.summary["missing"]
    assert miss["fuel"]["reason"] == Reason.NO_SIGNAL.value and "fuel_rate" in miss["fuel"]["detail"]
    assert miss["gears"]["reason"] == Reason.NO_SIGNAL.value and "engine_speed" in miss["gears"]["detail"]
    assert miss["mass"]["reason"] == Reason.ASSUMED_VALUE.value and "nominal" in miss["mass"]["detail"]
    assert miss["states"]["reason"] == Reason.NO_SIGNAL.value and "pedal" in miss["states"]["detail"]
    assert miss["junctions"]["reason"] == Reason.NO_MAP.value
    assert miss["elevation"]["reason"] == Reason.NO_ELEVATION_SOURCE.value
    assert res.summary["fuel_used_l"] is None and res.summary["l_per_100km"] is None
    assert res.summary["mass_method"] == "nominal"
    assert res.status["gears"].state is StepState.SKIPPED
    # the speed comes from the GPS, the gradient from GPS altitude: measured, so not missing
    assert res.summary["speed_source"] == "gps_speed" and "gradient" not in miss


def test_gps_only_without_altitude_names_the_gradient(trip: SynthTrip) -> None:
    raw = RawTrip({k: v for k, v in trip.raw.signals.items() if k in GPS_ONLY and k != "altitude"}, {})
    miss = run_trip(raw, DAF_CF85).summary["missing"]
    assert miss["gradient"]["reason"] == Reason.NO_SIGNAL.value


def test_trip_without_fuel_signals_names_fuel(trip: SynthTrip) -> None:
    raw = _without(trip.raw, "fuel_rate", "fuel_used_hr", "fuel_used_lowres", "fuel_economy")
    res = run_trip(raw, DAF_CF85, elevation=trip.dem)
    assert res.summary["fuel_used_l"] is None and res.summary["fuel_source"] is None
    assert res.summary["missing"]["fuel"] == {
        "reason": "no_signal",
        "detail": "no fuel_used_hr, fuel_used_lowres or fuel_rate signal",
    }
    json.dumps(res.to_dict(), allow_nan=False)


def test_payload_drop_gives_the_frame_the_new_mass() -> None:
    """After a detected payload drop the frame carries the new mass and its interval, and the forces use it
    (issue 16 item 3); checked against the emulator's truth of a short delivery trip."""
    from pipelines.emulator.fleet import FleetConfig, simulate_fleet

    cfg = FleetConfig(trucks=1, days=1, seed=3, trips_per_day=(1, 1), motorway_km=2, rural_km=2, urban_features=2)
    trip = next(iter(simulate_fleet(cfg)))
    drop = trip.truth.summary["payload_drops"][0]
    res = run_trip(trip.raw, DAF_CF85, elevation=trip.route.dem)
    segs = res.summary["mass_segments"]
    assert [s["method"] for s in segs] == ["weighbridge", "force_balance_posterior"]
    assert drop["t_start_s"] <= segs[1]["t_start_s"] <= drop["t_end_s"]
    after = segs[1]
    assert after["ci_kg"][0] <= drop["mass_after_kg"] <= after["ci_kg"][1]
    assert after["mass_kg"] == pytest.approx(drop["mass_after_kg"], rel=0.05)
    f = res.frame
    t = f[C.T_S].to_numpy()
    late = t > drop["t_end_s"]
    assert np.allclose(f[C.MASS_KG].to_numpy()[late], after["mass_kg"])
    assert np.allclose(f[C.MASS_LO_KG].to_numpy()[late], after["ci_kg"][0])
    np.testing.assert_allclose(
        f[C.MASS_KG].to_numpy()[t < drop["t_start_s"]], trip.truth.summary["weighbridge_mass_kg"], atol=0.1
    )
    assert not f[C.MASS_VALID].to_numpy()[late].any()  # the thesis's selection still sets the data aside for maps
    # the force balance at the new mass: inertia, grade and rolling forces scale with it
    roll = f[C.F_ROLL_N].to_numpy()[late]
    grade = f[C.GRADE_RAD].to_numpy()[late]
    np.testing.assert_allclose(roll, after["mass_kg"] * 9.81 * DAF_CF85.crr * np.cos(grade), rtol=1e-3)
