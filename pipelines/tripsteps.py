"""The named steps of the per-trip flow (thesis §2.2–2.3), each a small function returning a typed result.

:func:`pipelines.flows.run_trip` wires them in order (pvlib ``ModelChain`` style: one function per step,
each with a :class:`~pipelines.status.StepStatus`): :func:`resample_step` → :func:`filter_step` →
:func:`gears_step` → :func:`elevation_step` → :func:`mass_step` → :func:`gradient_step` →
:func:`traction_step` → :func:`segmentation_step` → :func:`states_step` → :func:`junctions_step` →
:func:`totals_step`. A step never raises for bad data; what it could not do is in its status, with a
:class:`~pipelines.status.Reason` code.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines import columns as C
from pipelines.roadmap import RoadMap
from pipelines.signals import to_si
from pipelines.status import Missing, Reason, StepStatus
from pipelines.trip import TripInputError
from pipelines.trip.elevation import ElevationSource, as_elevation_source
from pipelines.trip.filtering import derivative, lowpass_runs
from pipelines.trip.gears import identify_gears
from pipelines.trip.gradient import (
    FusionParams,
    GradientEstimate,
    force_balance_grade,
    fuse_gradient,
    fusion_loglik_fn,
    grade_eq21,
)
from pipelines.trip.junctions import JunctionParams, detect_junctions, empty_events, junctions_on_map, match_grid
from pipelines.trip.mapmatch import MatchParams
from pipelines.trip.mass import (
    MassBounds,
    MassChoice,
    MassFit,
    MassMethod,
    MassModel,
    MassPrior,
    MassSegment,
    fit_lognormal,
    fit_mass_eq22_likelihood,
    fit_mass_force_balance,
    fit_mass_joint,
    fit_mass_least_squares,
    fms_mass_prior,
    full_load_power_w,
    full_power_mask,
    mass_change_points,
    mass_eq22,
    mass_posterior,
    mass_regression_terms,
    rotating_mass_kg,
    select_mass,
)
from pipelines.trip.resample import bin_mean_series, gap_intervals, resample_trip, valid_runs
from pipelines.trip.segmentation import StateA, segment_speed
from pipelines.trip.speedlimit import speed_limit_on_grid
from pipelines.trip.states import STATES_A, StateB, state_a_per_sample, state_b_per_sample, state_shares
from pipelines.trip.traction import TractionForces, aero_force_n, traction_forces, wheel_force_from_torque_n
from pipelines.tripdata import RawTrip
from pipelines.truck import G_MPS2, TruckSpec

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
ElevationLike = ElevationSource | Callable[[FloatArray, FloatArray], npt.ArrayLike] | None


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
    mass_bounds : plausibility bounds of the mass estimators (:class:`~pipelines.trip.mass.MassBounds`)
    mass_model : assumptions and calibration of the force-balance mass posterior
        (:class:`~pipelines.trip.mass.MassModel`)
    dp_tolerance_mps : Douglas-Peucker vertical speed tolerance [m/s] (§2.3.1)
    accel_threshold_mps2, stationary_speed_mps, pedal_threshold_pct : Tables 2-5/2-6 (0.2, 0.5, 5 %)
    engine_on_speed_radps : engine speed above which the engine counts as running [rad/s]
    junctions : junction detector thresholds (§2.3.2)
    map_match : map matcher parameters (junctions with a road map)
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
    mass_bounds: MassBounds = field(default_factory=MassBounds)
    mass_model: MassModel = field(default_factory=MassModel)
    dp_tolerance_mps: float = 0.15
    accel_threshold_mps2: float = 0.2
    stationary_speed_mps: float = 0.5
    pedal_threshold_pct: float = 5.0
    engine_on_speed_radps: float = 30.0
    junctions: JunctionParams = field(default_factory=JunctionParams)
    map_match: MatchParams = field(default_factory=MatchParams)

    def __post_init__(self) -> None:
        for name in ("rate_hz", "gap_threshold_s", "max_hole_s", "filter_cutoff_hz"):
            if not getattr(self, name) > 0:
                raise TripInputError(f"TripConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.dp_tolerance_mps >= 0:
            raise TripInputError(f"TripConfig.dp_tolerance_mps must be >= 0 m/s, got {self.dp_tolerance_mps!r}")
        if self.mass_band not in ("power", "full_load"):
            raise TripInputError(f"TripConfig.mass_band must be 'power' or 'full_load', got {self.mass_band!r}")


#: summary fields left out of the JSON form when ``None`` (they only exist when the step had something to say)


#: the raw signals the flow reads
SIGNALS_USED = (
    "wheel_speed",
    "gps_speed",
    "engine_speed",
    "accel_pedal",
    "brake_switch",
    "cruise_active",
    "pto_state",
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


def _nan_if_none(x: FloatArray | None, n: int) -> FloatArray:
    return np.full(n, np.nan) if x is None else x


def cumtrapz(v: FloatArray, rate_hz: float) -> FloatArray:
    """Cumulative ∫v dt over finite samples (non-finite samples add nothing) [unit·s]."""
    vv = np.nan_to_num(v, nan=0.0)
    inc = np.zeros(v.size)
    both = np.isfinite(v[1:]) & np.isfinite(v[:-1])
    inc[1:] = np.where(both, 0.5 * (vv[1:] + vv[:-1]) / rate_hz, 0.0)
    return np.cumsum(inc)


# --------------------------------------------------------------------------------------------- resample
@dataclass(frozen=True)
class Resampled:
    """The trip on the common grid (§2.2.1).

    Attributes
    ----------
    t_s : grid times [s]; sig : signal name → values on the grid (wire units; NaN across long gaps)
    speed_source : ``wheel_speed``, ``gps_speed`` or ``None``; speed_raw_mps : that signal on the grid
    valid : samples with a finite primary speed; gaps : the primary speed's gaps [{t_start_s, t_end_s}]
    """

    t_s: FloatArray
    sig: Mapping[str, FloatArray]
    speed_source: str | None
    speed_raw_mps: FloatArray
    valid: BoolArray
    gaps: list[dict[str, float]]
    status: StepStatus

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    def channel(self, name: str) -> FloatArray:
        """Signal ``name`` on the grid, all-NaN when it was not logged."""
        return _nan_if_none(self.sig.get(name), self.n)

    def has(self, name: str) -> bool:
        return name in self.sig


def resample_step(raw: RawTrip, cfg: TripConfig) -> Resampled:
    """Resample every used signal onto the common grid without bridging long gaps (§2.2.1)."""
    rs = resample_trip(
        raw,
        SIGNALS_USED,
        rate_hz=cfg.rate_hz,
        max_gap_s=cfg.gap_threshold_s,
        max_hole_s=cfg.max_hole_s,
        span_signals=[s for s in SIGNALS_USED if s != "ignition"],
    )
    t = rs.grid.t_s
    sig = rs.values
    primary = "wheel_speed" if "wheel_speed" in sig else ("gps_speed" if "gps_speed" in sig else None)
    if t.size == 0:
        status = StepStatus.skipped(Reason.NO_SAMPLES, "trip has no finite samples")
    elif primary is None:
        status = StepStatus.skipped(Reason.NO_SPEED, "no wheel_speed or gps_speed signal")
    else:
        status = StepStatus.done()
    v_raw = sig[primary] if primary else np.full(t.size, np.nan)
    gaps = gap_intervals(rs.grid, rs.gaps.get(primary, ()) if primary else ())
    return Resampled(t, sig, primary, v_raw, np.isfinite(v_raw), gaps, status)


# --------------------------------------------------------------------------------------------- filter
@dataclass(frozen=True)
class Filtered:
    """Filtered speed [m/s], its derivative [m/s²], filtered lateral acceleration [m/s²] and distance [m]."""

    speed_mps: FloatArray
    accel_mps2: FloatArray
    accel_lat_mps2: FloatArray | None
    distance_m: FloatArray
    status: StepStatus


def filter_step(rs: Resampled, cfg: TripConfig) -> Filtered:
    """4th-order zero-phase Butterworth low-pass at 1 Hz per gap-free run; acceleration = d/dt of it (§2.2.1)."""
    fk: dict[str, Any] = dict(order=cfg.filter_order, cutoff_hz=cfg.filter_cutoff_hz, rate_hz=cfg.rate_hz)
    if rs.valid.any():
        v = np.maximum(lowpass_runs(rs.speed_raw_mps, **fk, valid=rs.valid), 0.0)
        acc = derivative(v, cfg.rate_hz)
        status = StepStatus.done()
    else:
        v = np.full(rs.n, np.nan)
        acc = np.full(rs.n, np.nan)
        status = StepStatus.skipped(Reason.NO_SPEED, "no valid speed samples")
    a_lat = lowpass_runs(rs.sig["accel_lat"], **fk) if rs.has("accel_lat") else None
    return Filtered(v, acc, a_lat, cumtrapz(v, cfg.rate_hz), status)


@dataclass(frozen=True)
class Position:
    """GPS position on the grid [deg] (``None`` when not logged) and whether any fix is finite."""

    lat_deg: FloatArray | None
    lon_deg: FloatArray | None
    has_fix: bool


def position_of(rs: Resampled) -> Position:
    lat, lon = rs.sig.get("latitude"), rs.sig.get("longitude")
    has = lat is not None and lon is not None and bool(np.isfinite(lat).any() & np.isfinite(lon).any())
    return Position(lat, lon, has)


# --------------------------------------------------------------------------------------------- gears
@dataclass(frozen=True)
class Gears:
    """Identified gear per sample (0 = none), gear-change events and the ±2 s no-change mask (§2.2.2)."""

    gear: npt.NDArray[np.int64]
    gear_change: BoolArray
    no_gear_change: BoolArray
    status: StepStatus


def gears_step(rs: Resampled, flt: Filtered, truck: TruckSpec, cfg: TripConfig) -> Gears:
    """Gear from the engine-speed / vehicle-speed ratio (§2.2.2, Fig 2-6)."""
    n = rs.n
    if not rs.has("engine_speed"):
        return Gears(
            np.zeros(n, np.int64),
            np.zeros(n, bool),
            np.ones(n, bool),
            StepStatus.skipped(Reason.NO_SIGNAL, "no engine_speed signal"),
        )
    if not rs.valid.any():
        return Gears(
            np.zeros(n, np.int64),
            np.zeros(n, bool),
            np.ones(n, bool),
            StepStatus.skipped(Reason.NO_SPEED, "no valid speed samples"),
        )
    gr = identify_gears(
        rs.channel("engine_speed"),
        flt.speed_mps,
        truck,
        clutch=rs.channel("clutch_switch") if rs.has("clutch_switch") else None,
        min_speed_mps=cfg.gear_min_speed_mps,
        tolerance=cfg.gear_tolerance,
        window_s=cfg.gear_window_s,
        rate_hz=cfg.rate_hz,
    )
    return Gears(gr.gear, gr.gear_change, gr.no_gear_change, StepStatus.done())


# --------------------------------------------------------------------------------------------- elevation
@dataclass(frozen=True)
class Elevation:
    """Ground elevation from the DEM [m] (``None`` without one), usable GPS altitude [m] and the eq 2.1 grade.

    ``source_name`` names the DEM that answered; ``error`` is the exception text of a failing source.
    """

    dem_m: FloatArray | None
    gps_altitude_m: FloatArray | None
    source_name: str | None
    error: str | None
    eq21_grade_rad: FloatArray
    eq21_source: str | None
    status: StepStatus


def elevation_step(rs: Resampled, flt: Filtered, pos: Position, elevation: ElevationLike, cfg: TripConfig) -> Elevation:
    """Query the elevation source along the route and compute eq 2.1 θ = Δh / (v t_s) (§2.2.3)."""
    n = rs.n
    dem: FloatArray | None = None
    name: str | None = None
    error: str | None = None
    if elevation is None:
        status = StepStatus.skipped(Reason.NO_ELEVATION_SOURCE, "no elevation source given")
    elif not pos.has_fix:
        status = StepStatus.skipped(Reason.NO_POSITION, "no GPS position to query the elevation source")
    else:
        assert pos.lat_deg is not None and pos.lon_deg is not None
        pos_ok = np.isfinite(pos.lat_deg) & np.isfinite(pos.lon_deg)
        dem = np.full(n, np.nan)
        label = repr(elevation)[:80]
        try:  # a missing raster or a failing plug-in source must not crash the trip; query only real fixes
            src = as_elevation_source(elevation)
            label = src.name
            dem[pos_ok] = src.elevation_m(pos.lat_deg[pos_ok], pos.lon_deg[pos_ok])
        except Exception as exc:  # noqa: BLE001 - reported in the step status and the summary
            dem[:] = np.nan
            error = f"{type(exc).__name__}: {exc}"
        if np.isfinite(dem).any():
            status = StepStatus.done()
            name = label
        else:
            dem = None
            why = error or "no data along the route"
            code = Reason.ELEVATION_SOURCE_FAILED if error else Reason.NO_ELEVATION_DATA
            status = StepStatus.skipped(code, f"elevation source {label!r}: {why}")
    gps_alt = rs.sig.get("altitude")
    if gps_alt is not None and not np.isfinite(gps_alt).any():
        gps_alt = None
    v = flt.speed_mps
    if dem is not None:
        eq21 = grade_eq21(dem, v, cfg.rate_hz, cfg.eq21_min_speed_mps, cfg.filter_cutoff_hz)
        eq21_source: str | None = "dem"
    elif gps_alt is not None:
        eq21 = grade_eq21(gps_alt, v, cfg.rate_hz, cfg.eq21_min_speed_mps, cfg.filter_cutoff_hz)
        eq21_source = "gps_altitude_fallback"
    else:
        eq21 = np.full(n, np.nan)
        eq21_source = None
    return Elevation(dem, gps_alt, name, error, eq21, eq21_source, status)


# --------------------------------------------------------------------------------------------- mass
def weighbridge_mass(raw: RawTrip, given_kg: float | None) -> float | None:
    """The departure mass from the weighbridge [kg]: ``given_kg``, else ``raw.meta``; ``None`` if unusable."""
    wb = given_kg
    if wb is None and raw.meta.get("weighbridge_mass_kg") is not None:
        try:
            wb = float(raw.meta["weighbridge_mass_kg"])  # type: ignore[arg-type]
        except (TypeError, ValueError):
            wb = None
    if wb is not None and not (math.isfinite(wb) and wb > 0):
        wb = None
    return wb


@dataclass(frozen=True)
class Mass:
    """Every mass estimate of the trip, the mass used per sample and its segments (§2.2.5, §5.2.1).

    Attributes
    ----------
    choice : the departure mass used, its method and the best improved estimate
        (:func:`~pipelines.trip.mass.select_mass`)
    eq22_kg, eq22_samples : thesis eq 2.2 log-normal median [kg] and its sample count (departure segment)
    ls, joint : least-squares and joint-ML fits of the departure segment (``None`` where not possible)
    segments : the trip's mass segments between detected mass changes, each with its mass, interval and
        method (:class:`~pipelines.trip.mass.MassSegment`); the first is the departure
    mass_kg, mass_lo_kg, mass_hi_kg : per sample, the mass used and its interval [kg] (NaN: unknown)
    mass_valid : samples before any detected mass change; change_t_s : its time [s]
    drive_force_n : wheel force from the engine torque, less the rotating parts' inertia [N]
    force_balance_ok : samples where the force balance holds (driving torque, known gear, no brake/shift)
    regressor : the force-balance estimator's specific force (``accelerometer`` | ``grade``) or ``None``
    reasons : why estimators could not run
    """

    choice: MassChoice
    eq22_kg: float | None
    eq22_samples: int | None
    ls: MassFit | None
    joint: MassFit | None
    mass_valid: BoolArray
    change_t_s: float | None
    drive_force_n: FloatArray
    force_balance_ok: BoolArray
    reasons: tuple[str, ...]
    status: StepStatus
    segments: tuple[MassSegment, ...] = ()
    mass_kg: FloatArray | None = None
    mass_lo_kg: FloatArray | None = None
    mass_hi_kg: FloatArray | None = None
    regressor: str | None = None

    @property
    def departure(self) -> MassSegment | None:
        return self.segments[0] if self.segments else None

    @property
    def per_sample_kg(self) -> FloatArray:
        """The mass used at each sample [kg] (segment-wise; the departure mass where segments are unknown)."""
        if self.mass_kg is None:
            return np.full(self.mass_valid.size, float(self.choice.mass_kg))
        return self.mass_kg


def _full_power(
    rs: Resampled, flt: Filtered, gears: Gears, truck: TruckSpec, cfg: TripConfig
) -> tuple[FloatArray, BoolArray] | None:
    """Rated power at the engine speed [W] and eq 2.2's full-power samples (§2.2.5), or ``None`` without pedal."""
    n, v = rs.n, flt.speed_mps
    if not (rs.has("engine_speed") and rs.has("accel_pedal") and rs.valid.any()):
        return None
    p_eng = full_load_power_w(rs.channel("engine_speed"), truck, cfg.mass_band)
    sel = full_power_mask(
        rs.channel("accel_pedal"),
        rs.channel("brake_switch") if rs.has("brake_switch") else np.zeros(n),
        rs.channel("cruise_active") if rs.has("cruise_active") else np.zeros(n),
        gears.no_gear_change,
        p_eng,
        pedal_threshold_pct=cfg.mass_pedal_pct,
        hold_s=cfg.mass_hold_s,
        rate_hz=cfg.rate_hz,
    )
    return p_eng, sel & rs.valid & (v > cfg.ls_min_speed_mps) & (gears.gear > 0)


