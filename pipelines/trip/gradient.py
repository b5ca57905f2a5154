"""Road gradient: thesis eq 2.1 from a ground-elevation source, and a fused estimate (§5.2.2).

Eq 2.1: θ_road = Δh / (v t_s) — the change of ground elevation between two time steps divided by
the distance travelled. The thesis takes h from a map service and rules out GPS altitude; GPS
altitude is used here only as a labelled fallback when no elevation source is available.

Beyond the thesis (§5.2.2 asks for better gradient sources): :func:`fuse_gradient`, a Kalman filter +
Rauch–Tung–Striebel smoother along the travelled distance with state x = [h, θ, b]: road elevation
h [m], gradient θ [rad] (a random walk in distance) and the GPS altitude bias b [m] (a slow random
walk in time: the thesis notes an inconsistent offset, Fig 2-7). Observations are

- DEM elevation  z = h + ε_dem  (σ_dem; its errors are spatially correlated, so one independent
  observation is counted per ``dem_corr_m`` metres),
- GPS altitude   z = h + b + ε_gps,
- the vehicle's own force balance (§2.2.6 solved for the grade where the engine drives the wheels
  in a known gear, no braking): z = θ + ε_fb.

The smoother runs on ≈ 1 Hz blocks of the 20 Hz grid (a compiled loop over blocks) and returns θ
with its 1-σ uncertainty.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from pipelines.trip.filtering import lowpass_runs
from pipelines.truck import G_MPS2

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FusionParams:
    """Noise model of :func:`fuse_gradient` (SI units).

    Attributes
    ----------
    sigma_dem_m : DEM elevation error std [m]
    dem_corr_m : correlation length of DEM errors along the road [m]
    sigma_gps_m : GPS altitude white-noise std [m]
    gps_corr_s : correlation time of GPS altitude noise [s]
    sigma_fb_rad : force-balance grade error std per block [rad]
    q_grade_rad2pm : gradient random-walk intensity [rad²/m]
    q_height_m2pm : elevation model error intensity [m²/m]
    q_bias_m2ps : GPS bias random-walk intensity [m²/s]
    block : grid samples per smoother step (20 → 1 Hz at 20 Hz)
    """

    sigma_dem_m: float = 2.0
    dem_corr_m: float = 60.0
    sigma_gps_m: float = 4.0
    gps_corr_s: float = 10.0
    sigma_fb_rad: float = 0.006
    q_grade_rad2pm: float = 5e-6
    q_height_m2pm: float = 1e-3
    q_bias_m2ps: float = 0.01
    block: int = 20


@dataclass(frozen=True)
class GradientEstimate:
    """Gradient on the 20 Hz grid [rad], its 1-σ uncertainty [rad] (NaN if unknown) and the method label."""

    grade_rad: FloatArray
    grade_std_rad: FloatArray
    method: str
    elevation_m: FloatArray | None = None


def grade_eq21(
    elevation_m: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    rate_hz: float = 20.0,
    min_speed_mps: float = 2.0,
    filter_cutoff_hz: float | None = 1.0,
) -> FloatArray:
    """Thesis eq 2.1, θ = Δh / (v t_s) [rad], on a uniform grid.

    Δh is the forward difference of the elevation [m] between grid samples, v the mean speed over the
    step [m/s], t_s = 1/rate_hz [s]. Below ``min_speed_mps`` the ratio is ill-conditioned: the last
    valid gradient is held (first valid one before it). The result is low-pass filtered like every
    signal of §2.2.1 (set ``filter_cutoff_hz=None`` for the raw ratio). All-NaN if nothing is valid.
    """
    h = np.asarray(elevation_m, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    n = h.size
    th = np.full(n, np.nan)
    if n < 2:
        return th
    vm = 0.5 * (v[1:] + v[:-1])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        step = (h[1:] - h[:-1]) / (vm / rate_hz)
    step[~(vm >= min_speed_mps)] = np.nan
    th[1:] = step
    th[0] = th[1]
    th = _hold_fill(th)
    if filter_cutoff_hz is not None:
        th = lowpass_runs(th, cutoff_hz=filter_cutoff_hz, rate_hz=rate_hz)
    return th


def _hold_fill(x: FloatArray) -> FloatArray:
    """Forward-fill NaNs with the last finite value, back-fill the leading ones."""
    ok = np.isfinite(x)
    if not ok.any():
        return x.copy()
    idx = np.where(ok, np.arange(x.size), 0)
    np.maximum.accumulate(idx, out=idx)
    out = x[idx]
    first = int(np.argmax(ok))
    out[:first] = x[first]
    return out


def force_balance_grade(
    wheel_force_n: npt.ArrayLike, accel_mps2: npt.ArrayLike, aero_n: npt.ArrayLike, mass_kg: npt.ArrayLike, crr: float
) -> FloatArray:
    """Gradient implied by the force balance (§2.2.6 solved for θ) [rad].

    sin θ + C_rr cos θ = (F − M a − F_aero) / (M g); with small θ this is θ ≈ (F − M a − F_aero)/(M g) − C_rr.
    NaN where the inputs are NaN or the implied |sin θ| > 0.3.
    """
    F = np.asarray(wheel_force_n, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    mass_kg = np.asarray(mass_kg, dtype=np.float64)  # scalar or per sample (segment-wise mass)
    s = (F - mass_kg * a - np.asarray(aero_n, dtype=np.float64)) / (mass_kg * G_MPS2)
    # solve sin θ + crr cos θ = s exactly: R sin(θ + φ) = s with R = √(1 + crr²), φ = atan(crr)
    R = np.hypot(1.0, crr)
    with np.errstate(invalid="ignore"):
        th = np.arcsin(np.clip(s / R, -1, 1)) - np.arctan(crr)
    th[~(np.abs(s) < 0.3)] = np.nan
    return th


def _block_mean(x: FloatArray, k: int) -> FloatArray:
    n = x.size
    m = -(-n // k)
    pad = np.full(m * k, np.nan)
    pad[:n] = x
    r = pad.reshape(m, k)
    cnt = np.sum(np.isfinite(r), axis=1)
    s = np.nansum(r, axis=1)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)


@numba.njit(inline="always", cache=True, nogil=True)
def _predict(
    x0_: float,
    x1: float,
    P00: float,
    P01: float,
    P02: float,
    P11: float,
    P12: float,
    P22: float,
    d: float,
    dtk: float,
    q_th: float,
    q_h: float,
    q_b: float,
):  # pragma: no cover - compiled
    """Time update over a step of ``d`` metres (``dtk`` seconds): h += d·θ, random-walk noise on h, θ and b."""
    return (
        x0_ + d * x1,
        P00 + 2.0 * d * P01 + d * d * P11 + q_h * d,
        P01 + d * P11,
        P02 + d * P12,
        P11 + q_th * d,
        P22 + q_b * dtk,
    )


@numba.njit(inline="always", cache=True, nogil=True)
def _update(
    x0_: float,
    x1: float,
    x2: float,
    P00: float,
    P01: float,
    P02: float,
    P11: float,
    P12: float,
    P22: float,
    z: float,
    r: float,
    h0: float,
    h1: float,
    h2: float,
):  # pragma: no cover - compiled
    """Scalar measurement update for z = h·x + v, v ~ N(0, r); returns the new state, covariance and the
    innovation's log-likelihood."""
    a0 = P00 * h0 + P01 * h1 + P02 * h2
    a1 = P01 * h0 + P11 * h1 + P12 * h2
    a2 = P02 * h0 + P12 * h1 + P22 * h2
    S = h0 * a0 + h1 * a1 + h2 * a2 + r
    e = z - (h0 * x0_ + h1 * x1 + h2 * x2)
    k0, k1, k2 = a0 / S, a1 / S, a2 / S
    return (
        x0_ + k0 * e,
        x1 + k1 * e,
        x2 + k2 * e,
        P00 - k0 * a0,
        P01 - k0 * a1,
        P02 - k0 * a2,
        P11 - k1 * a1,
        P12 - k1 * a2,
        P22 - k2 * a2,
        -0.5 * (np.log(2.0 * np.pi * S) + e * e / S),
    )


