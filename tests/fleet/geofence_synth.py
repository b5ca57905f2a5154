"""Synthetic GPS tracks through real OSM roundabouts, with ground truth (test helper, not a test module).

A pass is generated in the geofence's local metric frame along the real OSM geometry: 250 m of straight
approach continuing the entry arm, the entry arm inwards, an anticlockwise arc (right-hand traffic) round
the ring between the arms' ring nodes, the exit arm outwards and 250 m of straight departure. The
truth is the chosen (entry gate, exit gate) and the times at which the generated path is inside the border.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import shapely

import pipelines
from pipelines.fleet.geofences import Geofence, OsmRoundabout, local_transformers, roundabouts_from_osm


@cache
def osm_roundabouts(name: str = "monaco") -> tuple[OsmRoundabout, ...]:
    """The OSM import of ``pipelines.DATA_DIR / osm/<name>.osm.pbf`` with arm geometry (cached)."""
    return roundabouts_from_osm(pipelines.DATA_DIR / f"osm/{name}.osm.pbf")


def osm_geofences(name: str = "monaco") -> tuple[Geofence, ...]:
    """The geofences of :func:`osm_roundabouts`."""
    return tuple(r.geofence for r in osm_roundabouts(name))


@dataclass(frozen=True)
class SynthPass:
    """A generated pass and its truth."""

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    speed_mps: np.ndarray
    entry_gate: str
    exit_gate: str
    t_entry_s: float  # time the path first enters the border (noise-free, to < 1 ms)
    t_exit_s: float  # time it last leaves


def pass_path_xy(rb: OsmRoundabout, entry: str, exit_: str, approach_m: float = 250.0):
    """Noise-free path along the real arms and an anticlockwise arc round the ring, local metric frame [m]."""
    g = rb.geofence
    fwd, inv = _transformers(g.centre_lat_deg, g.centre_lon_deg)
    arm_in = next(a for a in rb.arms if a.entry_name == entry)
    arm_out = next(a for a in rb.arms if a.exit_name == exit_)
    a_in = np.c_[fwd.transform(arm_in.lon_deg, arm_in.lat_deg)]
    a_out = np.c_[fwd.transform(arm_out.lon_deg, arm_out.lat_deg)]
    ext_in = a_in[-1] + approach_m * _unit(a_in[-1] - a_in[-2])
    ext_out = a_out[-1] + approach_m * _unit(a_out[-1] - a_out[-2])
    ang0, ang1 = np.arctan2(a_in[0, 1], a_in[0, 0]), np.arctan2(a_out[0, 1], a_out[0, 0])
    da = (ang1 - ang0) % (2 * np.pi)
    if da < 0.3:
        da += 2 * np.pi  # U-turn: all the way round
    u = np.linspace(0, 1, 80)
    r = (1 - u) * np.hypot(*a_in[0]) + u * np.hypot(*a_out[0])
    ring = np.c_[r * np.cos(ang0 + u * da), r * np.sin(ang0 + u * da)]
    path = np.vstack([ext_in, a_in[::-1], ring, a_out, ext_out])
    return path, fwd, inv


@cache
def _transformers(lat0_deg: float, lon0_deg: float):
    return local_transformers(lat0_deg, lon0_deg)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.hypot(*v)


def synth_pass(
    rb: OsmRoundabout,
    entry: str,
    exit_: str,
    rng: np.random.Generator,
    *,
    t0_s: float = 0.0,
    speed_mps: float = 8.0,
    rate_hz: float = 1.0,
    noise_m: float = 2.0,
) -> SynthPass:
    """Fixes at ``rate_hz`` along :func:`pass_path_xy` at constant speed, Gaussian 1 Hz GPS noise ``noise_m``."""
    geofence = rb.geofence
    path, _, inv = pass_path_xy(rb, entry, exit_)
    seg = np.hypot(*np.diff(path, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(0.0, cum[-1] / speed_mps, 1.0 / rate_hz)
    s = t * speed_mps
    x, y = np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])

    # truth: inside times of the noise-free path, sampled finely, the first entry and last exit then
    # resolved by bisection to < 1 mm of path (the 4000 samples alone are 0.04 s apart on a 1.4 km path)
    def inside_at(sv: np.ndarray) -> np.ndarray:
        lon_f, lat_f = inv.transform(np.interp(sv, cum, path[:, 0]), np.interp(sv, cum, path[:, 1]))
        return shapely.intersects_xy(geofence.border, lon_f, lat_f)

    def boundary(s_out: float, s_in: float) -> float:
        for _ in range(30):
            mid = 0.5 * (s_out + s_in)
            if inside_at(np.array([mid]))[0]:
                s_in = mid
            else:
                s_out = mid
        return s_in

    sf = np.linspace(0, cum[-1], 4000)
    k = np.flatnonzero(inside_at(sf))
    s_enter = boundary(sf[k[0] - 1], sf[k[0]]) if k[0] > 0 else sf[k[0]]
    s_leave = boundary(sf[k[-1] + 1], sf[k[-1]]) if k[-1] + 1 < sf.size else sf[k[-1]]
    # GPS noise drawn at the phone's 1 Hz and interpolated, as in a resampled 20 Hz trip frame (§2.2.1)
    knots = np.arange(0.0, t[-1] + 2.0)
    xn = x + np.interp(t, knots, rng.normal(0, noise_m, knots.size))
    yn = y + np.interp(t, knots, rng.normal(0, noise_m, knots.size))
    lon, lat = inv.transform(xn, yn)
    return SynthPass(
        t + t0_s,
        np.asarray(lat),
        np.asarray(lon),
        np.full(t.size, speed_mps),
        entry,
        exit_,
        t0_s + s_enter / speed_mps,
        t0_s + s_leave / speed_mps,
    )


def gate_pairs(rb: OsmRoundabout) -> list[tuple[str, str]]:
    """All (entry, exit) gate-name pairs whose gates are on different arms."""
    return [
        (a.entry_name, b.exit_name)
        for a in rb.arms
        for b in rb.arms
        if a.entry_name is not None and b.exit_name is not None and a is not b
    ]
