"""Longitudinal model of the emulated truck and its driver, time-stepped at 100 Hz (thesis §2.2.4–2.2.6, §3.1).

Newton's law along the road (thesis eq. 3.4, with the force components of Fig 2-10)::

    m_eff · a = F_t − ½ρ C_dA (v + v_w)|v + v_w| − m g C_rr cos θ − m g sin θ − F_brake − F_retarder

with the traction force from the engine through gearbox and final drive (eqs. 3.2–3.3)::

    F_t = η · T_e · G_gear · G_FD / r_wheel                (T_e ≥ 0; for motoring T_e < 0 the loss reverses)

and the effective mass including rotating parts, ``m_eff = m + J_w/r² + η J_e (G_gear G_FD / r)²``
(engine inertia only while the clutch is closed). Engine torque follows the demand with the engine's
PT1 build-up lag; the demand is the pedal position scaled between drag and full-load torque (thesis
eq. 3.1: torque ∝ pedal), or the cruise controller's request. The automated 12-speed gearbox shifts
on engine-speed thresholds that rise with demand, so it "shifts up later under high demand" (thesis
Fig 2-28 discussion); a shift interrupts traction for ``shift_s``. Fuel is the engine map at the
operating point (overrun cut-off when motoring). A speed limiter (EU 92/6/EEC, 90 km/h) caps the
driver's target.

The driver (:mod:`pipelines.emulator.drivers`) previews speed limits, curvature and the next stop
(traffic light, give-way line, delivery, destination), updates the pedal intermittently with noise,
queues at red lights and give-way lines for the pre-drawn waits of the :class:`StopPlan`, and engages
cruise control according to the style.

The core is compiled with numba; the random numbers it consumes are pre-drawn from the caller's
``np.random.Generator`` so a seed fixes the whole trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Final

import numba
import numpy as np
import numpy.typing as npt

from pipelines.emulator.drivers import (
    D_ACCEL_MPS2,
    D_CRUISE_MIN_MPS,
    D_CRUISE_MOTORWAY,
    D_CRUISE_ROUNDABOUT,
    D_DECEL_MPS2,
    D_LAT_ACCEL_MPS2,
    D_PEDAL_MAX_PCT,
    D_PEDAL_NOISE_PCT,
    D_PEDAL_TAU_S,
    D_PREVIEW_S,
    D_RETARDER_USE,
    D_SPEED_FACTOR,
    D_SPEED_GAIN_1PS,
    D_SPEED_NOISE,
    D_UPDATE_S,
    DriverStyle,
)
from pipelines.emulator.engine import DIESEL_DENSITY_KGPL, EngineMap
from pipelines.truck import G_MPS2, RHO_AIR_KGPM3, TruckSpec

FloatArray = npt.NDArray[np.float64]

DT_S = 0.01  # physics step [s]
OUT_HZ = 20.0  # recorded rate [Hz] (thesis §2.2.1 grid)


class StopKind(IntEnum):
    """What makes the truck stop at a point of the route."""

    LIGHT = 0  # traffic light: stop while red, then start after the pre-drawn delay
    GIVE_WAY = 1  # roundabout entry / junction give-way line: wait the pre-drawn gap time (0 = no stop)
    DELIVERY = 2  # customer: engine drives the discharge compressor (PTO) while payload drops
    STOP = 3  # a plain stop (VECTO mission stop, depot gate)
    END = 4  # destination: the trip ends here


@dataclass(frozen=True)
class StopPlan:
    """The stops of one drive, with the random parts already drawn (queues, waits, payload drops).

    Attributes
    ----------
    s_m : stop-line position along the route [m], increasing
    kind : :class:`StopKind` per stop
    dwell_s : LIGHT: start delay after green [s]; GIVE_WAY: wait at the line [s] (0: only yield, no stop);
        DELIVERY/STOP: standing time [s]; END: ignored
    cycle_s, green_s, offset_s : traffic-light timing [s] (LIGHT only): green while ``(t + offset) mod cycle < green``
    queue_m : vehicles queued ahead of the truck: it stops this far before the line [m]
    mass_change_kg : DELIVERY: payload change over the dwell (negative for a drop) [kg]
    """

    s_m: FloatArray
    kind: npt.NDArray[np.int64]
    dwell_s: FloatArray
    cycle_s: FloatArray
    green_s: FloatArray
    offset_s: FloatArray
    queue_m: FloatArray
    mass_change_kg: FloatArray

    def __post_init__(self) -> None:
        n = self.s_m.shape[0]
        for name in ("kind", "dwell_s", "cycle_s", "green_s", "offset_s", "queue_m", "mass_change_kg"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"StopPlan.{name} must have shape ({n},), got {getattr(self, name).shape}")
        if n and np.any(np.diff(self.s_m) < 0):
            raise ValueError("StopPlan.s_m must be non-decreasing")


@dataclass(frozen=True)
class VehicleParams:
    """Everything the time-stepping core needs about the truck.

    Attributes
    ----------
    spec : Table 2-2 / Table 3-1 truck specification (its ``engine_inertia_kgm2`` and ``wheel_inertia_kgm2``
        give the rotating masses, so the emulator and the trip pipelines' force balance share one value)
    engine : the scaled VECTO engine map
    retarder_max_n : largest retarder force at the wheels [N]
    service_brake_max_mps2 : largest service-brake deceleration at full mass [m/s²]
    speed_limiter_mps : road speed limiter [m/s] (EU 92/6/EEC: 90 km/h); ``inf`` disables it
    shift_s : traction interruption per gear change [s]
    launch_gear : gear (1-based) used to pull away
    pto_torque_nm, pto_speed_radps : engine load and speed while discharging powder at a delivery
    """

    spec: TruckSpec
    engine: EngineMap
    retarder_max_n: float = 18000.0
    service_brake_max_mps2: float = 6.0
    speed_limiter_mps: float = 90.0 / 3.6
    shift_s: float = 0.5
    launch_gear: int = 2
    pto_torque_nm: float = 350.0
    pto_speed_radps: float = 105.0

    def __post_init__(self) -> None:
        if not 1 <= self.launch_gear <= len(self.spec.gear_ratios):
            raise ValueError(
                f"VehicleParams.launch_gear must be in 1..{len(self.spec.gear_ratios)}, got {self.launch_gear}"
            )
        if not self.speed_limiter_mps > 0:
            raise ValueError(f"VehicleParams.speed_limiter_mps must be > 0, got {self.speed_limiter_mps}")

    def as_array(self) -> FloatArray:
        s = self.spec
        return np.array(
            [
                s.wheel_inertia_kgm2 / s.wheel_radius_m**2,
                s.wheel_radius_m,
                s.drivetrain_efficiency,
                s.cda_m2,
                s.crr,
                s.final_drive,
                s.engine_inertia_kgm2,
                self.engine.idle_radps,
                s.max_engine_speed_radps,
                RHO_AIR_KGPM3,
                self.speed_limiter_mps,
                self.shift_s,
                float(self.launch_gear - 1),
                self.retarder_max_n,
                self.service_brake_max_mps2,
                self.pto_torque_nm,
                self.pto_speed_radps,
            ],
            dtype=np.float64,
        )


#: recorded columns of the core, in order (20 Hz)
CORE_COLUMNS: tuple[str, ...] = (
    "t_s",
    "s_m",
    "speed_mps",
    "accel_mps2",
    "gear",
    "pedal_pct",
    "engine_torque_nm",
    "engine_speed_radps",
    "cruise",
    "brake",
    "brake_force_n",
    "retarder_force_n",
    "traction_force_n",
    "fuel_rate_lph",
    "fuel_used_l",
    "mass_kg",
    "grade_rad",
    "curvature_1pm",
    "zone",
    "clutch_open",
    "target_speed_mps",
    "engine_force_n",
    "f_aero_n",
    "f_roll_n",
    "f_grade_n",
    "shifting",
    "held",
    "pto",
    "cruise_set_mps",
)
_NCOL = len(CORE_COLUMNS)
_NSTATE = 40

#: Slots of the vehicle parameter pack (:meth:`VehicleParams.as_array`), in the order it builds them.
P_ROT_MASS_KG: Final = 0
P_WHEEL_RADIUS_M: Final = 1
P_DRIVETRAIN_EFF: Final = 2
P_CDA_M2: Final = 3
P_CRR: Final = 4
P_FINAL_DRIVE: Final = 5
P_ENGINE_INERTIA_KGM2: Final = 6
P_IDLE_RADPS: Final = 7
P_MAX_ENGINE_RADPS: Final = 8
P_RHO_AIR_KGPM3: Final = 9
P_LIMITER_MPS: Final = 10
P_SHIFT_S: Final = 11
P_LAUNCH_IDX: Final = 12
P_RETARDER_MAX_N: Final = 13
P_SERVICE_BRAKE_MAX_MPS2: Final = 14
P_PTO_TORQUE_NM: Final = 15
P_PTO_SPEED_RADPS: Final = 16

#: State slots of the core's state vector ``S`` (:func:`_run_core`); numba folds these module constants, so the
#: names cost nothing in the kernel. Slots not listed are spare (the vector keeps its length for saved states).
ST_T_S: Final = 0  # simulation time [s]
ST_S_M: Final = 1  # distance along the route [m]
ST_SPEED_MPS: Final = 2  # speed [m/s]
ST_GEAR_IDX: Final = 3  # engaged gear, 0-based index into the ratios
ST_PEDAL_PCT: Final = 4  # accelerator pedal after the driver's lag [%]
ST_PEDAL_CMD_PCT: Final = 5  # pedal the driver commands [%]
ST_ENGINE_TORQUE_NM: Final = 6  # engine torque [N m] (PT1 response)
ST_ENGINE_SPEED_RADPS: Final = 7  # engine speed [rad/s]
ST_CRUISE_ON: Final = 8  # cruise control engaged (1.0) or off (0.0)
ST_CRUISE_SET_MPS: Final = 9  # cruise control set speed [m/s]
ST_CRUISE_INTEGRAL: Final = 10  # cruise control PI integrator [m]
ST_PERCEPTION_LEFT_S: Final = 11  # time to the driver's next perception update [s]
ST_SHIFT_LEFT_S: Final = 12  # time left in the gear change under way [s]
ST_SINCE_SHIFT_S: Final = 13  # time since the last gear change [s]
ST_NEXT_STOP: Final = 14  # index of the next stop (light, junction, customer, end)
ST_HELD_S: Final = 15  # time held at the stop [s]; < 0 when not held
ST_MASS_KG: Final = 16  # vehicle mass [kg] (falls during a payload drop)
ST_FUEL_USED_L: Final = 17  # fuel used [L]
ST_BRAKE_CMD_N: Final = 18  # service brake force the driver commands [N]
ST_TARGET_SPEED_MPS: Final = 19  # the driver's target speed [m/s]
ST_ACCEL_DESIRED_MPS2: Final = 20  # the driver's desired acceleration [m/s²]
ST_SHIFT_TARGET_IDX: Final = 22  # gear index the change under way ends in
ST_ROUTE_DONE: Final = 23  # 1.0 once the route's end stop is reached
ST_NORMAL_IDX: Final = 24  # next unused standard normal of the chunk
ST_UNIFORM_IDX: Final = 25  # next unused uniform of the chunk
ST_STEP: Final = 26  # integration step counter (recording every rec_every steps)
ST_RETARDER_CMD_N: Final = 27  # retarder force commanded [N]
ST_GREEN_S: Final = 31  # time the held-at light has been green [s]; < 0 when red
ST_DILEMMA_GO: Final = 32  # 1.0 when the driver chose to go through an amber/red light (dilemma zone)

#: Columns of the core's output rows (the index of each name in :data:`CORE_COLUMNS`).
OUT_T_S: Final = 0
OUT_S_M: Final = 1
OUT_SPEED_MPS: Final = 2
OUT_ACCEL_MPS2: Final = 3
OUT_GEAR: Final = 4
OUT_PEDAL_PCT: Final = 5
OUT_ENGINE_TORQUE_NM: Final = 6
OUT_ENGINE_SPEED_RADPS: Final = 7
OUT_CRUISE: Final = 8
OUT_BRAKE: Final = 9
OUT_BRAKE_FORCE_N: Final = 10
OUT_RETARDER_FORCE_N: Final = 11
OUT_TRACTION_FORCE_N: Final = 12
OUT_FUEL_RATE_LPH: Final = 13
OUT_FUEL_USED_L: Final = 14
OUT_MASS_KG: Final = 15
OUT_GRADE_RAD: Final = 16
OUT_CURVATURE_1PM: Final = 17
OUT_ZONE: Final = 18
OUT_CLUTCH_OPEN: Final = 19
OUT_TARGET_SPEED_MPS: Final = 20
OUT_ENGINE_FORCE_N: Final = 21
OUT_F_AERO_N: Final = 22
OUT_F_ROLL_N: Final = 23
OUT_F_GRADE_N: Final = 24
OUT_SHIFTING: Final = 25
OUT_HELD: Final = 26
OUT_PTO: Final = 27
OUT_CRUISE_SET_MPS: Final = 28


@numba.njit(cache=True)
def _interp_u(x: float, x0: float, dx: float, y: np.ndarray) -> float:
    f = (x - x0) / dx
    n = y.shape[0]
    if f <= 0.0:
        return y[0]
    if f >= n - 1:
        return y[n - 1]
    i = int(f)
    u = f - i
    return y[i] * (1.0 - u) + y[i + 1] * u


@numba.njit(cache=True)
def _fuel_gph(w: float, tq: float, w0: float, dw: float, t0: float, dtq: float, grid: np.ndarray) -> float:
    if tq < 0.0:
        return 0.0
    n, m = grid.shape
    fi = min(max((w - w0) / dw, 0.0), n - 1.000001)
    fj = min(max((tq - t0) / dtq, 0.0), m - 1.000001)
    i = int(fi)
    j = int(fj)
    u = fi - i
    v = fj - j
    return (
        (1 - u) * (1 - v) * grid[i, j]
        + u * (1 - v) * grid[i + 1, j]
        + (1 - u) * v * grid[i, j + 1]
        + u * v * grid[i + 1, j + 1]
    )


@numba.njit(cache=True)
def _light_green(t: float, cycle: float, green: float, offset: float) -> bool:
    return ((t + offset) % cycle) < green


@numba.njit(cache=True)
def _run_core(
    S,
    P,
    D,
    ratios,
    ew0,
    edw,
    efull,
    edrag,
    ept1,
    ft0,
    fdt,
    fgrid,
    limit,
    kappa,
    grade,
    zone,
    wind,
    st_s,
    st_kind,
    st_dwell,
    st_cycle,
    st_green,
    st_off,
    st_queue,
    st_dm,
    normals,
    uniforms,
    out,
    dt,
    rec_every,
):
    """Advance state ``S`` until the route ends, ``out`` is full or the random numbers run out.

    Returns the number of rows written to ``out``.
    """
    g = 9.81
    m_rot_w, r, eta, cda, crr = P[P_ROT_MASS_KG], P[P_WHEEL_RADIUS_M], P[P_DRIVETRAIN_EFF], P[P_CDA_M2], P[P_CRR]
    fd, je, idle, wmax = P[P_FINAL_DRIVE], P[P_ENGINE_INERTIA_KGM2], P[P_IDLE_RADPS], P[P_MAX_ENGINE_RADPS]
    rho, limiter, shift_s = P[P_RHO_AIR_KGPM3], P[P_LIMITER_MPS], P[P_SHIFT_S]
    launch = int(P[P_LAUNCH_IDX])
    ret_max = P[P_RETARDER_MAX_N]
    sb_max = P[P_SERVICE_BRAKE_MAX_MPS2]
    pto_tq = P[P_PTO_TORQUE_NM]
    pto_w = P[P_PTO_SPEED_RADPS]
    vf, alat, amax, bcomf = D[D_SPEED_FACTOR], D[D_LAT_ACCEL_MPS2], D[D_ACCEL_MPS2], D[D_DECEL_MPS2]
    kv, pmax, upd, pnoise = D[D_SPEED_GAIN_1PS], D[D_PEDAL_MAX_PCT], D[D_UPDATE_S], D[D_PEDAL_NOISE_PCT]
    prev_s, p_cc_mw, p_cc_rb = D[D_PREVIEW_S], D[D_CRUISE_MOTORWAY], D[D_CRUISE_ROUNDABOUT]
    cc_min, ptau, vnoise, ret_use = D[D_CRUISE_MIN_MPS], D[D_PEDAL_TAU_S], D[D_SPEED_NOISE], D[D_RETARDER_USE]
    ngear = ratios.shape[0]
    nst = st_s.shape[0]
    L = limit.shape[0] - 1
    n_out = out.shape[0]
    nn = normals.shape[0]
    nu = uniforms.shape[0]
    row = 0
    while row < n_out:
        if S[ST_ROUTE_DONE] > 0.5:
            break
        if int(S[ST_NORMAL_IDX]) > nn - 8 or int(S[ST_UNIFORM_IDX]) > nu - 8:
            break
        t = S[ST_T_S]
        s = S[ST_S_M]
        v = S[ST_SPEED_MPS]
        k = int(s)
        if k > L:
            k = L
        if k < 0:
            k = 0
        th = grade[k]
        kap = kappa[k]
        z = zone[k]
        m = S[ST_MASS_KG]
        gi = int(S[ST_GEAR_IDX])
        G = ratios[gi] * fd
        sth = np.sin(th)
        cth = np.cos(th)
        vw = wind[k]
        # ---------------------------------------------------------------- stops
        sp = int(S[ST_NEXT_STOP])
        held = S[ST_HELD_S] >= 0.0
        stop_active = False
        d_stop = 1e9
        kind = -1
        pto = False
        if sp < nst:
            kind = st_kind[sp]
            ss = st_s[sp] - st_queue[sp]
            d_stop = ss - s
            if held:
                S[ST_HELD_S] += dt
                release = False
                if kind == 0:
                    if _light_green(t, st_cycle[sp], st_green[sp], st_off[sp]):
                        if S[ST_GREEN_S] < 0:
                            S[ST_GREEN_S] = 0.0
                        S[ST_GREEN_S] += dt
                        release = S[ST_GREEN_S] >= st_dwell[sp]
                    else:
                        S[ST_GREEN_S] = -1.0
                elif kind == 4:
                    S[ST_ROUTE_DONE] = 1.0
                else:
                    release = S[ST_HELD_S] >= st_dwell[sp]
                    if kind == 2:
                        pto = True
                        if st_dwell[sp] > 0:
                            S[ST_MASS_KG] = m + st_dm[sp] * dt / st_dwell[sp]
                            m = S[ST_MASS_KG]
                if release:
                    S[ST_NEXT_STOP] = sp + 1.0
                    S[ST_HELD_S] = -1.0
                    S[ST_GREEN_S] = -1.0
                    S[ST_DILEMMA_GO] = 0.0
                    S[ST_PERCEPTION_LEFT_S] = 0.0
                    held = False
            else:
                if kind == 0:
                    green = _light_green(t, st_cycle[sp], st_green[sp], st_off[sp])
                    if green:
                        S[ST_DILEMMA_GO] = 0.0 if d_stop > 0 else S[ST_DILEMMA_GO]
                        stop_active = False
                    else:
                        # dilemma zone: too close to stop comfortably when it turns red -> go through
                        if S[ST_DILEMMA_GO] < 0.5 and d_stop > 0 and v * v / (2.0 * max(d_stop, 0.1)) > 3.0:
                            S[ST_DILEMMA_GO] = 1.0
                        stop_active = S[ST_DILEMMA_GO] < 0.5
                elif kind == 1:
                    stop_active = st_dwell[sp] > 0.0
                else:
                    stop_active = True
                if stop_active and d_stop < 2.0 and v < 0.3:
                    S[ST_HELD_S] = 0.0
                    S[ST_GREEN_S] = -1.0
                    held = True
                    v = 0.0
                    S[ST_SPEED_MPS] = 0.0
                elif d_stop < -1.0 or (not stop_active and d_stop < 0.0):
                    S[ST_NEXT_STOP] = sp + 1.0
                    S[ST_DILEMMA_GO] = 0.0
        # ---------------------------------------------------------------- driver perception (intermittent)
        S[ST_PERCEPTION_LEFT_S] -= dt
        if not held and S[ST_PERCEPTION_LEFT_S] <= 0.0:
            u0 = uniforms[int(S[ST_UNIFORM_IDX])]
            S[ST_UNIFORM_IDX] += 1
            S[ST_PERCEPTION_LEFT_S] = upd * (0.5 + u0)
            if stop_active and d_stop < 25.0:
                S[ST_PERCEPTION_LEFT_S] = min(S[ST_PERCEPTION_LEFT_S], 0.1)
            bb = bcomf
            n_prev = prev_s * v + v * v / (2.0 * bb) + 40.0
            kend = min(L, k + int(n_prev))
            step = 1 if n_prev < 200 else 2
            vlim = limit[k] * vf
            vc = np.sqrt(alat / max(abs(kap), 1e-6))
            venv = min(vlim, vc)
            j = k + step
            while j <= kend:
                vd = min(limit[j] * vf, np.sqrt(alat / max(abs(kappa[j]), 1e-6)))
                vcand = np.sqrt(vd * vd + 2.0 * bb * (j - s))
                if vcand < venv:
                    venv = vcand
                j += step
            a_stop = 0.0
            if stop_active and d_stop < n_prev:
                venv = min(venv, np.sqrt(2.0 * bb * max(d_stop - 1.0, 0.0)))
                a_stop = -v * v / (2.0 * max(d_stop - 0.5, 0.3))
            nz = normals[int(S[ST_NORMAL_IDX])]
            S[ST_NORMAL_IDX] += 1
            vt = max(venv * (1.0 + vnoise * nz), 0.0)
            if venv < 0.5:
                vt = venv
            vt = min(vt, limiter)
            venv = min(venv, limiter)
            S[ST_TARGET_SPEED_MPS] = vt
            ades = kv * (vt - v)
            if ades > amax:
                ades = amax
            if ades < -2.5 * bb:
                ades = -2.5 * bb
            if stop_active and a_stop < -0.6 * bb:
                ades = min(ades, a_stop)
            if stop_active and d_stop < 1.0:
                ades = min(ades, -1.0)
            S[ST_ACCEL_DESIRED_MPS2] = ades
            # cruise control decisions (per second probabilities scaled to the update interval)
            cruise_zone = z == 1 or z == 2 or z == 3
            rb_zone = z == 4
            if S[ST_CRUISE_ON] > 0.5:
                # off when slower is needed (brake tap) or when the driver wants to go much faster (takes over)
                stop_ahead = stop_active and d_stop < n_prev
                if (
                    venv < S[ST_CRUISE_SET_MPS] - 1.0
                    or venv > S[ST_CRUISE_SET_MPS] + 2.0
                    or stop_ahead
                    or not (cruise_zone or rb_zone)
                ):
                    S[ST_CRUISE_ON] = 0.0
                    S[ST_CRUISE_INTEGRAL] = 0.0
            else:
                p_eng = p_cc_mw if cruise_zone else (p_cc_rb if rb_zone else 0.0)
                if (
                    p_eng > 0.0
                    and v > cc_min
                    and abs(vt - v) < 0.6
                    and v > venv - 1.5
                    and not (stop_active and d_stop < n_prev)
                ):
                    u1 = uniforms[int(S[ST_UNIFORM_IDX])]
                    S[ST_UNIFORM_IDX] += 1
                    if u1 < p_eng * S[ST_PERCEPTION_LEFT_S]:
                        S[ST_CRUISE_ON] = 1.0
                        S[ST_CRUISE_SET_MPS] = np.floor(v * 3.6 + 0.5) / 3.6
                        S[ST_CRUISE_INTEGRAL] = 0.0
            # pedal / brake command from the driver's internal model
            if S[ST_CRUISE_ON] < 0.5:
                wq = max(G * v / r, idle)
                tf = _interp_u(wq, ew0, edw, efull)
                td = _interp_u(wq, ew0, edw, edrag)
                f_full = eta * tf * G / r
                f_drag = td * G / (eta * r)
                f_res = m * g * (sth + crr * cth) + 0.5 * rho * cda * (v + vw) * abs(v + vw)
                f_need = m * ades + f_res
                if f_need >= f_drag + 0.08 * m:
                    pc = 100.0 * (f_need - f_drag) / max(f_full - f_drag, 1.0)
                    nz2 = normals[int(S[ST_NORMAL_IDX])]
                    S[ST_NORMAL_IDX] += 1
                    pc += pnoise * nz2
                    if pc < 0.0:
                        pc = 0.0
                    if pc > pmax:
                        pc = pmax
                    S[ST_PEDAL_CMD_PCT] = pc
                    S[ST_BRAKE_CMD_N] = 0.0
                    S[ST_RETARDER_CMD_N] = 0.0
                else:
                    S[ST_PEDAL_CMD_PCT] = 0.0
                    fb = f_drag - f_res - m * ades
                    if fb < 0.0:
                        fb = 0.0
                    u2 = uniforms[int(S[ST_UNIFORM_IDX])]
                    S[ST_UNIFORM_IDX] += 1
                    if v > 8.0 and u2 < ret_use + 0.3 and fb > 0.0:
                        fr = min(fb, ret_max)
                        S[ST_RETARDER_CMD_N] = fr
                        S[ST_BRAKE_CMD_N] = fb - fr
                    else:
                        S[ST_RETARDER_CMD_N] = 0.0
                        S[ST_BRAKE_CMD_N] = fb
            else:
                S[ST_PEDAL_CMD_PCT] = 0.0
                S[ST_BRAKE_CMD_N] = 0.0
                S[ST_RETARDER_CMD_N] = 0.0
        if held:
            S[ST_PEDAL_CMD_PCT] = 0.0
            S[ST_BRAKE_CMD_N] = 0.0
            S[ST_RETARDER_CMD_N] = 0.0
            S[ST_CRUISE_ON] = 0.0
        # ---------------------------------------------------------------- pedal lag
        S[ST_PEDAL_PCT] += (S[ST_PEDAL_CMD_PCT] - S[ST_PEDAL_PCT]) * dt / ptau
        phi = S[ST_PEDAL_PCT]
        # ---------------------------------------------------------------- gearbox and engine speed
        w_wheel = G * v / r
        shifting = S[ST_SHIFT_LEFT_S] > 0.0
        clutch_open = False
        if held or (v < 0.3 and phi < 1.0 and S[ST_CRUISE_ON] < 0.5):
            # standing: clutch open, launch gear preselected
            S[ST_GEAR_IDX] = float(launch)
            gi = launch
            G = ratios[gi] * fd
            w_wheel = G * v / r
            clutch_open = True
            S[ST_SHIFT_LEFT_S] = 0.0
            shifting = False
        if shifting:
            S[ST_SHIFT_LEFT_S] -= dt
            tgt = int(S[ST_SHIFT_TARGET_IDX])
            w_new = ratios[tgt] * fd * v / r
            frac = 1.0 - S[ST_SHIFT_LEFT_S] / shift_s
            we = S[ST_ENGINE_SPEED_RADPS] + (w_new - S[ST_ENGINE_SPEED_RADPS]) * min(max(frac, 0.0), 1.0) * 0.5
            if S[ST_SHIFT_LEFT_S] <= 0.0:
                S[ST_GEAR_IDX] = float(tgt)
                gi = tgt
                G = ratios[gi] * fd
                S[ST_SINCE_SHIFT_S] = 0.0
                we = G * v / r
            clutch_open = True
        elif pto:
            we = pto_w
        elif w_wheel < idle * 1.02:
            clutch_open = True
            we = max(w_wheel, 75.0 + 45.0 * phi / 100.0) if phi > 1.0 or S[ST_CRUISE_ON] > 0.5 else idle
        else:
            we = w_wheel
        if we > wmax:
            we = wmax
        if we < idle * 0.95 and not shifting:
            we = idle * 0.95
        S[ST_ENGINE_SPEED_RADPS] = we
        S[ST_SINCE_SHIFT_S] += dt
        tf = _interp_u(we, ew0, edw, efull)
        td = _interp_u(we, ew0, edw, edrag)
        f_res_true = m * g * (sth + crr * cth) + 0.5 * rho * cda * (v + vw) * abs(v + vw)
        # ---------------------------------------------------------------- torque demand
        if pto:
            tdem = pto_tq
        elif S[ST_CRUISE_ON] > 0.5:
            e = S[ST_CRUISE_SET_MPS] - v
            f_cc = m * (1.5 * e + 0.3 * S[ST_CRUISE_INTEGRAL]) + f_res_true
            tdem = f_cc * r / (G * eta)
            # PI with conditional integration (no wind-up while the torque saturates)
            if (td < tdem < tf) or (tdem >= tf and e < 0) or (tdem <= td and e > 0):
                S[ST_CRUISE_INTEGRAL] += e * dt
            if S[ST_CRUISE_INTEGRAL] > 3.0:
                S[ST_CRUISE_INTEGRAL] = 3.0
            if S[ST_CRUISE_INTEGRAL] < -3.0:
                S[ST_CRUISE_INTEGRAL] = -3.0
            if tdem < td:
                # downhill speed control with the retarder above the set speed
                f_drag_w = td * G / (eta * r)
                if v > S[ST_CRUISE_SET_MPS] + 0.15:
                    S[ST_RETARDER_CMD_N] = min(max(f_drag_w - f_cc, 0.0), ret_max)
                else:
                    S[ST_RETARDER_CMD_N] = 0.0
                tdem = td
            else:
                S[ST_RETARDER_CMD_N] = 0.0
            if tdem > tf:
                tdem = tf
        elif held or (clutch_open and phi < 1.0):
            tdem = 0.0
        else:
            tdem = td + phi / 100.0 * (tf - td)
        # road speed limiter: torque cut above the limit
        if not pto and v > limiter - 0.2:
            t_lim = (f_res_true - m * 2.0 * (v - limiter + 0.2)) * r / (G * eta)
            if tdem > t_lim:
                tdem = max(t_lim, td)
        # engine torque response: PT1 build-up, fast reduction
        te = S[ST_ENGINE_TORQUE_NM]
        if tdem > te:
            tau = _interp_u(we, ew0, edw, ept1)
            te += (tdem - te) * min(dt / max(tau, 0.02), 1.0)
        else:
            te += (tdem - te) * min(dt / 0.05, 1.0)
        if te > tf:
            te = tf
        if te < td:
            te = td
        S[ST_ENGINE_TORQUE_NM] = te
        # ---------------------------------------------------------------- automated gear selection
        slipping = clutch_open and not shifting and not held and not pto and w_wheel < idle * 1.02
        if slipping and gi > launch:
            # lugging below idle in a high gear (e.g. slowed on a steep climb): drop to the gear that fits
            tgt = launch
            for gg in range(gi - 1, launch - 1, -1):
                if ratios[gg] * fd * v / r >= idle * 1.1:
                    tgt = gg
                    break
            S[ST_SHIFT_TARGET_IDX] = float(tgt)
            S[ST_SHIFT_LEFT_S] = shift_s
            shifting = True
        elif not shifting and not clutch_open and S[ST_SINCE_SHIFT_S] > 1.5 and not held:
            dem = 0.0 if tf <= 0 else max(min(tdem / tf, 1.0), 0.0)
            w_up = 125.0 + 55.0 * dem
            w_dn = 85.0 + 40.0 * dem
            tgt = gi
            if gi < ngear - 1 and we > w_up and w_wheel * ratios[gi + 1] / ratios[gi] > w_dn + 6.0:
                tgt = gi + 1
                if gi < ngear - 2 and dem < 0.4 and w_wheel * ratios[gi + 2] / ratios[gi] > w_dn + 12.0:
                    tgt = gi + 2
            elif gi > launch and w_wheel < w_dn and w_wheel * ratios[gi - 1] / ratios[gi] < wmax - 8.0:
                tgt = gi - 1
                # skip-downshift when far below the threshold (slowing fast)
                while (
                    tgt > launch
                    and w_wheel * ratios[tgt] / ratios[gi] < w_dn
                    and w_wheel * ratios[tgt - 1] / ratios[gi] < wmax - 20.0
                ):
                    tgt -= 1
            elif gi > 0 and gi <= launch and w_wheel < idle * 1.05 and tdem > 0.9 * tf:
                tgt = gi - 1
            if tgt != gi:
                S[ST_SHIFT_TARGET_IDX] = float(tgt)
                S[ST_SHIFT_LEFT_S] = shift_s
                shifting = True
        # ---------------------------------------------------------------- forces and motion
        if shifting or (held and not pto) or (clutch_open and phi < 1.0 and S[ST_CRUISE_ON] < 0.5) or pto:
            f_t = 0.0
            m_eff = m + m_rot_w
        elif clutch_open:
            f_t = eta * te * G / r if te > 0 else 0.0
            m_eff = m + m_rot_w
        else:
            f_t = eta * te * G / r if te >= 0 else te * G / (eta * r)
            m_eff = m + m_rot_w + eta * je * (G / r) ** 2
        f_sb = S[ST_BRAKE_CMD_N]
        f_ret = S[ST_RETARDER_CMD_N] if v > 2.0 else 0.0
        brake_on = f_sb > 1.0 or held or (v < 0.3 and phi < 1.0)
        f_aero = 0.5 * rho * cda * (v + vw) * abs(v + vw)
        f_roll = m * g * crr * cth
        f_grade = m * g * sth
        if f_sb > sb_max * m:
            f_sb = sb_max * m
        a = (f_t - f_aero - f_roll - f_grade - f_sb - f_ret) / m_eff
        if v <= 0.0 and (held or a <= 0.0 or (brake_on and f_t <= 0.0)):
            a = 0.0
        v_new = v + a * dt
        if v_new < 0.0:
            v_new = 0.0
            a = -v / dt
        s_new = s + v_new * dt
        if s_new > L:
            s_new = float(L)
        # traction force delivered at the road, net of driveline inertia (what a force balance estimates)
        f_contact = f_t - (m_eff - m) * a
        # ---------------------------------------------------------------- fuel
        if pto:
            fg = _fuel_gph(we, pto_tq, ew0, edw, ft0, fdt, fgrid)
        elif te < 0.0 or (tdem <= td + 1.0 and we > idle * 1.1 and not clutch_open):
            fg = 0.0
        else:
            fg = _fuel_gph(we, max(te, 0.0), ew0, edw, ft0, fdt, fgrid)
        flph = fg / (1000.0 * DIESEL_DENSITY_KGPL)
        S[ST_FUEL_USED_L] += flph * dt / 3600.0
        # ---------------------------------------------------------------- record
        if int(S[ST_STEP]) % rec_every == 0:
            out[row, OUT_T_S] = t
            out[row, OUT_S_M] = s
            out[row, OUT_SPEED_MPS] = v
            out[row, OUT_ACCEL_MPS2] = a
            out[row, OUT_GEAR] = gi + 1.0
            out[row, OUT_PEDAL_PCT] = phi
            out[row, OUT_ENGINE_TORQUE_NM] = te
            out[row, OUT_ENGINE_SPEED_RADPS] = we
            out[row, OUT_CRUISE] = S[ST_CRUISE_ON]
            out[row, OUT_BRAKE] = 1.0 if brake_on else 0.0
            out[row, OUT_BRAKE_FORCE_N] = f_sb
            out[row, OUT_RETARDER_FORCE_N] = f_ret
            out[row, OUT_TRACTION_FORCE_N] = f_contact
            out[row, OUT_FUEL_RATE_LPH] = flph
            out[row, OUT_FUEL_USED_L] = S[ST_FUEL_USED_L]
            out[row, OUT_MASS_KG] = m
            out[row, OUT_GRADE_RAD] = th
            out[row, OUT_CURVATURE_1PM] = kap
            out[row, OUT_ZONE] = z
            out[row, OUT_CLUTCH_OPEN] = 1.0 if clutch_open else 0.0
            out[row, OUT_TARGET_SPEED_MPS] = S[ST_TARGET_SPEED_MPS]
            out[row, OUT_ENGINE_FORCE_N] = f_t
            out[row, OUT_F_AERO_N] = f_aero
            out[row, OUT_F_ROLL_N] = f_roll
            out[row, OUT_F_GRADE_N] = f_grade
            out[row, OUT_SHIFTING] = 1.0 if shifting else 0.0
            out[row, OUT_HELD] = 1.0 if held else 0.0
            out[row, OUT_PTO] = 1.0 if pto else 0.0
            out[row, OUT_CRUISE_SET_MPS] = S[ST_CRUISE_SET_MPS] if S[ST_CRUISE_ON] > 0.5 else 0.0
            row += 1
        S[ST_STEP] += 1
        S[ST_T_S] = t + dt
        S[ST_S_M] = s_new
        S[ST_SPEED_MPS] = v_new
    return row


@dataclass(frozen=True)
class DriveResult:
    """The recorded truth of one drive at :data:`OUT_HZ` (columns :data:`CORE_COLUMNS`, SI units)."""

    data: FloatArray  # shape (n, len(CORE_COLUMNS))
    completed: bool

    def column(self, name: str) -> FloatArray:
        return self.data[:, CORE_COLUMNS.index(name)]


def simulate_drive(
    params: VehicleParams,
    style: DriverStyle,
    *,
    speed_limit_mps: FloatArray,
    curvature_1pm: FloatArray,
    grade_rad: FloatArray,
    zone: npt.NDArray[np.int64],
    stops: StopPlan,
    mass_kg: float,
    rng: np.random.Generator,
    t0_s: float = 0.0,
    wind_mps: FloatArray | None = None,
    v0_mps: float = 0.0,
    max_duration_s: float = 48 * 3600.0,
    ds_m: float = 1.0,
) -> DriveResult:
    """Drive a route (arrays sampled every ``ds_m`` metre along it) from a standstill to its END stop.

    Parameters
    ----------
    params : truck and engine
    style : driving style
    speed_limit_mps, curvature_1pm, grade_rad, zone : route profiles per metre [m/s], [1/m], [rad], zone codes
    stops : the drive's stops (must end with a :attr:`StopKind.END` stop for the drive to complete)
    mass_kg : gross mass at departure [kg]
    rng : random generator for the driver's noise and decisions
    t0_s : start time [s] (epoch seconds; traffic-light phases use it)
    wind_mps : head-wind component per metre [m/s] (positive against the truck), default none
    v0_mps : initial speed [m/s] (0 for a normal departure)
    max_duration_s : safety cap on simulated time [s]
    ds_m : route sampling step [m]; the core assumes 1 m

    Returns
    -------
    DriveResult
        rows at 20 Hz; ``completed`` is False if the cap was hit before the END stop.
    """
    if ds_m != 1.0:
        raise ValueError(f"ds_m must be 1.0 m (the core indexes the route per metre), got {ds_m!r}")
    n = speed_limit_mps.shape[0]
    for name, arr in (("curvature_1pm", curvature_1pm), ("grade_rad", grade_rad), ("zone", zone)):
        if arr.shape != (n,):
            raise ValueError(f"{name} must have the shape of speed_limit_mps ({n},), got {arr.shape}")
    if not mass_kg > 0:
        raise ValueError(f"mass_kg must be > 0, got {mass_kg!r}")
    if np.any(speed_limit_mps <= 0):
        raise ValueError("speed_limit_mps must be > 0 everywhere")
    wind = np.zeros(n) if wind_mps is None else np.asarray(wind_mps, dtype=np.float64)
    eng = params.engine
    S = np.zeros(_NSTATE)
    S[ST_T_S] = t0_s
    S[ST_SPEED_MPS] = v0_mps
    S[ST_GEAR_IDX] = float(params.launch_gear - 1)
    S[ST_ENGINE_SPEED_RADPS] = eng.idle_radps
    S[ST_SINCE_SHIFT_S] = 10.0
    S[ST_NEXT_STOP] = 0.0
    S[ST_HELD_S] = -1.0
    S[ST_MASS_KG] = mass_kg
    S[ST_GREEN_S] = -1.0
    if v0_mps > 0:  # start rolling in a gear that suits the speed
        ratios = np.asarray(params.spec.speed_ratios())
        ok = np.flatnonzero(ratios * v0_mps < 150.0)
        S[ST_GEAR_IDX] = float(ok[0]) if ok.size else float(len(ratios) - 1)
        S[ST_TARGET_SPEED_MPS] = v0_mps
    P = params.as_array()
    D = style.as_array()
    ratios = np.asarray(params.spec.gear_ratios, dtype=np.float64)
    rec_every = round(1.0 / (DT_S * OUT_HZ))
    chunk_rows = 72000  # one hour at 20 Hz
    chunks: list[FloatArray] = []
    total_rows = 0
    max_rows = int(max_duration_s * OUT_HZ)
    kind = stops.kind.astype(np.int64)
    zone_i = zone.astype(np.int64)
    while True:
        out = np.empty((chunk_rows, _NCOL))
        normals = rng.standard_normal(chunk_rows * 4)
        uniforms = rng.random(chunk_rows * 4)
        S[ST_NORMAL_IDX] = 0.0
        S[ST_UNIFORM_IDX] = 0.0
        nrow = _run_core(
            S,
            P,
            D,
            ratios,
            eng.speed_radps[0],
            eng.speed_radps[1] - eng.speed_radps[0],
            eng.full_torque_nm,
            eng.drag_torque_nm,
            eng.pt1_s,
            eng.torque_nm[0],
            eng.torque_nm[1] - eng.torque_nm[0],
            eng.fuel_gph,
            speed_limit_mps,
            curvature_1pm,
            grade_rad,
            zone_i,
            wind,
            stops.s_m,
            kind,
            stops.dwell_s,
            stops.cycle_s,
            stops.green_s,
            stops.offset_s,
            stops.queue_m,
            stops.mass_change_kg,
            normals,
            uniforms,
            out,
            DT_S,
            rec_every,
        )
        chunks.append(out[:nrow])
        total_rows += nrow
        if S[ST_ROUTE_DONE] > 0.5 or total_rows >= max_rows:
            break
    data = np.concatenate(chunks) if len(chunks) > 1 else chunks[0]
    return DriveResult(data, bool(S[ST_ROUTE_DONE] > 0.5))


def fuel_density_kgpl() -> float:
    """Diesel density used for L ↔ kg [kg/L]."""
    return DIESEL_DENSITY_KGPL


__all__ = [
    "CORE_COLUMNS",
    "DT_S",
    "G_MPS2",
    "OUT_HZ",
    "DriveResult",
    "StopKind",
    "StopPlan",
    "VehicleParams",
    "simulate_drive",
]
