"""Linear vehicle and accelerator-pedal model of the MPC driver model (thesis §3.1, eq 3.1–3.20).

The engine torque is proportional to pedal displacement (eq 3.1), multiplied through the gear and
final drive (eq 3.2) and divided by the wheel radius (eq 3.3); Newton's law (eq 3.4) with rolling
resistance, road grade and the aerodynamic drag of eq 3.5 linearised through the origin as
``½ ρ C_dA k v`` (k fitted by least squares, Fig 3-4). The pedal is a linear second-order system
``I φ̈ + C φ̇ + κ φ = l_pedal f_pedal`` (eq 3.18–3.19). Together they give the continuous state
space of eq 3.20 with state ``x = [φ, φ̇, v, y, 1]`` (pedal angle [rad], pedal rate [rad/s],
speed [m/s], position [m], constant 1), discretised here exactly by zero-order hold.

Garbled extraction of eq 3.20 (SPEC §3), derived from the physics instead: ``B_C``'s pedal entry is
``l_pedal / I_pedal`` in the φ̈ row; the constant state carries ``−g (sin θ + C_rr)`` in the v̇ row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

from pipelines.drivermodel.errors import DriverModelError
from pipelines.truck import G_MPS2, RHO_AIR_KGPM3, THESIS_CH3_TRUCK, TruckSpec

FloatArray = npt.NDArray[np.float64]

#: Number of model states ``[φ, φ̇, v, y, 1]`` (eq 3.20).
N_STATES = 5
IDX_PHI, IDX_PHIDOT, IDX_V, IDX_Y, IDX_ONE = range(N_STATES)

#: Table 3-2 pedal-assembly geometry (linkages AB, BC, CD of Fig 3-9).
TABLE_3_2 = {"I_AB_kgm2": 2.56e-3, "I_CD_kgm2": 8.53e-5, "m_BC_kg": 0.4, "l1_m": 0.14, "l_CD_m": 0.04}

#: The thesis's stated effective pedal inertia [kg m²] (text after Table 3-2, used by its model).
#: NOTE: eq 3.16 evaluated on Table 3-2 gives 0.0114 kg m² (see :func:`effective_pedal_inertia`), not
#: 0.0596 as the text states; the driver model defaults to 0.0596 so its behaviour matches the thesis.
I_PEDAL_THESIS_KGM2 = 0.0596


def effective_pedal_inertia(I_AB_kgm2: float, I_CD_kgm2: float, m_BC_kg: float, l1_m: float, l_CD_m: float) -> float:
    """Effective moment of inertia of the pedal, motor lever and connecting rod about the pivot [kg m²].

    Eq 3.16: ``I_pedal = I_AB + (l1 / l_CD)² I_CD + l1² m_BC`` (D'Alembert balance of Figs 3-10–3-12).
    On the Table 3-2 values this gives 0.0114 kg m²; the thesis text states 0.0596 kg m² (an
    inconsistency in the thesis: :data:`I_PEDAL_THESIS_KGM2` is the model default).

    Raises
    ------
    DriverModelError
        If any inertia, mass or length is not positive.
    """
    for name, val in (
        ("I_AB_kgm2", I_AB_kgm2),
        ("I_CD_kgm2", I_CD_kgm2),
        ("m_BC_kg", m_BC_kg),
        ("l1_m", l1_m),
        ("l_CD_m", l_CD_m),
    ):
        if not val > 0:
            raise DriverModelError(f"{name} must be > 0, got {val!r}")
    return I_AB_kgm2 + (l1_m / l_CD_m) ** 2 * I_CD_kgm2 + l1_m**2 * m_BC_kg


def fit_aero_linearisation(v_min_mps: float = 0.0, v_max_mps: float = 30.0) -> float:
    """Constant k [m/s] of the drag linearisation ``v² ≈ k v`` through the origin (eq 3.5, Fig 3-4).

    Least squares of ``(v² − k v)`` over the continuous range ``[v_min, v_max]``:
    ``k = ∫v³ dv / ∫v² dv = ¾ (v_max⁴ − v_min⁴) / (v_max³ − v_min³)``. Over 0–30 m/s this is 22.5 m/s.

    Raises
    ------
    DriverModelError
        If the range is empty or negative.
    """
    if not (0 <= v_min_mps < v_max_mps):
        raise DriverModelError(f"speed range must satisfy 0 <= v_min < v_max, got ({v_min_mps}, {v_max_mps})")
    return 0.75 * (v_max_mps**4 - v_min_mps**4) / (v_max_mps**3 - v_min_mps**3)


@dataclass(frozen=True)
class PedalParams:
    """Linear pedal dynamics (eq 3.18–3.19, Table 3-3 with the thesis's inertia).

    Attributes
    ----------
    inertia_kgm2 : effective inertia I_pedal [kg m²]; the thesis's model uses 0.0596 (the fitted 2.96e-9 of
        Table 3-3 is rejected by the thesis, and eq 3.16 on Table 3-2 gives 0.0114 — see module notes)
    damping_nmsprad : C [N m s/rad] (Table 3-3: 0.219)
    stiffness_nmprad : κ [N m/rad] (Table 3-3: 18.9)
    lever_m : l_pedal, foot force lever arm [m] (0.16)
    max_travel_rad : φ_max [rad] (0.36)
    """

    inertia_kgm2: float = I_PEDAL_THESIS_KGM2
    damping_nmsprad: float = 0.219
    stiffness_nmprad: float = 18.9
    lever_m: float = 0.16
    max_travel_rad: float = 0.36

    def __post_init__(self) -> None:
        for name in ("inertia_kgm2", "stiffness_nmprad", "lever_m", "max_travel_rad"):
            if not getattr(self, name) > 0:
                raise DriverModelError(f"PedalParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.damping_nmsprad >= 0:
            raise DriverModelError(f"PedalParams.damping_nmsprad must be >= 0, got {self.damping_nmsprad!r}")


@dataclass(frozen=True)
class VehicleParams:
    """Linear longitudinal vehicle model (eq 3.1–3.5, Table 3-1).

    Attributes
    ----------
    max_torque_nm : T_EngineMax [N m] (2000)
    gear_ratio, final_drive : G_Gear, G_FD [-] (5.74, 3.44)
    wheel_radius_m : r_Wheel [m] (0.5)
    cda_m2 : drag area [m²] (6.62)
    mass_kg : M [kg] (36 600)
    crr : rolling-resistance coefficient [-] (662e-5)
    aero_k_mps : linearisation constant k [m/s] (22.5, :func:`fit_aero_linearisation`)
    grade_rad : constant road grade θ [rad] (0)
    rho_air_kgpm3 : air density [kg/m³] (1.225)
    traction_n_per_rad : optional override of the traction force per radian of pedal [N/rad], e.g. the slope
        of a truck's fitted traction map; ``None`` uses eq 3.1–3.3.
    """

    max_torque_nm: float = THESIS_CH3_TRUCK.max_torque_nm
    gear_ratio: float = THESIS_CH3_TRUCK.gear_ratios[0]
    final_drive: float = THESIS_CH3_TRUCK.final_drive
    wheel_radius_m: float = THESIS_CH3_TRUCK.wheel_radius_m
    cda_m2: float = THESIS_CH3_TRUCK.cda_m2
    mass_kg: float = THESIS_CH3_TRUCK.mass_kg
    crr: float = THESIS_CH3_TRUCK.crr
    aero_k_mps: float = 22.5
    grade_rad: float = 0.0
    rho_air_kgpm3: float = RHO_AIR_KGPM3
    traction_n_per_rad: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_torque_nm", "gear_ratio", "final_drive", "wheel_radius_m", "cda_m2", "mass_kg"):
            if not getattr(self, name) > 0:
                raise DriverModelError(f"VehicleParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.aero_k_mps >= 0:
            raise DriverModelError(f"VehicleParams.aero_k_mps must be >= 0, got {self.aero_k_mps!r}")
        if not abs(self.grade_rad) < 0.3:
            raise DriverModelError(f"VehicleParams.grade_rad must be within ±0.3 rad, got {self.grade_rad!r}")
        if self.traction_n_per_rad is not None and not self.traction_n_per_rad > 0:
            raise DriverModelError(f"VehicleParams.traction_n_per_rad must be > 0, got {self.traction_n_per_rad!r}")

    @classmethod
    def from_truck(
        cls, truck: TruckSpec, gear_index: int = -1, aero_k_mps: float = 22.5, traction_n_per_rad: float | None = None
    ) -> VehicleParams:
        """Vehicle parameters of ``truck`` in one gear (default: top gear), optionally with a fitted traction slope."""
        try:
            gear = truck.gear_ratios[gear_index]
        except IndexError as exc:
            raise DriverModelError(f"gear_index {gear_index} out of range for {len(truck.gear_ratios)} gears") from exc
        return cls(
            max_torque_nm=truck.max_torque_nm * truck.drivetrain_efficiency,
            gear_ratio=gear,
            final_drive=truck.final_drive,
            wheel_radius_m=truck.wheel_radius_m,
            cda_m2=truck.cda_m2,
            mass_kg=truck.mass_kg,
            crr=truck.crr,
            aero_k_mps=aero_k_mps,
            traction_n_per_rad=traction_n_per_rad,
        )

    def traction_per_rad(self, max_travel_rad: float) -> float:
        """Traction force per radian of pedal [N/rad]: ``T_max G_Gear G_FD / (φ_max r_wheel)`` (eq 3.1–3.3)."""
        if self.traction_n_per_rad is not None:
            return self.traction_n_per_rad
        return self.max_torque_nm * self.gear_ratio * self.final_drive / (max_travel_rad * self.wheel_radius_m)


@dataclass(frozen=True)
class VehiclePedalModel:
    """The combined linear vehicle and pedal model of eq 3.20 and its exact discretisation (eq 3.21).

    Inputs are forces on the pedal pad [N] (driver ``f1``; the feedback controller's ``f2`` acts through
    the same pad-equivalent input, positive in the pedal-depressing direction).
    """

    vehicle: VehicleParams = VehicleParams()
    pedal: PedalParams = PedalParams()

    def with_(self, **changes: object) -> VehiclePedalModel:
        """A copy with ``vehicle=`` / ``pedal=`` replaced."""
        return replace(self, **changes)  # type: ignore[arg-type]

    def continuous(self) -> tuple[FloatArray, FloatArray]:
        """Continuous-time ``(A_C, B_C)`` of eq 3.20 (shapes (5, 5) and (5,))."""
        p, v = self.pedal, self.vehicle
        A = np.zeros((N_STATES, N_STATES))
        A[IDX_PHI, IDX_PHIDOT] = 1.0
        A[IDX_PHIDOT, IDX_PHI] = -p.stiffness_nmprad / p.inertia_kgm2
        A[IDX_PHIDOT, IDX_PHIDOT] = -p.damping_nmsprad / p.inertia_kgm2
        A[IDX_V, IDX_PHI] = v.traction_per_rad(p.max_travel_rad) / v.mass_kg  # eq 3.1–3.4
        A[IDX_V, IDX_V] = -0.5 * v.rho_air_kgpm3 * v.cda_m2 * v.aero_k_mps / v.mass_kg  # linearised eq 3.5
        A[IDX_V, IDX_ONE] = -G_MPS2 * (math.sin(v.grade_rad) + v.crr)  # derived: garbled in the extraction
        A[IDX_Y, IDX_V] = 1.0
        B = np.zeros(N_STATES)
        B[IDX_PHIDOT] = p.lever_m / p.inertia_kgm2  # eq 3.18–3.19 (derived: garbled in the extraction)
        return A, B

    def discretise(self, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """Exact zero-order-hold discretisation ``x(k+1) = A x(k) + B f(k)`` at step ``dt_s`` [s] (eq 3.21).

        Uses the matrix exponential of the augmented matrix ``[[A_C, B_C], [0, 0]] dt``.
        """
        if not dt_s > 0:
            raise DriverModelError(f"dt_s must be > 0, got {dt_s!r}")
        Ac, Bc = self.continuous()
        M = np.zeros((N_STATES + 1, N_STATES + 1))
        M[:N_STATES, :N_STATES] = Ac
        M[:N_STATES, N_STATES] = Bc
        E = expm(M * dt_s)
        return E[:N_STATES, :N_STATES].copy(), E[:N_STATES, N_STATES].copy()

    def steady_pedal_rad(self, speed_mps: float) -> float:
        """Pedal angle [rad] that holds ``speed_mps`` on the linear model (v̇ = 0)."""
        Ac, _ = self.continuous()
        return float(-(Ac[IDX_V, IDX_V] * speed_mps + Ac[IDX_V, IDX_ONE]) / Ac[IDX_V, IDX_PHI])

    def steady_force_n(self, pedal_rad: float) -> float:
        """Pad force [N] that holds the pedal at ``pedal_rad`` (φ̈ = φ̇ = 0): ``κ φ / l_pedal``."""
        return self.pedal.stiffness_nmprad * pedal_rad / self.pedal.lever_m


def initial_state(
    speed_mps: float = 0.0, position_m: float = 0.0, pedal_rad: float = 0.0, pedal_rate_radps: float = 0.0
) -> FloatArray:
    """State vector ``[φ, φ̇, v, y, 1]`` (eq 3.20)."""
    return np.array([pedal_rad, pedal_rate_radps, speed_mps, position_m, 1.0])
