"""An emulated fleet on Monaco's real roads with ground truth, for the acceptance tests (test helper).

Two trucks, one per thesis style (``aggressive`` ≈ Driver 1, ``economical`` ≈ Driver 2), several days of depot
round trips through Monaco's OSM roundabouts (:mod:`pipelines.emulator.fleet`); each trip is run through the
per-trip pipeline (:func:`pipelines.flows.run_trip`) exactly as the worker does. Simulated once per process.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cache
from typing import Any

import pandas as pd

import pipelines
from pipelines.emulator.fleet import FleetConfig, simulate_fleet
from pipelines.flows import run_trip
from pipelines.truck import DAF_CF85

MONACO = str(pipelines.DATA_DIR / "osm/monaco.osm.pbf")


@dataclass(frozen=True)
class EmulatedTrip:
    """One emulated trip: identity, the pipeline's frame and junction events, and the emulator's truth."""

    trip_id: str
    driver: str
    style: str
    frame: pd.DataFrame
    junctions: pd.DataFrame
    truth: dict[str, Any]
    truth_samples: pd.DataFrame


@cache
def monaco_fleet(days: int, seed: int = 11) -> tuple[EmulatedTrip, ...]:
    """``days`` days of the two-style Monaco fleet, processed by the trip pipeline."""
    cfg = FleetConfig(trucks=2, days=days, seed=seed, routes=2, osm_path=MONACO, osm_roundabouts=4,
                      trips_per_day=(2, 3))
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow warnings inside the trip steps at v = 0
        for trip in simulate_fleet(cfg):
            res = run_trip(trip.raw, DAF_CF85)
            out.append(EmulatedTrip(f"{trip.truck}/{trip.trip_code}", trip.driver, trip.style, res.frame,
                                    res.junctions, trip.truth.summary, trip.truth.samples))
    return tuple(out)
