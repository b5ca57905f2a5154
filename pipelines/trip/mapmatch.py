"""Map matching of a GPS trace to the road graph: a hidden Markov model decoded by Viterbi (beyond thesis §2.3.2).

The thesis finds junctions from the truck's lateral dynamics alone (§2.3.2). Where a road map is at hand
(:class:`~pipelines.roadmap.RoadMap`), the trace is matched to it instead, and the junctions are those of the
map the matched path passes. The matcher is the standard HMM of Newson & Krumm (2009):

* states: a fix on a road segment travelled in an allowed direction (OSM ``oneway``), among the segments
  within ``search_m`` of the fix (at most ``max_segments``);
* emission: ``log p = −½ (d / σ)²`` for the fix's distance ``d`` [m] to the segment (σ = ``sigma_m``);
* transition: ``log p = −|route − straight| / β`` for the route distance along the directed graph between
  two candidate positions vs the straight-line distance between the fixes (β = ``beta_m``); routes longer
  than ``2 × straight + route_slack_m`` are impossible.

Fixes are thinned to one every ``step_m`` metres of travel (stationary fixes add nothing). Where no
transition is possible (a road missing from the map, a long logger gap, the trace leaving the map) the
chain breaks and restarts. Route distances come from bounded Dijkstra searches (numba) on the directed
graph; the decoded path is the node sequence with the time each node is passed, interpolated between fixes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from pipelines.roadmap import RoadMap
from pipelines.trip import TripInputError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_NEG = -1e18


@dataclass(frozen=True)
class MatchParams:
    """Parameters of the HMM map matcher (metres; see the module docstring).

    Attributes
    ----------
    step_m : thin the trace to one fix every this much travel [m]
    max_step_s : but keep a fix at least this often while moving [s]
    search_m : candidate segments lie within this of a fix [m]
    max_segments : at most this many nearest segments per fix
    sigma_m : GPS error of the emission model [m]
    beta_m : scale of the route-vs-straight discrepancy of the transition model [m]
    route_slack_m : a route may be up to 2 × straight + this long [m]
    break_gap_s, break_jump_m : a time gap or jump between thinned fixes larger than this restarts the chain
    """

    step_m: float = 10.0
    max_step_s: float = 5.0
    search_m: float = 35.0
    max_segments: int = 6
    sigma_m: float = 6.0
    beta_m: float = 6.0
    route_slack_m: float = 60.0
    break_gap_s: float = 30.0
    break_jump_m: float = 400.0

    def __post_init__(self) -> None:
        for name in ("step_m", "max_step_s", "search_m", "sigma_m", "beta_m", "route_slack_m"):
            if not getattr(self, name) > 0:
                raise TripInputError(f"MatchParams.{name} must be > 0, got {getattr(self, name)!r}")
        if self.max_segments < 1:
            raise TripInputError(f"MatchParams.max_segments must be >= 1, got {self.max_segments!r}")


@dataclass(frozen=True)
class MatchedPath:
    """The matched route: map nodes in the order passed, the time each is passed [s], and the chain pieces.

    Attributes
    ----------
    nodes : map node indices in travel order (one run after another)
    t_s : time the node is passed [s]
    run : index of the matched run (chain piece) each node belongs to
    fix_t_s, fix_offset_m : thinned fixes' times [s] and their distance to the matched road [m]
    matched_share : share of the thinned fixes that were matched
    """

    nodes: IntArray
    t_s: FloatArray
    run: IntArray
    fix_t_s: FloatArray
    fix_offset_m: FloatArray
    matched_share: float


@dataclass(frozen=True, eq=False)
class _Graph:
    """Directed CSR graph of a road map plus its directed segment table (cached per map)."""

    indptr: IntArray
    indices: IntArray
    weights: FloatArray
    seg_tail: IntArray  # directed segment: from
    seg_head: IntArray  # to
    seg_len: FloatArray
    seg_und: IntArray  # the undirected segment it comes from
    tree: cKDTree  # over points sampled along the undirected segments
    tree_seg: IntArray
    max_half_m: float
    fwd_of_und: IntArray  # directed segment a→b of each undirected segment (−1: not allowed)
    back_of_und: IntArray  # directed segment b→a (−1: not allowed)


@lru_cache(maxsize=8)
def _graph(road_map: RoadMap, sample_m: float = 10.0) -> _Graph:
    a, b, w = road_map.seg_a, road_map.seg_b, road_map.seg_way
    ow = np.array([road_map.ways[int(k)].oneway for k in w], dtype=np.int64)
    x, y = road_map.x_m, road_map.y_m
    length = np.hypot(x[b] - x[a], y[b] - y[a])
    fwd = ow >= 0
    back = ow <= 0
    tail = np.concatenate([a[fwd], b[back]])
    head = np.concatenate([b[fwd], a[back]])
    und = np.concatenate([np.flatnonzero(fwd), np.flatnonzero(back)])
    seg_len = np.concatenate([length[fwd], length[back]])
    n = road_map.node_ids.size
    order = np.argsort(tail, kind="stable")
    indptr = np.concatenate(([0], np.cumsum(np.bincount(tail, minlength=n)))).astype(np.int64)
    # sample points along each undirected segment for the candidate search
    k = np.maximum(np.ceil(length / sample_m).astype(np.int64), 1)
    seg_rep = np.repeat(np.arange(a.size), k + 1)
    frac = np.concatenate([np.linspace(0.0, 1.0, int(m) + 1) for m in k])
    px = x[a][seg_rep] + frac * (x[b] - x[a])[seg_rep]
    py = y[a][seg_rep] + frac * (y[b] - y[a])[seg_rep]
    fwd_of = np.full(a.size, -1, dtype=np.int64)
    back_of = np.full(a.size, -1, dtype=np.int64)
    nf = int(fwd.sum())
    fwd_of[np.flatnonzero(fwd)] = np.arange(nf)
    back_of[np.flatnonzero(back)] = nf + np.arange(int(back.sum()))
    return _Graph(
        indptr,
        head[order].astype(np.int64),
        seg_len[order],
        tail.astype(np.int64),
        head.astype(np.int64),
        seg_len,
        und.astype(np.int64),
        cKDTree(np.c_[px, py]),
        seg_rep.astype(np.int64),
        0.5 * sample_m,
        fwd_of,
        back_of,
    )


def _thin(
    x: FloatArray, y: FloatArray, t: FloatArray, track_m: FloatArray, step_m: float, max_step_s: float
) -> IntArray:
    """Indices of fixes kept: one per ``step_m`` of travel (along ``track_m`` and in the plane), at least
    every ``max_step_s`` while moving; standing still keeps nothing."""
    keep = [0]
    lx, ly, lt, ld = x[0], y[0], t[0], track_m[0]
    for i in range(1, x.size):  # one pass over the 1 Hz-ish fixes (few thousand per trip)
        d = track_m[i] - ld
        if (d >= step_m and np.hypot(x[i] - lx, y[i] - ly) >= 0.5 * step_m) or (t[i] - lt >= max_step_s and d >= 1.0):
            keep.append(i)
            lx, ly, lt, ld = x[i], y[i], t[i], track_m[i]
    if keep[-1] != x.size - 1:
        keep.append(x.size - 1)
    return np.asarray(keep, dtype=np.int64)


def _candidates(
    g: _Graph, road_map: RoadMap, px: FloatArray, py: FloatArray, params: MatchParams
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Directed candidate states per fix: (n, S) directed segment ids (−1 = none), offsets along it [m], distances.

    Vectorised: the nearest sample points of the segments give the nearby segments, each row keeps its
    ``max_segments`` closest distinct segments (exact point-to-segment distance), each in its allowed directions.
    """
    x, y = road_map.x_m, road_map.y_m
    n, K = px.size, params.max_segments
    d0, idx = g.tree.query(np.c_[px, py], k=48, distance_upper_bound=params.search_m + g.max_half_m)
    hit = np.isfinite(d0)
    rows = np.broadcast_to(np.arange(n)[:, None], d0.shape)[hit]
    useg = g.tree_seg[idx[hit]]
    sa, sb = road_map.seg_a[useg], road_map.seg_b[useg]
    ax, ay = x[sa], y[sa]
    vx, vy = x[sb] - ax, y[sb] - ay
    L2 = np.maximum(vx * vx + vy * vy, 1e-9)
    qx, qy = px[rows], py[rows]
    u = np.clip(((qx - ax) * vx + (qy - ay) * vy) / L2, 0.0, 1.0)
    d = np.hypot(ax + u * vx - qx, ay + u * vy - qy)
    # one entry per (row, segment), then the K nearest per row within the search radius
    o = np.lexsort((d, useg, rows))
    rows, useg, u, d, L2 = rows[o], useg[o], u[o], d[o], L2[o]
    first = np.r_[True, (rows[1:] != rows[:-1]) | (useg[1:] != useg[:-1])] & (d <= params.search_m)
    rows, useg, u, d, L2 = rows[first], useg[first], u[first], d[first], L2[first]
    o = np.lexsort((d, rows))
    rows, useg, u, d, L2 = rows[o], useg[o], u[o], d[o], L2[o]
    start = np.searchsorted(rows, rows, side="left")
    rank = np.arange(rows.size) - start
    k = rank < K
    rows, useg, u, d, rank = rows[k], useg[k], u[k], d[k], rank[k]
    L = np.sqrt(L2[k])
    cand = np.full((n, 2 * K), -1, dtype=np.int64)
    off = np.zeros((n, 2 * K))
    dist = np.full((n, 2 * K), np.inf)
    for slot, dir_of, forward in ((0, g.fwd_of_und, True), (1, g.back_of_und, False)):
        ds = dir_of[useg]
        ok = ds >= 0
        col = 2 * rank[ok] + slot
        cand[rows[ok], col] = ds[ok]
        off[rows[ok], col] = (u[ok] if forward else 1.0 - u[ok]) * L[ok]
        dist[rows[ok], col] = d[ok]
    return cand, off, dist


