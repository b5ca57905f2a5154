"""Douglas-Peucker segmentation of the speed trace in *speed mode* (thesis §2.3.1, Fig 2-22).

Douglas & Peucker (1973) split a polyline recursively at the point furthest from the chord between
the end points until every point lies within a tolerance of its chord. For the speed trace v(t) the
tolerance is a speed error in m/s measured vertically, |v_i − line(t_i)|: a perpendicular distance in
the (t, v) plane would mix seconds with m/s. No library does exactly this, so it is written here as
an explicit-stack loop compiled with numba (no recursion; each split scans its segment once with
array arithmetic). For GPS tracks in metres use ``shapely.simplify`` instead.

Segments are classified into the Group A states of Table 2-5 by their mean acceleration.
"""

from __future__ import annotations

from enum import StrEnum

import numba
import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines.trip import TripInputError

FloatArray = npt.NDArray[np.float64]


class StateA(StrEnum):
    """Group A speed–acceleration states (thesis Table 2-5)."""

    ACCELERATING = "accelerating"
    CONSTANT = "constant"
    DECELERATING = "decelerating"
    STATIONARY = "stationary"


@numba.njit(cache=True, nogil=True)
def _dp_keep(t: np.ndarray, v: np.ndarray, tol: float) -> np.ndarray:  # pragma: no cover - compiled
    n = t.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    if n == 0:
        return keep
    keep[0] = True
    keep[n - 1] = True
    stack = np.empty((max(n, 2), 2), dtype=np.int64)
    sp = 0
    stack[0, 0] = 0
    stack[0, 1] = n - 1
    sp = 1
    while sp > 0:
        sp -= 1
        a = stack[sp, 0]
        b = stack[sp, 1]
        if b - a < 2:
            continue
        ta = t[a]
        va = v[a]
        slope = (v[b] - va) / (t[b] - ta)
        best = -1.0
        ib = -1
        for i in range(a + 1, b):
            e = abs(v[i] - (va + slope * (t[i] - ta)))
            if e > best:
                best = e
                ib = i
        if best > tol:
            keep[ib] = True
            stack[sp, 0] = a
            stack[sp, 1] = ib
            stack[sp + 1, 0] = ib
            stack[sp + 1, 1] = b
            sp += 2
    return keep


