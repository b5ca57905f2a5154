"""Emulated fleets: trucks, drivers, days of depot round trips, logger data and ground truth (issue 3 item 5).

A fleet of DAF CF85 bulk-powder trucks (thesis §2.1.2: one driver per truck) serves a fixed network of
customer routes from one depot, so the same roundabouts are passed again and again by every driver —
as in the thesis's roundabout analysis (§2.3.3). Each day a truck makes a few round trips: it leaves the
depot over the weighbridge (gross mass ~ N(41 t, 1.7 t) clipped to 30–44 t, Table 2-8), discharges its
powder at the customer (payload drop: the mass falls to the unladen mass while the engine drives the
discharge compressor) and returns empty. Trips are coded ``YYYY.MM.DD-t`` (§2.1.2).

Everything is seeded: ``simulate_fleet(config)`` yields the same trips for the same config, and
``write_fleet`` writes byte-identical files.
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from pipelines.archive import write_archive
from pipelines.emulator.drivers import DriverStyle, driver_name, style
from pipelines.emulator.engine import EngineMap, build_engine_map
from pipelines.emulator.logger import LoggerConfig, TruckCounters, draw_gaps, log_trip
from pipelines.emulator.roads import Route, Terrain, generate_route, mosaic_dem, write_dem_geotiff
from pipelines.emulator.truth import TripTruth, build_truth
from pipelines.emulator.vehicle import DriveResult, StopKind, StopPlan, VehicleParams, simulate_drive
from pipelines.tripdata import RawTrip, write_long_csv
from pipelines.truck import DAF_CF85, TruckSpec

UNLADEN_MASS_KG = 15000.0  # tractor + bulk powder trailer, empty [kg]


@dataclass(frozen=True)
class FleetConfig:
    """What fleet to emulate.

    Attributes
    ----------
    trucks : number of trucks (one driver each), >= 1
    days : number of days, >= 1
    seed : random seed (everything derives from it)
    styles : driving-style names assigned round-robin to the trucks
    start_date : the first day
    routes : number of customer round-trip routes in the network, >= 1
    motorway_km, rural_km : leg lengths of the generated routes [km]
    urban_features : junctions per urban section
    trips_per_day : inclusive range of trips per truck and day
    osm_path : optional OSM extract (``.osm.pbf``): routes then run on its real roads through its real roundabouts
        (:mod:`pipelines.emulator.osm`) instead of being generated
    dem_path : optional GeoTIFF ground elevation for OSM routes (e.g. ``dem/monaco_srtm3.tif``); without it a
        random terrain is used
    osm_roundabouts : roundabouts each OSM route passes on the way out
    wind : draw a daily wind (else calm)
    origin_lat_deg, origin_lon_deg : depot position [deg]
    logger : logger noise and reliability
    """

    trucks: int = 2
    days: int = 1
    seed: int = 0
    styles: tuple[str, ...] = ("aggressive", "economical")
    start_date: dt.date = dt.date(2016, 9, 5)
    routes: int = 3
    motorway_km: float = 12.0
    rural_km: float = 6.0
    urban_features: int = 5
    trips_per_day: tuple[int, int] = (2, 3)
    osm_path: str | None = None
    dem_path: str | None = None
    osm_roundabouts: int = 4
    wind: bool = True
    origin_lat_deg: float = 51.48
    origin_lon_deg: float = 0.32
    logger: LoggerConfig = field(default_factory=LoggerConfig)

    def __post_init__(self) -> None:
        for name in ("trucks", "days", "routes"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"FleetConfig.{name} must be an integer >= 1, got {value!r}")
        if not isinstance(self.seed, int | np.integer) or self.seed < 0:
            raise ValueError(f"FleetConfig.seed must be an integer >= 0, got {self.seed!r}")
        if not self.styles:
            raise ValueError("FleetConfig.styles must name at least one style, got ()")
        for s in self.styles:
            style(s)  # raises ValueError naming the unknown style
        for name in ("motorway_km", "rural_km"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"FleetConfig.{name} must be a finite number >= 0, got {value!r}")
        if self.urban_features < 1:
            raise ValueError(f"FleetConfig.urban_features must be >= 1, got {self.urban_features!r}")
        lo, hi = self.trips_per_day
        if not 1 <= lo <= hi <= 8:
            raise ValueError(f"FleetConfig.trips_per_day must satisfy 1 <= lo <= hi <= 8, got {self.trips_per_day!r}")
        if not isinstance(self.start_date, dt.date):
            raise ValueError(f"FleetConfig.start_date must be a datetime.date, got {self.start_date!r}")
        if self.osm_path is not None:
            _check_osm(self.osm_path)
        if self.dem_path is not None:
            _check_dem(self.dem_path)
        if self.osm_roundabouts < 1:
            raise ValueError(f"FleetConfig.osm_roundabouts must be >= 1, got {self.osm_roundabouts!r}")


def _check_osm(path: str) -> None:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"FleetConfig.osm_path {path!r} is not a readable file")
    try:
        import osmium

        n = 0
        for _ in osmium.FileProcessor(str(p)):
            n += 1
            if n > 10:
                break
    except Exception as exc:  # osmium raises RuntimeError for unreadable input
        raise ValueError(f"FleetConfig.osm_path {path!r} is not a readable OSM file: {exc}") from exc
    if n == 0:
        raise ValueError(f"FleetConfig.osm_path {path!r} contains no OSM objects")


def _check_dem(path: str) -> None:
    from pipelines.emulator.roads import load_dem_geotiff

    if not Path(path).is_file():
        raise ValueError(f"FleetConfig.dem_path {path!r} is not a readable file")
    try:
        load_dem_geotiff(path)
    except Exception as exc:  # rasterio raises RasterioIOError and others for unreadable rasters
        raise ValueError(f"FleetConfig.dem_path {path!r} is not a readable EPSG:4326 GeoTIFF: {exc}") from exc


@dataclass(frozen=True)
class SimulatedTrip:
    """One emulated trip: identity, the logger's raw data, the ground truth and the route driven.

    ``logged`` is False on a day the logger lost (:attr:`LoggerConfig.p_day_lost`): the trip happened (truth)
    but ``raw`` has no signals and nothing would reach the service.
    """

    truck: str
    driver: str
    style: str
    trip_code: str
    raw: RawTrip
    truth: TripTruth
    route: Route
    logged: bool = True


@dataclass(frozen=True)
class FleetTruck:
    """A truck of the fleet with its driver."""

    registration: str
    driver: str
    style: DriverStyle
    spec: TruckSpec


def _registration(rng: np.random.Generator) -> str:
    letters = "ABCDEFGHJKLMNOPRSTUVWXYZ"
    return "HW16 " + "".join(letters[int(i)] for i in rng.integers(0, len(letters), 3))


def draw_weighbridge_mass(rng: np.random.Generator, size: int | None = None) -> float | np.ndarray:
    """Departure gross mass [kg]: N(41 t, 1.7 t) clipped to 30–44 t (thesis Table 2-8: means 40.96/41.53 t)."""
    return np.clip(rng.normal(41000.0, 1700.0, size), 30000.0, 44000.0)


def build_network(config: FleetConfig) -> tuple[Route, ...]:
    """The fleet's customer routes (deterministic for the seed)."""
    ss = np.random.SeedSequence([config.seed, 1])
    routes = []
    if config.osm_path is not None:
        from pipelines.emulator.osm import load_osm_network, osm_route
        from pipelines.emulator.roads import load_dem_geotiff

        net = load_osm_network(str(config.osm_path))
        dem = load_dem_geotiff(config.dem_path) if config.dem_path else None
        for k, child in enumerate(ss.spawn(config.routes)):
            routes.append(
                osm_route(
                    net, np.random.default_rng(child), name=f"R{k + 1}", n_roundabouts=config.osm_roundabouts, dem=dem
                )
            )
        return tuple(routes)
    # one world: the generated routes run over one terrain, so one elevation raster (written by write_fleet)
    # is the ground of every road of the fleet
    terrain = Terrain.random(np.random.default_rng(np.random.SeedSequence([config.seed, 5])))
    for k, child in enumerate(ss.spawn(config.routes)):
        rng = np.random.default_rng(child)
        routes.append(
            generate_route(
                rng,
                name=f"R{k + 1}",
                lat0=config.origin_lat_deg,
                lon0=config.origin_lon_deg,
                motorway_km=config.motorway_km * float(rng.uniform(0.6, 1.4)),
                rural_km=config.rural_km * float(rng.uniform(0.6, 1.4)),
                urban_features=config.urban_features,
                terrain=terrain,
            )
        )
    return tuple(routes)


