"""Per-trip flow: the composition of the trip steps that the worker, the CLI and the batch runner call.

:func:`run_trip` turns one :class:`~pipelines.tripdata.RawTrip` into a :class:`TripResult` — the 20 Hz
frame of :mod:`pipelines.columns`, a summary, Douglas-Peucker segments, Group A/B state shares and
junction events — following thesis §2.2–2.3 (see each step's module). Every step either runs or
records ``"skipped: <reason>"``; missing signals, NaNs, clock jumps, duplicated timestamps or a
single sample never raise. Thresholds live in one frozen :class:`TripConfig` with thesis defaults.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines import columns as C
from pipelines.jsonsafe import json_clean
from pipelines.trip import TripInputError
from pipelines.trip.elevation import ElevationSource, as_elevation_source
from pipelines.trip.filtering import derivative, lowpass_runs
from pipelines.trip.gears import identify_gears
from pipelines.trip.gradient import FusionParams, force_balance_grade, fuse_gradient, fusion_loglik_fn, grade_eq21
from pipelines.trip.junctions import JUNCTION_COLUMNS, JunctionParams, detect_junctions
from pipelines.trip.mass import (
    detect_mass_change,
    fit_lognormal,
    fit_mass_joint,
    fit_mass_least_squares,
    full_load_power_w,
    full_power_mask,
    mass_eq22,
    mass_regression_terms,
    rotating_mass_kg,
)
from pipelines.trip.resample import gap_intervals, resample_trip, valid_runs
from pipelines.trip.segmentation import StateA, segment_speed
from pipelines.trip.states import STATES_A, StateB, state_a_per_sample, state_b_per_sample, state_shares
from pipelines.trip.traction import aero_force_n, traction_forces, wheel_force_from_torque_n
from pipelines.tripdata import RawTrip
from pipelines.truck import TruckSpec

FloatArray = npt.NDArray[np.float64]

#: the frame columns, in the order of :mod:`pipelines.columns`
FRAME_COLUMNS: tuple[str, ...] = tuple(v for k, v in vars(C).items() if k.isupper() and isinstance(v, str))
SEGMENT_COLUMNS = ("t_start_s", "t_end_s", "v_start", "v_end", "mean_accel_mps2", "state_a")


_SIGNALS_USED = (
    "wheel_speed",
    "gps_speed",
    "engine_speed",
    "accel_pedal",
    "brake_switch",
    "cruise_active",
    "clutch_switch",
    "engine_torque",
    "retarder_torque",
    "fuel_rate",
    "fuel_used_hr",
    "fuel_used_lowres",
    "distance_hr",
    "latitude",
    "longitude",
    "altitude",
    "bearing",
    "accel_lat",
    "gross_weight",
    "ignition",
)


@dataclass(frozen=True)
class TripConfig:
    """All thresholds of the trip flow, with the thesis defaults (SI units).

    Attributes
    ----------
    rate_hz : common grid rate [Hz] (§2.2.1: 20)
    gap_threshold_s : gaps longer than this in a signal are marked invalid, not bridged [s]
    max_hole_s : holes in time longer than this (clock jumps) are cut out of the grid [s]
    filter_order, filter_cutoff_hz : Butterworth low-pass (§2.2.1: 4th order, 1 Hz), zero phase
    gear_min_speed_mps, gear_tolerance, gear_window_s : §2.2.2 gear identification (±2 s no-change window)
    eq21_min_speed_mps : eq 2.1 is held below this speed [m/s]
    fusion : noise model of the fused gradient (§5.2.2)
    mass_pedal_pct, mass_hold_s, mass_band : eq 2.2 full-power selection (§2.2.5: > 95 % for ≥ 2 s,
        engine speed in the power band)
    wind_mps : effective head-wind of eq 2.2 [m/s]
    mass_change_window_s, mass_change_threshold : FMS gross-weight moving average and relative change (10 %)
    rotating_inertia : subtract the rotating parts' equivalent mass (``TruckSpec.rotating_mass_kg``) in the
        improved mass estimators and the force-balance gradient (beyond the thesis)
    ls_min_torque_pct, ls_min_speed_mps : selection of the least-squares mass estimator (§5.2.1)
    dp_tolerance_mps : Douglas-Peucker vertical speed tolerance [m/s] (§2.3.1)
    accel_threshold_mps2, stationary_speed_mps, pedal_threshold_pct : Tables 2-5/2-6 (0.2, 0.5, 5 %)
    engine_on_speed_radps : engine speed above which the engine counts as running [rad/s]
    junctions : junction detector thresholds (§2.3.2)
    """

    rate_hz: float = C.RATE_HZ
    gap_threshold_s: float = 2.0
    max_hole_s: float = 300.0
    filter_order: int = 4
    filter_cutoff_hz: float = 1.0
    gear_min_speed_mps: float = 1.0
    gear_tolerance: float = 0.08
    gear_window_s: float = 2.0
    eq21_min_speed_mps: float = 2.0
    fusion: FusionParams = field(default_factory=FusionParams)
    mass_pedal_pct: float = 95.0
    mass_hold_s: float = 2.0
    mass_band: Literal["power", "full_load"] = "power"
    wind_mps: float = 0.0
    mass_change_window_s: float = 60.0
    mass_change_threshold: float = 0.10
    rotating_inertia: bool = True
    ls_min_torque_pct: float = 10.0
    ls_min_speed_mps: float = 3.0
    dp_tolerance_mps: float = 0.15
    accel_threshold_mps2: float = 0.2
    stationary_speed_mps: float = 0.5
    pedal_threshold_pct: float = 5.0
    engine_on_speed_radps: float = 30.0
    junctions: JunctionParams = field(default_factory=JunctionParams)

    def __post_init__(self) -> None:
        for name in ("rate_hz", "gap_threshold_s", "max_hole_s", "filter_cutoff_hz"):
            if not getattr(self, name) > 0:
                raise TripInputError(f"TripConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.dp_tolerance_mps >= 0:
            raise TripInputError(f"TripConfig.dp_tolerance_mps must be >= 0 m/s, got {self.dp_tolerance_mps!r}")
        if self.mass_band not in ("power", "full_load"):
            raise TripInputError(f"TripConfig.mass_band must be 'power' or 'full_load', got {self.mass_band!r}")


@dataclass(frozen=True)
class TripResult:
    """Everything the per-trip flow produces (see the module docstring and ``pipelines.columns``).

    Attributes
    ----------
    frame : the 20 Hz frame, exactly the columns of :mod:`pipelines.columns` (states as categoricals)
    summary : ``distance_m``, ``duration_s``, ``valid_s``, ``engine_on_s``, ``fuel_used_l``, ``l_per_100km``,
        ``mass_kg`` and ``mass_method`` (weighbridge | joint_ml | least_squares | eq2.2 | fms_gross_weight |
        nominal), ``mass_ci_kg`` (95 % interval of the improved estimate), ``eq22_mass_kg`` (thesis eq 2.2
        log-normal median), ``ls_mass_kg``, ``joint_mass_kg``, ``improved_mass_kg``/``improved_mass_method``,
        ``mass_change_t_s``, ``gaps`` [{t_start_s, t_end_s}], ``gradient_method``, ``eq21_source``
        (dem | gps_altitude_fallback), ``speed_source``, ``distance_source``, ``fuel_source``,
        ``engine_on_source``, ``gear_changes``, ``segment_count``, ``junction_count``, ``n_samples`` and
        ``missing`` {step: reason}
    steps : step → ``"ok"`` (possibly ``"ok (…)"`` with a qualifier) or ``"skipped: <reason>"``
    segments : Douglas-Peucker segments: i_start, i_end, t_start_s, t_end_s, v_start, v_end, mean_accel_mps2, state_a
    state_a, state_b : state → {seconds, share, distance_m}; Group A shares of engine-on time, Group B of
        non-stationary time (thesis Figs 2-31/2-32)
    junctions : t_s, lat_deg, lon_deg, speed_mps, kind, peak_lat_accel, min_radius_m, detector, t_start_s,
        t_end_s, turn_deg
    """

    frame: pd.DataFrame
    summary: dict[str, Any]
    steps: dict[str, str]
    segments: pd.DataFrame
    state_a: dict[str, dict[str, float]]
    state_b: dict[str, dict[str, float]]
    junctions: pd.DataFrame

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable results (no frame): NaN/inf become ``None``, numpy scalars become Python ones."""
        return json_clean(
            {
                "summary": self.summary,
                "steps": self.steps,
                "segments": self.segments.loc[:, list(SEGMENT_COLUMNS)].to_dict(orient="records"),
                "segment_count": len(self.segments),
                "state_a": self.state_a,
                "state_b": self.state_b,
                "junctions": self.junctions.to_dict(orient="records"),
            }
        )


