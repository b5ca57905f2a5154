"""Junction and roundabout geofences: a border polygon with named entry and exit gates (thesis §2.3.3).

The thesis defines "a border manually ... around the junction or roundabout to encompass all entrances and
exits" and stores "the latitude and longitude of the entrances and exits" (§2.3.3, Fig 2-24). A
:class:`Geofence` is that border (a WGS84 polygon, GeoJSON axis order lon/lat) plus its
:class:`Gate` points. Beyond the thesis's manual borders, geofences come from

* GeoJSON (:func:`geofence_from_geojson` / :func:`geofence_to_geojson`), validated with clear errors, and
* OpenStreetMap (:func:`geofences_from_osm`): every ``junction=roundabout`` ring (ways sharing nodes are
  joined) with its connecting arms followed outwards along the road graph; the border is the ring plus the
  arm stubs buffered in a local metric projection, the gates sit on the arms inside the border, and the
  ring itself is the geofence's *core*, which a pass must touch to count as a crossing.

All metric work (buffers, arm lengths) is done in a local azimuthal equidistant projection
(:func:`local_metric_crs`), never in degrees.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
from pyproj import CRS, Transformer
from shapely.geometry import LineString, MultiPoint, Point, Polygon

from pipelines.roadmap import DRIVABLE_HIGHWAYS_KMH

FloatArray = npt.NDArray[np.float64]

#: OSM highway classes a heavy goods vehicle can use to join or leave a roundabout.
TRUCK_HIGHWAYS: frozenset[str] = frozenset(
    {
        "motorway",
        "trunk",
        "primary",
        "secondary",
        "tertiary",
        "unclassified",
        "residential",
        "motorway_link",
        "trunk_link",
        "primary_link",
        "secondary_link",
        "tertiary_link",
        "living_street",
    }
)


#: OSM highway classes of a roundabout's arms and of the roads a pass is map-matched on: every class the road
#: map routes trucks on (:data:`pipelines.roadmap.DRIVABLE_HIGHWAYS_KMH`, service roads included: a truck
#: leaving a yard joins the ring from one), so a geofence has a gate wherever a truck can join or leave
ARM_HIGHWAYS: frozenset[str] = frozenset(DRIVABLE_HIGHWAYS_KMH)


class GeofenceError(ValueError):
    """Base class of geofence input errors (bad GeoJSON, bad geometry, gates outside the border)."""


class MalformedGeoJSONError(GeofenceError):
    """The GeoJSON document does not have the expected structure."""


class SelfIntersectingBorderError(GeofenceError):
    """The border polygon is not a valid simple polygon (self-intersection, too few vertices …)."""


class GateOutsideBorderError(GeofenceError):
    """An entry or exit gate lies outside the border polygon."""


class GateRole(StrEnum):
    """Whether a gate is where vehicles enter the geofence or leave it."""

    ENTRY = "entry"
    EXIT = "exit"


class GeofenceSource(StrEnum):
    """Where a geofence definition came from."""

    MANUAL = "manual"
    OSM = "osm"
    PROPOSED = "proposed"


@dataclass(frozen=True)
class Gate:
    """A named entry or exit point of a geofence (thesis §2.3.3: "entry point 4", "exit point 2").

    Attributes
    ----------
    name : gate name, unique among the gates of the same role of one geofence
    role : :class:`GateRole`
    lat_deg, lon_deg : WGS84 position [deg]
    """

    name: str
    role: GateRole
    lat_deg: float
    lon_deg: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise GeofenceError(f"gate name must be a non-empty string, got {self.name!r}")
        if not (-90.0 <= self.lat_deg <= 90.0):
            raise GeofenceError(f"gate {self.name!r}: lat_deg must be in [-90, 90], got {self.lat_deg!r}")
        if not (-180.0 <= self.lon_deg <= 180.0):
            raise GeofenceError(f"gate {self.name!r}: lon_deg must be in [-180, 180], got {self.lon_deg!r}")


class RoadKind(StrEnum):
    """What a road centre line inside a geofence is (see :class:`GeofenceRoad`)."""

    RING = "ring"  # a way of the roundabout ring
    ARM = "arm"  # an arm: from its ring node outwards, behind an entry and/or exit gate
    ROAD = "road"  # any other road inside the border (a street passing by, a side road joining an arm)


@dataclass(frozen=True)
class GeofenceRoad:
    """A road centre line inside a geofence, for map-matching passes (OSM imports).

    Attributes
    ----------
    kind : :class:`RoadKind`
    line : WGS84 LineString (lon, lat) [deg]; an arm runs from its ring node outwards
    entry_name, exit_name : for an arm, the names of its entry / exit gate (None where traffic cannot
        join / leave the ring on it)
    """

    kind: RoadKind
    line: LineString
    entry_name: str | None = None
    exit_name: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.line, LineString) or self.line.is_empty or len(self.line.coords) < 2:
            raise GeofenceError(f"a geofence road needs a LineString of >= 2 positions, got {self.line!r:.80}")
        if self.kind != RoadKind.ARM and (self.entry_name or self.exit_name):
            raise GeofenceError(f"only an arm has entry/exit gate names, got a {self.kind.value} road with some")


@dataclass(frozen=True)
class Geofence:
    """A junction/roundabout border with entry and exit gates (thesis §2.3.3, Fig 2-24).

    Attributes
    ----------
    geofence_id : stable identifier (``osm-<way id>`` for OSM imports)
    name : human-readable name
    border : WGS84 polygon, coordinates (lon, lat) [deg]; must be valid (no self-intersection)
    gates : entry and exit gates, each inside ``border``; at least one of each role
    core : optional polygon inside the border (e.g. the roundabout ring); when set, a pass through the
        border only counts as a crossing if it touches the core, so roads merely clipping an arm stub
        are not mistaken for roundabout crossings
    source : :class:`GeofenceSource`
    osm_way_ids : the OSM ways of the roundabout ring, for OSM imports
    roads : road centre lines inside the border (ring ways, arms with their gate names, other roads), for
        OSM imports; with them a pass counts only if its map-matched track uses the ring, and its gates are
        the arms it arrived and left on (:mod:`pipelines.fleet.crossings`). Empty for manual borders.

    Raises
    ------
    SelfIntersectingBorderError
        if ``border`` (or ``core``) is not a valid polygon.
    GateOutsideBorderError
        if a gate is not inside the border.
    GeofenceError
        for missing roles or duplicate gate names.
    """

    geofence_id: str
    name: str
    border: Polygon
    gates: tuple[Gate, ...]
    core: Polygon | None = None
    source: GeofenceSource = GeofenceSource.MANUAL
    osm_way_ids: tuple[int, ...] = field(default=())
    roads: tuple[GeofenceRoad, ...] = field(default=())

    def __post_init__(self) -> None:
        if not self.geofence_id:
            raise GeofenceError(f"geofence_id must be a non-empty string, got {self.geofence_id!r}")
        _check_polygon(self.border, f"geofence {self.geofence_id!r} border")
        if self.core is not None:
            _check_polygon(self.core, f"geofence {self.geofence_id!r} core")
        for role in GateRole:
            names = [g.name for g in self.gates if g.role == role]
            if not names:
                raise GeofenceError(f"geofence {self.geofence_id!r}: needs at least one {role.value} gate, got none")
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise GeofenceError(f"geofence {self.geofence_id!r}: duplicate {role.value} gate names {dup}")
        outside = [g for g in self.gates if not self.border.covers(Point(g.lon_deg, g.lat_deg))]
        if outside:
            desc = ", ".join(
                f"{g.role.value} {g.name!r} at (lat {g.lat_deg:.6f}, lon {g.lon_deg:.6f})" for g in outside
            )
            raise GateOutsideBorderError(
                f"geofence {self.geofence_id!r}: gate(s) outside the border: {desc}; "
                "expected every entry/exit point inside the border polygon"
            )
        names_of = {role: {g.name for g in self.gates if g.role == role} for role in GateRole}
        for r in self.roads:
            for role, nm in ((GateRole.ENTRY, r.entry_name), (GateRole.EXIT, r.exit_name)):
                if nm is not None and nm not in names_of[role]:
                    raise GeofenceError(
                        f"geofence {self.geofence_id!r}: arm names {role.value} gate {nm!r}, which does not exist; "
                        f"expected one of {sorted(names_of[role])}"
                    )

    @property
    def entries(self) -> tuple[Gate, ...]:
        """The entry gates."""
        return tuple(g for g in self.gates if g.role == GateRole.ENTRY)

    @property
    def exits(self) -> tuple[Gate, ...]:
        """The exit gates."""
        return tuple(g for g in self.gates if g.role == GateRole.EXIT)

    @property
    def centre_lat_deg(self) -> float:
        """Latitude of the core's (else the border's) centroid [deg]."""
        return float((self.core or self.border).centroid.y)

    @property
    def centre_lon_deg(self) -> float:
        """Longitude of the core's (else the border's) centroid [deg]."""
        return float((self.core or self.border).centroid.x)


def _check_polygon(poly: object, what: str) -> None:
    if not isinstance(poly, Polygon):
        raise GeofenceError(f"{what} must be a shapely Polygon, got {type(poly).__name__}")
    if poly.is_empty or not poly.is_valid:
        reason = shapely.is_valid_reason(poly) if not poly.is_empty else "empty polygon"
        raise SelfIntersectingBorderError(
            f"{what} is not a valid simple polygon: {reason}; expected a closed ring without self-intersections"
        )
    xs, ys = np.asarray(poly.exterior.coords).T
    if xs.min() < -180 or xs.max() > 180 or ys.min() < -90 or ys.max() > 90:
        raise GeofenceError(
            f"{what} has coordinates outside lon [-180, 180] / lat [-90, 90]; "
            "expected GeoJSON (lon, lat) order in degrees"
        )


# --------------------------------------------------------------------------- projections


def local_metric_crs(lat0_deg: float, lon0_deg: float) -> CRS:
    """Azimuthal equidistant CRS centred at (lat0, lon0): metres, negligible distortion over tens of km."""
    return CRS.from_proj4(f"+proj=aeqd +lat_0={lat0_deg:.9f} +lon_0={lon0_deg:.9f} +datum=WGS84 +units=m")


def local_transformers(lat0_deg: float, lon0_deg: float) -> tuple[Transformer, Transformer]:
    """``(to_metric, to_wgs84)`` transformers (``always_xy``: lon/lat ↔ x/y [m]) for :func:`local_metric_crs`."""
    crs = local_metric_crs(lat0_deg, lon0_deg)
    fwd = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    inv = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    return fwd, inv


# --------------------------------------------------------------------------- GeoJSON


def _geojson_obj(doc: str | bytes | Mapping[str, Any]) -> Mapping[str, Any]:
    if isinstance(doc, str | bytes):
        try:
            obj = json.loads(doc)
        except json.JSONDecodeError as exc:
            raise MalformedGeoJSONError(
                f"GeoJSON is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"
            ) from exc
    else:
        obj = doc
    if not isinstance(obj, Mapping):
        raise MalformedGeoJSONError(f"GeoJSON must be an object, got {type(obj).__name__}")
    return obj


def _position(coord: object, where: str) -> tuple[float, float]:
    if (
        not isinstance(coord, Sequence)
        or isinstance(coord, str)
        or len(coord) < 2
        or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in coord[:2])
    ):
        raise MalformedGeoJSONError(f"{where}: a position must be [lon, lat] numbers, got {coord!r}")
    lon, lat = float(coord[0]), float(coord[1])
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise MalformedGeoJSONError(f"{where}: position must be finite, got {coord!r}")
    return lon, lat


def _polygon(geom: Mapping[str, Any], where: str) -> Polygon:
    rings = geom.get("coordinates")
    if not isinstance(rings, Sequence) or isinstance(rings, str) or not rings:
        raise MalformedGeoJSONError(f"{where}: Polygon 'coordinates' must be a non-empty list of rings, got {rings!r}")
    parsed = []
    for k, ring in enumerate(rings):
        if not isinstance(ring, Sequence) or isinstance(ring, str):
            raise MalformedGeoJSONError(f"{where}: ring {k} must be a list of positions, got {ring!r}")
        pts = [_position(c, f"{where} ring {k}") for c in ring]
        if len(pts) < 4 or pts[0] != pts[-1]:
            raise MalformedGeoJSONError(
                f"{where}: ring {k} must be closed (first == last) with ≥ 4 positions, got {len(pts)} positions"
            )
        parsed.append(pts)
    return Polygon(parsed[0], parsed[1:])


def geofence_from_geojson(doc: str | bytes | Mapping[str, Any]) -> Geofence:
    """Parse and validate one geofence from a GeoJSON FeatureCollection.

    Format: a ``FeatureCollection`` whose features are one ``Polygon`` with ``properties.role ==
    "border"`` (and ``id``/``name`` properties), optionally one ``Polygon`` with role ``"core"``, and
    ``Point`` features with role ``"entry"`` or ``"exit"`` and a ``name``. Optional ``LineString`` features with
    role ``"ring"``, ``"arm"`` (properties ``entry``/``exit``: the arm's gate names, or null) or ``"road"`` are
    the :class:`GeofenceRoad` s the crossing matcher map-matches passes on. Coordinates are WGS84 (lon, lat).

    Parameters
    ----------
    doc : JSON text or the decoded object

    Returns
    -------
    Geofence

    Raises
    ------
    MalformedGeoJSONError
        structure, types, missing border, unknown roles.
    SelfIntersectingBorderError
        the border polygon is not simple.
    GateOutsideBorderError
        an entry/exit point lies outside the border.
    """
    obj = _geojson_obj(doc)
    if obj.get("type") != "FeatureCollection":
        raise MalformedGeoJSONError(f"GeoJSON 'type' must be 'FeatureCollection', got {obj.get('type')!r}")
    features = obj.get("features")
    if not isinstance(features, list):
        raise MalformedGeoJSONError(f"'features' must be a list, got {type(features).__name__}")
    border: Polygon | None = None
    core: Polygon | None = None
    props_border: Mapping[str, Any] = {}
    gates: list[Gate] = []
    roads: list[GeofenceRoad] = []
    for i, feat in enumerate(features):
        where = f"features[{i}]"
        if not isinstance(feat, Mapping) or feat.get("type") != "Feature":
            raise MalformedGeoJSONError(f"{where} must be an object with type 'Feature', got {feat!r:.80}")
        geom = feat.get("geometry")
        props = feat.get("properties") or {}
        if not isinstance(geom, Mapping) or not isinstance(props, Mapping):
            raise MalformedGeoJSONError(f"{where}: 'geometry' and 'properties' must be objects")
        role = props.get("role")
        gtype = geom.get("type")
        if role in ("border", "core"):
            if gtype != "Polygon":
                raise MalformedGeoJSONError(f"{where}: a {role} must be a Polygon, got geometry type {gtype!r}")
            poly = _polygon(geom, where)
            if role == "border":
                if border is not None:
                    raise MalformedGeoJSONError(f"{where}: more than one border polygon; expected exactly one")
                border, props_border = poly, props
            else:
                core = poly
        elif role in ("entry", "exit"):
            if gtype != "Point":
                raise MalformedGeoJSONError(f"{where}: an {role} gate must be a Point, got geometry type {gtype!r}")
            lon, lat = _position(geom.get("coordinates"), where)
            name = props.get("name")
            if not isinstance(name, str) or not name:
                raise MalformedGeoJSONError(f"{where}: {role} gate needs a non-empty 'name', got {name!r}")
            gates.append(Gate(name, GateRole(role), lat, lon))
        elif role in {k.value for k in RoadKind}:
            if gtype != "LineString":
                raise MalformedGeoJSONError(f"{where}: a {role} road must be a LineString, got geometry type {gtype!r}")
            coords = geom.get("coordinates")
            if not isinstance(coords, Sequence) or isinstance(coords, str) or len(coords) < 2:
                raise MalformedGeoJSONError(f"{where}: a {role} road needs >= 2 positions, got {coords!r:.80}")
            pts = [_position(c, where) for c in coords]
            names = []
            for key in ("entry", "exit"):
                nm = props.get(key)
                if nm is not None and (not isinstance(nm, str) or not nm):
                    raise MalformedGeoJSONError(f"{where}: {role} '{key}' must be a gate name or null, got {nm!r}")
                names.append(nm)
            roads.append(GeofenceRoad(RoadKind(role), LineString(pts), names[0], names[1]))
        else:
            raise MalformedGeoJSONError(
                f"{where}: properties.role must be one of 'border', 'core', 'entry', 'exit', 'ring', 'arm', 'road', "
                f"got {role!r}"
            )
    if border is None:
        raise MalformedGeoJSONError("no feature with properties.role == 'border'; expected one Polygon border")
    gid = props_border.get("id", obj.get("id"))
    if not isinstance(gid, str | int) or isinstance(gid, bool) or str(gid) == "":
        raise MalformedGeoJSONError(f"border properties.id must be a non-empty string or integer, got {gid!r}")
    name = props_border.get("name", str(gid))
    source = props_border.get("source", GeofenceSource.MANUAL.value)
    if source not in {s.value for s in GeofenceSource}:
        raise MalformedGeoJSONError(
            f"border properties.source must be one of {[s.value for s in GeofenceSource]}, got {source!r}"
        )
    return Geofence(
        str(gid),
        str(name),
        border,
        tuple(gates),
        core=core,
        source=GeofenceSource(source),
        osm_way_ids=tuple(int(w) for w in props_border.get("osm_way_ids", ())),
        roads=tuple(roads),
    )


def geofence_to_geojson(geofence: Geofence) -> dict[str, Any]:
    """The GeoJSON FeatureCollection of ``geofence`` (inverse of :func:`geofence_from_geojson`)."""

    def poly(p: Polygon) -> dict[str, Any]:
        return {
            "type": "Polygon",
            "coordinates": [[list(c) for c in p.exterior.coords]] + [[list(c) for c in r.coords] for r in p.interiors],
        }

    feats: list[dict[str, Any]] = [
        {
            "type": "Feature",
            "geometry": poly(geofence.border),
            "properties": {
                "role": "border",
                "id": geofence.geofence_id,
                "name": geofence.name,
                "source": geofence.source.value,
                "osm_way_ids": list(geofence.osm_way_ids),
            },
        }
    ]
    if geofence.core is not None:
        feats.append({"type": "Feature", "geometry": poly(geofence.core), "properties": {"role": "core"}})
    feats += [
        {
            "type": "Feature",
            "geometry": {"type": "Point", "coordinates": [g.lon_deg, g.lat_deg]},
            "properties": {"role": g.role.value, "name": g.name},
        }
        for g in geofence.gates
    ]
    feats += [
        {
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": [list(c) for c in r.line.coords]},
            "properties": {"role": r.kind.value}
            | ({"entry": r.entry_name, "exit": r.exit_name} if r.kind == RoadKind.ARM else {}),
        }
        for r in geofence.roads
    ]
    return {"type": "FeatureCollection", "features": feats}


# --------------------------------------------------------------------------- OSM import


@dataclass(frozen=True)
class _Way:
    way_id: int
    node_ids: tuple[int, ...]
    lon_deg: FloatArray
    lat_deg: FloatArray
    tags: Mapping[str, str]

    @property
    def oneway(self) -> int:
        """+1 traffic along node order, −1 against it, 0 both directions (OSM conventions)."""
        v = self.tags.get("oneway", "")
        if v in ("yes", "true", "1"):
            return 1
        if v == "-1":
            return -1
        if v == "no":
            return 0
        hw = self.tags.get("highway", "")
        return 1 if hw == "motorway" or self.tags.get("junction") in ("roundabout", "circular") else 0


def _read_osm_highways(path: Path, highways: frozenset[str]) -> list[_Way]:
    import osmium  # local import: only the OSM importer needs it

    out: list[_Way] = []
    fp = osmium.FileProcessor(str(path)).with_locations().with_filter(osmium.filter.KeyFilter("highway"))
    for obj in fp:
        if not isinstance(obj, osmium.osm.Way):
            continue
        tags = dict(obj.tags)
        if tags.get("highway") not in highways and tags.get("junction") != "roundabout":
            continue
        nodes = [n for n in obj.nodes if n.location.valid()]
        if len(nodes) < 2:
            continue
        out.append(
            _Way(
                obj.id,
                tuple(n.ref for n in nodes),
                np.array([n.lon for n in nodes]),
                np.array([n.lat for n in nodes]),
                tags,
            )
        )
    return out


def _group_rings(ways: Sequence[_Way]) -> list[list[_Way]]:
    """Join roundabout ways that share nodes (OSM often splits one ring into several ways)."""
    parent = list(range(len(ways)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    owner: dict[int, int] = {}
    for i, w in enumerate(ways):
        for n in w.node_ids:
            j = owner.setdefault(n, i)
            if j != i:
                parent[find(i)] = find(j)
    groups: dict[int, list[_Way]] = {}
    for i, w in enumerate(ways):
        groups.setdefault(find(i), []).append(w)
    return sorted(groups.values(), key=lambda g: min(w.way_id for w in g))


@dataclass(frozen=True)
class _Arm:
    xy_m: FloatArray  # (n, 2) polyline from the ring node outwards [m]
    direction: int  # +1 traffic leaves the ring (exit), −1 enters (entry), 0 both
    road: str
    ring_node_id: int
    node_ids: tuple[int, ...] = ()  # the OSM nodes of the polyline


def _follow_arm(
    start_node: int,
    way: _Way,
    idx: int,
    step: int,
    xy_of: Mapping[int, FloatArray],
    ways_at: Mapping[int, list[tuple[_Way, int]]],
    ring_nodes: frozenset[int],
    all_ring_nodes: frozenset[int],
    length_m: float,
) -> _Arm:
    """Walk along the road graph from a ring node, away from the ring, for ``length_m`` metres."""
    pts = [xy_of[start_node]]
    nodes = [start_node]
    direction = way.oneway * step  # +1: node order points away from the ring → traffic exits
    road = way.tags.get("name") or way.tags.get("ref") or way.tags.get("highway", "")
    travelled = 0.0
    cur_way, i, s = way, idx, step
    visited = {way.way_id}
    while True:
        j = i + s
        if 0 <= j < len(cur_way.node_ids):
            nid = cur_way.node_ids[j]
            p = xy_of[nid]
            travelled += float(np.hypot(*(p - pts[-1])))
            pts.append(p)
            nodes.append(nid)
            i = j
            if travelled >= length_m or (nid in all_ring_nodes and nid not in ring_nodes):
                break
            continue
        # end of way: continue on the straightest non-roundabout way from this node
        nid = cur_way.node_ids[i]
        heading = pts[-1] - pts[-2]
        best: tuple[float, _Way, int, int] | None = None
        for w2, k in ways_at.get(nid, []):
            if w2.way_id in visited or w2.tags.get("junction") == "roundabout":
                continue
            for s2 in (1, -1):
                if 0 <= k + s2 < len(w2.node_ids):
                    d = xy_of[w2.node_ids[k + s2]] - xy_of[nid]
                    cos = float(np.dot(heading, d) / (np.hypot(*heading) * np.hypot(*d) + 1e-9))
                    if best is None or cos > best[0]:
                        best = (cos, w2, k, s2)
        if best is None or best[0] < 0.0:
            break
        _, cur_way, i, s = best
        visited.add(cur_way.way_id)
    return _Arm(np.array(pts), direction, road, start_node, tuple(nodes))


def _place_gate(
    placed: list[tuple[GateRole, FloatArray, str]],
    gates: list[Gate],
    role: GateRole,
    xy: FloatArray,
    name: str,
    merge_m: float,
    inv: Transformer,
) -> str:
    """Add a gate unless a same-role gate lies within ``merge_m`` (arms merging before the border); its name."""
    for r, p, n in placed:
        if r == role and float(np.hypot(*(p - xy))) < merge_m:
            return n
    placed.append((role, xy, name))
    glon, glat = inv.transform(xy[0], xy[1])
    gates.append(Gate(name, role, float(glat), float(glon)))
    return name


def _point_at_distance(xy_m: FloatArray, d_m: float) -> FloatArray:
    seg = np.hypot(*np.diff(xy_m, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    d = min(d_m, float(cum[-1]))
    return np.array([np.interp(d, cum, xy_m[:, 0]), np.interp(d, cum, xy_m[:, 1])])


@dataclass(frozen=True)
class OsmArm:
    """One arm of an OSM roundabout: the road polyline from the ring node outwards.

    Attributes
    ----------
    entry_name : name of its entry gate, None if traffic cannot join the ring here (one-way away)
    exit_name : name of its exit gate, None if traffic cannot leave the ring here
    ring_node_id : OSM id of the ring node where the arm meets the roundabout
    lat_deg, lon_deg : WGS84 polyline from the ring node outwards [deg]
    """

    entry_name: str | None
    exit_name: str | None
    ring_node_id: int
    lat_deg: FloatArray
    lon_deg: FloatArray


@dataclass(frozen=True)
class OsmRoundabout:
    """A roundabout imported from OSM: its :class:`Geofence` and the arm geometry behind the gates."""

    geofence: Geofence
    arms: tuple[OsmArm, ...]


def geofences_from_osm(
    path: str | Path,
    *,
    arm_length_m: float = 60.0,
    corridor_halfwidth_m: float = 15.0,
    ring_buffer_m: float = 12.0,
    gate_offset_m: float = 10.0,
    merge_gates_m: float = 8.0,
    highways: Iterable[str] = ARM_HIGHWAYS,
) -> tuple[Geofence, ...]:
    """Import every ``junction=roundabout`` ring of an OSM extract as a :class:`Geofence` (thesis §2.3.3).

    See :func:`roundabouts_from_osm` (same parameters), which also returns the arm geometry.
    """
    return tuple(
        r.geofence
        for r in roundabouts_from_osm(
            path,
            arm_length_m=arm_length_m,
            corridor_halfwidth_m=corridor_halfwidth_m,
            ring_buffer_m=ring_buffer_m,
            gate_offset_m=gate_offset_m,
            merge_gates_m=merge_gates_m,
            highways=highways,
        )
    )


def roundabouts_from_osm(
    path: str | Path,
    *,
    arm_length_m: float = 60.0,
    corridor_halfwidth_m: float = 15.0,
    ring_buffer_m: float = 12.0,
    gate_offset_m: float = 10.0,
    merge_gates_m: float = 8.0,
    highways: Iterable[str] = ARM_HIGHWAYS,
) -> tuple[OsmRoundabout, ...]:
    """Import every ``junction=roundabout`` ring of an OSM extract as a :class:`Geofence` (thesis §2.3.3).

    The roundabout ways are read with ``osmium``; ways sharing nodes are joined into one ring. Each highway
    way touching the ring (not itself part of it) is an *arm*; it is followed outwards along the road graph
    (straightest continuation at way ends, stopping at another roundabout) for ``arm_length_m``. The border
    is the ring polygon buffered by ``ring_buffer_m`` united with the arm polylines buffered by
    ``corridor_halfwidth_m`` — a corridor shaped like the thesis's hand-drawn borders, "incorporating as much
    of the approach/exit roads as possible" without swallowing parallel streets. Each arm gets a gate
    ``gate_offset_m`` before its end: an entry gate if traffic may flow towards the ring (OSM ``oneway``),
    an exit gate if it may flow away, both for two-way roads. Gates are named ``arm<k>`` (clockwise from
    north, with the road name when tagged). The ring (buffered by ``ring_buffer_m``) is the ``core``.

    Parameters
    ----------
    path : OSM PBF/XML file, e.g. ``pipelines.DATA_DIR / "osm/monaco.osm.pbf"``
    arm_length_m : how far each arm is followed from the ring [m]
    corridor_halfwidth_m : half width of the arm corridors [m] (GPS error plus carriageway)
    ring_buffer_m : buffer around the ring's centre line [m]
    gate_offset_m : distance of a gate from the arm's outer end, inside the border [m]
    merge_gates_m : gates of the same role closer than this are merged into one (arms that join before
        the border cannot be told apart by the fix where the track crosses it) [m]
    highways : OSM ``highway`` values accepted as arms

    Returns
    -------
    tuple of OsmRoundabout, one per ring that has at least one entry and one exit, ordered by smallest way id.

    Raises
    ------
    FileNotFoundError
        if ``path`` does not exist.
    GeofenceError
        for non-positive lengths.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"OSM extract {path} does not exist")
    for nm, v in (
        ("arm_length_m", arm_length_m),
        ("corridor_halfwidth_m", corridor_halfwidth_m),
        ("ring_buffer_m", ring_buffer_m),
        ("gate_offset_m", gate_offset_m),
        ("merge_gates_m", merge_gates_m),
    ):
        if not v > 0:
            raise GeofenceError(f"{nm} must be > 0 [m], got {v!r}")
    if gate_offset_m >= arm_length_m:
        raise GeofenceError(f"gate_offset_m ({gate_offset_m}) must be < arm_length_m ({arm_length_m})")
    ways = _read_osm_highways(path, frozenset(highways))
    rings = _group_rings([w for w in ways if w.tags.get("junction") == "roundabout"])
    if not rings:
        return ()
    all_lon = np.concatenate([w.lon_deg for w in ways])
    all_lat = np.concatenate([w.lat_deg for w in ways])
    lat0, lon0 = float(np.median(all_lat)), float(np.median(all_lon))
    fwd, inv = local_transformers(lat0, lon0)
    xy_of: dict[int, FloatArray] = {}
    ways_at: dict[int, list[tuple[_Way, int]]] = {}
    for w in ways:
        x, y = fwd.transform(w.lon_deg, w.lat_deg)
        for k, nid in enumerate(w.node_ids):
            xy_of[nid] = np.array([x[k], y[k]])
            ways_at.setdefault(nid, []).append((w, k))
    all_ring_nodes = frozenset(n for g in rings for w in g for n in w.node_ids)
    # every non-ring road segment, for the roads inside each border that are no arm (map-matching)
    seg_way: list[int] = []
    seg_k: list[int] = []
    for wi, w in enumerate(ways):
        if w.tags.get("junction") != "roundabout":
            seg_way += [wi] * (len(w.node_ids) - 1)
            seg_k += list(range(len(w.node_ids) - 1))
    seg_lines = [
        LineString([xy_of[ways[wi].node_ids[k]], xy_of[ways[wi].node_ids[k + 1]]])
        for wi, k in zip(seg_way, seg_k, strict=True)
    ]
    seg_tree = shapely.STRtree(seg_lines)

    def to_wgs84(xy: FloatArray) -> LineString:
        lon, lat = inv.transform(xy[:, 0], xy[:, 1])
        return LineString(np.c_[lon, lat])

    out: list[OsmRoundabout] = []
    for group in rings:
        ring_nodes = frozenset(n for w in group for n in w.node_ids)
        ring_ids = {w.way_id for w in group}
        ring_lines = [LineString([xy_of[n] for n in w.node_ids]) for w in group]
        core_m = shapely.union_all([ln.buffer(ring_buffer_m) for ln in ring_lines])
        hull = MultiPoint([xy_of[n] for n in ring_nodes]).convex_hull
        core_m = shapely.union_all([core_m, hull.buffer(0)]) if hull.area > 0 else core_m
        core_m = Polygon(core_m.exterior) if isinstance(core_m, Polygon) else core_m.convex_hull
        centre = np.array(core_m.centroid.coords[0])
        arms: list[_Arm] = []
        for nid in sorted(ring_nodes):
            for w, k in ways_at.get(nid, []):
                if w.way_id in ring_ids or w.tags.get("junction") == "roundabout":
                    continue
                for step in (1, -1):
                    if 0 <= k + step < len(w.node_ids) and w.node_ids[k + step] not in ring_nodes:
                        arms.append(
                            _follow_arm(nid, w, k, step, xy_of, ways_at, ring_nodes, all_ring_nodes, arm_length_m)
                        )
        arms = [a for a in arms if len(a.xy_m) >= 2]
        if not arms:
            continue
        corridors = [LineString(a.xy_m).buffer(corridor_halfwidth_m) for a in arms]
        border_m = shapely.union_all([core_m, *corridors])
        if not isinstance(border_m, Polygon):
            border_m = max(border_m.geoms, key=lambda g: g.area)
        border_m = shapely.union_all([Polygon(border_m.exterior).simplify(0.5), core_m])  # keep the core inside
        border_m = Polygon(border_m.exterior) if isinstance(border_m, Polygon) else border_m.convex_hull
        # gates: clockwise from north around the ring centre
        gate_xy = [
            _point_at_distance(
                a.xy_m,
                max(
                    float(np.hypot(*np.diff(a.xy_m, axis=0).T).sum()) - gate_offset_m,
                    0.5 * float(np.hypot(*np.diff(a.xy_m, axis=0).T).sum()),
                ),
            )
            for a in arms
        ]
        bearing = [math.degrees(math.atan2(p[0] - centre[0], p[1] - centre[1])) % 360 for p in gate_xy]
        order = np.argsort(bearing, kind="stable")
        gates: list[Gate] = []
        placed: list[tuple[GateRole, FloatArray, str]] = []
        osm_arms: list[OsmArm] = []
        for rank, a_i in enumerate(order, start=1):
            arm, gxy = arms[a_i], gate_xy[a_i]
            name = f"arm{rank}" + (f" {arm.road}" if arm.road else "")
            entry_name = (
                _place_gate(placed, gates, GateRole.ENTRY, gxy, name, merge_gates_m, inv)
                if arm.direction <= 0
                else None
            )
            exit_name = (
                _place_gate(placed, gates, GateRole.EXIT, gxy, name, merge_gates_m, inv) if arm.direction >= 0 else None
            )
            alon, alat = inv.transform(arm.xy_m[:, 0], arm.xy_m[:, 1])
            osm_arms.append(OsmArm(entry_name, exit_name, arm.ring_node_id, np.asarray(alat), np.asarray(alon)))
        if not any(g.role == GateRole.ENTRY for g in gates) or not any(g.role == GateRole.EXIT for g in gates):
            continue
        # the roads inside the border: ring ways, the arms (with their gates) and every other road segment
        roads = [GeofenceRoad(RoadKind.RING, to_wgs84(np.asarray(ln.coords))) for ln in ring_lines]
        roads += [
            GeofenceRoad(RoadKind.ARM, to_wgs84(arms[a_i].xy_m), oa.entry_name, oa.exit_name)
            for a_i, oa in zip(order, osm_arms, strict=True)
        ]
        on_arm = {frozenset(p) for a in arms for p in zip(a.node_ids[:-1], a.node_ids[1:], strict=True)}
        hits = sorted(
            (seg_way[q], seg_k[q])
            for q in seg_tree.query(border_m, predicate="intersects").tolist()
            if frozenset(ways[seg_way[q]].node_ids[seg_k[q] : seg_k[q] + 2]) not in on_arm
        )
        run: list[int] = []
        for h, (wi, k) in enumerate(hits):  # consecutive segments of one way: one polyline
            run.append(k)
            if h + 1 == len(hits) or hits[h + 1] != (wi, k + 1):
                nodes = ways[wi].node_ids[run[0] : run[-1] + 2]
                roads.append(GeofenceRoad(RoadKind.ROAD, to_wgs84(np.array([xy_of[n] for n in nodes]))))
                run = []
        border = shapely.transform(border_m, lambda xy: np.c_[inv.transform(xy[:, 0], xy[:, 1])])
        core = shapely.transform(core_m, lambda xy: np.c_[inv.transform(xy[:, 0], xy[:, 1])])
        wid = min(ring_ids)
        names = sorted({w.tags["name"] for w in group if "name" in w.tags})
        border = border if border.is_valid else border.buffer(0)
        gf = Geofence(
            f"osm-{wid}",
            names[0] if names else f"roundabout {wid}",
            border,
            tuple(gates),
            core=core if core.is_valid else None,
            source=GeofenceSource.OSM,
            osm_way_ids=tuple(sorted(ring_ids)),
            roads=tuple(roads),
        )
        out.append(OsmRoundabout(gf, tuple(osm_arms)))
    return tuple(out)


