"""Accelerator-pedal identification (thesis §3.1.2): dynamic parameters by eq 3.17 and the static hysteresis loop.

Dynamic model ``I φ̈ + C φ̇ + κ φ = l_pedal f_pedal`` (eq 3.18–3.19). From a recorded pad force and
pedal displacement, the three parameters are found by minimising the weighted squared errors of
eq 3.17, ``Λ = λ1 Σ(φ_meas − φ_model)² + λ2 Σ(φ̇_meas − φ̇_model)²`` with λ the reciprocals of the RMS
measured displacement and velocity, all three constrained positive (optimised in log space).

Static loop (Fig 3-7): with known masses hung on the pad, the loading and unloading branches are two
lines; their mean slope is the stiffness, half the gap between them the friction torque, and their
mean intercept the preload (thesis: 4.98 N m/rad, 0.7 N m friction, loading starts near 2.9 N m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.signal import cont2discrete, lfilter

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.vehicle import PedalParams

FloatArray = npt.NDArray[np.float64]


def _pedal_tf(
    inertia: float, damping: float, stiffness: float, lever: float, dt_s: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """ZOH-discretised transfer functions force → φ and force → φ̇ (numerators, shared denominator)."""
    A = np.array([[0.0, 1.0], [-stiffness / inertia, -damping / inertia]])
    B = np.array([[0.0], [lever / inertia]])
    C = np.eye(2)
    D = np.zeros((2, 1))
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), dt_s, method="zoh")
    from scipy.signal import ss2tf

    num, den = ss2tf(Ad, Bd, Cd, Dd)
    return num[0], num[1], den


def simulate_pedal(force_n: FloatArray, dt_s: float, params: PedalParams) -> tuple[FloatArray, FloatArray]:
    """Pedal angle [rad] and rate [rad/s] (n+1 samples) under n pad forces [N] held per step, from rest (eq 3.18).

    Exact zero-order-hold response, vectorised with ``lfilter``; the pedal's end stops are not applied
    (identification data stays within the travel).
    """
    if not dt_s > 0:
        raise DriverModelError(f"dt_s must be > 0, got {dt_s!r}")
    n_phi, n_rate, den = _pedal_tf(
        params.inertia_kgm2, params.damping_nmsprad, params.stiffness_nmprad, params.lever_m, dt_s
    )
    f = np.concatenate([np.asarray(force_n, dtype=float), [0.0]])
    # output k is the state after k force steps (k = 0 … n): n+1 samples, the first at rest
    return lfilter(n_phi, den, f), lfilter(n_rate, den, f)


@dataclass(frozen=True)
class PedalFit:
    """Result of :func:`fit_pedal_dynamics`: parameters, the eq 3.17 cost and the optimiser's status."""

    params: PedalParams
    cost: float
    converged: bool
    message: str


def fit_pedal_dynamics(
    force_n: FloatArray,
    pedal_rad: FloatArray,
    dt_s: float,
    pedal_rate_radps: FloatArray | None = None,
    initial: PedalParams | None = None,
) -> PedalFit:
    """Fit inertia, damping and stiffness to recorded force and displacement (eq 3.17, positive bounds).

    Parameters
    ----------
    force_n : pad force [N] per sample (uniform step ``dt_s`` [s]); the recording starts at rest
    pedal_rad : measured pedal angle [rad]
    pedal_rate_radps : measured pedal rate [rad/s]; default: the central difference of ``pedal_rad``
    initial : starting point (thesis: I from eq 3.16, κ from the static loop, C ≈ 0)
    """
    f = np.asarray(force_n, dtype=float)
    phi_m = np.asarray(pedal_rad, dtype=float)
    if f.shape != phi_m.shape or f.ndim != 1 or f.size < 20:
        raise DriverModelError(f"force_n and pedal_rad must be 1-D of one length >= 20, got {f.shape}, {phi_m.shape}")
    rate_m = np.gradient(phi_m, dt_s) if pedal_rate_radps is None else np.asarray(pedal_rate_radps, dtype=float)
    init = initial or PedalParams(damping_nmsprad=0.05)
    lam1 = 1.0 / max(float(np.sqrt(np.mean(phi_m**2))), 1e-12)
    lam2 = 1.0 / max(float(np.sqrt(np.mean(rate_m**2))), 1e-12)

    def residual(z: FloatArray) -> FloatArray:
        p = PedalParams(
            float(np.exp(z[0])), float(np.exp(z[1])), float(np.exp(z[2])), init.lever_m, init.max_travel_rad
        )
        phi, rate = simulate_pedal(f, dt_s, p)
        phi, rate = phi[:-1], rate[:-1]  # sample k is recorded before force k acts
        return np.concatenate([np.sqrt(lam1) * (phi_m - phi), np.sqrt(lam2) * (rate_m - rate)])

    z0 = np.log([init.inertia_kgm2, max(init.damping_nmsprad, 1e-4), init.stiffness_nmprad])
    res = least_squares(
        residual,
        z0,
        bounds=(np.log([1e-9, 1e-6, 1e-3]), np.log([10.0, 100.0, 1e4])),
        x_scale=1.0,
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=2000,
    )
    inertia, damping, stiffness = (float(v) for v in np.exp(res.x))  # the order of z0
    p = PedalParams(inertia, damping, stiffness, init.lever_m, init.max_travel_rad)
    return PedalFit(p, float(2 * res.cost), bool(res.success), str(res.message))


@dataclass(frozen=True)
class HysteresisFit:
    """Static pedal loop (Fig 3-7): stiffness [N m/rad], friction torque [N m], preload [N m]."""

    stiffness_nmprad: float
    friction_torque_nm: float
    preload_nm: float

    @property
    def breakaway_torque_nm(self) -> float:
        """Torque needed before any motion from rest: preload + friction (thesis: nearly 2.9 N m)."""
        return self.preload_nm + self.friction_torque_nm


def fit_hysteresis(
    pedal_rad: FloatArray,
    torque_nm: FloatArray,
    loading: npt.NDArray[np.bool_] | None = None,
    stop_margin_rad: float = 0.01,
) -> HysteresisFit:
    """Fit the loading and unloading lines of a static force–displacement test (§3.1.2).

    ``loading`` marks samples on the loading branch (default: where the displacement increases from
    the previous sample). Samples at the two static regions (within ``stop_margin_rad`` of the minimum
    and maximum displacement) are excluded, as in the thesis.
    """
    phi = np.asarray(pedal_rad, dtype=float)
    T = np.asarray(torque_nm, dtype=float)
    if phi.shape != T.shape or phi.ndim != 1:
        raise DriverModelError("pedal_rad and torque_nm must be 1-D of one length")
    if loading is None:
        loading = np.concatenate([[True], np.diff(phi) >= 0])
    inside = (phi > phi.min() + stop_margin_rad) & (phi < phi.max() - stop_margin_rad)
    fits = []
    for branch in (loading & inside, ~loading & inside):
        if branch.sum() < 2:
            raise DriverModelError("each branch (loading, unloading) needs >= 2 samples away from the stops")
        slope, icpt = np.polyfit(phi[branch], T[branch], 1)
        fits.append((float(slope), float(icpt)))
    (s_up, c_up), (s_dn, c_dn) = fits
    return HysteresisFit(0.5 * (s_up + s_dn), 0.5 * (c_up - c_dn), 0.5 * (c_up + c_dn))
