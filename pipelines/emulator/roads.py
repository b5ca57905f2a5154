"""Roads for the emulator: generated round-trip routes, OSM routes, true road elevation and a coarse DEM.

A :class:`Route` is a path sampled every metre with its speed limit, road zone, signed curvature
(positive = turning left), bearing, true road elevation and gradient, plus its junctions
(roundabouts with centre, radius and named arms; T-junctions; crossroads), traffic lights and
give-way lines. Geometry is built as a polyline in a local metric frame (azimuthal equidistant around
the route origin, so distances are metres, not degrees), resampled at 1 m and smoothed so curvature is
continuous: the lateral acceleration ``a = v² κ`` the truck feels (thesis §2.3.2) then matches the GPS
heading rate.

Elevation (thesis §2.2.3): the ground is a smooth random terrain field; the road follows it through
a long smoothing window with a gradient cap, so it runs in cuttings and on embankments where the
ground is rough. :attr:`Route.dem` is a coarse raster of the *ground* (≈ 90 m cells, integer metres,
like SRTM), so a gradient taken from it disagrees with the road — as Google/DEM elevations disagreed
in the thesis.

Generated routes are UK-like (left-hand traffic, clockwise roundabouts, 30/40 mph streets, 50 mph
single carriageways for HGVs); target speeds and stops of the rural and motorway legs come from the
VECTO Regional Delivery and Long Haul mission profiles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from functools import lru_cache
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.ndimage import gaussian_filter1d, uniform_filter1d

from pipelines import DATA_DIR

FloatArray = npt.NDArray[np.float64]

MPH = 0.44704  # [m/s per mph]
KMH = 1.0 / 3.6


class Zone(IntEnum):
    """Road type at a point of the route (drives speed choice and cruise-control use)."""

    URBAN = 0
    RURAL = 1
    DUAL = 2
    MOTORWAY = 3
    ROUNDABOUT = 4
    JUNCTION = 5
    SLIP = 6
    YARD = 7


@dataclass(frozen=True)
class Arm:
    """One arm of a junction: its name and where it leaves the junction."""

    name: str
    bearing_deg: float  # direction from the junction centre to the arm, clockwise from north [deg]
    lat_deg: float
    lon_deg: float


@dataclass(frozen=True)
class Junction:
    """A junction the route crosses, with the pass geometry.

    ``kind`` is ``"roundabout"``, ``"t_junction"`` or ``"crossroads"``; ``s_enter_m``/``s_exit_m`` are
    the route positions [m] where the truck enters and leaves the junction area (the circulating
    carriageway for a roundabout); ``entry_arm``/``exit_arm`` are arm names.
    """

    id: str
    kind: str
    centre_lat_deg: float
    centre_lon_deg: float
    radius_m: float
    arms: tuple[Arm, ...]
    entry_arm: str
    exit_arm: str
    s_enter_m: float
    s_exit_m: float
    has_light: bool = False


@dataclass(frozen=True)
class TrafficLight:
    """A signal-controlled stop line at ``s_m`` [m]: green while ``(t + offset_s) mod cycle_s < green_s``."""

    s_m: float
    cycle_s: float
    green_s: float
    offset_s: float
    junction_id: str


@dataclass(frozen=True)
class RouteStop:
    """A point where traffic or the mission makes the truck stop: give-way line, VECTO stop or delivery."""

    s_m: float
    kind: str  # "give_way" | "stop" | "delivery"
    duration_s: float = 0.0
    junction_id: str = ""


@dataclass(frozen=True)
class DemRaster:
    """A coarse ground-elevation grid (like a public DEM) with bilinear lookup.

    Attributes
    ----------
    lat_deg : cell-centre latitudes, increasing, shape (ny,)
    lon_deg : cell-centre longitudes, increasing, shape (nx,)
    elevation : ground elevation [m], shape (ny, nx)
    cell_m : nominal cell size [m]
    """

    lat_deg: FloatArray
    lon_deg: FloatArray
    elevation: FloatArray
    cell_m: float

    def elevation_m(self, lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike) -> FloatArray:
        """Ground elevation [m] at WGS84 positions [deg], bilinear between cell centres (clamped at the edge)."""
        lat = np.asarray(lat_deg, dtype=np.float64)
        lon = np.asarray(lon_deg, dtype=np.float64)
        fy = np.clip((lat - self.lat_deg[0]) / (self.lat_deg[1] - self.lat_deg[0]), 0, self.lat_deg.shape[0] - 1.000001)
        fx = np.clip((lon - self.lon_deg[0]) / (self.lon_deg[1] - self.lon_deg[0]), 0, self.lon_deg.shape[0] - 1.000001)
        iy = fy.astype(np.int64)
        ix = fx.astype(np.int64)
        u = fx - ix
        w = fy - iy
        e = self.elevation
        return (
            (1 - u) * (1 - w) * e[iy, ix]
            + u * (1 - w) * e[iy, ix + 1]
            + (1 - u) * w * e[iy + 1, ix]
            + u * w * e[iy + 1, ix + 1]
        )


@dataclass(frozen=True)
class Route:
    """A drivable path sampled every metre, with its road attributes, junctions and elevation.

    Arrays have one entry per metre of ``s_m`` (0, 1, 2, … [m]). ``curvature_1pm`` is signed
    (left positive) [1/m]; ``bearing_deg`` clockwise from north; ``grade_rad`` is the true road
    gradient from ``road_elevation_m`` (thesis eq. 2.1 with the true profile).
    """

    name: str
    source: str
    origin_lat_deg: float
    origin_lon_deg: float
    s_m: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    bearing_deg: FloatArray
    curvature_1pm: FloatArray
    speed_limit_mps: FloatArray
    zone: npt.NDArray[np.int64]
    road_elevation_m: FloatArray
    ground_elevation_m: FloatArray
    grade_rad: FloatArray
    junctions: tuple[Junction, ...]
    lights: tuple[TrafficLight, ...]
    stops: tuple[RouteStop, ...]
    dem: DemRaster
    traffic_side: str = "left"
    meta: dict[str, object] = field(default_factory=dict)

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def elevation_profile(self) -> tuple[FloatArray, FloatArray]:
        """The true road elevation profile ``(s_m, road_elevation_m)``."""
        return self.s_m, self.road_elevation_m

    def geometry(self) -> dict[str, object]:
        """JSON-serialisable junction geometry (centre, radius, arms) for the ground truth."""
        return {
            "name": self.name,
            "source": self.source,
            "length_m": self.length_m,
            "traffic_side": self.traffic_side,
            "junctions": [
                {
                    "id": j.id,
                    "kind": j.kind,
                    "centre_lat": j.centre_lat_deg,
                    "centre_lon": j.centre_lon_deg,
                    "radius_m": j.radius_m,
                    "has_light": j.has_light,
                    "arms": [
                        {"name": a.name, "bearing_deg": a.bearing_deg, "lat": a.lat_deg, "lon": a.lon_deg}
                        for a in j.arms
                    ],
                }
                for j in self.junctions
            ],
        }


# --------------------------------------------------------------------------------------------- projection
@lru_cache(maxsize=32)
def _transformers(lat0: float, lon0: float):
    from pyproj import Transformer

    aeqd = f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m"
    fwd = Transformer.from_crs("EPSG:4326", aeqd, always_xy=True)
    inv = Transformer.from_crs(aeqd, "EPSG:4326", always_xy=True)
    return fwd, inv


def to_local(lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, lat0: float, lon0: float) -> tuple[FloatArray, FloatArray]:
    """WGS84 [deg] → local east/north metres [m] around ``(lat0, lon0)`` (azimuthal equidistant)."""
    fwd, _ = _transformers(lat0, lon0)
    x, y = fwd.transform(np.asarray(lon_deg, dtype=np.float64), np.asarray(lat_deg, dtype=np.float64))
    return np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)


def to_wgs84(x_m: npt.ArrayLike, y_m: npt.ArrayLike, lat0: float, lon0: float) -> tuple[FloatArray, FloatArray]:
    """Local east/north metres [m] → WGS84 ``(lat_deg, lon_deg)``."""
    _, inv = _transformers(lat0, lon0)
    lon, lat = inv.transform(np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64))
    return np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64)


def bearing_from_math(heading_rad: npt.ArrayLike) -> FloatArray:
    """Math heading (counter-clockwise from east) [rad] → compass bearing (clockwise from north) [deg]."""
    return np.mod(90.0 - np.degrees(np.asarray(heading_rad, dtype=np.float64)), 360.0)


# --------------------------------------------------------------------------------------------- terrain
@dataclass(frozen=True)
class Terrain:
    """Smooth random ground: ``h(x, y) = h0 + Σ A_k sin(k_k · (x, y) + φ_k)`` [m] in the local frame."""

    h0_m: float
    amp_m: FloatArray
    kx: FloatArray
    ky: FloatArray
    phase: FloatArray

    @classmethod
    def random(cls, rng: np.random.Generator, h0_m: float = 60.0, n: int = 14, slope: float = 0.012) -> Terrain:
        """Components with wavelengths 0.4–8 km whose slopes ``A k`` are about ``slope`` each [-]."""
        lam = np.exp(rng.uniform(np.log(150.0), np.log(8000.0), n))
        k = 2 * np.pi / lam
        ang = rng.uniform(0, 2 * np.pi, n)
        # short undulations are relatively steeper (hills, banks): the road cuts through them
        amp = (slope + 0.05 * (lam < 700.0)) * rng.uniform(0.4, 1.0, n) / k
        return cls(h0_m, amp, k * np.cos(ang), k * np.sin(ang), rng.uniform(0, 2 * np.pi, n))

    def height_m(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        x = np.asarray(x_m, dtype=np.float64)[..., None]
        y = np.asarray(y_m, dtype=np.float64)[..., None]
        return self.h0_m + np.sum(self.amp_m * np.sin(self.kx * x + self.ky * y + self.phase), axis=-1)


def dem_from_terrain(
    terrain: Terrain,
    lat0: float,
    lon0: float,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    rng: np.random.Generator,
    cell_m: float = 90.0,
    bump: tuple[FloatArray, FloatArray, FloatArray] | None = None,
    bump_width_m: float = 250.0,
) -> DemRaster:
    """A coarse DEM of ``terrain`` over a local box: values at cell centres, 1.5 m noise, integer metres (like SRTM).

    ``bump = (x_m, y_m, dz_m)``: a landscape change along a path (the hills of a VECTO leg), spread sideways
    with a Gaussian of ``bump_width_m`` [m] so the DEM knows the valley/hill the road runs through.
    """
    dlat = cell_m / 111_320.0
    dlon = cell_m / (111_320.0 * math.cos(math.radians(lat0)))
    lat_c, lon_c = to_wgs84([x_range[0] - 500, x_range[1] + 500], [y_range[0] - 500, y_range[1] + 500], lat0, lon0)
    lats = np.arange(lat_c[0], lat_c[1] + dlat, dlat)
    lons = np.arange(lon_c[0], lon_c[1] + dlon, dlon)
    glon, glat = np.meshgrid(lons, lats)
    gx, gy = to_local(glat.ravel(), glon.ravel(), lat0, lon0)
    h = terrain.height_m(gx, gy).reshape(glat.shape) + rng.normal(0.0, 1.5, glat.shape)
    if bump is not None and np.any(bump[2] != 0):
        from scipy.spatial import cKDTree

        bx, by, dz = (np.asarray(a)[::25] for a in bump)
        reach = 5.0 * bump_width_m  # beyond it the Gaussian weight is < 4e-6: skip the search
        d, idx = cKDTree(np.column_stack([bx, by])).query(np.column_stack([gx, gy]), distance_upper_bound=reach)
        hit = np.isfinite(d)
        add = np.zeros(gx.shape)
        add[hit] = dz[idx[hit]] * np.exp(-0.5 * (d[hit] / bump_width_m) ** 2)
        h = h + add.reshape(glat.shape)
    return DemRaster(lats, lons, np.round(h), cell_m)


def vecto_landscape(ground_m: FloatArray, vecto_grade: FloatArray, smooth_m: float = 300.0) -> FloatArray:
    """Height change [m] that makes the landscape along VECTO legs follow the mission profile's gradients.

    On each run where ``vecto_grade`` (per metre [-], NaN elsewhere) is given, the target profile is the
    integral of the VECTO grade (thesis eq. 2.1 read backwards: Δh = θ · Δs) anchored to the smoothed ground
    at both ends of the run (linear detrend); the returned change is target − smoothed ground, tapered at
    the ends, 0 off the legs.
    """
    g_s = _smooth_long(ground_m, smooth_m, step=5)
    delta = np.zeros_like(ground_m)
    finite = np.isfinite(vecto_grade)
    if not finite.any():
        return delta
    edges = np.flatnonzero(np.diff(np.concatenate(([0], finite.astype(np.int8), [0]))))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if b - a < 50:
            continue
        z = g_s[a] + np.concatenate(([0.0], np.cumsum(vecto_grade[a : b - 1])))
        z -= np.linspace(0.0, z[-1] - g_s[b - 1], b - a)
        delta[a:b] = z - g_s[a:b]
    return gaussian_filter1d(delta, 60.0, mode="nearest")


def road_profile(
    ground_m: FloatArray, zone: npt.NDArray[np.int64], max_grade: float = 0.07, smooth_m: float = 120.0
) -> FloatArray:
    """Road elevation [m] that follows the ground through a ``smooth_m`` Gaussian window with a gradient cap.

    The road cannot follow short undulations of the ground: it is cut into crests and built up over
    dips, giving cuttings and embankments of a few metres (thesis §2.2.3). Roundabouts and yards are
    flattened locally (the thesis assumed its roundabout flat).
    """
    road = gaussian_filter1d(ground_m, smooth_m, mode="nearest")
    flat = np.isin(zone, (Zone.ROUNDABOUT, Zone.YARD)).astype(np.float64)
    flat = gaussian_filter1d(flat, 15.0, mode="nearest")
    local = gaussian_filter1d(road, 40.0, mode="nearest")
    road = road + np.clip(flat * 1.5, 0, 1) * (local - road)
    grade = np.clip(np.gradient(road), -max_grade, max_grade)
    road = road[0] + np.concatenate(([0.0], np.cumsum(0.5 * (grade[1:] + grade[:-1]))))
    # keep the road anchored to the ground on average (re-centre the slow drift of the cap) ...
    road = road + _smooth_long(ground_m - road, 2000.0)
    grade = np.gradient(road)
    if np.abs(grade).max(initial=0.0) > max_grade:  # ... and cap again where the drift's slope pushed past it
        grade = np.clip(grade, -max_grade, max_grade)
        road = road[0] + np.concatenate(([0.0], np.cumsum(0.5 * (grade[1:] + grade[:-1]))))
    return road


def _smooth_long(x: FloatArray, sigma_m: float, step: int = 20) -> FloatArray:
    """Gaussian smoothing with a long window [m at 1 m spacing], computed on a ``step``-decimated copy.

    Close to ``gaussian_filter1d(x, sigma_m)`` (a box pre-filter, then decimation; differences of a few
    decimetres at most near the ends for a rough input) at a fraction of the cost of a 4σ-wide kernel on
    every metre. Used only to shape the synthetic road, so the approximation is part of the model.
    """
    n = x.shape[0]
    if n < 4 * step:
        return gaussian_filter1d(x, sigma_m, mode="nearest")
    idx = np.arange(0, n, step)
    coarse = gaussian_filter1d(uniform_filter1d(x, step, mode="nearest")[idx], sigma_m / step, mode="nearest")
    return np.interp(np.arange(n), idx, coarse)


# --------------------------------------------------------------------------------------------- VECTO cycles
@lru_cache(maxsize=8)
def read_vdri(name: str) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """A VECTO mission profile ``(s_m, v_kmh, grade_pct, stop_s)`` from ``cycles/vecto/<name>.vdri``."""
    path = DATA_DIR / "cycles" / "vecto" / f"{name}.vdri"
    if not path.exists():
        raise FileNotFoundError(f"VECTO cycle {name!r} not found at {path}")
    a = np.loadtxt(path, delimiter=",", skiprows=1, encoding="utf-8-sig")
    a.setflags(write=False)  # cached: shared by every caller, so read-only
    return a[:, 0], a[:, 1], a[:, 2], a[:, 3]


# --------------------------------------------------------------------------------------------- builder
class _Builder:
    """Turtle that lays a route as 1 m polyline points with per-point limit and zone (internal)."""

    def __init__(self, rng: np.random.Generator, name_prefix: str) -> None:
        self.rng = rng
        self.x: list[float] = [0.0]
        self.y: list[float] = [0.0]
        self.h = float(rng.uniform(0, 2 * np.pi))
        self.limit: list[float] = [10 * MPH]
        self.zone: list[int] = [Zone.YARD]
        self.junctions: list[dict] = []
        self.vgrade: dict[int, float] = {}  # raw index → VECTO mission gradient [-] on VECTO legs
        self.lights: list[dict] = []
        self.stops: list[dict] = []
        self.prefix = name_prefix
        self.n_j = 0

    @property
    def i(self) -> int:
        return len(self.x) - 1

    def _emit(self, dx: float, dy: float, limit: float, zone: int) -> None:
        self.x.append(self.x[-1] + dx)
        self.y.append(self.y[-1] + dy)
        self.limit.append(limit)
        self.zone.append(int(zone))

    def straight(self, length: float, limit: float, zone: int, wiggle_radius: float = 0.0) -> None:
        n = max(int(length), 1)
        if wiggle_radius > 0:  # gentle curves: curvature a smooth random walk bounded by 1/wiggle_radius
            kap = gaussian_filter1d(self.rng.normal(0, 1, n + 400), 120.0)[200:-200]
            kap = kap / (np.max(np.abs(kap)) + 1e-12) / wiggle_radius * self.rng.uniform(0.3, 1.0)
        else:
            kap = np.zeros(n)
        for k in range(n):
            self.h += kap[k]
            self._emit(math.cos(self.h), math.sin(self.h), limit, zone)

    def arc(self, radius: float, angle: float, limit: float, zone: int) -> None:
        n = max(int(abs(angle) * radius), 1)
        dh = angle / n
        step = abs(angle) * radius / n
        for _ in range(n):
            self.h += dh
            self._emit(step * math.cos(self.h), step * math.sin(self.h), limit, zone)

    def _new_id(self, kind: str) -> str:
        self.n_j += 1
        return f"{self.prefix}-{kind[0].upper()}{self.n_j}"

    def junction(self, kind: str, turn: str, limit: float, light: bool) -> None:
        """A T-junction or crossroads: approach, turn (radius 12–18 m) or go straight, leave."""
        jid = self._new_id(kind)
        r = float(self.rng.uniform(12.0, 18.0))
        angle = {"left": math.pi / 2, "right": -math.pi / 2, "straight": 0.0}[turn]
        # centre: intersection of the approach and exit centrelines
        cx = self.x[-1] + r * math.cos(self.h)
        cy = self.y[-1] + r * math.sin(self.h)
        h_in = self.h
        s_enter = self.i
        if light:
            cyc = float(self.rng.uniform(60, 120))
            green = cyc * float(self.rng.uniform(0.35, 0.6))
            self.lights.append(
                {
                    "i": max(self.i - 6, 0),
                    "cycle_s": cyc,
                    "green_s": green,
                    "offset_s": float(self.rng.uniform(0, cyc)),
                    "junction_id": jid,
                }
            )
        elif (kind == "t_junction" and turn != "straight") or kind == "crossroads":
            self.stops.append({"i": max(self.i - 4, 0), "kind": "give_way", "junction_id": jid})
        if turn == "straight":
            self.straight(2 * r, limit, Zone.JUNCTION)
        else:
            self.arc(r, angle, limit, Zone.JUNCTION)
        s_exit = self.i
        h_out = self.h
        # arms: bearings (math angle from centre) of incoming, outgoing and the others
        a_in = h_in + math.pi
        a_out = h_out
        if kind == "crossroads":
            others = [
                a
                for a in (h_in, h_in + math.pi / 2, h_in - math.pi / 2)
                if abs(math.remainder(a - a_out, 2 * math.pi)) > 0.1
            ]
        elif turn == "straight":
            others = [h_in + (math.pi / 2 if self.rng.random() < 0.5 else -math.pi / 2)]
        else:
            others = [h_in]  # T-junction: the straight-on arm of the major road
        arms = [("A", a_in), ("B", a_out)] + [(chr(ord("C") + k), a) for k, a in enumerate(others)]
        self.junctions.append(
            {
                "id": jid,
                "kind": kind,
                "cx": cx,
                "cy": cy,
                "radius_m": r,
                "arms": arms,
                "entry": "A",
                "exit": "B",
                "i_enter": s_enter,
                "i_exit": s_exit,
                "light": bool(light),
            }
        )

    def roundabout(self, radius: float, n_arms: int, exit_k: int, limit: float) -> None:
        """A clockwise (left-hand traffic) roundabout of ``radius`` [m] with ``n_arms`` arms; exit at arm ``exit_k``.

        The truck approaches along arm 0, joins the circulating lane a little downstream of the arm
        (entry deflection), circulates at ``radius − 3.5`` m and leaves just before the exit arm.
        """
        jid = self._new_id("roundabout")
        self.straight(25.0, limit, Zone.URBAN)
        leg = 20.0
        cx = self.x[-1] + (radius + leg) * math.cos(self.h)
        cy = self.y[-1] + (radius + leg) * math.sin(self.h)
        a_in = self.h + math.pi
        spacing = 2 * math.pi / n_arms
        arm_angles = [a_in - k * spacing + float(self.rng.normal(0, 0.12)) * (k > 0) for k in range(n_arms)]
        self.stops.append({"i": self.i, "kind": "give_way", "junction_id": jid})
        names = [chr(ord("A") + k) for k in range(n_arms)]
        j = {
            "id": jid,
            "kind": "roundabout",
            "cx": cx,
            "cy": cy,
            "radius_m": radius,
            "arms": list(zip(names, arm_angles, strict=True)),
            "entry": names[0],
            "exit": names[exit_k],
            "light": False,
            "i_arm_in": self.i,
        }
        self.circulate(j, a_in, arm_angles[exit_k], limit)
        self.junctions.append(j)

    def circulate(self, j: dict, a_in: float, a_out: float, limit: float) -> None:
        """Lay entry line, clockwise circulation and exit line of roundabout ``j``; sets its indices."""
        radius = j["radius_m"]
        cx, cy = j["cx"], j["cy"]
        r_drive = radius - 3.5
        sweep = (a_in - a_out) % (2 * math.pi)
        delta = min(0.5, max((sweep - 0.3) / 2, 0.05))
        a_e = a_in - delta
        a_x = a_out + delta
        self._line_to(cx + r_drive * math.cos(a_e), cy + r_drive * math.sin(a_e), limit, Zone.ROUNDABOUT)
        j["i_enter"] = self.i
        arc = (a_e - a_x) % (2 * math.pi)
        n = max(int(arc * r_drive), 2)
        for k in range(1, n + 1):
            a = a_e - arc * k / n
            self._point(cx + r_drive * math.cos(a), cy + r_drive * math.sin(a), limit, Zone.ROUNDABOUT)
        j["i_exit"] = self.i
        leg = 20.0
        self._line_to(
            cx + (radius + leg) * math.cos(a_out), cy + (radius + leg) * math.sin(a_out), limit, Zone.ROUNDABOUT
        )
        j["i_arm_out"] = self.i
        self.h = a_out

    def _point(self, x: float, y: float, limit: float, zone: int) -> None:
        self.x.append(x)
        self.y.append(y)
        self.limit.append(limit)
        self.zone.append(int(zone))

    def _line_to(self, x: float, y: float, limit: float, zone: int) -> None:
        d = math.hypot(x - self.x[-1], y - self.y[-1])
        n = max(int(d), 1)
        x0, y0 = self.x[-1], self.y[-1]
        for k in range(1, n + 1):
            self._point(x0 + (x - x0) * k / n, y0 + (y - y0) * k / n, limit, zone)

    def vecto_leg(self, cycle: str, length: float, zone: int, cap_kmh: float, wiggle: float) -> None:
        """A leg whose speed limits and stops follow a window of a VECTO mission profile."""
        s, v, grad_pct, stop = read_vdri(cycle)
        start = float(self.rng.uniform(0, max(s[-1] - length, 1.0)))
        pos = start + np.arange(int(length))
        vk = np.interp(pos, s, v)
        gk = np.interp(pos, s, grad_pct) / 100.0
        vk = np.clip(gaussian_filter1d(vk, 30.0), 30.0, cap_kmh)
        i0 = self.i
        n = vk.shape[0]
        kap = gaussian_filter1d(self.rng.normal(0, 1, n + 400), 150.0)[200:-200]
        kap = kap / (np.max(np.abs(kap)) + 1e-12) / wiggle * self.rng.uniform(0.3, 1.0)
        for k in range(n):
            self.h += kap[k]
            self._emit(math.cos(self.h), math.sin(self.h), float(vk[k]) * KMH, zone)
            self.vgrade[self.i] = float(gk[k])
        for sk, dur in zip(
            s[(stop > 0) & (s > start) & (s < start + length)],
            stop[(stop > 0) & (s > start) & (s < start + length)],
            strict=True,
        ):
            self.stops.append({"i": i0 + int(sk - start), "kind": "stop", "duration_s": float(min(dur, 60.0))})

    def yard_turn(self) -> None:
        """Turn round in a customer's yard (teardrop loop, heading +180°)."""
        lim = 10 * MPH
        self.arc(12.0, -math.pi / 3, lim, Zone.YARD)
        self.arc(14.0, 5 * math.pi / 3, lim, Zone.YARD)
        self.arc(12.0, -math.pi / 3, lim, Zone.YARD)


