"""Non-linear MPC driver and the fuel map (thesis Appendix 2; SPEC §5).

The plant keeps the Chapter 3 pedal but replaces the vehicle by its non-linear form: engine torque
``φ/φ_max · T_full(ω_e)`` limited by the full-load curve (maximum torque, then maximum power),
an automatic gear choice, quadratic drag (eq A2.1), rolling resistance and the road grade along the
route. Every ``update_s`` (0.5 s, intermittent control) the controller re-linearises about the
current state — drag by its tangent (eq A2.2), traction by its slope at the current engine speed and
gear, the grade ahead — and optimises the pedal forces directly at the defining points 0.1, 0.2, 0.3,
0.4, 0.5, 1, 2, 4, 6, 8, 10 s with linear interpolation between them (Fig A2-2), subject to
``0 ≤ f ≤ f_max``; the cost can include the fuel rate from the truck's fuel map (linearised in pedal).
The first ``update_s`` of the plan is applied, then the process repeats.

The default fuel map is the VECTO generic 40 t long-haul engine (``DATA_DIR/vehicles``, EUPL 1.1),
any object with ``fuel_rate_lph(engine_speed_radps, engine_torque_nm)`` can replace it (e.g. a
truck's fitted fuel map).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy.interpolate import LinearNDInterpolator
from scipy.linalg import cho_factor, cho_solve, expm
from scipy.optimize import lsq_linear

from pipelines import DATA_DIR
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.mpc import prediction_matrices
from pipelines.drivermodel.tasks import DriveMetrics, Headway, SimulationResult, drive_metrics
from pipelines.drivermodel.vehicle import PedalParams
from pipelines.truck import DAF_CF85, G_MPS2, RHO_AIR_KGPM3, TruckSpec

FloatArray = npt.NDArray[np.float64]
DIESEL_DENSITY_KGPL = 0.832
DEFINING_POINTS_S = (0.1, 0.2, 0.3, 0.4, 0.5, 1.0, 2.0, 4.0, 6.0, 8.0, 10.0)
VECTO_FUEL_MAP = DATA_DIR / "vehicles" / "vecto-40t-long-haul" / "40t_Long_Haul_Truck.vmap"


class FuelModel(Protocol):
    """Anything that gives the fuel rate [L/h] at engine speed [rad/s] and torque [N m] (arrays)."""

    def fuel_rate_lph(self, engine_speed_radps: FloatArray, engine_torque_nm: FloatArray) -> FloatArray: ...


@dataclass(frozen=True)
class FuelMap:
    """Engine fuel map on scattered (speed, torque) points, linearly interpolated (clamped to the map).

    Attributes
    ----------
    speed_radps, torque_nm, fuel_lph : map points (engine speed [rad/s], torque [N m], fuel [L/h])
    """

    speed_radps: FloatArray
    torque_nm: FloatArray
    fuel_lph: FloatArray
    _interp: LinearNDInterpolator = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "_interp", LinearNDInterpolator(np.column_stack([self.speed_radps, self.torque_nm]), self.fuel_lph)
        )

    @classmethod
    def from_vecto(cls, path: str | Path = VECTO_FUEL_MAP) -> FuelMap:
        """Read a VECTO ``.vmap`` (engine speed [rpm], torque [N m], fuel [g/h])."""
        d = np.genfromtxt(path, delimiter=",", skip_header=1, encoding="utf-8-sig")
        return cls(d[:, 0] * 2 * math.pi / 60, d[:, 1], d[:, 2] / 1000.0 / DIESEL_DENSITY_KGPL)

    def fuel_rate_lph(self, engine_speed_radps: FloatArray, engine_torque_nm: FloatArray) -> FloatArray:
        w = np.clip(np.asarray(engine_speed_radps, float), self.speed_radps.min(), self.speed_radps.max())
        T = np.clip(np.asarray(engine_torque_nm, float), 0.0, self.torque_nm.max())
        out = self._interp(w, T)
        return np.where(np.isfinite(out), out, 0.0)


@dataclass(frozen=True)
class Powertrain:
    """Non-linear traction: full-load curve, gearbox with a speed-based shift rule, drivetrain efficiency.

    Attributes
    ----------
    truck : the truck's parameters (gear ratios, final drive, wheel radius, torque/power limits, mass, drag)
    shift_up_radps : the gear is the highest whose engine speed stays above this [rad/s]
    """

    truck: TruckSpec = DAF_CF85
    shift_up_radps: float = 1100 * 2 * math.pi / 60

    @cached_property
    def speed_ratios(self) -> FloatArray:
        return np.asarray(self.truck.speed_ratios())  # engine rad/s per m/s, lowest gear first

    def gear_index(self, speed_mps: FloatArray) -> npt.NDArray[np.int64]:
        """Highest gear keeping engine speed ≥ ``shift_up_radps`` (lowest gear at low speed), vectorised."""
        w = np.asarray(speed_mps, float)[..., None] * self.speed_ratios
        ok = w >= self.shift_up_radps
        idx = np.where(ok.any(axis=-1), ok.shape[-1] - 1 - np.argmax(ok[..., ::-1], axis=-1), 0)
        return idx.astype(np.int64)

    def engine_speed_radps(self, speed_mps: FloatArray) -> FloatArray:
        v = np.asarray(speed_mps, float)
        w = v * self.speed_ratios[self.gear_index(v)]
        return np.maximum(w, self.truck.idle_speed_radps)

    def full_load_torque_nm(self, engine_speed_radps: FloatArray) -> FloatArray:
        """``min(T_max, P_max / ω)`` (Table 2-2 shape: flat torque, then constant power)."""
        w = np.maximum(np.asarray(engine_speed_radps, float), 1e-6)
        return np.minimum(self.truck.max_torque_nm, self.truck.max_power_w / w)

    def traction_n(self, speed_mps: FloatArray, pedal_frac: FloatArray) -> FloatArray:
        """Wheel traction force [N] at pedal fraction φ/φ_max (eq 3.1–3.3 with the full-load curve)."""
        v = np.asarray(speed_mps, float)
        ratio = self.speed_ratios[self.gear_index(v)] * self.truck.wheel_radius_m  # overall gear ratio
        T = np.clip(pedal_frac, 0, 1) * self.full_load_torque_nm(self.engine_speed_radps(v))
        return T * ratio * self.truck.drivetrain_efficiency / self.truck.wheel_radius_m

    def engine_operating_point(self, speed_mps: FloatArray, traction_n: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Engine speed [rad/s] and torque [N m] delivering ``traction_n`` at ``speed_mps``."""
        v = np.asarray(speed_mps, float)
        ratio = self.speed_ratios[self.gear_index(v)] * self.truck.wheel_radius_m
        T = np.clip(traction_n, 0, None) * self.truck.wheel_radius_m / (ratio * self.truck.drivetrain_efficiency)
        w = self.engine_speed_radps(v)
        return w, np.minimum(T, self.full_load_torque_nm(w))


