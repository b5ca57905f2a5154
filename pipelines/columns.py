"""Column names of the 20 Hz trip frame: the contract between trip steps, fleet fits and reports.

:func:`pipelines.flows.run_trip` returns a pandas DataFrame on a uniform 20 Hz grid (thesis §2.2.1)
with these columns (SI units; booleans as ``bool``; a value that cannot be computed is NaN, and
the step status in the trip result says why). Fleet-level steps (maps, roundabouts, statistics)
and reports read only these names.
"""

from __future__ import annotations

from typing import Final

RATE_HZ: Final = 20.0  # thesis §2.2.1

T_S: Final = "t_s"  # epoch seconds [s]
VALID: Final = "valid"  # bool: sample is inside a gap-free run (not bridging a long gap)
SPEED_MPS: Final = "speed_mps"  # filtered wheel-based speed [m/s]
SPEED_RAW_MPS: Final = "speed_raw_mps"  # unfiltered (interpolated) wheel-based speed [m/s]
ACCEL_MPS2: Final = "accel_mps2"  # derivative of filtered speed [m/s²]
DISTANCE_M: Final = "distance_m"  # cumulative distance from the trip start [m]
PEDAL_PCT: Final = "pedal_pct"  # accelerator pedal position φ [%] (0–100)
BRAKE: Final = "brake"  # bool: service brake switch
CRUISE: Final = "cruise"  # bool: cruise control active
CLUTCH: Final = "clutch"  # bool: clutch switch
ENGINE_SPEED_RADPS: Final = "engine_speed_radps"  # [rad/s]
ENGINE_TORQUE_PCT: Final = "engine_torque_pct"  # actual engine percent torque [%]
FUEL_RATE_LPH: Final = "fuel_rate_lph"  # [L/h]
FUEL_USED_L: Final = "fuel_used_l"  # cumulative fuel since trip start, from fuel_used_hr [L]
GEAR: Final = "gear"  # identified gear, 1 = lowest; 0 = none (stationary / clutch / neutral)
GEAR_CHANGE: Final = "gear_change"  # bool: a gear change event at this sample
NO_GEAR_CHANGE_2S: Final = "no_gear_change_2s"  # bool: no gear change within ±2 s (§2.2.6 selections)
GRADE_RAD: Final = "grade_rad"  # road gradient θ [rad] (best available estimate)
GRADE_STD_RAD: Final = "grade_std_rad"  # its 1-σ uncertainty [rad] (NaN if unknown)
MASS_KG: Final = "mass_kg"  # mass used for the force balance [kg], segment-wise: the new mass after a detected change
MASS_LO_KG: Final = "mass_lo_kg"  # 95 % interval of mass_kg, lower end [kg] (NaN: an assumed mass)
MASS_HI_KG: Final = "mass_hi_kg"  # 95 % interval of mass_kg, upper end [kg]
MASS_VALID: Final = "mass_valid"  # bool: before any detected mass change (§2.2.5)
TRACTION_FORCE_N: Final = "traction_force_n"  # estimated traction force (§2.2.6) [N]
F_INERTIA_N: Final = "f_inertia_n"  # M·a [N]
F_GRADE_N: Final = "f_grade_n"  # M·g·sin θ [N]
F_AERO_N: Final = "f_aero_n"  # ½ρC_dA v² [N]
F_ROLL_N: Final = "f_roll_n"  # M·g·C_rr·cos θ [N]
LAT_DEG: Final = "lat_deg"  # WGS84 latitude [deg]
LON_DEG: Final = "lon_deg"  # WGS84 longitude [deg]
HEADING_DEG: Final = "heading_deg"  # GPS bearing [deg]
ACCEL_LAT_MPS2: Final = "accel_lat_mps2"  # filtered lateral acceleration [m/s²]
STATE_A: Final = "state_a"  # Group A state (Table 2-5): accelerating|constant|decelerating|stationary
STATE_B: Final = "state_b"  # Group B state (Table 2-6): braking|cruise|accelerator|coasting ('' when stationary)
ENGINE_ON: Final = "engine_on"  # bool: engine running (engine speed > 0 or ignition on)
PTO: Final = "pto"  # PTO engaged: 1.0 engaged, 0.0 off, NaN no PTO signal logged (FMS CCVS1 PTO state)
SPEED_LIMIT_MPS: Final = "speed_limit_mps"  # OSM speed limit of the map-matched way [m/s] (NaN: no map / not matched)
SPEED_LIMIT_TAGGED: Final = "speed_limit_tagged"  # bool: that limit is a maxspeed tag (else the road class default)