def build_trucks(config: FleetConfig) -> tuple[FleetTruck, ...]:
    """Trucks, drivers and styles (round-robin) of the fleet."""
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 2]))
    trucks = []
    regs: set[str] = set()
    for i in range(config.trucks):
        reg = _registration(rng)
        while reg in regs:
            reg = _registration(rng)
        regs.add(reg)
        trucks.append(FleetTruck(reg, driver_name(rng), style(config.styles[i % len(config.styles)]), DAF_CF85))
    return tuple(trucks)


def plan_stops(route: Route, drv: DriverStyle, rng: np.random.Generator, mass_kg: float) -> StopPlan:
    """Draw this pass's traffic (queues at lights, gaps at give-way lines) and the delivery for ``route``."""
    rows: list[tuple[float, int, float, float, float, float, float, float]] = []
    for lt in route.lights:
        n_q = int(rng.poisson(1.2))
        rows.append(
            (
                lt.s_m,
                StopKind.LIGHT,
                drv.reaction_s * float(rng.uniform(0.5, 1.5)) + 1.8 * n_q,
                lt.cycle_s,
                lt.green_s,
                lt.offset_s,
                9.0 * n_q,
                0.0,
            )
        )
    for st in route.stops:
        if st.kind == "give_way":
            busy = rng.random() < 0.35
            wait = float(rng.exponential(6.0)) + 1.0 if busy else 0.0
            rows.append((st.s_m, StopKind.GIVE_WAY, wait, 1.0, 1.0, 0.0, 0.0, 0.0))
        elif st.kind == "stop":
            rows.append((st.s_m, StopKind.STOP, max(st.duration_s, 2.0) * drv.dwell_factor, 1.0, 1.0, 0.0, 0.0, 0.0))
        elif st.kind == "delivery":
            dwell = float(rng.uniform(900.0, 1500.0)) * drv.dwell_factor
            rows.append((st.s_m, StopKind.DELIVERY, dwell, 1.0, 1.0, 0.0, 0.0, UNLADEN_MASS_KG - mass_kg))
    rows.append((route.length_m - 3.0, StopKind.END, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0))
    rows.sort(key=lambda r: r[0])
    a = np.array(rows, dtype=np.float64)
    return StopPlan(a[:, 0], a[:, 1].astype(np.int64), a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6], a[:, 7])


