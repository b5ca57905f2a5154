"""No-map junction detector: the tuning/diagnosis harness of issue 16 (not the acceptance figures: run.py).

``python bench/realroads/tune.py dump ARCHIVE…`` reads each trip of ``simulate-fleet --archive`` folders (the same
``resample``/``filter`` steps as ``pipeline run``) and stores the inputs of
:func:`pipelines.trip.junctions.detect_junctions` beside the trip (``.jin.npz``), so detector variants can be scored
in seconds; ``python bench/realroads/tune.py score ARCHIVE… [--events]`` runs the detector on them and scores it
against the ``.truth.json`` files with :mod:`score` (``--events`` prints every false detection and every missed
turning crossing with its features).

Tuning set (issue 16, stated in the README): Monaco seed 1 and Liechtenstein seed 1 only. Seeds 2 and 3 of every
region and all of Harrisburg are the check set and were scored only with the final parameters, through run.py.
"""

from __future__ import annotations

import argparse
import json
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))

from score import MIN_TURN_DEG, _window, score_trip_junctions

from pipelines.trip.junctions import JunctionParams, detect_junctions


def _dump_one(path: str) -> str:
    from pipelines.archive import read_archive
    from pipelines.flows import TripConfig
    from pipelines.tripsteps import filter_step, position_of, resample_step

    dest = Path(path.replace(".mcap", ".jin.npz"))
    if dest.exists():
        return str(dest)
    cfg = TripConfig()
    rs = resample_step(read_archive(path), cfg)
    flt = filter_step(rs, cfg)
    pos = position_of(rs)
    nan = np.full(rs.t_s.size, np.nan)
    arrays = {
        "t_s": rs.t_s,
        "speed_mps": flt.speed_mps,
        "accel_lat_mps2": nan if flt.accel_lat_mps2 is None else flt.accel_lat_mps2,
        "lat_deg": pos.lat_deg if pos.has_fix else nan,
        "lon_deg": pos.lon_deg if pos.has_fix else nan,
        "heading_deg": rs.sig.get("bearing", nan),
        "rate_hz": np.array(cfg.rate_hz),
    }
    np.savez_compressed(dest, **{k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()})
    return str(dest)


def load_inputs(npz: Path) -> dict[str, object]:
    d = np.load(npz)
    out: dict[str, object] = {k: d[k] for k in d.files}
    for k in ("accel_lat_mps2", "heading_deg"):
        if not np.isfinite(out[k]).any():  # type: ignore[arg-type]
            out[k] = None
    out["rate_hz"] = float(d["rate_hz"])
    return out


def run_detector(npz: Path, params: JunctionParams) -> pd.DataFrame:
    a = load_inputs(npz)
    return detect_junctions(
        a["t_s"],  # type: ignore[arg-type]
        a["speed_mps"],  # type: ignore[arg-type]
        accel_lat_mps2=a["accel_lat_mps2"],  # type: ignore[arg-type]
        lat_deg=a["lat_deg"],  # type: ignore[arg-type]
        lon_deg=a["lon_deg"],  # type: ignore[arg-type]
        heading_deg=a["heading_deg"],  # type: ignore[arg-type]
        rate_hz=a["rate_hz"],  # type: ignore[arg-type]
        params=params,
    )


def score_folder(root: Path, params: JunctionParams, events: bool = False) -> tuple[int, int, int, int, int]:
    n_det = n_match = n_turn = n_turn_found = n_true = 0
    for npz in sorted(root.rglob("*.jin.npz")):
        mcap = str(npz).replace(".jin.npz", ".mcap")
        truth = json.loads(Path(mcap.replace(".mcap", ".truth.json")).read_text())
        samples = pd.read_parquet(mcap.replace(".mcap", ".truth.parquet"), columns=["t_s", "distance_m"])
        ev = run_detector(npz, params)
        det_t = ev["t_s"].to_numpy(dtype=np.float64)
        s = score_trip_junctions(truth, det_t, samples)
        n_det += s.n_det
        n_match += s.n_det_matched
        n_turn += s.n_turning
        n_turn_found += s.n_turning_found
        n_true += s.n_true
        if events:
            _print_events(npz.stem, truth, samples, ev)
    return n_det, n_match, n_turn, n_turn_found, n_true


def _print_events(name: str, truth: dict, samples: pd.DataFrame, ev: pd.DataFrame) -> None:
    tt, ss = samples["t_s"].to_numpy(), samples["distance_m"].to_numpy()
    cr = truth["crossings"]
    win = np.array([_window(c, tt, ss) for c in cr]).reshape(-1, 2)
    for _, e in ev.iterrows():
        inside = (e.t_s >= win[:, 0]) & (e.t_s <= win[:, 1]) if len(cr) else np.zeros(0, bool)
        if inside.any():
            continue
        mid = win.mean(axis=1)
        j = int(np.argmin(np.abs(mid - e.t_s))) if len(cr) else -1
        dt = e.t_s - mid[j] if j >= 0 else np.nan
        print(
            f"FP {name} t={e.t_s:8.1f} kind={e.kind:10s} turn={e.turn_deg:6.1f} net={e.net_turn_deg:7.1f} "
            f"rmin={e.min_radius_m:6.1f} v={e.speed_mps:5.1f} dur={e.t_end_s - e.t_start_s:5.1f} "
            + " ".join(f"{c}={e[c]:.2f}" for c in ev.columns if c.startswith("f_"))
            + f" nearest dt={dt:7.1f} ({cr[j]['kind'] if j >= 0 else ''})"
        )
    det_t = ev["t_s"].to_numpy()
    for j, c in enumerate(cr):
        turning = c["kind"] == "roundabout" or abs(c.get("turn_deg", 0.0)) >= MIN_TURN_DEG
        if not turning:
            continue
        if ((det_t >= win[j, 0]) & (det_t <= win[j, 1])).any():
            continue
        print(
            f"MISS {name} t={c['t_enter_s']:8.1f}-{c['t_exit_s']:8.1f} kind={c['kind']:10s} "
            f"turn={c.get('turn_deg', float('nan')):6.1f} abs={c.get('abs_turn_deg', float('nan'))} "
            f"man={c.get('manoeuvre', '')}"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("cmd", choices=("dump", "score"))
    ap.add_argument("roots", nargs="+")
    ap.add_argument("--events", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="JunctionParams field=value")
    a = ap.parse_args()
    if a.cmd == "dump":
        paths = sorted(str(p) for r in a.roots for p in Path(r).rglob("*.mcap"))
        with Pool(a.workers) as pool:
            for p in pool.imap_unordered(_dump_one, paths):
                print(p)
        return
    kw = {k: float(v) for k, v in (s.split("=") for s in a.set)}
    params = JunctionParams(**kw)  # type: ignore[arg-type]
    for r in a.roots:
        n_det, n_match, n_turn, n_tf, n_true = score_folder(Path(r), params, a.events)
        print(
            f"{Path(r).name:18s} P {n_match / max(n_det, 1):.3f} ({n_match}/{n_det})  "
            f"R turn {n_tf / max(n_turn, 1):.3f} ({n_tf}/{n_turn})  crossings {n_true}"
        )


if __name__ == "__main__":
    main()
