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

import numba
import numpy as np
import numpy.typing as npt
import pandas as pd
import shapely
from pyproj import Geod

from pipelines.columns import LAT_DEG, LON_DEG, T_S
from pipelines.fleet.geofences import GateRole, Geofence, GeofenceError, RoadKind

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

    ``MATCHED_ARM`` (the default) reads the gates off the map-matched track where the geofence has its roads
    (:attr:`~pipelines.fleet.geofences.Geofence.roads`, OSM imports): the entry is the arm the track was on
    when it joined the ring, the exit the arm it left the ring on, however the track reached that arm (a
    side road joining the arm inside the border, a pass entering the corridor from the side). Where the
    geofence has no roads, or the matched track joins the ring from no arm, it falls back to
    ``CLOSEST_APPROACH``.
    """

    FIRST_LAST_FIX = "first_last_fix"
    CLOSEST_APPROACH = "closest_approach"
    MATCHED_ARM = "matched_arm"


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
    road_models: tuple[RoadModel | None, ...] = ()
    match_sigma_m: float = 5.0
    border_rings: tuple[FloatArray, ...] = ()  # exterior (lon, lat) of each border, for the border times
    # per touched cell (same order as ``cell_keys``) the geofences whose border touches it, as CSR:
    # ``cell_gids[cell_ptr[k]:cell_ptr[k + 1]]`` for cell ``cell_keys[k]``
    cell_ptr: IntArray = field(default_factory=lambda: np.zeros(1, dtype=np.int64))
    cell_gids: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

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
        has a ``core``, a pass counts only if its fixes are inside the core for ``min_core_s``. When it has its
        roads (OSM imports), a pass counts only if its track, map-matched on them (:class:`RoadModel`), uses
        the ring: a street passing the ring within GPS noise, or turning off an arm before the ring, is no
        crossing. The gates follow ``gate_rule`` (:class:`GateRule`).

        Parameters
        ----------
        t_s : fix times [s], non-decreasing
        lat_deg, lon_deg : WGS84 fixes [deg], same length; NaN fixes are ignored
        meta : constant columns to add (``trip_id``, ``driver``, ``truck``, ``mass_kg`` …)

        Returns
        -------
        DataFrame with :data:`CROSSING_COLUMNS` (+ meta), sorted by ``entry_t_s``. ``complete`` is False when
        the pass starts or ends at the track's end or at a data gap longer than ``max_gap_s`` (entry or
        exit then unknown). ``entry_t_s``/``exit_t_s`` are when the track crosses the border: where the track,
        drawn as straight segments between fixes, first enters it before the first fix inside (last leaves it
        after the last fix inside), linear in time along the segment — a 1 Hz track's entry is not up to a
        second late, nor a second or two late where the track grazes a border corner between fixes; the
        first (last) inside fix's time where no fix outside lies within ``max_gap_s``. ``entry_lat_deg`` …
        and ``i_entry``/``i_exit`` are the first and last fixes inside (indices into the input arrays). Empty
        (with the columns) when nothing is crossed.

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
            b = int(np.argmax(np.diff(t) < 0))
            raise CrossingInputError(f"t_s must be non-decreasing, but t_s[{b + 1}] = {t[b + 1]} < t_s[{b}] = {t[b]}")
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
        # the ring-way rule: where the geofence has its roads, the map-matched track must use the ring
        matched = np.full((starts.size, 2), None, dtype=object)  # (entry arm gate, exit arm gate) per run
        if self.road_models:
            stride = _stride(t, _MATCH_DT_S)
            for r in np.flatnonzero(keep):
                model = self.road_models[run_g[r]]
                if model is None:
                    continue
                i0, i1 = fix[starts[r]], fix[ends[r]]
                idx = np.r_[np.arange(i0, i1, stride), i1]
                idx = idx[np.isfinite(lat[idx]) & np.isfinite(lon[idx])]
                m = model.match(lat[idx], lon[idx], self.match_sigma_m)
                if m is None:
                    keep[r] = False
                else:
                    matched[r] = m
        matched = matched[keep]
        run_bridged = np.add.reduceat(bridged, starts)[keep]
        keep_elem = keep[np.cumsum(new) - 1]
        starts, ends, run_g = starts[keep], ends[keep], run_g[keep]
        if starts.size == 0:
            return _empty(meta)
        i_in, i_out = fix[starts], fix[ends]
        n_fixes = i_out - i_in + 1  # samples spanned (the search may skip samples inside a pass)
        complete = self._complete(t, lat, i_in, i_out)
        t_in, t_out = self._border_times(t, lat, lon, run_g, i_in, i_out)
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
        if self.gate_rule == GateRule.MATCHED_ARM:
            for col, role, gate, dist, (sel_fix, sel_run) in (
                (0, GateRole.ENTRY, entry_gate, entry_d, entry_sel),
                (1, GateRole.EXIT, exit_gate, exit_d, exit_sel),
            ):
                for r in np.flatnonzero(matched[:, col] != None):  # noqa: E711 (object array)
                    name = str(matched[r, col])
                    if name == gate[r]:
                        continue
                    d = self._gate_distance(int(run_g[r]), name, sel_fix[sel_run == r], lat, lon, role)
                    # a gate the track passed through (within 2σ) stands against a matched arm whose gate it
                    # did not pass: the map decides where the track passed no gate (joined an arm inside)
                    if not (d > 2.0 * self.match_sigma_m >= dist[r]):
                        gate[r], dist[r] = name, d
        df = pd.DataFrame(
            {
                "geofence_id": [self.geofences[g].geofence_id for g in run_g],
                "entry_gate": entry_gate,
                "exit_gate": exit_gate,
                "entry_t_s": t_in,
                "exit_t_s": t_out,
                "duration_s": t_out - t_in,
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
    def _candidates(self, lat: FloatArray, lon: FloatArray) -> tuple[IntArray, IntArray]:
        """Fixes in a grid cell that some border touches, and that cell's position in ``cell_keys``.

        One ``searchsorted`` on the sorted cell keys.
        """
        with np.errstate(invalid="ignore"):
            fx = np.floor((lon - self.lon0_deg) * (1.0 / self.cell_deg))
            fy = np.floor((lat - self.lat0_deg) * (1.0 / self.cell_deg))
            ok = (fx >= 0) & (fx < self.nx) & (fy >= 0)  # False for NaN
        idx = np.flatnonzero(ok)
        key = fy[idx].astype(np.int64) * self.nx + fx[idx].astype(np.int64)
        pos = np.minimum(np.searchsorted(self.cell_keys, key), self.cell_keys.size - 1)
        hit = self.cell_keys[pos] == key
        return idx[hit], pos[hit]

    def _inside(self, idx: IntArray, lat: FloatArray, lon: FloatArray) -> tuple[IntArray, IntArray]:
        """(fix, geofence) pairs with fix ``idx[k]`` inside that geofence's border.

        The grid gives each candidate fix the geofences whose border touches its cell; each of those
        geofences then tests its own fixes with ``shapely.intersects_xy`` on its prepared border (no point
        geometries are made: building them cost more than the polygon tests).
        """
        c_local, pos = self._candidates(lat[idx], lon[idx])
        c = idx[c_local]
        if c.size == 0:
            return c.astype(np.int64), c.astype(np.int64)
        start = self.cell_ptr[pos]
        count = self.cell_ptr[pos + 1] - start
        fix = np.repeat(c, count)
        first = np.cumsum(count) - count
        gid = self.cell_gids[np.repeat(start - first, count) + np.arange(fix.size)]
        order = np.argsort(gid, kind="stable")
        fix, gid = fix[order], gid[order]
        bounds = np.flatnonzero(np.diff(gid)) + 1
        keep = np.zeros(fix.size, dtype=bool)
        for a, b in zip(np.r_[0, bounds], np.r_[bounds, fix.size], strict=True):
            f = fix[a:b]
            keep[a:b] = shapely.intersects_xy(self.geofences[int(gid[a])].border, lon[f], lat[f])
        return fix[keep].astype(np.int64), gid[keep].astype(np.int64)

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

    def _border_times(
        self, t: FloatArray, lat: FloatArray, lon: FloatArray, run_g: IntArray, i_in: IntArray, i_out: IntArray
    ) -> tuple[FloatArray, FloatArray]:
        """When the track crosses the border: on the straight segments between consecutive finite fixes, the
        earliest crossing of the run of border-touching segments that ends at the first fix inside (entry),
        the latest of the run that starts at the last fix inside (exit), within ``max_gap_s`` of that fix;
        linear in time along a segment. The fix's own time where no fix outside lies within ``max_gap_s``."""
        finite = np.flatnonzero(np.isfinite(lat) & np.isfinite(lon))
        t_in, t_out = t[i_in].astype(float), t[i_out].astype(float)
        for r in range(i_in.size):
            border = self.geofences[run_g[r]].border
            ring = self.border_rings[run_g[r]]
            for inside, step, out in ((int(i_in[r]), -1, t_in), (int(i_out[r]), 1, t_out)):
                pos, k = int(np.searchsorted(finite, inside)), inside
                while 0 <= pos + step < finite.size:
                    j = int(finite[pos + step])
                    if abs(t[j] - t[inside]) > self.max_gap_s:
                        break  # too far back in time
                    if lon[j] != lon[k] or lat[j] != lat[k]:
                        # the last point where the segment from the inner fix outwards meets the border
                        u = _last_border_hit(lon[k], lat[k], lon[j], lat[j], ring)
                        if u < 0 or shapely.intersects_xy(border, lon[j], lat[j]):
                            break  # no crossing on it, or into another pass through this border
                        out[r] = t[k] + u * (t[j] - t[k])
                    k, pos = j, pos + step
        return t_in, t_out

    def _gate_distance(
        self, g: int, name: str, fixes: IntArray, lat: FloatArray, lon: FloatArray, role: GateRole
    ) -> float:
        """Geodesic distance [m] from gate ``name`` of geofence ``g`` to the nearest of ``fixes``."""
        tab = self.gate_tables[role]
        k = int(tab.start[g]) + tab.names[tab.start[g] : tab.start[g] + tab.count[g]].index(name)
        glat, glon = float(tab.lat_deg[k]), float(tab.lon_deg[k])
        dx = (lon[fixes] - glon) * np.cos(np.radians(glat))
        best = int(fixes[np.argmin(dx * dx + (lat[fixes] - glat) ** 2)])
        return float(_GEOD.inv(lon[best], lat[best], glon, glat)[2])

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