@numba.njit(cache=True)
def _dijkstra_bounded(indptr, indices, weights, src, limit, dist, visited):
    """Distances from ``src`` up to ``limit`` into ``dist`` (inf elsewhere); returns how many nodes were set.

    ``visited`` receives the nodes touched, so the caller can reset ``dist`` cheaply.
    """
    nv = 0
    dist[src] = 0.0
    visited[nv] = src
    nv += 1
    heap = [(0.0, src)]
    while heap:
        d, u = heapq_pop(heap)
        if d > dist[u] or d > limit:
            continue
        for e in range(indptr[u], indptr[u + 1]):
            v = indices[e]
            nd = d + weights[e]
            if nd < dist[v] and nd <= limit:
                if dist[v] == np.inf and nv < visited.shape[0]:
                    visited[nv] = v
                    nv += 1
                dist[v] = nd
                heapq_push(heap, (nd, v))
    return nv


@numba.njit(cache=True)
def heapq_push(heap, item):
    heap.append(item)
    i = len(heap) - 1
    while i > 0:
        p = (i - 1) // 2
        if heap[p][0] <= heap[i][0]:
            break
        heap[p], heap[i] = heap[i], heap[p]
        i = p


@numba.njit(cache=True)
def heapq_pop(heap):
    top = heap[0]
    last = heap.pop()
    if len(heap) > 0:
        heap[0] = last
        i = 0
        n = len(heap)
        while True:
            l_ = 2 * i + 1
            r = l_ + 1
            m = i
            if l_ < n and heap[l_][0] < heap[m][0]:
                m = l_
            if r < n and heap[r][0] < heap[m][0]:
                m = r
            if m == i:
                break
            heap[m], heap[i] = heap[i], heap[m]
            i = m
    return top