def _eq22_departure(
    rs: Resampled,
    flt: Filtered,
    gears: Gears,
    grade_rad: FloatArray,
    mass_valid: BoolArray,
    truck: TruckSpec,
    cfg: TripConfig,
) -> tuple[float | None, int | None, str | None]:
    """Thesis eq 2.2 on the departure segment's full-power samples: log-normal median, count, or why not."""
    fp = _full_power(rs, flt, gears, truck, cfg)
    if fp is None:
        return None, None, "eq 2.2: needs engine_speed and accel_pedal"
    p_eng, sel = fp
    m22 = mass_eq22(p_eng, flt.speed_mps, flt.accel_mps2, grade_rad, truck, cfg.wind_mps)[sel & mass_valid]
    lo, hi = cfg.mass_bounds.eq22_sample_kg
    try:
        fit = fit_lognormal(m22[(m22 > lo) & (m22 < hi)])
    except ValueError:
        return None, None, "eq 2.2: too few full-power samples"
    return fit.median_kg, fit.n, None


def _specific_force(
    raw: RawTrip, rs: Resampled, flt: Filtered, prior: GradientEstimate
) -> tuple[FloatArray | None, FloatArray | None, str | None]:
    """The force-balance regressor z = a + g sin θ [m/s²], its 1-σ [m/s²] (``None``: small) and its label.

    The phone's longitudinal accelerometer measures z directly (no gradient needed); it is averaged onto the
    grid from all its samples (:func:`~pipelines.trip.resample.bin_mean_series`). Without it z is the
    kinematic acceleration plus g sin θ of the DEM / GPS-altitude gradient, with g σ_θ as its uncertainty.
    """
    s = raw.get("accel_long")
    if s is not None:
        z = bin_mean_series(s.t_s, to_si("accel_long", np.asarray(s.values, dtype=np.float64)), rs.t_s)
        z[~rs.valid] = np.nan
        if np.isfinite(z).sum() > 0.5 * max(int(rs.valid.sum()), 1):
            return z, None, "accelerometer"
    if prior.method == "none":
        return None, None, None
    z = flt.accel_mps2 + G_MPS2 * np.sin(prior.grade_rad)
    return z, G_MPS2 * prior.grade_std_rad, f"grade ({prior.method})"