def _skip(reason: str) -> str:
    return f"skipped: {reason}"


def _switch(x: FloatArray | None, n: int) -> FloatArray:
    return np.full(n, np.nan) if x is None else x


def _cumtrapz(v: FloatArray, rate_hz: float) -> FloatArray:
    """Cumulative ∫v dt over finite samples (non-finite samples add nothing) [unit·s]."""
    vv = np.nan_to_num(v, nan=0.0)
    inc = np.zeros(v.size)
    both = np.isfinite(v[1:]) & np.isfinite(v[:-1])
    inc[1:] = np.where(both, 0.5 * (vv[1:] + vv[:-1]) / rate_hz, 0.0)
    return np.cumsum(inc)


def run_trip(
    raw: RawTrip,
    truck: TruckSpec,
    *,
    elevation: ElevationSource | Callable[[FloatArray, FloatArray], npt.ArrayLike] | None = None,
    weighbridge_mass_kg: float | None = None,
    config: TripConfig = TripConfig(),
) -> TripResult:
    """Run the per-trip pipeline of thesis §2.2–2.3 on one raw trip.

    Parameters
    ----------
    raw : the trip as logged (wire units; any rates; may be incomplete or messy)
    truck : vehicle parameters (gear ratios, engine, C_dA, C_rr)
    elevation : ground-elevation source for eq 2.1 and the fused gradient (GeoTIFF source, callable);
        without it GPS altitude is used as a labelled fallback
    weighbridge_mass_kg : departure mass from the weighbridge [kg]; if ``None``, ``raw.meta`` is consulted
    config : thresholds

    Returns
    -------
    :class:`TripResult`. Never raises for bad data: failed/missing inputs are reported in ``steps``.
    """
    cfg = config
    rate = cfg.rate_hz
    steps: dict[str, str] = {}
    summary: dict[str, Any] = {}

    # --- resample (§2.2.1) ------------------------------------------------------------------------
    rs = resample_trip(
        raw,
        _SIGNALS_USED,
        rate_hz=rate,
        max_gap_s=cfg.gap_threshold_s,
        max_hole_s=cfg.max_hole_s,
        span_signals=[s for s in _SIGNALS_USED if s != "ignition"],
    )
    t = rs.grid.t_s
    n = t.size
    sig = rs.values
    primary = "wheel_speed" if "wheel_speed" in sig else ("gps_speed" if "gps_speed" in sig else None)
    if n == 0:
        steps["resample"] = _skip("trip has no finite samples")
    elif primary is None:
        steps["resample"] = _skip("no wheel_speed or gps_speed signal")
    else:
        steps["resample"] = "ok"
    summary["speed_source"] = primary
    v_raw = sig[primary] if primary else np.full(n, np.nan)
    valid = np.isfinite(v_raw)
    summary["gaps"] = gap_intervals(rs.grid, rs.gaps.get(primary, ()) if primary else ())

    # --- filter (§2.2.1) ---------------------------------------------------------------------------
    fk = dict(order=cfg.filter_order, cutoff_hz=cfg.filter_cutoff_hz, rate_hz=rate)
    if valid.any():
        v = np.maximum(lowpass_runs(v_raw, **fk, valid=valid), 0.0)
        acc = derivative(v, rate)
        steps["filter"] = "ok"
    else:
        v = np.full(n, np.nan)
        acc = np.full(n, np.nan)
        steps["filter"] = _skip("no valid speed samples")
    a_lat = lowpass_runs(sig["accel_lat"], **fk) if "accel_lat" in sig else None
    dist = _cumtrapz(v, rate)
    pedal = _switch(sig.get("accel_pedal"), n)
    brake = _switch(sig.get("brake_switch"), n)
    cruise = _switch(sig.get("cruise_active"), n)
    clutch = _switch(sig.get("clutch_switch"), n)
    w_eng = _switch(sig.get("engine_speed"), n)
    torque = _switch(sig.get("engine_torque"), n)
    lat, lon = sig.get("latitude"), sig.get("longitude")
    has_pos = lat is not None and lon is not None and bool(np.isfinite(lat).any() & np.isfinite(lon).any())

    # --- gears (§2.2.2) ----------------------------------------------------------------------------
    gear = np.zeros(n, dtype=np.int64)
    gchange = np.zeros(n, dtype=bool)
    no_gc = np.ones(n, dtype=bool)
    if "engine_speed" not in sig:
        steps["gears"] = _skip("no engine_speed signal")
    elif not valid.any():
        steps["gears"] = _skip("no valid speed samples")
    else:
        gr = identify_gears(
            w_eng,
            v,
            truck,
            clutch=clutch if "clutch_switch" in sig else None,
            min_speed_mps=cfg.gear_min_speed_mps,
            tolerance=cfg.gear_tolerance,
            window_s=cfg.gear_window_s,
            rate_hz=rate,
        )
        gear, gchange, no_gc = gr.gear, gr.gear_change, gr.no_gear_change
        steps["gears"] = "ok"
    summary["gear_changes"] = int(gchange.sum())

    # --- elevation and eq 2.1 gradient (§2.2.3) ----------------------------------------------------
    dem = None
    if elevation is None:
        steps["elevation"] = _skip("no elevation source given")
    elif not has_pos:
        steps["elevation"] = _skip("no GPS position to query the elevation source")
    else:
        pos_ok = np.isfinite(lat) & np.isfinite(lon)
        dem = np.full(n, np.nan)
        name = repr(elevation)[:80]
        try:  # a missing raster or a failing plug-in source must not crash the trip; query only real fixes
            src = as_elevation_source(elevation)
            name = src.name
            dem[pos_ok] = src.elevation_m(lat[pos_ok], lon[pos_ok])
        except Exception as exc:  # noqa: BLE001 - reported in the step status and the summary
            dem[:] = np.nan
            summary["elevation_error"] = f"{type(exc).__name__}: {exc}"
        if np.isfinite(dem).any():
            steps["elevation"] = "ok"
            summary["elevation_source"] = name
        else:
            dem = None
            why = summary.get("elevation_error", "no data along the route")
            steps["elevation"] = _skip(f"elevation source {name!r}: {why}")
    gps_alt = sig.get("altitude")
    if gps_alt is not None and not np.isfinite(gps_alt).any():
        gps_alt = None
    if dem is not None:
        eq21 = grade_eq21(dem, v, rate, cfg.eq21_min_speed_mps, cfg.filter_cutoff_hz)
        summary["eq21_source"] = "dem"
    elif gps_alt is not None:
        eq21 = grade_eq21(gps_alt, v, rate, cfg.eq21_min_speed_mps, cfg.filter_cutoff_hz)
        summary["eq21_source"] = "gps_altitude_fallback"
    else:
        eq21 = np.full(n, np.nan)
        summary["eq21_source"] = None
    prior = fuse_gradient(t, dist, dem_elevation_m=dem, gps_altitude_m=gps_alt, params=cfg.fusion)

    # --- mass (§2.2.5, §5.2.1) ---------------------------------------------------------------------
    wb = weighbridge_mass_kg
    if wb is None and raw.meta.get("weighbridge_mass_kg") is not None:
        try:
            wb = float(raw.meta["weighbridge_mass_kg"])  # type: ignore[arg-type]
        except (TypeError, ValueError):
            wb = None
    if wb is not None and not (math.isfinite(wb) and wb > 0):
        wb = None
    mass_valid = np.ones(n, dtype=bool)
    gw = sig.get("gross_weight")
    summary["mass_change_t_s"] = None
    if gw is not None:
        i_change = detect_mass_change(
            gw, rate_hz=rate, window_s=cfg.mass_change_window_s, threshold=cfg.mass_change_threshold
        )
        if i_change is not None:
            mass_valid[i_change:] = False
            summary["mass_change_t_s"] = float(t[i_change])
    grade_for_mass = prior.grade_rad if prior.method != "none" else np.zeros(n)
    eq22_kg = ls = None
    reasons = []
    if "engine_speed" in sig and "accel_pedal" in sig and valid.any():
        p_eng = full_load_power_w(w_eng, truck, cfg.mass_band)
        sel = full_power_mask(
            pedal,
            brake if "brake_switch" in sig else np.zeros(n),
            cruise if "cruise_active" in sig else np.zeros(n),
            no_gc,
            p_eng,
            pedal_threshold_pct=cfg.mass_pedal_pct,
            hold_s=cfg.mass_hold_s,
            rate_hz=rate,
        )
        sel &= valid & mass_valid & (v > cfg.ls_min_speed_mps) & (gear > 0)
        m22 = mass_eq22(p_eng, v, acc, grade_for_mass, truck, cfg.wind_mps)[sel]
        try:
            fit = fit_lognormal(m22[(m22 > 1000) & (m22 < 200000)])
            eq22_kg = fit.median_kg
            summary["eq22_samples"] = fit.n
        except ValueError:
            reasons.append("eq 2.2: too few full-power samples")
    else:
        reasons.append("eq 2.2: needs engine_speed and accel_pedal")
    F_wheel = wheel_force_from_torque_n(torque, gear, truck)
    F_drive = F_wheel
    fb_ok = np.zeros(n, dtype=bool)
    joint = None
    if "engine_torque" in sig and steps["gears"] == "ok":
        fb_ok = (
            valid
            & mass_valid
            & (gear > 0)
            & no_gc
            & (torque > cfg.ls_min_torque_pct)
            & (v > cfg.ls_min_speed_mps)
            & ~(brake > 0.5)
            & ~(clutch > 0.5)
        )
        if "retarder_torque" in sig:
            fb_ok &= ~(np.abs(sig["retarder_torque"]) > 0.5)
        if cfg.rotating_inertia:
            F_drive = F_wheel - rotating_mass_kg(gear, truck) * acc  # force left for the truck's own mass
        y, phi = mass_regression_terms(F_drive, v, acc, grade_for_mass, truck)
        try:
            ls = fit_mass_least_squares(y, phi, fb_ok, block=max(round(rate), 1))
        except ValueError:
            reasons.append("least squares: too few suitable samples")
        if dem is not None or gps_alt is not None:
            ll = fusion_loglik_fn(t, dist, dem_elevation_m=dem, gps_altitude_m=gps_alt, params=cfg.fusion)
            try:
                joint = fit_mass_joint(F_drive, v, acc, fb_ok, ll, truck)
            except ValueError:
                reasons.append("joint ML: too few force-balance samples")
        else:
            reasons.append("joint ML: needs an elevation source or GPS altitude")
    else:
        reasons.append("least squares / joint ML: need engine_torque and identified gears")
    summary["eq22_mass_kg"] = eq22_kg
    summary["ls_mass_kg"] = ls.mass_kg if ls else None
    summary["joint_mass_kg"] = joint.mass_kg if joint else None
    summary["joint_mass_ci_kg"] = list(joint.ci_kg) if joint else None
    summary["ls_mass_ci_kg"] = list(ls.ci_kg) if ls else None
    # the improved estimate: joint ML (gradient marginalised) when available, else least squares
    cands = [f for f in (joint, ls) if f is not None and 5000 < f.mass_kg < 100000]
    best = cands[0] if cands else None
    summary["improved_mass_kg"] = best.mass_kg if best else None
    summary["improved_mass_method"] = ("joint_ml" if best is joint else "least_squares") if best else None
    summary["mass_ci_kg"] = list(best.ci_kg) if best else None  # 95 % interval of the improved estimate
    fms_kg = (
        float(np.nanmedian(gw[: max(round(cfg.mass_change_window_s * rate), 1)]))
        if gw is not None and np.isfinite(gw[: max(round(cfg.mass_change_window_s * rate), 1)]).any()
        else None
    )
    if wb is not None:
        mass_kg, method = wb, "weighbridge"
    elif best is not None and 5000 < best.mass_kg < 100000:
        mass_kg, method = best.mass_kg, ("joint_ml" if best is joint else "least_squares")
    elif eq22_kg is not None:
        mass_kg, method = eq22_kg, "eq2.2"
    elif fms_kg is not None and fms_kg > 0:
        mass_kg, method = fms_kg, "fms_gross_weight"
    else:
        mass_kg, method = truck.mass_kg, "nominal"
    summary["mass_kg"] = float(mass_kg)
    summary["mass_method"] = method
    steps["mass"] = (
        "ok"
        if method in ("weighbridge", "joint_ml", "least_squares", "eq2.2")
        else _skip("; ".join(reasons) + f" — using {method} mass")
    )

    # --- fused gradient (§2.2.3 + §5.2.2) ----------------------------------------------------------
    fb = None
    if fb_ok.any():
        fb = np.where(
            fb_ok, force_balance_grade(F_drive, acc, aero_force_n(v, truck.cda_m2), mass_kg, truck.crr), np.nan
        )
    fused = fuse_gradient(t, dist, dem_elevation_m=dem, gps_altitude_m=gps_alt, fb_grade_rad=fb, params=cfg.fusion)
    if fused.method == "none":
        grade, grade_std = np.zeros(n), np.full(n, np.nan)
        steps["gradient"] = _skip("no elevation source, GPS altitude or engine torque; gradient set to 0")
    else:
        grade, grade_std = fused.grade_rad, fused.grade_std_rad
        steps["gradient"] = "ok"
    summary["gradient_method"] = fused.method
    summary["grade_eq21_available"] = bool(np.isfinite(eq21).any())

    # --- traction force (§2.2.6) -------------------------------------------------------------------
    tf = traction_forces(v, acc, grade, mass_kg, truck)
    steps["traction"] = "ok" if valid.any() else _skip("no valid speed samples")

    # --- Douglas-Peucker segments and Group A (§2.3.1, Table 2-5) ----------------------------------
    seg_frames = []
    for a, b in valid_runs(valid & np.isfinite(v)):  # per gap-free run (few)
        if b - a < 2:
            continue
        s = segment_speed(
            t[a:b],
            v[a:b],
            cfg.dp_tolerance_mps,
            accel_threshold_mps2=cfg.accel_threshold_mps2,
            stationary_speed_mps=cfg.stationary_speed_mps,
        )
        s["i_start"] += a
        s["i_end"] += a
        seg_frames.append(s)
    segments = (
        pd.concat(seg_frames, ignore_index=True)
        if seg_frames
        else segment_speed(np.zeros(0), np.zeros(0), cfg.dp_tolerance_mps)
    )
    steps["segmentation"] = "ok" if len(segments) else _skip("no gap-free run of at least 2 speed samples")

    # --- states (Tables 2-5/2-6) -------------------------------------------------------------------
    st_a = state_a_per_sample(n, segments, v, cfg.stationary_speed_mps)
    a_codes = np.asarray(st_a.codes)
    moving = valid & (a_codes != STATES_A.index("")) & (a_codes != STATES_A.index(StateA.STATIONARY.value))
    st_b = state_b_per_sample(brake, cruise, pedal, moving, cfg.pedal_threshold_pct)
    if "engine_speed" in sig:
        engine_on = w_eng > cfg.engine_on_speed_radps
        on_src = "engine_speed"
    elif "ignition" in sig:
        engine_on = sig["ignition"] > 0.5
        on_src = "ignition"
    else:
        engine_on = valid.copy()
        on_src = "valid_speed"
    summary["engine_on_source"] = on_src
    names_a = [s.value for s in StateA]
    names_b = [s.value for s in StateB]
    state_a = state_shares(st_a, engine_on & valid, v, names_a, rate)
    state_b = state_shares(st_b, moving, v, names_b, rate)
    if not len(segments):
        steps["states"] = _skip("no segments")
    elif "accel_pedal" not in sig:
        steps["states"] = "ok (group B without pedal: accelerator/coasting unknown)"
    else:
        steps["states"] = "ok"

    # --- junctions (§2.3.2) ------------------------------------------------------------------------
    if a_lat is None and not has_pos:
        junctions = pd.DataFrame({c: pd.Series(dtype="float64") for c in JUNCTION_COLUMNS})
        steps["junctions"] = _skip("no lateral acceleration and no GPS position")
    else:
        junctions = detect_junctions(
            t,
            v,
            accel_lat_mps2=a_lat,
            lat_deg=lat if has_pos else None,
            lon_deg=lon if has_pos else None,
            heading_deg=sig.get("bearing") if has_pos else None,
            rate_hz=rate,
            params=cfg.junctions,
        )
        steps["junctions"] = (
            "ok"
            if a_lat is not None and has_pos
            else ("ok (GPS curvature only)" if has_pos else "ok (accelerometer only)")
        )

    # --- summary -----------------------------------------------------------------------------------
    dt = 1.0 / rate
    summary["duration_s"] = float(t[-1] - t[0]) if n else 0.0
    summary["valid_s"] = float(valid.sum() * dt)
    summary["engine_on_s"] = float(np.count_nonzero(engine_on) * dt)
    dist_hr = sig.get("distance_hr")
    if dist_hr is not None and np.isfinite(dist_hr).sum() >= 2:
        d_fin = dist_hr[np.isfinite(dist_hr)]
        summary["distance_m"] = float(d_fin[-1] - d_fin[0])
        summary["distance_source"] = "distance_hr"
    else:
        summary["distance_m"] = float(dist[-1]) if n else 0.0
        summary["distance_source"] = "speed_integral"
    fuel_cum = np.full(n, np.nan)
    for name in ("fuel_used_hr", "fuel_used_lowres"):
        f = sig.get(name)
        if f is not None and np.isfinite(f).any():
            fuel_cum = f - f[np.isfinite(f)][0]
            summary["fuel_source"] = name
            break
    else:
        if "fuel_rate" in sig:
            fuel_cum = _cumtrapz(sig["fuel_rate"], rate) / 3600.0
            summary["fuel_source"] = "fuel_rate_integral"
        else:
            summary["fuel_source"] = None
    fin = fuel_cum[np.isfinite(fuel_cum)]
    summary["fuel_used_l"] = float(fin[-1]) if fin.size else None
    dm = summary["distance_m"]
    summary["l_per_100km"] = (
        (summary["fuel_used_l"] / dm * 1e5) if summary["fuel_used_l"] is not None and dm > 100 else None
    )
    summary["n_samples"] = int(n)
    summary["segment_count"] = len(segments)
    summary["junction_count"] = len(junctions)
    summary["missing"] = {k: s[len("skipped: ") :] for k, s in steps.items() if s.startswith("skipped")}

    frame = pd.DataFrame(
        {
            C.T_S: t,
            C.VALID: valid,
            C.SPEED_MPS: v,
            C.SPEED_RAW_MPS: v_raw,
            C.ACCEL_MPS2: acc,
            C.DISTANCE_M: dist,
            C.PEDAL_PCT: pedal,
            C.BRAKE: brake > 0.5,
            C.CRUISE: cruise > 0.5,
            C.CLUTCH: clutch > 0.5,
            C.ENGINE_SPEED_RADPS: w_eng,
            C.ENGINE_TORQUE_PCT: torque,
            C.FUEL_RATE_LPH: _switch(sig.get("fuel_rate"), n),
            C.FUEL_USED_L: fuel_cum,
            C.GEAR: gear,
            C.GEAR_CHANGE: gchange,
            C.NO_GEAR_CHANGE_2S: no_gc,
            C.GRADE_RAD: grade,
            C.GRADE_STD_RAD: grade_std,
            C.MASS_KG: np.full(n, float(mass_kg)),
            C.MASS_VALID: mass_valid,
            C.TRACTION_FORCE_N: tf.traction_n,
            C.F_INERTIA_N: tf.inertia_n,
            C.F_GRADE_N: tf.grade_n,
            C.F_AERO_N: tf.aero_n,
            C.F_ROLL_N: tf.roll_n,
            C.LAT_DEG: _switch(lat, n),
            C.LON_DEG: _switch(lon, n),
            C.HEADING_DEG: _switch(sig.get("bearing"), n),
            C.ACCEL_LAT_MPS2: _switch(a_lat, n),
            C.STATE_A: st_a,
            C.STATE_B: st_b,
            C.ENGINE_ON: engine_on,
        },
        columns=list(FRAME_COLUMNS),
        copy=False,
    )  # fresh arrays: no need to copy/consolidate 35 columns
    return TripResult(frame, summary, steps, segments, state_a, state_b, junctions)


def config_to_dict(config: TripConfig) -> dict[str, Any]:
    """The configuration as a plain dict (for provenance next to persisted results)."""
    return asdict(config)
