"""Issue 16 item 3: the mass estimate through the user's path, per seed, with and without the written DEM.

For each seed: ``haulwise simulate-fleet --archive DIR --seed S`` (default settings: 2 trucks × 1 day, generated
roads on one terrain, ``DIR/dem.tif`` written), then ``haulwise pipeline run --archive DIR --out … --frames …``
once with ``--dem DIR/dem.tif`` and once without, scored only against the ``.truth.json`` / ``.truth.parquet``
files (:mod:`mass_score`). Prints per seed and DEM setting: median |error| of the departure mass of the improved
estimator (force-balance posterior with the FMS gross-weight prior; no weighbridge) and of the force-balance
likelihood alone vs eq 2.2 (on the trips where eq 2.2 has full-power samples), 95 % interval coverage, the mass
after the payload drop, and the mean traction-force error after the drop (segment-wise mass vs the departure
mass the frame carried before).

Calibration: ``MassModel.se_inflation*`` was set on seeds 1–20; the acceptance test (``tests/trip/
test_mass_acceptance.py``) checks seeds 41–43, and the default seeds here (44–46) were not used for either.
Usage: ``python bench/mass/run.py [--seeds 44,45,46] [--workers 1] [--keep DIR]``; on real roads
``--osm pipelines/data/osm/monaco.osm.pbf --dem pipelines/data/dem/monaco_srtm3.tif`` (routes of the extract, the
region's DEM; without ``--dem`` only the run without a DEM).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from mass_score import MassScore, pipeline, score_mass, seed_odds, simulate


def _fmt(s: MassScore) -> str:
    return (
        f"improved {s.median_improved:5.2f} % (eq-2.2 trips {s.median_improved_where_eq22:5.2f} %)  "
        f"likelihood alone {MassScore._med(s.err_fb_pct):5.2f} %  eq 2.2 {s.median_eq22:5.2f} % (n={s.n_eq22})  "
        f"cover {100 * s.coverage:3.0f} % (alone {100 * s.coverage_fb:3.0f} %)  "
        f"post-drop {MassScore._med(s.post_err_pct):5.2f} % cover {100 * s.post_coverage:3.0f} %  "
        f"force after drop {MassScore._med(s.force_err_pct):5.2f} % (departure mass "
        f"{MassScore._med(s.force_err_departure_pct):6.1f} %)"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="44,45,46")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--keep", help="keep the archives in this folder")
    ap.add_argument("--osm", help="real roads: an OSM extract for simulate-fleet --osm (default: generated roads)")
    ap.add_argument("--dem", help="with --osm: the region's DEM (simulate-fleet --dem and pipeline run --dem)")
    a = ap.parse_args()
    base = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="mass-"))
    pooled: dict[bool, list[MassScore]] = {True: [], False: []}
    for seed in (int(s) for s in a.seeds.split(",")):
        root = base / (f"{Path(a.osm).name.split('.')[0]}-{seed}" if a.osm else f"seed{seed}")
        t0 = time.time()
        if not (root / "fleet.json").exists():
            simulate(root, seed, a.osm, a.dem)
        dem = a.dem if a.osm else str(root / "dem.tif")
        for with_dem in (True, False) if dem else (False,):
            tag = "dem" if with_dem else "nodem"
            out = pipeline(
                root,
                base / f"{root.name}-{tag}.parquet",
                base / f"frames-{root.name}-{tag}",
                dem=dem if with_dem else None,
                workers=a.workers,
            )
            s = score_mass(out)
            pooled[with_dem].append(s)
            print(f"seed {seed:3d} DEM {'yes' if with_dem else 'no ':3s} trips {s.err_improved_pct.size:2d}  {_fmt(s)}")
        print(f"          ({time.time() - t0:.0f} s)")
    for with_dem, scores in pooled.items():
        if not scores:
            continue
        cat = MassScore(*(np.concatenate([getattr(s, f) for s in scores]) for f in MassScore.__dataclass_fields__))
        print(f"all seeds DEM {'yes' if with_dem else 'no ':3s} trips {cat.err_improved_pct.size:2d}  {_fmt(cat)}")
        o = seed_odds(scores)
        print(
            f"              per seed: improved beats eq 2.2 on {o.n_won} of {o.n_seeds} seeds; expected from the "
            f"{o.n_pairs} per-trip pairs (median |error| {o.pooled_improved_pct:.2f} vs {o.pooled_eq22_pct:.2f} %): "
            f"{100 * o.expected_win:.0f} % of seeds"
        )
    print(f"\narchives in {base}")


if __name__ == "__main__":
    main()
