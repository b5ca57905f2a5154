"""Downsampling a trip for display, and harsh events located on its track (the trip page, issue 15 item 6).

* :func:`lttb` — Largest-Triangle-Three-Buckets (Steinarsson 2013): keeps the first and last sample and, per
  bucket of equal sample count, the sample spanning the largest triangle with the previously kept sample and the
  next bucket's mean. A time series keeps its peaks and its shape at a few hundred points.
* :func:`lttb_track` — the same on a GPS track, with the triangle area measured in a local metric plane
  (equirectangular about the track's mean latitude), so corners and roundabouts are kept and straight
  stretches thinned.
* :func:`harsh_events` — runs where the longitudinal acceleration (from the speed series) exceeds a threshold
  for a minimum duration, each with its time and peak; the caller passes the thresholds (the reports' ones).

Pure numerics: NumPy arrays in, arrays / tuples out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipelines.trip.filtering import derivative, lowpass_runs

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

EARTH_RADIUS_M = 6_371_000.0


def _lttb_xy(x: FloatArray, y: FloatArray, n_out: int) -> IntArray:
    n = x.size
    if n_out >= n or n <= 2:
        return np.arange(n, dtype=np.intp)
    if n_out < 3:
        return np.array([0, n - 1] if n_out == 2 else [0], dtype=np.intp)
    edges = np.linspace(1, n - 1, n_out - 1).astype(np.intp)  # n_out - 2 inner buckets over samples 1..n-2
    keep = np.empty(n_out, dtype=np.intp)
    keep[0], keep[-1] = 0, n - 1
    a = 0
    for b in range(n_out - 2):
        lo, hi = edges[b], edges[b + 1]
        if hi <= lo:
            hi = lo + 1
        nlo, nhi = edges[b + 1], (edges[b + 2] if b + 2 < edges.size else n)
        if nhi <= nlo:
            nhi = nlo + 1
        cx, cy = float(x[nlo:nhi].mean()), float(y[nlo:nhi].mean())
        bx, by = x[lo:hi], y[lo:hi]
        area = np.abs((x[a] - cx) * (by - y[a]) - (x[a] - bx) * (cy - y[a]))
        a = lo + int(np.argmax(area))
        keep[b + 1] = a
    return np.unique(keep)


def _finite(*arrays: FloatArray) -> IntArray:
    ok = np.ones(arrays[0].shape, dtype=bool)
    for arr in arrays:
        ok &= np.isfinite(arr)
    return np.flatnonzero(ok)


def lttb(t: FloatArray, y: FloatArray, n_out: int) -> IntArray:
    """Indices (increasing) of at most ``n_out`` samples of the series ``(t, y)`` chosen by LTTB; non-finite
    samples are never chosen. ``t`` must be non-decreasing."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    idx = _finite(t, y)
    return idx[_lttb_xy(t[idx], y[idx], n_out)]


def lttb_track(lat_deg: FloatArray, lon_deg: FloatArray, n_out: int) -> IntArray:
    """Indices (increasing) of at most ``n_out`` points of a GPS track chosen by LTTB with the triangle area in a
    local metric plane (x east, y north in metres); non-finite points are never chosen."""
    lat, lon = np.asarray(lat_deg, float), np.asarray(lon_deg, float)
    idx = _finite(lat, lon)
    if idx.size == 0:
        return idx
    la, lo = np.radians(lat[idx]), np.radians(lon[idx])
    y = EARTH_RADIUS_M * la
    x = EARTH_RADIUS_M * np.cos(float(la.mean())) * lo
    return idx[_lttb_xy(x, y, n_out)]


@dataclass(frozen=True)
class HarshEvent:
    kind: str  # "harsh_accel" | "harsh_brake"
    t_start_s: float
    t_end_s: float
    t_peak_s: float
    peak_mps2: float


