"""Fuel-model validation: predicted vs measured cumulative fuel per trip and segment (thesis §2.2.8).

The thesis drives its fuel map with recorded speed and pedal and integrates the fuel rate: 16 % error
on a 500 s extract without cruise control (Fig 2-20). Under cruise control the pedal does not drive the
truck, so it back-calculates an *effective pedal* from the estimated traction force through the
inverse traction map (the root of eq 2.3 in 0–100 %) and feeds that to the fuel map (Fig 2-21): 51 %
error under cruise, 4 % outside. Here both are measured per trip and per segment, separately for
accelerator-pedal driving and cruise control, for the thesis method and for the improved power-based
formulation (:class:`pipelines.fleet.fuel_map.PowerFuelMap`) on the same samples.

Modes: ``"pedal"`` = moving, valid, before any mass change, cruise off (braking and coasting included,
as in the thesis's non-cruise region); ``"cruise"`` = the same with cruise on. Stationary samples
(idle) are left out of both; ``"all"`` is their union.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines import columns as cols
from pipelines.fleet.fuel_map import FuelMap, PowerFuelMap, fit_fuel_map, fit_power_fuel_map
from pipelines.fleet.selection import MIN_SPEED_MPS, MapDataError
from pipelines.fleet.traction_map import TractionMap, fit_traction_map, polynomial_design, sample_time_s

FloatArray = npt.NDArray[np.float64]
Mode = Literal["pedal", "cruise", "all"]
Method = Literal["thesis", "power"]

#: Thesis §2.2.8 reference errors (|predicted − measured| / measured of cumulative fuel).
THESIS_EXTRACT_ERROR = 0.16  # 500 s extract without cruise, 2.19 L vs 2.63 L
THESIS_PEDAL_ERROR = 0.04  # non-cruise region of Fig 2-21, 0.33 L vs 0.31 L
THESIS_CRUISE_ERROR = 0.51  # cruise region of Fig 2-21, 0.43 L vs 0.87 L
THESIS_SEGMENT_S = 500.0  # length of the thesis's extract [s]

_REQUIRED = (
    cols.T_S,
    cols.VALID,
    cols.SPEED_MPS,
    cols.PEDAL_PCT,
    cols.CRUISE,
    cols.FUEL_RATE_LPH,
    cols.TRACTION_FORCE_N,
)


@dataclass(frozen=True, eq=False)
class FuelPrediction:
    """Measured and predicted fuel rate over one trip (the data of Figs 2-20 and 2-21).

    Attributes
    ----------
    t_s : sample times [epoch s]
    dt_s : integration weight of each sample [s] (0 outside the modes and across gaps)
    measured_lph : measured fuel rate [L/h]
    thesis_lph : thesis method [L/h]: fuel map on the lagged pedal, effective pedal under cruise
    power_lph : improved power-based model [L/h] (None if no :class:`PowerFuelMap` was given)
    effective_pedal_pct : pedal fed to the fuel map [%] (lagged pedal; inverse-traction pedal under cruise)
    cruise : bool, cruise control on
    counted : bool, sample counts in a mode (moving, valid, finite measured rate)
    """

    t_s: FloatArray
    dt_s: FloatArray
    measured_lph: FloatArray
    thesis_lph: FloatArray
    power_lph: FloatArray | None
    effective_pedal_pct: FloatArray
    cruise: npt.NDArray[np.bool_]
    counted: npt.NDArray[np.bool_]

    def mode_mask(self, mode: Mode) -> npt.NDArray[np.bool_]:
        """Samples of ``mode``."""
        if mode == "pedal":
            return self.counted & ~self.cruise
        if mode == "cruise":
            return self.counted & self.cruise
        if mode == "all":
            return self.counted.copy()
        raise MapDataError(f"mode must be 'pedal', 'cruise' or 'all', got {mode!r}")


def _check(frame: pd.DataFrame, index: int, need_power: bool) -> None:
    if not isinstance(frame, pd.DataFrame):
        raise MapDataError(f"frames[{index}] must be a pandas DataFrame, got {type(frame).__name__}")
    need = [*_REQUIRED, *((cols.ENGINE_SPEED_RADPS,) if need_power else ())]
    missing = [c for c in need if c not in frame.columns]
    if missing:
        raise MapDataError(f"frames[{index}] lacks column(s) {missing} needed for fuel validation")


def integration_weights_s(t_s: npt.ArrayLike, max_step_s: float = 1.0) -> FloatArray:
    """Per-sample integration weight [s]: the step to the next sample (last: the median step); 0 across gaps."""
    t = np.asarray(t_s, dtype=float)
    if t.size == 0:
        return np.zeros(0)
    dt = np.diff(t, append=t[-1] + sample_time_s(t))
    return np.where((dt > 0) & (dt <= max_step_s), dt, 0.0)


def predict_fuel_rate(
    frame: pd.DataFrame,
    fuel_map: FuelMap,
    traction_map: TractionMap,
    power_map: PowerFuelMap | None = None,
    *,
    min_speed_mps: float = MIN_SPEED_MPS,
    require_mass_valid: bool = True,
) -> FuelPrediction:
    """Predict one trip's fuel rate by the thesis method (§2.2.8) and, optionally, the power-based model.

    Without cruise control the fuel map (eq 2.5) takes the measured pedal through its own lag. Under
    cruise control the effective pedal is the root in 0–100 % of the traction map (eq 2.3) at the
    measured speed and estimated traction force (:meth:`TractionMap.invert_pedal`), fed to the fuel map.
    With ``require_mass_valid`` samples after a detected mass change (``mass_valid`` False) are not
    counted: the thesis discards them (§2.2.5) and the maps know nothing of the new mass.
    """
    _check(frame, 0, power_map is not None)
    t = frame[cols.T_S].to_numpy(dtype=float)
    v = frame[cols.SPEED_MPS].to_numpy(dtype=float, na_value=np.nan)
    pedal = frame[cols.PEDAL_PCT].to_numpy(dtype=float, na_value=np.nan)
    F = frame[cols.TRACTION_FORCE_N].to_numpy(dtype=float, na_value=np.nan)
    meas = frame[cols.FUEL_RATE_LPH].to_numpy(dtype=float, na_value=np.nan)
    cruise = frame[cols.CRUISE].to_numpy(dtype=bool, na_value=False)
    valid = frame[cols.VALID].to_numpy(dtype=bool, na_value=False)
    lagged = fuel_map.lagged_pedal(t, np.nan_to_num(pedal, nan=0.0))
    eff = np.where(cruise, traction_map.invert_pedal(v, F), lagged)
    thesis = fuel_map.predict(v, eff)
    power = None if power_map is None else power_map.predict_frame(frame)
    counted = valid & (np.nan_to_num(v) >= min_speed_mps) & np.isfinite(meas) & np.isfinite(thesis)
    if power is not None:
        counted &= np.isfinite(power)
    if require_mass_valid and cols.MASS_VALID in frame.columns:
        counted &= frame[cols.MASS_VALID].to_numpy(dtype=bool, na_value=False)
    dt = np.where(counted, integration_weights_s(t), 0.0)
    return FuelPrediction(t, dt, meas, thesis, power, eff, cruise, counted)


@dataclass(frozen=True)
class FuelComparison:
    """Cumulative fuel of one trip (or one segment of it) in one mode by one method.

    Attributes
    ----------
    trip : index into the frames
    segment : segment number within the trip (None = whole trip)
    mode : ``"pedal"``, ``"cruise"`` or ``"all"``
    method : ``"thesis"`` (fuel map + inverse traction map) or ``"power"`` (improved)
    t_start_s, t_end_s : time span [epoch s]
    duration_s : time counted in this mode [s]
    measured_l, predicted_l : cumulative fuel [L]
    """

    trip: int
    segment: int | None
    mode: str
    method: str
    t_start_s: float
    t_end_s: float
    duration_s: float
    measured_l: float
    predicted_l: float

    @property
    def error_frac(self) -> float:
        """Signed relative error (predicted − measured) / measured (NaN if nothing was measured)."""
        return (self.predicted_l - self.measured_l) / self.measured_l if self.measured_l > 0 else math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (NaN → None)."""
        e = self.error_frac
        return {
            "trip": self.trip,
            "segment": self.segment,
            "mode": self.mode,
            "method": self.method,
            "t_start_s": self.t_start_s,
            "t_end_s": self.t_end_s,
            "duration_s": self.duration_s,
            "measured_l": self.measured_l,
            "predicted_l": self.predicted_l,
            "error_frac": None if not math.isfinite(e) else e,
        }


