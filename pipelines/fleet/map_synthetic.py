"""Synthetic trip frames drawn from known vehicle maps, for tests and benchmarks of the fleet maps.

A generator whose ground truth is explicit: the traction force is the eq 2.3 surface (default Table
2-3) and the fuel rate the eq 2.5 surface (default Table 2-4) evaluated at the speed and a
first-order-lagged pedal (thesis lags 2.84 Hz and 5.0 Hz), times (1 + ``noise_frac`` · ε) with ε
standard normal per sample (the thesis's bin std is ≈ 20 % of the mean, §2.2.6). The lag is
discretised with :func:`scipy.signal.cont2discrete` (first-order hold) — an implementation
independent of :func:`pipelines.fleet.traction_map.lag_coefficients`.

Optionally part of each trip runs under cruise control (pedal column 0, an unseen effective pedal
drives force and fuel) or braking (pedal 0, negative force, no fuel), and the fuel can come from a
power-based truth (:func:`willans_fuel_rate_lph`) instead of the map, to test the fuel validation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import signal

from pipelines import columns as cols
from pipelines.fleet.traction_map import (
    TABLE_2_3,
    THESIS_TRACTION_LAG_HZ,
    TRACTION_TERMS,
    coefficients_from_table,
    polynomial_surface,
)
from pipelines.truck import DAF_CF85, TruckSpec

FloatArray = npt.NDArray[np.float64]

#: Thesis Table 2-4 (copied here to keep this module free of the fuel-map module's imports).
_TABLE_2_4 = {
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
_FUEL_TERMS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2), (3, 0), (2, 1), (1, 2))


@dataclass(frozen=True)
class WillansFuel:
    """Power-based fuel truth: λ = idle_lph + a ω + P⁺ / (ρ_f · LHV · η_e) [L/h], P⁺ = max(F v, 0) / η_d."""

    idle_lph: float = 1.2
    per_radps_lph: float = 0.012
    engine_efficiency: float = 0.42
    fuel_energy_j_per_l: float = 35.8e6  # diesel, lower heating value × density


def willans_fuel_rate_lph(
    force_n: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    engine_speed_radps: npt.ArrayLike,
    truck: TruckSpec = DAF_CF85,
    model: WillansFuel = WillansFuel(),
) -> FloatArray:
    """Fuel rate of a Willans-line engine [L/h]: friction/idle term linear in ω plus positive power / η."""
    P = np.maximum(np.asarray(force_n, float) * np.asarray(speed_mps, float), 0.0) / truck.drivetrain_efficiency
    lph = model.idle_lph + model.per_radps_lph * np.asarray(engine_speed_radps, float)
    return lph + P / (model.engine_efficiency * model.fuel_energy_j_per_l) * 3600.0


def cont_lag(pedal_pct: FloatArray, dt_s: float, lag_hz: float) -> FloatArray:
    """First-order lag by scipy's first-order-hold discretisation of 1/(τs + 1) (the test oracle)."""
    tau = 1.0 / (2 * math.pi * lag_hz)
    num, den, _ = signal.cont2discrete(([1.0], [tau, 1.0]), dt_s, method="foh")
    b = np.atleast_1d(np.squeeze(num))
    a = np.atleast_1d(np.squeeze(den))
    zi = signal.lfilter_zi(b, a) * pedal_pct[0]
    return signal.lfilter(b, a, pedal_pct, zi=zi)[0]


def _knots(
    rng: np.random.Generator,
    duration_s: float,
    hold_s: tuple[float, float],
    ramp_s: tuple[float, float],
    level: tuple[float, float],
    p_zero: float,
) -> tuple[FloatArray, FloatArray]:
    n = int(duration_s / (hold_s[0] + ramp_s[0])) + 2
    hold = rng.uniform(*hold_s, n)
    ramp = rng.uniform(*ramp_s, n)
    lv = rng.uniform(*level, n)
    lv = np.where(rng.random(n) < p_zero, 0.0, lv)
    t = np.cumsum(np.column_stack([ramp, hold]).ravel()) - ramp[0]
    y = np.repeat(lv, 2)
    return t, y


def _segments(rng: np.random.Generator, t: FloatArray, fraction: float, mean_len_s: float) -> npt.NDArray[np.bool_]:
    """Random on/off segments covering about ``fraction`` of the time."""
    if fraction <= 0:
        return np.zeros(t.size, dtype=bool)
    dur = t[-1] - t[0] + 1.0
    n = int(dur / mean_len_s) + 2
    on = rng.exponential(mean_len_s, n)
    off = rng.exponential(mean_len_s * (1 - fraction) / fraction, n)
    edges = t[0] + np.cumsum(np.column_stack([off, on]).ravel())
    k = np.searchsorted(edges, t, side="right")
    return (k % 2) == 1


