"""Issue 16 item 6: do geofence proposals cover the busy roundabouts of a fleet without geofences, per seed?

For each region and seed: an emulated fleet over the region's real OSM roads (the configuration of
``tests/fleet/test_proposals.py``'s acceptance test: ``FleetConfig(trucks=2, days=10, routes=2,
osm_roundabouts=4, trips_per_day=(2, 3))``), every trip through the per-trip pipeline (``run_trip``, as the
worker does), no geofences; then :func:`pipelines.fleet.proposals.propose_geofences` on all junction events —
the call ``haulwise geofences propose --fleet F [--osm X]`` makes (``service/geofences/service.py: propose``):

* trips processed with the region's road map (map-matched junction events, a worker with
  ``HAULWISE_OSM_PATH``) and proposals with the extract's junction nodes (``--osm``);
* trips processed without a map (lateral-dynamics events), proposals with ``--osm``;
* the same without ``--osm``, as the service does it (no tracks: the roundabout-share rule alone), and with
  the trips' 1 Hz tracks (the ≥ 3 arms rule too).

Scored against the emulator's truth only: a roundabout is busy if truly passed ≥ 5 times (rings drawn as
several OSM ways are one roundabout, as in the acceptance test); it is covered if a proposal's border reaches
its ring. Also printed: proposals whose centre is > 40 m from a road-graph node of ≥ 3 segments and which reach
no ring (not junctions).

Usage: ``python bench/proposals/run.py --region monaco --seeds 12,13 [--days 10]``. Seed 11 (Monaco) is the
acceptance test's fleet; other seeds were not used to build the proposal code.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import time
import warnings
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import pipelines  # noqa: E402
from pipelines.emulator.fleet import FleetConfig, simulate_fleet  # noqa: E402
from pipelines.emulator.osm import load_osm_network  # noqa: E402
from pipelines.fleet.crossings import Track  # noqa: E402
from pipelines.fleet.geofences import osm_junction_nodes, roundabouts_from_osm  # noqa: E402
from pipelines.fleet.proposals import propose_geofences  # noqa: E402
from pipelines.flows import run_trip  # noqa: E402
from pipelines.roadmap import load_road_map  # noqa: E402
from pipelines.truck import DAF_CF85  # noqa: E402
from tests.fleet.emulated_fleet import EmulatedTrip, non_junction_proposals, truth_passes  # noqa: E402


def fleet(osm: str, seed: int, days: int) -> tuple[list[EmulatedTrip], list[pd.DataFrame]]:
    """The fleet's trips through the pipeline without a map, and the junction events of each trip with the
    region's road map (``run_trip(road_map=…)``, as a worker with ``HAULWISE_OSM_PATH`` set)."""
    cfg = FleetConfig(trucks=2, days=days, seed=seed, routes=2, osm_path=osm, osm_roundabouts=4, trips_per_day=(2, 3))
    out, mapped = [], []
    rm = load_road_map(osm)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for trip in simulate_fleet(cfg):
            res = run_trip(trip.raw, DAF_CF85)
            f = res.frame.iloc[::20][["t_s", "lat_deg", "lon_deg"]].reset_index(drop=True)  # 1 Hz track only
            tid = f"{trip.truck}/{trip.trip_code}"
            out.append(EmulatedTrip(tid, trip.driver, trip.style, f, res.junctions, trip.truth.summary, None))
            mapped.append(run_trip(trip.raw, DAF_CF85, road_map=rm).junctions)
    return out, mapped


def _events(trips: list[EmulatedTrip], junctions: list[pd.DataFrame]) -> pd.DataFrame:
    return pd.concat(
        [j.assign(trip_id=t.trip_id) for t, j in zip(trips, junctions, strict=True) if len(j)], ignore_index=True
    )


def score(trips: list[EmulatedTrip], mapped: list[pd.DataFrame], osm: str) -> None:
    rbs = roundabouts_from_osm(osm)
    gmap = {r.geofence.geofence_id: r.geofence for r in rbs}
    way_to_g = {w: r.geofence.geofence_id for r in rbs for w in r.geofence.osm_way_ids}
    counts: dict[str, int] = {}
    for t in trips:
        for tp in truth_passes(t, way_to_g):
            counts[tp.geofence_id] = counts.get(tp.geofence_id, 0) + 1
    busy = sorted(g for g, c in counts.items() if c >= 5)
    ev = _events(trips, [t.junctions for t in trips])
    ev_map = _events(trips, mapped)
    tracks = [Track(t.frame.t_s.to_numpy(), t.frame.lat_deg.to_numpy(), t.frame.lon_deg.to_numpy()) for t in trips]
    jlat, jlon = osm_junction_nodes(osm)
    net = load_osm_network(osm)
    variants = {
        "map-matched trips, --osm": (ev_map, {"junction_lat_deg": jlat, "junction_lon_deg": jlon}),
        "no-map trips, --osm": (ev, {"junction_lat_deg": jlat, "junction_lon_deg": jlon}),
        "no-map trips, no map": (ev, {}),
        "no-map trips, no map, tracks": (ev, {"tracks": tracks}),
    }
    for name, (events, kw) in variants.items():
        props = propose_geofences(events, **kw)
        covered = [g for g in busy if any(p.geofence.border.intersects(gmap[g].core) for p in props)]
        non_junction = non_junction_proposals(props, net, rbs)
        missed = sorted(set(busy) - set(covered))
        print(
            f"  {name:30s} busy covered {len(covered):2d}/{len(busy):2d} "
            f"({100 * len(covered) / max(len(busy), 1):5.1f} %)  proposals {len(props):3d}  "
            f"non-junction {non_junction:2d}  missed {missed} (passes {[counts[g] for g in missed]})"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--region", default="monaco", help="monaco | liechtenstein (pipelines/data/osm/<region>.osm.pbf)")
    ap.add_argument("--seeds", default="12,13")
    ap.add_argument("--days", type=int, default=10)
    ap.add_argument("--cache", help="keep each fleet's events, tracks and truth here (pickle) and reuse them")
    a = ap.parse_args()
    osm = str(pipelines.DATA_DIR / f"osm/{a.region}.osm.pbf")
    print(f"load average {os.getloadavg()[0]:.1f}")
    for seed in (int(s) for s in a.seeds.split(",")):
        t0 = time.time()
        cache = Path(a.cache) / f"{a.region}-{seed}-{a.days}.pkl" if a.cache else None
        if cache is not None and cache.exists():
            trips, mapped = pickle.loads(cache.read_bytes())
        else:
            trips, mapped = fleet(osm, seed, a.days)
            if cache is not None:
                cache.parent.mkdir(parents=True, exist_ok=True)
                cache.write_bytes(pickle.dumps((trips, mapped)))
        print(f"{a.region} seed {seed}: {len(trips)} trips ({time.time() - t0:.0f} s)")
        score(trips, mapped, osm)


if __name__ == "__main__":
    main()