@numba.njit(cache=True, nogil=True)
def _rts(
    ds: np.ndarray,
    dt: np.ndarray,
    z_dem: np.ndarray,
    r_dem: np.ndarray,
    z_gps: np.ndarray,
    r_gps: np.ndarray,
    z_fb: np.ndarray,
    r_fb: np.ndarray,
    x0: np.ndarray,
    p0: np.ndarray,
    q_th: float,
    q_h: float,
    q_b: float,
    smooth: bool,
):  # pragma: no cover - compiled
    """Kalman filter + RTS smoother for x = [h, θ, b] (see the module docstring); scalar arithmetic, no allocations
    inside the loops. Returns smoothed states (m, 3), covariances (m, 3, 3) and the log-likelihood."""
    m = z_dem.shape[0]
    xf = np.zeros((m, 3))
    pf = np.zeros((m, 3, 3))
    xp = np.zeros((m, 3))
    pp = np.zeros((m, 3, 3))
    x0_, x1, x2 = x0[0], x0[1], x0[2]
    P00, P01, P02, P11, P12, P22 = p0[0, 0], p0[0, 1], p0[0, 2], p0[1, 1], p0[1, 2], p0[2, 2]
    ll = 0.0
    for k in range(m):
        if k > 0:
            x0_, P00, P01, P02, P11, P22 = _predict(
                x0_, x1, P00, P01, P02, P11, P12, P22, ds[k - 1], dt[k - 1], q_th, q_h, q_b
            )
        xp[k, 0], xp[k, 1], xp[k, 2] = x0_, x1, x2
        pp[k, 0, 0], pp[k, 0, 1], pp[k, 0, 2] = P00, P01, P02
        pp[k, 1, 0], pp[k, 1, 1], pp[k, 1, 2] = P01, P11, P12
        pp[k, 2, 0], pp[k, 2, 1], pp[k, 2, 2] = P02, P12, P22
        for j in range(3):
            if j == 0:
                z, r, h0, h1, h2 = z_dem[k], r_dem[k], 1.0, 0.0, 0.0
            elif j == 1:
                z, r, h0, h1, h2 = z_gps[k], r_gps[k], 1.0, 0.0, 1.0
            else:
                z, r, h0, h1, h2 = z_fb[k], r_fb[k], 0.0, 1.0, 0.0
            if not np.isfinite(z):
                continue
            x0_, x1, x2, P00, P01, P02, P11, P12, P22, dll = _update(
                x0_, x1, x2, P00, P01, P02, P11, P12, P22, z, r, h0, h1, h2
            )
            ll += dll
        xf[k, 0], xf[k, 1], xf[k, 2] = x0_, x1, x2
        pf[k, 0, 0], pf[k, 0, 1], pf[k, 0, 2] = P00, P01, P02
        pf[k, 1, 0], pf[k, 1, 1], pf[k, 1, 2] = P01, P11, P12
        pf[k, 2, 0], pf[k, 2, 1], pf[k, 2, 2] = P02, P12, P22
    xs = xf.copy()
    ps = pf.copy()
    if not smooth:
        return xs, ps, ll
    A = np.zeros((3, 3))  # Pf Fᵀ
    Q = np.zeros((3, 3))  # inverse of the predicted covariance
    Cg = np.zeros((3, 3))  # smoother gain
    D = np.zeros((3, 3))
    E = np.zeros((3, 3))
    dx = np.zeros(3)
    for k in range(m - 2, -1, -1):
        d = ds[k]
        for i in range(3):
            A[i, 0] = pf[k, i, 0] + d * pf[k, i, 1]
            A[i, 1] = pf[k, i, 1]
            A[i, 2] = pf[k, i, 2]
        P = pp[k + 1]
        c00 = P[1, 1] * P[2, 2] - P[1, 2] * P[2, 1]
        c01 = P[1, 2] * P[2, 0] - P[1, 0] * P[2, 2]
        c02 = P[1, 0] * P[2, 1] - P[1, 1] * P[2, 0]
        det = P[0, 0] * c00 + P[0, 1] * c01 + P[0, 2] * c02
        Q[0, 0] = c00 / det
        Q[1, 0] = c01 / det
        Q[2, 0] = c02 / det
        Q[0, 1] = (P[0, 2] * P[2, 1] - P[0, 1] * P[2, 2]) / det
        Q[1, 1] = (P[0, 0] * P[2, 2] - P[0, 2] * P[2, 0]) / det
        Q[2, 1] = (P[0, 1] * P[2, 0] - P[0, 0] * P[2, 1]) / det
        Q[0, 2] = (P[0, 1] * P[1, 2] - P[0, 2] * P[1, 1]) / det
        Q[1, 2] = (P[0, 2] * P[1, 0] - P[0, 0] * P[1, 2]) / det
        Q[2, 2] = (P[0, 0] * P[1, 1] - P[0, 1] * P[1, 0]) / det
        for i in range(3):
            for j in range(3):
                Cg[i, j] = A[i, 0] * Q[0, j] + A[i, 1] * Q[1, j] + A[i, 2] * Q[2, j]
        for i in range(3):
            dx[i] = xs[k + 1, i] - xp[k + 1, i]
        for i in range(3):
            xs[k, i] = xf[k, i] + Cg[i, 0] * dx[0] + Cg[i, 1] * dx[1] + Cg[i, 2] * dx[2]
        for i in range(3):
            for j in range(3):
                D[i, j] = ps[k + 1, i, j] - pp[k + 1, i, j]
        for i in range(3):
            for j in range(3):
                E[i, j] = Cg[i, 0] * D[0, j] + Cg[i, 1] * D[1, j] + Cg[i, 2] * D[2, j]
        for i in range(3):
            for j in range(3):
                ps[k, i, j] = pf[k, i, j] + E[i, 0] * Cg[j, 0] + E[i, 1] * Cg[j, 1] + E[i, 2] * Cg[j, 2]
    return xs, ps, ll


