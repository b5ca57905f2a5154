"""Truck specification shared by the emulator, the trip pipelines and the driver model.

Defaults are the 2016 DAF CF85 of thesis Chapter 2 (Table 2-2 engine, ``shared/SPEC.md`` §7) with
the drag and rolling coefficients of Table 3-1. The Chapter 3/4 driver model uses its own Table 3-1
set (:data:`THESIS_CH3_TRUCK`: 2000 N m, single gear 5.74, final drive 3.44).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

G_MPS2 = 9.81  # gravitational acceleration [m/s²]
RHO_AIR_KGPM3 = 1.225  # air density [kg/m³], Table 3-1

#: ZF AS-Tronic 12-speed direct-drive ratios (SPEC §7: direct top gear, lowest ≈ 15.9, step ≈ 1.28)
DAF_CF85_GEAR_RATIOS: tuple[float, ...] = (15.86, 12.33, 9.57, 7.44, 5.87, 4.57, 3.47, 2.70, 2.10, 1.63, 1.29, 1.00)


@dataclass(frozen=True)
class TruckSpec:
    """Physical parameters of one truck (tractor + trailer).

    Attributes
    ----------
    max_torque_nm : engine maximum torque [N m] (Table 2-2: 2100)
    torque_band_radps : engine speed range of maximum torque [rad/s] (Table 2-2: 104–151)
    max_power_w : engine maximum power [W] (Table 2-2: 320 kW)
    power_band_radps : engine speed range of maximum power [rad/s] (Table 2-2: 151–178)
    gear_ratios : gearbox ratios, lowest gear first [-]
    final_drive : final drive (axle) ratio [-]
    wheel_radius_m : dynamic wheel radius [m] (Table 3-1: 0.5)
    drivetrain_efficiency : η, 1 − drivetrain losses (§2.2.5: losses 8 % → 0.92)
    cda_m2 : drag area C_dA [m²] (Table 3-1: 6.62)
    crr : rolling resistance coefficient [-] (Table 3-1: 662e-5)
    mass_kg : nominal gross combination mass [kg]
    idle_speed_radps : engine idle speed [rad/s]
    max_engine_speed_radps : governed engine speed [rad/s]
    engine_inertia_kgm2 : engine + flywheel rotational inertia [kg m²] (VECTO 40 t generic engine .veng: 5.1471)
    wheel_inertia_kgm2 : all wheels together [kg m²] (VECTO .vveh: 14.9 per wheel, 12 wheels)
    """

    max_torque_nm: float = 2100.0
    torque_band_radps: tuple[float, float] = (104.0, 151.0)
    max_power_w: float = 320e3
    power_band_radps: tuple[float, float] = (151.0, 178.0)
    gear_ratios: tuple[float, ...] = field(default=DAF_CF85_GEAR_RATIOS)
    final_drive: float = 2.69
    wheel_radius_m: float = 0.5
    drivetrain_efficiency: float = 0.92
    cda_m2: float = 6.62
    crr: float = 0.00662
    mass_kg: float = 40000.0
    idle_speed_radps: float = 600.0 * 2 * math.pi / 60
    max_engine_speed_radps: float = 190.0
    engine_inertia_kgm2: float = 5.1471
    wheel_inertia_kgm2: float = 12 * 14.9

    def __post_init__(self) -> None:
        for name in ("max_torque_nm", "max_power_w", "final_drive", "wheel_radius_m", "cda_m2", "mass_kg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TruckSpec.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.gear_ratios or any(r <= 0 for r in self.gear_ratios):
            raise ValueError(f"TruckSpec.gear_ratios must be positive, got {self.gear_ratios!r}")
        if not 0 < self.drivetrain_efficiency <= 1:
            raise ValueError(f"TruckSpec.drivetrain_efficiency must be in (0, 1], got {self.drivetrain_efficiency}")
        if not 0 <= self.crr < 0.1:
            raise ValueError(f"TruckSpec.crr must be in [0, 0.1), got {self.crr}")

    def overall_ratios(self) -> tuple[float, ...]:
        """Engine-speed / wheel-speed ratio per gear, ``G_gear · G_FD`` [-]."""
        return tuple(g * self.final_drive for g in self.gear_ratios)

    def speed_ratios(self) -> tuple[float, ...]:
        """Engine speed [rad/s] per vehicle speed [m/s] per gear, ``G_gear G_FD / r_wheel`` [rad/m] (§2.2.2)."""
        return tuple(g * self.final_drive / self.wheel_radius_m for g in self.gear_ratios)

    def rotating_mass_kg(self, gear: int) -> float:
        """Equivalent mass of the rotating parts in ``gear`` (1 = lowest) with the clutch closed [kg].

        ``J_wheel / r² + η J_engine (G_gear G_FD / r)²`` — added to the vehicle mass in the inertia
        term of the force balance (not in the thesis's balance, large in low gears).
        """
        k = self.gear_ratios[gear - 1] * self.final_drive / self.wheel_radius_m
        wheels = self.wheel_inertia_kgm2 / self.wheel_radius_m**2
        return wheels + self.drivetrain_efficiency * self.engine_inertia_kgm2 * k * k

    def with_(self, **changes: object) -> TruckSpec:
        """A copy with ``changes`` applied (validated)."""
        return replace(self, **changes)  # type: ignore[arg-type]


DAF_CF85 = TruckSpec()

#: Thesis Table 3-1: the generic tractor of the Chapter 3/4 driver model (one fixed gear).
THESIS_CH3_TRUCK = TruckSpec(
    max_torque_nm=2000.0,
    gear_ratios=(5.74,),
    final_drive=3.44,
    wheel_radius_m=0.5,
    cda_m2=6.62,
    crr=0.00662,
    mass_kg=36600.0,
    drivetrain_efficiency=1.0,
)


def wheel_force_from_torque_n(
    engine_torque_pct: npt.ArrayLike, gear: npt.ArrayLike, truck: TruckSpec
) -> npt.NDArray[np.float64]:
    """Traction at the wheels from the FMS actual engine torque in the identified gear [N].

    F = η · (τ/100) T_max · G_gear G_FD / r_wheel (eqs 3.1–3.3 with the Chapter 2 truck); NaN where
    the gear is unknown (0). The FMS torque is a percentage of the reference (maximum) torque.
    """
    tau = np.asarray(engine_torque_pct, dtype=np.float64)
    g = np.asarray(gear, dtype=np.int64)
    ratios = np.concatenate(([np.nan], np.asarray(truck.gear_ratios, dtype=np.float64)))
    gr = ratios[np.clip(g, 0, len(truck.gear_ratios))]
    overall = gr * truck.final_drive / truck.wheel_radius_m
    return truck.drivetrain_efficiency * tau / 100.0 * truck.max_torque_nm * overall