def simulate_trip(
    route: Route,
    truck: FleetTruck,
    params: VehicleParams,
    rng: np.random.Generator,
    *,
    t_epoch0_s: float,
    mass_kg: float,
    trip_code: str,
    counters: TruckCounters,
    logger_cfg: LoggerConfig,
    wind_mps: float,
    wind_from_deg: float,
) -> SimulatedTrip:
    """Drive ``route`` once with ``truck``'s driver and log it."""
    stops = plan_stops(route, truck.style, rng, mass_kg)
    head = wind_mps * np.cos(np.radians(route.bearing_deg - wind_from_deg))
    drive = simulate_drive(
        params,
        truck.style,
        speed_limit_mps=route.speed_limit_mps,
        curvature_1pm=route.curvature_1pm,
        grade_rad=route.grade_rad,
        zone=route.zone,
        stops=stops,
        mass_kg=mass_kg,
        rng=rng,
        t0_s=t_epoch0_s,
        wind_mps=head,
    )
    if not drive.completed:
        raise RuntimeError(
            f"trip {trip_code} of {truck.registration} on route {route.name} did not reach its "
            f"destination ({drive.data[-1, 1]:.0f} of {route.length_m:.0f} m) within the time cap"
        )
    rel = drive.data.copy()
    rel[:, 0] -= t_epoch0_s
    drive_rel = DriveResult(rel, drive.completed)
    ident = {"truck": truck.registration, "driver": truck.driver, "style": truck.style.name, "trip_code": trip_code}
    gaps = draw_gaps(float(rel[-1, 0]), logger_cfg, rng)
    meta = {**ident, "weighbridge_mass_kg": round(mass_kg, 1), "route": route.name}
    raw = log_trip(
        drive_rel,
        route,
        params.engine,
        t_epoch0_s=t_epoch0_s,
        counters=counters,
        rng=rng,
        cfg=logger_cfg,
        retarder_max_n=params.retarder_max_n,
        gaps=gaps,
        meta=meta,
    )
    truth = build_truth(
        drive_rel, route, t_epoch0_s=t_epoch0_s, ident=ident, gaps=gaps, weighbridge_mass_kg=mass_kg, head_wind_mps=head
    )
    return SimulatedTrip(truck.registration, truck.driver, truck.style.name, trip_code, raw, truth, route)


