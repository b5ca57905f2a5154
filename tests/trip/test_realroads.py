"""Issue 16 acceptance through the user's path: ``haulwise simulate-fleet`` on default settings over real OSM
roads, ``haulwise pipeline run --archive`` (with ``--osm``/``--dem`` or ``HAULWISE_DEM_PATH``), scored against
the truth files only (``bench/realroads/score.py``; the bench runs the same over more seeds and regions).

The map matcher's parameters were set on one Monaco trip, the no-map bend rules on Monaco and Liechtenstein
seed 1 (``bench/realroads/tune.py``); the region checked here (Harrisburg, a suburban grid without roundabouts)
was used for neither.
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

pytestmark = [pytest.mark.slow, pytest.mark.isolated]  # a child beside the in-process tests (tests/isolation.py)

HARRISBURG = str(DATA_DIR / "osm" / "harrisburg.osm.pbf")


@pytest.fixture(scope="module")
def harrisburg(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """One default fleet over Harrisburg (seed 7) run through ``pipeline run --archive`` with and without the map."""
    tmp = tmp_path_factory.mktemp("harrisburg")
    root = simulate(tmp / "fleet", seed=7, osm=HARRISBURG)
    with_map = pipeline(root, tmp / "results.parquet", osm=HARRISBURG, dem=str(root / "dem.tif"), workers=2)
    no_map = pipeline(root, tmp / "results-nomap.parquet", dem=str(root / "dem.tif"), workers=2)
    return root, with_map, no_map


def test_map_junctions_on_an_untuned_region_through_the_cli(harrisburg: tuple[Path, Path, Path]) -> None:
    """With the map: precision and recall ≥ 95 % of all junction crossings (turns, straight-over, every kind)."""
    _, out, _ = harrisburg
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


def test_no_map_junctions_through_the_cli_say_no_map_was_used(harrisburg: tuple[Path, Path, Path]) -> None:
    """Without the map: the lateral-dynamics detectors (§2.3.2) with the issue-16 bend rules, and the results say
    so; their figures on this untuned region are printed (the targets are the next test)."""
    _, _, out = harrisburg
    df = pd.read_parquet(out)
    assert (df["junction_method"] == "lateral_dynamics").all() and df["junction_map"].isna().all()
    assert all(json.loads(m)["junctions"]["reason"] == "no_map" for m in df["missing"])
    ev = pd.DataFrame([e for j in df["junctions"] for e in json.loads(j)])
    assert set(ev["kind"]) <= {"turn", "roundabout"} and (ev["junction_id"] == "").all()
    assert (ev["turn_deg"] >= 25.0).all() and ev["detector"].isin(["accel", "gps", "both"]).all()
    s = score_junctions(out)
    print(
        f"Harrisburg seed 7 without map: precision {s.precision:.3f}, recall of turning crossings "
        f"{s.recall_turning:.3f} over {s.n_turning} ({s.n_det} detections)"
    )
    assert s.n_turning > 100 and s.n_det > 0.5 * s.n_turning


@pytest.mark.xfail(
    strict=True,
    reason="issue 16 no-map targets not met (README 'Figures'): a junction corner and a road corner of the same "
    "shape look alike to lateral dynamics; junction nodes strung along one curve give one manoeuvre",
)
def test_no_map_junctions_meet_the_issue_targets(harrisburg: tuple[Path, Path, Path]) -> None:
    """Issue 16 without a map: precision ≥ 90 % and recall ≥ 95 % of crossings turning ≥ 30° (strict xfail: it
    fails loudly once the detector meets them, so the marker goes)."""
    s = score_junctions(harrisburg[2])
    assert s.precision >= 0.90 and s.recall_turning >= 0.95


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