def mass_step(
    raw: RawTrip,
    rs: Resampled,
    flt: Filtered,
    gears: Gears,
    elev: Elevation,
    prior: GradientEstimate,
    truck: TruckSpec,
    weighbridge_mass_kg: float | None,
    cfg: TripConfig,
) -> Mass:
    """Mass segments (changes from the FMS gross weight), a force-balance posterior per segment, then the policy.

    The departure segment also gets the thesis's eq 2.2 and the least-squares / joint-ML fits (figures kept
    for comparison). After a detected payload change the new segment's mass is its own posterior (the
    weighbridge only knew the departure mass), so the frame's forces use the mass the truck has.
    """
    n, rate, mm = rs.n, cfg.rate_hz, cfg.mass_model
    t, v, acc, valid = rs.t_s, flt.speed_mps, flt.accel_mps2, rs.valid
    gear, no_gc = gears.gear, gears.no_gear_change
    wb = weighbridge_mass(raw, weighbridge_mass_kg)
    gw = rs.sig.get("gross_weight")
    moving = valid & (v > cfg.stationary_speed_mps)
    changes = (
        mass_change_points(
            gw, moving, rate_hz=rate, window_s=cfg.mass_change_window_s, threshold=cfg.mass_change_threshold
        )
        if gw is not None
        else []
    )
    mass_valid = np.ones(n, dtype=bool)
    change_t_s = None
    if changes:
        mass_valid[changes[0][0] :] = False
        change_t_s = float(t[changes[0][0]])
    grade_for_mass = prior.grade_rad if prior.method != "none" else np.zeros(n)
    reasons: list[str] = []
    eq22_kg, eq22_n, why = _eq22_departure(rs, flt, gears, grade_for_mass, mass_valid, truck, cfg)
    if why:
        reasons.append(why)
    brake, clutch, torque = rs.channel("brake_switch"), rs.channel("clutch_switch"), rs.channel("engine_torque")
    F_drive = wheel_force_from_torque_n(torque, gear, truck)
    fb_ok = np.zeros(n, dtype=bool)
    ls = joint = None
    has_fb = rs.has("engine_torque") and gears.status.ok
    if has_fb:
        fb_ok = (
            valid
            & (gear > 0)
            & no_gc
            & (torque > cfg.ls_min_torque_pct)
            & (v > cfg.ls_min_speed_mps)
            & ~(brake > 0.5)
            & ~(clutch > 0.5)
        )
        if rs.has("retarder_torque"):
            fb_ok &= ~(np.abs(rs.sig["retarder_torque"]) > 0.5)
        if cfg.rotating_inertia:
            F_drive = F_drive - rotating_mass_kg(gear, truck) * acc  # force left for the truck's own mass
        y, phi = mass_regression_terms(F_drive, v, acc, grade_for_mass, truck)
        try:
            ls = fit_mass_least_squares(y, phi, fb_ok & mass_valid, block=max(round(rate), 1))
        except ValueError:
            reasons.append("least squares: too few suitable samples")
        if elev.dem_m is not None or elev.gps_altitude_m is not None:
            ll = fusion_loglik_fn(
                t, flt.distance_m, dem_elevation_m=elev.dem_m, gps_altitude_m=elev.gps_altitude_m, params=cfg.fusion
            )
            try:
                joint = fit_mass_joint(F_drive, v, acc, fb_ok & mass_valid, ll, truck)
            except ValueError:
                reasons.append("joint ML: too few force-balance samples")
        else:
            reasons.append("joint ML: needs an elevation source or GPS altitude")
    else:
        reasons.append("force balance (least squares, joint ML, posterior): needs engine_torque and identified gears")
    z, z_std, regressor = _specific_force(raw, rs, flt, prior) if has_fb else (None, None, None)
    if regressor is not None and regressor != "accelerometer":  # calibrated separately (MassModel docstring)
        infl = mm.se_inflation_grade_dem if "dem" in prior.method else mm.se_inflation_grade_gps
        mm = replace(mm, se_inflation=infl)
    if has_fb and z is None:
        reasons.append("force-balance posterior: needs the phone accelerometer, an elevation source or GPS altitude")
    heading = rs.sig.get("bearing")
    # eq 2.2's full-power samples can join the posterior where the gradient comes from a DEM (with GPS
    # altitude alone its error on a climb is a bias common to all clusters, which their scatter does not show)
    full_power = None
    if mm.eq22_in_posterior:  # off by default (MassModel docstring)
        full_power = _full_power(rs, flt, gears, truck, cfg) if "dem" in prior.method else None
        if full_power is None:
            reasons.append("eq 2.2 in the posterior: needs pedal, engine speed and a DEM gradient")
    bounds = [0, *(c for c, _ in changes), n]
    settled = [0, *(s for _, s in changes)]
    segments: list[MassSegment] = []
    mass_kg = np.full(n, np.nan)
    lo_kg = np.full(n, np.nan)
    hi_kg = np.full(n, np.nan)
    choice = None
    for k in range(len(bounds) - 1):
        i0, i_set, i1 = bounds[k], min(settled[k], bounds[k + 1]), bounds[k + 1]
        seg = np.zeros(n, dtype=bool)
        seg[i_set:i1] = True
        lik = None
        if z is not None:
            try:
                lik = fit_mass_force_balance(
                    F_drive,
                    v,
                    z,
                    fb_ok & seg,
                    truck,
                    heading_deg=heading,
                    specific_force_std_mps2=z_std,
                    regressor=regressor or "",
                    rate_hz=rate,
                    model=mm,
                )
            except ValueError as exc:
                reasons.append(f"force-balance posterior (segment {k}): {exc}")
        pr = fms_mass_prior(gw, seg, rate_hz=rate, model=mm) if gw is not None else None
        l22 = None
        if full_power is not None and lik is not None:
            try:
                l22 = fit_mass_eq22_likelihood(
                    full_power[0],
                    v,
                    acc,
                    grade_for_mass,
                    full_power[1] & seg,
                    truck,
                    sample_bounds_kg=cfg.mass_bounds.eq22_sample_kg,
                    wind_mps=cfg.wind_mps,
                    rate_hz=rate,
                    model=mm,
                )
            except ValueError as exc:
                reasons.append(f"eq 2.2 in the posterior (segment {k}): {exc}")
        # the posterior; with too few force-balance samples it is the FMS prior alone (an honest, wide interval)
        post = mass_posterior(lik, pr, eq22=l22, model=mm) if lik is not None or pr is not None else None
        if lik is None:
            post_method = MassMethod.FMS_GROSS_WEIGHT.value
        else:
            post_method = MassMethod.POSTERIOR.value if pr is not None else MassMethod.FORCE_BALANCE.value
        ch = select_mass(
            weighbridge_kg=wb if k == 0 else None,
            improved=[(post_method, post)] + ([("joint_ml", joint), ("least_squares", ls)] if k == 0 else []),
            eq22_kg=eq22_kg if k == 0 else None,
            fms_kg=pr.mean_kg if pr is not None else None,
            nominal_kg=truck.mass_kg if k == 0 or choice is None else choice.mass_kg,
            bounds=cfg.mass_bounds,
        )
        if k == 0:
            choice = ch
        ci = _segment_interval(ch, wb, pr, mm)
        segments.append(MassSegment(i0, i_set, i1, ch.mass_kg, ci, ch.method, post, lik, pr, l22))
        mass_kg[i0:i1] = ch.mass_kg
        if ci is not None:
            lo_kg[i0:i1], hi_kg[i0:i1] = ci
    assert choice is not None
    if choice.measured:
        status = StepStatus.done()
    else:
        status = StepStatus.skipped(Reason.ASSUMED_VALUE, "; ".join(reasons) + f" — using {choice.method} mass")
    return Mass(
        choice,
        eq22_kg,
        eq22_n,
        ls,
        joint,
        mass_valid,
        change_t_s,
        F_drive,
        fb_ok,
        tuple(reasons),
        status,
        tuple(segments),
        mass_kg,
        lo_kg,
        hi_kg,
        regressor,
    )