@numba.njit(cache=True, nogil=True)
def _loglik(
    ds: np.ndarray,
    dt: np.ndarray,
    z_dem: np.ndarray,
    r_dem: np.ndarray,
    z_gps: np.ndarray,
    r_gps: np.ndarray,
    z_fb: np.ndarray,
    r_fb: float,
    x0: np.ndarray,
    p0: np.ndarray,
    q_th: float,
    q_h: float,
    q_b: float,
) -> float:  # pragma: no cover - compiled
    """Forward Kalman filter of the same model as :func:`_rts`, scalar arithmetic, innovations' log-likelihood."""
    x0_, x1, x2 = x0[0], x0[1], x0[2]
    P00, P01, P02, P11, P12, P22 = p0[0, 0], p0[0, 1], p0[0, 2], p0[1, 1], p0[1, 2], p0[2, 2]
    ll = 0.0
    for k in range(z_dem.shape[0]):
        if k > 0:
            x0_, P00, P01, P02, P11, P22 = _predict(
                x0_, x1, P00, P01, P02, P11, P12, P22, ds[k - 1], dt[k - 1], q_th, q_h, q_b
            )
        for j in range(3):
            if j == 0:
                z, r, h0, h1, h2 = z_dem[k], r_dem[k], 1.0, 0.0, 0.0
            elif j == 1:
                z, r, h0, h1, h2 = z_gps[k], r_gps[k], 1.0, 0.0, 1.0
            else:
                z, r, h0, h1, h2 = z_fb[k], r_fb, 0.0, 1.0, 0.0
            if not np.isfinite(z):
                continue
            x0_, x1, x2, P00, P01, P02, P11, P12, P22, dll = _update(
                x0_, x1, x2, P00, P01, P02, P11, P12, P22, z, r, h0, h1, h2
            )
            ll += dll
    return ll