def synthetic_map_trips(
    rng: np.random.Generator,
    *,
    n_trips: int = 10,
    duration_s: float = 1800.0,
    traction_coefficients: Sequence[float] | None = None,
    traction_lag_hz: float = THESIS_TRACTION_LAG_HZ,
    fuel_coefficients: Sequence[float] | None = None,
    fuel_lag_hz: float = 5.0,
    noise_frac: float = 0.2,
    mass_kg: float | Sequence[float] = 41900.0,
    cruise_fraction: float = 0.0,
    brake_fraction: float = 0.0,
    fuel_truth: Literal["map", "willans"] = "map",
    truck: TruckSpec = DAF_CF85,
    speed_range_mps: tuple[float, float] = (2.0, 30.0),
    rate_hz: float = cols.RATE_HZ,
    t0_s: float = 1.7e9,
    mass_change_at: float | None = None,
) -> list[pd.DataFrame]:
    """Trip frames (columns of :mod:`pipelines.columns`) from known traction and fuel maps.

    Parameters
    ----------
    rng : random generator (all randomness comes from it)
    n_trips, duration_s : number of trips and length of each [s]
    traction_coefficients : eq 2.3 coefficients (default Table 2-3); force in N
    traction_lag_hz, fuel_lag_hz : pedal lag frequencies of the two maps [Hz]
    fuel_coefficients : eq 2.5 coefficients (default Table 2-4); fuel rate in L/h
    noise_frac : multiplicative noise σ on force and fuel rate (0.2 = the thesis's 20 % bin std)
    mass_kg : gross mass per trip [kg] (one value for all, or one per trip)
    cruise_fraction, brake_fraction : share of time under cruise control / braking
    fuel_truth : ``"map"`` (eq 2.5) or ``"willans"`` (power-based, :func:`willans_fuel_rate_lph`)
    truck : gear ratios for gear and engine speed
    speed_range_mps : speed range of the random speed profile [m/s]
    rate_hz : sample rate [Hz]
    t0_s : start time of the first trip [epoch s]; trips follow each other with 1 h gaps
    mass_change_at : fraction of each trip after which ``mass_valid`` is False (None = never)
    """
    if n_trips < 0 or not duration_s > 0 or not rate_hz > 0:
        raise ValueError(
            f"n_trips ≥ 0, duration_s > 0 and rate_hz > 0 required, got {n_trips}, {duration_s}, {rate_hz}"
        )
    cT = (
        tuple(traction_coefficients)
        if traction_coefficients is not None
        else coefficients_from_table(TABLE_2_3, TRACTION_TERMS)
    )
    cF = tuple(fuel_coefficients) if fuel_coefficients is not None else coefficients_from_table(_TABLE_2_4, _FUEL_TERMS)
    masses = np.broadcast_to(np.asarray(mass_kg, dtype=float), (n_trips,))
    dt = 1.0 / rate_hz
    n = round(duration_s * rate_hz)
    ratios = np.asarray(truck.speed_ratios())
    frames = []
    for k in range(n_trips):
        t = (np.arange(n) * dt).astype(np.float64)
        tk, vk = _knots(rng, duration_s, (20.0, 60.0), (10.0, 30.0), speed_range_mps, 0.0)
        v = np.interp(t, tk, vk)
        tp, pk = _knots(rng, duration_s, (0.5, 5.0), (0.1, 1.0), (3.0, 100.0), 0.1)
        pedal_eff = np.interp(t, tp, pk)
        cruise = _segments(rng, t, cruise_fraction, 60.0)
        brake = _segments(rng, t, brake_fraction, 8.0) & ~cruise
        # under cruise the controller holds a steady effective pedal: a smoothed hidden level
        cruise_pedal = np.interp(t, *_knots(rng, duration_s, (5.0, 20.0), (2.0, 6.0), (10.0, 70.0), 0.0))
        pedal_eff = np.where(cruise, cruise_pedal, np.where(brake, 0.0, pedal_eff))
        lag_T = cont_lag(pedal_eff, dt, traction_lag_hz)
        lag_F = cont_lag(pedal_eff, dt, fuel_lag_hz)
        gear_idx = np.argmin(np.abs(v[:, None] * ratios[None, :] - 140.0), axis=1)
        omega = v * ratios[gear_idx]
        change = np.r_[False, gear_idx[1:] != gear_idx[:-1]]
        w = round(2.0 * rate_hz)
        near = np.convolve(change.astype(float), np.ones(2 * w + 1), mode="same") > 0
        F_true = polynomial_surface(cT, TRACTION_TERMS, v, lag_T)
        F_true = np.where(brake, -8000.0, F_true)
        F = F_true * (1.0 + noise_frac * rng.standard_normal(n))
        if fuel_truth == "map":
            lam_true = np.maximum(polynomial_surface(cF, _FUEL_TERMS, v, lag_F), 0.0)
        elif fuel_truth == "willans":
            lam_true = willans_fuel_rate_lph(F_true, v, omega, truck)
        else:
            raise ValueError(f"fuel_truth must be 'map' or 'willans', got {fuel_truth!r}")
        lam_true = np.where(brake, 0.0, lam_true)
        lam = np.maximum(lam_true * (1.0 + noise_frac * rng.standard_normal(n)), 0.0)
        mass_valid = np.ones(n, dtype=bool) if mass_change_at is None else t < mass_change_at * duration_s
        pedal_col = np.where(cruise | brake, 0.0, pedal_eff)
        frames.append(
            pd.DataFrame(
                {
                    cols.T_S: t0_s + k * (duration_s + 3600.0) + t,
                    cols.VALID: np.ones(n, dtype=bool),
                    cols.SPEED_MPS: v,
                    cols.ACCEL_MPS2: np.gradient(v, dt),
                    cols.PEDAL_PCT: pedal_col,
                    cols.BRAKE: brake,
                    cols.CRUISE: cruise,
                    cols.CLUTCH: np.zeros(n, dtype=bool),
                    cols.ENGINE_SPEED_RADPS: omega,
                    cols.FUEL_RATE_LPH: lam,
                    cols.GEAR: gear_idx + 1,
                    cols.GEAR_CHANGE: change,
                    cols.NO_GEAR_CHANGE_2S: ~near,
                    cols.MASS_KG: np.full(n, masses[k]),
                    cols.MASS_VALID: mass_valid,
                    cols.TRACTION_FORCE_N: F,
                    "traction_force_true_n": F_true,
                    "fuel_rate_true_lph": lam_true,
                }
            )
        )
    return frames