def _segment_interval(
    ch: MassChoice, wb: float | None, prior: MassPrior | None, mm: MassModel
) -> tuple[float, float] | None:
    """The 95 % interval of a segment's mass used [kg]: the posterior's, the weighbridge's tolerance, the prior's."""
    if ch.method == MassMethod.WEIGHBRIDGE and wb is not None:
        return (wb * (1 - mm.weighbridge_rel), wb * (1 + mm.weighbridge_rel))
    if ch.improved is not None and ch.method == ch.improved_method:
        return ch.improved.ci_kg
    if ch.method == MassMethod.FMS_GROSS_WEIGHT and prior is not None:
        return (prior.mean_kg - 1.96 * prior.std_kg, prior.mean_kg + 1.96 * prior.std_kg)
    return None


# --------------------------------------------------------------------------------------------- gradient
@dataclass(frozen=True)
class Gradient:
    """Fused road gradient θ [rad] and its 1-σ [rad] (§2.2.3 + §5.2.2)."""

    grade_rad: FloatArray
    grade_std_rad: FloatArray
    method: str
    status: StepStatus


def gradient_prior(rs: Resampled, flt: Filtered, elev: Elevation, cfg: TripConfig) -> GradientEstimate:
    """The gradient from DEM and GPS altitude alone (before the mass is known): the mass estimators' prior."""
    return fuse_gradient(
        rs.t_s, flt.distance_m, dem_elevation_m=elev.dem_m, gps_altitude_m=elev.gps_altitude_m, params=cfg.fusion
    )


