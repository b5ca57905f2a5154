"""Fuel-rate maps from fleet data (thesis §2.2.7, eq 2.5, Table 2-4, Figs 2-17 to 2-19).

:class:`FuelMap` is the thesis's map: fuel rate λ(v, φ) [L/h] as the eq 2.5 polynomial (the (2,2)
terms of eq 2.3 plus v³, v²φ, vφ²), fitted by least squares to bin means at bin centres. The thesis
fits it twice (§2.2.7): a *steady-state* surface on samples with a low rate of pedal change (r² 0.87),
and a *dynamic* model "the same way as the traction force", with a first-order pedal lag whose
frequency maximises r² (5.0 Hz, r² 0.89). Both use a narrow gross-mass band (41.8–42.0 t). Here the
steady surface is fitted on ``select_samples(kind="fuel")`` without lag, the dynamic model on the same
selection without the steady-state condition (the lag is only identifiable where the pedal moves);
:meth:`FuelMap.predict` is the dynamic model, :meth:`FuelMap.predict_steady` the steady surface.

:class:`PowerFuelMap` is our improved formulation for §2.2.8: the fuel rate against estimated traction
power and engine speed, λ = Σ q_ij ω^i (P⁺)^j with P⁺ = max(F v, 0) [W]. It needs no pedal, so under
cruise control it is fed the traction force directly instead of an effective pedal back-calculated
through the traction map — the step the thesis blames for its 51 % cruise error ("the uncertainties
combine"); engine speed carries the gear, which a (v, φ) map cannot see.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines import columns as cols
from pipelines.fleet.selection import (
    FUEL_MASS_BAND_KG,
    STEADY_PEDAL_RATE_PCT_PER_S,
    InsufficientData,
    MapDataError,
    SelectionReport,
    selection_masks,
)
from pipelines.fleet.traction_map import (
    DEFAULT_MIN_BIN_COUNT,
    DEFAULT_PEDAL_EDGES_PCT,
    DEFAULT_SPEED_EDGES_MPS,
    LAG_BOUNDS_HZ,
    BinLocation,
    BinStats,
    LaggedPolynomialMap,
    LagSpec,
    Terms,
    Weighting,
    _check_min_count,
    _fit_lagged,
    _flt,
    _num,
    coefficients_from_table,
    polynomial_surface,
    term_names,
    thesis_traction_map,
)

FloatArray = npt.NDArray[np.float64]

#: Eq 2.5: exponents (i, j) of v^i φ^j in the order of Table 2-4.
FUEL_TERMS: Terms = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2), (3, 0), (2, 1), (1, 2))

#: Thesis Table 2-4: fuel-rate map, v in m/s, φ in % → λ in L/h (lag 5.0 Hz, r² 0.89; surface r² 0.87).
TABLE_2_4: Mapping[str, float] = {
    "p00": -1.15,
    "p10": 1.97,
    "p01": 0.052,
    "p20": -0.175,
    "p11": 0.015,
    "p02": 0.0013,
    "p30": 0.0049,
    "p21": -0.00095,
    "p12": 0.00017,
}
THESIS_FUEL_LAG_HZ = 5.0  # §2.2.7
THESIS_FUEL_R2 = 0.89  # §2.2.7, dynamic model
THESIS_FUEL_STEADY_R2 = 0.87  # §2.2.7, steady-state surface


@dataclass(frozen=True, eq=False)
class FuelMap(LaggedPolynomialMap):
    """Fuel-rate map λ(v, φ) [L/h] of eq 2.5 with its pedal lag (dynamic) and the steady-state surface.

    Extra attributes
    ----------------
    steady_coefficients : eq 2.5 coefficients of the steady-state surface (no lag)
    r2_steady : r² of the steady surface on its steady-state samples (thesis 0.87)
    steady_bins : bins of the steady-state selection
    n_steady_samples : steady-state samples
    mass_band_kg : gross mass band of the selection [kg]
    """

    kind: ClassVar[str] = "fuel"
    terms: ClassVar[Terms] = FUEL_TERMS

    steady_coefficients: tuple[float, ...] | None = None
    r2_steady: float = math.nan
    steady_bins: BinStats | None = None
    n_steady_samples: int = 0
    mass_band_kg: tuple[float, float] = FUEL_MASS_BAND_KG

    def predict(self, speed_mps: npt.ArrayLike, pedal_pct: npt.ArrayLike) -> FloatArray:
        """Fuel rate [L/h] of the dynamic map at speed [m/s] and lagged pedal [%], floored at 0 L/h."""
        return np.maximum(super().predict(speed_mps, pedal_pct), 0.0)

    def predict_steady(self, speed_mps: npt.ArrayLike, pedal_pct: npt.ArrayLike) -> FloatArray:
        """Fuel rate [L/h] of the steady-state surface (Fig 2-18), floored at 0 L/h."""
        if self.steady_coefficients is None:
            raise MapDataError("FuelMap.steady_coefficients is None: this map has no steady-state surface")
        return np.maximum(polynomial_surface(self.steady_coefficients, self.terms, speed_mps, pedal_pct), 0.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (both surfaces, lag, r², bins, fit window, mass band, counts)."""
        d = self._base_dict()
        d["steady"] = {
            "coefficients": None
            if self.steady_coefficients is None
            else dict(zip(term_names(self.terms), self.steady_coefficients, strict=True)),
            "r2": _num(self.r2_steady),
            "bins": None if self.steady_bins is None else self.steady_bins.to_dict(),
            "n_samples": self.n_steady_samples,
        }
        d["mass_band_kg"] = list(self.mass_band_kg)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FuelMap:
        """Inverse of :meth:`to_dict`."""
        s = d.get("steady") or {}
        sc = s.get("coefficients")
        sb = s.get("bins")
        return cls(
            **cls._base_kwargs(d),
            steady_coefficients=None if sc is None else coefficients_from_table(sc, cls.terms),
            r2_steady=_flt(s.get("r2")),
            steady_bins=None if sb is None else BinStats.from_dict(sb),
            n_steady_samples=int(s.get("n_samples", 0)),
            mass_band_kg=tuple(d["mass_band_kg"]),
        )