def fuel_used_l(
    t_s: FloatArray, speed_mps: FloatArray, traction_n: FloatArray, powertrain: Powertrain, fuel: FuelModel
) -> float:
    """Integrated fuel [L] of a trace of speed and traction force, through the gear choice and the fuel map."""
    w, T = powertrain.engine_operating_point(speed_mps, traction_n)
    rate = fuel.fuel_rate_lph(w, T) * (np.asarray(speed_mps) > 0.1)  # engine-off/idle-stop at standstill
    return float(np.trapezoid(rate, t_s) / 3600.0)


@dataclass(frozen=True)
class NmpcOptions:
    """Options of the Appendix 2 controller.

    Attributes
    ----------
    q_speed : speed-error weight; r_force : force weight; q_fuel : fuel-rate weight [N² per L/h]
    defining_points_s : the optimised force knots [s] (A2: 0.1 … 10 s)
    update_s : control applied per optimisation (0.5 s, intermittent control)
    dt_s : plant step [s]; dt_pred_s : prediction step [s]
    f_max_n : maximum driver force [N]
    """

    q_speed: float = 300.0
    r_force: float = 1.0
    q_fuel: float = 0.0
    defining_points_s: tuple[float, ...] = DEFINING_POINTS_S
    update_s: float = 0.5
    dt_s: float = 0.02
    dt_pred_s: float = 0.1
    f_max_n: float = 400.0

    def __post_init__(self) -> None:
        if self.q_speed < 0 or self.r_force <= 0 or self.q_fuel < 0:
            raise DriverModelError(
                f"NmpcOptions: weights must be q_speed >= 0, r_force > 0, q_fuel >= 0; got "
                f"{self.q_speed}, {self.r_force}, {self.q_fuel}"
            )
        if not (0 < self.dt_s <= self.update_s <= self.defining_points_s[-1]):
            raise DriverModelError("NmpcOptions: need 0 < dt_s <= update_s <= last defining point")


