"""Issue 16 evaluation on real OSM roads through the user's path: the CLI and the truth files only.

For each region (Monaco: dense town, with its SRTM DEM; Liechtenstein: mountain; Harrisburg: suburban grid)
and seed: ``haulwise simulate-fleet --archive DIR --seed S --osm REGION [--dem DEM]`` on default settings,
then ``haulwise pipeline run --archive DIR --out … --dem <the DEM> [--osm REGION]`` with and without the map,
scored against the ``.truth.json`` files (:mod:`score`). Prints junction precision/recall per region with and
without the map, mass error of the improved estimator vs eq 2.2 and its 95 % interval coverage per seed.

The junction matcher's parameters were set on one Monaco trip (seed 5); Liechtenstein and Harrisburg were not
looked at before these figures were taken. The no-map bend rules were tuned on Monaco and Liechtenstein seed 1
only (``tune.py``); seeds 2, 3 and Harrisburg are their check set. Usage:
``python bench/realroads/run.py [--seeds 1,2] [--regions …] [--keep DIR] [--no-map-only]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from score import pipeline, score_junctions, score_mass, simulate

DATA = Path(__file__).resolve().parents[2] / "pipelines" / "data"
REGIONS = {
    "monaco": (DATA / "osm/monaco.osm.pbf", DATA / "dem/monaco_srtm3.tif"),
    "liechtenstein": (DATA / "osm/liechtenstein.osm.pbf", None),
    "harrisburg": (DATA / "osm/harrisburg.osm.pbf", None),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--regions", default=",".join(REGIONS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", help="keep the archives in this folder (archives already there are reused)")
    ap.add_argument("--no-map-only", action="store_true", help="junctions without the map only (no map, no mass runs)")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    base = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="realroads-"))
    print(f"{'region':14s} {'seed':>4s} {'map':>5s} {'P':>6s} {'R all':>6s} {'R turn':>6s}  crossings  detections")
    mass_rows = []
    for region in a.regions.split(","):
        osm, dem = REGIONS[region]
        for seed in seeds:
            root = base / f"{region}-{seed}"
            t0 = time.time()
            if not (root / "fleet.json").exists():
                simulate(root, seed, str(osm), str(dem) if dem else None)
            t_sim = time.time() - t0
            dem_used = str(dem) if dem else str(root / "dem.tif")  # what simulate-fleet wrote for the roads
            for use_map in (False,) if a.no_map_only else (True, False):
                t1 = time.time()
                out = pipeline(
                    root,
                    root / f"results-{'map' if use_map else 'nomap'}.parquet",
                    osm=str(osm) if use_map else None,
                    dem=dem_used,
                    workers=a.workers,
                )
                s = score_junctions(out)
                print(
                    f"{region:14s} {seed:4d} {'yes' if use_map else 'no':>5s} {s.precision:6.3f} {s.recall:6.3f} "
                    f"{s.recall_turning:6.3f}  {s.n_true:9d}  {s.n_det:10d}   (sim {t_sim:.0f} s, pipeline "
                    f"{time.time() - t1:.0f} s)"
                )
            for with_dem in () if a.no_map_only else (True, False):
                out = pipeline(
                    root, root / f"mass-{with_dem}.parquet", dem=dem_used if with_dem else None, workers=a.workers
                )
                m = score_mass(out)
                mass_rows.append((region, seed, with_dem, m))
    if not a.no_map_only:
        print("\nmass: median |error| of the improved estimate vs eq 2.2 (per trip, %), 95 % interval coverage")
    for region, seed, with_dem, m in mass_rows:
        print(
            f"{region:14s} seed {seed:2d} DEM {'yes' if with_dem else 'no ':3s} improved {m.median_improved:5.1f} % "
            f"(n={int((m.err_improved_pct == m.err_improved_pct).sum())})  eq 2.2 {m.median_eq22:5.1f} % "
            f"(n={int((m.err_eq22_pct == m.err_eq22_pct).sum())})  coverage {100 * m.coverage:3.0f} %"
        )
    print(f"\narchives in {base}")


if __name__ == "__main__":
    main()
