"""The canonical signal table of the SRF logger (thesis Table 2-1, ``shared/SPEC.md`` §1).

Every signal the in-cab logger sends has one canonical name, the unit it has *on the wire*, its
native sample rate, how it must be interpolated onto a common grid (§2.2.1) and the physical range
outside which a value is rejected at ingest. Raw samples are stored in wire units, losslessly; the
conversion to SI happens once, here, in :func:`to_si`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt


class Source(StrEnum):
    """Where a signal comes from."""

    FMS = "fms"
    PHONE = "phone"
    LOGGER = "logger"


class Interp(StrEnum):
    """How a signal is brought onto a common time grid (thesis §2.2.1)."""

    LINEAR = "linear"  # continuous quantities
    PREVIOUS = "previous"  # switches, counters, quantised totals: hold the last value


@dataclass(frozen=True)
class Signal:
    """One row of thesis Table 2-1.

    Attributes
    ----------
    name : canonical name used on the wire, in storage and in pipelines
    source : FMS port, phone sensor or the logger itself
    wire_unit : unit of the values as sent and stored
    si_unit : unit after :func:`to_si`
    si_scale, si_offset : ``si = wire * si_scale + si_offset``
    rate_hz : the logger's native sample rate [Hz] (the emulator uses it; ingest accepts any rate)
    interp : interpolation kind for resampling
    lo, hi : physical range in wire units; values outside are rejected at ingest
    """

    name: str
    source: Source
    wire_unit: str
    si_unit: str
    rate_hz: float
    interp: Interp
    lo: float
    hi: float
    si_scale: float = 1.0
    si_offset: float = 0.0
    description: str = ""


_F, _P, _L = Source.FMS, Source.PHONE, Source.LOGGER
_LIN, _PREV = Interp.LINEAR, Interp.PREVIOUS
_KMH = 1.0 / 3.6
_RPM = 2.0 * math.pi / 60.0

SIGNAL_TABLE: tuple[Signal, ...] = (
    Signal("fuel_used_lowres", _F, "L", "L", 1, _PREV, 0, 4.2e9, description="total fuel used, 0.5 L steps"),
    Signal("engine_speed", _F, "rpm", "rad/s", 50, _LIN, 0, 8031.875, _RPM, description="engine speed"),
    Signal("distance_hr", _F, "m", "m", 1, _LIN, 0, 2.2e10, description="high-resolution vehicle distance"),
    Signal("coolant_temp", _F, "degC", "degC", 1, _LIN, -40, 210, description="engine coolant temperature"),
    Signal("wheel_speed", _F, "km/h", "m/s", 20, _LIN, 0, 250.996, _KMH, description="wheel-based speed"),
    Signal("clutch_switch", _F, "bool", "bool", 10, _PREV, 0, 1, description="clutch pedal switch"),
    Signal("brake_switch", _F, "bool", "bool", 10, _PREV, 0, 1, description="service brake switch"),
    Signal("cruise_active", _F, "bool", "bool", 10, _PREV, 0, 1, description="cruise control engaged"),
    Signal(
        "pto_state",
        _F,
        "code",
        "code",
        10,
        _PREV,
        0,
        29,
        description="PTO governor state (FMS CCVS1, SPN 976): 0 off/disabled, 3/4 standby, other codes engaged",
    ),
    Signal("accel_pedal", _F, "%", "%", 50, _LIN, 0, 100, description="accelerator pedal position"),
    Signal("axle1_weight", _F, "kg", "kg", 1, _LIN, 0, 32767.5, description="axle 1 weight"),
    Signal("axle2_weight", _F, "kg", "kg", 1, _LIN, 0, 32767.5, description="axle 2 weight"),
    Signal("axle3_weight", _F, "kg", "kg", 1, _LIN, 0, 32767.5, description="axle 3 weight"),
    Signal("ambient_temp", _F, "degC", "degC", 1, _LIN, -273, 1735, description="ambient air temperature"),
    Signal("fuel_rate", _F, "L/h", "L/h", 10, _LIN, 0, 3212.75, description="engine fuel rate"),
    Signal("fuel_economy", _F, "km/L", "km/L", 10, _LIN, 0, 125.5, description="instantaneous fuel economy"),
    Signal("fuel_used_hr", _F, "L", "L", 1, _PREV, 0, 4.2e6, description="total fuel used, 0.001 L steps"),
    Signal("engine_load", _F, "%", "%", 20, _LIN, 0, 250, description="engine percent load at current speed"),
    Signal("engine_torque", _F, "%", "%", 20, _LIN, -125, 125, description="actual engine percent torque"),
    Signal("brake_air_pressure1", _F, "kPa", "Pa", 1, _LIN, 0, 2000, 1000.0, description="brake circuit 1"),
    Signal("brake_air_pressure2", _F, "kPa", "Pa", 1, _LIN, 0, 2000, 1000.0, description="brake circuit 2"),
    Signal("def_level", _F, "%", "%", 1, _LIN, 0, 100, description="diesel exhaust fluid tank level"),
    Signal("gross_weight", _F, "kg", "kg", 1, _LIN, 0, 655350, description="combination vehicle weight"),
    Signal("retarder_torque", _F, "%", "%", 10, _LIN, -125, 125, description="actual retarder percent torque"),
    Signal("latitude", _P, "deg", "deg", 1, _LIN, -90, 90, description="WGS84 latitude"),
    Signal("longitude", _P, "deg", "deg", 1, _LIN, -180, 180, description="WGS84 longitude"),
    Signal("altitude", _P, "m", "m", 1, _LIN, -1000, 9000, description="GPS altitude (poor)"),
    Signal("bearing", _P, "deg", "deg", 1, _PREV, 0, 360, description="GPS course over ground"),
    Signal("gps_speed", _P, "m/s", "m/s", 1, _LIN, 0, 100, description="GPS speed"),
    Signal("accel_long", _P, "m/s2", "m/s2", 100, _LIN, -50, 50, description="longitudinal acceleration"),
    Signal("accel_lat", _P, "m/s2", "m/s2", 100, _LIN, -50, 50, description="lateral acceleration"),
    Signal("accel_vert", _P, "m/s2", "m/s2", 100, _LIN, -50, 50, description="vertical acceleration"),
    Signal("ignition", _L, "bool", "bool", 0, _PREV, 0, 1, description="ignition on/off events"),
)

SIGNALS: dict[str, Signal] = {s.name: s for s in SIGNAL_TABLE}
SIGNAL_NAMES: tuple[str, ...] = tuple(SIGNALS)
#: signals the logger streams continuously (ignition comes as events)
STREAMED_SIGNALS: tuple[str, ...] = tuple(n for n in SIGNAL_NAMES if n != "ignition")
#: total native samples per second of driving, all streamed signals together
SAMPLES_PER_SECOND: float = float(sum(SIGNALS[n].rate_hz for n in STREAMED_SIGNALS))


def signal(name: str) -> Signal:
    """Look up a signal by canonical name; raises ``KeyError`` naming the unknown signal."""
    try:
        return SIGNALS[name]
    except KeyError:
        raise KeyError(
            f"unknown signal {name!r}; expected one of thesis Table 2-1: {', '.join(SIGNAL_NAMES)}"
        ) from None


def to_si(name: str, values: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Convert wire-unit values of signal ``name`` to SI (km/h → m/s, rpm → rad/s, kPa → Pa)."""
    s = signal(name)
    return np.asarray(values, dtype=np.float64) * s.si_scale + s.si_offset


def from_si(name: str, values: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Inverse of :func:`to_si`."""
    s = signal(name)
    return (np.asarray(values, dtype=np.float64) - s.si_offset) / s.si_scale
