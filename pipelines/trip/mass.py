"""Vehicle mass: thesis eq 2.2 on full-power samples, mass-change detection, and least squares (§5.2.1).

Thesis §2.2.5. The weighbridge mass at departure is used when known. The FMS gross weight (from the
air suspension, noisy) is only used to *detect* a mass change: a moving average that moves by more
than 10 % flags one and the data after it are set aside.

Eq 2.2 (as printed, garbled): M = (η P_eng − ½ρC_dA(v + v_wind)²) / (a + g(α + C_rr)). The numerator
mixes a power with a force; the physics around it (force balance of Fig 2-10 with the engine at its
rated power) gives the dimensionally consistent form used here:

    M_est = (η P_eng / v − ½ ρ C_dA (v + v_wind)²) / (a + g (α + C_rr))            (eq 2.2, derived)

evaluated on samples where the engine is assumed at full power (pedal > 95 % for ≥ 2 s, no brake,
no cruise, no gear change within 2 s, engine speed in the power band). The estimates are positively
skewed; a log-normal is fitted and its median is the estimate (4 % error in the thesis, mode/mean
up to 25 %).

Beyond the thesis (§5.2.1 asks for better mass estimation): :func:`fit_mass_least_squares` regresses
the wheel force from the FMS engine torque in the identified gear, minus drag, on
a + g(sin θ + C_rr cos θ) over *all* suitable driving data — recursive least squares
(:func:`rls_mass_trace`, exact for a scalar parameter) whose final value is the batch solution —
with a confidence interval from the residuals of ≈ 1 Hz blocks; and :func:`fit_mass_joint`, the
estimator the flow uses: the mass as a static parameter of the force-balance observation of the
gradient fusion (:mod:`pipelines.trip.gradient`), found by maximising the Kalman-filter likelihood
with the road gradient marginalised (DEM and GPS altitude pin the gradient, so mass and gradient are
not confounded), with a profile-likelihood confidence interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np
import numpy.typing as npt
from scipy import optimize, stats
from scipy import signal as sps

from pipelines.trip import TripInputError
from pipelines.trip.gradient import FusionLikelihood
from pipelines.trip.traction import aero_force_n
from pipelines.truck import G_MPS2, RHO_AIR_KGPM3, TruckSpec

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class LogNormalFit:
    """Log-normal fit of mass estimates [kg]: ln M ~ N(mu, sigma²); median = e^mu (the thesis's estimate)."""

    mu: float
    sigma: float
    n: int

    @property
    def median_kg(self) -> float:
        return float(np.exp(self.mu))

    @property
    def mode_kg(self) -> float:
        return float(np.exp(self.mu - self.sigma**2))

    @property
    def mean_kg(self) -> float:
        return float(np.exp(self.mu + self.sigma**2 / 2))


@dataclass(frozen=True)
class MassFit:
    """A mass estimate [kg] with its confidence interval ``(lo, hi)`` [kg] and sample (block) count.

    ``inertia_kgm2`` is the fitted engine-side rotating inertia J [kg m²] when it was estimated
    alongside the mass (see :func:`inertia_regressor`), else NaN.
    """

    mass_kg: float
    ci_kg: tuple[float, float]
    n_blocks: int
    level: float = 0.95
    inertia_kgm2: float = float("nan")


def full_load_power_w(engine_speed_radps: npt.ArrayLike, truck: TruckSpec, band: str = "power") -> FloatArray:
    """Rated engine power P_eng at the engine speed [W] (Table 2-2), NaN outside the selected band.

    ``band="power"``: P_max between ω_P1 and ω_P2 (the issue's criterion). ``band="full_load"``: the
    whole full-load curve min(T_max ω, P_max) from ω_T1 to ω_P2 (the torque regime of Fig 2-8 too).
    """
    w = np.asarray(engine_speed_radps, dtype=np.float64)
    if band == "power":
        lo, hi = truck.power_band_radps
        return np.where((w >= lo) & (w <= hi), truck.max_power_w, np.nan)
    if band == "full_load":
        lo, hi = truck.torque_band_radps[0], truck.power_band_radps[1]
        return np.where((w >= lo) & (w <= hi), np.minimum(truck.max_torque_nm * w, truck.max_power_w), np.nan)
    raise TripInputError(f"band must be 'power' or 'full_load', got {band!r}")


def held_for(mask: npt.ArrayLike, hold_s: float, rate_hz: float = 20.0) -> BoolArray:
    """True where ``mask`` has been True for at least the last ``hold_s`` seconds (inclusive)."""
    m = np.asarray(mask, dtype=bool)
    k = max(round(hold_s * rate_hz), 1)
    c = np.concatenate(([0], np.cumsum(~m, dtype=np.int64)))
    i = np.arange(m.size)
    lo = np.maximum(i + 1 - k, 0)
    return m & (i + 1 >= k) & (c[i + 1] - c[lo] == 0)


def full_power_mask(
    pedal_pct: npt.ArrayLike,
    brake: npt.ArrayLike,
    cruise: npt.ArrayLike,
    no_gear_change: npt.ArrayLike,
    p_eng_w: npt.ArrayLike,
    *,
    pedal_threshold_pct: float = 95.0,
    hold_s: float = 2.0,
    rate_hz: float = 20.0,
) -> BoolArray:
    """Samples where the engine is assumed at full power (§2.2.5 criteria).

    pedal > ``pedal_threshold_pct`` [%] for ≥ ``hold_s`` [s], brake and cruise off (NaN = unknown →
    excluded), no gear change within 2 s, and a rated power available (engine speed in band).
    """
    p = np.asarray(pedal_pct, dtype=np.float64)
    b = np.asarray(brake, dtype=np.float64)
    c = np.asarray(cruise, dtype=np.float64)
    return (
        held_for(p > pedal_threshold_pct, hold_s, rate_hz)
        & (b < 0.5)
        & (c < 0.5)
        & np.asarray(no_gear_change, dtype=bool)
        & np.isfinite(np.asarray(p_eng_w, dtype=np.float64))
    )


def mass_eq22(
    p_eng_w: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    accel_mps2: npt.ArrayLike,
    grade_rad: npt.ArrayLike,
    truck: TruckSpec,
    wind_mps: float = 0.0,
    rho_kgpm3: float = RHO_AIR_KGPM3,
) -> FloatArray:
    """Per-sample mass estimate of eq 2.2 (derived form, see module docstring) [kg].

    Parameters
    ----------
    p_eng_w : rated engine power at the current engine speed [W]
    speed_mps, accel_mps2, grade_rad : v [m/s], a [m/s²], α [rad]
    truck : η, C_dA, C_rr
    wind_mps : longitudinal effective head-wind speed [m/s]
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        num = truck.drivetrain_efficiency * np.asarray(p_eng_w, dtype=np.float64) / v - aero_force_n(
            v, truck.cda_m2, rho_kgpm3, wind_mps
        )
        den = np.asarray(accel_mps2, dtype=np.float64) + G_MPS2 * (np.asarray(grade_rad, dtype=np.float64) + truck.crr)
        return num / den


def fit_lognormal(mass_kg: npt.ArrayLike) -> LogNormalFit:
    """Maximum-likelihood log-normal fit (location 0) of positive finite mass estimates (§2.2.5, Fig 2-9).

    Raises ``ValueError`` if fewer than 2 usable estimates.
    """
    m = np.asarray(mass_kg, dtype=np.float64)
    m = m[np.isfinite(m) & (m > 0)]
    if m.size < 2:
        raise TripInputError(f"mass_kg: need at least 2 positive finite estimates for a log-normal fit, got {m.size}")
    shape, _, scale = stats.lognorm.fit(m, floc=0.0)
    return LogNormalFit(float(np.log(scale)), float(shape), int(m.size))


def moving_average(x: npt.ArrayLike, window: int) -> FloatArray:
    """Centred NaN-aware moving average over ``window`` samples (NaN where the window holds no data)."""
    xa = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(xa)
    c = np.concatenate(([0.0], np.cumsum(np.where(ok, xa, 0.0))))
    cn = np.concatenate(([0], np.cumsum(ok, dtype=np.int64)))
    i = np.arange(xa.size)
    lo = np.clip(i - window // 2, 0, xa.size)
    hi = np.clip(i - window // 2 + window, 0, xa.size)
    cnt = cn[hi] - cn[lo]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.where(cnt > 0, (c[hi] - c[lo]) / np.maximum(cnt, 1), np.nan)


def detect_mass_change(
    gross_weight_kg: npt.ArrayLike, *, rate_hz: float = 20.0, window_s: float = 60.0, threshold: float = 0.10
) -> int | None:
    """Index of the first detected mass change, or ``None`` (§2.2.5).

    The moving average of the FMS gross weight over ``window_s`` [s] is compared with its first
    value; a relative change above ``threshold`` (thesis: 10 %) flags a mass change.
    """
    ma = moving_average(gross_weight_kg, max(round(window_s * rate_hz), 1))
    ok = np.flatnonzero(np.isfinite(ma))
    if ok.size == 0:
        return None
    ref = ma[ok[0]]
    if not ref > 0:
        return None
    hit = np.flatnonzero(np.abs(ma - ref) > threshold * ref)
    return int(hit[0]) if hit.size else None


def mass_regression_terms(
    wheel_force_n: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    accel_mps2: npt.ArrayLike,
    grade_rad: npt.ArrayLike,
    truck: TruckSpec,
    rho_kgpm3: float = RHO_AIR_KGPM3,
) -> tuple[FloatArray, FloatArray]:
    """``y = F_wheel − F_aero`` [N] and ``φ = a + g(sin θ + C_rr cos θ)`` [m/s²], so that y = M φ (§2.2.6)."""
    th = np.asarray(grade_rad, dtype=np.float64)
    y = np.asarray(wheel_force_n, dtype=np.float64) - aero_force_n(speed_mps, truck.cda_m2, rho_kgpm3)
    phi = np.asarray(accel_mps2, dtype=np.float64) + G_MPS2 * (np.sin(th) + truck.crr * np.cos(th))
    return y, phi


def inertia_regressor(accel_mps2: npt.ArrayLike, gear: npt.ArrayLike, truck: TruckSpec) -> FloatArray:
    """ψ = η (G_gear G_FD / r_wheel)² a [1/(m s²)]: the engine-side rotating inertia J [kg m²] adds J ψ [N].

    Not in the thesis's force balance: with the clutch closed the engine and gearbox inertia J
    accelerate with the truck, seen at the wheels as an extra mass η J (G/r)², large in low gears
    (tens of tonnes in first gear for J ≈ 5 kg m²). Fitting J alongside M removes the gear-dependent
    bias this would otherwise put into the mass. NaN where the gear is unknown.
    """
    g = np.asarray(gear, dtype=np.int64)
    ratios = np.concatenate(([np.nan], np.asarray(truck.gear_ratios, dtype=np.float64)))
    k = ratios[np.clip(g, 0, len(truck.gear_ratios))] * truck.final_drive / truck.wheel_radius_m
    return truck.drivetrain_efficiency * k * k * np.asarray(accel_mps2, dtype=np.float64)


def rotating_mass_kg(gear: npt.ArrayLike, truck: TruckSpec) -> FloatArray:
    """Per-sample equivalent mass of the rotating parts [kg] (:meth:`TruckSpec.rotating_mass_kg`); 0 for gear 0.

    The thesis's balance (eq 2.2, §2.2.6) omits it; the improved estimators subtract
    ``rotating_mass_kg · a`` from the wheel force so that the remaining force accelerates the truck's
    own mass only.
    """
    g = np.asarray(gear, dtype=np.int64)
    table = np.concatenate(([0.0], [truck.rotating_mass_kg(k) for k in range(1, len(truck.gear_ratios) + 1)]))
    return table[np.clip(g, 0, len(truck.gear_ratios))]


def rls_mass_trace(y_n: npt.ArrayLike, phi_mps2: npt.ArrayLike, forgetting: float = 1.0) -> FloatArray:
    """Recursive least-squares mass estimate after each sample [kg] for y = M φ.

    For a scalar parameter RLS with forgetting factor λ is exactly
    M_k = Σ_i λ^(k−i) φ_i y_i / Σ_i λ^(k−i) φ_i², computed here with two first-order recursive filters
    (``scipy.signal.lfilter``) instead of a loop. NaN samples contribute nothing.
    """
    y = np.asarray(y_n, dtype=np.float64)
    p = np.asarray(phi_mps2, dtype=np.float64)
    ok = np.isfinite(y) & np.isfinite(p)
    num = sps.lfilter([1.0], [1.0, -forgetting], np.where(ok, p * y, 0.0))
    den = sps.lfilter([1.0], [1.0, -forgetting], np.where(ok, p * p, 0.0))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.where(den > 0, num / den, np.nan)


def fit_mass_least_squares(
    y_n: npt.ArrayLike,
    phi_mps2: npt.ArrayLike,
    mask: npt.ArrayLike,
    *,
    psi: npt.ArrayLike | None = None,
    block: int = 20,
    level: float = 0.95,
    min_blocks: int = 10,
) -> MassFit:
    """Least-squares mass over ≈ 1 Hz blocks of suitable samples, with a t-interval [kg].

    Model y = M φ (+ J ψ): without ``psi`` M = Σφy/Σφ² (the final value of :func:`rls_mass_trace`
    with λ = 1 on the block data); with ``psi`` (:func:`inertia_regressor`) the rotating inertia J is
    fitted too and the interval on M comes from the 2×2 parameter covariance. A negative J is not
    physical: the fit then falls back to the mass alone.

    Parameters
    ----------
    y_n, phi_mps2 : from :func:`mass_regression_terms`
    mask : suitable samples (engine driving in a known gear, no gear change within 2 s, no brake or
        clutch, moving, before any mass change)
    psi : optional inertia regressor
    block : samples per block; blocks must be fully suitable (their means are the regression data,
        which makes the residuals close to independent for the interval)
    level : confidence level of the interval
    min_blocks : fewer usable blocks raise ``ValueError``
    """
    y = np.asarray(y_n, dtype=np.float64)
    p = np.asarray(phi_mps2, dtype=np.float64)
    cols = [p] if psi is None else [p, np.asarray(psi, dtype=np.float64)]
    m = np.asarray(mask, dtype=bool) & np.isfinite(y)
    for c in cols:
        m &= np.isfinite(c)
    nb = m.size // block
    if nb == 0:
        raise TripInputError(f"mask: no complete block of {block} samples, got {m.size} samples")
    mb = m[: nb * block].reshape(nb, block).all(axis=1)

    def bmean(x: FloatArray) -> FloatArray:
        return np.where(m, x, 0.0)[: nb * block].reshape(nb, block).mean(axis=1)[mb]

    yb = bmean(y)
    X = np.column_stack([bmean(c) for c in cols])
    if yb.size < min_blocks + X.shape[1]:
        raise TripInputError(f"mask: need >= {min_blocks} fully suitable blocks for the mass fit, got {yb.size}")
    beta, *_ = np.linalg.lstsq(X, yb, rcond=None)
    if X.shape[1] == 2 and not beta[1] >= 0:
        return fit_mass_least_squares(y, p, mask, block=block, level=level, min_blocks=min_blocks)
    resid = yb - X @ beta
    dof = max(yb.size - X.shape[1], 1)
    s2 = float(np.dot(resid, resid) / dof)
    cov = s2 * np.linalg.inv(X.T @ X)
    se = float(np.sqrt(cov[0, 0]))
    q = float(stats.t.ppf(0.5 + level / 2, dof))
    M = float(beta[0])
    J = float(beta[1]) if X.shape[1] == 2 else float("nan")
    return MassFit(M, (M - q * se, M + q * se), int(yb.size), level, J)


def fit_mass_joint(
    wheel_force_n: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    accel_mps2: npt.ArrayLike,
    mask: npt.ArrayLike,
    loglik: FusionLikelihood,
    truck: TruckSpec,
    *,
    bounds_kg: tuple[float, float] = (8000.0, 90000.0),
    level: float = 0.95,
    min_samples: int = 200,
    rho_kgpm3: float = RHO_AIR_KGPM3,
) -> MassFit:
    """Maximum-likelihood mass with the road gradient marginalised by the fusion Kalman filter (§5.2.1).

    For a candidate mass M the force balance gives a gradient observation per block,
    θ_fb(M) ≈ (F − F_aero)/(M g) − a/g − C_rr (the small-angle form of
    :func:`~pipelines.trip.gradient.force_balance_grade`, averaged over the ``mask`` samples of each
    block, so the block sums are computed once); ``loglik``
    (:func:`~pipelines.trip.gradient.fusion_loglik_fn`) scores it jointly with the DEM and GPS
    altitude. The maximiser is the estimate; the interval is where the log-likelihood is within
    χ²₁(level)/2 of its maximum (profile likelihood).

    Parameters
    ----------
    wheel_force_n : traction at the wheels from the engine torque, less any rotating-inertia term [N]
    speed_mps, accel_mps2 : v [m/s], a [m/s²]
    mask : samples where the force balance holds (driving torque, known gear, no brake/shift)
    loglik : the trip's :class:`~pipelines.trip.gradient.FusionLikelihood`
    truck : C_dA, C_rr
    bounds_kg : search range [kg]

    Raises ``ValueError`` if fewer than ``min_samples`` samples are usable.
    """
    F = np.asarray(wheel_force_n, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    m = np.asarray(mask, dtype=bool) & np.isfinite(F) & np.isfinite(a)
    if np.count_nonzero(m) < min_samples:
        raise TripInputError(
            f"mask: need >= {min_samples} force-balance samples for the mass fit, got {np.count_nonzero(m)}"
        )
    drive = F - aero_force_n(speed_mps, truck.cda_m2, rho_kgpm3)
    s_drive, cnt = loglik.block_sums(drive, m)
    s_acc, _ = loglik.block_sums(a, m)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        d_mean = np.where(cnt > 0, s_drive / np.maximum(cnt, 1), np.nan)
        a_mean = np.where(cnt > 0, s_acc / np.maximum(cnt, 1), np.nan)

    def nll(M: float) -> float:
        return -loglik.from_blocks(d_mean / (M * G_MPS2) - a_mean / G_MPS2 - truck.crr)

    lo, hi = bounds_kg
    grid = np.geomspace(lo, hi, 13)  # coarse scan against local optima, then refine
    vals = np.array([nll(g) for g in grid])
    i = int(np.argmin(vals))
    res = optimize.minimize_scalar(
        nll, bounds=(grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]), method="bounded", options={"xatol": 10.0}
    )
    M = float(res.x)
    f_max = -float(res.fun)
    drop = float(stats.chi2.ppf(level, 1)) / 2.0

    def g(x: float) -> float:
        return -nll(x) - (f_max - drop)

    m_lo = optimize.brentq(g, lo, M, xtol=20.0) if g(lo) < 0 else lo
    m_hi = optimize.brentq(g, M, hi, xtol=20.0) if g(hi) < 0 else hi
    return MassFit(M, (float(m_lo), float(m_hi)), int(np.count_nonzero(m)), level)


# --------------------------------------------------------------------------------------------- policy
@dataclass(frozen=True)
class MassBounds:
    """Plausibility bounds of the mass estimators [kg].

    Attributes
    ----------
    eq22_sample_kg : per-sample eq 2.2 values outside are dropped before the log-normal fit (a sample with
        a + gα near zero divides by almost nothing: such values are not estimates)
    plausible_kg : a fitted gross mass outside is not a loaded or empty HGV (Table 2-8: 30–44 t laden,
        ≈ 15 t empty) and is not used
    """

    eq22_sample_kg: tuple[float, float] = (1000.0, 200000.0)
    plausible_kg: tuple[float, float] = (5000.0, 100000.0)

    def __post_init__(self) -> None:
        for name in ("eq22_sample_kg", "plausible_kg"):
            lo, hi = getattr(self, name)
            if not 0 < lo < hi:
                raise TripInputError(f"MassBounds.{name} must be (lo, hi) with 0 < lo < hi [kg], got {(lo, hi)!r}")

    def plausible(self, mass_kg: float) -> bool:
        lo, hi = self.plausible_kg
        return lo < mass_kg < hi


class MassMethod(StrEnum):
    """Where the mass used for the force balance came from, best first."""

    WEIGHBRIDGE = "weighbridge"
    POSTERIOR = "force_balance_posterior"  # force-balance likelihood × FMS gross-weight prior
    FORCE_BALANCE = "force_balance"  # force-balance likelihood alone (no prior reading)
    JOINT_ML = "joint_ml"
    LEAST_SQUARES = "least_squares"
    EQ22 = "eq2.2"
    FMS_GROSS_WEIGHT = "fms_gross_weight"
    NOMINAL = "nominal"


@dataclass(frozen=True)
class MassChoice:
    """The mass used for the trip's force balance [kg] and the best estimate with its 95 % interval.

    Attributes
    ----------
    mass_kg, method : the mass used and where it came from (:class:`MassMethod` value)
    improved : the best plausible improved estimate (joint ML, else least squares) or ``None``
    improved_method : its method name
    """

    mass_kg: float
    method: str
    improved: MassFit | None
    improved_method: str | None

    @property
    def measured(self) -> bool:
        """True when the mass comes from the weighbridge or an estimator (not an FMS reading or the nominal)."""
        return self.method not in (MassMethod.FMS_GROSS_WEIGHT, MassMethod.NOMINAL)


def select_mass(
    *,
    weighbridge_kg: float | None,
    improved: list[tuple[str, MassFit | None]],
    eq22_kg: float | None,
    fms_kg: float | None,
    nominal_kg: float,
    bounds: MassBounds = MassBounds(),
) -> MassChoice:
    """The mass-selection policy of the trip flow (§2.2.5 and beyond).

    Order: the weighbridge mass at departure when known (the thesis's reference); else the first plausible
    improved estimate of ``improved`` (in preference order, e.g. joint ML then least squares, §5.2.1); else
    the eq 2.2 log-normal median; else the FMS gross weight at departure (air-suspension reading, noisy);
    else the truck's nominal mass. Improved estimates outside ``bounds.plausible_kg`` are not used.
    """
    best_name, best = next(((m, f) for m, f in improved if f is not None and bounds.plausible(f.mass_kg)), (None, None))
    if weighbridge_kg is not None:
        return MassChoice(float(weighbridge_kg), MassMethod.WEIGHBRIDGE.value, best, best_name)
    if best is not None:
        return MassChoice(float(best.mass_kg), str(best_name), best, best_name)
    if eq22_kg is not None:
        return MassChoice(float(eq22_kg), MassMethod.EQ22.value, None, None)
    if fms_kg is not None and fms_kg > 0:
        return MassChoice(float(fms_kg), MassMethod.FMS_GROSS_WEIGHT.value, None, None)
    return MassChoice(float(nominal_kg), MassMethod.NOMINAL.value, None, None)


# --------------------------------------------------------------------------------------------- posterior
#: head-wind terms of the force balance: ½ρC_dA (v + w)|v + w| ≈ ½ρC_dA (v² + 2 v w) with w = W_x cos h + W_y sin h
WIND_TERMS = ("v_cos_heading", "v_sin_heading")


@dataclass(frozen=True)
class MassModel:
    """Assumptions of the force-balance mass posterior (:func:`fit_mass_force_balance`, :func:`mass_posterior`).

    Attributes
    ----------
    block_s : the regression works on block means of this length [s] (the accelerometer's white noise averages
        down over all its samples in a block; the FMS signals come at 10–50 Hz)
    min_fill : a block is used when at least this share of its samples are suitable [-]
    cluster_s : residuals are summed over clusters of this length for the standard error [s] (grade and
        misalignment errors are correlated over many blocks; a cluster-robust variance counts them once)
    se_inflation : factor on the cluster-robust standard error of 1/M with the accelerometer regressor. On the
        tuning fleets (default ``simulate-fleet``, seeds 1–20, 208 mass segments) the plain interval covered
        the truth on 95.2 % of segments alone and 96.6 % with the FMS prior (1.1: 96.2 / 98.1 %; 1.5: 99.0 /
        99.5 %). With 1.1, check fleets missed at |z| 2.4–3.2 (seeds 44–46: 2 of 16 departures; Monaco's real
        roads: 2 of 11) — heavier tails than the tuning set — so 1.5: a wider honest interval. Checked on
        seeds 41–43 (``tests/trip/test_mass_acceptance.py``) and 47–49, Monaco seed 3, Harrisburg seed 1
    se_inflation_grade_dem, se_inflation_grade_gps : the same without an accelerometer, z = a + g sin θ from
        a gradient fused with a DEM, or from GPS altitude only (its errors are correlated over kilometres and
        correlate with the force on hills): the 95th percentile of |z| on seeds 1–5 was 3.8 and 5.3; on seeds
        6–8 the inflated intervals covered 97 % and 100 % of 32 segments
    cda_rel_std : assumed 1-σ relative error of C_dA·ρ (the truck's drag area from a generic model, air
        density not measured) [-]; propagated into the interval by refitting at C_dA (1 ± cda_rel_std)
    noise_floor_mps2 : 1-σ of the specific-force measurement besides its stated per-sample std [m/s²]
        (weights of the grade path: 1 / (floor² + g² σ_θ²))
    min_blocks : fewer usable blocks: no force-balance likelihood
    fms_calibration_rel : assumed 1-σ relative calibration error of the FMS gross weight (air-suspension
        load sensing; its prior is the segment's mean reading with this uncertainty) [-]
    fms_block_s : block length for the statistical error of the mean gross-weight reading [s]
    weighbridge_rel : tolerance given to a weighbridge mass in the per-sample interval [-]
    grid_kg : (lo, hi, n) of the mass grid on which the posterior is evaluated [kg, kg, -]
    eq22_in_posterior : multiply eq 2.2's likelihood (:func:`fit_mass_eq22_likelihood`) into the posterior where
        the gradient comes from a DEM. Off: on the tuning fleets (seeds 1–10, 48, Monaco 1; 31 departures with
        full-power samples) it was neutral (median |error| 0.92 vs 0.89 %, rms 1.28 vs 1.33 %), and on the first check
        fleets (seeds 50–52 with their DEM) it made the departure mass worse on the eq-2.2 trips (0.44 vs
        0.35 %, 1.23 vs 0.25 %, 1.67 vs 1.22 %): eq 2.2's error with a DEM is at times a bias common to all its
        clusters (12 % on seed 51), which their scatter does not show
    eq22_min_clusters : eq 2.2's full-power samples enter the posterior (:func:`fit_mass_eq22_likelihood`)
        only from at least this many ``cluster_s`` clusters (its standard error is their scatter)
    eq22_crr_rel_std : assumed 1-σ relative error of the rolling-resistance coefficient eq 2.2 takes as known
        (the force balance fits it; eq 2.2 cannot) [-]; propagated by recomputing at C_rr (1 + eq22_crr_rel_std)
    eq22_se_inflation : factor on eq 2.2's standard error of ln M (see :func:`fit_mass_eq22_likelihood`): with
        1.5 the truth lay outside ±1.96 σ of eq 2.2's likelihood alone on 1 of 31 departures (seeds 1–10, 48,
        Monaco 1; 3 %; 23 % with 1.0, 13 % with 1.25)
    """

    block_s: float = 1.0
    min_fill: float = 0.5
    cluster_s: float = 60.0
    se_inflation: float = 1.5
    se_inflation_grade_dem: float = 2.0
    se_inflation_grade_gps: float = 2.8
    cda_rel_std: float = 0.10
    noise_floor_mps2: float = 0.1
    min_blocks: int = 60
    fms_calibration_rel: float = 0.05
    fms_block_s: float = 60.0
    weighbridge_rel: float = 0.005
    grid_kg: tuple[float, float, int] = (3000.0, 120000.0, 4000)
    eq22_in_posterior: bool = False
    eq22_min_clusters: int = 3
    eq22_crr_rel_std: float = 0.10
    eq22_se_inflation: float = 1.5

    def __post_init__(self) -> None:
        for name in (
            "block_s",
            "cluster_s",
            "se_inflation",
            "se_inflation_grade_dem",
            "se_inflation_grade_gps",
            "fms_block_s",
            "eq22_se_inflation",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise TripInputError(f"MassModel.{name} must be a finite number > 0, got {v!r}")
        for name in ("cda_rel_std", "noise_floor_mps2", "fms_calibration_rel", "weighbridge_rel", "eq22_crr_rel_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise TripInputError(f"MassModel.{name} must be a finite number >= 0, got {v!r}")
        if not 0 < self.min_fill <= 1:
            raise TripInputError(f"MassModel.min_fill must be in (0, 1], got {self.min_fill!r}")
        if self.eq22_min_clusters < 2:
            raise TripInputError(f"MassModel.eq22_min_clusters must be >= 2, got {self.eq22_min_clusters!r}")
        lo, hi, n = self.grid_kg
        if not (0 < lo < hi and n >= 100):
            raise TripInputError(
                f"MassModel.grid_kg must be (lo, hi, n) with 0 < lo < hi [kg], n >= 100, got {self.grid_kg!r}"
            )


@dataclass(frozen=True)
class MassPrior:
    """A normal prior N(mean_kg, std_kg²) on the gross mass [kg] and where it came from (e.g. ``fms_gross_weight``)."""

    mean_kg: float
    std_kg: float
    source: str

    def logpdf(self, mass_kg: FloatArray) -> FloatArray:
        return -0.5 * ((mass_kg - self.mean_kg) / self.std_kg) ** 2


def fms_mass_prior(
    gross_weight_kg: npt.ArrayLike, mask: npt.ArrayLike, *, rate_hz: float = 20.0, model: MassModel = MassModel()
) -> MassPrior | None:
    """Prior on the gross mass from the FMS gross weight over ``mask`` (one mass segment) [kg] (§2.2.5).

    The air-suspension reading wanders by tonnes over seconds (load transfer, suspension oscillation) but is
    the only on-board weighing. The prior mean is the mean of the finite readings in ``mask``; its 1-σ combines
    the statistical error of that mean (from means over ``model.fms_block_s`` blocks, which are close to
    independent) with an assumed calibration error ``model.fms_calibration_rel`` of the reading — the thesis
    reports the reading as unreliable, so it is a prior, never the answer. ``None`` without finite readings.
    """
    w = np.asarray(gross_weight_kg, dtype=np.float64)
    m = np.asarray(mask, dtype=bool) & np.isfinite(w) & (w > 0)
    if not m.any():
        return None
    mean = float(w[m].mean())
    k = max(round(model.fms_block_s * rate_hz), 1)
    b = np.flatnonzero(m) // k
    _, inv, counts = np.unique(b, return_inverse=True, return_counts=True)
    blocks = np.bincount(inv, weights=w[m]) / counts
    se = float(blocks.std(ddof=1) / np.sqrt(blocks.size)) if blocks.size >= 3 else 0.1 * mean
    return MassPrior(mean, float(np.hypot(se, model.fms_calibration_rel * mean)), "fms_gross_weight")


@dataclass(frozen=True)
class ForceBalanceFit:
    """Likelihood of the gross mass from the force balance, as a regression on 1/M (beyond the thesis, §5.2.1).

    Attributes
    ----------
    inv_mass_per_kg, inv_mass_se_per_kg : estimate of β = 1/M [1/kg] and its standard error (cluster-robust,
        drag-area uncertainty added, × ``MassModel.se_inflation``)
    dof : degrees of freedom of the Student-t likelihood (clusters − parameters)
    n_blocks, n_clusters : blocks and clusters used
    regressor : ``accelerometer`` (phone specific force) or ``grade`` (kinematic acceleration + g sin θ)
    wind_fitted : the head-wind terms were fitted (heading known)
    """

    inv_mass_per_kg: float
    inv_mass_se_per_kg: float
    dof: int
    n_blocks: int
    n_clusters: int
    regressor: str
    wind_fitted: bool

    def loglik(self, mass_kg: npt.ArrayLike) -> FloatArray:
        """Log-likelihood of the masses ``mass_kg`` [kg] (Student-t in 1/M, up to a constant)."""
        m = np.asarray(mass_kg, dtype=np.float64)
        return stats.t.logpdf((1.0 / m - self.inv_mass_per_kg) / self.inv_mass_se_per_kg, self.dof)

    def mass_fit(self, level: float = 0.95, bounds_kg: tuple[float, float] = (3000.0, 120000.0)) -> MassFit:
        """The likelihood alone as an estimate: M = 1/β̂ with the t-interval of β inverted [kg] (clipped to bounds)."""
        q = float(stats.t.ppf(0.5 + level / 2, self.dof))
        b, s = self.inv_mass_per_kg, self.inv_mass_se_per_kg
        lo = 1.0 / (b + q * s) if b + q * s > 0 else bounds_kg[0]
        hi = 1.0 / (b - q * s) if b - q * s > 0 else bounds_kg[1]
        M = 1.0 / b if b > 0 else float("nan")
        return MassFit(M, (max(lo, bounds_kg[0]), min(hi, bounds_kg[1])), self.n_blocks, level)


def _block_means(x: FloatArray, m: BoolArray, k: int, keep: BoolArray, cnt: npt.NDArray[np.int64]) -> FloatArray:
    nb = keep.size
    s = np.where(m, x, 0.0)[: nb * k].reshape(nb, k).sum(axis=1)
    return (s / np.maximum(cnt, 1))[keep]


def _wls_inverse_mass(
    X: FloatArray, z: FloatArray, w: FloatArray, cluster: npt.NDArray[np.int64]
) -> tuple[float, float, int]:
    """WLS of z on X with weights w; β₀ and its cluster-robust standard error; number of clusters."""
    sw = np.sqrt(w)
    beta, *_ = np.linalg.lstsq(X * sw[:, None], z * sw, rcond=None)
    r = z - X @ beta
    Xw = X * w[:, None]
    bread = np.linalg.inv(X.T @ Xw)
    _, inv = np.unique(cluster, return_inverse=True)
    ng = int(inv.max()) + 1
    scores = np.zeros((ng, X.shape[1]))
    np.add.at(scores, inv, Xw * r[:, None])
    cov = bread @ (scores.T @ scores) @ bread * ng / max(ng - 1, 1)
    return float(beta[0]), float(np.sqrt(max(cov[0, 0], 0.0))), ng


def fit_mass_force_balance(
    drive_force_n: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    specific_force_mps2: npt.ArrayLike,
    mask: npt.ArrayLike,
    truck: TruckSpec,
    *,
    heading_deg: npt.ArrayLike | None = None,
    specific_force_std_mps2: npt.ArrayLike | None = None,
    regressor: str = "accelerometer",
    rate_hz: float = 20.0,
    model: MassModel = MassModel(),
    rho_kgpm3: float = RHO_AIR_KGPM3,
) -> ForceBalanceFit:
    """Force-balance likelihood of the gross mass over all usable samples of one mass segment (§2.2.6, §5.2.1).

    The balance of Fig 2-10, M (a + g sin θ) = F − ½ρC_dA (v + w)|v + w| − M g C_rr cos θ, is solved for the
    *specific force* z = a + g sin θ — measured directly by the phone's longitudinal accelerometer (no
    gradient needed), or the kinematic acceleration plus g sin θ of the estimated gradient — and written
    as a linear regression on 1 s block means::

        z = β (F − ½ρC_dA v|v|) + c + γ₁ v cos h + γ₂ v sin h + ε,      β = 1/M

    The intercept c takes −g C_rr cos θ ≈ const (so C_rr need not be known) and an accelerometer's
    pitch-mounting bias. γ₁, γ₂ take a steady wind — thesis eq 2.2's v_wind, which the thesis took from
    weather logs — as the head-wind w = W_x cos h + W_y sin h at heading h, linearised. The force F is
    exact from the FMS torque and the noise is in z, so regressing z on F (not F on z, as eq 2.2 does) has
    no errors-in-variables bias; the accelerometer's block means average all its samples (at 100 Hz its
    white noise averages down ten-fold in a second). The standard error of β is cluster-robust over
    ``model.cluster_s`` (gradient and mounting errors are correlated in time), the drag-area uncertainty
    ``model.cda_rel_std`` is added by refitting, and the result is inflated by ``model.se_inflation``.

    Parameters
    ----------
    drive_force_n : traction at the wheels from the engine torque less the rotating parts' inertia [N]
    speed_mps : v [m/s]; specific_force_mps2 : z [m/s²] (accelerometer, or a + g sin θ)
    mask : samples where the balance holds (driving torque, known gear, no shift/brake/clutch/retarder)
    truck : C_dA [m²]
    heading_deg : GPS bearing [deg]; without it no wind terms are fitted
    specific_force_std_mps2 : per-sample 1-σ of z [m/s²] (e.g. g σ_θ of the gradient), weights the blocks
    regressor : label of z (``accelerometer`` | ``grade``)

    Raises ``ValueError`` (:class:`~pipelines.trip.TripInputError`) with fewer than ``model.min_blocks``
    usable blocks or a singular design.
    """
    F = np.asarray(drive_force_n, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    z = np.asarray(specific_force_mps2, dtype=np.float64)
    m = np.asarray(mask, dtype=bool) & np.isfinite(F) & np.isfinite(v) & np.isfinite(z)
    wind = heading_deg is not None
    h = np.radians(np.asarray(heading_deg, dtype=np.float64)) if heading_deg is not None else np.zeros(v.size)
    if wind:
        m &= np.isfinite(h)
    zs = np.asarray(specific_force_std_mps2, dtype=np.float64) if specific_force_std_mps2 is not None else None
    if zs is not None:
        m &= np.isfinite(zs)
    k = max(round(model.block_s * rate_hz), 1)
    nb = m.size // k
    cnt = m[: nb * k].reshape(nb, k).sum(axis=1)
    keep = cnt >= max(math.ceil(model.min_fill * k), 1)
    if int(keep.sum()) < model.min_blocks:
        raise TripInputError(
            f"mask: need >= {model.min_blocks} usable {model.block_s:g} s blocks for the force-balance mass, "
            f"got {int(keep.sum())}"
        )
    kd = 0.5 * rho_kgpm3 * truck.cda_m2

    def bm(x: FloatArray) -> FloatArray:
        return _block_means(x, m, k, keep, cnt)

    cols = [bm(F - kd * v * np.abs(v)), np.ones(int(keep.sum()))]
    if wind:
        cols += [bm(v * np.cos(h)), bm(v * np.sin(h))]
    X = np.column_stack(cols)
    zb = bm(z)
    var = model.noise_floor_mps2**2 + (bm(zs) ** 2 if zs is not None else 0.0)
    w = (cnt[keep] / k) / var
    idx = np.flatnonzero(keep)
    cluster = (idx * model.block_s // model.cluster_s).astype(np.int64)
    if np.linalg.matrix_rank(X) < X.shape[1]:
        raise TripInputError("mask: the force-balance design is singular (no variation in force or heading)")
    beta, se, ng = _wls_inverse_mass(X, zb, w, cluster)
    # drag area: refit with C_dA (1 + r); the change of β is its 1-σ contribution
    X2 = X.copy()
    X2[:, 0] = bm(F - (1.0 + model.cda_rel_std) * kd * v * np.abs(v))
    beta2, _, _ = _wls_inverse_mass(X2, zb, w, cluster)
    se_total = float(np.hypot(se, beta2 - beta)) * model.se_inflation
    dof = max(ng - X.shape[1], 1)
    return ForceBalanceFit(beta, se_total, dof, int(keep.sum()), ng, regressor, wind)


@dataclass(frozen=True)
class Eq22Likelihood:
    """Likelihood of the gross mass from eq 2.2 on full-power samples (§2.2.5), for the posterior.

    Attributes
    ----------
    log_mass : mean over ``MassModel.cluster_s`` clusters of the per-sample ln M of eq 2.2 [ln kg]
    log_se : its standard error (scatter of the cluster means, C_dA and C_rr uncertainty, × inflation) [-]
    dof : degrees of freedom of the Student-t likelihood (clusters − 1)
    n_samples, n_clusters : full-power samples and clusters used
    """

    log_mass: float
    log_se: float
    dof: int
    n_samples: int
    n_clusters: int

    @property
    def mass_kg(self) -> float:
        return float(np.exp(self.log_mass))

    def loglik(self, mass_kg: npt.ArrayLike) -> FloatArray:
        """Log-likelihood of the masses ``mass_kg`` [kg] (Student-t in ln M, up to a constant)."""
        m = np.asarray(mass_kg, dtype=np.float64)
        return stats.t.logpdf((np.log(m) - self.log_mass) / self.log_se, self.dof)


def fit_mass_eq22_likelihood(
    p_eng_w: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    accel_mps2: npt.ArrayLike,
    grade_rad: npt.ArrayLike,
    mask: npt.ArrayLike,
    truck: TruckSpec,
    *,
    sample_bounds_kg: tuple[float, float] = (5000.0, 80000.0),
    wind_mps: float = 0.0,
    rate_hz: float = 20.0,
    model: MassModel = MassModel(),
    rho_kgpm3: float = RHO_AIR_KGPM3,
) -> Eq22Likelihood:
    """Eq 2.2 on the full-power samples ``mask`` of one mass segment as a likelihood with an honest spread.

    Eq 2.2 (:func:`mass_eq22`) gives a mass per full-power sample from the rated power and the gradient; its
    samples are far from independent (a climb at full power lasts a minute; the gradient's and the wind's
    errors are correlated along it). So ln M is averaged per ``model.cluster_s`` cluster and the standard
    error of the mean of those cluster means is their own scatter / √n (Student-t, n − 1 dof). Eq 2.2 takes
    C_dA and C_rr as known, which the force balance does not need: their assumed errors
    (``model.cda_rel_std``, ``model.eq22_crr_rel_std``) are added by recomputing at the shifted values, and
    the total is inflated by ``model.eq22_se_inflation``. Samples outside ``sample_bounds_kg`` are dropped
    (as for the log-normal fit). The result is meant for a gradient from a DEM: with GPS altitude alone the
    gradient on long climbs is biased the same way in every cluster, which no scatter shows.

    Raises ``ValueError`` (:class:`~pipelines.trip.TripInputError`) with fewer than ``model.eq22_min_clusters``
    clusters of usable samples.
    """
    P = np.asarray(p_eng_w, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    th = np.asarray(grade_rad, dtype=np.float64)
    lo, hi = sample_bounds_kg

    def logm(t: TruckSpec) -> FloatArray:
        return np.log(np.clip(mass_eq22(P, v, a, th, t, wind_mps, rho_kgpm3), 1.0, None))

    with np.errstate(invalid="ignore", divide="ignore"):
        m22 = mass_eq22(P, v, a, th, truck, wind_mps, rho_kgpm3)
        ok = np.asarray(mask, dtype=bool) & np.isfinite(m22) & (m22 > lo) & (m22 < hi)
    idx = np.flatnonzero(ok)
    cl = (idx / rate_hz // model.cluster_s).astype(np.int64)
    _, inv, cnt = np.unique(cl, return_inverse=True, return_counts=True)
    nc = int(cnt.size)
    if nc < model.eq22_min_clusters:
        raise TripInputError(
            f"mask: eq 2.2 likelihood needs full-power samples in >= {model.eq22_min_clusters} "
            f"{model.cluster_s:g} s clusters, got {nc}"
        )

    def mean_log(x: FloatArray) -> float:
        with np.errstate(invalid="ignore", divide="ignore"):
            return float(np.mean(np.bincount(inv, weights=x[idx]) / cnt))

    lm = logm(truck)
    cmeans = np.bincount(inv, weights=lm[idx]) / cnt
    mu = float(cmeans.mean())
    se = float(cmeans.std(ddof=1) / np.sqrt(nc))
    d_cda = mean_log(logm(replace(truck, cda_m2=truck.cda_m2 * (1 + model.cda_rel_std)))) - mu
    d_crr = mean_log(logm(replace(truck, crr=truck.crr * (1 + model.eq22_crr_rel_std)))) - mu
    total = float(np.sqrt(se**2 + d_cda**2 + d_crr**2)) * model.eq22_se_inflation
    return Eq22Likelihood(mu, total, nc - 1, int(idx.size), nc)


def mass_posterior(
    likelihood: ForceBalanceFit | None,
    prior: MassPrior | None,
    *,
    eq22: Eq22Likelihood | None = None,
    level: float = 0.95,
    model: MassModel = MassModel(),
) -> MassFit:
    """Posterior median and equal-tailed ``level`` interval of the gross mass [kg] on a grid.

    p(M | data) ∝ L(M) L₂₂(M) p(M): the force-balance likelihood (:func:`fit_mass_force_balance`), eq 2.2's
    likelihood on full-power samples where it could be formed (:func:`fit_mass_eq22_likelihood`; its data —
    the rated power and the gradient — are not in the force balance with the accelerometer, and its errors
    are treated as independent of it) and the prior (:func:`fms_mass_prior`, or uniform over
    ``model.grid_kg`` when there is none). With only a prior, the posterior is the prior. Raises
    ``ValueError`` when the force-balance likelihood and the prior are both ``None``.
    """
    if likelihood is None and prior is None:
        raise TripInputError("mass_posterior: needs a force-balance likelihood or a prior")
    lo, hi, n = model.grid_kg
    grid = np.linspace(lo, hi, int(n))
    logp = np.zeros(grid.size)
    if likelihood is not None:
        logp += likelihood.loglik(grid)
    if eq22 is not None:
        logp += eq22.loglik(grid)
    if prior is not None:
        logp += prior.logpdf(grid)
    p = np.exp(logp - logp.max())
    cdf = np.cumsum(p)
    cdf /= cdf[-1]
    q = np.interp([0.5 - level / 2, 0.5, 0.5 + level / 2], cdf, grid)
    n_blocks = likelihood.n_blocks if likelihood is not None else 0
    return MassFit(float(q[1]), (float(q[0]), float(q[2])), n_blocks, level)


@dataclass(frozen=True)
class MassSegment:
    """A stretch of a trip with one gross mass (between detected mass changes, §2.2.5).

    Attributes
    ----------
    i_start, i_end : sample range [i_start, i_end) on the trip grid; i_settled : first sample after the change
        where the truck moves again (the mass is settled; estimators use samples from here)
    mass_kg, ci_kg : the mass used for these samples and its interval [kg] (``None``: unknown)
    method : where it came from (:class:`MassMethod` value)
    posterior : the force-balance posterior of the segment (``None`` if it could not be formed)
    likelihood : the force-balance likelihood alone (``None`` with too few samples)
    prior : the FMS gross-weight prior (``None`` without readings)
    eq22 : eq 2.2's likelihood in the posterior (``None``: not formed — no DEM gradient or too few
        full-power clusters)
    """

    i_start: int
    i_settled: int
    i_end: int
    mass_kg: float
    ci_kg: tuple[float, float] | None
    method: str
    posterior: MassFit | None
    likelihood: ForceBalanceFit | None
    prior: MassPrior | None
    eq22: Eq22Likelihood | None = None


def mass_change_points(
    gross_weight_kg: npt.ArrayLike,
    moving: npt.ArrayLike,
    *,
    rate_hz: float = 20.0,
    window_s: float = 60.0,
    threshold: float = 0.10,
    confirm_s: float = 300.0,
) -> list[tuple[int, int]]:
    """Every detected mass change as ``(i_change, i_settled)`` (§2.2.5, repeated after each change).

    As :func:`detect_mass_change`, a change is flagged where the ``window_s`` moving average of the FMS gross
    weight leaves the reference (the median reading since the segment began) by more than ``threshold``.
    A payload is loaded or dropped at a stop, so the mass is settled at the first ``moving`` sample after
    the flag (one window later if flagged while moving). The flag is confirmed only if the median reading
    over the next ``confirm_s`` [s] of settled data (or what is left of the trip) also differs from the
    reference by more than ``threshold``: the reading wanders by tonnes, and on a light truck 10 % is
    within its wander, so an unconfirmed flag is not a change.
    """
    gw = np.asarray(gross_weight_kg, dtype=np.float64)
    mv = np.asarray(moving, dtype=bool)
    win = max(round(window_s * rate_hz), 1)
    conf = max(round(confirm_s * rate_hz), 1)
    ma = moving_average(gw, win)
    n = gw.size
    out: list[tuple[int, int]] = []
    seg0 = 0  # first settled sample of the current segment
    start = 0  # where the search resumes
    while start < n:
        ref_src = gw[seg0 : max(start, seg0 + conf)]
        ref_src = ref_src[np.isfinite(ref_src)]
        if ref_src.size == 0 or not np.median(ref_src) > 0:
            ok = np.flatnonzero(np.isfinite(gw[start:]))
            if ok.size == 0:
                break
            seg0 = start = start + int(ok[0])
            continue
        ref = float(np.median(ref_src))
        scan = max(start, seg0 + win // 2)
        with np.errstate(invalid="ignore"):
            hit = np.flatnonzero(np.abs(ma[scan:] - ref) > threshold * ref)
        if hit.size == 0:
            break
        i = scan + int(hit[0])
        after = np.flatnonzero(mv[i:])
        settled = i + int(after[0]) if after.size else n
        if settled == i:  # flagged while moving: wait for the window to clear the old readings
            settled = min(i + win, n)
        new = gw[settled : settled + conf]
        new = new[np.isfinite(new)]
        if new.size and abs(float(np.median(new)) - ref) > threshold * ref:
            out.append((i, settled))
            seg0 = start = settled
        else:  # not confirmed: resume after this excursion of the moving average
            with np.errstate(invalid="ignore"):
                back = np.flatnonzero(~(np.abs(ma[i:] - ref) > threshold * ref))
            start = i + (int(back[0]) if back.size else n - i) + 1
    return out