@dataclass(frozen=True)
class ValidationReport:
    """Per-trip and per-segment fuel errors, both modes, both methods (§2.2.8).

    Attributes
    ----------
    trips : whole-trip comparisons
    segments : per-segment comparisons (segments of ``segment_s`` from each trip's start)
    segment_s : segment length [s]
    min_fuel_l : comparisons measuring less fuel than this are left out of the error summaries
    methods : methods evaluated
    fuel_map_r2, traction_map_r2, power_map_r2 : r² of the maps used
    """

    trips: tuple[FuelComparison, ...]
    segments: tuple[FuelComparison, ...]
    segment_s: float
    min_fuel_l: float
    methods: tuple[str, ...]
    fuel_map_r2: float
    traction_map_r2: float
    power_map_r2: float | None

    def _select(self, rows: Sequence[FuelComparison], mode: Mode, method: Method) -> list[FuelComparison]:
        return [r for r in rows if r.mode == mode and r.method == method and r.measured_l >= self.min_fuel_l]

    def trip_errors(self, mode: Mode, method: Method = "thesis") -> FloatArray:
        """Signed relative error of each trip with at least ``min_fuel_l`` measured in ``mode``."""
        return np.array([r.error_frac for r in self._select(self.trips, mode, method)], dtype=float)

    def segment_errors(self, mode: Mode, method: Method = "thesis") -> FloatArray:
        """Signed relative error of each segment with at least ``min_fuel_l`` measured in ``mode``."""
        return np.array([r.error_frac for r in self._select(self.segments, mode, method)], dtype=float)

    def pooled_error(self, mode: Mode, method: Method = "thesis") -> float:
        """Relative error of the summed fuel over all trips (Σ predicted − Σ measured) / Σ measured."""
        rows = [r for r in self.trips if r.mode == mode and r.method == method]
        m = sum(r.measured_l for r in rows)
        return (sum(r.predicted_l for r in rows) - m) / m if m > 0 else math.nan

    def summary(self) -> dict[str, dict[str, dict[str, float | int | None]]]:
        """Per method and mode: pooled error, median and max |trip error|, median |segment error|, counts."""
        out: dict[str, dict[str, dict[str, float | int | None]]] = {}
        for method in self.methods:
            out[method] = {}
            for mode in ("pedal", "cruise", "all"):
                te = np.abs(self.trip_errors(mode, method))  # type: ignore[arg-type]
                se = np.abs(self.segment_errors(mode, method))  # type: ignore[arg-type]
                out[method][mode] = {
                    "pooled_error": _num(self.pooled_error(mode, method)),  # type: ignore[arg-type]
                    "median_abs_trip_error": _num(float(np.median(te))) if te.size else None,
                    "max_abs_trip_error": _num(float(np.max(te))) if te.size else None,
                    "median_abs_segment_error": _num(float(np.median(se))) if se.size else None,
                    "n_trips": int(te.size),
                    "n_segments": int(se.size),
                }
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict with the summary, the thesis reference figures and all rows."""
        return {
            "segment_s": self.segment_s,
            "min_fuel_l": self.min_fuel_l,
            "methods": list(self.methods),
            "fuel_map_r2": _num(self.fuel_map_r2),
            "traction_map_r2": _num(self.traction_map_r2),
            "power_map_r2": None if self.power_map_r2 is None else _num(self.power_map_r2),
            "thesis_reference": {
                "extract_500s_error": THESIS_EXTRACT_ERROR,
                "pedal_error": THESIS_PEDAL_ERROR,
                "cruise_error": THESIS_CRUISE_ERROR,
            },
            "summary": self.summary(),
            "trips": [r.to_dict() for r in self.trips],
            "segments": [r.to_dict() for r in self.segments],
        }


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _comparisons(
    trip: int, pred: FuelPrediction, segment_s: float | None, methods: Sequence[Method]
) -> list[FuelComparison]:
    t = pred.t_s
    if t.size == 0:
        return []
    seg = np.zeros(t.size, dtype=np.int64) if segment_s is None else ((t - t[0]) // segment_s).astype(np.int64)
    nseg = int(seg.max()) + 1
    # t is increasing, so segment numbers are sorted: first/last sample of each by binary search
    lo = np.searchsorted(seg, np.arange(nseg), side="left")
    hi = np.searchsorted(seg, np.arange(nseg), side="right") - 1
    t0 = t[np.clip(lo, 0, t.size - 1)]
    t1 = t[np.clip(hi, 0, t.size - 1)]
    rows: list[FuelComparison] = []
    series = {"thesis": pred.thesis_lph, "power": pred.power_lph}
    for mode in ("pedal", "cruise", "all"):
        m = pred.mode_mask(mode)
        w = np.where(m, pred.dt_s, 0.0)
        dur = np.bincount(seg, weights=w, minlength=nseg)
        meas = np.bincount(seg, weights=w * np.nan_to_num(pred.measured_lph) / 3600.0, minlength=nseg)
        for method in methods:
            y = series[method]
            if y is None:
                continue
            p = np.bincount(seg, weights=w * np.nan_to_num(y) / 3600.0, minlength=nseg)
            for s in range(nseg):
                if dur[s] <= 0:
                    continue
                rows.append(
                    FuelComparison(
                        trip,
                        None if segment_s is None else s,
                        mode,
                        method,
                        float(t0[s]),
                        float(t1[s]),
                        float(dur[s]),
                        float(meas[s]),
                        float(p[s]),
                    )
                )
    return rows


def validate_fuel(
    frames: Sequence[pd.DataFrame],
    fuel_map: FuelMap,
    traction_map: TractionMap,
    power_map: PowerFuelMap | None = None,
    *,
    segment_s: float = THESIS_SEGMENT_S,
    min_fuel_l: float = 0.05,
    min_speed_mps: float = MIN_SPEED_MPS,
    require_mass_valid: bool = True,
) -> ValidationReport:
    """Compare predicted with measured cumulative fuel per trip and per segment (thesis §2.2.8).

    Parameters
    ----------
    frames : 20 Hz trip frames (:mod:`pipelines.columns`), typically trips *not* used for fitting
    fuel_map : eq 2.5 map (:func:`~pipelines.fleet.fuel_map.fit_fuel_map`)
    traction_map : eq 2.3 map, inverted for the effective pedal under cruise control
    power_map : improved power-based model (:func:`~pipelines.fleet.fuel_map.fit_power_fuel_map`), or None
    segment_s : segment length [s] (thesis extract: 500 s)
    min_fuel_l : comparisons with less measured fuel [L] are kept in the rows but left out of the
        error summaries (a relative error of a near-zero total is meaningless)
    min_speed_mps : samples below this speed [m/s] (idle) are not counted
    require_mass_valid : samples after a detected mass change are not counted (§2.2.5)

    Raises
    ------
    MapDataError
        A frame lacks a needed column or a parameter is out of range.
    """
    if isinstance(frames, pd.DataFrame):
        raise MapDataError("frames must be a sequence of trip DataFrames, got a single DataFrame")
    if not segment_s > 0:
        raise MapDataError(f"segment_s must be > 0 s, got {segment_s!r}")
    if not min_fuel_l >= 0:
        raise MapDataError(f"min_fuel_l must be ≥ 0 L, got {min_fuel_l!r}")
    methods: tuple[Method, ...] = ("thesis",) if power_map is None else ("thesis", "power")
    trips: list[FuelComparison] = []
    segments: list[FuelComparison] = []
    for i, f in enumerate(frames):
        _check(f, i, power_map is not None)
        pred = predict_fuel_rate(
            f, fuel_map, traction_map, power_map, min_speed_mps=min_speed_mps, require_mass_valid=require_mass_valid
        )
        trips += _comparisons(i, pred, None, methods)
        segments += _comparisons(i, pred, segment_s, methods)
    return ValidationReport(
        tuple(trips),
        tuple(segments),
        float(segment_s),
        float(min_fuel_l),
        methods,
        fuel_map.r2,
        traction_map.r2,
        None if power_map is None else power_map.r2,
    )


@dataclass(frozen=True, eq=False)
class FuelInterval:
    """Bootstrap interval of a trip's predicted cumulative fuel [L] (thesis method, one mode)."""

    trip: int
    mode: str
    predicted_l: float
    lower_l: float
    upper_l: float
    level: float


