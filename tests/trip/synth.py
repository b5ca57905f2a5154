"""A small truck-trip generator with known ground truth, for the trip-pipeline tests and the benchmark.

Not the project's emulator (``pipelines.emulator``): a compact, deterministic simulation written for
these tests so every check compares the pipeline with a truth it did not produce. A route is a list
of straight legs joined by junctions (single turns or roundabouts) and stops; a simple driver
follows a speed reference with a proportional pedal, floors the pedal when far below the target
(full-power samples for eq 2.2), brakes when the needed deceleration exceeds coasting, and may use
cruise control on long legs. An automated 12-speed gearbox shifts on engine speed, with 0.4 s
torque interruptions. The road elevation is a smooth terrain plus cuttings/embankments the DEM does
not see (thesis §2.2.3), or the real E4 slope profile. Logger signals are sampled at their native
Table 2-1 rates with noise and converted to wire units.

Simulation runs at 20 Hz in a plain loop (a test fixture; the pipelines under test are vectorised).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from pyproj import Transformer

from pipelines import DATA_DIR
from pipelines.signals import SIGNALS, from_si
from pipelines.trip.elevation import CallableElevation
from pipelines.tripdata import RawTrip, SignalSeries
from pipelines.truck import G_MPS2, RHO_AIR_KGPM3, TruckSpec

RATE = 20.0
DT = 1.0 / RATE
LAT0, LON0 = 52.0, -1.0
_FWD = Transformer.from_crs(
    "EPSG:4326", f"+proj=aeqd +lat_0={LAT0} +lon_0={LON0} +datum=WGS84 +units=m", always_xy=True
)


@dataclass(frozen=True)
class SynthConfig:
    """What to generate. ``style`` 1: no cruise, harder pedal; 2: cruise on long legs, gentler."""

    duration_s: float = 600.0
    style: int = 1
    mass_kg: float = 40000.0
    n_junctions: int = 6
    terrain: str = "hills"  # "hills" | "e4" | "flat"
    t0_s: float = 1.7e9
    gps: bool = True
    accel: bool = True
    cruise_speed_mps: float = 22.0


@dataclass(frozen=True)
class Truth:
    samples: pd.DataFrame  # 20 Hz: t_s, speed_mps, accel_mps2, gear, grade_rad, elev_m, x_m, y_m, state_a, state_b, ...
    junctions: pd.DataFrame  # t_start_s, t_end_s, t_mid_s, kind, x_m, y_m
    mass_kg: float
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SynthTrip:
    raw: RawTrip
    truth: Truth
    dem: CallableElevation
    truck: TruckSpec


def _terrain(kind: str, s_total_m: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """On a 1 m distance grid: s [m], ground terrain T(s) [m] (what a DEM sees) and road elevation [m].

    The road follows the terrain except at cuttings/embankments (±4 m bumps over ≈ 200 m) the DEM
    cannot resolve (thesis §2.2.3). ``kind="e4"`` uses the real E4 Södertälje–Norrköping profile.
    """
    s = np.arange(0.0, s_total_m + 2000.0, 1.0)
    if kind == "flat":
        return s, np.full(s.size, 50.0), np.full(s.size, 50.0)
    if kind == "e4":
        s_e4, h_e4 = _e4_profile()
        h = np.interp(s % s_e4[-1], s_e4, h_e4)
        return s, h, h
    lam = rng.uniform(1500, 5000, 4)
    amp = rng.uniform(3, 8, 4)
    ph = rng.uniform(0, 2 * np.pi, 4)
    T = 80.0 + np.sum(amp[:, None] * np.sin(2 * np.pi * s[None, :] / lam[:, None] + ph[:, None]), axis=0)
    slope = np.gradient(T, s)
    T = 80.0 + (T - 80.0) * min(1.0, 0.05 / np.max(np.abs(slope)))
    centres = rng.uniform(0, s[-1], max(int(s[-1] / 800), 1))
    depth = rng.uniform(-4, 4, centres.size)
    c = np.zeros(s.size)
    for ci, di in zip(centres, depth, strict=True):  # a few dozen bumps
        lo, hi = int(max(ci - 400, 0)), int(min(ci + 400, s.size))
        c[lo:hi] += di * np.exp(-0.5 * ((s[lo:hi] - ci) / 80.0) ** 2)
    return s, T, T + c


def _e4_profile():
    df = pd.read_csv(DATA_DIR / "roads" / "sodertalje_norrkoping_road.csv")
    return df["distance_m"].to_numpy(), df["altitude_m_integrated"].to_numpy()


def _route(cfg: SynthConfig, rng: np.random.Generator):
    """Legs: list of (kind, length_m, v_leg, params)."""
    legs = []
    for i in range(cfg.n_junctions):
        v_leg = rng.uniform(14, 24) if cfg.style == 1 else rng.uniform(12, 21)
        legs.append(("straight", rng.uniform(400, 1500), v_leg, {}))
        r = rng.uniform(0, 1)
        if r < 0.4:
            legs.append(
                (
                    "roundabout",
                    0.0,
                    rng.uniform(6.0, 8.0),
                    {"radius": rng.uniform(15, 25), "sweep_deg": rng.choice([180.0, 270.0, 360.0])},
                )
            )
        elif r < 0.8:
            legs.append(
                (
                    "turn",
                    0.0,
                    rng.uniform(4.5, 7.0),
                    {"radius": rng.uniform(12, 22), "angle_deg": rng.choice([-90.0, 90.0])},
                )
            )
        else:
            legs.append(("stop", 0.0, 0.0, {"wait_s": rng.uniform(10, 40)}))
        if i % 3 == 1:
            legs.append(("bend", 0.0, v_leg, {"radius": rng.uniform(600, 1200), "angle_deg": rng.uniform(-25, 25)}))
    legs.append(("straight", 3000.0, 18.0, {}))
    legs.append(("stop", 0.0, 0.0, {"wait_s": 1e9}))
    return legs


def _geometry(legs):
    """Curvature as a function of distance: breakpoints s_k and curvature κ_k; junction/stop marks."""
    s = 0.0
    pieces = []  # (s0, s1, kappa)
    marks = []  # (kind, s0, s1, v)
    for kind, length, v, p in legs:
        if kind == "straight":
            pieces.append((s, s + length, 0.0))
            s += length
        elif kind in ("turn", "bend"):
            ang = math.radians(p["angle_deg"])
            L = abs(ang) * p["radius"]
            pieces.append((s, s + L, math.copysign(1.0 / p["radius"], ang)))
            if kind == "turn":
                marks.append(("turn", s, s + L, v))
            s += L
        elif kind == "roundabout":
            R = p["radius"]
            d = math.radians(30.0)  # entry/exit deflection
            sweep = math.radians(p["sweep_deg"])
            seq = [(d * R, 1.0 / R), (sweep * R, -1.0 / R), (d * R, 1.0 / R)]
            s_start = s
            for L, kap in seq:
                pieces.append((s, s + L, kap))
                s += L
            marks.append(("roundabout", s_start, s, v))
        elif kind == "stop":
            marks.append(("stop", s, s, p["wait_s"]))
    return pieces, marks, s


def generate(cfg: SynthConfig, truck: TruckSpec, rng: np.random.Generator) -> SynthTrip:
    """Simulate one trip; see the module docstring."""
    legs = _route(cfg, rng)
    pieces, marks, s_total = _geometry(legs)
    p_s0 = np.array([p[0] for p in pieces])
    p_k = np.array([p[2] for p in pieces])
    s_grid, terrain_h, road_h_grid = _terrain(cfg.terrain, s_total, rng)
    grade_grid = np.arctan(np.gradient(road_h_grid, s_grid))
    slow_marks = [(k, a, b, v) for k, a, b, v in marks if k in ("turn", "roundabout")]
    stop_marks = [(a, w) for k, a, b, w in marks if k == "stop"]
    leg_speed = []  # (s0, s1, v_leg)
    s = 0.0
    for kind, length, v, _p in legs:
        if kind == "straight":
            leg_speed.append((s, s + length, v))
            s += length
        elif kind in ("turn", "bend", "roundabout"):
            sub = [pc for pc in pieces if pc[0] >= s - 1e-9]
            L = sum(pc[1] - pc[0] for pc in sub[:3]) if kind == "roundabout" else sub[0][1] - sub[0][0]
            leg_speed.append((s, s + L, v))
            s += L

    ratios = np.array(truck.gear_ratios) * truck.final_drive / truck.wheel_radius_m
    M = cfg.mass_kg
    n_max = int(cfg.duration_s * RATE)
    rec = {
        k: np.zeros(n_max)
        for k in (
            "v",
            "a",
            "s",
            "psi",
            "kappa",
            "gear",
            "w",
            "pedal",
            "brake",
            "cruise",
            "torque_pct",
            "grade",
            "elev",
            "shift",
        )
    }
    v, s, psi = 0.0, 0.0, 0.0
    gear, shift_left, shift_to = 1, 0.0, 1
    stop_idx = 0
    wait_left = 0.0
    cruise_on = False
    brake_hold = 0.0  # brake stays on at least 1.5 s once applied (no chattering switches)
    cruise_lock = 0.0  # cruise is not re-engaged for 5 s after a cancel
    pedal_prev = 0.0
    b_comf = 0.7
    floor_gap = 3.0 if cfg.style == 1 else 4.5
    kp = 0.8 if cfg.style == 1 else 0.5
    idle = truck.idle_speed_radps

    for i in range(n_max):
        # --- geometry at s
        j = int(np.searchsorted(p_s0, s, side="right") - 1)
        kap = p_k[j] if 0 <= j < len(pieces) and s < pieces[j][1] else 0.0
        # --- speed reference
        v_leg = 18.0
        for a, b, vl in leg_speed:
            if a <= s < b:
                v_leg = vl
                break
        v_ref = v_leg
        for _k, a, b, vj in slow_marks:
            if s <= b:
                d = max(a - s, 0.0)
                v_ref = min(v_ref, math.sqrt(vj * vj + 2 * b_comf * d))
        if stop_idx < len(stop_marks):
            a, w = stop_marks[stop_idx]
            d = a - s
            if wait_left > 0:
                v_ref = 0.0
                if v < 0.05:
                    wait_left -= DT
                    if wait_left <= 0:
                        stop_idx += 1
            elif d <= 1.0:
                wait_left = w
                v_ref = 0.0
            else:
                v_ref = min(v_ref, math.sqrt(2 * b_comf * (d - 1.0)))
        # --- grade
        grade = grade_grid[min(int(s), grade_grid.size - 1)]
        # --- engine / gearbox
        w_gear = ratios[gear - 1] * v
        if shift_left <= 0 and v > 0.5:
            if w_gear > 170.0 and gear < len(ratios):
                shift_left, shift_to = 0.4, gear + 1
            elif w_gear < 100.0 and gear > 1:
                shift_left, shift_to = 0.4, max(1, gear - 1 - (1 if w_gear < 70 and gear > 2 else 0))
        if v < 0.5:
            gear, shift_left = 1, 0.0
        shifting = shift_left > 0
        w_eng = max(idle, ratios[gear - 1] * v)
        if shifting:
            frac = 1.0 - shift_left / 0.4
            w_eng = max(idle, ((1 - frac) * ratios[gear - 1] + frac * ratios[shift_to - 1]) * v)
        T_full = (
            min(truck.max_torque_nm, truck.max_power_w / w_eng)
            if w_eng >= 104.0
            else truck.max_torque_nm * (0.55 + 0.45 * (w_eng - idle) / (104.0 - idle))
        )
        G_w = truck.gear_ratios[gear - 1] * truck.final_drive / truck.wheel_radius_m
        F_full = truck.drivetrain_efficiency * T_full * G_w
        resist = 0.5 * RHO_AIR_KGPM3 * truck.cda_m2 * v * v + M * G_MPS2 * (
            math.sin(grade) + truck.crr * math.cos(grade)
        )
        err = v_ref - v
        a_des = max(min(kp * err, 1.0), -1.5)
        F_req = M * a_des + resist
        brake = 0.0
        pedal = 0.0
        F_brake = 0.0
        brake_hold = max(brake_hold - DT, 0.0)
        cruise_lock = max(cruise_lock - DT, 0.0)
        if cfg.style == 2 and v_ref == v_leg and v_leg > 15 and abs(err) < 0.8 and cruise_lock <= 0:
            cruise_on = True
        if cruise_on and (err < -1.5 or v_ref < v_leg - 0.1):
            cruise_on = False
            cruise_lock = 5.0
        if brake_hold > 0:
            brake, T, F_brake = 1.0, 0.0, max(-F_req, 0.0)
        elif F_req > 0:
            pedal = 100.0 if err > floor_gap else min(100.0, 100.0 * F_req / F_full)
            if cruise_on:
                pedal = 0.0
                T = min(T_full, F_req / F_full * T_full)
            else:
                T = pedal / 100.0 * T_full
        else:
            T = 0.0
            if F_req < -0.25 * M:
                brake = 1.0
                brake_hold = 1.5
                if cruise_on:
                    cruise_on, cruise_lock = False, 5.0
                F_brake = -F_req
        if v_ref == 0.0 and v < 0.3:
            brake, F_brake, T = 1.0, 0.0, 0.0
            pedal = 0.0
        pedal = 0.7 * pedal_prev + 0.3 * pedal if not (pedal >= 100 and pedal_prev > 95) else pedal
        pedal_prev = pedal
        if shifting:
            T = 0.0
        F = truck.drivetrain_efficiency * T * truck.gear_ratios[gear - 1] * truck.final_drive / truck.wheel_radius_m
        # rotating parts add their equivalent mass (engine side only with the driveline closed)
        m_wheels = truck.wheel_inertia_kgm2 / truck.wheel_radius_m**2
        m_eff = M + (m_wheels if shifting else truck.rotating_mass_kg(gear))
        acc = (F - F_brake - resist) / m_eff
        if v <= 0 and acc < 0:
            acc = 0.0
        rec["v"][i], rec["a"][i], rec["s"][i], rec["psi"][i], rec["kappa"][i] = v, acc, s, psi, kap
        rec["gear"][i] = 0 if (shifting or v < 0.5) else gear
        rec["w"][i] = w_eng
        rec["pedal"][i], rec["brake"][i], rec["cruise"][i] = pedal, brake, float(cruise_on)
        rec["torque_pct"][i] = 100.0 * T / truck.max_torque_nm
        rec["grade"][i] = grade
        rec["shift"][i] = shifting
        # --- integrate
        if shifting:
            shift_left -= DT
            if shift_left <= 0:
                gear = shift_to
        v_new = max(v + acc * DT, 0.0)
        ds = 0.5 * (v + v_new) * DT
        psi += kap * ds
        s += ds
        v = v_new
        if s >= s_total - 1:
            n_max = i + 1
            break
    n = n_max
    rec = {k: a[:n] for k, a in rec.items()}
    t = cfg.t0_s + np.arange(n) * DT
    # positions: recompute from psi and s (exact integration above stored only current values)
    ds = np.diff(rec["s"], prepend=0.0)
    mid_psi = rec["psi"] - 0.5 * rec["kappa"] * ds
    x = np.cumsum(ds * np.sin(mid_psi))
    y = np.cumsum(ds * np.cos(mid_psi))
    road_h = np.interp(rec["s"], s_grid, road_h_grid)
    rec["grade"] = np.interp(rec["s"], s_grid, grade_grid)
    # grade truth consistent with the stored elevation along distance
    lon, lat = _FWD.transform(x, y, direction="INVERSE")
    lon, lat = np.asarray(lon), np.asarray(lat)

    # --- DEM source: the terrain (no cuttings) at the nearest route point, on 30 m cells with noise
    from scipy.spatial import cKDTree

    tree = cKDTree(np.column_stack((x, y)))
    cell = 90.0 if cfg.terrain == "e4" else 30.0
    s_cells = np.arange(0.0, s_grid[-1], cell)
    h_cells = np.interp(s_cells, s_grid, terrain_h) + rng.normal(0, 1.0, s_cells.size)
    s_route = rec["s"]

    def dem_fn(la, lo, _tree=tree, _s=s_route, _sc=s_cells, _hc=h_cells):
        xx, yy = _FWD.transform(lo, la)
        xx, yy = np.asarray(xx, dtype=np.float64), np.asarray(yy, dtype=np.float64)
        ok = np.isfinite(xx) & np.isfinite(yy)
        out = np.full(xx.shape, np.nan)
        _, idx = _tree.query(np.column_stack((xx[ok], yy[ok])))
        out[ok] = np.interp(_s[idx], _sc, _hc)  # bilinear-like between cell centres along the road
        return out

    dem = CallableElevation(dem_fn, name="synth-dem")

    # --- truth states (Tables 2-5/2-6) per sample
    st_a = np.select(
        [rec["v"] < 0.5, rec["a"] > 0.2, rec["a"] < -0.2], ["stationary", "accelerating", "decelerating"], "constant"
    )
    st_b = np.select(
        [rec["brake"] > 0.5, rec["cruise"] > 0.5, rec["pedal"] > 5.0], ["braking", "cruise", "accelerator"], "coasting"
    )
    st_b = np.where(st_a == "stationary", "", st_b)
    samples = pd.DataFrame(
        {
            "t_s": t,
            "speed_mps": rec["v"],
            "accel_mps2": rec["a"],
            "distance_m": rec["s"],
            "gear": rec["gear"].astype(int),
            "grade_rad": rec["grade"],
            "elev_m": road_h,
            "x_m": x,
            "y_m": y,
            "lat_deg": lat,
            "lon_deg": lon,
            "pedal_pct": rec["pedal"],
            "brake": rec["brake"] > 0.5,
            "cruise": rec["cruise"] > 0.5,
            "state_a": st_a,
            "state_b": st_b,
            "engine_speed_radps": rec["w"],
            "torque_pct": rec["torque_pct"],
        }
    )
    jrows = []
    for kind, a, b, _v in slow_marks:
        ia = int(np.searchsorted(rec["s"], a))
        ib = int(np.searchsorted(rec["s"], b))
        if ib >= n or ia >= n:
            continue
        im = (ia + ib) // 2
        jrows.append(
            {
                "t_start_s": t[ia],
                "t_end_s": t[min(ib, n - 1)],
                "t_mid_s": t[im],
                "kind": kind,
                "x_m": x[im],
                "y_m": y[im],
            }
        )
    junctions = pd.DataFrame(jrows, columns=["t_start_s", "t_end_s", "t_mid_s", "kind", "x_m", "y_m"])

    raw = _to_raw(cfg, truck, samples, rec, rng)
    return SynthTrip(raw, Truth(samples, junctions, M, {"s_total_m": s_total}), dem, truck)


def _sample(
    name: str, t_truth: np.ndarray, y: np.ndarray, rng: np.random.Generator, kind: str = "linear", jitter: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    rate = SIGNALS[name].rate_hz
    t0, t1 = t_truth[0], t_truth[-1]
    ts = t0 + rng.uniform(0, 1.0 / rate) + np.arange(0, t1 - t0, 1.0 / rate)
    if jitter:
        ts = ts + rng.uniform(-0.1, 0.1, ts.size) / rate
    ts = ts[(ts >= t0) & (ts <= t1)]
    if kind == "linear":
        vals = np.interp(ts, t_truth, y)
    else:
        vals = y[np.clip(np.searchsorted(t_truth, ts, side="right") - 1, 0, y.size - 1)]
    return ts, vals


def _to_raw(cfg: SynthConfig, truck: TruckSpec, samples: pd.DataFrame, rec: dict, rng: np.random.Generator) -> RawTrip:
    t = samples["t_s"].to_numpy()
    v = rec["v"]
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def put(name, y, noise=0.0, kind="linear", lo=None, hi=None):
        ts, vals = _sample(name, t, y, rng, kind)
        if noise:
            vals = vals + rng.normal(0, noise, vals.size)
        if lo is not None or hi is not None:
            vals = np.clip(vals, lo, hi)
        out[name] = (ts, from_si(name, vals))

    put("wheel_speed", v, 0.04, lo=0.0)
    put("engine_speed", rec["w"], 0.3, lo=0.0)
    put("accel_pedal", rec["pedal"], 0.0, lo=0.0, hi=100.0)
    put("brake_switch", rec["brake"], kind="previous")
    put("cruise_active", rec["cruise"], kind="previous")
    put("clutch_switch", np.zeros_like(v), kind="previous")
    put("engine_torque", rec["torque_pct"], 1.0, lo=-125, hi=125)
    put("retarder_torque", np.zeros_like(v), kind="previous")
    p_eng = rec["torque_pct"] / 100 * truck.max_torque_nm * rec["w"]
    fuel_lph = 2.0 + np.maximum(p_eng, 0) / (0.42 * 35.8e6) * 3600.0
    put("fuel_rate", fuel_lph, 0.2, lo=0.0)
    fuel_cum = np.concatenate(([0.0], np.cumsum(0.5 * (fuel_lph[1:] + fuel_lph[:-1]) * DT / 3600.0))) + 12345.0
    put("fuel_used_hr", np.floor(fuel_cum / 0.001) * 0.001, kind="previous")
    put("fuel_used_lowres", np.floor(fuel_cum / 0.5) * 0.5, kind="previous")
    put("distance_hr", rec["s"] + 1e6, kind="linear")
    put("gross_weight", np.full_like(v, cfg.mass_kg), 1200.0, lo=0.0)
    put("coolant_temp", np.full_like(v, 85.0), 0.5)
    if cfg.gps:
        n_lat = rng.normal(0, 1.0, t.size)
        x = samples["x_m"].to_numpy() + np.convolve(n_lat, np.ones(20) / 20, mode="same") * 3
        y = samples["y_m"].to_numpy() + np.convolve(rng.normal(0, 1.0, t.size), np.ones(20) / 20, mode="same") * 3
        lon, lat = _FWD.transform(x, y, direction="INVERSE")
        ts, la = _sample("latitude", t, np.asarray(lat), rng, jitter=False)
        lo_ = np.interp(ts, t, np.asarray(lon))
        out["latitude"] = (ts, la)
        out["longitude"] = (ts, lo_)
        bias = 15.0 + np.cumsum(rng.normal(0, 0.02, t.size))
        alt = samples["elev_m"].to_numpy() + bias
        out["altitude"] = (ts, np.interp(ts, t, alt) + rng.normal(0, 3.0, ts.size))
        out["gps_speed"] = (ts, np.interp(ts, t, v) + rng.normal(0, 0.2, ts.size))
        brg = np.degrees(rec["psi"]) % 360.0
        out["bearing"] = (ts, np.interp(ts, t, brg))
    if cfg.accel:
        a_lat = v * v * rec["kappa"]
        put("accel_lat", a_lat, 0.3)
        put("accel_long", rec["a"], 0.3)
        put("accel_vert", np.zeros_like(v), 0.3)
    out["ignition"] = (np.array([t[0] - 1.0, t[-1] + 1.0]), np.array([1.0, 0.0]))
    sigs = {
        k: SignalSeries(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)) for k, (a, b) in out.items()
    }
    return RawTrip(sigs, {"truck": "synth", "style": cfg.style})
