"""Routes on real road networks from OpenStreetMap extracts (read with ``osmium``), through real roundabouts.

:func:`load_osm_network` reads the drivable ``highway=*`` ways of an ``.osm.pbf`` extract (oneway rules,
``junction=roundabout`` ways as one-way loops, ``maxspeed``, ``highway=traffic_signals`` nodes) into a
directed graph in a local metric frame. :func:`osm_route` builds a round trip from a start node through
a sequence of randomly chosen real roundabouts (shortest paths between them, Dijkstra over edge lengths in
metres) and back, with a delivery stop at the far end, and returns a :class:`~pipelines.emulator.roads.Route`
whose roundabouts carry their real geometry (centre = centroid of the roundabout way, radius = mean
node distance, arms = the other ways meeting the ring, named after the OSM ``name``/``ref`` tags).

Ground elevation comes from a DEM (e.g. ``dem/monaco_srtm3.tif`` via
:func:`~pipelines.emulator.roads.load_dem_geotiff`) or, without one, from a random terrain; the road
follows it through the smoothing and gradient cap of :func:`~pipelines.emulator.roads.road_profile`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from types import MappingProxyType

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from pipelines.emulator.roads import KMH, MPH, DemRaster, Route, Terrain, Zone, _Builder, _finish
from pipelines.roadmap import DRIVABLE_HIGHWAYS_KMH, RoadMap, junction_passes, load_road_map, ring_groups

FloatArray = npt.NDArray[np.float64]

#: drivable highway types and their default speed limit [km/h] for a heavy truck
HIGHWAY_LIMITS_KMH: dict[str, float] = DRIVABLE_HIGHWAYS_KMH
_ZONES = {
    "motorway": Zone.MOTORWAY,
    "trunk": Zone.DUAL,
    "primary": Zone.URBAN,
    "secondary": Zone.URBAN,
    "tertiary": Zone.URBAN,
    "unclassified": Zone.RURAL,
    "residential": Zone.URBAN,
    "living_street": Zone.URBAN,
    "service": Zone.YARD,
}


@dataclass(frozen=True)
class OsmNetwork:
    """A directed road graph from an OSM extract.

    Attributes
    ----------
    lat0, lon0 : origin of the local frame [deg] (the extract's mean node position)
    node_ids : OSM node id per graph node, shape (n,)
    x_m, y_m : node positions in the local frame [m]
    graph : CSR adjacency with edge lengths [m]
    edge_limit_mps, edge_zone : per directed edge ``(i, j)``: speed limit [m/s] and zone (dicts)
    roundabouts : tuple of (ring id, node indices of the ring, name): ``junction=roundabout`` ways sharing
        nodes are one ring (OSM often draws a ring as several ways), its id the smallest way id
    ring_of_node : graph node → ring id for nodes on a ring
    arm_names : graph node → name of the (non-roundabout) way(s) meeting it
    signals : graph nodes tagged ``highway=traffic_signals``
    road_map : the extract's :class:`~pipelines.roadmap.RoadMap` (junctions for the ground truth)
    """

    lat0: float
    lon0: float
    node_ids: npt.NDArray[np.int64]
    x_m: FloatArray
    y_m: FloatArray
    graph: csr_matrix
    edge_limit_mps: Mapping[tuple[int, int], float]
    edge_zone: Mapping[tuple[int, int], int]
    roundabouts: tuple[tuple[int, tuple[int, ...], str], ...]
    ring_of_node: Mapping[int, int]
    arm_names: Mapping[int, str]
    signals: frozenset[int]
    road_map: RoadMap


@lru_cache(maxsize=4)
def load_osm_network(path: str) -> OsmNetwork:
    """Read the drivable network of an ``.osm.pbf`` extract (via :func:`~pipelines.roadmap.load_road_map`).

    Raises ``ValueError`` naming the file if it cannot be read or has no drivable ways.
    """
    rm = load_road_map(path)
    x, y = rm.x_m, rm.y_m
    rows: list[int] = []
    cols: list[int] = []
    lens: list[float] = []
    limits: dict[tuple[int, int], float] = {}
    zones: dict[tuple[int, int], int] = {}
    arm_names: dict[int, str] = {}
    for w in rm.ways:
        hw = w.highway
        nodes = w.nodes.tolist()
        fwd = w.oneway >= 0
        back = w.oneway <= 0
        limit = (w.maxspeed_kmh or HIGHWAY_LIMITS_KMH[hw]) * KMH
        zone = Zone.ROUNDABOUT if w.ring else (Zone.SLIP if hw.endswith("_link") else _ZONES.get(hw, Zone.URBAN))
        for a, b in itertools.pairwise(nodes):
            d = float(math.hypot(x[b] - x[a], y[b] - y[a]))
            if d <= 0:
                continue
            for i, j, ok in ((a, b, fwd), (b, a, back)):
                if ok:
                    rows.append(i)
                    cols.append(j)
                    lens.append(d)
                    limits[(i, j)] = limit
                    zones[(i, j)] = int(zone)
        if not w.ring:
            for n in (nodes[0], nodes[-1], *nodes[1:-1]):
                arm_names.setdefault(n, w.name)
    roundabouts = []
    ring_of: dict[int, int] = {}
    for g in ring_groups(rm.ways):
        rid = min(rm.ways[k].way_id for k in g)
        ring = tuple(sorted({int(v) for k in g for v in rm.ways[k].nodes.tolist()}))
        names = sorted({rm.ways[k].name for k in g if not rm.ways[k].name.startswith("way ")})
        roundabouts.append((rid, ring, names[0] if names else f"way {rid}"))
        for n in ring:
            ring_of[n] = rid
    n = rm.node_ids.shape[0]
    graph = csr_matrix((np.asarray(lens), (np.asarray(rows), np.asarray(cols))), shape=(n, n))
    return OsmNetwork(
        rm.lat0,
        rm.lon0,
        rm.node_ids,
        x,
        y,
        graph,
        MappingProxyType(limits),
        MappingProxyType(zones),
        tuple(roundabouts),
        MappingProxyType(ring_of),
        MappingProxyType(arm_names),
        rm.signal_nodes,
        rm,
    )


def _path(pred: np.ndarray, target: int) -> list[int]:
    out = [target]
    while pred[out[-1]] >= 0:
        out.append(int(pred[out[-1]]))
    return out[::-1]


def osm_route(
    net: OsmNetwork,
    rng: np.random.Generator,
    *,
    name: str = "OSM1",
    n_roundabouts: int = 4,
    dem: DemRaster | None = None,
    max_grade: float = 0.12,
    delivery_min_m: float = 200.0,
    delivery_max_m: float = 1500.0,
    delivery_clear_m: float = 80.0,
) -> Route:
    """A round trip on ``net`` through ``n_roundabouts`` real roundabouts and back, with a delivery at the far end.

    Parameters
    ----------
    net : network from :func:`load_osm_network`
    rng : generator choosing the roundabouts
    name : route name (prefix of junction ids is the OSM way id, so ids are shared across routes)
    n_roundabouts : roundabouts to pass on the way out (at least 1)
    dem : ground elevation raster; a random terrain (and its coarse DEM) when ``None``
    max_grade : road gradient cap [-] (real extracts such as Monaco are steep)
    delivery_min_m, delivery_max_m : road distance from the last roundabout to the customer [m]
    delivery_clear_m : the customer lies at least this far (straight line) from every roundabout node [m], so
        the truck leaves the ring through an arm and its unloading stop is not on (or next to) a roundabout;
        an extract too small to hold such a customer keeps the delivery where the last ring was joined
    """
    if n_roundabouts < 1:
        raise ValueError(f"n_roundabouts must be >= 1, got {n_roundabouts}")
    # waypoints: the real roundabouts; an extract without any (a US grid) is toured through its intersections
    rb: list[tuple[int | str, tuple[int, ...], str]] = list(net.roundabouts)
    if not rb:
        rb = [(j.id, j.nodes, j.id) for j in net.road_map.junctions if j.kind == "intersection"]
    if not rb:
        raise ValueError("OSM network has no roundabouts and no intersections to route through")
    # start: a node of the largest strongly reachable set from a random waypoint (a few draws: an isolated
    # piece of road around the first one cannot hold a route)
    for _attempt in range(10):
        start_ring = rb[int(rng.integers(len(rb)))]
        dist0, _ = dijkstra(net.graph, indices=start_ring[1][0], return_predecessors=True)
        back0 = dijkstra(net.graph.T.tocsr(), indices=start_ring[1][0])
        both = np.isfinite(dist0) & np.isfinite(back0)
        rings = [r for r in rb if all(both[n] for n in r[1])]
        cands = np.flatnonzero(both & (dist0 > 300) & (dist0 < 3000))
        if cands.size and len(rings) >= 2:
            break
    else:
        raise ValueError(f"OSM network around waypoint {start_ring[0]} is too small for a route")
    start = int(cands[int(rng.integers(cands.size))])
    order = [rings[int(k)] for k in rng.permutation(len(rings))[: min(n_roundabouts, len(rings))]]
    nodes = [start]
    for ring in order:
        _, pred = dijkstra(net.graph, indices=nodes[-1], return_predecessors=True)
        # enter the ring at its nearest node, then leave it through a node 1–3 arms later
        d = np.array([np.hypot(net.x_m[n] - net.x_m[nodes[-1]], net.y_m[n] - net.y_m[nodes[-1]]) for n in ring[1]])
        target = ring[1][int(np.argmin(d))]
        leg = _path(pred, target)
        if leg[0] != nodes[-1]:
            continue
        nodes.extend(leg[1:])
    # far end: a customer off the last ring (a truck does not unload on a roundabout), then back to the start
    dist_far, pred = dijkstra(net.graph, indices=nodes[-1], return_predecessors=True)
    if net.ring_of_node:
        clear, _ = cKDTree(np.c_[net.x_m, net.y_m][list(net.ring_of_node)]).query(np.c_[net.x_m, net.y_m])
    else:
        clear = np.full(net.x_m.shape, np.inf)
    customers = np.flatnonzero(
        both & (dist_far > delivery_min_m) & (dist_far < delivery_max_m) & (clear > delivery_clear_m)
    )
    if customers.size:
        leg = _path(pred, int(customers[int(rng.integers(customers.size))]))
        if leg[0] == nodes[-1]:
            nodes.extend(leg[1:])
    far = nodes[-1]
    _, pred = dijkstra(net.graph, indices=far, return_predecessors=True)
    back = _path(pred, start)
    delivery_at = len(nodes) - 1
    nodes.extend(back[1:])
    nodes, delivery_at = _drop_backtracks(nodes, delivery_at)
    return _route_from_nodes(net, nodes, delivery_at, rng, name, dem, max_grade)


def _drop_backtracks(nodes: list[int], keep: int) -> tuple[list[int], int]:
    """Remove in-place reversals ``… a, b, a …`` (a truck cannot turn on the spot), except at the delivery."""
    out: list[int] = []
    keep_new = 0
    for k, n in enumerate(nodes):
        if len(out) >= 2 and out[-2] == n and k - 1 != keep:
            out.pop()
            if keep_new >= len(out):
                keep_new = len(out) - 1
            continue
        out.append(n)
        if k == keep:
            keep_new = len(out) - 1
    return out, keep_new


def _route_from_nodes(
    net: OsmNetwork,
    nodes: list[int],
    delivery_at: int,
    rng: np.random.Generator,
    name: str,
    dem: DemRaster | None,
    max_grade: float,
) -> Route:
    b = _Builder(rng, name)
    x0, y0 = float(net.x_m[nodes[0]]), float(net.y_m[nodes[0]])
    b.x, b.y, b.limit, b.zone = [x0], [y0], [10 * MPH], [int(Zone.YARD)]
    b.stops.append({"i": 0, "kind": "stop", "duration_s": 10.0})
    raw_index_of_node: list[int] = [0]
    for a, c in itertools.pairwise(nodes):
        lim = net.edge_limit_mps.get((a, c), 30 * KMH)
        zn = net.edge_zone.get((a, c), int(Zone.URBAN))
        b._line_to(float(net.x_m[c]), float(net.y_m[c]), lim, zn)
        raw_index_of_node.append(b.i)
    b.stops.append({"i": raw_index_of_node[delivery_at], "kind": "delivery"})
    seen_signal: set[int] = set()
    for k, n in enumerate(nodes):
        if n in net.signals and n not in seen_signal:
            cyc = float(rng.uniform(60, 100))
            b.lights.append(
                {
                    "i": max(raw_index_of_node[k] - 5, 0),
                    "cycle_s": cyc,
                    "green_s": cyc * float(rng.uniform(0.4, 0.6)),
                    "offset_s": float(rng.uniform(0, cyc)),
                    "junction_id": f"signal-{int(net.node_ids[n])}",
                }
            )
            seen_signal.add(n)
    # every junction of the map the path passes (roundabouts as whole rings, intersections as node clusters)
    rm = net.road_map
    last = len(b.x) - 1
    for jp in junction_passes(rm, nodes):
        j = rm.junctions[jp.junction]
        ring = list(j.nodes)
        cx, cy = float(np.mean(net.x_m[ring])), float(np.mean(net.y_m[ring]))
        arms = [(a.name, math.atan2(net.y_m[a.node] - cy, net.x_m[a.node] - cx)) for a in j.arms]
        i0, i1 = raw_index_of_node[jp.k_first], raw_index_of_node[jp.k_last]
        if j.kind == "roundabout":
            if jp.k_last == jp.k_first:
                continue  # touching one ring node is not a pass round the ring
            radius = float(np.mean(np.hypot(net.x_m[ring] - cx, net.y_m[ring] - cy)))
            b.stops.append({"i": max(i0 - 3, 0), "kind": "give_way", "junction_id": j.id})
        else:  # the junction area: its nodes and a few metres of each arm
            radius = j.radius_m
            reach = round(max(radius, 8.0))
            i0, i1 = max(i0 - reach, 0), min(i1 + reach, last)
            if j.kind == "mini_roundabout":
                b.stops.append({"i": max(i0 - 3, 0), "kind": "give_way", "junction_id": j.id})
        b.junctions.append(
            {
                "id": j.id,
                "kind": j.kind,
                "cx": cx,
                "cy": cy,
                "radius_m": radius,
                "arms": arms,
                "entry": jp.entry_arm,
                "exit": jp.exit_arm,
                "i_enter": i0,
                "i_exit": i1,
                "light": j.signals,
            }
        )
    b.straight(20.0, 10 * MPH, Zone.YARD)
    if dem is not None:
        return _finish(
            b,
            name,
            net.lat0,
            net.lon0,
            rng,
            dem=dem,
            ground_fn=dem.elevation_m,
            source="osm",
            traffic_side="right",
            max_grade=max_grade,
        )
    terrain = Terrain.random(rng, h0_m=450.0)
    return _finish(
        b, name, net.lat0, net.lon0, rng, terrain=terrain, source="osm", traffic_side="right", max_grade=max_grade
    )
