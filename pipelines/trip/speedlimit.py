"""The posted speed limit along a trip, from the OSM ``maxspeed`` of the ways its GPS trace is matched to.

The matched path (:func:`pipelines.trip.mapmatch.match_trace`) lists the map nodes passed and when; between
the passes of two consecutive nodes of one matched run the truck is on the segment joining them, so every
grid sample in that interval gets the segment's way's limit: its ``maxspeed`` tag where it has one
(``tagged``), else the default of its highway class for a heavy truck
(:data:`pipelines.roadmap.DRIVABLE_HIGHWAYS_KMH`, the emulator's rule too). Samples outside the matched
path (no fix, off the map, between runs) have no limit (NaN).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from pipelines.roadmap import DRIVABLE_HIGHWAYS_KMH, RoadMap
from pipelines.trip.mapmatch import MatchedPath

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def way_limits_kmh(road_map: RoadMap) -> tuple[FloatArray, BoolArray]:
    """Per map way its limit [km/h] (``maxspeed``, else the class default; NaN for an unknown class) and
    whether it is tagged."""
    tag = np.array([np.nan if w.maxspeed_kmh is None else float(w.maxspeed_kmh) for w in road_map.ways])
    default = np.array([float(DRIVABLE_HIGHWAYS_KMH.get(w.highway, np.nan)) for w in road_map.ways])
    tagged = np.isfinite(tag)
    return np.where(tagged, tag, default), tagged


def speed_limit_on_grid(road_map: RoadMap, path: MatchedPath, t_s: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Per grid time ``t_s`` the limit [m/s] of the way the matched ``path`` is on (NaN: none) and whether it
    is an OSM ``maxspeed`` tag (else the highway-class default)."""
    t = np.asarray(t_s, np.float64)
    limit = np.full(t.size, np.nan)
    tagged = np.zeros(t.size, bool)
    nodes = np.asarray(path.nodes, np.int64)
    if nodes.size < 2 or len(road_map.ways) == 0:
        return limit, tagged
    n_nodes = int(road_map.node_ids.size)
    sa, sb = np.asarray(road_map.seg_a, np.int64), np.asarray(road_map.seg_b, np.int64)
    key = np.minimum(sa, sb) * n_nodes + np.maximum(sa, sb)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    a, b = nodes[:-1], nodes[1:]
    q = np.minimum(a, b) * n_nodes + np.maximum(a, b)
    pos = np.clip(np.searchsorted(ks, q), 0, ks.size - 1)
    found = (ks[pos] == q) & (np.asarray(path.run[:-1]) == np.asarray(path.run[1:]))
    way = np.where(found, np.asarray(road_map.seg_way, np.int64)[order[pos]], -1)
    lim_kmh, is_tag = way_limits_kmh(road_map)
    k = np.searchsorted(np.asarray(path.t_s, np.float64), t, side="right") - 1
    inside = (k >= 0) & (k < a.size)
    w = np.where(inside, way[np.clip(k, 0, a.size - 1)], -1)
    on = w >= 0
    limit[on] = lim_kmh[w[on]] / 3.6
    tagged[on] = is_tag[w[on]]
    tagged &= np.isfinite(limit)
    return limit, tagged
