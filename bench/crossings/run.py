"""Benchmark: match a month of one fleet's trips against 100 geofences (issue 6 target ≤ 5 s for 10 trucks).

Workload: 10 trucks × 22 working days, one 8-hour trip a day. Geofences: the 57 OSM roundabouts of Monaco and
Liechtenstein plus 43 copies of Monaco's moved 0.1° north (a synthetic neighbouring town) = 100. A day's
trip alternates 5 minutes of driving between random points of the region with a pass straight through a
random roundabout (entry gate → centre → exit gate; 15 m/s between, 7 m/s through), 3 m GPS noise (1 Hz,
interpolated): a deliberately dense,
urban worst case (a real month has long motorway stretches far from any border). To bound memory, the 10 trucks
reuse a pool of 22 generated day-trips (each truck's month = all 22, time-shifted). Both the 20 Hz trip frame
(what the worker matches) and the 1 Hz native phone GPS are timed.

Baseline, measured in the same run: the plain shapely 2 approach (``shapely.points`` for every fix +
``STRtree.query(..., predicate="intersects")``) on a sample of trips — only the point-in-polygon stage, i.e. a
lower bound on a naive implementation; the ratio compares per-trip medians (2 trips × 3 runs).

Run: ``.venv/bin/python bench/crossings/run.py``
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import shapely

import pipelines
from pipelines.fleet.crossings import build_index
from pipelines.fleet.geofences import Geofence, geofences_from_osm

N_TRUCKS, N_DAYS, HOURS = 10, 22, 8.0
REPEATS = 3


def fleet_geofences() -> list[Geofence]:
    mon = geofences_from_osm(pipelines.DATA_DIR / "osm/monaco.osm.pbf")
    lie = geofences_from_osm(pipelines.DATA_DIR / "osm/liechtenstein.osm.pbf")
    copies = []
    for g in (mon + lie)[:43]:

        def shift(xy):
            return xy + np.array([0.0, 0.1])

        gates = tuple(type(x)(x.name, x.role, x.lat_deg + 0.1, x.lon_deg) for x in g.gates)
        copies.append(
            Geofence(
                g.geofence_id + "-n",
                g.name,
                shapely.transform(g.border, shift),
                gates,
                core=shapely.transform(g.core, shift) if g.core is not None else None,
            )
        )
    return [*mon, *lie, *copies]


def day_trip(gfs: list[Geofence], rng: np.random.Generator, rate_hz: float) -> tuple[np.ndarray, ...]:
    """One day's (t, lat, lon) at ``rate_hz`` in one region, and the number of roundabout passes in it."""
    region = [g for g in gfs if abs(g.centre_lat_deg - gfs[int(rng.integers(len(gfs)))].centre_lat_deg) < 0.05]
    lat_c = np.mean([g.centre_lat_deg for g in region])
    m_per_deg = 111_320.0
    cos = np.cos(np.radians(lat_c))
    pts_lat, pts_lon = [], []
    total_s, n_pass = 0.0, 0
    cur = np.array([region[0].centre_lat_deg, region[0].centre_lon_deg])
    while total_s < HOURS * 3600:
        g = region[int(rng.integers(len(region)))]
        e = g.entries[int(rng.integers(len(g.entries)))]
        x = g.exits[int(rng.integers(len(g.exits)))]
        seq = [
            cur,
            np.array([e.lat_deg, e.lon_deg]),
            np.array([g.centre_lat_deg, g.centre_lon_deg]),
            np.array([x.lat_deg, x.lon_deg]),
        ]
        for k, (a, b) in enumerate(itertools.pairwise(seq)):
            d_m = np.hypot((b[0] - a[0]) * m_per_deg, (b[1] - a[1]) * m_per_deg * cos)
            speed = 15.0 if k == 0 else 7.0  # between junctions, then through the roundabout
            n = max(int(d_m / speed * rate_hz), 1)
            u = np.arange(n) / n
            pts_lat.append(a[0] + u * (b[0] - a[0]))
            pts_lon.append(a[1] + u * (b[1] - a[1]))
            total_s += n / rate_hz
        cur = seq[-1]
        n_pass += 1
    lat = np.concatenate(pts_lat)
    lon = np.concatenate(pts_lon)
    t = np.arange(lat.size) / rate_hz
    knots = np.arange(0.0, t[-1] + 2.0)  # GPS noise at the phone's 1 Hz, interpolated like a resampled frame
    lat = lat + np.interp(t, knots, rng.normal(0, 3.0 / m_per_deg, knots.size))
    lon = lon + np.interp(t, knots, rng.normal(0, 3.0 / (m_per_deg * cos), knots.size))
    return t, lat, lon, n_pass


def main() -> None:
    rng = np.random.default_rng(2026)
    gfs = fleet_geofences()
    t0 = time.perf_counter()
    index = build_index(gfs)
    t_build = time.perf_counter() - t0
    print(
        f"geofences: {len(gfs)}; index build {t_build * 1e3:.1f} ms; {index.cell_keys.size} grid cells of "
        f"{index.cell_deg * 111_320:.0f} m"
    )
    for rate_hz in (20.0, 1.0):
        pool = [day_trip(gfs, rng, rate_hz) for _ in range(N_DAYS)]
        n_fix = sum(p[0].size for p in pool) * N_TRUCKS
        runs, cpu, n_found = [], [], 0
        for _ in range(REPEATS):
            t0, c0 = time.perf_counter(), time.process_time()
            n_found = 0
            for truck in range(N_TRUCKS):
                for day, (t, lat, lon, _) in enumerate(pool):
                    df = index.match(t + 86400.0 * day, lat, lon, {"truck": truck})
                    n_found += len(df)
            runs.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        month_s, month_cpu_s = float(np.median(runs)), float(np.median(cpu))
        n_true = sum(p[3] for p in pool) * N_TRUCKS
        # per-trip medians: indexed vs baseline on the first 5 trips
        per_idx, per_base = [], []
        for t, lat, lon, _ in pool[:2]:
            r_i, r_b = [], []
            for _ in range(REPEATS):
                t0 = time.perf_counter()
                index.match(t, lat, lon)
                r_i.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                index.tree.query(shapely.points(lon, lat), predicate="intersects")
                r_b.append(time.perf_counter() - t0)
            per_idx.append(np.median(r_i))
            per_base.append(np.median(r_b))
        mi, mb = float(np.median(per_idx)), float(np.median(per_base))
        print(
            f"[{rate_hz:g} Hz] month: {N_TRUCKS} trucks × {N_DAYS} days × {HOURS:g} h = {n_fix / 1e6:.1f} M fixes; "
            f"match time median of {REPEATS}: wall {month_s:.2f} s, CPU {month_cpu_s:.2f} s (target ≤ 5 s); "
            f"crossings found {n_found} for {n_true} generated passes (others are clipped on the way; straight "
            f"chords through a ring's edge shorter than min_core_s are not counted)"
        )
        print(
            f"[{rate_hz:g} Hz] per trip median: indexed {mi * 1e3:.1f} ms, baseline shapely STRtree on all fixes "
            f"{mb * 1e3:.1f} ms; ratio baseline/indexed {mb / mi:.1f}×"
        )
        del pool


if __name__ == "__main__":
    main()