def osm_junction_nodes(path: str | Path, *, highways: Iterable[str] = TRUCK_HIGHWAYS) -> tuple[FloatArray, FloatArray]:
    """Positions (lat_deg, lon_deg) [deg] of OSM nodes where three or more road segments of ``highways`` meet.

    These are the map's junctions (intersections and roundabout arm nodes); :func:`pipelines.fleet.proposals.
    propose_geofences` can use them to tell junctions from bends.

    Raises
    ------
    FileNotFoundError
        if ``path`` does not exist.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"OSM extract {path} does not exist")
    ways = _read_osm_highways(path, frozenset(highways))
    ids = np.concatenate([np.asarray(w.node_ids, dtype=np.int64) for w in ways])
    lat = np.concatenate([w.lat_deg for w in ways])
    lon = np.concatenate([w.lon_deg for w in ways])
    # undirected segment ends per node: interior nodes of a way add 2, its end nodes 1
    ends = np.concatenate(
        [np.r_[1, np.full(len(w.node_ids) - 2, 2), 1] if len(w.node_ids) > 1 else np.zeros(1) for w in ways]
    )
    uniq, inv, _ = np.unique(ids, return_inverse=True, return_counts=True)
    degree = np.bincount(inv, weights=ends)
    first = np.zeros(uniq.size, dtype=np.int64)
    first[inv[::-1]] = np.arange(ids.size)[::-1]
    sel = degree >= 3
    return lat[first[sel]], lon[first[sel]]
