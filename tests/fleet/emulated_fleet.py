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
    cfg = FleetConfig(
        trucks=2, days=days, seed=seed, routes=2, osm_path=MONACO, osm_roundabouts=4, trips_per_day=(2, 3)
    )
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow warnings inside the trip steps at v = 0
        for trip in simulate_fleet(cfg):
            res = run_trip(trip.raw, DAF_CF85)
            out.append(
                EmulatedTrip(
                    f"{trip.truck}/{trip.trip_code}",
                    trip.driver,
                    trip.style,
                    res.frame,
                    res.junctions,
                    trip.truth.summary,
                    trip.truth.samples,
                )
            )
    return tuple(out)


@dataclass(frozen=True)
class TruthPass:
    """A true roundabout pass mapped onto an OSM geofence (rings split into several ways are one pass)."""

    geofence_id: str
    t_enter_s: float
    t_exit_s: float
    entry_node: int | None  # OSM ring node where the truck joined the ring (None if the emulator has no arm there)
    exit_node: int | None
    in_gap: bool  # a logger outage overlaps the pass (no GPS to find it with)


def _node(arm: str) -> int | None:
    return int(arm.split("@")[1]) if "@" in arm else None


def truth_passes(trip: EmulatedTrip, way_to_geofence: dict[int, str]) -> list[TruthPass]:
    """The emulator's roundabout crossings of ``trip`` as :class:`TruthPass` es.

    The emulator treats every OSM ``junction=roundabout`` way as its own ring; one real roundabout is often
    split into several ways (Monaco's Rond-Point du Portier has 7), so consecutive crossings of ways of the
    same geofence less than 60 s apart are one pass (entry of the first, exit of the last).
    """
    cs = sorted((c for c in trip.truth["crossings"] if c["kind"] == "roundabout"), key=lambda c: c["t_enter_s"])
    rows: list[dict[str, Any]] = []
    for c in cs:
        gid = way_to_geofence[int(c["id"].split("-")[1])]
        if rows and rows[-1]["gid"] == gid and c["t_enter_s"] - rows[-1]["t1"] < 60.0:
            rows[-1].update(t1=c["t_exit_s"], exit=c["exit_arm"])
        else:
            rows.append(
                {"gid": gid, "t0": c["t_enter_s"], "t1": c["t_exit_s"], "entry": c["entry_arm"], "exit": c["exit_arm"]}
            )
    gaps = trip.truth["gaps"]
    return [
        TruthPass(
            r["gid"],
            r["t0"],
            r["t1"],
            _node(r["entry"]),
            _node(r["exit"]),
            any(g["t_start_s"] <= r["t1"] + 30 and g["t_end_s"] >= r["t0"] - 30 for g in gaps),
        )
        for r in rows
    ]


def non_junction_proposals(props: list[Any], net: Any, roundabouts: list[Any], max_m: float = 40.0) -> int:
    """How many proposed geofences are neither within ``max_m`` of an OSM junction node (≥ 3 road links) nor on
    a known ring: the issue-6 "non-junction" count, shared by ``tests/fleet/test_proposals.py`` and
    ``bench/proposals``."""
    import numpy as np

    from pipelines.emulator.roads import to_local

    if not props:
        return 0
    und = (net.graph + net.graph.T) > 0
    jn = np.flatnonzero(np.asarray(und.sum(axis=1)).ravel() >= 3)
    px, py = to_local(
        np.array([p.geofence.centre_lat_deg for p in props]),
        np.array([p.geofence.centre_lon_deg for p in props]),
        net.lat0,
        net.lon0,
    )
    px, py = np.asarray(px)[:, None], np.asarray(py)[:, None]
    dj = np.min(np.hypot(net.x_m[jn][None, :] - px, net.y_m[jn][None, :] - py), axis=1)
    on_ring = np.array([any(p.geofence.border.intersects(r.geofence.core) for r in roundabouts) for p in props])
    return int(np.count_nonzero((dj > max_m) & ~on_ring))