def _prepare(
    t_s: FloatArray, distance_m: FloatArray, dem: FloatArray, gps: FloatArray, params: FusionParams
) -> tuple[FloatArray, tuple]:
    """Block means and noise variances shared by every smoother run on the same trip."""
    n = t_s.size
    k = max(int(params.block), 1)
    s = _hold_fill(np.asarray(distance_m, dtype=np.float64))
    if not np.isfinite(s).any():
        s = np.zeros(n)
    tb, sb = _block_mean(t_s, k), _block_mean(s, k)
    zd, zg = _block_mean(dem, k), _block_mean(gps, k)
    ds = np.maximum(np.diff(sb), 0.0)
    dt = np.maximum(np.diff(tb), 0.0)
    ds_c = np.concatenate((ds, ds[-1:] if ds.size else [0.0]))
    dt_c = np.concatenate((dt, dt[-1:] if dt.size else [1.0]))
    # correlated errors: one independent DEM observation per dem_corr_m, GPS per gps_corr_s
    r_dem = params.sigma_dem_m**2 * np.maximum(1.0, params.dem_corr_m / np.maximum(ds_c, 1e-3))
    r_gps = params.sigma_gps_m**2 * np.maximum(1.0, params.gps_corr_s / np.maximum(dt_c, 1e-3))
    fin_d, fin_g = np.isfinite(zd), np.isfinite(zg)
    h0 = zd[fin_d][0] if fin_d.any() else (zg[fin_g][0] if fin_g.any() else 0.0)
    x0 = np.array([h0, 0.0, 0.0])
    p0 = np.diag([100.0**2, 0.05**2, (20.0 if fin_d.any() else 1e-6) ** 2])
    return tb, (ds, dt, zd, r_dem, zg, r_gps, x0, p0)