def _urban_section(b: _Builder, rng: np.random.Generator, n_features: int, limit: float) -> None:
    for _ in range(n_features):
        b.straight(float(rng.uniform(80, 400)), limit, Zone.URBAN, wiggle_radius=400.0)
        u = rng.random()
        if u < 0.45:
            n_arms = int(rng.integers(3, 6))
            b.roundabout(float(rng.uniform(15, 40)), n_arms, int(rng.integers(1, n_arms)), limit)
        elif u < 0.75:
            turn = ("left", "right", "straight")[int(rng.integers(3))]
            b.junction("crossroads", turn, limit, light=rng.random() < 0.6)
        else:
            b.junction("t_junction", ("left", "right")[int(rng.integers(2))], limit, light=rng.random() < 0.3)


def generate_route(
    rng: np.random.Generator,
    *,
    name: str = "R1",
    lat0: float = 51.48,
    lon0: float = 0.32,
    motorway_km: float = 12.0,
    rural_km: float = 6.0,
    urban_features: int = 5,
    terrain: Terrain | None = None,
) -> Route:
    """A generated round trip depot → customer → depot (UK-like, left-hand traffic).

    Layout: depot yard, urban streets with roundabouts, T-junctions, crossroads and lights, a slip road
    onto a dual carriageway/motorway (VECTO Long Haul target speeds), a rural leg (VECTO Regional
    Delivery speeds and stops), the customer's yard (delivery stop and turn), and back along the same
    roads — roundabouts passed clockwise with swapped arms.

    Parameters
    ----------
    rng : generator fixing the layout
    name : route name (junction ids are prefixed with it)
    lat0, lon0 : WGS84 origin of the depot [deg] (default: Thurrock, the thesis's test route)
    motorway_km, rural_km : leg lengths [km] (0 skips the leg)
    urban_features : number of junctions in each urban section
    terrain : the ground the road is laid on (a fleet's routes share one, so one DEM holds them all); a random
        terrain is drawn from ``rng`` when ``None``
    """
    if motorway_km < 0 or rural_km < 0 or urban_features < 0:
        raise ValueError(
            f"motorway_km, rural_km, urban_features must be >= 0, got {motorway_km}, {rural_km}, {urban_features}"
        )
    b = _Builder(rng, name)
    b.straight(40.0, 10 * MPH, Zone.YARD)
    b.stops.append({"i": b.i, "kind": "stop", "duration_s": 20.0})  # depot gate / weighbridge exit
    _urban_section(b, rng, urban_features, 30 * MPH)
    if motorway_km > 0:
        b.roundabout(float(rng.uniform(25, 40)), int(rng.integers(4, 6)), 1, 40 * MPH)
        slip_angle = float(rng.choice([-1, 1])) * float(rng.uniform(0.4, 1.0))
        b.arc(float(rng.uniform(150, 300)), slip_angle, 50 * MPH, Zone.SLIP)
        b.straight(400.0, 50 * MPH, Zone.SLIP)
        b.vecto_leg("LongHaul", 0.3 * motorway_km * 1000.0, Zone.DUAL, 80.0, 800.0)
        b.vecto_leg("LongHaul", 0.7 * motorway_km * 1000.0, Zone.MOTORWAY, 90.0, 2500.0)
        b.straight(400.0, 50 * MPH, Zone.SLIP)
        b.roundabout(float(rng.uniform(25, 40)), int(rng.integers(4, 6)), 1, 40 * MPH)
    if rural_km > 0:
        b.straight(300.0, 40 * MPH, Zone.RURAL, wiggle_radius=300.0)
        b.vecto_leg("RegionalDelivery", rural_km * 1000.0, Zone.RURAL, 80.0, 250.0)
    _urban_section(b, rng, max(urban_features // 2, 1), 30 * MPH)
    b.straight(60.0, 10 * MPH, Zone.YARD)
    b.stops.append({"i": b.i, "kind": "delivery"})
    b.yard_turn()
    return _finish(_mirror_return(b, rng), name, lat0, lon0, rng, terrain=terrain)


def _mirror_return(b: _Builder, rng: np.random.Generator) -> _Builder:
    """Append the return journey: the outbound path reversed, roundabouts re-driven clockwise with swapped arms."""
    n_out = len(b.x)
    xs = np.array(b.x)
    ys = np.array(b.y)
    lim = np.array(b.limit)
    zn = np.array(b.zone)
    # segments of the outbound path (excluding the yard turn) to reverse
    out_end = max(s["i"] for s in b.stops if s["kind"] == "delivery")
    rev_idx = np.arange(out_end, -1, -1)
    rb = [j for j in b.junctions if j["kind"] == "roundabout"]
    px: list[float] = []
    py: list[float] = []
    pl: list[float] = []
    pg: list[float] = []  # VECTO gradient of the copied point, reversed in sign (NaN off VECTO legs)
    pz: list[int] = []
    new_j: list[dict] = []
    new_stops: list[dict] = []
    new_lights: list[dict] = []
    # walk the reversed outbound; at each roundabout replace the circulating arc
    pos = 0
    base = n_out  # index in the final arrays of the first return point
    # start from the turn-loop end (the builder's last point) so the path is continuous
    rb_by_arm_out = {j["i_arm_out"]: j for j in rb}
    while pos < rev_idx.shape[0]:
        i = int(rev_idx[pos])
        if i in rb_by_arm_out:
            j = rb_by_arm_out[i]
            arms = dict(j["arms"])
            # relay the crossing in the return direction with a scratch builder at this point
            tmp = _Builder(rng, "tmp")
            tmp.x, tmp.y, tmp.limit, tmp.zone = [float(xs[i])], [float(ys[i])], [float(lim[i])], [int(zn[i])]
            new_stops.append({"i": base + len(px), "kind": "give_way", "junction_id": j["id"]})
            jr = {**j, "entry": j["exit"], "exit": j["entry"]}
            tmp.circulate(jr, arms[j["exit"]], arms[j["entry"]], float(lim[i]))
            offset = base + len(px)
            px.extend(tmp.x)
            py.extend(tmp.y)
            pl.extend(tmp.limit)
            pz.extend(tmp.zone)
            pg.extend([math.nan] * len(tmp.x))
            for key in ("i_enter", "i_exit", "i_arm_out"):
                jr[key] += offset
            jr["i_arm_in"] = offset
            new_j.append(jr)
            while pos < rev_idx.shape[0] and int(rev_idx[pos]) > j["i_arm_in"]:
                pos += 1
            pos += 1
            continue
        px.append(float(xs[i]))
        py.append(float(ys[i]))
        pl.append(float(lim[i]))
        pz.append(int(zn[i]))
        pg.append(-b.vgrade[i] if i in b.vgrade else math.nan)
        for jj in b.junctions:
            if jj["kind"] != "roundabout" and jj["i_exit"] == i:
                i_enter = base + len(px) - 1
                span = jj["i_exit"] - jj["i_enter"]
                arms = dict(jj["arms"])
                new_j.append(
                    {
                        **jj,
                        "entry": "B",
                        "exit": "A",
                        "i_enter": i_enter,
                        "i_exit": i_enter + span,
                        "arms": list(arms.items()),
                    }
                )
                if jj["light"]:
                    lt = next(lt for lt in b.lights if lt["junction_id"] == jj["id"])
                    new_lights.append({**lt, "i": max(i_enter - 6, 0)})
                else:
                    new_stops.append({"i": max(i_enter - 4, 0), "kind": "give_way", "junction_id": jj["id"]})
        for st in b.stops:
            if st["kind"] == "stop" and st["i"] == i and i > 60:
                new_stops.append({**st, "i": base + len(px) - 1})
        pos += 1
    # join the end of the yard loop to the first return point
    b._line_to(px[0], py[0], b.limit[-1], Zone.YARD)
    shift = len(b.x) - base
    for k in range(1, len(px)):
        b._point(px[k], py[k], pl[k], pz[k])
        if not math.isnan(pg[k]):
            b.vgrade[b.i] = pg[k]
    shift -= 1
    for j in new_j:
        j["i_enter"] += shift
        j["i_exit"] += shift
    b.junctions.extend(new_j)
    b.stops.extend({**s, "i": s["i"] + shift} for s in new_stops)
    b.lights.extend({**lt, "i": lt["i"] + shift} for lt in new_lights)
    b.h = math.atan2(b.y[-1] - b.y[-3], b.x[-1] - b.x[-3])
    b.straight(30.0, 10 * MPH, Zone.YARD)
    return b


def _finish(
    b: _Builder,
    name: str,
    lat0: float,
    lon0: float,
    rng: np.random.Generator,
    terrain: Terrain | None = None,
    dem: DemRaster | None = None,
    ground_fn=None,
    source: str = "generated",
    traffic_side: str = "left",
    smooth_sigma_m: float = 5.0,
    max_grade: float = 0.07,
) -> Route:
    """Resample the builder's polyline at 1 m, smooth it, and derive curvature, bearing, elevation and features."""
    x = np.asarray(b.x)
    y = np.asarray(b.y)
    seg = np.hypot(np.diff(x), np.diff(y))
    s_raw = np.concatenate(([0.0], np.cumsum(seg)))
    keep = np.concatenate(([True], seg > 1e-6))
    x, y, s_raw = x[keep], y[keep], s_raw[keep]
    idx_raw = np.flatnonzero(keep)
    # resample at 1 m, smooth, resample again on the smoothed arc length
    s1 = np.arange(0.0, s_raw[-1], 1.0)
    xs = gaussian_filter1d(np.interp(s1, s_raw, x), smooth_sigma_m, mode="nearest")
    ys = gaussian_filter1d(np.interp(s1, s_raw, y), smooth_sigma_m, mode="nearest")
    seg2 = np.hypot(np.diff(xs), np.diff(ys))
    s_sm = np.concatenate(([0.0], np.cumsum(seg2)))
    s = np.arange(0.0, np.floor(s_sm[-1]) + 1.0)
    xm = np.interp(s, s_sm, xs)
    ym = np.interp(s, s_sm, ys)
    heading = np.unwrap(np.arctan2(np.gradient(ym), np.gradient(xm)))
    kappa = gaussian_filter1d(np.gradient(heading), 1.5, mode="nearest")
    # raw index → new arc length
    s_of_raw = np.interp(np.interp(np.arange(len(b.x)), idx_raw, s_raw), s1, s_sm[: s1.shape[0]])

    def at(i: int) -> float:
        return float(np.clip(s_of_raw[min(max(i, 0), len(b.x) - 1)], 0, s[-1]))

    raw_s_at_new = np.interp(s, s_of_raw, np.arange(len(b.x)))
    near = np.clip(np.round(raw_s_at_new).astype(np.int64), 0, len(b.x) - 1)
    limit = np.asarray(b.limit)[near]
    zone = np.asarray(b.zone, dtype=np.int64)[near]
    lat, lon = to_wgs84(xm, ym, lat0, lon0)
    if terrain is None and ground_fn is None:
        terrain = Terrain.random(rng)
    if ground_fn is not None:
        ground = ground_fn(lat, lon)
    else:
        assert terrain is not None  # drawn above
        ground = terrain.height_m(xm, ym)
    vg_raw = np.full(len(b.x), np.nan)
    for i, gv in b.vgrade.items():
        vg_raw[i] = gv
    bump = None
    if ground_fn is None and np.isfinite(vg_raw).any():
        # the landscape along VECTO legs follows the mission profile's hills (the DEM knows them too)
        delta = vecto_landscape(ground, vg_raw[near])
        ground = ground + delta
        bump = (xm, ym, delta)
    road = road_profile(ground, zone, max_grade=max_grade)
    grade = np.arctan(np.gradient(road))
    if dem is None:
        if terrain is None:
            raise ValueError("a route needs a DEM: pass dem= with ground_fn=, or let a terrain be drawn")
        dem = dem_from_terrain(
            terrain, lat0, lon0, (float(xm.min()), float(xm.max())), (float(ym.min()), float(ym.max())), rng, bump=bump
        )
    junctions = []
    for j in b.junctions:
        clat, clon = to_wgs84([j["cx"]], [j["cy"]], lat0, lon0)
        arms = []
        for nm, a in j["arms"]:
            d = j["radius_m"] + 15.0
            alat, alon = to_wgs84([j["cx"] + d * math.cos(a)], [j["cy"] + d * math.sin(a)], lat0, lon0)
            arms.append(Arm(nm, float(bearing_from_math(a)), float(alat[0]), float(alon[0])))
        junctions.append(
            Junction(
                j["id"],
                j["kind"],
                float(clat[0]),
                float(clon[0]),
                float(j["radius_m"]),
                tuple(arms),
                j["entry"],
                j["exit"],
                at(j["i_enter"]),
                at(j["i_exit"]),
                j["light"],
            )
        )
    junctions.sort(key=lambda jn: jn.s_enter_m)
    lights = tuple(
        sorted(
            (
                TrafficLight(at(lt["i"]), lt["cycle_s"], lt["green_s"], lt["offset_s"], lt["junction_id"])
                for lt in b.lights
            ),
            key=lambda lt: lt.s_m,
        )
    )
    stops = tuple(
        sorted(
            (
                RouteStop(at(st["i"]), st["kind"], float(st.get("duration_s", 0.0)), str(st.get("junction_id", "")))
                for st in b.stops
            ),
            key=lambda st: st.s_m,
        )
    )
    limit = np.maximum(limit, 5.0 * KMH)
    return Route(
        name,
        source,
        lat0,
        lon0,
        s,
        xm,
        ym,
        lat,
        lon,
        bearing_from_math(heading),
        kappa,
        limit,
        zone,
        road,
        ground,
        grade,
        tuple(junctions),
        lights,
        stops,
        dem,
        traffic_side,
    )


def load_dem_geotiff(path: str | Path) -> DemRaster:
    """Read a GeoTIFF DEM in EPSG:4326 (e.g. ``dem/monaco_srtm3.tif``) with rasterio; voids (−32768) filled."""
    import rasterio

    with rasterio.open(path) as ds:
        if ds.crs is None or ds.crs.to_epsg() != 4326:
            raise ValueError(f"DEM {path}: expected CRS EPSG:4326, got {ds.crs}")
        elev = ds.read(1).astype(np.float64)
        tr = ds.transform
        ny, nx = elev.shape
    lons = tr.c + tr.a * (np.arange(nx) + 0.5)
    lats = tr.f + tr.e * (np.arange(ny) + 0.5)
    void = elev < -1000
    if void.any():
        elev[void] = 0.0  # sea / voids: Monaco's voids are sea
    if lats[0] > lats[-1]:
        lats = lats[::-1]
        elev = elev[::-1]
    cell = abs(tr.e) * 111_320.0
    return DemRaster(lats, lons, elev, cell)


def write_dem_geotiff(dem: DemRaster, path: str | Path) -> Path:
    """Write ``dem`` as a north-up EPSG:4326 GeoTIFF (float32, cell centres as in :class:`DemRaster`) with
    rasterio; :func:`load_dem_geotiff` reads it back to the same grid. Returns the path."""
    import rasterio
    from rasterio.transform import from_origin

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    dlat = float(dem.lat_deg[1] - dem.lat_deg[0])
    dlon = float(dem.lon_deg[1] - dem.lon_deg[0])
    west = float(dem.lon_deg[0]) - dlon / 2
    north = float(dem.lat_deg[-1]) + dlat / 2
    data = np.asarray(dem.elevation[::-1], dtype=np.float32)  # rows north to south
    with rasterio.open(
        p,
        "w",
        driver="GTiff",
        height=data.shape[0],
        width=data.shape[1],
        count=1,
        dtype="float32",
        crs="EPSG:4326",
        transform=from_origin(west, north, dlon, dlat),
    ) as ds:
        ds.write(data, 1)
    return p


def mosaic_dem(routes: tuple[Route, ...] | list[Route], spacing_m: float = 20.0) -> DemRaster:
    """One DEM for several routes: each cell of a grid covering all the routes' DEMs takes the elevation of
    the DEM of the route whose path passes nearest to it (generated routes each have their own terrain, so
    where two routes run close — around the depot — only one of them can be exact).

    The grid has the first route's cell size; ``spacing_m`` [m] thins the paths for the nearest-route search.
    """
    from scipy.spatial import cKDTree

    if not routes:
        raise ValueError("mosaic_dem needs at least one route, got none")
    d0 = routes[0].dem
    dlat = float(d0.lat_deg[1] - d0.lat_deg[0])
    dlon = float(d0.lon_deg[1] - d0.lon_deg[0])
    lat_lo = min(float(r.dem.lat_deg[0]) for r in routes)
    lat_hi = max(float(r.dem.lat_deg[-1]) for r in routes)
    lon_lo = min(float(r.dem.lon_deg[0]) for r in routes)
    lon_hi = max(float(r.dem.lon_deg[-1]) for r in routes)
    lats = lat_lo + dlat * np.arange(int(np.ceil((lat_hi - lat_lo) / dlat)) + 1)
    lons = lon_lo + dlon * np.arange(int(np.ceil((lon_hi - lon_lo) / dlon)) + 1)
    glon, glat = np.meshgrid(lons, lats)
    step = max(int(spacing_m), 1)
    pts = np.concatenate([np.c_[r.lat_deg[::step], r.lon_deg[::step]] for r in routes])
    owner = np.concatenate([np.full(r.lat_deg[::step].shape[0], k) for k, r in enumerate(routes)])
    coslat = math.cos(math.radians(float(np.mean(lats))))
    scale = np.array([1.0, coslat])
    _, idx = cKDTree(pts * scale).query(np.c_[glat.ravel(), glon.ravel()] * scale)
    near = owner[idx]
    h = np.empty(glat.size)
    for k, r in enumerate(routes):
        sel = near == k
        h[sel] = r.dem.elevation_m(glat.ravel()[sel], glon.ravel()[sel])
    return DemRaster(lats.astype(np.float64), lons.astype(np.float64), h.reshape(glat.shape), d0.cell_m)
