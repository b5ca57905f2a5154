"""Overspeed against OSM limits (issue 15 item 3): the map-matched way's limit per sample against the
emulator's truth on Monaco's real roads, the overspeed share against the truth's, and the figure naming
its limit source. Seeds 3 and 4 were looked at while choosing the 2 km/h margin; seed 5 is checked here.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

import pipelines
from pipelines import columns as C
from pipelines.fleet import overspeed as osp
from pipelines.fleet import report_aggregates as ra
from service.reports import service as svc
from tests.reports.test_score import _period

MONACO = str(pipelines.DATA_DIR / "osm/monaco.osm.pbf")


def test_overspeed_share_adds_the_map_part_and_the_configured_part():
    edges = ra.SPEED_EDGES_MPS
    no_map = np.histogram(np.full(100, 26.5), edges)[0].astype(float)  # 100 samples at 26.5 m/s off the map
    # 300 samples on the map, 30 of them over their limit; configured 25 m/s: the 100 off the map are over
    assert osp.overspeed_share(no_map, 30, 400, 25.0, edges) == pytest.approx(130 / 400)
    assert osp.overspeed_share(no_map, 30, 400, 30.0, edges) == pytest.approx(30 / 400)
    assert osp.overspeed_share(no_map, 0, 0, 25.0, edges) is None


@functools.cache
def _monaco_trip(seed: int):
    from pipelines.emulator.fleet import FleetConfig, simulate_fleet
    from pipelines.flows import run_trip
    from pipelines.roadmap import load_road_map
    from pipelines.truck import DAF_CF85

    cfg = FleetConfig(trucks=1, days=1, seed=seed, osm_path=MONACO, trips_per_day=(1, 1), routes=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        trip = next(iter(simulate_fleet(cfg)))
        res = run_trip(trip.raw, DAF_CF85, road_map=load_road_map(MONACO))
        plain = run_trip(trip.raw, DAF_CF85)
    return trip, res, plain


@pytest.mark.slow
def test_map_limits_match_the_emulators_and_overspeed_is_within_half_a_point_of_truth():
    trip, res, plain = _monaco_trip(5)
    f = res.frame
    s = trip.truth.samples
    idx = np.clip(np.round(s["distance_m"].to_numpy()).astype(np.int64), 0, trip.route.s_m.shape[0] - 1)
    lim_true = trip.route.speed_limit_mps[idx]
    k = np.clip(np.searchsorted(s["t_s"].to_numpy(), f[C.T_S].to_numpy()), 0, len(s) - 1)
    v = f[C.SPEED_MPS].to_numpy()
    lim = f[C.SPEED_LIMIT_MPS].to_numpy()
    moving = v >= 0.5
    on_map = moving & np.isfinite(lim)
    assert on_map.sum() >= 0.95 * moving.sum()
    agree = np.abs(lim[on_map] - lim_true[k][on_map]) < 0.3
    assert agree.mean() >= 0.99, agree.mean()
    vt = s["speed_mps"].to_numpy()
    mt = vt >= 0.5
    true_share = float((vt[mt] > lim_true[mt] + osp.MAP_MARGIN_KMH / 3.6).mean())
    agg = ra.trip_aggregates(f, res.summary)
    fp = _period([("Driver", agg)])
    doc = svc.score_doc(fp.by_driver[0], None, 90.0, None)
    share = doc["sub_scores"]["overspeed"]["input"]["value"]
    print(
        f"matched {on_map.sum() / moving.sum():.3f}, limits agree {agree.mean():.4f}; "
        f"overspeed {share:.4f} vs {true_share:.4f} true"
    )
    assert share == pytest.approx(true_share, abs=0.005)
    src = doc["speed_limit_source"]
    assert src["source"].startswith("osm_maxspeed") and src["osm_share"] >= 0.95
    assert "OSM limits of the map-matched roads" in src["note"]
    # the same trip without the map: the configured limit, and the figure says so
    fp0 = _period([("Driver", ra.trip_aggregates(plain.frame, plain.summary))])
    src0 = svc.score_doc(fp0.by_driver[0], None, 90.0, None)["speed_limit_source"]
    assert src0["source"] == "configured" and src0["osm_share"] == 0.0 and "configured limit 90 km/h" in src0["note"]