#: map-matching: one matched fix per this interval [s] (the 20 Hz frame interpolates 1 Hz GPS)
_MATCH_DT_S = 1.0
#: roads closer than this share a node [m] (OSM ways meet at common nodes: distance 0 up to rounding)
_TOUCH_M = 0.5
#: cost of changing road between consecutive matched fixes (negative log-probability; emission is d²/2σ²)
_SWITCH_COST = 2.0
#: emission distances are capped at this many σ (d²/2σ² ≤ 4.5)
_EMIT_CAP = 3.0
#: a change of road happens where the roads meet: the fix within this of their shared node(s) [m]
_LINK_REACH_M = 15.0
#: cost per fix of moving along an arm against its state's direction (vs d²/2σ² ≈ 0.5 at d = σ)
_WRONG_WAY_COST = 3.0
#: a fix moves along a road only when the track advances at least this between its neighbours [m]
_MOVING_M = 1.0
_RING, _INBOUND, _OUTBOUND, _ROAD = 0, 1, 2, 3


@dataclass(frozen=True)
class RoadModel:
    """The roads of one geofence as the states of a small hidden-Markov map matcher.

    States: the ring (all its ways), each arm *inbound* (towards the ring; arms with an entry gate) and
    *outbound* (arms with an exit gate), and every other road inside the border. A matched track may stay on
    a road, or change to a road it meets, where it meets it (the fix within ``_LINK_REACH_M`` of the shared
    node): inbound arm → ring → outbound arm, arm ↔ road, road ↔ road, road ↔ ring. It may not go from an
    arm straight onto another arm, or from the ring back onto an inbound arm. Emission cost is d²/2σ² for the
    distance d (capped at 3σ) of a fix to the road, plus ``_WRONG_WAY_COST`` where the track moves along an arm
    against its state's direction (towards the ring on an outbound arm, away from it on an inbound one): a dual
    carriageway's two one-way arms a few metres apart are told apart by the way the track moves, not by a
    GPS error of the same size. Coordinates are a local equirectangular frame [m] around the geofence
    centre (a border spans a few hundred metres).
    """

    lat0_deg: float
    lon0_deg: float
    m_per_deg_lat: float
    m_per_deg_lon: float
    lines: tuple[shapely.Geometry, ...]  # per state, metric
    kind: IntArray  # per state: _RING, _INBOUND, _OUTBOUND, _ROAD
    gate: tuple[str | None, ...]  # per state: the arm's entry (inbound) / exit (outbound) gate name
    cost: FloatArray  # (state from, state to) transition cost; inf where not allowed
    link_a: IntArray  # allowed changes of road (off the diagonal): from state, to state,
    link_b: IntArray
    link_at: tuple[shapely.Geometry, ...]  # and where the two roads meet (metric)
    seg: FloatArray  # (segment, [x0, y0, dx, dy]) of all states' lines, grouped by state in state order
    seg_start: IntArray  # first segment of each state
    link_xy: FloatArray  # (point, 2) vertices of the link_at geometries, grouped by link
    link_start: IntArray  # first point of each link

    @classmethod
    def build(cls, g: Geofence) -> RoadModel | None:
        """The model of ``g``'s roads, or None when it has none (or no ring)."""
        rings = [r.line for r in g.roads if r.kind == RoadKind.RING]
        if not rings:
            return None
        lat0, lon0 = g.centre_lat_deg, g.centre_lon_deg
        ky = 111_132.954  # m per degree of latitude (mean)
        kx = ky * float(np.cos(np.radians(lat0)))

        def metric(line: shapely.Geometry) -> shapely.Geometry:
            return shapely.transform(line, lambda c: np.c_[(c[:, 0] - lon0) * kx, (c[:, 1] - lat0) * ky])

        lines: list[shapely.Geometry] = [shapely.union_all([metric(x) for x in rings])]
        kind: list[int] = [_RING]
        gate: list[str | None] = [None]
        for r in g.roads:
            if r.kind == RoadKind.ARM:
                for st, nm in ((_INBOUND, r.entry_name), (_OUTBOUND, r.exit_name)):
                    if nm is not None:
                        lines.append(metric(r.line))
                        kind.append(st)
                        gate.append(nm)
            elif r.kind == RoadKind.ROAD:
                lines.append(metric(r.line))
                kind.append(_ROAD)
                gate.append(None)
        n = len(lines)
        kd = np.array(kind, dtype=np.int64)
        geoms = np.array(lines, dtype=object)
        touch = shapely.distance(geoms[:, None], geoms[None, :]) <= _TOUCH_M
        a, b = kd[:, None], kd[None, :]
        arm_a, arm_b = (a == _INBOUND) | (a == _OUTBOUND), (b == _INBOUND) | (b == _OUTBOUND)
        allowed = touch & (
            ((a == _INBOUND) & (b == _RING))
            | ((a == _RING) & (b == _OUTBOUND))
            | (arm_a & (b == _ROAD))
            | ((a == _ROAD) & (arm_b | (b == _ROAD) | (b == _RING)))
            | ((a == _RING) & (b == _ROAD))
        )
        np.fill_diagonal(allowed, False)
        cost = np.where(allowed, _SWITCH_COST, np.inf)
        cost[np.arange(n), np.arange(n)] = 0.0
        la, lb = np.nonzero(allowed)
        at = tuple(shapely.intersection(geoms[a_].buffer(_TOUCH_M), geoms[b_]) for a_, b_ in zip(la, lb, strict=True))
        segs = []
        for line in lines:
            c = shapely.get_coordinates(line)  # a ring of several ways is a MultiLineString: drop the joins
            parts = shapely.get_parts(line)
            ends = np.cumsum([len(shapely.get_coordinates(q)) for q in parts])[:-1] - 1
            ok = np.ones(len(c) - 1, dtype=bool)
            ok[ends] = False
            segs.append(np.c_[c[:-1], c[1:] - c[:-1]][ok])
        link_pts = [shapely.get_coordinates(x) for x in at]
        return cls(
            lat0,
            lon0,
            ky,
            kx,
            tuple(lines),
            kd,
            tuple(gate),
            cost,
            la.astype(np.int64),
            lb.astype(np.int64),
            at,
            np.concatenate(segs),
            np.cumsum([0] + [len(x) for x in segs[:-1]]).astype(np.int64),
            np.concatenate(link_pts) if link_pts else np.zeros((0, 2)),
            np.cumsum([0] + [len(x) for x in link_pts[:-1]]).astype(np.int64),
        )

    def match(self, lat_deg: FloatArray, lon_deg: FloatArray, sigma_m: float) -> tuple[str | None, str | None] | None:
        """Map-match fixes (in time order) with Viterbi; None if the matched track never uses the ring, else
        the gate names of the arm it joined the ring from and the arm it left on (None where it came from or
        went onto a road that is no arm)."""
        if lat_deg.size == 0:
            return None
        x = (lon_deg - self.lon0_deg) * self.m_per_deg_lon
        y = (lat_deg - self.lat0_deg) * self.m_per_deg_lat
        path = _match_path(
            x,
            y,
            self.seg,
            self.seg_start,
            self.kind,
            self.link_a,
            self.link_b,
            self.link_xy,
            self.link_start,
            sigma_m,
        )
        n = x.size
        on_ring = self.kind[path] == _RING
        if not on_ring.any():
            return None
        first = int(np.argmax(on_ring))
        last = n - 1 - int(np.argmax(on_ring[::-1]))
        entry = self.gate[path[first - 1]] if first > 0 and self.kind[path[first - 1]] == _INBOUND else None
        exit_ = self.gate[path[last + 1]] if last + 1 < n and self.kind[path[last + 1]] == _OUTBOUND else None
        # a track that starts (ends) on the ring — the logger started (stopped) there — came from (left on)
        # the arm whose ring node is nearest its first (last) fix
        if first == 0:
            entry = self._arm_at(_INBOUND, x[0], y[0])
        if last == n - 1:
            exit_ = self._arm_at(_OUTBOUND, x[-1], y[-1])
        return entry, exit_

    def _arm_at(self, kind: int, x: float, y: float) -> str | None:
        """Gate of the ``kind`` arm whose ring end (its line's first point) is nearest (x, y) [m]."""
        st = np.flatnonzero(self.kind == kind)
        if st.size == 0:
            return None
        start = self.seg[self.seg_start[st], :2]
        return self.gate[int(st[np.argmin(np.hypot(start[:, 0] - x, start[:, 1] - y))])]


