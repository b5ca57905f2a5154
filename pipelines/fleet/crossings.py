"""Geofence crossings: every pass of a GPS track through a junction border (thesis §2.3.3).

"The GPS history of all trips is then explored for any trace that falls within the boundary. The time and
date of any detected crossing is recorded in a log. The distance between the first GPS position logged
inside the border and each of the entry points is measured, and the smallest distance corresponds to the
entry point used. Similarly ... the last GPS position inside the border ... and all exit points" (§2.3.3).

Matching is vectorised: a sparse grid of the cells that the borders touch rejects almost every fix with one
sorted-array look-up (on a 1 s coarse subsample of 20 Hz frames, refined where membership changes), the few
candidates are tested against the border polygons with a shapely 2 ``STRtree`` bulk query, passes are runs
of consecutive inside fixes, and the gate distances are pyproj geodesic distances (WGS84 ellipsoid)
computed for all (pass, gate) pairs at once. Build a :class:`GeofenceIndex`
once and call :meth:`GeofenceIndex.match` for every new trip as it is processed.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt
import pandas as pd
import shapely
from pyproj import Geod

from pipelines.columns import LAT_DEG, LON_DEG, T_S
from pipelines.fleet.geofences import GateRole, Geofence, GeofenceError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_GEOD = Geod(ellps="WGS84")

#: Columns of the crossing log returned by :meth:`GeofenceIndex.match` (plus any ``meta`` columns).
CROSSING_COLUMNS: tuple[str, ...] = (
    "geofence_id",
    "entry_gate",
    "exit_gate",
    "entry_t_s",
    "exit_t_s",
    "duration_s",
    "entry_lat_deg",
    "entry_lon_deg",
    "exit_lat_deg",
    "exit_lon_deg",
    "entry_gate_distance_m",
    "exit_gate_distance_m",
    "i_entry",
    "i_exit",
    "n_fixes",
    "complete",
    "bridged_gap_s",
)


class GateRule(StrEnum):
    """How the entry/exit gate of a pass is chosen.

    ``FIRST_LAST_FIX`` is the thesis's rule (§2.3.3): the gate nearest to the first (last) fix inside the
    border. ``CLOSEST_APPROACH`` (Haulwise's default) takes the gate the track passes closest to between the
    first fix and the fix nearest the geofence centre (for the exit: between that fix and the last fix); of
    gates passed about equally close (``pass_tolerance_m``), the entry passed last / the exit passed first. It
    agrees with the thesis rule whenever the track crosses the border at its arm's end, and stays right when
    a track enters an arm corridor from the side or where two arms run close together at the border.
    """

    FIRST_LAST_FIX = "first_last_fix"
    CLOSEST_APPROACH = "closest_approach"


class CrossingInputError(ValueError):
    """Bad track arrays or matcher parameters."""


@dataclass(frozen=True)
class Track:
    """One trip's GPS track for batch matching.

    Attributes
    ----------
    t_s : fix times, non-decreasing [s]
    lat_deg, lon_deg : WGS84 fixes [deg]; NaN where there is no fix
    meta : constant columns added to every crossing of this track (``trip_id``, ``driver``, ``truck``,
        ``mass_kg`` …)
    """

    t_s: FloatArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    meta: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class GeofenceIndex:
    """Pre-built spatial index over a set of geofences for fast crossing detection.

    Build with :func:`build_index`. Attributes are read-only arrays; the object holds no mutable state.
    """

    geofences: tuple[Geofence, ...]
    tree: shapely.STRtree
    lon0_deg: float
    lat0_deg: float
    cell_deg: float
    cell_keys: IntArray  # sorted keys ``iy * nx + ix`` of the grid cells touched by some border
    nx: int
    max_gap_s: float
    merge_gap_s: float
    bridge_gap_s: float
    gate_rule: GateRule = GateRule.CLOSEST_APPROACH
    centre_lat_deg: FloatArray = field(default_factory=lambda: np.zeros(0))
    centre_lon_deg: FloatArray = field(default_factory=lambda: np.zeros(0))
    coarse_dt_s: float = 1.0
    gate_tables: Mapping[GateRole, GateTable] = field(default_factory=dict)
    pass_tolerance_m: float = 0.0
    min_core_s: float = 2.0

    def match(
        self,
        t_s: npt.ArrayLike,
        lat_deg: npt.ArrayLike,
        lon_deg: npt.ArrayLike,
        meta: Mapping[str, object] | None = None,
    ) -> pd.DataFrame:
        """All crossings of one track through the indexed geofences (thesis §2.3.3).

        A *pass* is a run of consecutive fixes inside a border; runs separated by less than
        ``merge_gap_s`` of time (GPS jitter at the border, a dropped fix) are one pass, and so are runs
        separated only by missing data (no fix outside in between) for up to ``bridge_gap_s`` — a logger
        outage while queueing or delivering inside the border does not split the pass (``bridged_gap_s``
        reports the time bridged). When the geofence
        has a ``core``, a pass counts only if its fixes are inside the core for ``min_core_s``. The entry (exit) gate
        is the entry (exit) gate nearest, by geodesic distance, to the first (last) fix inside.

        Parameters
        ----------
        t_s : fix times [s], non-decreasing
        lat_deg, lon_deg : WGS84 fixes [deg], same length; NaN fixes are ignored
        meta : constant columns to add (``trip_id``, ``driver``, ``truck``, ``mass_kg`` …)

        Returns
        -------
        DataFrame with :data:`CROSSING_COLUMNS` (+ meta), sorted by ``entry_t_s``. ``complete`` is False when
        the pass starts or ends at the track's end or at a data gap longer than ``max_gap_s`` (entry or
        exit then unknown). ``i_entry``/``i_exit`` index the input arrays. Empty (with the columns) when
        nothing is crossed.

        Raises
        ------
        CrossingInputError
            for arrays of different lengths or decreasing times.
        """
        t = np.asarray(t_s, dtype=float)
        lat = np.asarray(lat_deg, dtype=float)
        lon = np.asarray(lon_deg, dtype=float)
        if not (t.ndim == lat.ndim == lon.ndim == 1 and t.shape == lat.shape == lon.shape):
            raise CrossingInputError(
                f"t_s, lat_deg, lon_deg must be 1-D of equal length, got shapes {t.shape}, {lat.shape}, {lon.shape}"
            )
        if t.size > 1 and np.any(np.diff(t) < 0):
            k = int(np.argmax(np.diff(t) < 0))
            raise CrossingInputError(f"t_s must be non-decreasing, but t_s[{k + 1}] = {t[k + 1]} < t_s[{k}] = {t[k]}")
        meta = dict(meta or {})
        fix, g_idx = self._inside_pairs(t, lat, lon)
        if fix.size == 0:
            return _empty(meta)
        order = np.lexsort((fix, g_idx))
        fix, g_idx = fix[order], g_idx[order]
        # runs: a new run when the geofence changes, or when consecutive inside fixes are more than merge_gap_s
        # apart with a fix outside in between (an excursion) or with a data gap longer than bridge_gap_s
        n_finite = np.r_[0, np.cumsum(np.isfinite(lat) & np.isfinite(lon))]
        dt = t[fix[1:]] - t[fix[:-1]]
        between = n_finite[fix[1:]] - n_finite[fix[:-1] + 1]  # finite fixes strictly between (outside)
        long_gap = dt > self.merge_gap_s
        new = np.ones(fix.size, dtype=bool)
        new[1:] = (g_idx[1:] != g_idx[:-1]) | (long_gap & ((between > 0) | (dt > self.bridge_gap_s)))
        bridged = np.r_[0.0, np.where(long_gap & ~new[1:], dt, 0.0)]
        starts = np.flatnonzero(new)
        ends = np.append(starts[1:], fix.size) - 1
        run_g = g_idx[starts]
        # core test (vectorised per geofence with a core)
        in_core = np.ones(fix.size, dtype=bool)
        for g in np.unique(run_g):
            core = self.geofences[g].core
            if core is not None:
                sel = g_idx == g
                in_core[sel] = shapely.intersects_xy(core, lon[fix[sel]], lat[fix[sel]])
        # the pass must stay in the core for min_core_s (a road skirting the ring within GPS noise does not)
        t_fix = t[fix]
        t_first = np.minimum.reduceat(np.where(in_core, t_fix, np.inf), starts)
        t_last = np.maximum.reduceat(np.where(in_core, t_fix, -np.inf), starts)
        has_core = np.array([self.geofences[g].core is not None for g in run_g])
        keep = np.logical_or.reduceat(in_core, starts) & (~has_core | (t_last - t_first >= self.min_core_s))
        run_bridged = np.add.reduceat(bridged, starts)[keep]
        keep_elem = keep[np.cumsum(new) - 1]
        starts, ends, run_g = starts[keep], ends[keep], run_g[keep]
        if starts.size == 0:
            return _empty(meta)
        i_in, i_out = fix[starts], fix[ends]
        n_fixes = i_out - i_in + 1  # samples spanned (the search may skip samples inside a pass)
        complete = self._complete(t, lat, i_in, i_out)
        runs = np.arange(starts.size)
        if self.gate_rule == GateRule.FIRST_LAST_FIX:
            entry_sel, exit_sel = (i_in, runs), (i_out, runs)
        else:
            # split each pass at its fix closest to the geofence centre (local equirectangular metric)
            lat_c, lon_c = self.centre_lat_deg[run_g], self.centre_lon_deg[run_g]
            n_members = ends - starts + 1
            run_of_fix = np.repeat(np.arange(starts.size), n_members)
            members = fix[keep_elem]
            dx = (lon[members] - lon_c[run_of_fix]) * np.cos(np.radians(lat_c[run_of_fix]))
            dy = lat[members] - lat_c[run_of_fix]
            r2 = dx * dx + dy * dy
            off = np.r_[0, np.cumsum(n_members)[:-1]]
            r2_min = np.minimum.reduceat(r2, off)
            hit = np.flatnonzero(r2 == np.repeat(r2_min, n_members))
            _, first = np.unique(run_of_fix[hit], return_index=True)
            i_mid = members[hit[first]]
            before = members <= i_mid[run_of_fix]
            after = members >= i_mid[run_of_fix]
            entry_sel = (members[before], run_of_fix[before])
            exit_sel = (members[after], run_of_fix[after])
        entry_gate, entry_d = self._nearest_gates(run_g, *entry_sel, lat, lon, GateRole.ENTRY)
        exit_gate, exit_d = self._nearest_gates(run_g, *exit_sel, lat, lon, GateRole.EXIT)
        df = pd.DataFrame(
            {
                "geofence_id": [self.geofences[g].geofence_id for g in run_g],
                "entry_gate": entry_gate,
                "exit_gate": exit_gate,
                "entry_t_s": t[i_in],
                "exit_t_s": t[i_out],
                "duration_s": t[i_out] - t[i_in],
                "entry_lat_deg": lat[i_in],
                "entry_lon_deg": lon[i_in],
                "exit_lat_deg": lat[i_out],
                "exit_lon_deg": lon[i_out],
                "entry_gate_distance_m": entry_d,
                "exit_gate_distance_m": exit_d,
                "i_entry": i_in.astype(np.int64),
                "i_exit": i_out.astype(np.int64),
                "n_fixes": n_fixes.astype(np.int64),
                "complete": complete,
                "bridged_gap_s": run_bridged,
            }
        )
        for key, value in meta.items():
            df[key] = value
        return df.sort_values(["entry_t_s", "geofence_id"], kind="stable").reset_index(drop=True)

    def match_frame(self, frame: pd.DataFrame, **meta: object) -> pd.DataFrame:
        """:meth:`match` on a 20 Hz trip frame (columns ``t_s``, ``lat_deg``, ``lon_deg``, :mod:`pipelines.columns`)."""
        missing = [c for c in (T_S, LAT_DEG, LON_DEG) if c not in frame.columns]
        if missing:
            raise CrossingInputError(f"trip frame lacks column(s) {missing}; expected {T_S}, {LAT_DEG}, {LON_DEG}")
        return self.match(
            frame[T_S].to_numpy(float), frame[LAT_DEG].to_numpy(float), frame[LON_DEG].to_numpy(float), meta
        )

    def match_tracks(self, tracks: Iterable[Track]) -> pd.DataFrame:
        """Crossing log of many tracks: the concatenation of :meth:`match` over ``tracks``."""
        parts = [self.match(tr.t_s, tr.lat_deg, tr.lon_deg, tr.meta) for tr in tracks]
        parts = [p for p in parts if len(p)]
        if not parts:
            return _empty({})
        return pd.concat(parts, ignore_index=True)

    # ------------------------------------------------------------------ internals
    def _candidates(self, lat: FloatArray, lon: FloatArray) -> IntArray:
        """Indices of fixes in a grid cell that some border touches (one ``searchsorted`` on the cell keys)."""
        with np.errstate(invalid="ignore"):
            fx = np.floor((lon - self.lon0_deg) * (1.0 / self.cell_deg))
            fy = np.floor((lat - self.lat0_deg) * (1.0 / self.cell_deg))
            ok = (fx >= 0) & (fx < self.nx) & (fy >= 0)  # False for NaN
        idx = np.flatnonzero(ok)
        key = fy[idx].astype(np.int64) * self.nx + fx[idx].astype(np.int64)
        pos = np.minimum(np.searchsorted(self.cell_keys, key), self.cell_keys.size - 1)
        return idx[self.cell_keys[pos] == key]

    def _inside(self, idx: IntArray, lat: FloatArray, lon: FloatArray) -> tuple[IntArray, IntArray]:
        """(fix, geofence) pairs with fix ``idx[k]`` inside that geofence's border (grid, then STRtree)."""
        c = idx[self._candidates(lat[idx], lon[idx])]
        if c.size == 0:
            return c.astype(np.int64), c.astype(np.int64)
        hit, g = self.tree.query(shapely.points(lon[c], lat[c]), predicate="intersects")
        return c[hit].astype(np.int64), g.astype(np.int64)

    def _inside_pairs(self, t: FloatArray, lat: FloatArray, lon: FloatArray) -> tuple[IntArray, IntArray]:
        """(fix, geofence) inside pairs: on a ``coarse_dt_s`` subsample, at full rate where membership changes.

        A 20 Hz trip frame interpolates 1 Hz phone GPS. Testing every ``step``-th fix, then every fix between
        two coarse fixes whose geofence membership differs, finds every pass lasting longer than
        ``coarse_dt_s`` with its first and last inside fixes (entry/exit times) at full time resolution;
        inside a pass the coarse fixes suffice (gaps shorter than ``merge_gap_s`` are merged anyway).
        """
        n = t.size
        step = 1
        if self.coarse_dt_s > 0 and n > 2:
            dt = np.diff(t[: min(n, 4001)])
            dt_med = float(np.median(dt)) if dt.size else 0.0
            if dt_med > 0:
                step = max(1, round(self.coarse_dt_s / dt_med))
        if step == 1:
            return self._inside(np.arange(n), lat, lon)
        coarse = np.arange(0, n, step)
        fix_c, g_c = self._inside(coarse, lat, lon)
        if fix_c.size == 0:
            return fix_c, g_c
        # membership key per coarse fix (which geofences it is in; a sum-and-count signature); 0 = none
        pos = fix_c // step
        n_in = np.bincount(pos, minlength=coarse.size)
        key = np.bincount(pos, weights=g_c + 1.0, minlength=coarse.size) * (len(self.geofences) + 1) + n_in
        lo = coarse[np.flatnonzero(key[1:] != key[:-1])]  # membership changes between lo and lo + step
        win = (lo[:, None] + np.arange(1, step)[None, :]).ravel()
        fix_f, g_f = self._inside(win[win < n], lat, lon)
        return np.concatenate([fix_c, fix_f]), np.concatenate([g_c, g_f])

    def _complete(self, t: FloatArray, lat: FloatArray, i_in: IntArray, i_out: IntArray) -> npt.NDArray[np.bool_]:
        finite = np.flatnonzero(np.isfinite(lat))
        pos_in = np.searchsorted(finite, i_in)  # position of i_in among finite fixes
        pos_out = np.searchsorted(finite, i_out)
        has_prev = pos_in > 0
        has_next = pos_out < finite.size - 1
        prev = finite[np.maximum(pos_in - 1, 0)]
        nxt = finite[np.minimum(pos_out + 1, finite.size - 1)]
        ok_prev = has_prev & (t[i_in] - t[prev] <= self.max_gap_s)
        ok_next = has_next & (t[nxt] - t[i_out] <= self.max_gap_s)
        return ok_prev & ok_next

    def _nearest_gates(
        self, run_g: IntArray, mem_fix: IntArray, mem_run: IntArray, lat: FloatArray, lon: FloatArray, role: GateRole
    ) -> tuple[list[str], FloatArray]:
        """Per run: the ``role`` gate with the smallest geodesic distance to any of the run's member fixes.

        ``mem_fix``/``mem_run`` list the fixes considered (sorted by run, ≥ 1 per run). All (run, gate, fix)
        triples are built as flat arrays, ordered so that each (run, gate) block is contiguous. Within a
        block the closest fix is found with a local equirectangular distance (an argmin over fixes metres
        apart); the geodesic distance (pyproj, WGS84) of that fix to the gate then decides between the
        gates and is the reported distance.
        """
        tab = self.gate_tables[role]
        n_gate = tab.count[run_g]
        n_fix = np.bincount(mem_run, minlength=run_g.size).astype(np.int64)
        mem_off = np.cumsum(n_fix) - n_fix
        n_pair = n_gate * n_fix
        run_of_pair = np.repeat(np.arange(run_g.size), n_pair)
        k = np.arange(run_of_pair.size) - np.repeat(np.cumsum(n_pair) - n_pair, n_pair)
        gate_k = k // n_fix[run_of_pair]
        fix_k = mem_fix[mem_off[run_of_pair] + k % n_fix[run_of_pair]]
        gidx = tab.start[run_g[run_of_pair]] + gate_k
        glat, glon = tab.lat_deg[gidx], tab.lon_deg[gidx]
        dx = (lon[fix_k] - glon) * np.cos(np.radians(glat))
        dy = lat[fix_k] - glat
        r2 = dx * dx + dy * dy
        is_start = np.r_[True, (np.diff(run_of_pair) != 0) | (np.diff(gate_k) != 0)]
        block = np.flatnonzero(is_start)
        block_of_pair = np.cumsum(is_start) - 1
        r2_min = np.minimum.reduceat(r2, block)
        cand = np.flatnonzero(r2 == r2_min[block_of_pair])
        _, first = np.unique(block_of_pair[cand], return_index=True)
        best_pair = cand[first]  # closest fix of each (run, gate) block
        _, _, d = _GEOD.inv(lon[fix_k[best_pair]], lat[fix_k[best_pair]], glon[best_pair], glat[best_pair])
        d_gate = np.asarray(d, dtype=float)
        run_of_block = run_of_pair[block]
        first_block = np.flatnonzero(np.r_[True, np.diff(run_of_block) != 0])
        d_min = np.minimum.reduceat(d_gate, first_block)
        # gates the track passed (within pass_tolerance_m of the closest): for an entry the one passed last
        # before the ring, for an exit the one passed first after it (arms sharing a road further out)
        passed = np.flatnonzero(
            d_gate <= d_min[np.searchsorted(first_block, np.arange(block.size), "right") - 1] + self.pass_tolerance_m
        )
        when = fix_k[best_pair][passed].astype(float) * (-1.0 if role == GateRole.ENTRY else 1.0)
        order = passed[np.lexsort((d_gate[passed], when, run_of_block[passed]))]
        _, first = np.unique(run_of_block[order], return_index=True)
        chosen = order[first]
        return [tab.names[i] for i in gidx[block[chosen]]], d_gate[chosen]