def planned_trip_count(config: FleetConfig) -> int:
    """How many trips :func:`simulate_fleet` yields for ``config``, without simulating them (the same first
    draw of each truck-day's generator; for progress bars)."""
    n = 0
    for ti in range(config.trucks):
        for day in range(config.days):
            rng = np.random.default_rng(np.random.SeedSequence([config.seed, 4, ti, day]))
            n += int(rng.integers(config.trips_per_day[0], config.trips_per_day[1] + 1))
    return n


def simulate_fleet(config: FleetConfig, *, engine: EngineMap | None = None) -> Iterator[SimulatedTrip]:
    """Yield every trip of the fleet, truck by truck, day by day (deterministic for ``config.seed``)."""
    routes = build_network(config)
    trucks = build_trucks(config)
    eng = engine or build_engine_map(DAF_CF85)
    for ti, truck in enumerate(trucks):
        params = VehicleParams(truck.spec, eng)
        rng_c = np.random.default_rng(np.random.SeedSequence([config.seed, 3, ti]))
        odo = float(rng_c.uniform(1e8, 4e8))
        fuel_total = round(odo / 1e5 * 33.0, 1)
        def_pct = float(rng_c.uniform(40, 95))
        for day in range(config.days):
            date = config.start_date + dt.timedelta(days=day)
            rng = np.random.default_rng(np.random.SeedSequence([config.seed, 4, ti, day]))
            n_trips = int(rng.integers(config.trips_per_day[0], config.trips_per_day[1] + 1))
            day0 = dt.datetime(date.year, date.month, date.day, 6, 0, tzinfo=dt.UTC).timestamp()
            t = day0 + float(rng.uniform(0, 1800))
            ambient = float(rng.normal(12.0, 5.0))
            wind = float(rng.weibull(2.0) * 4.5) if config.wind else 0.0
            wind_from = float(rng.uniform(0, 360))
            day_lost = bool(rng.random() < config.logger.p_day_lost)
            for k in range(n_trips):
                route = routes[int(rng.integers(len(routes)))]
                mass = float(draw_weighbridge_mass(rng))
                code = f"{date:%Y.%m.%d}-{k + 1}"
                counters = TruckCounters(odo, fuel_total, def_pct, ambient)
                trip = simulate_trip(
                    route,
                    truck,
                    params,
                    rng,
                    t_epoch0_s=round(t, 2),
                    mass_kg=mass,
                    trip_code=code,
                    counters=counters,
                    logger_cfg=config.logger,
                    wind_mps=wind,
                    wind_from_deg=wind_from,
                )
                if day_lost:
                    trip = SimulatedTrip(
                        trip.truck,
                        trip.driver,
                        trip.style,
                        trip.trip_code,
                        RawTrip({}, trip.raw.meta),
                        trip.truth,
                        trip.route,
                        logged=False,
                    )
                yield trip
                odo += trip.truth.summary["distance_m"]
                fuel_total += trip.truth.summary["fuel_used_l"]
                def_pct = max(def_pct - 100 * 0.05 * trip.truth.summary["fuel_used_l"] / 60.0, 5.0)
                if def_pct < 15:
                    def_pct = 95.0
                t = trip.truth.summary["t_end_s"] + float(rng.uniform(1200, 3600)) * truck.style.dwell_factor