def fit_fuel_map(
    frames: Sequence[pd.DataFrame],
    *,
    bins: tuple[Sequence[float], Sequence[float]] = (DEFAULT_SPEED_EDGES_MPS, DEFAULT_PEDAL_EDGES_PCT),
    lag: LagSpec = "fit",
    mass_band_kg: tuple[float, float] = FUEL_MASS_BAND_KG,
    max_pedal_rate_pct_per_s: float = STEADY_PEDAL_RATE_PCT_PER_S,
    min_bin_count: int = DEFAULT_MIN_BIN_COUNT,
    min_bins: int | None = None,
    lag_bounds_hz: tuple[float, float] = LAG_BOUNDS_HZ,
    min_speed_mps: float | None = None,
    bootstrap: int = 0,
    rng: np.random.Generator | None = None,
    ci_level: float = 0.95,
    max_lag_search_samples: int | None = None,
    weighting: Weighting = "none",
    bin_location: BinLocation = "centre",
) -> FuelMap:
    """Fit the fuel-rate map of eq 2.5 (Table 2-4) to a truck's trips (§2.2.7).

    1. Steady-state surface: ``select_samples(kind="fuel")`` (no cruise, brake or gear change within
       2 s; |dφ/dt| ≤ ``max_pedal_rate_pct_per_s``; gross mass in ``mass_band_kg``; before any mass
       change), bin means over speed × pedal, least squares of eq 2.5 (thesis r² 0.87).
    2. Dynamic model: the same selection without the steady-state condition, first-order pedal lag
       fitted to maximise r² exactly as the traction map (thesis 5.0 Hz, r² 0.89).

    Parameters
    ----------
    frames : 20 Hz trip frames (:mod:`pipelines.columns`) of one truck or identical trucks
    bins : (speed edges [m/s], pedal edges [%])
    lag : ``"fit"``, a fixed lag frequency [Hz], or None
    mass_band_kg : gross mass band [kg] (thesis 41 800–42 000 kg)
    max_pedal_rate_pct_per_s : steady-state limit on |dφ/dt| [%/s]
    min_bin_count, min_bins : bin filling needed (default min_bins 2 × 9 coefficients)
    lag_bounds_hz : search range of the lag [Hz]
    min_speed_mps : minimum sample speed [m/s]
    bootstrap, rng, ci_level : bootstrap coefficient intervals of the dynamic map (0 = none)
    max_lag_search_samples : larger selections run the lag search on every m-th trip (see
        :func:`~pipelines.fleet.traction_map.fit_traction_map`)
    weighting : ``"none"`` (thesis) or ``"count"`` (bin means weighted by their sample counts)
    bin_location : ``"centre"`` (thesis) or ``"mean"`` (bin means at their samples' mean v and φ)

    Raises
    ------
    InsufficientData
        No steady-state samples in the mass band, or too few filled bins for either surface.
    """
    sel = {"mass_band_kg": mass_band_kg, "max_pedal_rate_pct_per_s": max_pedal_rate_pct_per_s}
    min_count = _check_min_count(min_bin_count)
    steady = _fit_lagged(
        FuelMap,
        frames,
        "fuel",
        True,
        bins=bins,
        lag=None,
        min_bin_count=min_count,
        min_bins=min_bins,
        lag_bounds_hz=lag_bounds_hz,
        min_speed_mps=min_speed_mps,
        bootstrap=0,
        rng=None,
        ci_level=ci_level,
        selection_kwargs=sel,
        what="steady-state fuel map",
        weighting=weighting,
        bin_location=bin_location,
    )
    dyn = _fit_lagged(
        FuelMap,
        frames,
        "fuel",
        False,
        bins=bins,
        lag=lag,
        min_bin_count=min_count,
        min_bins=min_bins,
        lag_bounds_hz=lag_bounds_hz,
        min_speed_mps=min_speed_mps,
        bootstrap=bootstrap,
        rng=rng,
        ci_level=ci_level,
        selection_kwargs=sel,
        what="dynamic fuel map",
        max_search_samples=max_lag_search_samples,
        weighting=weighting,
        bin_location=bin_location,
        extra=lambda _b: {
            "steady_coefficients": steady.coefficients,
            "r2_steady": steady.r2,
            "steady_bins": steady.bins,
            "n_steady_samples": steady.n_samples,
            "mass_band_kg": (float(mass_band_kg[0]), float(mass_band_kg[1])),
        },
    )
    return dyn