@numba.njit(cache=True)
def _viterbi(cand, off, emis, gc, brk, seg_tail, seg_head, seg_len, indptr, indices, weights, beta, slack):
    """Viterbi over the fixes; returns the chosen state per fix (−1 unmatched) and each fix's run id."""
    n, S = cand.shape
    nn = indptr.shape[0] - 1
    score = np.full((n, S), -1e18)
    back = np.full((n, S), -1, dtype=np.int64)
    dist = np.full(nn, np.inf)
    visited = np.empty(nn, dtype=np.int64)
    run_start = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        if i == 0 or brk[i]:
            run_start[i] = True
            for s in range(S):
                if cand[i, s] >= 0:
                    score[i, s] = emis[i, s]
            continue
        any_ok = False
        for a in range(S):
            sa = cand[i - 1, a]
            if sa < 0 or score[i - 1, a] <= -1e17:
                continue
            limit = 2.0 * gc[i] + slack
            to_head = seg_len[sa] - off[i - 1, a]
            nv = _dijkstra_bounded(indptr, indices, weights, seg_head[sa], limit, dist, visited)
            for b in range(S):
                sb = cand[i, b]
                if sb < 0:
                    continue
                if sb == sa and off[i, b] >= off[i - 1, a] - 2.0:
                    route = max(off[i, b] - off[i - 1, a], 0.0)
                else:
                    dn = dist[seg_tail[sb]]
                    if dn == np.inf:
                        continue
                    route = to_head + dn + off[i, b]
                if route > limit:
                    continue
                sc = score[i - 1, a] - abs(route - gc[i]) / beta + emis[i, b]
                if sc > score[i, b]:
                    score[i, b] = sc
                    back[i, b] = a
                    any_ok = True
            for k in range(nv):
                dist[visited[k]] = np.inf
        if not any_ok:  # no possible transition: restart the chain here
            run_start[i] = True
            for s in range(S):
                if cand[i, s] >= 0:
                    score[i, s] = emis[i, s]
    # backtrack per run
    state = np.full(n, -1, dtype=np.int64)
    i = n - 1
    while i >= 0:
        best = -1
        bv = -1e17
        for s in range(S):
            if score[i, s] > bv:
                bv = score[i, s]
                best = s
        state[i] = best
        j = i
        while not run_start[j] and best >= 0:
            best = back[j, best]
            j -= 1
            state[j] = best
        i = j - 1
    runs = np.cumsum(run_start.astype(np.int64)) - 1
    return state, runs