def gradient_step(
    rs: Resampled, flt: Filtered, elev: Elevation, mass: Mass, truck: TruckSpec, cfg: TripConfig
) -> Gradient:
    """Kalman fusion of DEM, GPS altitude and the force-balance gradient at the chosen mass."""
    n = rs.n
    fb = None
    if mass.force_balance_ok.any():
        fb = np.where(
            mass.force_balance_ok,
            force_balance_grade(
                mass.drive_force_n,
                flt.accel_mps2,
                aero_force_n(flt.speed_mps, truck.cda_m2),
                mass.per_sample_kg,
                truck.crr,
            ),
            np.nan,
        )
    fused = fuse_gradient(
        rs.t_s,
        flt.distance_m,
        dem_elevation_m=elev.dem_m,
        gps_altitude_m=elev.gps_altitude_m,
        fb_grade_rad=fb,
        params=cfg.fusion,
    )
    if fused.method == "none":
        return Gradient(
            np.zeros(n),
            np.full(n, np.nan),
            fused.method,
            StepStatus.skipped(
                Reason.NO_SIGNAL, "no elevation source, GPS altitude or engine torque; gradient set to 0"
            ),
        )
    return Gradient(fused.grade_rad, fused.grade_std_rad, fused.method, StepStatus.done())


# --------------------------------------------------------------------------------------------- traction
@dataclass(frozen=True)
class Traction:
    """Force balance of §2.2.6 (inertia + gradient + aero + rolling) at the chosen mass."""

    forces: TractionForces
    status: StepStatus