@dataclass(frozen=True)
class GateTable:
    """All gates of one role of the indexed geofences as flat arrays (geofence ``g`` owns
    ``start[g] : start[g] + count[g]``)."""

    lat_deg: FloatArray
    lon_deg: FloatArray
    start: IntArray
    count: IntArray
    names: tuple[str, ...]

    @classmethod
    def build(cls, geofences: tuple[Geofence, ...], role: GateRole) -> GateTable:
        """Flatten the ``role`` gates of ``geofences``."""
        gates = [[g for g in gf.gates if g.role == role] for gf in geofences]
        count = np.array([len(g) for g in gates], dtype=np.int64)
        flat = [g for gs in gates for g in gs]
        return cls(
            np.array([g.lat_deg for g in flat]),
            np.array([g.lon_deg for g in flat]),
            np.cumsum(count) - count,
            count,
            tuple(g.name for g in flat),
        )


def _empty(meta: Mapping[str, object]) -> pd.DataFrame:
    df = pd.DataFrame({c: pd.Series(dtype=float) for c in CROSSING_COLUMNS})
    df = df.astype(
        {
            "geofence_id": object,
            "entry_gate": object,
            "exit_gate": object,
            "i_entry": np.int64,
            "i_exit": np.int64,
            "n_fixes": np.int64,
            "complete": bool,
            "bridged_gap_s": float,
        }
    )
    for k in meta:
        df[k] = pd.Series(dtype=object)
    return df