def douglas_peucker_speed(t_s: npt.ArrayLike, speed_mps: npt.ArrayLike, tolerance_mps: float) -> npt.NDArray[np.int64]:
    """Indices of the points kept by Douglas-Peucker with a vertical speed tolerance (§2.3.1).

    Parameters
    ----------
    t_s : strictly increasing sample times [s]
    speed_mps : speed at those times [m/s], finite
    tolerance_mps : largest allowed |v_i − chord(t_i)| of a dropped sample [m/s], ≥ 0

    Returns
    -------
    Sorted indices of kept samples; always includes the first and the last. Every dropped sample is
    within ``tolerance_mps`` of the chord between its neighbouring kept samples.

    Raises
    ------
    TripInputError
        if the arrays differ in shape, contain non-finite values, ``t_s`` is not strictly increasing
        or the tolerance is negative.
    """
    t = np.ascontiguousarray(t_s, dtype=np.float64)
    v = np.ascontiguousarray(speed_mps, dtype=np.float64)
    if t.shape != v.shape or t.ndim != 1:
        raise TripInputError(f"t_s and speed_mps must be 1-D of equal length, got {t.shape} and {v.shape}")
    if not tolerance_mps >= 0:
        raise TripInputError(f"tolerance_mps must be >= 0 m/s, got {tolerance_mps!r}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
        raise TripInputError("t_s and speed_mps must be finite; split the trace at gaps first")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise TripInputError("t_s must be strictly increasing")
    return np.flatnonzero(_dp_keep(t, v, float(tolerance_mps))).astype(np.int64)


def classify_segment(
    mean_accel_mps2: npt.ArrayLike,
    v_start_mps: npt.ArrayLike,
    v_end_mps: npt.ArrayLike,
    accel_threshold_mps2: float = 0.2,
    stationary_speed_mps: float = 0.5,
) -> npt.NDArray[np.str_]:
    """Group A state of each segment (Table 2-5).

    Stationary if both end speeds are below ``stationary_speed_mps`` [m/s]; otherwise accelerating
    (a > threshold), decelerating (a < −threshold) or constant speed (|a| ≤ threshold) [m/s²].
    """
    a = np.asarray(mean_accel_mps2, dtype=np.float64)
    v0 = np.abs(np.asarray(v_start_mps, dtype=np.float64))
    v1 = np.abs(np.asarray(v_end_mps, dtype=np.float64))
    return np.select(
        [
            (v0 < stationary_speed_mps) & (v1 < stationary_speed_mps),
            a > accel_threshold_mps2,
            a < -accel_threshold_mps2,
        ],
        [StateA.STATIONARY.value, StateA.ACCELERATING.value, StateA.DECELERATING.value],
        StateA.CONSTANT.value,
    )


def segment_speed(
    t_s: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    tolerance_mps: float,
    *,
    accel_threshold_mps2: float = 0.2,
    stationary_speed_mps: float = 0.5,
) -> pd.DataFrame:
    """Douglas-Peucker segments of one gap-free speed trace with their Group A states (§2.3.1).

    Returns a frame with ``i_start, i_end`` (sample indices, inclusive), ``t_start_s, t_end_s``,
    ``v_start, v_end`` [m/s], ``mean_accel_mps2`` = Δv/Δt over the segment [m/s²] and ``state_a``.
    """
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    k = douglas_peucker_speed(t, v, tolerance_mps)
    if k.size < 2:
        return pd.DataFrame(
            {
                c: pd.Series(dtype=d)
                for c, d in (
                    ("i_start", "int64"),
                    ("i_end", "int64"),
                    ("t_start_s", "float64"),
                    ("t_end_s", "float64"),
                    ("v_start", "float64"),
                    ("v_end", "float64"),
                    ("mean_accel_mps2", "float64"),
                    ("state_a", "object"),
                )
            }
        )
    a, b = k[:-1], k[1:]
    acc = (v[b] - v[a]) / (t[b] - t[a])
    return pd.DataFrame(
        {
            "i_start": a,
            "i_end": b,
            "t_start_s": t[a],
            "t_end_s": t[b],
            "v_start": v[a],
            "v_end": v[b],
            "mean_accel_mps2": acc,
            "state_a": classify_segment(acc, v[a], v[b], accel_threshold_mps2, stationary_speed_mps),
        }
    )


def simplify_track(lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, tolerance_m: float) -> npt.NDArray[np.int64]:
    """Indices of the GPS fixes kept when simplifying a track for map display, tolerance in metres.

    For positions the classic perpendicular-distance Douglas-Peucker is the right metric, so the
    well-kept library does it (``shapely.simplify``, no topology preservation) on the track projected
    to a local metric frame (:func:`pipelines.trip.junctions.local_xy_m`); the speed trace uses
    :func:`douglas_peucker_speed` instead. Non-finite fixes are skipped; returns sorted indices into
    the input (first and last finite fix always kept).
    """
    import shapely

    from pipelines.trip.junctions import local_xy_m

    if not tolerance_m >= 0:
        raise TripInputError(f"tolerance_m must be >= 0 m, got {tolerance_m!r}")
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    if lat.shape != lon.shape or lat.ndim != 1:
        raise TripInputError(f"lat_deg and lon_deg must be 1-D of equal length, got {lat.shape} and {lon.shape}")
    ok = np.flatnonzero(np.isfinite(lat) & np.isfinite(lon))
    if ok.size < 3:
        return ok.astype(np.int64)
    x, y = local_xy_m(lat[ok], lon[ok], stride=1)
    # a third coordinate carries the index through the simplification
    line = shapely.LineString(np.column_stack((x, y, np.arange(ok.size, dtype=np.float64))))
    kept = shapely.get_coordinates(shapely.simplify(line, tolerance_m, preserve_topology=False), include_z=True)
    return ok[np.rint(kept[:, 2]).astype(np.int64)]