def predicted_fuel_ci(
    frames: Sequence[pd.DataFrame],
    fuel_map: FuelMap,
    traction_map: TractionMap,
    rng: np.random.Generator,
    *,
    mode: Mode = "pedal",
    n_boot: int = 500,
    level: float = 0.95,
    min_speed_mps: float = MIN_SPEED_MPS,
) -> tuple[FuelInterval, ...]:
    """Bootstrap confidence interval of each trip's predicted cumulative fuel (thesis method).

    Replicates of the fuel-map coefficients come from :meth:`FuelMap.bootstrap` (bins resampled).
    Cumulative fuel is linear in the coefficients, Σ_k X(v_k, φ_k) β Δt_k, so each replicate costs
    one dot product per trip. The floor at 0 L/h is held on the samples where the fitted map is
    positive; the traction map (for the cruise pedal) and the lag are held at their fitted values.
    """
    if not isinstance(rng, np.random.Generator):
        raise MapDataError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    draws = fuel_map.bootstrap(rng, n_boot, level).draws
    a = (1 - level) / 2
    out = []
    for i, f in enumerate(frames):
        _check(f, i, False)
        pred = predict_fuel_rate(f, fuel_map, traction_map, min_speed_mps=min_speed_mps)
        w = np.where(pred.mode_mask(mode) & (pred.thesis_lph > 0), pred.dt_s, 0.0) / 3600.0
        v = f[cols.SPEED_MPS].to_numpy(dtype=float, na_value=0.0)
        S = (
            polynomial_design(np.nan_to_num(v), np.nan_to_num(pred.effective_pedal_pct), fuel_map.terms) * w[:, None]
        ).sum(axis=0)
        reps = draws @ S
        lo, hi = np.quantile(reps, [a, 1 - a])
        out.append(FuelInterval(i, mode, float(np.sum(w * pred.thesis_lph)), float(lo), float(hi), float(level)))
    return tuple(out)