def build_index(
    geofences: Iterable[Geofence],
    *,
    cell_deg: float | None = None,
    max_gap_s: float = 5.0,
    merge_gap_s: float = 3.0,
    bridge_gap_s: float = 600.0,
    gate_rule: GateRule = GateRule.CLOSEST_APPROACH,
    coarse_dt_s: float = 1.0,
    pass_tolerance_m: float = 0.0,
    min_core_s: float = 2.0,
) -> GeofenceIndex:
    """Index ``geofences`` for :meth:`GeofenceIndex.match`.

    Parameters
    ----------
    geofences : the borders to match against
    cell_deg : prefilter grid cell size [deg]; default: a quarter of the median border extent (a pure spatial
        hash — exact polygon tests follow — so no distance threshold depends on it)
    max_gap_s : a pass is ``complete`` only if a fix outside precedes and follows it within this time [s]
    merge_gap_s : inside fixes further apart in time than this, with a fix outside in between, start a new
        pass [s]
    bridge_gap_s : inside fixes separated only by missing data stay one pass up to this gap [s]
    gate_rule : :class:`GateRule` (``FIRST_LAST_FIX`` is exactly the thesis's rule)
    min_core_s : for geofences with a core, a pass counts only if its fixes stay in the core (first to last
        fix inside it) for at least this long [s]: a road skirting the ring within GPS noise is no crossing
    pass_tolerance_m : with ``CLOSEST_APPROACH``, gates passed within this distance of the closest one count as
        passed; the entry is the one passed last before the ring, the exit the one passed first after it [m]
    coarse_dt_s : subsample interval of the coarse-to-fine search [s] (the 1 Hz phone GPS rate; 0 tests every
        fix). Passes shorter than this can be missed; they are not junction manoeuvres.

    Raises
    ------
    GeofenceError
        for an empty set or duplicate ids.
    CrossingInputError
        for non-positive parameters.
    """
    gfs = tuple(geofences)
    if not gfs:
        raise GeofenceError("build_index needs at least one geofence, got none")
    ids = [g.geofence_id for g in gfs]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise GeofenceError(f"duplicate geofence ids {dup}; expected unique geofence_id values")
    for nm, v in (("max_gap_s", max_gap_s), ("merge_gap_s", merge_gap_s), ("bridge_gap_s", bridge_gap_s)):
        if not v > 0:
            raise CrossingInputError(f"{nm} must be > 0 [s], got {v!r}")
    if not coarse_dt_s >= 0:
        raise CrossingInputError(f"coarse_dt_s must be >= 0 [s], got {coarse_dt_s!r}")
    borders = np.array([g.border for g in gfs], dtype=object)
    bounds = shapely.bounds(borders)  # (n, 4): minx, miny, maxx, maxy
    if cell_deg is None:
        cell_deg = 0.25 * float(np.median(np.maximum(bounds[:, 2] - bounds[:, 0], bounds[:, 3] - bounds[:, 1])))
    if not cell_deg > 0:
        raise CrossingInputError(f"cell_deg must be > 0, got {cell_deg!r}")
    lon0, lat0 = float(bounds[:, 0].min()), float(bounds[:, 1].min())
    nx = int((float(bounds[:, 2].max()) - lon0) / cell_deg) + 2
    ix0 = np.floor((bounds[:, 0] - lon0) / cell_deg).astype(np.int64)
    ix1 = np.floor((bounds[:, 2] - lon0) / cell_deg).astype(np.int64)
    iy0 = np.floor((bounds[:, 1] - lat0) / cell_deg).astype(np.int64)
    iy1 = np.floor((bounds[:, 3] - lat0) / cell_deg).astype(np.int64)
    keys = []
    for g, a, b, c, d in zip(borders, ix0, ix1, iy0, iy1, strict=True):  # per geofence, not per sample
        # keep only the cells of the bounding box that the border really touches
        gx, gy = np.meshgrid(np.arange(a, b + 1), np.arange(c, d + 1))
        boxes = shapely.box(
            lon0 + gx * cell_deg, lat0 + gy * cell_deg, lon0 + (gx + 1) * cell_deg, lat0 + (gy + 1) * cell_deg
        )
        touched = shapely.intersects(boxes, g)
        keys.append(gy[touched] * nx + gx[touched])
    cell_keys = np.unique(np.concatenate(keys))
    return GeofenceIndex(
        gfs,
        shapely.STRtree(borders),
        lon0,
        lat0,
        float(cell_deg),
        cell_keys,
        nx,
        float(max_gap_s),
        float(merge_gap_s),
        float(bridge_gap_s),
        GateRule(gate_rule),
        np.array([g.centre_lat_deg for g in gfs]),
        np.array([g.centre_lon_deg for g in gfs]),
        float(coarse_dt_s),
        {role: GateTable.build(gfs, role) for role in GateRole},
        float(pass_tolerance_m),
        float(min_core_s),
    )


def find_crossings(
    t_s: npt.ArrayLike,
    lat_deg: npt.ArrayLike,
    lon_deg: npt.ArrayLike,
    geofences: Iterable[Geofence],
    *,
    gate_rule: GateRule = GateRule.CLOSEST_APPROACH,
    **meta: object,
) -> pd.DataFrame:
    """One-shot convenience: :func:`build_index` then :meth:`GeofenceIndex.match` (thesis §2.3.3)."""
    return build_index(geofences, gate_rule=gate_rule).match(t_s, lat_deg, lon_deg, meta)