def thesis_fuel_map() -> FuelMap:
    """The published map: Table 2-4 coefficients with the 5.0 Hz lag (no bins; for comparisons)."""
    t = thesis_traction_map()
    c = coefficients_from_table(TABLE_2_4, FUEL_TERMS)
    return FuelMap(
        c,
        THESIS_FUEL_LAG_HZ,
        THESIS_FUEL_R2,
        math.nan,
        t.bins,
        0,
        0,
        (math.nan, math.nan),
        steady_coefficients=c,
        r2_steady=THESIS_FUEL_STEADY_R2,
    )


# ------------------------------------------------------------------------- improved formulation
#: Terms ω^i (P⁺/100 kW)^j of the power-based fuel map: λ = q00 + q10 ω + q20 ω² + q01 P + q11 ω P + q02 P².
POWER_TERMS: Terms = ((0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (0, 2))
POWER_SCALE_W = 1e5  # power is fitted in units of 100 kW to keep the normal equations well scaled


@dataclass(frozen=True, eq=False)
class PowerFuelMap:
    """Improved fuel model: λ(ω, P⁺) [L/h] over engine speed ω [rad/s] and positive traction power P⁺ [W].

    A Willans-line generalisation (fuel = friction/idle term rising with engine speed + power over
    efficiency, with second-order corrections), fitted by least squares on samples, not bins.

    Attributes
    ----------
    coefficients : q_ij in :data:`POWER_TERMS` order (P in units of 100 kW)
    r2 : r² on the fitted samples
    n_samples : fitted samples
    fit_window_s : (first, last) time of those samples [epoch s]
    lag_hz : lag applied to the traction force before the map (None = none)
    selection : the :class:`SelectionReport` of the fit
    coefficient_draws : trip-bootstrap replicates of the coefficients (trips resampled with replacement:
        samples within a trip are autocorrelated, trips are the independent units), or None
    """

    kind: ClassVar[str] = "fuel_power"
    terms: ClassVar[Terms] = POWER_TERMS

    coefficients: tuple[float, ...]
    r2: float
    n_samples: int
    fit_window_s: tuple[float, float]
    lag_hz: float | None = None
    selection: SelectionReport | None = None
    coefficient_draws: tuple[tuple[float, ...], ...] | None = None

    def predict(self, engine_speed_radps: npt.ArrayLike, traction_power_w: npt.ArrayLike) -> FloatArray:
        """Fuel rate [L/h] at engine speed [rad/s] and traction power [W] (negative power counts as 0)."""
        P = np.maximum(np.asarray(traction_power_w, dtype=float), 0.0) / POWER_SCALE_W
        return np.maximum(polynomial_surface(self.coefficients, self.terms, engine_speed_radps, P), 0.0)

    def predict_frame(self, frame: pd.DataFrame) -> FloatArray:
        """Fuel rate [L/h] over a trip frame from its engine speed, traction force and speed columns."""
        F = frame[cols.TRACTION_FORCE_N].to_numpy(dtype=float)
        v = frame[cols.SPEED_MPS].to_numpy(dtype=float)
        return self.predict(frame[cols.ENGINE_SPEED_RADPS].to_numpy(dtype=float), F * v)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict."""
        return {
            "kind": self.kind,
            "terms": [list(t) for t in self.terms],
            "power_scale_w": POWER_SCALE_W,
            "coefficients": {f"q{i}{j}": float(c) for (i, j), c in zip(self.terms, self.coefficients, strict=True)},
            "r2": _num(self.r2),
            "n_samples": self.n_samples,
            "fit_window": {"t_start_s": _num(self.fit_window_s[0]), "t_end_s": _num(self.fit_window_s[1])},
            "lag_hz": self.lag_hz,
            "selection": None if self.selection is None else self.selection.to_dict(),
            "bootstrap": None
            if self.coefficient_draws is None
            else {"unit": "trip", "draws": [list(c) for c in self.coefficient_draws]},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PowerFuelMap:
        """Inverse of :meth:`to_dict`."""
        if d.get("kind") != cls.kind:
            raise MapDataError(f"PowerFuelMap.from_dict: kind must be {cls.kind!r}, got {d.get('kind')!r}")
        sel = d.get("selection")
        c = d["coefficients"]
        return cls(
            tuple(float(c[f"q{i}{j}"]) for i, j in cls.terms),
            _flt(d["r2"]),
            int(d["n_samples"]),
            (_flt(d["fit_window"]["t_start_s"]), _flt(d["fit_window"]["t_end_s"])),
            None if d.get("lag_hz") is None else float(d["lag_hz"]),
            None
            if sel is None
            else SelectionReport(
                **{**sel, "mass_band_kg": None if sel["mass_band_kg"] is None else tuple(sel["mass_band_kg"])}
            ),
            None if not d.get("bootstrap") else tuple(tuple(float(x) for x in c) for c in d["bootstrap"]["draws"]),
        )


def fit_power_fuel_map(
    frames: Sequence[pd.DataFrame],
    *,
    mass_band_kg: tuple[float, float] | None = None,
    min_speed_mps: float | None = None,
    min_samples: int = 2000,
    bootstrap: int = 0,
    rng: np.random.Generator | None = None,
) -> PowerFuelMap:
    """Fit the improved fuel model λ(ω, P⁺) (see :class:`PowerFuelMap`) by least squares on samples.

    Selection as the traction map (§2.2.6: no cruise, no brake, no gear change within 2 s, valid,
    moving, before a mass change), so a fit on pedal driving is *tested* on cruise control. The
    traction force already contains the mass, so no mass band is needed (``mass_band_kg`` restricts
    it if given). Needs the ``fuel_rate_lph``, ``engine_speed_radps`` and ``traction_force_n`` columns.
    ``bootstrap`` > 0 (needs ``rng``) adds that many trip-bootstrap coefficient replicates
    (:attr:`PowerFuelMap.coefficient_draws`; one trip gives none).

    Raises
    ------
    InsufficientData
        Fewer than ``min_samples`` selected samples with finite engine speed, force and fuel rate.
    """
    kw: dict[str, Any] = {}
    if min_speed_mps is not None:
        kw["min_speed_mps"] = float(min_speed_mps)
    masks, report = selection_masks(frames, "traction", **kw)
    # normal equations accumulated per trip (no N × 6 design matrix), columns scaled for conditioning
    k = len(POWER_TERMS)
    scale = np.array([150.0**i for i, _ in POWER_TERMS])  # ω ~ 150 rad/s; P is already in 100 kW
    G = np.zeros((k, k))
    b = np.zeros(k)
    n = 0
    sy = syy = 0.0
    t_lo, t_hi = math.inf, -math.inf
    per_trip: list[tuple[FloatArray, FloatArray]] = []
    for i, (f, m) in enumerate(zip(frames, masks, strict=True)):
        for c in (cols.FUEL_RATE_LPH, cols.ENGINE_SPEED_RADPS):
            if c not in f.columns:
                raise MapDataError(f"frames[{i}] lacks column {c!r} needed for the power fuel map")
        sel = m.copy()
        if mass_band_kg is not None:
            mk = f[cols.MASS_KG].to_numpy(dtype=float)
            sel &= (mk >= mass_band_kg[0]) & (mk <= mass_band_kg[1])
        w = f[cols.ENGINE_SPEED_RADPS].to_numpy(dtype=float)
        P = f[cols.TRACTION_FORCE_N].to_numpy(dtype=float) * f[cols.SPEED_MPS].to_numpy(dtype=float)
        y = f[cols.FUEL_RATE_LPH].to_numpy(dtype=float)
        sel &= np.isfinite(w) & np.isfinite(P) & np.isfinite(y)
        if not sel.any():
            continue
        X = _power_design(w[sel], np.maximum(P[sel], 0.0) / POWER_SCALE_W) / scale
        ys = y[sel]
        G += X.T @ X
        b += X.T @ ys
        per_trip.append((X.T @ X, X.T @ ys))
        n += ys.size
        sy += float(ys.sum())
        syy += float(ys @ ys)
        t = f[cols.T_S].to_numpy(dtype=float)[sel]
        t_lo, t_hi = min(t_lo, float(t[0])), max(t_hi, float(t[-1]))
    if n < min_samples:
        raise InsufficientData(
            f"power fuel map: {n} usable samples, need ≥ {min_samples} ({report.summary()})",
            missing="selected samples",
            report=report,
        )
    beta = np.linalg.lstsq(G, b, rcond=None)[0]
    ss_res = max(syy - 2.0 * float(beta @ b) + float(beta @ G @ beta), 0.0)  # from the normal equations
    ss_tot = syy - sy * sy / n
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan
    coef = beta / scale
    draws = None
    if bootstrap > 0 and len(per_trip) > 1:
        if not isinstance(rng, np.random.Generator):
            raise MapDataError("power fuel map bootstrap: rng must be a numpy.random.Generator")
        Gs = np.stack([g for g, _ in per_trip])
        bs = np.stack([v for _, v in per_trip])
        idx = rng.integers(0, len(per_trip), size=(bootstrap, len(per_trip)))
        reps = [np.linalg.lstsq(Gs[k].sum(axis=0), bs[k].sum(axis=0), rcond=None)[0] / scale for k in idx]
        draws = tuple(tuple(float(c) for c in r) for r in reps)
    return PowerFuelMap(tuple(float(c) for c in coef), float(r2), int(n), (t_lo, t_hi), None, report, draws)


def _power_design(engine_speed_radps: FloatArray, power_100kw: FloatArray) -> FloatArray:
    return np.stack([engine_speed_radps**i * power_100kw**j for i, j in POWER_TERMS], axis=-1)


__all__ = [
    "FUEL_TERMS",
    "POWER_TERMS",
    "TABLE_2_4",
    "THESIS_FUEL_LAG_HZ",
    "THESIS_FUEL_R2",
    "THESIS_FUEL_STEADY_R2",
    "FuelMap",
    "InsufficientData",
    "PowerFuelMap",
    "fit_fuel_map",
    "fit_power_fuel_map",
    "thesis_fuel_map",
]