@numba.njit(cache=True)
def _match_path(
    x: FloatArray,
    y: FloatArray,
    seg: FloatArray,
    seg_start: IntArray,
    kind: IntArray,
    link_a: IntArray,
    link_b: IntArray,
    link_xy: FloatArray,
    link_start: IntArray,
    sigma_m: float,
) -> IntArray:
    """The least-cost state path of fixes (x, y) [m] through a :class:`RoadModel` (see there): emission
    min(d, cap σ)²/2σ² plus the wrong-way cost on arms, free stays, links at the switch cost where the fix is
    within reach of where the two roads meet."""
    n, s, n_seg, n_link = x.size, seg_start.size, seg.shape[0], link_a.size
    cap = _EMIT_CAP * sigma_m
    emit = np.empty((n, s))
    near = np.zeros((n, n_link), dtype=np.bool_)
    for k in range(n):
        ka, kb = max(k - 1, 0), min(k + 1, n - 1)
        mx, my = x[kb] - x[ka], y[kb] - y[ka]
        moving = mx * mx + my * my >= _MOVING_M * _MOVING_M
        for st in range(s):
            end = seg_start[st + 1] if st + 1 < s else n_seg
            best, best_i = np.inf, seg_start[st]
            for i in range(seg_start[st], end):
                x0, y0, dx, dy = seg[i, 0], seg[i, 1], seg[i, 2], seg[i, 3]
                len2 = dx * dx + dy * dy
                u = ((x[k] - x0) * dx + (y[k] - y0) * dy) / len2 if len2 > 0 else 0.0
                u = min(max(u, 0.0), 1.0)
                ex, ey = x0 + u * dx - x[k], y0 + u * dy - y[k]
                d2 = ex * ex + ey * ey
                if d2 < best:
                    best, best_i = d2, i
            d = min(np.sqrt(best), cap)
            e = 0.5 * (d / sigma_m) ** 2
            if moving and (kind[st] == _INBOUND or kind[st] == _OUTBOUND):
                outward = mx * seg[best_i, 2] + my * seg[best_i, 3]  # > 0: away from the ring
                if (kind[st] == _OUTBOUND and outward < 0) or (kind[st] == _INBOUND and outward > 0):
                    e += _WRONG_WAY_COST
            emit[k, st] = e
        for m in range(n_link):
            end = link_start[m + 1] if m + 1 < n_link else link_xy.shape[0]
            for i in range(link_start[m], end):
                ex, ey = link_xy[i, 0] - x[k], link_xy[i, 1] - y[k]
                if ex * ex + ey * ey <= _LINK_REACH_M * _LINK_REACH_M:
                    near[k, m] = True
                    break
    # Viterbi over stays and links
    back = np.empty((n, s), dtype=np.int64)
    acc = emit[0].copy()
    new = np.empty(s)
    for k in range(1, n):
        for j in range(s):
            new[j] = acc[j]
            back[k, j] = j
        for m in range(n_link):
            if near[k, m]:
                c = acc[link_a[m]] + _SWITCH_COST
                if c < new[link_b[m]]:
                    new[link_b[m]] = c
                    back[k, link_b[m]] = link_a[m]
        for j in range(s):
            acc[j] = new[j] + emit[k, j]
    path = np.empty(n, dtype=np.int64)
    path[n - 1] = np.argmin(acc)
    for k in range(n - 1, 0, -1):
        path[k - 1] = back[k, path[k]]
    return path


