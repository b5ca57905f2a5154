"""Benchmark of the AAP what-if simulations (issue 9): simulations/s per framework, NMPC real-time factor,
and the speed-up from one to two worker processes.

Run: ``.venv/bin/python bench/whatif/run.py``. Each figure is the median of repeated runs; ratios are to
the baseline measured in the same run (targets: linear ≥ 50 simulations of 240 s per second per core,
non-linear ≥ 20× real time; the 2-worker speed-up is relative to 1 worker). What-if simulations run at
10 Hz with a 4 s horizon; the 50 Hz figure is printed for reference. BLAS is limited to one thread per
process.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from pipelines.drivermodel.aap import Framework, simulate_assisted
from pipelines.drivermodel.cycles import reference_cycle
from pipelines.drivermodel.nmpc import FuelMap, NmpcOptions, simulate_nmpc
from pipelines.drivermodel.tasks import DriverWeights, drive_cycle_scenario

REPEATS = 5


def _sims(fw: Framework, dt: float, n: int) -> float:
    cyc = reference_cycle(dt)
    sc = drive_cycle_scenario(cyc.speed_mps, dt)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(n):  # a different driver each time: gains are recomputed per simulation
        simulate_assisted(sc, DriverWeights(q1s=float(rng.uniform(100, 750))), fw, 0.75)
    return time.perf_counter() - t0


def _cpu(fn) -> float:  # type: ignore[no-untyped-def]
    c0 = time.process_time()
    fn()
    return time.process_time() - c0


def rate(fw: Framework, dt: float, n: int) -> float:
    """Median simulations per second (each a different driver, gain included)."""
    return statistics.median(n / _sims(fw, dt, n) for _ in range(REPEATS))


def cases_rate(repeats: int = 3) -> tuple[float, int, str]:
    """Simulations per CPU second of the issue-19 what-if: fixed + adapted cases, 5 weight draws, 4 routes, a
    power-based map with 40 trip-bootstrap replicates (fuel re-integrated per replicate), intervals combined."""
    from pipelines.drivermodel.adaptation import adapted_case
    from pipelines.drivermodel.cases import DriverModel, run_whatif_cases
    from pipelines.drivermodel.fuelmodels import PowerMapFuel
    from pipelines.drivermodel.quality import Identifiability, WeightInterval
    from pipelines.drivermodel.uncertainty import FuelEnsemble
    from pipelines.drivermodel.whatif import cycle_scenario

    rng = np.random.default_rng(0)
    c0 = np.array([2.0, 0.01, 0.0, 20.0, 0.1, 0.5])
    draws = tuple(PowerMapFuel(tuple(c0 * (1 + 0.05 * rng.standard_normal(6))), 0.92) for _ in range(40))
    ens = FuelEnsemble(PowerMapFuel(tuple(c0), 0.92), draws, "power map", "trip bootstrap")
    w = DriverWeights(q1s=300.0)
    iv = WeightInterval("q1s", 300.0, 150.0, 600.0, False, False, 0.95, 50.0, Identifiability.POINT)
    dm = DriverModel(w, iv, adapted=adapted_case(w, "drive-cycle", None, np.random.default_rng(1), 5))
    routes = [cycle_scenario(n) for n in ("cshvr", "ukbus6", "wvusub", "nyctruck")]
    rates, n = [], 0
    for _ in range(repeats):
        c0_ = time.process_time()
        out = run_whatif_cases(dm, routes, ["decentralised"], "drive-cycle", ensemble=ens)
        n = out.n_simulations
        rates.append(n / (time.process_time() - c0_))
    return statistics.median(rates), n, out.fuel["map_uncertainty"]


def _worker(args: tuple[str, int]) -> tuple[float, float]:
    """One job in a worker process: (wall, CPU) seconds of ``args[1]`` simulations."""
    with threadpool_limits(limits=1):
        c0 = time.process_time()
        wall = _sims(Framework(args[0]), 0.1, args[1])
        return wall, time.process_time() - c0


def pool_throughput(workers: int, n_jobs: int, per_job: int) -> tuple[float, float]:
    """Simulations per wall second of ``workers`` processes, and per CPU second inside them."""
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers) as pool:
        pool.map(_worker, [("decentralised", 1)] * workers)  # warm-up imports
        t0 = time.perf_counter()
        out = pool.map(_worker, [("decentralised", per_job)] * n_jobs, chunksize=1)
        wall = time.perf_counter() - t0
    return n_jobs * per_job / wall, n_jobs * per_job / sum(c for _, c in out)


def main() -> None:
    print("240 s stop-free suburban cycle, driver q1s ∈ [100, 750], feedback q2s = 80, q2φ = 50, ρ1 = 0.75")
    target = 50.0
    for fw in (Framework.NONE, Framework.DECENTRALISED, Framework.ONE_SIDED, Framework.COOPERATIVE):
        r10 = rate(fw, 0.1, 20)
        r50 = rate(fw, 0.02, 3)
        print(
            f"linear {fw.value:14} 10 Hz: {r10:7.1f} sim/s  ({r10 / target:5.2f} x target 50/s)   "
            f"50 Hz: {r50:6.1f} sim/s"
        )
    bare_cpu = statistics.median(
        20 / t for t in (_cpu(lambda: _sims(Framework.DECENTRALISED, 0.1, 20)) for _ in range(REPEATS))
    )
    cr, n_sims, unc = cases_rate()
    print(
        f"what-if with propagated uncertainty (fixed + adapted, 5 weight draws x 4 routes, {unc}): "
        f"{n_sims} simulations, {cr:6.1f} sim per CPU s ({cr / target:5.2f} x target 50/s per core; bare "
        f"decentralised {bare_cpu:6.1f} sim per CPU s in the same run, ratio {cr / bare_cpu:4.2f})"
    )
    cyc = reference_cycle(0.1)
    fuel = FuelMap.from_vecto()
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        simulate_nmpc(cyc.t_s, cyc.speed_mps, options=NmpcOptions(q_speed=300.0, q_fuel=500.0), fuel=fuel)
        ts.append(time.perf_counter() - t0)
    rt = cyc.duration_s / statistics.median(ts)
    print(
        f"non-linear MPC (Appendix 2, fuel in cost): {statistics.median(ts):.3f} s per 240 s = {rt:6.1f} x real "
        f"time ({rt / 20:5.2f} x target 20x)"
    )
    # worker processes (spawned, BLAS limited to one thread each: env before spawn + threadpool_limits in the job)
    print(f"load average before the worker runs: {os.getloadavg()[0]:.2f} on {mp.cpu_count()} cores (shared)")
    runs1 = [pool_throughput(1, 8, 20) for _ in range(3)]
    runs2 = [pool_throughput(2, 8, 20) for _ in range(3)]
    one, two = statistics.median(r[0] for r in runs1), statistics.median(r[0] for r in runs2)
    cpu1, cpu2 = statistics.median(r[1] for r in runs1), statistics.median(r[1] for r in runs2)
    print(f"workers: 1 → {one:6.1f} sim/s, 2 → {two:6.1f} sim/s, speed-up {two / one:4.2f} x (wall clock)")
    print(
        f"per CPU second inside the workers: 1 → {cpu1:6.1f} sim/s, 2 → {cpu2:6.1f} sim/s "
        f"(ratio {cpu2 / cpu1:4.2f}: < 1 means the two processes slow each other, e.g. shared cache/memory)"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"  # inherited by the spawned worker processes before they import numpy
    with threadpool_limits(limits=1):
        main()
