"""Issue 16 acceptance through the user's path: ``haulwise simulate-fleet`` on default settings over real OSM
roads, ``haulwise pipeline run --archive`` (with ``--osm``/``--dem`` or ``HAULWISE_DEM_PATH``), scored against
the truth files only (``bench/realroads/score.py``; the bench runs the same over more seeds and regions).

The map matcher's parameters were set on one Monaco trip; the region checked here (Harrisburg, a suburban
grid without roundabouts) was not used for tuning.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd
import pytest

from pipelines import DATA_DIR

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench" / "realroads"))
from score import haulwise, pipeline, score_junctions, simulate

pytestmark = pytest.mark.slow

HARRISBURG = str(DATA_DIR / "osm" / "harrisburg.osm.pbf")


def test_map_junctions_on_an_untuned_region_through_the_cli(tmp_path: Path) -> None:
    """With the map: precision and recall ≥ 95 % of all junction crossings (turns, straight-over, every kind)."""
    root = simulate(tmp_path / "fleet", seed=7, osm=HARRISBURG)
    out = pipeline(root, tmp_path / "results.parquet", osm=HARRISBURG, dem=str(root / "dem.tif"), workers=2)
    s = score_junctions(out)
    print(f"Harrisburg seed 7 with map: precision {s.precision:.3f} recall {s.recall:.3f} over {s.n_true} crossings")
    assert s.n_true > 200
    assert s.precision >= 0.95 and s.recall >= 0.95
    df = pd.read_parquet(out)
    assert (df["junction_method"] == "map").all() and (df["junction_map"] == "harrisburg.osm.pbf").all()
    ev = pd.DataFrame([e for j in df["junctions"] for e in json.loads(j)])
    assert {"turn", "passed_straight"} <= set(ev["kind"])
    assert ev["junction_id"].str.startswith("node-").all() and (ev["node_distance_m"] < 30).mean() > 0.95
    assert (ev["entry_arm"] != "").mean() > 0.95 and (ev["exit_arm"] != "").mean() > 0.95


def test_generated_fleet_writes_its_dem_and_pipeline_run_uses_it(tmp_path: Path, monkeypatch) -> None:
    """``simulate-fleet --archive`` on generated roads writes the roads' elevation raster; ``pipeline run
    --archive`` uses it from ``--dem`` or ``HAULWISE_DEM_PATH``, and says so when there is none."""
    root = tmp_path / "gen"
    txt = haulwise("simulate-fleet", "--archive", str(root), "--seed", "4", "--trucks", "1")
    assert "dem.tif" in txt and (root / "dem.tif").is_file()
    assert json.loads((root / "fleet.json").read_text())["dem"] == "dem.tif"
    with_flag = pd.read_parquet(pipeline(root, tmp_path / "a.parquet", dem=str(root / "dem.tif")))
    assert (with_flag["eq21_source"] == "dem").all()
    assert with_flag["elevation_source"].str.endswith("dem.tif").all()
    monkeypatch.setenv("HAULWISE_DEM_PATH", str(root / "dem.tif"))
    with_env = pd.read_parquet(pipeline(root, tmp_path / "b.parquet"))
    assert (with_env["eq21_source"] == "dem").all()
    monkeypatch.delenv("HAULWISE_DEM_PATH")
    without = pd.read_parquet(pipeline(root, tmp_path / "c.parquet"))
    assert (without["eq21_source"] == "gps_altitude_fallback").all()
    miss = [json.loads(m) for m in without["missing"]]
    assert all(m["elevation"]["reason"] == "no_elevation_source" for m in miss)
    assert all(m["junctions"]["reason"] == "no_map" for m in miss)
