"""Emulator benchmark: simulation speed as a multiple of real time for one truck-day, and MCAP read speed.

Run: ``.venv/bin/python bench/emulator/run.py [--repeats 3]``. Prints medians of repeated runs:

1. One truck, one ~10 h day of trips (drive core + logger + truth, route network built once beforehand):
   simulated seconds / wall seconds. Target: >= 1,000x real time (a 10 h day in under 36 s).
   Baseline in the same run: the same time-stepping core interpreted by Python (numba's ``py_func``) on a
   short drive, scaled to the same simulated time.
2. Reading a 10 h trip archive (~20 M samples) with ``read_archive``; baseline in the same run: ``np.load``
   of the same arrays from an uncompressed ``.npz`` (the raw binary floor).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pipelines.archive import read_archive, write_archive
from pipelines.emulator import fleet as fl
from pipelines.emulator import vehicle as vh
from pipelines.emulator.drivers import STYLES
from pipelines.emulator.engine import build_engine_map
from pipelines.signals import SIGNALS, STREAMED_SIGNALS
from pipelines.tripdata import RawTrip, SignalSeries
from pipelines.truck import DAF_CF85


def bench_day(cfg: fl.FleetConfig, routes, trucks, engine) -> tuple[float, float, int]:
    """Simulate one truck-day; returns (simulated s, wall s, raw samples)."""
    params = vh.VehicleParams(DAF_CF85, engine)
    rng = np.random.default_rng(123)
    t_epoch = 1473058800.0
    sim = 0.0
    samples = 0
    t0 = time.perf_counter()
    k = 0
    while sim < 10 * 3600:
        route = routes[k % len(routes)]
        counters = fl.TruckCounters(2e8, 6.6e4, 80.0, 12.0)
        trip = fl.simulate_trip(
            route,
            trucks[0],
            params,
            rng,
            t_epoch0_s=t_epoch,
            mass_kg=41000.0,
            trip_code=f"2016.09.05-{k + 1}",
            counters=counters,
            logger_cfg=cfg.logger,
            wind_mps=3.0,
            wind_from_deg=200.0,
        )
        sim += trip.truth.summary["duration_s"]
        samples += trip.raw.n_samples
        t_epoch = trip.truth.summary["t_end_s"] + 1800.0
        k += 1
    return sim, time.perf_counter() - t0, samples


def bench_python_core(engine, sim_s: float = 60.0) -> float:
    """Wall seconds per simulated second of the pure-Python core (numba ``py_func``)."""
    n = 3001
    params = vh.VehicleParams(DAF_CF85, engine)
    one = np.ones(1)
    stops = vh.StopPlan(np.array([n - 6.0]), np.array([4]), 0 * one, one, one, 0 * one, 0 * one, 0 * one)
    jit = vh._run_core
    vh._run_core = jit.py_func
    try:
        t0 = time.perf_counter()
        r = vh.simulate_drive(
            params,
            STYLES["normal"],
            speed_limit_mps=np.full(n, 20.0),
            curvature_1pm=np.zeros(n),
            grade_rad=np.zeros(n),
            zone=np.full(n, 3),
            stops=stops,
            mass_kg=40000.0,
            rng=np.random.default_rng(0),
            max_duration_s=sim_s,
        )
        wall = time.perf_counter() - t0
    finally:
        vh._run_core = jit
    return wall / (r.data.shape[0] / vh.OUT_HZ)


def ten_hour_trip(rng: np.random.Generator) -> RawTrip:
    T = 36000.0
    sig = {}
    for n in STREAMED_SIGNALS:
        t = 1.49e9 + np.arange(0, T, 1 / SIGNALS[n].rate_hz)
        sig[n] = SignalSeries(t, np.round(rng.normal(50, 5, t.size), 3))
    sig["ignition"] = SignalSeries(np.array([1.49e9, 1.49e9 + T]), np.array([1.0, 0.0]))
    return RawTrip(sig, {"truck": "HW16 ABC"})


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cfg = fl.FleetConfig(trucks=1, days=1, routes=2, motorway_km=40.0, rural_km=15.0)
    engine = build_engine_map(DAF_CF85)
    t0 = time.perf_counter()
    routes = fl.build_network(cfg)
    trucks = fl.build_trucks(cfg)
    print(
        f"route network: {len(routes)} routes, {sum(r.length_m for r in routes) / 1000:.1f} km, "
        f"built in {time.perf_counter() - t0:.1f} s (once per fleet)"
    )
    bench_day(cfg, routes[:1], trucks, engine)  # warm-up: numba cache / JIT
    runs = [bench_day(cfg, routes, trucks, engine) for _ in range(args.repeats)]
    sim = statistics.median(r[0] for r in runs)
    wall = statistics.median(r[1] for r in runs)
    samples = statistics.median(r[2] for r in runs)
    multiple = sim / wall
    print(
        f"one truck-day: {sim / 3600:.2f} h simulated, {samples / 1e6:.1f} M raw samples, wall {wall:.2f} s "
        f"(median of {args.repeats}) -> {multiple:,.0f}x real time (target >= 1,000x)"
    )
    py = statistics.median(bench_python_core(engine) for _ in range(args.repeats))
    print(
        f"baseline pure-Python core: {1 / py:,.1f}x real time (core only) -> emulator/baseline = {multiple * py:,.0f}"
    )
    rng = np.random.default_rng(0)
    trip = ten_hour_trip(rng)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "trip.mcap"
        write_archive(trip, path)
        npz = Path(d) / "trip.npz"
        np.savez(
            npz,
            **{f"{k}_t": s.t_s for k, s in trip.signals.items()},
            **{f"{k}_v": s.values for k, s in trip.signals.items()},
        )
        reads = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            back = read_archive(path)
            reads.append(time.perf_counter() - t0)
        base = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            with np.load(npz) as z:
                _ = {k: z[k] for k in z.files}
            base.append(time.perf_counter() - t0)
        r_med, b_med = statistics.median(reads), statistics.median(base)
        print(
            f"read_archive 10 h trip: {back.n_samples / 1e6:.1f} M samples, {path.stat().st_size / 1e6:.0f} MB, "
            f"{r_med:.2f} s (median of {args.repeats}) = {back.n_samples / r_med / 1e6:.1f} M samples/s; "
            f"baseline np.load .npz {b_med:.2f} s -> ratio {r_med / b_med:.1f}x"
        )


if __name__ == "__main__":
    main()
