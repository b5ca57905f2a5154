"""Per-trip flow: the composition of the trip steps that the worker, the CLI and the batch runner call.

:func:`run_trip` turns one :class:`~pipelines.tripdata.RawTrip` into a :class:`TripResult` — the 20 Hz
frame of :mod:`pipelines.columns`, a :class:`TripSummary`, Douglas-Peucker segments, Group A/B state
shares and junction events — following thesis §2.2–2.3. It is a sequence of named steps
(:mod:`pipelines.tripsteps`), each returning a typed result with a :class:`~pipelines.status.StepStatus`;
missing signals, NaNs, clock jumps, duplicated timestamps or a single sample never raise. Every result
that could not be measured is listed in ``summary.missing`` with a :class:`~pipelines.status.Reason`.
Thresholds live in one frozen :class:`TripConfig` with thesis defaults.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines import columns as C
from pipelines.jsonsafe import json_clean
from pipelines.roadmap import RoadMap
from pipelines.status import Missing, Reason, StepStatus
from pipelines.trip.elevation import ElevationSource
from pipelines.trip.wheel_speed import wheel_speed_scale
from pipelines.tripdata import RawTrip
from pipelines.tripsteps import (
    Elevation,
    Filtered,
    Gears,
    Gradient,
    Junctions,
    Mass,
    Resampled,
    Segments,
    States,
    Totals,
    Traction,
    TripConfig,
    elevation_step,
    filter_step,
    gears_step,
    gradient_prior,
    gradient_step,
    junctions_step,
    mass_step,
    position_of,
    resample_step,
    segmentation_step,
    states_step,
    totals_step,
    traction_step,
)
from pipelines.truck import TruckSpec

FloatArray = npt.NDArray[np.float64]

#: the frame columns, in the order of :mod:`pipelines.columns`
FRAME_COLUMNS: tuple[str, ...] = tuple(v for k, v in vars(C).items() if k.isupper() and isinstance(v, str))
SEGMENT_COLUMNS = ("t_start_s", "t_end_s", "v_start", "v_end", "mean_accel_mps2", "state_a")


#: summary fields left out of the JSON form when ``None`` (they only exist when the step had something to say)
_OPTIONAL_KEYS = frozenset({"elevation_error", "elevation_source", "eq22_samples", "bbox_deg", "wheel_speed_scale"})


@dataclass(frozen=True)
class TripSummary:
    """The trip's facts (SI units), each with its source; what is not measured is in ``missing``.

    It reads like the persisted summary dict too (``summary["mass_kg"]``, ``summary.get(...)``), so the
    stored JSON (:meth:`to_dict`) keeps one shape for readers of earlier results.

    Attributes
    ----------
    distance_m, distance_source : trip distance [m] from ``distance_hr`` or the speed integral
    duration_s, valid_s, engine_on_s, engine_on_source : times [s] and where engine-on came from
    fuel_used_l, l_per_100km, fuel_source : fuel [L], consumption [L/100 km] and their source (``None`` with
        a ``missing["fuel"]`` entry when no fuel signal was logged)
    mass_kg, mass_method : the mass used for the force balance [kg] and where it came from (weighbridge |
        joint_ml | least_squares | eq2.2 | fms_gross_weight | nominal)
    mass_ci_kg : 95 % interval of the improved estimate [kg]; improved_mass_kg / improved_mass_method: it
    eq22_mass_kg, eq22_samples : thesis eq 2.2 log-normal median [kg] and its sample count
    ls_mass_kg, ls_mass_ci_kg, joint_mass_kg, joint_mass_ci_kg : the least-squares and joint-ML fits [kg]
    mass_change_t_s : time of the first detected mass change [s]
    fb_mass_kg, fb_mass_ci_kg : the departure segment's force-balance likelihood alone (no prior) [kg]
    fms_mass_kg : mean FMS gross weight of the departure segment (the prior's mean) [kg]
    mass_regressor : specific force of the force-balance estimator (``accelerometer`` | ``grade (…)``)
    mass_segments : [{t_start_s, t_end_s, mass_kg, ci_kg, method}] — the mass used between detected mass
        changes (the first is the departure; after a payload drop the frame's forces use the next one)
    gaps : logger outages of the speed signal [{t_start_s, t_end_s}]
    gradient_method, grade_eq21_available, eq21_source (dem | gps_altitude_fallback), elevation_source,
        elevation_error : how the gradient was found
    speed_source, gear_changes (``None`` when gears were not identified), segment_count, junction_count, n_samples
    junction_method, junction_map : ``map`` (matched to the named map) or ``lateral_dynamics`` (no map)
    bbox_deg : [lat_min, lon_min, lat_max, lon_max] of the GPS fixes [deg] (absent without GPS)
    wheel_speed_scale : GPS / wheel-speed ratio over steady driving (the tyre's scale error; estimated, absent
        without both speeds; :mod:`pipelines.trip.wheel_speed`), applied to the harsh-event thresholds
    missing : result → {reason (a :class:`~pipelines.status.Reason` code), detail}
    """

    speed_source: str | None
    gaps: list[dict[str, float]]
    gear_changes: int | None
    eq21_source: str | None
    mass_change_t_s: float | None
    eq22_mass_kg: float | None
    ls_mass_kg: float | None
    joint_mass_kg: float | None
    joint_mass_ci_kg: list[float] | None
    ls_mass_ci_kg: list[float] | None
    improved_mass_kg: float | None
    improved_mass_method: str | None
    mass_ci_kg: list[float] | None
    mass_kg: float
    mass_method: str
    gradient_method: str
    grade_eq21_available: bool
    duration_s: float
    valid_s: float
    engine_on_s: float
    engine_on_source: str
    distance_m: float
    distance_source: str
    fuel_source: str | None
    fuel_used_l: float | None
    l_per_100km: float | None
    n_samples: int
    segment_count: int
    junction_count: int
    missing: dict[str, Missing]
    junction_method: str | None
    junction_map: str | None
    elevation_source: str | None = None
    elevation_error: str | None = None
    eq22_samples: int | None = None
    fb_mass_kg: float | None = None
    fb_mass_ci_kg: list[float] | None = None
    fms_mass_kg: float | None = None
    mass_regressor: str | None = None
    mass_segments: list[dict[str, Any]] = field(default_factory=list)
    bbox_deg: list[float] | None = None
    wheel_speed_scale: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (the shape persisted as ``trip_results.summary``)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _OPTIONAL_KEYS and v is None:
                continue
            out[f.name] = {k: m.to_dict() for k, m in v.items()} if f.name == "missing" else v
        return out

    # read-only mapping access, as for the persisted dict
    def __getitem__(self, key: str) -> Any:
        if key not in self:
            raise KeyError(key)
        return self.to_dict()[key] if key == "missing" else getattr(self, key)

    def get(self, key: str, default: Any = None) -> Any:
        try:
            return self[key]
        except KeyError:
            return default

    def __contains__(self, key: object) -> bool:
        if not isinstance(key, str) or key not in _FIELD_NAMES:
            return False
        return not (key in _OPTIONAL_KEYS and getattr(self, key) is None)

    def keys(self) -> Iterator[str]:
        return iter(self.to_dict())


_FIELD_NAMES = frozenset(f.name for f in fields(TripSummary))


@dataclass(frozen=True)
class TripResult:
    """Everything the per-trip flow produces (see the module docstring and ``pipelines.columns``).

    Attributes
    ----------
    frame : the 20 Hz frame, exactly the columns of :mod:`pipelines.columns` (states as categoricals)
    summary : :class:`TripSummary`
    status : step → :class:`~pipelines.status.StepStatus`
    segments : Douglas-Peucker segments: i_start, i_end, t_start_s, t_end_s, v_start, v_end, mean_accel_mps2, state_a
    state_a, state_b : state → {seconds, share, distance_m}; Group A shares of engine-on time, Group B of
        non-stationary time (thesis Figs 2-31/2-32)
    junctions : t_s, lat_deg, lon_deg, speed_mps, kind, peak_lat_accel, min_radius_m, detector, t_start_s,
        t_end_s, turn_deg
    """

    frame: pd.DataFrame
    summary: TripSummary
    status: Mapping[str, StepStatus]
    segments: pd.DataFrame
    state_a: dict[str, dict[str, float]]
    state_b: dict[str, dict[str, float]]
    junctions: pd.DataFrame

    @property
    def steps(self) -> dict[str, str]:
        """Step → one-line status (``"ok"``, ``"ok (…)"``, ``"skipped: <reason>"``, ``"failed: <reason>"``)."""
        return {k: s.label for k, s in self.status.items()}

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable results (no frame): NaN/inf become ``None``, numpy scalars become Python ones."""
        return json_clean(
            {
                "summary": self.summary.to_dict(),
                "steps": self.steps,
                "segments": self.segments.loc[:, list(SEGMENT_COLUMNS)].to_dict(orient="records"),
                "segment_count": len(self.segments),
                "state_a": self.state_a,
                "state_b": self.state_b,
                "junctions": self.junctions.to_dict(orient="records"),
            }
        )


def track_bbox_deg(lat_deg: FloatArray, lon_deg: FloatArray) -> list[float] | None:
    """``[lat_min, lon_min, lat_max, lon_max]`` [deg] of the trip's GPS fixes, None without GPS: where the
    trip went, so a new geofence re-matches only the trips that pass near it."""
    ok = np.isfinite(lat_deg) & np.isfinite(lon_deg)
    if not ok.any():
        return None
    la, lo = lat_deg[ok], lon_deg[ok]
    return [float(la.min()), float(lo.min()), float(la.max()), float(lo.max())]


def run_trip(
    raw: RawTrip,
    truck: TruckSpec,
    *,
    elevation: ElevationSource | Callable[[FloatArray, FloatArray], npt.ArrayLike] | None = None,
    weighbridge_mass_kg: float | None = None,
    road_map: RoadMap | None = None,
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
    road_map : the road map of the region (:func:`~pipelines.roadmap.load_road_map`): junctions are then
        found by matching the trace to it; without one (or where it does not cover the trip) they come from
        the lateral dynamics and ``summary.missing["junction_map"]`` says so
    config : thresholds

    Returns
    -------
    :class:`TripResult`. Never raises for bad data: failed/missing inputs are reported in ``status``.
    """
    cfg = config
    rs = resample_step(raw, cfg)
    flt = filter_step(rs, cfg)
    pos = position_of(rs)
    gears = gears_step(rs, flt, truck, cfg)
    elev = elevation_step(rs, flt, pos, elevation, cfg)
    mass = mass_step(raw, rs, flt, gears, elev, gradient_prior(rs, flt, elev, cfg), truck, weighbridge_mass_kg, cfg)
    grad = gradient_step(rs, flt, elev, mass, truck, cfg)
    traction = traction_step(rs, flt, grad, mass, truck)
    seg = segmentation_step(rs, flt, cfg)
    states = states_step(rs, flt, seg, cfg)
    junctions = junctions_step(rs, flt, pos, road_map, cfg)
    totals = totals_step(rs, flt, states, cfg)
    status = {
        "resample": rs.status,
        "filter": flt.status,
        "gears": gears.status,
        "elevation": elev.status,
        "mass": mass.status,
        "gradient": grad.status,
        "traction": traction.status,
        "segmentation": seg.status,
        "states": states.status,
        "junctions": junctions.status,
    }
    summary = _summary(rs, gears, elev, mass, grad, seg, states, junctions, totals, status)
    frame = _frame(rs, flt, gears, mass, grad, traction, states, totals, junctions)
    return TripResult(frame, summary, status, seg.table, states.shares_a, states.shares_b, junctions.events)


#: result key in ``summary.missing`` → the raw signal it needs (a report figure from it is "not measured"
#: for a trip without the signal: pedal shares, cruise use, braking, fuel rate per band, PTO time)
SIGNAL_RESULTS: dict[str, str] = {
    "pedal": "accel_pedal",
    "cruise": "cruise_active",
    "brake": "brake_switch",
    "fuel_rate": "fuel_rate",
    "pto": "pto_state",
    "engine_torque": "engine_torque",
}


def missing_results(
    status: Mapping[str, StepStatus], totals: Totals, logged: Iterable[str] | None = None
) -> dict[str, Missing]:
    """Every result that is not measured, with its reason: skipped/failed steps, steps done only in part (a
    qualifier with a reason: Group B without pedal, junctions without a map), fuel without a signal, and
    (given the ``logged`` signal names) each :data:`SIGNAL_RESULTS` signal the trip did not log."""
    out = {k: Missing(s.reason or Reason.STEP_ERROR, s.detail) for k, s in status.items() if not s.ok}
    if logged is not None:
        have = set(logged)
        out.update(
            {
                k: Missing(Reason.NO_SIGNAL, f"no {sig} signal logged")
                for k, sig in SIGNAL_RESULTS.items()
                if sig not in have
            }
        )
    out.update({k: Missing(s.reason, s.detail) for k, s in status.items() if s.ok and s.reason is not None})
    if totals.fuel_used_l is None:
        if totals.fuel_source is None:
            out["fuel"] = Missing(Reason.NO_SIGNAL, "no fuel_used_hr, fuel_used_lowres or fuel_rate signal")
        else:
            out["fuel"] = Missing(Reason.TOO_FEW_SAMPLES, f"{totals.fuel_source} has no finite sample")
    return out


def _ci(fit: Any) -> list[float] | None:
    return list(fit.ci_kg) if fit is not None else None


def _summary(
    rs: Resampled,
    gears: Gears,
    elev: Elevation,
    mass: Mass,
    grad: Gradient,
    seg: Segments,
    states: States,
    junctions: Junctions,
    totals: Totals,
    status: Mapping[str, StepStatus],
) -> TripSummary:
    ch = mass.choice
    dep = mass.departure
    fb = dep.likelihood.mass_fit() if dep is not None and dep.likelihood is not None else None
    return TripSummary(
        speed_source=rs.speed_source,
        gaps=rs.gaps,
        gear_changes=int(gears.gear_change.sum()) if gears.status.ok else None,  # not 0 when not identified
        eq21_source=elev.eq21_source,
        mass_change_t_s=mass.change_t_s,
        eq22_mass_kg=mass.eq22_kg,
        ls_mass_kg=mass.ls.mass_kg if mass.ls else None,
        joint_mass_kg=mass.joint.mass_kg if mass.joint else None,
        joint_mass_ci_kg=_ci(mass.joint),
        ls_mass_ci_kg=_ci(mass.ls),
        improved_mass_kg=ch.improved.mass_kg if ch.improved else None,
        improved_mass_method=ch.improved_method,
        mass_ci_kg=_ci(ch.improved),
        mass_kg=float(ch.mass_kg),
        mass_method=ch.method,
        gradient_method=grad.method,
        grade_eq21_available=bool(np.isfinite(elev.eq21_grade_rad).any()),
        duration_s=totals.duration_s,
        valid_s=totals.valid_s,
        engine_on_s=totals.engine_on_s,
        engine_on_source=states.engine_on_source,
        distance_m=totals.distance_m,
        distance_source=totals.distance_source,
        fuel_source=totals.fuel_source,
        fuel_used_l=totals.fuel_used_l,
        l_per_100km=totals.l_per_100km,
        n_samples=rs.n,
        segment_count=len(seg.table),
        junction_count=len(junctions.events),
        missing=missing_results(status, totals, rs.sig.keys()),
        junction_method=junctions.method,
        junction_map=junctions.map_name,
        elevation_source=elev.source_name,
        elevation_error=elev.error,
        eq22_samples=mass.eq22_samples,
        fb_mass_kg=fb.mass_kg if fb is not None and math.isfinite(fb.mass_kg) else None,
        fb_mass_ci_kg=_ci(fb) if fb is not None and math.isfinite(fb.mass_kg) else None,
        fms_mass_kg=dep.prior.mean_kg if dep is not None and dep.prior is not None else None,
        bbox_deg=track_bbox_deg(rs.channel("latitude"), rs.channel("longitude")),
        wheel_speed_scale=(
            wheel_speed_scale(rs.speed_raw_mps, rs.channel("gps_speed"), _grid_rate_hz(rs.t_s))
            if rs.speed_source == "wheel_speed" and rs.has("gps_speed")
            else None
        ),
        mass_regressor=mass.regressor,
        mass_segments=[
            {
                "t_start_s": float(rs.t_s[sg.i_start]),
                "t_end_s": float(rs.t_s[sg.i_end - 1]),
                "mass_kg": float(sg.mass_kg),
                "ci_kg": list(sg.ci_kg) if sg.ci_kg is not None else None,
                "method": sg.method,
            }
            for sg in mass.segments
            if sg.i_end > sg.i_start
        ],
    )


def _grid_rate_hz(t_s: FloatArray) -> float:
    return float(1.0 / (t_s[1] - t_s[0])) if t_s.size > 1 and t_s[1] > t_s[0] else 20.0


def _pto_engaged(state: FloatArray) -> FloatArray:
    """1.0 where the FMS PTO governor state (SPN 976) is an engaged state, 0.0 for off (0) or standby (3, 4),
    NaN where the signal is not available."""
    engaged = (state >= 0.5) & (np.abs(state - 3.0) > 0.5) & (np.abs(state - 4.0) > 0.5)
    return np.where(np.isfinite(state), engaged.astype(np.float64), np.nan)


def _frame(
    rs: Resampled,
    flt: Filtered,
    gears: Gears,
    mass: Mass,
    grad: Gradient,
    traction: Traction,
    states: States,
    totals: Totals,
    junctions: Junctions | None = None,
) -> pd.DataFrame:
    n = rs.n
    limit = junctions.speed_limit_mps if junctions is not None else None
    tagged = junctions.speed_limit_tagged if junctions is not None else None
    tf = traction.forces
    return pd.DataFrame(
        {
            C.T_S: rs.t_s,
            C.VALID: rs.valid,
            C.SPEED_MPS: flt.speed_mps,
            C.SPEED_RAW_MPS: rs.speed_raw_mps,
            C.ACCEL_MPS2: flt.accel_mps2,
            C.DISTANCE_M: flt.distance_m,
            C.PEDAL_PCT: rs.channel("accel_pedal"),
            C.BRAKE: rs.channel("brake_switch") > 0.5,
            C.CRUISE: rs.channel("cruise_active") > 0.5,
            C.CLUTCH: rs.channel("clutch_switch") > 0.5,
            C.ENGINE_SPEED_RADPS: rs.channel("engine_speed"),
            C.ENGINE_TORQUE_PCT: rs.channel("engine_torque"),
            C.FUEL_RATE_LPH: rs.channel("fuel_rate"),
            C.FUEL_USED_L: totals.fuel_used_cum_l,
            C.GEAR: gears.gear,
            C.GEAR_CHANGE: gears.gear_change,
            C.NO_GEAR_CHANGE_2S: gears.no_gear_change,
            C.GRADE_RAD: grad.grade_rad,
            C.GRADE_STD_RAD: grad.grade_std_rad,
            C.MASS_KG: mass.per_sample_kg,
            C.MASS_LO_KG: mass.mass_lo_kg if mass.mass_lo_kg is not None else np.full(n, np.nan),
            C.MASS_HI_KG: mass.mass_hi_kg if mass.mass_hi_kg is not None else np.full(n, np.nan),
            C.MASS_VALID: mass.mass_valid,
            C.TRACTION_FORCE_N: tf.traction_n,
            C.F_INERTIA_N: tf.inertia_n,
            C.F_GRADE_N: tf.grade_n,
            C.F_AERO_N: tf.aero_n,
            C.F_ROLL_N: tf.roll_n,
            C.LAT_DEG: rs.channel("latitude"),
            C.LON_DEG: rs.channel("longitude"),
            C.HEADING_DEG: rs.channel("bearing"),
            C.ACCEL_LAT_MPS2: flt.accel_lat_mps2 if flt.accel_lat_mps2 is not None else np.full(n, np.nan),
            C.STATE_A: states.state_a,
            C.STATE_B: states.state_b,
            C.ENGINE_ON: states.engine_on,
            C.PTO: _pto_engaged(rs.channel("pto_state")),
            C.SPEED_LIMIT_MPS: limit if limit is not None else np.full(n, np.nan),
            C.SPEED_LIMIT_TAGGED: tagged if tagged is not None else np.zeros(n, bool),
        },
        columns=list(FRAME_COLUMNS),
        copy=False,
    )  # fresh arrays: no need to copy/consolidate the columns


def config_to_dict(config: TripConfig) -> dict[str, Any]:
    """The configuration as a plain dict (for provenance next to persisted results)."""
    return asdict(config)
