"""``haulwise pipeline run`` over archives and the database: Dask fan-out, resumable, Parquet output."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from pipelines.emulator.fleet import FleetConfig, write_fleet
from service.cli import main

CFG = FleetConfig(
    trucks=2, days=1, seed=11, trips_per_day=(1, 1), motorway_km=1, rural_km=1, urban_features=1, routes=1
)


@pytest.fixture(scope="module")
def archive_dir(tmp_path_factory):
    return write_fleet(CFG, tmp_path_factory.mktemp("fleet"), "mcap")


def test_pipeline_run_over_archives_is_resumable(archive_dir, tmp_path, capsys):
    out = tmp_path / "summaries.parquet"
    assert main(["pipeline", "run", "--archive", str(archive_dir), "--out", str(out), "--workers", "1", "--json"]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    n_trips = len(json.loads((archive_dir / "fleet.json").read_text())["trips"])
    assert first["processed"] == n_trips and first["failed"] == 0
    df = pd.read_parquet(out)
    assert len(df) == n_trips and df["distance_m"].gt(0).all()
    # truth: each archive's summary distance within the odometer's tyre error of the emulator's truth
    for _, row in df.iterrows():
        with open(str(row["path"]).replace(".mcap", ".truth.json")) as fh:
            truth = json.load(fh)
        assert row["distance_m"] == pytest.approx(truth["distance_m"], rel=0.035)
    assert main(["pipeline", "run", "--archive", str(archive_dir), "--out", str(out), "--workers", "1", "--json"]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["processed"] == 0  # resumed: nothing left to do
    assert len(pd.read_parquet(out)) == n_trips
    assert (
        main(
            ["pipeline", "run", "--archive", str(archive_dir), "--out", str(out), "--workers", "1", "--force", "--json"]
        )
        == 0
    )
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["processed"] == n_trips


def test_pipeline_run_bad_arguments(archive_dir, tmp_path, capsys):
    assert main(["pipeline", "run", "--archive", str(tmp_path / "nope")]) == 2
    assert "is not a folder" in capsys.readouterr().err
    assert main(["pipeline", "run", "--archive", str(archive_dir), "--scheduler", "localhost:1"]) == 2
    assert "tcp://HOST:PORT" in capsys.readouterr().err


def test_pipeline_run_writes_the_frames(archive_dir, tmp_path, capsys):
    """``--frames DIR``: each trip's 20 Hz result frame next to the summaries, named in ``frame_path``."""
    from pipelines.flows import FRAME_COLUMNS

    out, frames = tmp_path / "s.parquet", tmp_path / "frames"
    args = ["pipeline", "run", "--archive", str(archive_dir), "--out", str(out), "--frames", str(frames)]
    assert main([*args, "--workers", "1", "--json"]) == 0
    capsys.readouterr()
    df = pd.read_parquet(out)
    for _, row in df.iterrows():
        f = pd.read_parquet(row["frame_path"])
        assert tuple(f.columns) == FRAME_COLUMNS and len(f) == row["n_samples"]
        assert row["frame_path"].startswith(str(frames)) and not list(frames.rglob("*.tmp"))
    assert main(["pipeline", "run", "--database", "--frames", str(frames)]) == 2
    assert "--frames needs --archive" in capsys.readouterr().err
