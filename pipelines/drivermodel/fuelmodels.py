"""Fuel models of the what-if: the truck's fitted fuel-rate maps (eq 2.5) as a function of the simulated
run, or the VECTO engine map when no fitted map is given (thesis §2.2.7, Appendix 2).

Split out of :mod:`pipelines.drivermodel.whatif` so the uncertainty propagation can draw map replicates
without importing the what-if itself.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pipelines.drivermodel.errors import SimulationSpecError
from pipelines.drivermodel.nmpc import FuelMap, FuelModel, Powertrain

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PowerMapFuel:
    """The truck's fitted power-based fuel map λ(ω, P⁺) (§2.2.8 formulation) as a :class:`FuelModel`.

    The what-if gives engine speed ω [rad/s] and torque T [N m] (``Powertrain.engine_operating_point``);
    the map wants positive traction power at the wheel, ``P⁺ = η T ω`` [W] (η the drivetrain efficiency).

    Attributes
    ----------
    coefficients : q_ij of :data:`pipelines.fleet.fuel_map.POWER_TERMS` (P in units of 100 kW)
    drivetrain_efficiency : η [-] in (0, 1]
    """

    coefficients: tuple[float, ...]
    drivetrain_efficiency: float

    def fuel_rate_lph(self, engine_speed_radps: FloatArray, engine_torque_nm: FloatArray) -> FloatArray:
        from pipelines.fleet.fuel_map import POWER_SCALE_W, POWER_TERMS
        from pipelines.fleet.traction_map import polynomial_surface

        w = np.asarray(engine_speed_radps, float)
        p = np.maximum(self.drivetrain_efficiency * np.asarray(engine_torque_nm, float) * w, 0.0) / POWER_SCALE_W
        return np.maximum(polynomial_surface(self.coefficients, POWER_TERMS, w, p), 0.0)


@dataclass(frozen=True)
class PedalMapFuel:
    """The truck's fitted steady-state fuel map λ(v, φ) of eq 2.5 (Table 2-4 form, §2.2.7) [L/h].

    Fed the simulated speed [m/s] and the pedal position as a percentage of full travel (the map's φ),
    as the thesis uses pedal position as the indicator of fuel use (§3.3.2, Chapter 2).

    Attributes
    ----------
    coefficients : eq 2.5 coefficients in :data:`pipelines.fleet.fuel_map.FUEL_TERMS` order (v in m/s, φ in %)
    """

    coefficients: tuple[float, ...]

    def fuel_rate_lph_speed_pedal(self, speed_mps: FloatArray, pedal_pct: FloatArray) -> FloatArray:
        from pipelines.fleet.fuel_map import FUEL_TERMS
        from pipelines.fleet.traction_map import polynomial_surface

        return np.maximum(
            polynomial_surface(
                self.coefficients,
                FUEL_TERMS,
                np.asarray(speed_mps, float),
                np.clip(np.asarray(pedal_pct, float), 0.0, 100.0),
            ),
            0.0,
        )


def _coefficients(table: object, terms_name: str, field: str) -> tuple[float, ...]:
    from pipelines.fleet import fuel_map as fm
    from pipelines.fleet.traction_map import coefficients_from_table

    terms = getattr(fm, terms_name)
    if not isinstance(table, Mapping):
        raise SimulationSpecError(field, f"must be an object of coefficients, got {type(table).__name__}")
    try:  # the power map names its terms q_ij (PowerFuelMap.to_dict), the eq 2.5 map p_ij (Table 2-4)
        c = (
            tuple(float(table[f"q{i}{j}"]) for i, j in terms)
            if terms_name == "POWER_TERMS"
            else coefficients_from_table(table, terms)
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise SimulationSpecError(field, f"needs coefficients {sorted(table)} to cover the map's terms: {exc}") from exc
    if not all(math.isfinite(x) for x in c):
        raise SimulationSpecError(field, "coefficients must be finite numbers")
    return tuple(float(x) for x in c)


def fuel_model_from_maps(
    maps: Mapping[str, Any] | None, powertrain: Powertrain
) -> tuple[FuelModel | PedalMapFuel, str]:
    """The fuel model of a what-if: the truck's fitted maps when given, else the VECTO engine map.

    Preference: the power-based map (consistent with the simulated traction force whatever the pedal
    calibration), then the steady (v, φ) surface of eq 2.5, then the VECTO engine map through the gear
    choice. ``maps`` is the spec's ``maps`` object: ``{"power_fuel": {"coefficients": {...}}, "fuel":
    {"steady": {"coefficients": {...}}} | {"coefficients": {...}}, "truck_id": .., "version": ..}``.
    Returns the model and a description of it.
    """
    if maps:
        tag = f"truck {maps.get('truck_id')} map v{maps.get('version')}"
        if maps.get("power_fuel"):
            c = _coefficients(maps["power_fuel"].get("coefficients"), "POWER_TERMS", "maps.power_fuel.coefficients")
            return PowerMapFuel(c, powertrain.truck.drivetrain_efficiency), f"{tag}: power-based fuel map"
        if maps.get("fuel"):
            f = maps["fuel"]
            steady = (f.get("steady") or {}).get("coefficients")
            c = _coefficients(steady if steady else f.get("coefficients"), "FUEL_TERMS", "maps.fuel.coefficients")
            return PedalMapFuel(c), f"{tag}: (speed, pedal) fuel map (eq 2.5)"
    return FuelMap.from_vecto(), "VECTO engine map (no fitted truck map)"