def interpolation_matrix(defining_points_s: tuple[float, ...], dt_s: float, n: int) -> FloatArray:
    """Linear interpolation (n × m) from forces at the defining points to every step (held before the first)."""
    t = dt_s * np.arange(n)
    pts = np.asarray(defining_points_s)
    m = pts.size
    return np.column_stack([np.interp(t, pts, np.eye(m)[j]) for j in range(m)])


def _linearised_model(
    pedal: PedalParams, pt: Powertrain, v0: float, grade: float, dt: float
) -> tuple[FloatArray, FloatArray, float]:
    """ZOH model about speed ``v0`` (eq A2.2 drag tangent, traction slope); returns A, B, traction slope [N/rad]."""
    tr = pt.truck
    M = tr.mass_kg
    slope = float(pt.traction_n(np.array(v0), np.array(1.0))) / pedal.max_travel_rad
    c_aero = 0.5 * RHO_AIR_KGPM3 * tr.cda_m2
    Ac = np.zeros((5, 5))
    Ac[0, 1] = 1
    Ac[1, 0] = -pedal.stiffness_nmprad / pedal.inertia_kgm2
    Ac[1, 1] = -pedal.damping_nmsprad / pedal.inertia_kgm2
    Ac[2, 0] = slope / M
    Ac[2, 2] = -2 * c_aero * v0 / M
    Ac[2, 4] = (c_aero * v0**2) / M - G_MPS2 * (math.sin(grade) + tr.crr)
    Ac[3, 2] = 1
    Bc = np.zeros(5)
    Bc[1] = pedal.lever_m / pedal.inertia_kgm2
    E = np.zeros((6, 6))
    E[:5, :5], E[:5, 5] = Ac, Bc
    Ed = expm(E * dt)
    return Ed[:5, :5], Ed[:5, 5], slope


