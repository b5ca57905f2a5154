"""Benchmark: fitting the traction and fuel maps to a month of one truck's data (issue 5, target ≤ 10 s).

A month = 22 working days × 6 h of driving at 20 Hz (9.5 M samples), drawn from the Table 2-3 /
Table 2-4 maps with the thesis lags and 20 % noise, every trip in the fuel mass band (the worst case:
the fuel selection is as large as it gets). Times (median of repeats):

- ``fit_traction_map`` with the lag fitted (eq 2.3), ``fit_fuel_map`` (steady + dynamic with lag,
  eq 2.5), ``fit_power_fuel_map``, ``validate_fuel`` over the month;
- one objective evaluation of the lag search (lag, bin, least squares, r²) against a baseline that does
  the same evaluation the straightforward way (pandas ``cut`` + ``groupby`` for the bins, a full
  design matrix for r²), on the same samples. The ratio is baseline / ours.

Run: ``.venv/bin/python bench/maps/run.py [--days N] [--repeats R]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import numpy as np
import pandas as pd

from pipelines import columns as cols
from pipelines.fleet.fuel_map import fit_fuel_map, fit_power_fuel_map
from pipelines.fleet.map_synthetic import synthetic_map_trips
from pipelines.fleet.map_validation import validate_fuel
from pipelines.fleet.selection import selection_masks
from pipelines.fleet.traction_map import (
    DEFAULT_MIN_BIN_COUNT,
    DEFAULT_PEDAL_EDGES_PCT,
    DEFAULT_SPEED_EDGES_MPS,
    TRACTION_TERMS,
    LaggedSurfaceProblem,
    first_order_lag,
    fit_traction_map,
    polynomial_design,
    r_squared,
)

CPU: list[tuple[str, float]] = []


def median_time(fn: Callable[[], object], repeats: int, label: str = "") -> tuple[float, object]:
    """Median wall time [s] of ``repeats`` calls (the median CPU time is kept in ``CPU`` for the summary)."""
    times, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    if label:
        CPU.append((label, statistics.median(cpu)))
    return statistics.median(times), out


def baseline_evaluation(frames: list[pd.DataFrame], masks: list[np.ndarray], lag_hz: float) -> float:
    """The same objective evaluation written plainly: pandas binning, full design matrix."""
    phi = np.concatenate(
        [
            first_order_lag(f[cols.PEDAL_PCT].to_numpy(float), 0.05, lag_hz)[m]
            for f, m in zip(frames, masks, strict=True)
        ]
    )
    v = np.concatenate([f[cols.SPEED_MPS].to_numpy(float)[m] for f, m in zip(frames, masks, strict=True)])
    y = np.concatenate([f[cols.TRACTION_FORCE_N].to_numpy(float)[m] for f, m in zip(frames, masks, strict=True)])
    df = pd.DataFrame(
        {
            "v": pd.cut(v, DEFAULT_SPEED_EDGES_MPS, include_lowest=True),
            "p": pd.cut(phi, DEFAULT_PEDAL_EDGES_PCT, include_lowest=True),
            "y": y,
        }
    )
    g = df.groupby(["v", "p"], observed=True)["y"].agg(["mean", "count"]).reset_index()
    g = g[g["count"] >= DEFAULT_MIN_BIN_COUNT]
    vc = np.array([iv.mid for iv in g["v"]])
    pc = np.array([ip.mid for ip in g["p"]])
    coef, *_ = np.linalg.lstsq(polynomial_design(vc, pc, TRACTION_TERMS), g["mean"].to_numpy(), rcond=None)
    return r_squared(y, polynomial_design(v, phi, TRACTION_TERMS) @ coef)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--days", type=int, default=22)
    ap.add_argument("--hours-per-day", type=float, default=6.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    t0 = time.perf_counter()
    frames = synthetic_map_trips(
        np.random.default_rng(2026),
        n_trips=a.days,
        duration_s=a.hours_per_day * 3600,
        cruise_fraction=0.2,
        brake_fraction=0.05,
        mass_kg=41900.0,
    )
    n = sum(len(f) for f in frames)
    print(
        f"data: {a.days} trips × {a.hours_per_day:g} h at 20 Hz = {n / 1e6:.2f} M samples "
        f"(generated in {time.perf_counter() - t0:.1f} s); median of {a.repeats} runs"
    )

    t_tm, tm = median_time(lambda: fit_traction_map(frames), a.repeats, "traction")
    print(
        f"fit_traction_map (lag fitted):      {t_tm:6.2f} s   lag {tm.lag_hz:.2f} Hz (true 2.84), "  # type: ignore[union-attr]
        f"r² {tm.r2:.3f}, {tm.n_samples / 1e6:.2f} M selected samples"
    )  # type: ignore[union-attr]
    t_fm, fm = median_time(lambda: fit_fuel_map(frames), a.repeats, "fuel")
    print(
        f"fit_fuel_map (steady + lag fitted): {t_fm:6.2f} s   lag {fm.lag_hz:.2f} Hz (true 5.0), "  # type: ignore[union-attr]
        f"r² {fm.r2:.3f}, steady r² {fm.r2_steady:.3f}"
    )  # type: ignore[union-attr]
    t_pm, pm = median_time(lambda: fit_power_fuel_map(frames), a.repeats, "power")
    print(f"fit_power_fuel_map:                 {t_pm:6.2f} s   r² {pm.r2:.3f}")  # type: ignore[union-attr]
    total = t_tm + t_fm + t_pm
    cpu = dict(CPU)
    print(
        f"traction + fuel maps (the issue's): {t_tm + t_fm:6.2f} s wall, {cpu['traction'] + cpu['fuel']:.2f} s CPU "
        f"(target ≤ 10 s) -> {'OK' if t_tm + t_fm <= 10 else 'OVER TARGET'}"
    )
    print(f"all three map fits:                 {total:6.2f} s wall, {sum(cpu.values()):.2f} s CPU")
    t_val, rep = median_time(lambda: validate_fuel(frames, fm, tm, pm), a.repeats)  # type: ignore[arg-type]
    s = rep.summary()  # type: ignore[union-attr]
    print(
        f"validate_fuel (whole month):        {t_val:6.2f} s   pedal error thesis "
        f"{s['thesis']['pedal']['pooled_error']:+.3f}, cruise thesis {s['thesis']['cruise']['pooled_error']:+.3f}"
        f" / power {s['power']['cruise']['pooled_error']:+.3f}"
    )

    masks, _ = selection_masks(frames, "traction")
    problem = LaggedSurfaceProblem(
        frames,
        masks,
        cols.TRACTION_FORCE_N,
        TRACTION_TERMS,
        DEFAULT_SPEED_EDGES_MPS,
        DEFAULT_PEDAL_EDGES_PCT,
        DEFAULT_MIN_BIN_COUNT,
        "traction map",
    )
    t_ours, ev = median_time(lambda: problem.evaluate(2.84), a.repeats)
    t_base, r2b = median_time(lambda: baseline_evaluation(frames, masks, 2.84), a.repeats)
    print(f"machine load (1-min average) at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(
        f"one lag-search evaluation: ours {t_ours:.3f} s, baseline (pandas cut/groupby) {t_base:.3f} s, "
        f"ratio baseline/ours {t_base / t_ours:.2f}×  (r² {ev.r2:.6f} vs {r2b:.6f})"
    )  # type: ignore[union-attr]
    print(
        f"traction fit / one evaluation: {t_tm / t_ours:.1f} (≈ objective evaluations per lag search, plus selection)"
    )


if __name__ == "__main__":
    main()