def traction_step(rs: Resampled, flt: Filtered, grad: Gradient, mass: Mass, truck: TruckSpec) -> Traction:
    tf = traction_forces(flt.speed_mps, flt.accel_mps2, grad.grade_rad, mass.per_sample_kg, truck)
    status = StepStatus.done() if rs.valid.any() else StepStatus.skipped(Reason.NO_SPEED, "no valid speed samples")
    return Traction(tf, status)


# --------------------------------------------------------------------------------------------- segments
@dataclass(frozen=True)
class Segments:
    """Douglas-Peucker speed segments with their Group A state (§2.3.1, Table 2-5)."""

    table: pd.DataFrame
    status: StepStatus


def segmentation_step(rs: Resampled, flt: Filtered, cfg: TripConfig) -> Segments:
    t, v = rs.t_s, flt.speed_mps
    seg_frames = []
    for a, b in valid_runs(rs.valid & np.isfinite(v)):  # per gap-free run (few)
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
    status = (
        StepStatus.done()
        if len(segments)
        else StepStatus.skipped(Reason.NO_SEGMENTS, "no gap-free run of at least 2 speed samples")
    )
    return Segments(segments, status)


# --------------------------------------------------------------------------------------------- states
@dataclass(frozen=True)
class States:
    """Group A/B state per sample and their shares (Tables 2-5/2-6, Figs 2-31/2-32)."""

    state_a: pd.Categorical
    state_b: pd.Categorical
    engine_on: BoolArray
    engine_on_source: str
    shares_a: dict[str, dict[str, float]]
    shares_b: dict[str, dict[str, float]]
    status: StepStatus


