"""Fitting the driver model to on-road drives: the truck's own trips (thesis §3.5 method, issue 19 item 2).

The simulator sessions of §3.4 record the pedal force on a known vehicle; a telematics trip records the
FMS pedal position, the engine's actual torque, the identified gear and (after the trip pipeline) the
mass and road gradient. The first on-road fit (``fitting.fit_on_road``) fed the raw pedal percentage of
the *longest non-braking stretch* to the thesis's Chapter 3 truck (one gear, 5.74 × 3.44, 36.6 t).
That failed for three reasons, found on the default fleet (``simulate-fleet --trucks 2 --days 2
--seed 11``, the aggressive driver's first trip: q1s = 0.78, Γ = 0.917):

1. **Cruise control.** The longest non-braking stretch was 737 s of motorway *cruise control*: pedal
   0 % while the cruise controller drove the truck at 17–22 m/s. A model that reproduces "pedal 0"
   never moves; Γ ≈ 1 and the optimiser returns a weight below the move-off threshold.
2. **The wrong vehicle.** The same pedal angle drives the Chapter 3 truck with 219 kN/rad; the DAF in
   its top gear makes 29 kN/rad (and 14× more in its lowest). No single weight reproduces both the
   recorded pedal and the recorded speed on that model (Γ = 0.25–0.5 even for clean stretches).
3. **Gradient.** The linear model's road is flat; a climb needs pedal the model attributes to the driver.

The fit here removes each cause:

* Stretches (:func:`driver_stretches`) are where *the driver* works the accelerator: valid samples,
  no service brake, no cruise control, a gear engaged, moving, Group B accelerator or coasting
  (Table 2-6), at least :data:`MIN_STRETCH_S` long.
* The recorded drive becomes the driver model's input through the traction it commanded: the wheel
  force from the FMS engine torque in the identified gear (eq 3.1–3.3, ``wheel_force_from_torque_n``)
  minus the gradient force ``M g sin θ`` of the pipeline's mass and gradient (flat-road equivalent).
* The vehicle (:func:`on_road_model`) is this truck's (its mass, C_dA, C_rr) with the thesis's pedal
  and a traction of ``k_thesis · M / M_thesis`` per radian, so one radian of this *thesis-equivalent
  pedal* gives the acceleration it gives the Chapter 3 truck: the fitted weights are on the thesis's
  scale (its drivers: q1s 100–750) and the Chapter 4 feedback weights (q2s = 80, q2φ = 50) keep their
  meaning in the what-if, which drives this same model.

The driver's target is their own recorded speed with exact preview (they intended what they drove),
so above the weight at which the model follows the trace Γ is nearly flat: the fitted weight is the
thesis's *lower bound* (§3.5), and the quality check accepts that shape (``quality.Identifiability``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines import columns as C
from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.fitting import (
    FitResult,
    PooledFittingProblem,
    assess_fit,
    fit_weights,
    fitting_problem,
)
from pipelines.drivermodel.sessions import Session
from pipelines.drivermodel.tasks import SimulationOptions
from pipelines.drivermodel.vehicle import PedalParams, VehicleParams, VehiclePedalModel
from pipelines.truck import G_MPS2, RHO_AIR_KGPM3, THESIS_CH3_TRUCK, TruckSpec, wheel_force_from_torque_n

FloatArray = npt.NDArray[np.float64]

#: Shortest stretch of the driver's own accelerator control that enters a fit [s]. Tuning (2-day default fleets,
#: seeds 11, 5, 14, 21): at 60 s a day's trips leave 2–5 usable stretches per driver and some fits weak for want of
#: data (q1s interval 10³ wide); at 30 s 15–25, every fit good. Checked on seeds 27, 33, 40.
MIN_STRETCH_S = 30.0
#: Stretches pooled in one fit (the longest first): enough for a stable Γ, bounded run time.
MAX_STRETCHES = 30
#: Step of the fitted closed-loop runs [s] (the frame is 20 Hz; the driver model's dynamics are slower).
FIT_DT_S = 0.1
#: The on-road driver brakes to their target when off the accelerator (``SimulationOptions.brake``): in
#: gear a coasting truck slows by engine drag (negative wheel torque, −9 kN on the default fleet), which a
#: brake-less linear model cannot do; without it the model stays fast and then misses the next push.
ON_ROAD_OPTIONS = SimulationOptions(brake=True)
#: Group B states (Table 2-6) in which the driver's foot controls the truck.
DRIVER_STATES = ("accelerator", "coasting")


@dataclass(frozen=True)
class OnRoadModel:
    """The driver model's vehicle for a truck's recorded trips (module docstring).

    Attributes
    ----------
    mass_kg : M [kg] (the pipeline's mass estimate)
    cda_m2, crr : the truck's drag area [m²] and rolling resistance [-]
    traction_n_per_rad : traction per radian of thesis-equivalent pedal [N/rad], ``k_thesis M / M_thesis``
    """

    mass_kg: float
    cda_m2: float
    crr: float
    traction_n_per_rad: float
    aero_k_mps: float = 22.5
    drag_offset_n: float = 0.0

    def __post_init__(self) -> None:
        for k in ("mass_kg", "cda_m2", "traction_n_per_rad"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise DriverModelError(f"OnRoadModel.{k} must be finite and > 0, got {v!r}")

    def vehicle_pedal_model(self) -> VehiclePedalModel:
        """The linear vehicle and (thesis) pedal model of eq 3.20 for this truck."""
        return VehiclePedalModel(
            VehicleParams(
                mass_kg=self.mass_kg,
                cda_m2=self.cda_m2,
                crr=self.crr,
                traction_n_per_rad=self.traction_n_per_rad,
                aero_k_mps=self.aero_k_mps,
                grade_rad=math.asin(self.drag_offset_n / (self.mass_kg * G_MPS2)),
            ),
            PedalParams(),
        )

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> OnRoadModel:
        try:
            return cls(float(d["mass_kg"]), float(d["cda_m2"]), float(d["crr"]), float(d["traction_n_per_rad"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise DriverModelError(f"on-road model: needs mass_kg, cda_m2, crr, traction_n_per_rad ({exc})") from exc


def thesis_traction_n_per_rad() -> float:
    """Traction per radian of the Chapter 3 truck [N/rad]: T_max G_gear G_FD / (φ_max r_wheel) (eq 3.1–3.3)."""
    return VehicleParams().traction_per_rad(PedalParams().max_travel_rad)


def on_road_model(truck: TruckSpec, mass_kg: float) -> OnRoadModel:
    """The truck's driver-model vehicle at ``mass_kg`` [kg] with a thesis-equivalent pedal (module docstring)."""
    if not (math.isfinite(mass_kg) and 1000.0 <= mass_kg <= 80000.0):
        raise DriverModelError(f"mass_kg must be in [1000, 80000] kg, got {mass_kg!r}")
    k = thesis_traction_n_per_rad() * mass_kg / THESIS_CH3_TRUCK.mass_kg
    return OnRoadModel(float(mass_kg), truck.cda_m2, truck.crr, k)


def with_drag_linearised(model: OnRoadModel, speed_mps: FloatArray) -> OnRoadModel:
    """``model`` with the drag ``½ρC_dA v²`` linearised as ``½ρC_dA (k v + c)`` by least squares over ``speed_mps``.

    Eq 3.5 fits ``v² ≈ k v`` through the origin over 0–30 m/s (k = 22.5 m/s): off by ~500 N at 10 m/s,
    a tenth of a truck's cruising traction, which the fit would read as the driver's pedal. Over the
    speeds actually driven a line with an offset is within a few per cent; the offset ``½ρC_dA c`` [N]
    enters the model's constant resistance (eq 3.20's constant state).
    """
    v = np.asarray(speed_mps, float)
    X = np.column_stack([v, np.ones_like(v)])
    k, c = np.linalg.lstsq(X, v * v, rcond=None)[0]
    half = 0.5 * RHO_AIR_KGPM3 * model.cda_m2
    return replace(model, aero_k_mps=float(max(k, 0.0)), drag_offset_n=float(half * c))


@dataclass(frozen=True)
class OnRoadStretch:
    """A stretch of one trip in which the driver controls the truck with the accelerator.

    Attributes
    ----------
    t_s : time from the stretch start [s]
    speed_mps : recorded (filtered) speed [m/s]
    traction_n : flat-road equivalent traction the driver commanded [N]: the wheel force of the FMS
        engine torque in the identified gear minus ``M g sin θ`` and minus the force that accelerates the
        rotating parts (``TruckSpec.rotating_mass_kg``, which the linear model's mass does not carry),
        bridged linearly over gear changes (:data:`SHIFT_WINDOW_S`)
    mass_kg : the pipeline's mass over the stretch (median) [kg]
    name : trip and start label
    balance_ratio : RMS of ``traction − (M a + ½ρC_dA v² + M g C_rr)`` over RMS traction [-]: how far the
        engine's force and the recorded motion disagree given the estimated gradient and mass
        (:data:`MAX_BALANCE_RATIO`)
    """

    t_s: FloatArray
    speed_mps: FloatArray
    traction_n: FloatArray
    mass_kg: float
    name: str
    balance_ratio: float = 0.0

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


def _runs(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of ``mask`` (stop exclusive)."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def driver_stretches(
    frame: pd.DataFrame, truck: TruckSpec, name: str = "trip", min_duration_s: float = MIN_STRETCH_S
) -> list[OnRoadStretch]:
    """The stretches of a trip's 20 Hz frame (:mod:`pipelines.columns`) where the driver works the accelerator.

    Selected samples: valid, service brake off, cruise control off, a gear identified, speed above
    1 m/s, Group B accelerator or coasting, finite engine torque; runs of at least ``min_duration_s``
    [s]. The traction is the wheel force of the engine torque in the identified gear (eq 3.1–3.3)
    minus the gradient force on the pipeline's mass and gradient (NaN gradient counts as flat).
    """
    need = (C.T_S, C.VALID, C.BRAKE, C.CRUISE, C.GEAR, C.SPEED_MPS, C.STATE_B, C.ENGINE_TORQUE_PCT, C.MASS_KG)
    missing = [c for c in need if c not in frame.columns]
    if missing:
        raise DriverModelError(f"{name}: the trip frame lacks column(s) {missing} needed for an on-road fit")
    t = frame[C.T_S].to_numpy(float)
    v = frame[C.SPEED_MPS].to_numpy(float)
    tq = frame[C.ENGINE_TORQUE_PCT].to_numpy(float)
    gear = frame[C.GEAR].to_numpy()
    mass = frame[C.MASS_KG].to_numpy(float)
    grade = frame[C.GRADE_RAD].to_numpy(float) if C.GRADE_RAD in frame.columns else np.zeros_like(t)
    ok = (
        frame[C.VALID].to_numpy(bool)
        & ~frame[C.BRAKE].to_numpy(bool)
        & ~frame[C.CRUISE].to_numpy(bool)
        & (np.nan_to_num(gear.astype(float)) > 0)
        & (v > 1.0)
        & np.isin(frame[C.STATE_B].astype(str).to_numpy(), DRIVER_STATES)
        & np.isfinite(tq)
        & np.isfinite(v)
        & np.isfinite(mass)
    )
    accel = frame[C.ACCEL_MPS2].to_numpy(float) if C.ACCEL_MPS2 in frame.columns else np.gradient(v, t)
    shifting = _shift_windows(frame, t)
    g_idx = np.clip(np.nan_to_num(gear.astype(float)).astype(np.int64), 1, len(truck.gear_ratios))
    m_rot = np.array([truck.rotating_mass_kg(g) for g in range(1, len(truck.gear_ratios) + 1)])[g_idx - 1]
    out = []
    for a, b in _runs(ok):
        if t[b - 1] - t[a] < min_duration_s:
            continue
        sl = slice(a, b)
        m = float(np.median(mass[sl]))
        f = np.nan_to_num(wheel_force_from_torque_n(tq[sl], gear[sl].astype(np.int64), truck))
        f = f - m * G_MPS2 * np.sin(np.nan_to_num(grade[sl])) - m_rot[sl] * np.nan_to_num(accel[sl])
        f = _bridge(f, shifting[sl])
        ts, vs = t[sl] - t[a], v[sl].copy()
        out.append(OnRoadStretch(ts, vs, f, m, f"{name}@{t[a] - t[0]:.0f}s", balance_ratio(ts, vs, f, m, truck)))
    return out


#: A stretch whose force balance leaves more than this share of its traction unexplained is left out of a
#: fit. On the default fleet (GPS-altitude gradient, no DEM) the ratio is bimodal: stretches the model fits
#: (Γ ≈ 0.003–0.04, gradient estimate within 2–4 mrad of the truth) have 0.13–0.5; those at 0.8–3.5 are
#: low-traction stretches where the estimate is off by 10–14 mrad (≈ 5 kN on a 40 t truck, more than the
#: driver's own traction; Γ 1–5.6 at any weight). The threshold sits between the modes.
MAX_BALANCE_RATIO = 0.6


def balance_ratio(
    t_s: FloatArray, speed_mps: FloatArray, traction_n: FloatArray, mass_kg: float, truck: TruckSpec
) -> float:
    """RMS of the flat-road force balance residual ``F − (M a + ½ρC_dA v² + M g C_rr)`` over RMS ``F`` [-] (eq 3.4).

    ``F`` is the stretch's flat-equivalent traction (gradient force already removed), so a large value
    says the gradient or mass estimate does not fit the engine's force: there the driver model would
    read the estimate's error as the driver's pedal.
    """
    a = np.gradient(speed_mps, t_s)
    res = 0.5 * RHO_AIR_KGPM3 * truck.cda_m2 * speed_mps**2 + mass_kg * G_MPS2 * truck.crr + mass_kg * a
    rms_f = float(np.sqrt(np.mean(traction_n**2)))
    return float(np.sqrt(np.mean((traction_n - res) ** 2))) / max(rms_f, 1.0)


#: Around an identified gear change the automated gearbox interrupts the torque whatever the pedal asks
#: (the emulator's shift takes ≈ 0.5–1 s): the wheel force there is not the driver's command [s before, after].
SHIFT_WINDOW_S = (0.3, 1.0)


def _shift_windows(frame: pd.DataFrame, t: FloatArray) -> npt.NDArray[np.bool_]:
    """Samples within :data:`SHIFT_WINDOW_S` of an identified gear change (``gear_change`` events)."""
    if C.GEAR_CHANGE not in frame.columns:
        return np.zeros(t.shape, bool)
    ev = t[frame[C.GEAR_CHANGE].to_numpy(bool)]
    if ev.size == 0:
        return np.zeros(t.shape, bool)
    before, after = SHIFT_WINDOW_S
    i = np.searchsorted(ev, t - before, side="left")  # first event at or after t − before
    nxt = ev[np.minimum(i, ev.size - 1)]
    return (i < ev.size) & (nxt <= t + after)


def _bridge(f: FloatArray, gap: npt.NDArray[np.bool_]) -> FloatArray:
    """``f`` with the samples in ``gap`` replaced by linear interpolation between their neighbours."""
    if not gap.any() or gap.all():
        return f
    k = np.arange(f.size)
    out = f.copy()
    out[gap] = np.interp(k[gap], k[~gap], f[~gap])
    return out


def stretch_session(stretch: OnRoadStretch, model: OnRoadModel) -> Session:
    """A drive-cycle :class:`Session` of a stretch: the recorded speed as the (exactly previewed) target
    and the thesis-equivalent pedal ``clip(F / k, 0, φ_max)`` (no pedal force: output-error fit)."""
    travel = PedalParams().max_travel_rad
    phi = np.clip(stretch.traction_n / model.traction_n_per_rad, 0.0, travel)
    t, v = stretch.t_s, stretch.speed_mps
    pos = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    z = np.zeros_like(t)
    return Session(t, phi, z, z.copy(), v, pos, v.copy(), None, stretch.name)


@dataclass(frozen=True)
class OnRoadFit:
    """An on-road fit: the pooled fit over the driver's stretches, the model it was fitted on, per-stretch weights.

    Attributes
    ----------
    fit : the pooled :class:`~pipelines.drivermodel.fitting.FitResult` (q1s, Γ_DC mean, interval, verdict)
    model : the vehicle the weights belong to (the what-if drives the same model)
    stretches : the stretches' names and durations [s]
    per_stretch_q1s : q1s fitted on each stretch alone (their spread is the trip-to-trip uncertainty)
    excluded : stretches left out, with the reason
    """

    fit: FitResult
    model: OnRoadModel
    stretches: tuple[tuple[str, float], ...]
    per_stretch_q1s: tuple[float, ...]
    excluded: tuple[tuple[str, str], ...] = ()

    def as_dict(self) -> dict[str, Any]:
        d = self.fit.as_dict()
        q = np.log10(np.asarray(self.per_stretch_q1s, float))
        d["on_road"] = {
            "model": self.model.as_dict(),
            "stretches": [{"name": n, "duration_s": s} for n, s in self.stretches],
            "per_stretch_q1s": list(self.per_stretch_q1s),
            "q1s_geometric_sd_decades": float(np.std(q, ddof=1)) if q.size > 1 else None,
            "excluded": [{"name": n, "reason": r} for n, r in self.excluded],
        }
        return d


def fit_on_road_stretches(
    stretches: Sequence[OnRoadStretch],
    truck: TruckSpec,
    max_stretches: int = MAX_STRETCHES,
    dt_s: float = FIT_DT_S,
    per_stretch: bool = True,
) -> OnRoadFit:
    """Fit q1s (r1 = 1) to a driver's on-road stretches: Γ_DC (eq 3.46) pooled over the longest ``max_stretches``.

    Each stretch runs on the truck at its own mass (:func:`on_road_model`); the reported model is at
    the median mass. The verdict comes from :func:`~pipelines.drivermodel.fitting.assess_fit`.
    ``per_stretch`` also fits each stretch alone (the spread across stretches, for the what-if's
    weight uncertainty).

    Raises
    ------
    DriverModelError
        If there is no stretch to fit.
    """
    if not stretches:
        raise DriverModelError(
            f"trips: no stretch of at least {MIN_STRETCH_S:.0f} s in which the driver works the accelerator "
            "(cruise control, braking and standstill are not the driver model's task)"
        )
    excluded = tuple(
        (
            s.name,
            f"force balance off by {s.balance_ratio:.0%} of the traction "
            f"(gradient or mass estimate; > {MAX_BALANCE_RATIO:.0%})",
        )
        for s in stretches
        if not s.balance_ratio <= MAX_BALANCE_RATIO
    )
    usable = [s for s in stretches if s.balance_ratio <= MAX_BALANCE_RATIO]
    if not usable:
        raise DriverModelError(
            f"trips: all {len(stretches)} accelerator stretches have a force balance off by more than "
            f"{MAX_BALANCE_RATIO:.0%} of the traction (the gradient or mass estimate does not fit the engine's force)"
        )
    chosen = sorted(usable, key=lambda s: -s.duration_s)[:max_stretches]
    opts = ON_ROAD_OPTIONS
    probs = []
    for st in chosen:
        m = on_road_model(truck, st.mass_kg)
        m = with_drag_linearised(m, st.speed_mps)
        probs.append(fitting_problem(stretch_session(st, m), m.vehicle_pedal_model(), opts, dt_s=dt_s))
    pooled = PooledFittingProblem(tuple(probs))
    fit = assess_fit(fit_weights(pooled, ("q1s",)), pooled)
    each = tuple(float(fit_weights(p, ("q1s",)).weights.q1s) for p in probs) if per_stretch and len(probs) > 1 else ()
    model = on_road_model(truck, float(np.median([s.mass_kg for s in chosen])))
    return OnRoadFit(fit, model, tuple((s.name, s.duration_s) for s in chosen), each, excluded)


def on_road_options(fit: FitResult) -> SimulationOptions:
    """Simulation options matching an on-road fit (continuous driver, 4 s preview, braking to the target)."""
    return replace(ON_ROAD_OPTIONS, hold_s=fit.hold_s)