@numba.njit(cache=True)
def _path_between(indptr, indices, weights, src, dst, limit):
    """Node path src → dst (inclusive) by Dijkstra bounded by ``limit``; empty if none."""
    nn = indptr.shape[0] - 1
    dist = np.full(nn, np.inf)
    pred = np.full(nn, -1, dtype=np.int64)
    dist[src] = 0.0
    heap = [(0.0, src)]
    while heap:
        d, u = heapq_pop(heap)
        if u == dst:
            break
        if d > dist[u] or d > limit:
            continue
        for e in range(indptr[u], indptr[u + 1]):
            v = indices[e]
            nd = d + weights[e]
            if nd < dist[v] and nd <= limit:
                dist[v] = nd
                pred[v] = u
                heapq_push(heap, (nd, v))
    if dist[dst] == np.inf:
        return np.empty(0, dtype=np.int64), np.empty(0)
    out = [dst]
    while out[-1] != src:
        out.append(pred[out[-1]])
    k = len(out)
    nodes = np.empty(k, dtype=np.int64)
    cum = np.empty(k)
    for j in range(k):
        nodes[j] = out[k - 1 - j]
        cum[j] = dist[nodes[j]]
    return nodes, cum


def match_trace(
    road_map: RoadMap,
    t_s: npt.ArrayLike,
    lat_deg: npt.ArrayLike,
    lon_deg: npt.ArrayLike,
    params: MatchParams = MatchParams(),
    *,
    distance_m: npt.ArrayLike | None = None,
) -> MatchedPath:
    """Match a GPS trace to ``road_map`` (see the module docstring).

    Parameters
    ----------
    road_map : the map
    t_s : fix times [s]; lat_deg, lon_deg : WGS84 fixes [deg] (NaN = no fix)
    params : matcher parameters
    distance_m : optional odometer per fix [m] (e.g. the integral of the wheel speed): times of node passes
        are interpolated along it, and a standing truck's GPS jitter adds no travel (else the track length
        of the fixes is used)

    Returns
    -------
    :class:`MatchedPath` (empty when nothing matches).
    """
    t = np.asarray(t_s, dtype=np.float64)
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(lat) & np.isfinite(lon)
    empty = MatchedPath(np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64), np.zeros(0), np.zeros(0), 0.0)
    if ok.sum() < 2:
        return empty
    odo = None if distance_m is None else np.asarray(distance_m, dtype=np.float64)[ok]
    t, lat, lon = t[ok], lat[ok], lon[ok]
    x, y = road_map.to_local(lat, lon)
    if odo is not None and np.isfinite(odo).all():
        track_m = np.maximum.accumulate(odo - odo[0])
    else:
        track_m = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]  # along-track distance of the fixes
    keep = _thin(x, y, t, track_m, params.step_m, params.max_step_s)
    px, py, pt = x[keep], y[keep], t[keep]
    g = _graph(road_map)
    cand, off, dist = _candidates(g, road_map, px, py, params)
    emis = np.where(cand >= 0, -0.5 * (dist / params.sigma_m) ** 2, _NEG)
    gc = np.r_[0.0, np.hypot(np.diff(px), np.diff(py))]
    brk = np.r_[True, (np.diff(pt) > params.break_gap_s) | (gc[1:] > params.break_jump_m)]
    state, runs = _viterbi(
        cand,
        off,
        emis,
        gc,
        brk,
        g.seg_tail,
        g.seg_head,
        g.seg_len,
        g.indptr,
        g.indices,
        g.weights,
        params.beta_m,
        params.route_slack_m,
    )
    matched = state >= 0
    if not matched.any():
        return empty
    seg = np.where(matched, cand[np.arange(state.size), np.maximum(state, 0)], -1)
    o = np.where(matched, off[np.arange(state.size), np.maximum(state, 0)], np.nan)
    offset_m = np.where(matched, dist[np.arange(state.size), np.maximum(state, 0)], np.nan)
    nodes: list[int] = []
    times: list[float] = []
    run_of: list[int] = []
    prev = -1
    for i in range(state.size):  # per thinned fix: append the nodes passed since the previous one
        if not matched[i]:
            prev = -1
            continue
        s = int(seg[i])
        if prev < 0 or runs[i] != runs[prev]:
            prev = i
            continue
        sp = int(seg[prev])
        if s == sp and o[i] >= o[prev] - 2.0:
            prev = i
            continue
        to_head = float(g.seg_len[sp] - o[prev])
        path, cum = _path_between(
            g.indptr, g.indices, g.weights, int(g.seg_head[sp]), int(g.seg_tail[s]), 2.0 * gc[i] + params.route_slack_m
        )
        if path.size == 0:
            prev = i
            continue
        total = to_head + float(cum[-1]) + float(o[i])
        frac = (to_head + cum) / max(total, 1e-9)
        # time a node is passed: when the track has covered that share of the distance between the fixes
        # (not of the time: a stop before a junction must not smear its passage time)
        d_node = track_m[keep[prev]] + frac * (track_m[keep[i]] - track_m[keep[prev]])
        k_at = np.clip(np.searchsorted(track_m, d_node, side="left"), 1, track_m.size - 1)
        d0_, d1_ = track_m[k_at - 1], track_m[k_at]
        w_ = np.where(d1_ > d0_, (d_node - d0_) / np.maximum(d1_ - d0_, 1e-9), 1.0)
        tt = t[k_at - 1] + w_ * (t[k_at] - t[k_at - 1])
        for nd, tn in zip(path.tolist(), tt.tolist(), strict=True):
            if nodes and nodes[-1] == nd and run_of[-1] == int(runs[i]):
                continue
            nodes.append(nd)
            times.append(tn)
            run_of.append(int(runs[i]))
        prev = i
    return MatchedPath(
        np.asarray(nodes, dtype=np.int64),
        np.asarray(times),
        np.asarray(run_of, dtype=np.int64),
        pt,
        offset_m,
        float(matched.mean()),
    )
