"""Emulated trips for the difficulty adjustment's acceptance (test helper): drivers of one style on work
of different difficulty.

Every driver has the *same* :class:`~pipelines.emulator.drivers.DriverStyle` (the generator's truth: their
driving differs only by the emulator's noise), but half of them drive mostly a heavy urban delivery route
and the other half mostly a light motorway route; each driver drives both routes (the within-driver
variation the adjustment is fitted on) and the gross mass varies from trip to trip around the driver's
usual load. Built once per test session and cached on disk (:mod:`tests.fleet_cache`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipelines.emulator.drivers import style
from pipelines.emulator.fleet import FleetTruck, TruckCounters, VehicleParams, build_engine_map, simulate_trip
from pipelines.emulator.logger import LoggerConfig
from pipelines.emulator.roads import Terrain, generate_route
from pipelines.fleet import report_aggregates as ra
from pipelines.flows import run_trip
from pipelines.truck import DAF_CF85
from tests.fleet_cache import cached_trips


@dataclass(frozen=True)
class Config:
    seed: int
    style: str = "normal"
    drivers_per_group: int = 2
    trips_per_driver: int = 10
    #: share of a driver's trips on the hard route, per group
    p_hard: tuple[float, float] = (0.8, 0.2)
    #: the driver's usual gross mass per group [kg] and the trip-to-trip spread
    mass_kg: tuple[float, float] = (42_000.0, 32_000.0)
    mass_sd_kg: float = 3_500.0


@dataclass(frozen=True)
class Trip:
    driver: str
    group: str  # "hard" (mostly heavy urban work) or "easy"
    route: str
    mass_kg: float
    agg: dict


def _urban_round(seed: int) -> tuple[Terrain, Any]:
    """The seed's terrain and its part-loaded urban round "H" (0.5 km motorway, 1 km rural, 6 urban features),
    shared by the difficulty fleet's hard work and the harsh-event generator."""
    terrain = Terrain.random(np.random.default_rng([seed, 5]))
    route = generate_route(
        np.random.default_rng([seed, 1]), name="H", motorway_km=0.5, rural_km=1.0, urban_features=6, terrain=terrain
    )
    return terrain, route


@functools.cache
def difficulty_trips(cfg: Config) -> tuple[Trip, ...]:
    def build(store: object) -> list[Trip]:
        terrain, hard = _urban_round(cfg.seed)
        easy = generate_route(
            np.random.default_rng([cfg.seed, 2]),
            name="E",
            motorway_km=5.0,
            rural_km=2.0,
            urban_features=1,
            terrain=terrain,
        )
        params = VehicleParams(DAF_CF85, build_engine_map(DAF_CF85))
        out = []
        for gi, group in enumerate(("hard", "easy")):
            for k in range(cfg.drivers_per_group):
                name = f"{group.title()} Driver {k + 1}"
                truck = FleetTruck(f"HW16 {group[0].upper()}{k}X", name, style(cfg.style), DAF_CF85)
                rng = np.random.default_rng([cfg.seed, 10 + gi, k])
                t0 = 1.5e9 + 86400.0 * (gi * 10 + k)
                for j in range(cfg.trips_per_driver):
                    route = hard if rng.random() < cfg.p_hard[gi] else easy
                    mass = float(np.clip(rng.normal(cfg.mass_kg[gi], cfg.mass_sd_kg), 28_000.0, 44_000.0))
                    trip = simulate_trip(
                        route,
                        truck,
                        params,
                        rng,
                        t_epoch0_s=t0 + 7200.0 * j,
                        mass_kg=mass,
                        trip_code=f"{j}",
                        counters=TruckCounters(1e8, 1e5, 50.0, 12.0),
                        logger_cfg=LoggerConfig(),
                        wind_mps=0.0,
                        wind_from_deg=0.0,
                    )
                    res = run_trip(trip.raw, DAF_CF85, weighbridge_mass_kg=mass)
                    out.append(Trip(name, group, route.name, mass, ra.trip_aggregates(res.frame, res.summary)))
        return out

    return tuple(cached_trips("difficulty", cfg, build))


@dataclass(frozen=True)
class HarshConfig:
    """A driver who brakes and accelerates hard (the aggressive style with a 2.6 m/s² braking, 1.9 m/s²
    acceleration aim and a 1 s preview) on a part-loaded urban round: tens of harsh events per trip."""

    seed: int
    trips: int = 6
    decel_mps2: float = 2.6
    accel_mps2: float = 1.9
    preview_s: float = 1.0


@dataclass(frozen=True)
class HarshTrip:
    distance_m: float
    harsh_brake: int
    harsh_accel: int
    true_brake: int
    true_accel: int


@functools.cache
def harsh_trips(cfg: HarshConfig) -> tuple[HarshTrip, ...]:
    """The trips with the counter's events and the counter's own definition applied to the emulator's true
    speed: on the trip's grid, low-passed by the pipeline's filter (4th-order 1 Hz zero-phase Butterworth,
    §2.2.1) and differentiated — so truth and count differ only by what the logger does to the speed (the
    tyre's scale error, CAN noise and resolution, resampling), not by a different smoothing."""
    import dataclasses

    from pipelines.emulator.drivers import AGGRESSIVE
    from pipelines.trip.filtering import derivative, lowpass_runs

    def build(store: object) -> list[HarshTrip]:
        drv = dataclasses.replace(
            AGGRESSIVE, name="harsh", decel_mps2=cfg.decel_mps2, accel_mps2=cfg.accel_mps2, preview_s=cfg.preview_s
        )
        _terrain, route = _urban_round(cfg.seed)
        params = VehicleParams(DAF_CF85, build_engine_map(DAF_CF85))
        truck = FleetTruck("HW16 HAR", "Harsh Driver", drv, DAF_CF85)
        rng = np.random.default_rng([cfg.seed, 9])
        out = []
        for j in range(cfg.trips):
            mass = float(rng.uniform(16_000.0, 26_000.0))
            trip = simulate_trip(
                route,
                truck,
                params,
                rng,
                t_epoch0_s=1.5e9 + 7200.0 * j,
                mass_kg=mass,
                trip_code=str(j),
                counters=TruckCounters(1e8, 1e5, 50.0, 12.0),
                logger_cfg=LoggerConfig(),
                wind_mps=0.0,
                wind_from_deg=0.0,
            )
            res = run_trip(trip.raw, DAF_CF85, weighbridge_mass_kg=mass)
            agg = ra.trip_aggregates(res.frame, res.summary)
            truth = trip.truth.samples
            v_true = np.interp(res.frame["t_s"].to_numpy(), truth["t_s"].to_numpy(), truth["speed_mps"].to_numpy())
            a = derivative(np.maximum(lowpass_runs(v_true, order=4, cutoff_hz=1.0, rate_hz=20.0), 0.0), 20.0)
            out.append(
                HarshTrip(
                    float(agg["distance_m"]),
                    int(agg["harsh_brake"]),
                    int(agg["harsh_accel"]),
                    ra.harsh_events(a, 20.0, "brake"),
                    ra.harsh_events(a, 20.0, "accel"),
                )
            )
        return out

    return tuple(cached_trips("harsh", cfg, build))
