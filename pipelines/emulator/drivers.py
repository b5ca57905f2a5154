"""Parametric driving styles of the emulated drivers (thesis §2.3, ``shared/SPEC.md`` §7).

The thesis compares two drivers of identical trucks (§2.3, Table 2-7, Figs 2-30…2-38): Driver 1
(high fuel use) never engages cruise control on roundabouts, drives faster, demands full pedal at high
speed and spends more time stationary; Driver 2 (low fuel use) drives slower, uses cruise control on
about 40 % of the roundabout distance and on much of the motorway, and uses 4–7 % less fuel per
roundabout. :data:`STYLES` holds the two as ``"aggressive"`` and ``"economical"`` (plus a middle
``"normal"``).

The control law the emulator applies with these parameters is human-like rather than optimal: the
driver previews a finite stretch of road (speed limits, curvature ``v ≤ sqrt(a_lat/κ)``, stops),
updates the pedal intermittently (every ``update_s`` on average, thesis Appendix 2's intermittent
control), with noise on the commanded pedal and on the chosen target speed, and a first-order pedal
lag.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass, fields
from typing import Final

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class DriverStyle:
    """Parameters of one driving style.

    Attributes
    ----------
    name : style name
    speed_factor : chosen speed / speed limit [-]
    lat_accel_mps2 : lateral acceleration accepted in curves and roundabouts [m/s²]
    accel_mps2 : largest longitudinal acceleration aimed for [m/s²]
    decel_mps2 : comfortable braking deceleration used for previewed slow-downs [m/s²]
    speed_gain_1ps : gain from speed error to desired acceleration [1/s]
    pedal_max_pct : highest pedal position the driver uses [%]
    update_s : mean interval between pedal updates (intermittent control) [s]
    pedal_noise_pct : standard deviation of the commanded pedal noise [%]
    preview_s : preview time beyond the braking distance [s]
    cruise_motorway : probability per second of steady driving to engage cruise on rural/dual/motorway roads [1/s]
    cruise_roundabout : probability per second of steady driving to engage cruise on a roundabout [1/s]
    cruise_min_mps : lowest speed at which the driver engages cruise control [m/s]
    pedal_tau_s : first-order pedal lag time constant [s]
    reaction_s : mean start-up delay after a light turns green or a gap appears [s]
    speed_noise : relative standard deviation of the chosen target speed [-]
    dwell_factor : multiplies stationary times (deliveries, waiting) — Driver 1 spends more time stationary [-]
    retarder_use : share of previewed slow-downs done with the retarder rather than the service brake [-]
    """

    name: str
    speed_factor: float
    lat_accel_mps2: float
    accel_mps2: float
    decel_mps2: float
    speed_gain_1ps: float
    pedal_max_pct: float
    update_s: float
    pedal_noise_pct: float
    preview_s: float
    cruise_motorway: float
    cruise_roundabout: float
    cruise_min_mps: float
    pedal_tau_s: float
    reaction_s: float
    speed_noise: float
    dwell_factor: float
    retarder_use: float

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name":
                continue
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"DriverStyle.{f.name} must be a finite number >= 0, got {value!r}")
        if not 0 < self.pedal_max_pct <= 100:
            raise ValueError(f"DriverStyle.pedal_max_pct must be in (0, 100], got {self.pedal_max_pct!r}")
        if self.update_s <= 0 or self.pedal_tau_s <= 0 or self.decel_mps2 <= 0:
            raise ValueError(
                "DriverStyle.update_s, pedal_tau_s and decel_mps2 must be > 0, got "
                f"{self.update_s!r}, {self.pedal_tau_s!r}, {self.decel_mps2!r}"
            )

    def as_array(self) -> npt.NDArray[np.float64]:
        """The numeric parameters in field order (for the time-stepping core)."""
        return np.array(astuple(self)[1:], dtype=np.float64)


#: Slots of the driver pack (:meth:`DriverStyle.as_array`: the numeric fields in declaration order) that the
#: vehicle core reads by name (tests/emulator check the order against the dataclass).
D_SPEED_FACTOR: Final = 0
D_LAT_ACCEL_MPS2: Final = 1
D_ACCEL_MPS2: Final = 2
D_DECEL_MPS2: Final = 3
D_SPEED_GAIN_1PS: Final = 4
D_PEDAL_MAX_PCT: Final = 5
D_UPDATE_S: Final = 6
D_PEDAL_NOISE_PCT: Final = 7
D_PREVIEW_S: Final = 8
D_CRUISE_MOTORWAY: Final = 9
D_CRUISE_ROUNDABOUT: Final = 10
D_CRUISE_MIN_MPS: Final = 11
D_PEDAL_TAU_S: Final = 12
D_REACTION_S: Final = 13
D_SPEED_NOISE: Final = 14
D_DWELL_FACTOR: Final = 15
D_RETARDER_USE: Final = 16

AGGRESSIVE = DriverStyle(
    "aggressive",
    speed_factor=1.0,
    lat_accel_mps2=1.5,
    accel_mps2=0.72,
    decel_mps2=1.1,
    speed_gain_1ps=0.7,
    pedal_max_pct=100.0,
    update_s=0.45,
    pedal_noise_pct=3.0,
    preview_s=4.0,
    cruise_motorway=0.03,
    cruise_roundabout=0.0,
    cruise_min_mps=8.0,
    pedal_tau_s=0.2,
    reaction_s=1.6,
    speed_noise=0.025,
    dwell_factor=1.35,
    retarder_use=0.4,
)
ECONOMICAL = DriverStyle(
    "economical",
    speed_factor=0.97,
    lat_accel_mps2=1.45,
    accel_mps2=0.65,
    decel_mps2=1.0,
    speed_gain_1ps=0.65,
    pedal_max_pct=90.0,
    update_s=0.5,
    pedal_noise_pct=2.5,
    preview_s=6.0,
    cruise_motorway=0.25,
    cruise_roundabout=0.25,
    cruise_min_mps=4.0,
    pedal_tau_s=0.25,
    reaction_s=1.2,
    speed_noise=0.02,
    dwell_factor=1.0,
    retarder_use=0.7,
)
NORMAL = DriverStyle(
    "normal",
    speed_factor=1.0,
    lat_accel_mps2=1.6,
    accel_mps2=0.9,
    decel_mps2=1.2,
    speed_gain_1ps=0.8,
    pedal_max_pct=95.0,
    update_s=0.45,
    pedal_noise_pct=3.0,
    preview_s=4.0,
    cruise_motorway=0.1,
    cruise_roundabout=0.1,
    cruise_min_mps=6.0,
    pedal_tau_s=0.18,
    reaction_s=1.5,
    speed_noise=0.025,
    dwell_factor=1.15,
    retarder_use=0.5,
)

#: the named styles a fleet can use
STYLES: dict[str, DriverStyle] = {s.name: s for s in (AGGRESSIVE, ECONOMICAL, NORMAL)}


def style(name: str) -> DriverStyle:
    """Look up a style by name; raises ``ValueError`` naming the unknown style."""
    try:
        return STYLES[name]
    except KeyError:
        raise ValueError(f"unknown driving style {name!r}; expected one of {sorted(STYLES)}") from None


#: first names and surnames for generated drivers
_FIRST = (
    "Alex",
    "Sam",
    "Chris",
    "Jo",
    "Pat",
    "Robin",
    "Lee",
    "Kim",
    "Dana",
    "Toni",
    "Jamie",
    "Morgan",
    "Casey",
    "Jordan",
    "Riley",
    "Charlie",
)
_LAST = (
    "Walker",
    "Hughes",
    "Patel",
    "Khan",
    "Evans",
    "Clarke",
    "Murray",
    "Shaw",
    "Barnes",
    "Lloyd",
    "Reid",
    "Hayes",
    "Porter",
    "Fox",
    "Mills",
    "Grant",
)


def driver_name(rng: np.random.Generator) -> str:
    """A random driver name."""
    return f"{_FIRST[int(rng.integers(len(_FIRST)))]} {_LAST[int(rng.integers(len(_LAST)))]}"
