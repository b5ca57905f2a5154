"""Traction force from the longitudinal force balance (thesis §2.2.6, Figs 2-10/2-11).

F_traction = M a  +  M g sin θ  +  ½ ρ C_dA v²  +  M g C_rr cos θ
             inertia   gradient     aerodynamic     rolling

(the force diagram of Fig 2-10; the same balance as eq 2.2 and eq 3.4). Also the inverse: the
traction at the wheels implied by the engine torque in the identified gear, used by the gradient
fusion and the least-squares mass estimator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from pipelines.truck import G_MPS2, RHO_AIR_KGPM3, TruckSpec, wheel_force_from_torque_n

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class TractionForces:
    """Force balance components [N] (Fig 2-11) and their sum, the traction force."""

    inertia_n: FloatArray
    grade_n: FloatArray
    aero_n: FloatArray
    roll_n: FloatArray

    @property
    def traction_n(self) -> FloatArray:
        return self.inertia_n + self.grade_n + self.aero_n + self.roll_n


def aero_force_n(
    speed_mps: npt.ArrayLike, cda_m2: float, rho_kgpm3: float = RHO_AIR_KGPM3, wind_mps: float = 0.0
) -> FloatArray:
    """Aerodynamic drag ½ρC_dA(v + v_wind)² [N] (§2.2.4, eq 2.2), sign-preserving."""
    u = np.asarray(speed_mps, dtype=np.float64) + wind_mps
    return 0.5 * rho_kgpm3 * cda_m2 * u * np.abs(u)


def traction_forces(
    speed_mps: npt.ArrayLike,
    accel_mps2: npt.ArrayLike,
    grade_rad: npt.ArrayLike,
    mass_kg: npt.ArrayLike,
    truck: TruckSpec,
    rho_kgpm3: float = RHO_AIR_KGPM3,
) -> TractionForces:
    """Split the traction force into inertia, gradient, aero and rolling parts (§2.2.6).

    Parameters
    ----------
    speed_mps : v [m/s]; accel_mps2 : a [m/s²]; grade_rad : θ [rad]; mass_kg : M [kg] (scalar or per sample)
    truck : supplies C_dA [m²] and C_rr [-]
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    a = np.asarray(accel_mps2, dtype=np.float64)
    th = np.asarray(grade_rad, dtype=np.float64)
    m = np.broadcast_to(np.asarray(mass_kg, dtype=np.float64), v.shape)
    return TractionForces(
        m * a, m * G_MPS2 * np.sin(th), aero_force_n(v, truck.cda_m2, rho_kgpm3), m * G_MPS2 * truck.crr * np.cos(th)
    )


#: re-exported: the drivetrain relation lives with the truck (``pipelines.truck``)
__all__ = ["TractionForces", "aero_force_n", "traction_forces", "wheel_force_from_torque_n"]