def simulate_nmpc(
    t_s: FloatArray,
    target_speed_mps: FloatArray,
    grade_rad: FloatArray | None = None,
    pedal: PedalParams | None = None,
    powertrain: Powertrain | None = None,
    options: NmpcOptions | None = None,
    fuel: FuelModel | None = None,
    start_speed_mps: float | None = None,
) -> tuple[SimulationResult, float]:
    """Drive a (grade-carrying) speed profile with the Appendix 2 non-linear MPC driver.

    Returns the run and its fuel [L]. The target is previewed exactly over the last defining point.
    """
    pedal = pedal or PedalParams()
    pt = powertrain or Powertrain()
    o = options or NmpcOptions()
    fuel = fuel or FuelMap.from_vecto()
    t_in = np.asarray(t_s, float)
    dt = o.dt_s
    t = np.arange(0.0, t_in[-1] - t_in[0] + 1e-9, dt)
    v_ref = np.interp(t + t_in[0], t_in, target_speed_mps)
    g_ref = np.zeros_like(t) if grade_rad is None else np.interp(t + t_in[0], t_in, grade_rad)
    n = t.size - 1
    n_pred = round(o.defining_points_s[-1] / o.dt_pred_s)
    P = interpolation_matrix(o.defining_points_s, o.dt_pred_s, n_pred)
    n_apply = round(o.update_s / dt)
    P_apply = interpolation_matrix(o.defining_points_s, dt, n_apply)
    C = np.zeros((2, 5))
    C[0, 2] = 1.0  # speed
    C[1, 0] = 1.0  # pedal (fuel term)
    tr = pt.truck
    M, c_aero = tr.mass_kg, 0.5 * RHO_AIR_KGPM3 * tr.cda_m2
    Ap = expm(
        np.array([[0, 1], [-pedal.stiffness_nmprad / pedal.inertia_kgm2, -pedal.damping_nmsprad / pedal.inertia_kgm2]])
        * dt
    )
    Ep = np.zeros((3, 3))
    Ep[:2, :2] = np.array(
        [[0, 1], [-pedal.stiffness_nmprad / pedal.inertia_kgm2, -pedal.damping_nmsprad / pedal.inertia_kgm2]]
    )
    Ep[1, 2] = pedal.lever_m / pedal.inertia_kgm2
    Bp = expm(Ep * dt)[:2, 2]
    x = np.array([0.0, 0.0, float(v_ref[0] if start_speed_mps is None else start_speed_mps), 0.0, 1.0])
    X = np.empty((n + 1, 5))
    X[0] = x
    F = np.zeros(n)
    k = 0
    rows = np.arange(1, n_pred + 1) * round(o.dt_pred_s / dt)
    while k < n:
        v0 = max(float(x[2]), 0.5)
        A, B, slope = _linearised_model(pedal, pt, v0, float(g_ref[k]), o.dt_pred_s)
        Psi, Theta = prediction_matrices(A, B, C, n_pred)
        idx = np.minimum(k + rows, n)
        eps_v = v_ref[idx] - (Psi[0::2] @ x)
        Th_v = Theta[0::2] @ P
        H = o.q_speed * Th_v.T @ Th_v + o.r_force * P.T @ P
        g = -o.q_speed * Th_v.T @ eps_v
        if o.q_fuel > 0:  # fuel rate ≈ c0 + c1 φ about the current operating point, linear in U
            w, T = pt.engine_operating_point(np.array(v0), np.array(slope * max(float(x[0]), 0.0)))
            dT = 0.05 * tr.max_torque_nm
            c1 = (
                float((fuel.fuel_rate_lph(w, T + dT) - fuel.fuel_rate_lph(w, T)) / dT)
                * float(pt.full_load_torque_nm(w))
                / pedal.max_travel_rad
            )
            g = g + 0.5 * o.q_fuel * c1 * (Theta[1::2] @ P).sum(axis=0)
        H = H + 1e-9 * np.eye(H.shape[0])
        cf = cho_factor(H)
        L = np.linalg.cholesky(H)
        # ½uᵀHu + gᵀu  ==  ½‖Lᵀu + L⁻¹g‖² + const  → bounded least squares
        res = lsq_linear(L.T, -np.linalg.solve(L, g), bounds=(0.0, o.f_max_n), method="bvls")
        u = res.x if res.success else np.clip(cho_solve(cf, -g), 0, o.f_max_n)
        forces = P_apply @ u
        for j in range(min(n_apply, n - k)):  # apply update_s of control to the non-linear plant
            f = float(forces[j])
            ph = Ap @ x[:2] + Bp * f
            if ph[0] < 0:
                ph = np.array([0.0, max(ph[1], 0.0)])
            elif ph[0] > pedal.max_travel_rad:
                ph = np.array([pedal.max_travel_rad, min(ph[1], 0.0)])
            v = float(x[2])
            Ft = float(pt.traction_n(np.array(v), np.array(x[0] / pedal.max_travel_rad)))
            acc = (Ft - c_aero * v * v) / M - G_MPS2 * (math.sin(float(g_ref[k])) + tr.crr)
            v_new = v + acc * dt
            y_new = float(x[3]) + 0.5 * (v + max(v_new, 0.0)) * dt
            if v_new < 0:
                v_new, y_new = 0.0, float(x[3])
            x = np.array([ph[0], ph[1], v_new, y_new, 1.0])
            F[k] = f
            k += 1
            X[k] = x
    hw = Headway()
    m: DriveMetrics = drive_metrics(t, X[:, 2], v_ref, X[:, 0], F, np.zeros(n), X[:, 3], None, hw)
    res_ = SimulationResult(
        t, X[:, 0].copy(), X[:, 1].copy(), X[:, 2].copy(), X[:, 3].copy(), F, np.zeros(n), v_ref, None, m
    )
    traction = pt.traction_n(X[:, 2], X[:, 0] / pedal.max_travel_rad)
    return res_, fuel_used_l(t, X[:, 2], traction, pt, fuel)