def acceleration(t_s: FloatArray, v_mps: FloatArray, rate_hz: float = 20.0, max_gap_s: float = 1.0) -> FloatArray:
    """Longitudinal acceleration [m/s²] from a speed series, as the reports count harsh events: the speed is
    put on a uniform ``rate_hz`` grid, low-passed by the pipeline's 4th-order 1 Hz zero-phase Butterworth
    per gap-free run (§2.2.1; a gap is longer than ``max_gap_s``), differentiated, and read back at ``t_s``."""
    t, v = np.asarray(t_s, float), np.asarray(v_mps, float)
    if t.size < 3:
        return np.full(t.shape, np.nan)
    ok = np.isfinite(t) & np.isfinite(v)
    if np.count_nonzero(ok) < 3:
        return np.full(t.shape, np.nan)
    to, vo = t[ok], v[ok]
    grid = np.arange(to[0], to[-1] + 0.5 / rate_hz, 1.0 / rate_hz)
    j = np.clip(np.searchsorted(to, grid), 1, to.size - 1)
    covered = (to[j] - to[j - 1]) <= max_gap_s  # no bridging of logger outages
    vg = np.where(covered, np.interp(grid, to, vo), np.nan)
    ag = derivative(lowpass_runs(vg, rate_hz=rate_hz), rate_hz)
    out = np.full(t.shape, np.nan)
    out[ok] = np.interp(to, grid, np.nan_to_num(ag))
    return out


def harsh_events(
    t_s: FloatArray,
    v_mps: FloatArray,
    accel_mps2: float,
    brake_mps2: float,
    min_duration_s: float,
    speed_scale: float = 1.0,
) -> list[HarshEvent]:
    """Harsh accelerations (``a > accel_mps2``) and brakings (``a < brake_mps2``, negative) lasting at least
    ``min_duration_s``, in time order, with ``a`` from :func:`acceleration` times ``speed_scale`` (the trip's
    GPS-calibrated wheel-speed scale, pipelines/trip/wheel_speed.py, as the reports' counter)."""
    t = np.asarray(t_s, float)
    a = acceleration(t, v_mps) * speed_scale
    if t.size < 3:
        return []
    dt = float(np.median(np.diff(t)))
    min_len = max(1, round(min_duration_s / dt)) if dt > 0 else 1
    out: list[HarshEvent] = []
    for kind, mask in (("harsh_accel", a > accel_mps2), ("harsh_brake", a < brake_mps2)):
        m = np.concatenate([[0], mask.astype(np.int8), [0]])
        d = np.diff(m)
        for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
            if e - s < min_len:
                continue
            seg = a[s:e]
            p = s + int(np.argmax(seg) if kind == "harsh_accel" else np.argmin(seg))
            out.append(HarshEvent(kind, float(t[s]), float(t[e - 1]), float(t[p]), float(a[p])))
    out.sort(key=lambda ev: ev.t_peak_s)
    return out


def roads_near(
    road_map: Any, lat_deg: np.ndarray, lon_deg: np.ndarray, margin_deg: float = 0.005, max_points: int = 20_000
) -> list[dict[str, Any]]:
    """The road map's ways that have a node within the track's bounding box widened by ``margin_deg``, as
    ``{"highway", "lat", "lon"}`` polylines (rounded to 1e-5 deg, the track's own precision), for the trip map
    without basemap tiles; the most important classes first, up to ``max_points`` points in all."""
    lat = np.asarray(lat_deg, float)
    lon = np.asarray(lon_deg, float)
    ok = np.isfinite(lat) & np.isfinite(lon)
    if road_map is None or not ok.any():
        return []
    la0, la1 = float(lat[ok].min()) - margin_deg, float(lat[ok].max()) + margin_deg
    lo0, lo1 = float(lon[ok].min()) - margin_deg, float(lon[ok].max()) + margin_deg
    inside = (
        (road_map.lat_deg >= la0) & (road_map.lat_deg <= la1) & (road_map.lon_deg >= lo0) & (road_map.lon_deg <= lo1)
    )
    from pipelines.roadmap import DRIVABLE_HIGHWAYS_KMH

    rank = {h: i for i, h in enumerate(DRIVABLE_HIGHWAYS_KMH)}
    ways = [w for w in road_map.ways if inside[w.nodes].any()]
    ways.sort(key=lambda w: rank.get(w.highway, len(rank)))
    out: list[dict[str, Any]] = []
    n = 0
    for w in ways:
        if n + w.nodes.size > max_points:
            break
        n += int(w.nodes.size)
        out.append(
            {
                "highway": w.highway,
                "lat": np.round(road_map.lat_deg[w.nodes], 5).tolist(),
                "lon": np.round(road_map.lon_deg[w.nodes], 5).tolist(),
            }
        )
    return out