@numba.njit(cache=True)
def _last_border_hit(x0: float, y0: float, x1: float, y1: float, ring: FloatArray) -> float:
    """Largest fraction u ∈ [0, 1] along (x0, y0) → (x1, y1) where the segment meets the closed polyline
    ``ring`` (n, 2); −1 if it does not. Affine-invariant, so lon/lat [deg] serve as well as metres."""
    dx, dy = x1 - x0, y1 - y0
    best = -1.0
    for i in range(ring.shape[0] - 1):
        ax, ay = ring[i, 0], ring[i, 1]
        bx, by = ring[i + 1, 0] - ax, ring[i + 1, 1] - ay
        den = dx * by - dy * bx
        if den == 0.0:
            continue  # parallel (a segment along the edge meets it at a vertex of a neighbouring edge)
        u = ((ax - x0) * by - (ay - y0) * bx) / den
        v = ((ax - x0) * dy - (ay - y0) * dx) / den
        if 0.0 <= u <= 1.0 and 0.0 <= v <= 1.0 and u > best:
            best = u
    return best


def _stride(t: FloatArray, dt_s: float) -> int:
    """Sample stride giving about one sample per ``dt_s`` [s] (from the median interval of the first samples)."""
    dt = np.diff(t[: min(t.size, 4001)])
    dt_med = float(np.median(dt)) if dt.size else 0.0
    return max(1, round(dt_s / dt_med)) if dt_med > 0 else 1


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
    gate_rule: GateRule = GateRule.MATCHED_ARM,
    coarse_dt_s: float = 1.0,
    pass_tolerance_m: float = 0.0,
    min_core_s: float = 2.0,
    match_sigma_m: float = 5.0,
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
    match_sigma_m : GPS error scale of the map matcher on geofences with roads [m] (emission cost d²/2σ²)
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
    if not match_sigma_m > 0:
        raise CrossingInputError(f"match_sigma_m must be > 0 [m], got {match_sigma_m!r}")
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
    keys, owners = [], []
    for k, (g, a, b, c, d) in enumerate(zip(borders, ix0, ix1, iy0, iy1, strict=True)):  # per geofence
        # keep only the cells of the bounding box that the border really touches
        gx, gy = np.meshgrid(np.arange(a, b + 1), np.arange(c, d + 1))
        boxes = shapely.box(
            lon0 + gx * cell_deg, lat0 + gy * cell_deg, lon0 + (gx + 1) * cell_deg, lat0 + (gy + 1) * cell_deg
        )
        touched = shapely.intersects(boxes, g)
        keys.append(gy[touched] * nx + gx[touched])
        owners.append(np.full(int(touched.sum()), k, dtype=np.int64))
        shapely.prepare(g)  # the point-in-border tests of match() run on the prepared geometry
    all_keys, all_owners = np.concatenate(keys), np.concatenate(owners)
    by_cell = np.lexsort((all_owners, all_keys))
    cell_keys, n_per_cell = np.unique(all_keys[by_cell], return_counts=True)
    cell_ptr = np.r_[0, np.cumsum(n_per_cell)].astype(np.int64)
    cell_gids = all_owners[by_cell].astype(np.int64)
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
        tuple(RoadModel.build(g) for g in gfs),
        float(match_sigma_m),
        tuple(np.ascontiguousarray(shapely.get_coordinates(g.border.exterior)) for g in gfs),
        cell_ptr,
        cell_gids,
    )


def find_crossings(
    t_s: npt.ArrayLike,
    lat_deg: npt.ArrayLike,
    lon_deg: npt.ArrayLike,
    geofences: Iterable[Geofence],
    *,
    gate_rule: GateRule = GateRule.MATCHED_ARM,
    **meta: object,
) -> pd.DataFrame:
    """One-shot convenience: :func:`build_index` then :meth:`GeofenceIndex.match` (thesis §2.3.3)."""
    return build_index(geofences, gate_rule=gate_rule).match(t_s, lat_deg, lon_deg, meta)