def _run(prep: tuple, zf: FloatArray, params: FusionParams, smooth: bool) -> tuple[FloatArray, FloatArray, float]:
    ds, dt, zd, r_dem, zg, r_gps, x0, p0 = prep
    r_fb = np.full(zd.size, params.sigma_fb_rad**2)
    return _rts(
        ds,
        dt,
        zd,
        r_dem,
        zg,
        r_gps,
        zf,
        r_fb,
        x0,
        p0,
        params.q_grade_rad2pm,
        params.q_height_m2pm,
        params.q_bias_m2ps,
        smooth,
    )


def fuse_gradient(
    t_s: FloatArray,
    distance_m: FloatArray,
    *,
    dem_elevation_m: FloatArray | None = None,
    gps_altitude_m: FloatArray | None = None,
    fb_grade_rad: FloatArray | None = None,
    params: FusionParams = FusionParams(),
) -> GradientEstimate:
    """Fused road gradient with uncertainty: Kalman/RTS smoother over DEM, GPS altitude and force balance.

    Parameters
    ----------
    t_s : grid times [s] (uniform within runs)
    distance_m : cumulative travelled distance on the grid [m], non-decreasing (NaN allowed; held)
    dem_elevation_m : ground elevation from an :class:`~pipelines.trip.elevation.ElevationSource` [m]
    gps_altitude_m : GPS altitude [m]
    fb_grade_rad : grade from :func:`force_balance_grade` where the force balance is usable, else NaN [rad]
    params : noise model

    Returns
    -------
    :class:`GradientEstimate` on the input grid; method ``"fused:" + sources``. With no observation
    at all the gradient is 0 with NaN uncertainty and method ``"none"``.
    """
    n = t_s.size
    nan = np.full(n, np.nan)
    dem = nan if dem_elevation_m is None else np.asarray(dem_elevation_m, dtype=np.float64)
    gps = nan if gps_altitude_m is None else np.asarray(gps_altitude_m, dtype=np.float64)
    fb = nan if fb_grade_rad is None else np.asarray(fb_grade_rad, dtype=np.float64)
    used = [
        name for name, arr in (("dem", dem), ("gps_altitude", gps), ("force_balance", fb)) if np.isfinite(arr).any()
    ]
    if n == 0 or not used:
        return GradientEstimate(np.zeros(n), np.full(n, np.nan), "none")
    tb, prep = _prepare(t_s, distance_m, dem, gps, params)
    xs, ps, _ = _run(prep, _block_mean(fb, max(int(params.block), 1)), params, True)
    th = np.interp(t_s, tb, xs[:, 1])
    sd = np.interp(t_s, tb, np.sqrt(np.maximum(ps[:, 1, 1], 0.0)))
    h = np.interp(t_s, tb, xs[:, 0])
    return GradientEstimate(th, sd, "fused:" + "+".join(used), h)


