"""Shared fixtures for the emulator tests: one small fleet trip, simulated once per session."""

from __future__ import annotations

import pytest

from pipelines.emulator.fleet import FleetConfig, SimulatedTrip, simulate_fleet
from pipelines.emulator.logger import LoggerConfig

SMALL = dict(routes=1, motorway_km=2.0, rural_km=1.0, urban_features=2, trips_per_day=(1, 1))


@pytest.fixture(scope="session")
def small_config() -> FleetConfig:
    # a high outage rate so the short trip surely has logger gaps to test
    return FleetConfig(trucks=1, days=1, seed=7, logger=LoggerConfig(gap_rate_per_h=10.0), **SMALL)


@pytest.fixture(scope="session")
def small_trip(small_config: FleetConfig) -> SimulatedTrip:
    return next(iter(simulate_fleet(small_config)))
