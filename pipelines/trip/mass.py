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

from dataclasses import dataclass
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