@dataclass(frozen=True, eq=False)
class TruckMaps:
    """Everything ``haulwise fit maps`` stores for one truck (or truck group): the three maps and their check.

    Attributes
    ----------
    traction : eq 2.3 map (with the eq 2.4 simple-map score)
    fuel : eq 2.5 map (dynamic + steady surfaces)
    power : improved power-based fuel map, or None if it could not be fitted
    validation : :func:`validate_fuel` over the fitted trips (in-sample), or None
    """

    traction: TractionMap
    fuel: FuelMap
    power: PowerFuelMap | None
    validation: ValidationReport | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict of all maps and the validation (``from_dict`` restores the maps)."""
        return {
            "traction": self.traction.to_dict(),
            "fuel": self.fuel.to_dict(),
            "power": None if self.power is None else self.power.to_dict(),
            "validation": None if self.validation is None else self.validation.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TruckMaps:
        """The maps back from :meth:`to_dict` (the validation is kept only as its dict, so it is None here)."""
        return cls(
            TractionMap.from_dict(d["traction"]),
            FuelMap.from_dict(d["fuel"]),
            None if d.get("power") is None else PowerFuelMap.from_dict(d["power"]),
            None,
        )


def fit_truck_maps(
    frames: Sequence[pd.DataFrame],
    *,
    mass_band_kg: tuple[float, float] = (41800.0, 42000.0),
    bin_location: Literal["centre", "mean"] = "centre",
    validate: bool = True,
    bootstrap: int = 0,
    rng: np.random.Generator | None = None,
) -> TruckMaps:
    """Fit the traction map, the fuel map and the power-based fuel map to one truck's trips, and check them.

    One call for the service (``haulwise fit maps``, the worker): :func:`fit_traction_map`,
    :func:`fit_fuel_map` (with ``mass_band_kg``), :func:`fit_power_fuel_map`, then
    :func:`validate_fuel` on the same trips (in-sample — hold trips out and call :func:`validate_fuel`
    yourself for an out-of-sample check). ``bootstrap`` > 0 adds coefficient intervals (needs ``rng``).
    A power map that cannot be fitted (e.g. no engine speed) is left out; the thesis maps raise
    :class:`~pipelines.fleet.selection.InsufficientData` naming what was missing.
    """
    tm = fit_traction_map(frames, bin_location=bin_location, bootstrap=bootstrap, rng=rng)
    fm = fit_fuel_map(frames, mass_band_kg=mass_band_kg, bin_location=bin_location, bootstrap=bootstrap, rng=rng)
    try:
        pm: PowerFuelMap | None = fit_power_fuel_map(frames)
    except MapDataError:
        pm = None
    rep = validate_fuel(frames, fm, tm, pm) if validate else None
    return TruckMaps(tm, fm, pm, rep)