@dataclass(frozen=True, eq=False)
class FusionLikelihood:
    """Log-likelihood of a force-balance gradient series under the fusion model (forward Kalman filter).

    Built once per trip by :func:`fusion_loglik_fn` (DEM and GPS blocks prepared); calling it with a
    per-sample gradient series [rad] (NaN where unavailable) returns the innovations' log-likelihood.
    :meth:`from_blocks` takes block means directly (used by :func:`pipelines.trip.mass.fit_mass_joint`,
    which precomputes them).
    """

    prep: tuple
    params: FusionParams

    @property
    def block(self) -> int:
        return max(int(self.params.block), 1)

    def block_sums(self, x: FloatArray, mask: npt.NDArray[np.bool_]) -> tuple[FloatArray, FloatArray]:
        """Sums of ``x`` over ``mask`` samples per block, and the counts."""
        k = self.block
        n = x.size
        m = -(-n // k)
        xs = np.zeros(m * k)
        ms = np.zeros(m * k)
        xs[:n] = np.where(mask, x, 0.0)
        ms[:n] = mask
        return xs.reshape(m, k).sum(axis=1), ms.reshape(m, k).sum(axis=1)

    def from_blocks(self, z_fb_blocks: FloatArray) -> float:
        ds, dt, zd, r_dem, zg, r_gps, x0, p0 = self.prep
        p = self.params
        return float(
            _loglik(
                ds,
                dt,
                zd,
                r_dem,
                zg,
                r_gps,
                np.ascontiguousarray(z_fb_blocks, dtype=np.float64),
                p.sigma_fb_rad**2,
                x0,
                p0,
                p.q_grade_rad2pm,
                p.q_height_m2pm,
                p.q_bias_m2ps,
            )
        )

    def __call__(self, fb_grade_rad: FloatArray) -> float:
        return self.from_blocks(_block_mean(np.asarray(fb_grade_rad, dtype=np.float64), self.block))


def fusion_loglik_fn(
    t_s: FloatArray,
    distance_m: FloatArray,
    *,
    dem_elevation_m: FloatArray | None = None,
    gps_altitude_m: FloatArray | None = None,
    params: FusionParams = FusionParams(),
) -> FusionLikelihood:
    """The fusion model's likelihood of a force-balance gradient series, with DEM/GPS blocks prepared once.

    Used to estimate a static parameter of the force-balance observation (the mass) by maximum
    likelihood with the gradient marginalised (:func:`pipelines.trip.mass.fit_mass_joint`).
    """
    n = t_s.size
    nan = np.full(n, np.nan)
    dem = nan if dem_elevation_m is None else np.asarray(dem_elevation_m, dtype=np.float64)
    gps = nan if gps_altitude_m is None else np.asarray(gps_altitude_m, dtype=np.float64)
    _, prep = _prepare(t_s, distance_m, dem, gps, params)
    return FusionLikelihood(prep, params)