def _json_default(o: object) -> object:
    if isinstance(o, np.integer | np.floating):
        return o.item()
    if isinstance(o, dt.date):
        return o.isoformat()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def write_fleet(config: FleetConfig, out_dir: str | Path, fmt: Literal["mcap", "csv"] = "mcap") -> Path:
    """Simulate the fleet; write ``<truck>/<trip_code>.<fmt>``, ``.truth.json``, ``.truth.parquet`` and ``fleet.json``.

    Without ``config.dem_path`` the roads' ground elevation is the emulator's own: it is written as GeoTIFFs,
    ``dem/<route>.tif`` per route and ``dem.tif`` for the whole network (:func:`~pipelines.emulator.roads.
    mosaic_dem`), named in ``fleet.json["dem"]``, so ``pipeline run --dem`` can be given what the road was.

    Output is byte-identical for the same config. Returns ``out_dir``. Raises ``ValueError`` for an
    unknown ``fmt`` before anything is written.
    """
    if fmt not in ("mcap", "csv"):
        raise ValueError(f"fmt must be 'mcap' or 'csv', got {fmt!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trucks = build_trucks(config)
    routes = build_network(config)
    trips_index = []
    for trip in simulate_fleet(config):
        folder = out / trip.truck.replace(" ", "_")
        folder.mkdir(exist_ok=True)
        data_path = folder / f"{trip.trip_code}.{fmt}"
        if trip.logged and fmt == "mcap":
            write_archive(trip.raw, data_path)
        elif trip.logged:
            write_long_csv(trip.raw, data_path)  # (a lost logger day writes the truth only)
        (folder / f"{trip.trip_code}.truth.json").write_text(
            json.dumps(trip.truth.summary, indent=1, sort_keys=True, default=_json_default) + "\n"
        )
        trip.truth.samples.to_parquet(folder / f"{trip.trip_code}.truth.parquet", index=False)
        trips_index.append(
            {
                "truck": trip.truck,
                "driver": trip.driver,
                "style": trip.style,
                "trip_code": trip.trip_code,
                "route": trip.route.name,
                "logged": trip.logged,
                "path": str(data_path.relative_to(out)) if trip.logged else None,
                "fuel_used_l": trip.truth.summary["fuel_used_l"],
                "distance_m": trip.truth.summary["distance_m"],
            }
        )
    dem_file = None
    if config.dem_path is None:  # the roads' own ground (generated terrain): write it so a user can hand it back
        dem_file = "dem.tif"
        write_dem_geotiff(mosaic_dem(routes), out / dem_file)
        for r in routes:
            write_dem_geotiff(r.dem, out / "dem" / f"{r.name}.tif")
    fleet = {
        "seed": config.seed,
        "dem": dem_file,
        "days": config.days,
        "start_date": config.start_date.isoformat(),
        "format": fmt,
        "trucks": [
            {"registration": t.registration, "driver": t.driver, "style": t.style.name, "spec": asdict(t.spec)}
            for t in trucks
        ],
        "drivers": [{"name": t.driver, "truck": t.registration, "style": asdict(t.style)} for t in trucks],
        "styles": sorted({t.style.name for t in trucks}),
        "routes": [r.geometry() for r in routes],
        "trips": trips_index,
    }
    (out / "fleet.json").write_text(json.dumps(fleet, indent=1, sort_keys=True, default=_json_default) + "\n")
    return out
