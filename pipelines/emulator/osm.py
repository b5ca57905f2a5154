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
from pathlib import Path
from types import MappingProxyType

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from pipelines.emulator.roads import KMH, MPH, DemRaster, Route, Terrain, Zone, _Builder, _finish, to_local

FloatArray = npt.NDArray[np.float64]

#: drivable highway types and their default speed limit [km/h] for a heavy truck
HIGHWAY_LIMITS_KMH: dict[str, float] = {
    "motorway": 90,
    "trunk": 80,
    "primary": 50,
    "secondary": 50,
    "tertiary": 50,
    "unclassified": 40,
    "residential": 30,
    "motorway_link": 60,
    "trunk_link": 50,
    "primary_link": 40,
    "secondary_link": 40,
    "tertiary_link": 30,
    "living_street": 15,
    "service": 20,
}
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
    roundabouts : tuple of (way id, node indices in ring order, name)
    ring_of_node : graph node → roundabout way id for nodes on a ring
    arm_names : graph node → name of the (non-roundabout) way(s) meeting it
    signals : graph nodes tagged ``highway=traffic_signals``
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


def _maxspeed_kmh(tag: str | None) -> float | None:
    if not tag:
        return None
    t = tag.strip().lower()
    try:
        if t.endswith("mph"):
            return float(t[:-3].strip()) * MPH * 3.6
        return float(t.split()[0])
    except ValueError:
        return None