def states_step(rs: Resampled, flt: Filtered, seg: Segments, cfg: TripConfig) -> States:
    n, v, valid = rs.n, flt.speed_mps, rs.valid
    st_a = state_a_per_sample(n, seg.table, v, cfg.stationary_speed_mps)
    a_codes = np.asarray(st_a.codes)
    moving = valid & (a_codes != STATES_A.index("")) & (a_codes != STATES_A.index(StateA.STATIONARY.value))
    st_b = state_b_per_sample(
        rs.channel("brake_switch"),
        rs.channel("cruise_active"),
        rs.channel("accel_pedal"),
        moving,
        cfg.pedal_threshold_pct,
    )
    if rs.has("engine_speed"):
        engine_on = rs.sig["engine_speed"] > cfg.engine_on_speed_radps
        on_src = "engine_speed"
    elif rs.has("ignition"):
        engine_on = rs.sig["ignition"] > 0.5
        on_src = "ignition"
    else:
        engine_on = valid.copy()
        on_src = "valid_speed"
    shares_a = state_shares(st_a, engine_on & valid, v, [s.value for s in StateA], cfg.rate_hz)
    shares_b = state_shares(st_b, moving, v, [s.value for s in StateB], cfg.rate_hz)
    if not len(seg.table):
        status = StepStatus.skipped(Reason.NO_SEGMENTS, "no segments")
    elif not rs.has("accel_pedal"):
        status = StepStatus.done("group B without pedal: accelerator/coasting unknown", Reason.NO_SIGNAL)
    else:
        status = StepStatus.done()
    return States(st_a, st_b, engine_on, on_src, shares_a, shares_b, status)


# --------------------------------------------------------------------------------------------- junctions
@dataclass(frozen=True)
class Junctions:
    """Junction and roundabout events (§2.3.2), columns :data:`~pipelines.trip.junctions.JUNCTION_COLUMNS`.

    ``method`` is ``map`` (matched to ``map_name``) or ``lateral_dynamics`` (no map: thesis detectors, bends
    rejected); ``no_map`` says why no map was used (``None`` when one was).
    """

    events: pd.DataFrame
    method: str | None
    map_name: str | None
    no_map: Missing | None
    status: StepStatus
    #: per grid sample the OSM speed limit of the matched way [m/s] (NaN: not matched) and whether it is a
    #: ``maxspeed`` tag (else the highway-class default); ``None`` without a map
    speed_limit_mps: FloatArray | None = None
    speed_limit_tagged: npt.NDArray[np.bool_] | None = None


#: a map is used when at least this share of the trip's fixes lies on it
MIN_MAP_COVER = 0.5


