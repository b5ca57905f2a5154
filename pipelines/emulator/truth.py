"""Ground truth of an emulated trip: per-sample truth at 20 Hz and a JSON summary (issue 3 item 5).

Per-sample truth (:attr:`TripTruth.samples`, a DataFrame, columns as in :mod:`pipelines.columns` where they
apply; SI units)::

    t_s (epoch s), speed_mps, accel_mps2, gear (1–12), clutch_open, traction_force_n (at the road, net of
    driveline inertia), engine_force_n, brake_force_n, retarder_force_n, f_aero_n, f_roll_n, f_grade_n,
    grade_rad, road_elevation_m, ground_elevation_m, mass_kg, state_a, state_b, cruise, pto (the delivery's
    discharge compressor runs on the PTO; the engine is on for the whole trip), brake,
    pedal_pct, engine_speed_radps, engine_torque_nm, fuel_rate_lph, fuel_used_l (since trip start),
    lat_deg, lon_deg, heading_deg, curvature_1pm, accel_lat_mps2 (v²κ), distance_m, zone, junction_id,
    head_wind_mps (the v_wind of eq. 2.2, positive against the truck)

Group A states (thesis Table 2-5) from the true speed and its 1 s mean acceleration: ``stationary``
(|v| < 0.5 m/s), ``accelerating`` (a > 0.2 m/s²), ``decelerating`` (a < −0.2 m/s²), ``constant``.
Group B (Table 2-6), per sample when not stationary: ``braking`` (service brake), ``cruise``
(cruise engaged, no braking), ``accelerator`` (pedal > 5 %), ``coasting``; ``""`` when stationary.

Summary (:attr:`TripTruth.summary`, JSON-serialisable)::

    {"truck", "driver", "style", "trip_code", "route", "t_start_s", "t_end_s", "duration_s", "distance_m",
     "fuel_used_l", "weighbridge_mass_kg", "engine_on_s", "cruise_share",
     "mass_profile": [{"t_s", "mass_kg"}],                       # piecewise constant between drops
     "payload_drops": [{"t_start_s", "t_end_s", "lat", "lon", "mass_before_kg", "mass_after_kg"}],
     "crossings": [{"kind", "id", "t_enter_s", "t_exit_s",          # entering/leaving the junction itself
                    "lat", "lon", "radius_m", "entry_arm", "exit_arm", "arms",
                    "turn_deg", "abs_turn_deg", "manoeuvre",  # net turn (left +) [deg], ∫|κ|ds [deg], left|right|…
                    "border_m", "t_border_enter_s", "t_border_exit_s",  # the border: ±border_m of road
                    "cruise_distance_m", "distance_m", "fuel_used_l",    # over the border
                    "junction_distance_m", "junction_fuel_used_l", "junction_cruise_distance_m"}],  # junction only
     "lights": [{"junction_id", "s_m", "t_pass_s", "lat", "lon", "stopped", "wait_s"}],  # traffic-light passes
     "gaps": [{"t_start_s", "t_end_s"}]}                          # logger outages (no samples)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy.ndimage import uniform_filter1d

from pipelines.emulator.roads import Route
from pipelines.emulator.vehicle import CORE_COLUMNS, DriveResult


@dataclass(frozen=True)
class TripTruth:
    """Ground truth of one trip: JSON ``summary`` and 20 Hz ``samples``."""

    summary: dict[str, Any]
    samples: pd.DataFrame


def group_a_states(speed_mps: np.ndarray, accel_mps2: np.ndarray, rate_hz: float = 20.0) -> np.ndarray:
    """Thesis Table 2-5 states per sample from true speed [m/s] and acceleration [m/s²] (1 s mean)."""
    a = uniform_filter1d(accel_mps2, max(int(rate_hz), 1), mode="nearest")
    return np.select(
        [np.abs(speed_mps) < 0.5, a > 0.2, a < -0.2], ["stationary", "accelerating", "decelerating"], "constant"
    )


def group_b_states(speed_mps: np.ndarray, brake: np.ndarray, cruise: np.ndarray, pedal_pct: np.ndarray) -> np.ndarray:
    """Thesis Table 2-6 states per sample; ``""`` when stationary."""
    return np.select(
        [np.abs(speed_mps) < 0.5, brake > 0.5, cruise > 0.5, pedal_pct > 5.0],
        ["", "braking", "cruise", "accelerator"],
        "coasting",
    )


def junction_turn_deg(route: Route, s_enter_m: float, s_exit_m: float, reach_m: float = 15.0) -> tuple[float, float]:
    """How a pass over ``[s_enter_m, s_exit_m]`` turns the truck [deg]: net heading change and ∫|κ| ds.

    Net: bearing ``reach_m`` [m] after the exit minus bearing ``reach_m`` before the entry, wrapped to
    (−180, 180], left positive (so a straight-over roundabout pass is ≈ 0 however much it steers on the
    ring). Accumulated: ∫|κ| ds over the pass widened by ``reach_m`` on each side (the steering work).
    """
    n = route.s_m.shape[0]
    a = int(np.clip(round(s_enter_m - reach_m), 0, n - 1))
    b = int(np.clip(round(s_exit_m + reach_m), 0, n - 1))
    net = -float((route.bearing_deg[b] - route.bearing_deg[a] + 180.0) % 360.0 - 180.0)
    acc = float(np.degrees(np.sum(np.abs(route.curvature_1pm[a : b + 1]))))
    return net, acc


def manoeuvre(turn_deg: float, straight_deg: float = 30.0, u_turn_deg: float = 150.0) -> str:
    """``straight`` within ±``straight_deg``, ``u_turn`` beyond ``u_turn_deg``, else ``left`` or ``right`` [deg]."""
    if abs(turn_deg) < straight_deg:
        return "straight"
    if abs(turn_deg) > u_turn_deg:
        return "u_turn"
    return "left" if turn_deg > 0 else "right"


def build_truth(
    drive: DriveResult,
    route: Route,
    *,
    t_epoch0_s: float,
    ident: dict[str, Any],
    gaps: list[tuple[float, float]],
    weighbridge_mass_kg: float,
    border_m: float = 100.0,
    head_wind_mps: np.ndarray | None = None,
) -> TripTruth:
    """Assemble the per-sample truth frame and the summary of one drive.

    ``border_m`` [m]: approach and exit road included in a crossing's distance, fuel and cruise figures (the
    thesis's roundabout border of §2.3.3 spans the approach and exit, not just the circulating carriageway).
    """
    c = {name: drive.data[:, i] for i, name in enumerate(CORE_COLUMNS)}
    t_rel = c["t_s"] - c["t_s"][0]
    s = c["s_m"]
    v = c["speed_mps"]
    idx = np.clip(np.round(s).astype(np.int64), 0, route.s_m.shape[0] - 1)
    lat = np.interp(s, route.s_m, route.lat_deg)
    lon = np.interp(s, route.s_m, route.lon_deg)
    jid = np.full(s.shape, "", dtype=object)
    for j in route.junctions:
        jid[(s >= j.s_enter_m) & (s <= j.s_exit_m)] = j.id
    df = pd.DataFrame(
        {
            "t_s": t_epoch0_s + t_rel,
            "speed_mps": v,
            "accel_mps2": c["accel_mps2"],
            "gear": c["gear"].astype(np.int64),
            "clutch_open": c["clutch_open"] > 0.5,
            "traction_force_n": c["traction_force_n"],
            "engine_force_n": c["engine_force_n"],
            "brake_force_n": c["brake_force_n"],
            "retarder_force_n": c["retarder_force_n"],
            "f_aero_n": c["f_aero_n"],
            "f_roll_n": c["f_roll_n"],
            "f_grade_n": c["f_grade_n"],
            "grade_rad": c["grade_rad"],
            "road_elevation_m": route.road_elevation_m[idx],
            "ground_elevation_m": route.ground_elevation_m[idx],
            "mass_kg": c["mass_kg"],
            "state_a": group_a_states(v, c["accel_mps2"]),
            "state_b": group_b_states(v, c["brake"], c["cruise"], c["pedal_pct"]),
            "cruise": c["cruise"] > 0.5,
            "pto": c["pto"] > 0.5,
            "brake": c["brake"] > 0.5,
            "pedal_pct": c["pedal_pct"],
            "engine_speed_radps": c["engine_speed_radps"],
            "engine_torque_nm": c["engine_torque_nm"],
            "fuel_rate_lph": c["fuel_rate_lph"],
            "fuel_used_l": c["fuel_used_l"],
            "lat_deg": lat,
            "lon_deg": lon,
            "heading_deg": route.bearing_deg[idx],
            "curvature_1pm": c["curvature_1pm"],
            "accel_lat_mps2": v * v * c["curvature_1pm"],
            "distance_m": s,
            "zone": c["zone"].astype(np.int64),
            "junction_id": jid.astype(str),
            "head_wind_mps": np.zeros(s.shape) if head_wind_mps is None else head_wind_mps[idx],
        }
    )
    t_abs = df["t_s"].to_numpy()
    fuel = c["fuel_used_l"]
    dt = np.diff(t_rel, prepend=t_rel[0])
    ds = np.diff(s, prepend=s[0])
    # fuel per sample while driving (a delivery's discharge compressor near a junction is not the junction's)
    driving_fuel = np.diff(fuel, prepend=fuel[0]) * (c["pto"] < 0.5)
    crossings = []
    for j in route.junctions:
        turn, abs_turn = junction_turn_deg(route, j.s_enter_m, j.s_exit_m)
        inside = (s >= j.s_enter_m) & (s <= j.s_exit_m)
        if not inside.any():
            continue
        k = np.flatnonzero(inside)
        k0, k1 = int(k[0]), int(k[-1])
        # the "border" of §2.3.3: the junction plus border_m of approach and exit road
        border = (s >= j.s_enter_m - border_m) & (s <= j.s_exit_m + border_m)
        kb = np.flatnonzero(border)
        b0, b1 = int(kb[0]), int(kb[-1])
        crossings.append(
            {
                "kind": j.kind,
                "id": j.id,
                "t_enter_s": float(t_abs[k0]),
                "t_exit_s": float(t_abs[k1]),
                "lat": j.centre_lat_deg,
                "lon": j.centre_lon_deg,
                "radius_m": j.radius_m,
                "entry_arm": j.entry_arm,
                "exit_arm": j.exit_arm,
                "arms": [a.name for a in j.arms],
                "turn_deg": turn,
                "abs_turn_deg": abs_turn,
                "manoeuvre": manoeuvre(turn),
                "border_m": border_m,
                "t_border_enter_s": float(t_abs[b0]),
                "t_border_exit_s": float(t_abs[b1]),
                "cruise_distance_m": float(np.sum(ds[b0 + 1 : b1 + 1] * (c["cruise"][b0 + 1 : b1 + 1] > 0.5))),
                "distance_m": float(s[b1] - s[b0]),
                "fuel_used_l": float(np.sum(driving_fuel[b0 + 1 : b1 + 1])),
                "junction_distance_m": float(s[k1] - s[k0]),
                "junction_fuel_used_l": float(np.sum(driving_fuel[k0 + 1 : k1 + 1])),
                "junction_cruise_distance_m": float(np.sum(ds[k0 + 1 : k1 + 1] * (c["cruise"][k0 + 1 : k1 + 1] > 0.5))),
            }
        )
    lights = []
    for lt in route.lights:
        kp = int(np.searchsorted(s, lt.s_m))
        if kp >= s.shape[0]:
            continue
        near = (s >= lt.s_m - 60.0) & (s <= lt.s_m + 1.0)
        stopped = near & (v < 0.5)
        lights.append(
            {
                "junction_id": lt.junction_id,
                "s_m": lt.s_m,
                "t_pass_s": float(t_abs[kp]),
                "lat": float(np.interp(lt.s_m, route.s_m, route.lat_deg)),
                "lon": float(np.interp(lt.s_m, route.s_m, route.lon_deg)),
                "stopped": bool(stopped.any()),
                "wait_s": float(np.sum(dt * stopped)),
            }
        )
    m = c["mass_kg"]
    changing = np.abs(np.diff(m, prepend=m[0])) > 1e-9
    drops = []
    profile = [{"t_s": float(t_abs[0]), "mass_kg": float(m[0])}]
    if changing.any():
        k = np.flatnonzero(changing)
        runs = np.split(k, np.flatnonzero(np.diff(k) > 1) + 1)
        for r in runs:
            k0, k1 = max(int(r[0]) - 1, 0), int(r[-1])
            drops.append(
                {
                    "t_start_s": float(t_abs[k0]),
                    "t_end_s": float(t_abs[k1]),
                    "lat": float(lat[k0]),
                    "lon": float(lon[k0]),
                    "mass_before_kg": float(m[k0]),
                    "mass_after_kg": float(m[k1]),
                }
            )
            profile.append({"t_s": float(t_abs[k1]), "mass_kg": float(m[k1])})
    moving = v >= 0.5
    summary = {
        **ident,
        "route": route.name,
        "t_start_s": float(t_abs[0]),
        "t_end_s": float(t_abs[-1]),
        "duration_s": float(t_rel[-1]),
        "distance_m": float(s[-1] - s[0]),
        "fuel_used_l": float(fuel[-1] - fuel[0]),
        "weighbridge_mass_kg": float(weighbridge_mass_kg),
        "engine_on_s": float(t_rel[-1]),
        "cruise_share": float(np.sum(dt * (c["cruise"] > 0.5)) / max(np.sum(dt * moving), 1e-9)),
        "mass_profile": profile,
        "payload_drops": drops,
        "crossings": crossings,
        "lights": lights,
        "gaps": [{"t_start_s": t_epoch0_s + a, "t_end_s": t_epoch0_s + b} for a, b in gaps],
    }
    return TripTruth(summary, df)
