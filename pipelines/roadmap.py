"""The road map of an OpenStreetMap extract: drivable ways, their graph and the junctions on it.

One reading of an ``.osm.pbf`` extract (``osmium``) serves the emulator (routes and their ground truth),
the trip pipeline (map-matched junction detection, thesis §2.3.2) and the fleet steps (proposals), so the
three agree on what a junction is:

* **roundabout**: the ``junction=roundabout``/``circular`` ways of one ring (OSM often draws a ring as
  several ways; ways sharing nodes are merged), id ``osm-<smallest way id>``;
* **mini_roundabout**: a node tagged ``highway=mini_roundabout`` (a painted ring, 3–22 m), id ``node-<id>``;
* **intersection**: where three or more segment ends of *junction roads* (the truck-usable classes of
  :data:`JUNCTION_HIGHWAYS`, not service roads or driveways) meet; intersection nodes closer than
  ``cluster_m`` (a dual carriageway crossing another is several nodes) are one junction, id ``node-<id>``.

Each junction has its centre, radius (largest node distance from the centre, at least a few metres) and
arms: the ways leaving it, named ``"<road name> @<OSM node id>"`` after the junction node they touch.
Everything metric is in a local azimuthal-equidistant frame around the extract's mean node position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.cluster.hierarchy import fcluster, linkage

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: drivable highway classes and their default speed limit for a heavy truck [km/h]
DRIVABLE_HIGHWAYS_KMH: dict[str, float] = {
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

#: classes whose meeting makes a junction a truck passes (service roads and driveways do not)
JUNCTION_HIGHWAYS: frozenset[str] = frozenset(DRIVABLE_HIGHWAYS_KMH) - {"service"}


class RoadMapError(ValueError):
    """An OSM extract that cannot be read or has no drivable roads."""


@dataclass(frozen=True)
class MapWay:
    """A drivable OSM way: node indices into the map's node arrays, highway class, name, direction."""

    way_id: int
    nodes: IntArray
    highway: str
    name: str
    oneway: int  # +1 along node order, -1 against it, 0 both ways
    ring: bool  # junction=roundabout/circular
    maxspeed_kmh: float | None


@dataclass(frozen=True)
class MapArm:
    """One way leaving a junction: its name (``"<road> @<node id>"``), bearing from the centre [deg] and way id."""

    name: str
    bearing_deg: float
    way_id: int
    node: int  # the junction node the arm touches (map node index)


@dataclass(frozen=True)
class MapJunction:
    """A junction of the map: kind (roundabout | mini_roundabout | intersection), nodes, centre, radius, arms."""

    id: str
    kind: str
    nodes: tuple[int, ...]
    x_m: float
    y_m: float
    lat_deg: float
    lon_deg: float
    radius_m: float
    arms: tuple[MapArm, ...]
    signals: bool


@dataclass(frozen=True, eq=False)
class RoadMap:
    """The drivable roads of an OSM extract and their junctions (see the module docstring).

    Attributes
    ----------
    source : the extract's path
    lat0, lon0 : origin of the local frame [deg]
    node_ids : OSM node id per map node (sorted), lat_deg/lon_deg [deg], x_m/y_m [m] in the local frame
    ways : the drivable ways
    seg_a, seg_b, seg_way : undirected segments between consecutive way nodes (map node indices, way index)
    signal_nodes, mini_nodes : nodes tagged ``highway=traffic_signals`` / ``highway=mini_roundabout``
    junctions : the map's junctions; junction_of_node : junction index per node (−1 for none)
    """

    source: str
    lat0: float
    lon0: float
    node_ids: IntArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    ways: tuple[MapWay, ...]
    seg_a: IntArray
    seg_b: IntArray
    seg_way: IntArray
    signal_nodes: frozenset[int]
    mini_nodes: frozenset[int]
    junctions: tuple[MapJunction, ...]
    junction_of_node: IntArray

    @property
    def name(self) -> str:
        return Path(self.source).name

    def to_local(self, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """WGS84 [deg] → the map's local frame [m]."""
        fwd, _ = _transformers(self.lat0, self.lon0)
        x, y = fwd.transform(np.asarray(lon_deg, dtype=np.float64), np.asarray(lat_deg, dtype=np.float64))
        return np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)

    def covers(self, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, margin_m: float = 200.0) -> float:
        """Share of the finite positions within ``margin_m`` [m] of the map's bounding box."""
        lat = np.asarray(lat_deg, dtype=np.float64)
        lon = np.asarray(lon_deg, dtype=np.float64)
        ok = np.isfinite(lat) & np.isfinite(lon)
        if not ok.any():
            return 0.0
        x, y = self.to_local(lat[ok], lon[ok])
        inside = (
            (x >= self.x_m.min() - margin_m)
            & (x <= self.x_m.max() + margin_m)
            & (y >= self.y_m.min() - margin_m)
            & (y <= self.y_m.max() + margin_m)
        )
        return float(np.mean(inside))


