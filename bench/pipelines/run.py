"""Benchmark of the per-trip pipelines (issue 4): archive read vs full pipeline on a 10 h emulated trip,
speed-mode Douglas-Peucker vs shapely.simplify and the simplification package on 1,000,000 points, and
batch throughput (trip-hours per second) with 1 and 2 local Dask workers.

Run: ``.venv/bin/python bench/pipelines/run.py [--quick]``. Every figure is the median of repeated runs;
ratios are to the baseline measured in the same run. ``--quick`` uses a shorter trip and fewer repeats.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from pipelines.flows import run_trip  # noqa: E402
from pipelines.trip.segmentation import douglas_peucker_speed  # noqa: E402
from pipelines.truck import DAF_CF85  # noqa: E402


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


class _ArchiveTrip:
    """Picklable batch task: read one archive and run the trip flow (with the route's DEM)."""

    def __init__(self, dem: object) -> None:
        self.dem = dem

    def __call__(self, path: str) -> float:
        from pipelines.archive import read_archive

        raw = read_archive(path)
        res = run_trip(raw, DAF_CF85, elevation=self.dem)
        return res.summary["duration_s"] / 3600.0


def bench_trip(tmp: Path, motorway_km: float, repeats: int, target_h: float = 10.0) -> np.ndarray:
    from pipelines.archive import read_archive, write_archive
    from pipelines.emulator.fleet import FleetConfig, simulate_fleet

    t0 = time.perf_counter()
    for _ in range(2):  # one retry with the motorway leg scaled to hit the target duration
        cfg = FleetConfig(
            trucks=1, days=1, seed=3, motorway_km=motorway_km, rural_km=20.0, urban_features=3, trips_per_day=(1, 1)
        )
        trip = next(iter(simulate_fleet(cfg)))
        hours = trip.truth.summary["duration_s"] / 3600.0
        if abs(hours - target_h) < 0.1 * target_h:
            break
        motorway_km *= target_h / hours
    print(
        f"emulated trip: {hours:.2f} h, {trip.raw.n_samples:,} raw samples "
        f"(simulated in {time.perf_counter() - t0:.0f} s)"
    )
    path = tmp / "long.mcap"
    write_archive(trip.raw, path)
    print(f"archive: {path.stat().st_size / 1e6:.1f} MB")
    read_archive(path)
    run_trip(trip.raw, DAF_CF85, elevation=trip.route.dem)  # warm-up (numba cache, imports)
    t_read = median_time(lambda: read_archive(path), repeats)
    t_pipe = median_time(lambda: run_trip(trip.raw, DAF_CF85, elevation=trip.route.dem), repeats)
    scale = 10.0 / hours
    print(f"archive read           : {t_read:7.3f} s   (median of {repeats})")
    print(f"full pipeline          : {t_pipe:7.3f} s   (median of {repeats}; {t_pipe * scale:.3f} s per 10 h)")
    print(f"pipeline / archive read: {t_pipe / t_read:7.2f} x  (target <= 3x; pipeline <= 3 s per 10 h)")
    res = run_trip(trip.raw, DAF_CF85, elevation=trip.route.dem)
    return res.frame["speed_mps"].to_numpy()


def bench_dp(speed: np.ndarray, repeats: int, n: int = 1_000_000, tol: float = 0.15) -> None:
    import shapely
    from simplification.cutil import simplify_coords_idx

    v = np.resize(np.nan_to_num(speed, nan=0.0), n)  # the trip's speed trace, repeated to n points
    t = np.arange(n) / 20.0
    coords = np.column_stack((t, v))
    line = shapely.LineString(coords)
    douglas_peucker_speed(t[:10], v[:10], tol)
    t_ours = median_time(lambda: douglas_peucker_speed(t, v, tol), repeats)
    t_shp = median_time(lambda: shapely.simplify(line, tol, preserve_topology=False), repeats)
    t_simp = median_time(lambda: simplify_coords_idx(coords, tol), repeats)
    kept = douglas_peucker_speed(t, v, tol).size
    kept_shp = len(shapely.get_coordinates(shapely.simplify(line, tol, preserve_topology=False)))
    print(f"Douglas-Peucker on {n:,} points, tolerance {tol} (ours: vertical m/s; libraries: perpendicular in (t, v)):")
    import os

    print(f"  (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"  ours (speed mode)        : {t_ours:7.3f} s  kept {kept:,}")
    print(f"  shapely.simplify         : {t_shp:7.3f} s  kept {kept_shp:,}")
    print(f"  simplification (RDP)     : {t_simp:7.3f} s  kept {len(simplify_coords_idx(coords, tol)):,}")
    print(f"  ours / faster library    : {t_ours / min(t_shp, t_simp):7.3f} x  (target <= 1)")


def bench_batch(tmp: Path, n_trips: int, repeats: int) -> None:
    from distributed import LocalCluster

    from pipelines.archive import write_archive
    from pipelines.batch import SINGLE_THREAD_ENV, run_batch
    from pipelines.emulator.fleet import FleetConfig, simulate_fleet

    cfg = FleetConfig(
        trucks=1, days=n_trips, seed=5, routes=1, motorway_km=2.0, rural_km=2.0, urban_features=3, trips_per_day=(1, 1)
    )
    paths, dem = [], None
    for i, trip in enumerate(simulate_fleet(cfg)):
        p = tmp / f"batch{i}.mcap"
        write_archive(trip.raw, p)
        paths.append(str(p))
        dem = trip.route.dem  # one route: the same DEM for every trip
    task = _ArchiveTrip(dem)
    rates = {}
    for workers in (1, 2):
        with LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=40,
            env=SINGLE_THREAD_ENV,
        ) as cluster:
            addr = cluster.scheduler_address
            list(run_batch(paths[:workers], task, scheduler=addr))  # warm-up every worker
            hours = []

            def once(addr: str = addr, hours: list[float] = hours) -> None:
                hours[:] = [r for _, r in run_batch(paths, task, scheduler=addr)]

            t = median_time(once, repeats)
            rates[workers] = sum(hours) / t
            print(
                f"batch, {workers} worker(s): {len(paths)} trips, {sum(hours):.2f} trip-hours in {t:.2f} s -> "
                f"{rates[workers]:.2f} trip-hours/s (median of {repeats})"
            )
    print(f"  2 workers / 1 worker     : {rates[2] / rates[1]:7.2f} x  (target >= 1.7)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter trip and fewer repeats")
    ap.add_argument("--parts", default="trip,dp,batch", help="comma-separated subset of trip,dp,batch")
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    repeats = 3 if args.quick else 5
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        speed = None
        if "trip" in parts:
            speed = bench_trip(tmp, 60.0 if args.quick else 250.0, repeats, 2.5 if args.quick else 10.0)
        if "dp" in parts:
            if speed is None:  # a random-walk speed trace stands in for the trip's
                speed = np.abs(np.cumsum(np.random.default_rng(0).normal(0, 0.05, 1_000_000)))
            bench_dp(speed, repeats)
        if "batch" in parts:
            bench_batch(tmp, 4 if args.quick else 32, 1 if args.quick else 3)


if __name__ == "__main__":
    main()
