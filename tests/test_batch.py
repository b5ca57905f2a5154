"""Dask fan-out (pipelines.batch) on a real LocalCluster: results as completed, failures as values."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipelines.batch import BatchError, FixedTruck, run_archives, run_batch
from pipelines.truck import DAF_CF85
from tests.trip.synth import SynthConfig, generate


def test_run_batch_yields_every_task_and_failures_as_exceptions() -> None:
    tasks = [4.0, 9.0, -1.0, 16.0]
    out = dict(run_batch(tasks, math.sqrt, workers=2))
    assert set(out) == set(tasks)
    assert out[4.0] == 2.0 and out[9.0] == 3.0 and out[16.0] == 4.0
    assert isinstance(out[-1.0], ValueError)


def test_run_batch_on_an_existing_scheduler() -> None:
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        out = list(run_batch([1.0, 4.0], math.sqrt, scheduler=cluster.scheduler_address))
    assert sorted(r for _, r in out) == [1.0, 2.0]


def test_bad_arguments() -> None:
    with pytest.raises(BatchError, match="workers"):
        list(run_batch([1.0], math.sqrt, workers=0))
    with pytest.raises(BatchError, match="scheduler"):
        list(run_batch([1.0], math.sqrt, scheduler="localhost:8786"))
    assert list(run_batch([], math.sqrt)) == []


def test_run_archives_to_parquet(tmp_path: Path) -> None:
    from pipelines.archive import write_archive

    paths = []
    for i in range(2):
        st = generate(SynthConfig(duration_s=150, n_junctions=2), DAF_CF85, np.random.default_rng(i))
        p = tmp_path / f"trip{i}.mcap"
        write_archive(st.raw, p)
        paths.append(p)
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"not an archive")
    out = tmp_path / "summaries.parquet"
    recs = run_archives([*paths, bad], FixedTruck(DAF_CF85), out, workers=2)
    by_path = {Path(r["path"]).name: r for r in recs}
    assert "error" in by_path["broken.mcap"]
    for i in range(2):
        assert by_path[f"trip{i}.mcap"]["steps"]["resample"] == "ok"
    df = pd.read_parquet(out)
    assert len(df) == 3 and df["distance_m"].notna().sum() == 2