def junctions_step(rs: Resampled, flt: Filtered, pos: Position, road_map: RoadMap | None, cfg: TripConfig) -> Junctions:
    """Junctions from the road map where one covers the trip, else from the lateral dynamics (§2.3.2)."""
    a_lat = flt.accel_lat_mps2
    if a_lat is None and not pos.has_fix:
        return Junctions(
            empty_events(),
            None,
            None,
            None,
            StepStatus.skipped(Reason.NO_SIGNAL, "no lateral acceleration and no GPS position"),
        )
    no_map: Missing | None
    if road_map is None:
        no_map = Missing(
            Reason.NO_MAP,
            "no road map given: junctions from lateral dynamics only (bends rejected); straight-over crossings "
            "and mini-roundabouts are not found",
        )
    elif not pos.has_fix:
        no_map = Missing(Reason.NO_POSITION, f"no GPS position to match to the map {road_map.name}")
    else:
        assert pos.lat_deg is not None and pos.lon_deg is not None
        cover = road_map.covers(pos.lat_deg, pos.lon_deg)
        no_map = (
            None
            if cover >= MIN_MAP_COVER
            else Missing(
                Reason.MAP_NOT_COVERING, f"the map {road_map.name} covers {100 * cover:.0f} % of the trip's fixes"
            )
        )
    if no_map is None:
        assert road_map is not None and pos.lat_deg is not None and pos.lon_deg is not None
        try:
            mp = match_grid(road_map, rs.t_s, pos.lat_deg, pos.lon_deg, flt.distance_m, cfg.rate_hz, cfg.map_match)
            limit, tagged = speed_limit_on_grid(road_map, mp, rs.t_s)
            events = junctions_on_map(
                road_map,
                rs.t_s,
                flt.speed_mps,
                pos.lat_deg,
                pos.lon_deg,
                distance_m=flt.distance_m,
                accel_lat_mps2=a_lat,
                heading_deg=rs.sig.get("bearing"),
                rate_hz=cfg.rate_hz,
                params=cfg.junctions,
                match=cfg.map_match,
                matched=mp,
            )
        except Exception as exc:  # noqa: BLE001 - a map-matching failure falls back to the lateral detectors
            no_map = Missing(Reason.STEP_ERROR, f"map matching failed ({type(exc).__name__}: {exc})")
        else:
            return Junctions(
                events,
                "map",
                road_map.name,
                None,
                StepStatus.done(f"map-matched to {road_map.name}"),
                limit,
                tagged,
            )
    events = detect_junctions(
        rs.t_s,
        flt.speed_mps,
        accel_lat_mps2=a_lat,
        lat_deg=pos.lat_deg if pos.has_fix else None,
        lon_deg=pos.lon_deg if pos.has_fix else None,
        heading_deg=rs.sig.get("bearing") if pos.has_fix else None,
        rate_hz=cfg.rate_hz,
        params=cfg.junctions,
    )
    if a_lat is not None and pos.has_fix:
        status = StepStatus.done(no_map.detail, no_map.reason)
    elif pos.has_fix:
        status = StepStatus.done(f"GPS curvature only; {no_map.detail}", no_map.reason)
    else:
        status = StepStatus.done(f"accelerometer only; {no_map.detail}", no_map.reason)
    return Junctions(events, "lateral_dynamics", None, no_map, status)


# --------------------------------------------------------------------------------------------- totals
@dataclass(frozen=True)
class Totals:
    """Trip totals: duration, valid and engine-on time [s], distance [m] and fuel [L] with their sources."""

    duration_s: float
    valid_s: float
    engine_on_s: float
    distance_m: float
    distance_source: str
    fuel_used_cum_l: FloatArray
    fuel_source: str | None
    fuel_used_l: float | None
    l_per_100km: float | None


def totals_step(rs: Resampled, flt: Filtered, states: States, cfg: TripConfig) -> Totals:
    n, t, dt = rs.n, rs.t_s, 1.0 / cfg.rate_hz
    dist_hr = rs.sig.get("distance_hr")
    if dist_hr is not None and np.isfinite(dist_hr).sum() >= 2:
        d_fin = dist_hr[np.isfinite(dist_hr)]
        distance_m, distance_source = float(d_fin[-1] - d_fin[0]), "distance_hr"
    else:
        distance_m, distance_source = (float(flt.distance_m[-1]) if n else 0.0), "speed_integral"
    fuel_cum = np.full(n, np.nan)
    fuel_source: str | None = None
    for name in ("fuel_used_hr", "fuel_used_lowres"):
        f = rs.sig.get(name)
        if f is not None and np.isfinite(f).any():
            fuel_cum = f - f[np.isfinite(f)][0]
            fuel_source = name
            break
    else:
        if rs.has("fuel_rate"):
            fuel_cum = cumtrapz(rs.sig["fuel_rate"], cfg.rate_hz) / 3600.0
            fuel_source = "fuel_rate_integral"
    fin = fuel_cum[np.isfinite(fuel_cum)]
    fuel_l = float(fin[-1]) if fin.size else None
    l100 = (fuel_l / distance_m * 1e5) if fuel_l is not None and distance_m > 100 else None
    return Totals(
        float(t[-1] - t[0]) if n else 0.0,
        float(rs.valid.sum() * dt),
        float(np.count_nonzero(states.engine_on) * dt),
        distance_m,
        distance_source,
        fuel_cum,
        fuel_source,
        fuel_l,
        l100,
    )