@lru_cache(maxsize=4)
def load_osm_network(path: str) -> OsmNetwork:
    """Read the drivable network of an ``.osm.pbf`` extract.

    Raises ``ValueError`` naming the file if it cannot be read or has no drivable roundabouts.
    """
    import osmium

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"OSM file {path!r} does not exist")
    ways: list[tuple[int, list[int], dict[str, str]]] = []
    loc: dict[int, tuple[float, float]] = {}
    signal_nodes: set[int] = set()
    try:
        for o in osmium.FileProcessor(str(p)).with_locations():
            if isinstance(o, osmium.osm.Node):
                if o.tags.get("highway") == "traffic_signals":
                    signal_nodes.add(o.id)
            elif isinstance(o, osmium.osm.Way):
                hw = o.tags.get("highway")
                if hw not in HIGHWAY_LIMITS_KMH:
                    continue
                refs = []
                for nd in o.nodes:
                    if nd.location.valid():
                        loc[nd.ref] = (nd.lat, nd.lon)
                        refs.append(nd.ref)
                if len(refs) >= 2:
                    ways.append((o.id, refs, dict(o.tags)))
    except RuntimeError as exc:
        raise ValueError(f"OSM file {path!r} is not readable: {exc}") from exc
    if not ways:
        raise ValueError(f"OSM file {path!r} has no drivable highway ways")
    ids = np.array(sorted(loc), dtype=np.int64)
    index = {int(n): i for i, n in enumerate(ids)}
    lat = np.array([loc[int(n)][0] for n in ids])
    lon = np.array([loc[int(n)][1] for n in ids])
    lat0, lon0 = float(lat.mean()), float(lon.mean())
    x, y = to_local(lat, lon, lat0, lon0)
    rows: list[int] = []
    cols: list[int] = []
    lens: list[float] = []
    limits: dict[tuple[int, int], float] = {}
    zones: dict[tuple[int, int], int] = {}
    roundabouts = []
    ring_of: dict[int, int] = {}
    arm_names: dict[int, str] = {}
    for wid, refs, tags in ways:
        hw = tags["highway"]
        nodes = [index[r] for r in refs]
        is_ring = tags.get("junction") in ("roundabout", "circular")
        oneway = tags.get("oneway", "no")
        fwd = True
        back = not (is_ring or oneway in ("yes", "true", "1") or hw in ("motorway", "motorway_link"))
        if oneway == "-1":
            fwd, back = False, True
        limit = (_maxspeed_kmh(tags.get("maxspeed")) or HIGHWAY_LIMITS_KMH[hw]) * KMH
        zone = Zone.ROUNDABOUT if is_ring else (Zone.SLIP if hw.endswith("_link") else _ZONES.get(hw, Zone.URBAN))
        name = tags.get("name") or tags.get("ref") or f"way {wid}"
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
        if is_ring:
            ring = tuple(nodes[:-1] if nodes[0] == nodes[-1] else nodes)
            roundabouts.append((wid, ring, name))
            for n in ring:
                ring_of[n] = wid
        else:
            for n in (nodes[0], nodes[-1], *nodes[1:-1]):
                arm_names.setdefault(n, name)
    n = ids.shape[0]
    graph = csr_matrix((np.asarray(lens), (np.asarray(rows), np.asarray(cols))), shape=(n, n))
    if not roundabouts:
        raise ValueError(f"OSM file {path!r} has no junction=roundabout ways")
    signals = frozenset(index[s] for s in signal_nodes if s in index)
    for arr in (ids, x, y):
        arr.setflags(write=False)  # the network is cached and shared: read-only
    return OsmNetwork(
        lat0,
        lon0,
        ids,
        x,
        y,
        graph,
        MappingProxyType(limits),
        MappingProxyType(zones),
        tuple(roundabouts),
        MappingProxyType(ring_of),
        MappingProxyType(arm_names),
        signals,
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
    # start: a node of the largest strongly reachable set from a random roundabout
    rb = list(net.roundabouts)
    start_ring = rb[int(rng.integers(len(rb)))]
    dist0, _ = dijkstra(net.graph, indices=start_ring[1][0], return_predecessors=True)
    back0 = dijkstra(net.graph.T.tocsr(), indices=start_ring[1][0])
    both = np.isfinite(dist0) & np.isfinite(back0)
    rings = [r for r in rb if all(both[n] for n in r[1])]
    cands = np.flatnonzero(both & (dist0 > 300) & (dist0 < 3000))
    if cands.size == 0 or len(rings) < 2:
        raise ValueError(f"OSM network around roundabout way {start_ring[0]} is too small for a route")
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
    clear, _ = cKDTree(np.c_[net.x_m, net.y_m][list(net.ring_of_node)]).query(np.c_[net.x_m, net.y_m])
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
    # roundabout passes: maximal runs of consecutive path nodes on the same ring
    ring_nodes = {wid: ring for wid, ring, _ in net.roundabouts}
    k = 0
    while k < len(nodes):
        wid = net.ring_of_node.get(nodes[k])
        if wid is None:
            k += 1
            continue
        k1 = k
        while k1 + 1 < len(nodes) and net.ring_of_node.get(nodes[k1 + 1]) == wid:
            k1 += 1
        if k1 > k:
            ring = ring_nodes[wid]
            cx = float(np.mean(net.x_m[list(ring)]))
            cy = float(np.mean(net.y_m[list(ring)]))
            radius = float(np.mean(np.hypot(net.x_m[list(ring)] - cx, net.y_m[list(ring)] - cy)))
            arms = []
            for n in ring:
                if n in net.arm_names:
                    arms.append(
                        (f"{net.arm_names[n]} @{int(net.node_ids[n])}", math.atan2(net.y_m[n] - cy, net.x_m[n] - cx))
                    )
            entry = next((a for a in arms if a[0].endswith(f"@{int(net.node_ids[nodes[k]])}")), None)
            exit_ = next((a for a in arms if a[0].endswith(f"@{int(net.node_ids[nodes[k1]])}")), None)
            b.stops.append({"i": max(raw_index_of_node[k] - 3, 0), "kind": "give_way", "junction_id": f"osm-{wid}"})
            b.junctions.append(
                {
                    "id": f"osm-{wid}",
                    "kind": "roundabout",
                    "cx": cx,
                    "cy": cy,
                    "radius_m": radius,
                    "arms": arms,
                    "entry": entry[0] if entry else "",
                    "exit": exit_[0] if exit_ else "",
                    "i_enter": raw_index_of_node[k],
                    "i_exit": raw_index_of_node[k1],
                    "light": False,
                }
            )
        k = k1 + 1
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
