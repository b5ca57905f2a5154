"""The emulated SRF logger: every Table 2-1 signal at its native rate with realistic imperfections (thesis §2.1.1).

From the 20 Hz truth of a drive (:class:`pipelines.emulator.vehicle.DriveResult`) and its route, the
logger produces a :class:`pipelines.tripdata.RawTrip` in wire units at each signal's
``pipelines.signals`` rate:

* FMS signals with J1939-like resolution: engine speed 0.125 rpm, wheel speed 1/256 km/h, pedal integer
  %, fuel totals 0.001 L (``fuel_used_hr``) and 0.5 L (``fuel_used_lowres``), fuel rate 0.05 L/h, high-
  resolution distance 5 m; lifetime counters (odometer, fuel) continue from the truck's previous trip.
* The air-suspension weights (``axle*_weight``, ``gross_weight``): load transfer under acceleration and
  a slow suspension oscillation plus noise, so the gross weight varies by tonnes over seconds (§2.2.5).
* Phone GPS at 1 Hz: metre-level correlated position error, poor altitude (biased, wandering by
  ~10 m, §2.2.3), bearing and speed noise. Phone accelerometer at 100 Hz, calibrated to vehicle axes:
  longitudinal specific force ``a + g sin θ``, lateral ``v² κ`` (left positive — the path curvature of
  §2.3.2), vertical ``g cos θ``, each with vibration noise and a small residual misalignment.
* The PTO governor state of CCVS1 (``pto_state``): 5 (set) while the delivery's discharge compressor runs
  on the PTO, 0 (off) otherwise.
* Ignition on at the start and off at the end; occasional logger outages (gaps) in which no signal
  (ignition events excepted) is recorded.

:func:`transmit` models the phone's link: packets buffered while offline are resent, arriving late,
out of order and sometimes twice (same ``seq``, same content).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.signal import lfilter

from pipelines.emulator.engine import EngineMap
from pipelines.emulator.roads import Route, to_wgs84
from pipelines.emulator.vehicle import CORE_COLUMNS, DriveResult
from pipelines.signals import SIGNALS
from pipelines.tripdata import RawTrip, SignalSeries

FloatArray = npt.NDArray[np.float64]
G = 9.81


@dataclass(frozen=True)
class LoggerConfig:
    """Noise and reliability parameters of the logger (defaults chosen to resemble the SRF logger).

    Attributes
    ----------
    gps_sigma_m : 1-σ of the correlated GPS horizontal error per axis [m]
    gps_tau_s : correlation time of the GPS error [s]
    gps_alt_sigma_m : 1-σ of the wandering GPS altitude error [m]
    gps_alt_bias_m : 1-σ of the per-trip GPS altitude bias [m]
    accel_sigma_mps2 : phone accelerometer white noise (vibration) [m/s²]
    misalign_rad : 1-σ residual misalignment of the phone after calibration [rad]
    weight_sigma_kg : white noise of the air-suspension gross weight [kg]
    weight_wobble_kg : amplitude of the slow suspension oscillation in the gross weight [kg]
    gap_rate_per_h : mean number of logger outages per hour of driving [1/h]
    gap_mean_s : mean outage length [s]
    timestamp_jitter_s : uniform jitter on sample timestamps (kept below half a sample period) [s]
    p_day_lost : probability that the logger records nothing for a whole truck-day (thesis §2.1.2: most of
        Driver 2's days were lost to logger reliability) [-]
    """

    gps_sigma_m: float = 2.5
    gps_tau_s: float = 30.0
    gps_alt_sigma_m: float = 6.0
    gps_alt_bias_m: float = 8.0
    accel_sigma_mps2: float = 0.35
    misalign_rad: float = 0.01
    weight_sigma_kg: float = 600.0
    weight_wobble_kg: float = 1500.0
    gap_rate_per_h: float = 0.4
    gap_mean_s: float = 40.0
    timestamp_jitter_s: float = 0.002
    p_day_lost: float = 0.0

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"LoggerConfig.{name} must be a finite number >= 0, got {value!r}")
        if self.p_day_lost > 1:
            raise ValueError(f"LoggerConfig.p_day_lost must be in [0, 1], got {self.p_day_lost!r}")


@dataclass(frozen=True)
class TruckCounters:
    """Lifetime counters of a truck at the start of a trip (FMS totals continue across trips)."""

    odometer_m: float
    fuel_total_l: float
    def_level_pct: float
    ambient_c: float


def _quant(x: FloatArray, step: float) -> FloatArray:
    return np.round(x / step) * step


def _gauss_markov(rng: np.random.Generator, n: int, dt: float, tau: float, sigma: float) -> FloatArray:
    """First-order Gauss–Markov process (stationary, std ``sigma``) sampled every ``dt`` [s]."""
    if n == 0:
        return np.zeros(0)
    phi = np.exp(-dt / tau)
    e = rng.normal(0.0, sigma * np.sqrt(1 - phi**2), n)
    e[0] = rng.normal(0.0, sigma)
    return lfilter([1.0], [1.0, -phi], e)


def draw_gaps(duration_s: float, cfg: LoggerConfig, rng: np.random.Generator) -> list[tuple[float, float]]:
    """Logger outages ``[(t0, t1), …]`` [s from trip start], Poisson in time with exponential lengths."""
    n = int(rng.poisson(cfg.gap_rate_per_h * duration_s / 3600.0))
    starts = np.sort(rng.uniform(30.0, max(duration_s - 30.0, 31.0), n))
    lengths = rng.exponential(cfg.gap_mean_s, n) + 2.0
    return [
        (float(a), float(min(a + b, duration_s - 5.0)))
        for a, b in zip(starts, lengths, strict=True)
        if a + 2.0 < duration_s - 5.0
    ]


def log_trip(
    drive: DriveResult,
    route: Route,
    engine: EngineMap,
    *,
    t_epoch0_s: float,
    counters: TruckCounters,
    rng: np.random.Generator,
    cfg: LoggerConfig | None = None,
    retarder_max_n: float = 18000.0,
    gaps: list[tuple[float, float]] | None = None,
    meta: dict[str, object] | None = None,
) -> RawTrip:
    """Sample every Table 2-1 signal of one drive as the SRF logger would.

    Parameters
    ----------
    drive : the 20 Hz truth of the drive (its ``t_s`` is seconds from the trip start)
    route : the route driven (positions, elevation, bearing)
    engine : engine map (full-load torque for the percent load/torque signals)
    t_epoch0_s : epoch time of the trip start [s]
    counters : lifetime counters at the start
    rng : random generator for all sensor noise
    cfg : logger parameters
    retarder_max_n : retarder force giving −100 % retarder torque [N]
    gaps : outages ``[(t0, t1)]`` [s from start]; drawn with :func:`draw_gaps` if ``None``
    meta : ``RawTrip.meta``
    """
    cfg = cfg or LoggerConfig()
    c = {name: drive.data[:, i] for i, name in enumerate(CORE_COLUMNS)}
    tt = c["t_s"] - c["t_s"][0]
    T = float(tt[-1])
    if gaps is None:
        gaps = draw_gaps(T, cfg, rng)

    def grid(rate: float) -> FloatArray:
        n = int(np.floor(T * rate)) + 1
        t = np.arange(n) / rate
        jit = min(cfg.timestamp_jitter_s, 0.2 / rate)
        return np.clip(t + rng.uniform(-jit, jit, n), 0.0, T)

    def lin(t: FloatArray, col: str) -> FloatArray:
        return np.interp(t, tt, c[col])

    def prev(t: FloatArray, col: str) -> FloatArray:
        idx = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, tt.shape[0] - 1)
        return c[col][idx]

    out: dict[str, tuple[FloatArray, FloatArray]] = {}
    rate = {n: SIGNALS[n].rate_hz for n in SIGNALS}
    # --- engine and driveline (FMS)
    t = grid(rate["engine_speed"])
    rpm = lin(t, "engine_speed_radps") * 60 / (2 * np.pi) + rng.normal(0, 3.0, t.shape)
    out["engine_speed"] = (t, _quant(np.maximum(rpm, 0.0), 0.125))
    t = grid(rate["wheel_speed"])
    tyre = 1.0 + float(rng.normal(0.0, 0.01))  # tyre wear / pressure: wheel speed scale error
    kmh = lin(t, "speed_mps") * 3.6 * tyre + rng.normal(0, 0.08, t.shape)
    out["wheel_speed"] = (t, _quant(np.where(lin(t, "speed_mps") < 0.05, 0.0, np.maximum(kmh, 0.0)), 1 / 256))
    t = grid(rate["accel_pedal"])
    out["accel_pedal"] = (t, np.clip(np.round(lin(t, "pedal_pct") + rng.normal(0, 0.3, t.shape)), 0, 100))
    for sig, col in (("clutch_switch", "clutch_open"), ("brake_switch", "brake"), ("cruise_active", "cruise")):
        t = grid(rate[sig])
        out[sig] = (t, prev(t, col).round())
    # FMS CCVS1 PTO governor state (SPN 976): 5 "set" while the discharge compressor runs, else 0 "off"; on an
    # exact 10 Hz grid, drawing nothing from ``rng`` (every other signal's noise stays as it was before the PTO
    # signal existed)
    t = np.arange(int(np.floor(T * rate["pto_state"])) + 1) / rate["pto_state"]
    out["pto_state"] = (t, np.where(prev(t, "pto") > 0.5, 5.0, 0.0))
    t = grid(rate["engine_torque"])
    te = lin(t, "engine_torque_nm")
    out["engine_torque"] = (t, np.clip(np.round(100 * te / engine.full_torque_nm.max()), -125, 125))
    t2 = grid(rate["engine_load"])
    te2 = lin(t2, "engine_torque_nm")
    full = engine.full_torque(lin(t2, "engine_speed_radps"))
    out["engine_load"] = (t2, np.clip(np.round(100 * np.maximum(te2, 0) / np.maximum(full, 1.0)), 0, 100))
    t = grid(rate["retarder_torque"])
    out["retarder_torque"] = (t, np.clip(np.round(-100 * lin(t, "retarder_force_n") / retarder_max_n), -125, 0))
    # --- fuel
    t = grid(rate["fuel_rate"])
    flph = lin(t, "fuel_rate_lph")
    out["fuel_rate"] = (t, _quant(flph, 0.05))
    v_kmh = lin(t, "speed_mps") * 3.6
    econ = np.where(flph > 0.05, v_kmh / np.maximum(flph, 0.05), 125.5)
    out["fuel_economy"] = (t, _quant(np.clip(econ, 0, 125.5), 1 / 512))
    t = grid(rate["fuel_used_hr"])
    total = counters.fuel_total_l + lin(t, "fuel_used_l")
    out["fuel_used_hr"] = (t, np.floor(total / 0.001 + 1e-9) * 0.001)
    t = grid(rate["fuel_used_lowres"])
    out["fuel_used_lowres"] = (t, np.floor((counters.fuel_total_l + lin(t, "fuel_used_l")) / 0.5) * 0.5)
    t = grid(rate["def_level"])
    def_pct = counters.def_level_pct - 100.0 * 0.05 * lin(t, "fuel_used_l") / 60.0  # DEF ≈ 5 % of fuel, 60 L tank
    out["def_level"] = (t, _quant(np.clip(def_pct, 0, 100), 0.4))
    t = grid(rate["distance_hr"])
    out["distance_hr"] = (t, np.floor((counters.odometer_m + lin(t, "s_m") * tyre) / 5.0) * 5.0)
    # --- temperatures and air
    t = grid(rate["coolant_temp"])
    cool = counters.ambient_c + (88.0 - counters.ambient_c) * (1 - np.exp(-t / 500.0)) + rng.normal(0, 0.3, t.shape)
    out["coolant_temp"] = (t, np.round(cool))
    t = grid(rate["ambient_temp"])
    amb = counters.ambient_c + 0.5 * np.sin(2 * np.pi * t / 3600.0) + rng.normal(0, 0.1, t.shape)
    out["ambient_temp"] = (t, _quant(amb, 0.03125))
    t = grid(rate["brake_air_pressure1"])
    use = prev(t, "brake")
    # reservoir: each second of braking uses air, the compressor recharges towards 1000 kPa
    drop = lfilter([1.0], [1.0, -0.97], use * 12.0)
    for k, sig in enumerate(("brake_air_pressure1", "brake_air_pressure2")):
        p = 1000.0 - 25.0 * k - drop + rng.normal(0, 2.0, t.shape)
        out[sig] = (t, _quant(np.clip(p, 600, 1050), 8.0))
    # --- air-suspension weights
    t = grid(rate["gross_weight"])
    m = lin(t, "mass_kg")
    a = lin(t, "accel_mps2")
    payload = np.maximum(m - 15000.0, 0.0)
    transfer = m * a * 1.2 / 8.0  # load transfer towards the rear under acceleration [kg-equivalent]
    ax1 = 6900.0 + 0.08 * payload - 0.3 * transfer
    ax2 = 5600.0 + 0.37 * payload + 0.1 * transfer
    ax3 = m - 6900.0 - 5600.0 - 0.45 * payload + 0.2 * transfer
    wob = _gauss_markov(rng, t.shape[0], 1.0, 8.0, cfg.weight_wobble_kg)
    for sig, ax, share in (("axle1_weight", ax1, 0.2), ("axle2_weight", ax2, 0.35), ("axle3_weight", ax3, 0.45)):
        out[sig] = (
            t,
            _quant(np.clip(ax + share * wob + rng.normal(0, 0.3 * cfg.weight_sigma_kg, t.shape), 0, 32767), 0.5),
        )
    gross = m + wob + rng.normal(0, cfg.weight_sigma_kg, t.shape)
    out["gross_weight"] = (t, _quant(np.clip(gross, 0, 655350), 10.0))
    # --- phone GPS (1 Hz)
    t = grid(rate["latitude"])
    s_t = lin(t, "s_m")
    x = np.interp(s_t, route.s_m, route.x_m) + _gauss_markov(rng, t.shape[0], 1.0, cfg.gps_tau_s, cfg.gps_sigma_m)
    y = np.interp(s_t, route.s_m, route.y_m) + _gauss_markov(rng, t.shape[0], 1.0, cfg.gps_tau_s, cfg.gps_sigma_m)
    x = x + rng.normal(0, 0.5, t.shape)
    y = y + rng.normal(0, 0.5, t.shape)
    lat, lon = to_wgs84(x, y, route.origin_lat_deg, route.origin_lon_deg)
    out["latitude"] = (t, np.round(lat, 7).astype(np.float64))
    out["longitude"] = (t, np.round(lon, 7).astype(np.float64))
    alt = (
        np.interp(s_t, route.s_m, route.road_elevation_m)
        + float(rng.normal(0, cfg.gps_alt_bias_m))
        + _gauss_markov(rng, t.shape[0], 1.0, 60.0, cfg.gps_alt_sigma_m)
    )
    out["altitude"] = (t, np.round(alt, 1))
    v_gps = lin(t, "speed_mps")
    brg = np.interp(s_t, route.s_m, np.unwrap(np.radians(route.bearing_deg)))
    brg_deg = np.mod(np.degrees(brg) + rng.normal(0, 1.5, t.shape), 360.0)
    moving = v_gps > 1.0
    last = np.maximum.accumulate(np.where(moving, np.arange(t.shape[0]), 0))
    brg_deg = np.where(moving, brg_deg, brg_deg[last])
    out["bearing"] = (t, np.round(brg_deg, 1).astype(np.float64))
    out["gps_speed"] = (t, np.round(np.maximum(v_gps + rng.normal(0, 0.15, t.shape), 0.0), 2).astype(np.float64))
    # --- phone accelerometer (100 Hz), calibrated to vehicle axes
    t = grid(rate["accel_long"])
    v = lin(t, "speed_mps")
    th = lin(t, "grade_rad")
    along = lin(t, "accel_mps2") + G * np.sin(th)
    alat = v * v * lin(t, "curvature_1pm")
    avert = G * np.cos(th)
    eps = rng.normal(0, cfg.misalign_rad, 3)
    vib = cfg.accel_sigma_mps2 * (0.5 + np.minimum(v / 15.0, 1.0))  # more vibration when moving
    out["accel_long"] = (t, np.round(along + eps[0] * alat - eps[1] * avert + vib * rng.normal(0, 1, t.shape), 3))
    out["accel_lat"] = (t, np.round(alat - eps[0] * along + eps[2] * avert + vib * rng.normal(0, 1, t.shape), 3))
    out["accel_vert"] = (t, np.round(avert + eps[1] * along + 1.5 * vib * rng.normal(0, 1, t.shape), 3))
    # --- gaps, epoch timestamps, ignition
    signals: dict[str, SignalSeries] = {}
    for name in SIGNALS:
        if name == "ignition":
            continue
        t, vals = out[name]
        keep = np.ones(t.shape, dtype=bool)
        for g0, g1 in gaps:
            keep &= ~((t >= g0) & (t < g1))
        signals[name] = SignalSeries(np.round(t_epoch0_s + t[keep], 4), vals[keep].astype(np.float64))
    signals["ignition"] = SignalSeries(np.array([t_epoch0_s - 2.0, t_epoch0_s + T + 2.0]), np.array([1.0, 0.0]))
    return RawTrip(signals, dict(meta or {}))


def transmit(
    packets: list[dict[str, Any]],
    rng: np.random.Generator,
    *,
    p_drop_link: float = 0.02,
    outage_packets_mean: float = 6.0,
    p_duplicate: float = 0.05,
    p_swap: float = 0.02,
) -> list[dict[str, Any]]:
    """Deliver ``packets`` (from :func:`pipelines.packets.packetize`) as a phone with a flaky link would.

    The link drops with probability ``p_drop_link`` per packet; while it is down (a geometric number
    of packets, mean ``outage_packets_mean``) packets are buffered and resent in a burst when it
    returns, after the packets sent since, so they arrive out of order; a resent packet may arrive twice
    (``p_duplicate``, e.g. a lost acknowledgement); adjacent packets sometimes swap (``p_swap``).
    Every packet arrives at least once, with the same ``seq`` and content (deep copies).

    Raises ``ValueError`` naming a probability outside [0, 1] or a non-positive outage mean.
    """
    for name, p in (("p_drop_link", p_drop_link), ("p_duplicate", p_duplicate), ("p_swap", p_swap)):
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {p!r}")
    if not outage_packets_mean > 0:
        raise ValueError(f"outage_packets_mean must be > 0, got {outage_packets_mean!r}")
    delivered: list[dict[str, Any]] = []
    buffer: list[dict[str, Any]] = []
    down_left = 0
    for pkt in packets:
        if down_left == 0 and rng.random() < p_drop_link:
            down_left = int(rng.geometric(1.0 / outage_packets_mean))
        if down_left > 0:
            buffer.append(pkt)
            down_left -= 1
            continue
        # link up: the live packet first, then the backlog buffered during the outage
        delivered.append(copy.deepcopy(pkt))
        if buffer:
            for b in buffer:
                delivered.append(copy.deepcopy(b))
                if rng.random() < p_duplicate:
                    delivered.append(copy.deepcopy(b))
            buffer = []
    for b in buffer:
        delivered.append(copy.deepcopy(b))
    for i in range(len(delivered) - 1):
        if rng.random() < p_swap:
            delivered[i], delivered[i + 1] = delivered[i + 1], delivered[i]
    return delivered