@lru_cache(maxsize=32)
def _transformers(lat0: float, lon0: float) -> tuple[Any, Any]:
    from pyproj import Transformer

    aeqd = f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m"
    return (
        Transformer.from_crs("EPSG:4326", aeqd, always_xy=True),
        Transformer.from_crs(aeqd, "EPSG:4326", always_xy=True),
    )


def _maxspeed_kmh(tag: str | None) -> float | None:
    if not tag:
        return None
    t = tag.strip().lower()
    try:
        if t.endswith("mph"):
            return float(t[:-3].strip()) * 1.609344
        return float(t.split()[0])
    except ValueError:
        return None


def _oneway(tags: dict[str, str], ring: bool) -> int:
    v = tags.get("oneway", "no")
    if v in ("yes", "true", "1"):
        return 1
    if v == "-1":
        return -1
    if ring or tags.get("highway") in ("motorway", "motorway_link"):
        return 1
    return 0


def _bearing_deg(dx: float, dy: float) -> float:
    return math.degrees(math.atan2(dx, dy)) % 360.0


@lru_cache(maxsize=4)
def load_road_map(path: str, cluster_m: float = 12.0) -> RoadMap:
    """Read the drivable roads and junctions of an OSM extract (cached per path).

    Raises
    ------
    RoadMapError
        naming the file if it does not exist, cannot be read or has no drivable ways.
    """
    import osmium

    p = Path(path)
    if not p.is_file():
        raise RoadMapError(f"OSM file {path!r} does not exist")
    raw_ways: list[tuple[int, list[int], dict[str, str]]] = []
    loc: dict[int, tuple[float, float]] = {}
    signal_ids: set[int] = set()
    mini_ids: set[int] = set()
    try:
        for o in osmium.FileProcessor(str(p)).with_locations():
            if isinstance(o, osmium.osm.Node):
                hw = o.tags.get("highway")
                if hw == "traffic_signals":
                    signal_ids.add(o.id)
                elif hw == "mini_roundabout":
                    mini_ids.add(o.id)
            elif isinstance(o, osmium.osm.Way):
                if o.tags.get("highway") not in DRIVABLE_HIGHWAYS_KMH:
                    continue
                refs = []
                for nd in o.nodes:
                    if nd.location.valid():
                        loc[nd.ref] = (nd.lat, nd.lon)
                        refs.append(nd.ref)
                if len(refs) >= 2:
                    raw_ways.append((o.id, refs, dict(o.tags)))
    except RuntimeError as exc:
        raise RoadMapError(f"OSM file {path!r} is not readable: {exc}") from exc
    if not raw_ways:
        raise RoadMapError(f"OSM file {path!r} has no drivable highway ways")
    ids = np.array(sorted(loc), dtype=np.int64)
    index = {int(n): i for i, n in enumerate(ids)}
    lat = np.array([loc[int(n)][0] for n in ids])
    lon = np.array([loc[int(n)][1] for n in ids])
    lat0, lon0 = float(lat.mean()), float(lon.mean())
    fwd, _ = _transformers(lat0, lon0)
    xx, yy = fwd.transform(lon, lat)
    x, y = np.asarray(xx, dtype=np.float64), np.asarray(yy, dtype=np.float64)
    ways = []
    for wid, refs, tags in raw_ways:
        ring = tags.get("junction") in ("roundabout", "circular")
        ways.append(
            MapWay(
                wid,
                np.array([index[r] for r in refs], dtype=np.int64),
                tags["highway"],
                tags.get("name") or tags.get("ref") or f"way {wid}",
                _oneway(tags, ring),
                ring,
                _maxspeed_kmh(tags.get("maxspeed")),
            )
        )
    seg_a = np.concatenate([w.nodes[:-1] for w in ways])
    seg_b = np.concatenate([w.nodes[1:] for w in ways])
    seg_way = np.concatenate([np.full(w.nodes.size - 1, k, dtype=np.int64) for k, w in enumerate(ways)])
    keep = seg_a != seg_b
    seg_a, seg_b, seg_way = seg_a[keep], seg_b[keep], seg_way[keep]
    signals = frozenset(index[s] for s in signal_ids if s in index)
    minis = frozenset(index[s] for s in mini_ids if s in index)
    junctions, of_node = _junctions(ids, x, y, lat0, lon0, ways, seg_a, seg_b, seg_way, signals, minis, cluster_m)
    for arr in (ids, lat, lon, x, y, seg_a, seg_b, seg_way, of_node):
        arr.setflags(write=False)  # cached and shared: read-only
    return RoadMap(
        str(p), lat0, lon0, ids, lat, lon, x, y, tuple(ways), seg_a, seg_b, seg_way, signals, minis, junctions, of_node
    )


