"""Why the improved mass estimate loses a seed to eq 2.2 now and then: what its per-trip error is made of.

Diagnosis, not acceptance (that is ``run.py``). For each trip of ``simulate-fleet --archive`` folders (run
``run.py --keep DIR`` first) the per-trip pipeline runs as ``pipeline run`` does (no DEM: with the phone
accelerometer the DEM does not change the force-balance fit), the departure segment's force-balance inputs
are captured, and the same fit (:func:`pipelines.trip.mass.fit_mass_force_balance`) is repeated with one
input at a time replaced by the emulator's truth from ``.truth.parquet``:

* ``measured``: the fit as the pipeline makes it (the likelihood alone, ``fb_mass_kg``);
* ``true z``: the specific force z = a + g sin θ of the truth instead of the phone accelerometer's;
* ``true F``: the truth's wheel force (less the rotating parts' inertia, as the pipeline's) instead of the
  FMS torque's;
* ``white z``: the truth's z plus white noise of the accelerometer's measured grid-level scatter, three
  draws: what the accelerometer's vibration noise alone does to the fit.

It prints per trip the error of each [%] and the fit's own 1-σ (before ``MassModel.se_inflation``), then the
rms over all trips. Usage: ``python bench/mass/noise.py DIR/seed48 DIR/seed55 …``.
"""

from __future__ import annotations

import argparse
import json
import sys
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import pipelines.tripsteps as steps  # noqa: E402
from pipelines.archive import read_archive  # noqa: E402
from pipelines.flows import run_trip  # noqa: E402
from pipelines.trip.mass import ForceBalanceFit, rotating_mass_kg  # noqa: E402
from pipelines.truck import DAF_CF85, G_MPS2  # noqa: E402

_FIT = steps.fit_mass_force_balance
COLUMNS = ("measured", "true z", "true F", "white z 1", "white z 2", "white z 3")


def _err(fit: ForceBalanceFit, m_kg: float) -> tuple[float, float]:
    se_pct = 100 * fit.inv_mass_se_per_kg / fit.inv_mass_per_kg
    return 100 * (1 / fit.inv_mass_per_kg - m_kg) / m_kg, se_pct


def diagnose(path: str) -> tuple[str, dict[str, tuple[float, float]]] | None:
    """The departure fit of one trip with its inputs swapped for the truth (see the module docstring)."""
    captured: list[tuple[tuple[Any, ...], dict[str, Any]]] = []

    def capture(*a: Any, **k: Any) -> ForceBalanceFit:
        captured.append((a, k))
        return _FIT(*a, **k)

    steps.fit_mass_force_balance = capture  # type: ignore[assignment]
    try:
        res = run_trip(read_archive(path), DAF_CF85)
    finally:
        steps.fit_mass_force_balance = _FIT
    if not captured:
        return None
    (F, v, z, mask, truck), kw = captured[0]
    model = kw["model"]
    kw = {**kw, "model": type(model)(**{**model.__dict__, "se_inflation": 1.0})}
    m_kg = float(json.loads(Path(path.replace(".mcap", ".truth.json")).read_text())["weighbridge_mass_kg"])
    tr = pd.read_parquet(
        path.replace(".mcap", ".truth.parquet"), columns=["t_s", "accel_mps2", "grade_rad", "engine_force_n"]
    )
    t = res.frame["t_s"].to_numpy()

    def truth(col: str) -> np.ndarray:
        return np.interp(t, tr["t_s"].to_numpy(), tr[col].to_numpy())

    z_true = truth("accel_mps2") + G_MPS2 * np.sin(truth("grade_rad"))
    rot = rotating_mass_kg(res.frame["gear"].to_numpy(), truck) * res.frame["accel_mps2"].to_numpy()
    F_true = truth("engine_force_n") - rot
    m = np.asarray(mask, dtype=bool) & np.isfinite(z) & np.isfinite(z_true)
    sigma = float(np.std(np.asarray(z)[m] - z_true[m]))
    out = {
        "measured": _err(_FIT(F, v, z, mask, truck, **kw), m_kg),
        "true z": _err(_FIT(F, v, z_true, mask, truck, **kw), m_kg),
        "true F": _err(_FIT(F_true, v, z, mask, truck, **kw), m_kg),
    }
    rng = np.random.default_rng(0)
    for k in range(3):
        zw = z_true + rng.normal(0.0, sigma, z_true.size)
        out[f"white z {k + 1}"] = _err(_FIT(F, v, zw, mask, truck, **kw), m_kg)
    return "/".join(Path(path).parts[-3:]), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("roots", nargs="+", help="simulate-fleet --archive folders")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    paths = sorted(str(p) for r in a.roots for p in Path(r).rglob("*.mcap"))
    rows = []
    with Pool(a.workers) as pool:
        for r in pool.imap(diagnose, paths):
            if r is None:
                continue
            name, out = r
            rows.append(out)
            print(
                f"{name:44s} "
                + "  ".join(f"{c} {out[c][0]:+6.2f}" for c in COLUMNS)
                + f"  (fit 1-σ {out['measured'][1]:.2f} %)"
            )
    for c in COLUMNS:
        e = np.array([r[c][0] for r in rows])
        print(
            f"rms over {len(rows)} trips: {c:10s} {np.sqrt(np.mean(e**2)):5.2f} %  "
            f"(median |error| {np.median(np.abs(e)):.2f} %)"
        )
    print(f"median fit 1-σ (before se_inflation): {np.median([r['measured'][1] for r in rows]):.2f} %")


if __name__ == "__main__":
    main()
