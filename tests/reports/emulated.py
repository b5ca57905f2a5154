"""An emulated fleet run through the trip pipeline, with its ground truth, loaded into a test database.

Two driving styles (``aggressive``, ``economical``), several trucks, short routes: every trip is
simulated by :func:`pipelines.emulator.fleet.simulate_fleet`, processed by
:func:`pipelines.flows.run_trip` and stored with :func:`service.results.service.persist_result`, the
worker's own persistence. Per trip we keep the figures recomputed from the emulator's ground truth
(``truth.samples`` / ``truth.summary``), not the truth frame itself, to keep memory small; the pipeline
result and the raw trip are built once per test session and kept on disk (:mod:`tests.fleet_cache`),
loaded when a test touches ``result`` or ``raw``.
"""

from __future__ import annotations

import datetime as dt
import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import Engine

from pipelines.emulator.fleet import FleetConfig, SimulatedTrip, simulate_fleet
from pipelines.flows import TripResult as FlowResult
from pipelines.flows import run_trip
from pipelines.truck import DAF_CF85
from tests.fleet_cache import Stored, cached_trips

#: an emulated month: 4 trucks (2 per style) × 30 days × 1 trip = 120 trips (≈ 2 min of simulation and pipeline)
CFG = FleetConfig(
    trucks=4, days=30, seed=11, trips_per_day=(1, 1), motorway_km=2.5, rural_km=1.5, urban_features=2, routes=2
)


@dataclass(frozen=True)
class TruthFigures:
    """Ground-truth totals of one trip (seconds at 20 Hz, metres, litres)."""

    truck: str
    driver: str
    style: str
    start_s: float
    end_s: float
    distance_m: float
    fuel_used_l: float
    mass_kg: float
    engine_on_s: float
    moving_s: float
    state_a_s: dict[str, float]
    state_b_s: dict[str, float]
    high_pedal_high_speed_s: float
    cruise_rural_motorway_m: float
    rural_motorway_m: float
    idle_s: float = 0.0  # stationary with the engine on and the PTO off (the emulator's engine runs all trip)
    pto_s: float = 0.0  # stationary with the discharge PTO running


@dataclass(frozen=True)
class EmulatedTrip:
    """One trip: its truth figures in memory; its pipeline result and raw trip loaded from disk on access."""

    truth: TruthFigures
    n_samples: int
    stored_result: Stored[FlowResult]
    stored_raw: Stored[Any]

    @property
    def result(self) -> FlowResult:
        return self.stored_result.load()

    @property
    def raw(self) -> Any:
        return self.stored_raw.load()


def truth_figures(trip: SimulatedTrip) -> TruthFigures:
    """Report totals recomputed from the emulator's per-sample ground truth."""
    s = trip.truth.samples
    t = s["t_s"].to_numpy()
    dt_s = np.diff(t, append=t[-1] + np.median(np.diff(t)))
    v = s["speed_mps"].to_numpy()
    moving = v >= 0.5
    sa, sb = s["state_a"].to_numpy(), s["state_b"].to_numpy()
    pedal, cruise = s["pedal_pct"].to_numpy(), s["cruise"].to_numpy()
    ds = np.diff(s["distance_m"].to_numpy(), append=s["distance_m"].to_numpy()[-1])
    fast = v >= 50 / 3.6
    sm = trip.truth.summary
    return TruthFigures(
        trip.truck,
        trip.driver,
        trip.style,
        float(sm["t_start_s"]),
        float(sm["t_end_s"]),
        float(sm["distance_m"]),
        float(sm["fuel_used_l"]),
        float(sm["weighbridge_mass_kg"]),
        float(sm["engine_on_s"]),
        float(dt_s[moving].sum()),
        {k: float(dt_s[sa == k].sum()) for k in ("accelerating", "constant", "decelerating", "stationary")},
        {k: float(dt_s[(sb == k) & moving].sum()) for k in ("braking", "cruise", "accelerator", "coasting")},
        float(dt_s[(pedal > 90.0) & (v > 20.0)].sum()),
        float(ds[cruise & fast].sum()),
        float(ds[fast].sum()),
        float(dt_s[~moving & ~s["pto"].to_numpy()].sum()),
        float(dt_s[~moving & s["pto"].to_numpy()].sum()),
    )


@functools.cache
def emulated_fleet() -> tuple[EmulatedTrip, ...]:
    """The emulated fleet's trips, processed (once per test session, shared on disk by its processes)."""

    def build(store: Any) -> list[EmulatedTrip]:
        out = []
        for k, trip in enumerate(simulate_fleet(CFG)):
            mass = float(trip.truth.summary["weighbridge_mass_kg"])
            res = run_trip(trip.raw, DAF_CF85, weighbridge_mass_kg=mass)
            stored_result, stored_raw = store(f"{k}.result", res), store(f"{k}.raw", trip.raw)
            out.append(EmulatedTrip(truth_figures(trip), trip.raw.n_samples, stored_result, stored_raw))
        return out

    return tuple(cached_trips("reports-month", CFG, build))


@dataclass(frozen=True)
class LoadedFleet:
    fleet_id: int
    manager: str
    driver_ids: dict[str, int]  # driver name → id
    truck_ids: dict[str, int]  # registration → id
    trip_ids: list[int]
    styles: dict[str, str]  # driver name → style


def load_fleet(
    engine: Engine, trips: tuple[EmulatedTrip, ...], name: str = "Emulated Haulage", skip: int = 0
) -> LoadedFleet:
    """Create the fleet, its trucks, drivers and a manager token, and store trips + results
    (``skip`` leaves the first trips out, e.g. to ingest them through the API instead)."""
    from service.admin import service as adm
    from service.db import session_scope
    from service.models import Trip, TripStatus
    from service.results.service import persist_result

    with session_scope(engine) as s:
        f = adm.create_fleet(s, name)
        trucks: dict[str, int] = {}
        drivers: dict[str, int] = {}
        styles: dict[str, str] = {}
        for tr in trips:
            tf = tr.truth
            if tf.truck not in trucks:
                trucks[tf.truck] = adm.create_truck(s, f.id, tf.truck).id
                drivers[tf.driver] = adm.create_driver(s, f.id, tf.driver).id
                adm.assign_driver(s, trucks[tf.truck], drivers[tf.driver], 0.0)
                styles[tf.driver] = tf.style
        manager = adm.create_token(s, f.id, "manager").secret
    ids = []
    for k, tr in enumerate(trips):
        if k < skip:
            continue
        tf = tr.truth
        with session_scope(engine) as s:
            day = dt.datetime.fromtimestamp(tf.start_s, dt.UTC)
            trip = Trip(
                fleet_id=f.id,
                truck_id=trucks[tf.truck],
                driver_id=drivers[tf.driver],
                code=f"{day:%Y.%m.%d}-1",
                day=f"{day:%Y-%m-%d}",
                start_s=tf.start_s,
                end_s=tf.end_s,
                first_sample_s=tf.start_s,
                last_sample_s=tf.end_s,
                status=TripStatus.CLOSED,
                weighbridge_mass_kg=tf.mass_kg,
                n_samples=tr.n_samples,
            )
            s.add(trip)
            s.flush()
            persist_result(s, trip, tr.result)
            ids.append(trip.id)
    return LoadedFleet(f.id, manager, drivers, trucks, ids, styles)