def ring_groups(ways: tuple[MapWay, ...] | list[MapWay]) -> list[list[int]]:
    """Indices of the ring ways (``junction=roundabout``) grouped into rings: ways sharing a node are one ring."""
    ring_idx = [k for k, w in enumerate(ways) if w.ring]
    parent = {k: k for k in ring_idx}

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    owner: dict[int, int] = {}
    for k in ring_idx:
        for n in ways[k].nodes.tolist():
            j = owner.setdefault(n, k)
            if j != k:
                parent[find(k)] = find(j)
    groups: dict[int, list[int]] = {}
    for k in ring_idx:
        groups.setdefault(find(k), []).append(k)
    return sorted(groups.values(), key=lambda g: min(ways[k].way_id for k in g))


def _junctions(
    ids: IntArray,
    x: FloatArray,
    y: FloatArray,
    lat0: float,
    lon0: float,
    ways: list[MapWay],
    seg_a: IntArray,
    seg_b: IntArray,
    seg_way: IntArray,
    signals: frozenset[int],
    minis: frozenset[int],
    cluster_m: float,
) -> tuple[tuple[MapJunction, ...], IntArray]:
    n = ids.size
    _, inv = _transformers(lat0, lon0)
    of_node = np.full(n, -1, dtype=np.int64)
    groups: list[tuple[str, str, list[int]]] = []
    # roundabouts: merged rings
    for g in ring_groups(ways):
        nodes = sorted({int(v) for k in g for v in ways[k].nodes.tolist()})
        groups.append((f"osm-{min(ways[k].way_id for k in g)}", "roundabout", nodes))
    on_ring = np.zeros(n, dtype=bool)
    for _, _, nodes in groups:
        on_ring[nodes] = True
    for m in sorted(minis):
        if not on_ring[m]:
            groups.append((f"node-{int(ids[m])}", "mini_roundabout", [m]))
            on_ring[m] = True
    # intersections: degree >= 3 over junction roads (distinct neighbours), clustered
    jr = np.array([ways[k].highway in JUNCTION_HIGHWAYS for k in seg_way], dtype=bool)
    a, b = seg_a[jr], seg_b[jr]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    pairs = np.unique(lo * n + hi)
    deg = np.bincount(np.concatenate([pairs // n, pairs % n]), minlength=n)
    cand = np.flatnonzero((deg >= 3) & ~on_ring)
    if cand.size:
        pts = np.c_[x[cand], y[cand]]
        lab = (
            np.zeros(1, dtype=np.int64)
            if cand.size == 1
            else fcluster(linkage(pts, method="single"), t=cluster_m, criterion="distance").astype(np.int64) - 1
        )
        for k in range(int(lab.max()) + 1):
            nodes = sorted(cand[lab == k].tolist())
            groups.append((f"node-{int(ids[nodes[0]])}", "intersection", nodes))
    # node → junction; rings keep their nodes even if an intersection cluster would touch them
    out: list[MapJunction] = []
    ways_at: dict[int, list[int]] = {}
    for s in range(seg_a.size):
        ways_at.setdefault(int(seg_a[s]), []).append(s)
        ways_at.setdefault(int(seg_b[s]), []).append(s)
    ring_way_ids = {k for k, w in enumerate(ways) if w.ring}
    for jid, kind, nodes in groups:
        ji = len(out)
        of_node[nodes] = ji
        cx, cy = float(np.mean(x[nodes])), float(np.mean(y[nodes]))
        radius = float(max(np.max(np.hypot(x[nodes] - cx, y[nodes] - cy)), 3.0 if kind == "mini_roundabout" else 5.0))
        node_set = set(nodes)
        arms: list[MapArm] = []
        seen: set[tuple[int, int]] = set()
        for v in nodes:
            for s in ways_at.get(v, []):
                other = int(seg_b[s]) if int(seg_a[s]) == v else int(seg_a[s])
                w = int(seg_way[s])
                if other in node_set or (kind == "roundabout" and w in ring_way_ids):
                    continue
                if (w, v) in seen:
                    continue
                seen.add((w, v))
                arms.append(
                    MapArm(
                        f"{ways[w].name} @{int(ids[v])}",
                        _bearing_deg(float(x[other] - cx), float(y[other] - cy)),
                        ways[w].way_id,
                        v,
                    )
                )
        clon, clat = inv.transform(cx, cy)
        out.append(
            MapJunction(
                jid,
                kind,
                tuple(nodes),
                cx,
                cy,
                float(clat),
                float(clon),
                radius,
                tuple(sorted(arms, key=lambda a: a.bearing_deg)),
                bool(node_set & signals),
            )
        )
    return tuple(out), of_node


@dataclass(frozen=True)
class JunctionPass:
    """A passage of a path through a junction of the map.

    Attributes
    ----------
    junction : index into ``RoadMap.junctions``
    k_first, k_last : path positions of the first and last junction node passed
    entry_arm, exit_arm : arm names (``"<road> @<node id>"``) the path came from and left on ("" at a path end)
    """

    junction: int
    k_first: int
    k_last: int
    entry_arm: str
    exit_arm: str


def junction_passes(road_map: RoadMap, path: list[int] | IntArray, max_gap_nodes: int = 3) -> list[JunctionPass]:
    """The junctions a node path passes, in order: runs of path nodes of the same junction.

    Consecutive hits of one junction separated by at most ``max_gap_nodes`` other nodes (shape nodes between
    two nodes of a dual-carriageway crossing) are one pass. ``path`` holds map node indices.
    """
    p = np.asarray(path, dtype=np.int64)
    if p.size == 0:
        return []
    jn = road_map.junction_of_node[p]
    hits = np.flatnonzero(jn >= 0)
    out: list[JunctionPass] = []
    k = 0
    while k < hits.size:
        j = int(jn[hits[k]])
        k1 = k
        while k1 + 1 < hits.size and int(jn[hits[k1 + 1]]) == j and hits[k1 + 1] - hits[k1] <= max_gap_nodes + 1:
            k1 += 1
        a, b = int(hits[k]), int(hits[k1])
        out.append(JunctionPass(j, a, b, _arm_name(road_map, p, a, -1, j), _arm_name(road_map, p, b, +1, j)))
        k = k1 + 1
    return out


def _arm_name(road_map: RoadMap, p: IntArray, k: int, step: int, j: int) -> str:
    """Name of the arm of junction ``j`` on which the path arrives at (step −1) / leaves from (+1) position k."""
    k2 = k + step
    if not 0 <= k2 < p.size:
        return ""
    v, other = int(p[k]), int(p[k2])
    arms = road_map.junctions[j].arms
    cand = [a for a in arms if a.node == v]
    if not cand:
        return ""
    # the arm whose way holds the segment (v, other)
    sa, sb, sw = road_map.seg_a, road_map.seg_b, road_map.seg_way
    seg = np.flatnonzero(((sa == v) & (sb == other)) | ((sa == other) & (sb == v)))
    wids = {road_map.ways[int(w)].way_id for w in sw[seg]}
    for a in cand:
        if a.way_id in wids:
            return a.name
    return cand[0].name
