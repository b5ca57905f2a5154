"""Scoring of ``pipeline run --archive`` outputs against ``simulate-fleet`` truth files (issue 16).

Reads only what a user has: the archive folder written by ``haulwise simulate-fleet --archive`` (``fleet.json``
and each trip's ``.truth.json``) and the Parquet written by ``haulwise pipeline run --archive … --out``.
Shared by ``bench/realroads/run.py`` and the acceptance tests (``tests/trip/test_realroads.py``).

Junctions: a detection matches a true crossing when its time lies within the crossing's window widened by
``SLACK_S`` (and by the time the truck needed for ``SLACK_M`` of road either side, so a stop at a give-way
line just before a ring does not push a correct detection out of its window); matching is one-to-one,
nearest in time first. Crossings during a logger outage are not counted (nothing was logged to find them).
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

SLACK_S = 5.0
SLACK_M = 20.0
MIN_TURN_DEG = 30.0  # no-map recall counts roundabouts and crossings that turn the truck at least this much


def haulwise(*args: str) -> str:
    """Run the ``haulwise`` CLI of this interpreter's environment; return stdout (raises on failure)."""
    exe = Path(sys.executable).with_name("haulwise")
    out = subprocess.run([str(exe), *args], check=True, capture_output=True, text=True)
    return out.stdout


def simulate(out: Path, seed: int, osm: str | None = None, dem: str | None = None) -> Path:
    """``haulwise simulate-fleet --archive OUT --seed S`` with default settings (plus ``--osm``/``--dem``)."""
    args = ["simulate-fleet", "--archive", str(out), "--seed", str(seed)]
    if osm:
        args += ["--osm", osm]
    if dem:
        args += ["--dem", dem]
    haulwise(*args)
    return out


def pipeline(archive: Path, out: Path, *, osm: str | None = None, dem: str | None = None, workers: int = 1) -> Path:
    """``haulwise pipeline run --archive A --out OUT --force`` (plus ``--osm``/``--dem``)."""
    args = ["pipeline", "run", "--archive", str(archive), "--out", str(out), "--force", "--workers", str(workers)]
    if osm:
        args += ["--osm", osm]
    if dem:
        args += ["--dem", dem]
    haulwise(*args)
    return out


def _truth_for(path: str) -> dict[str, Any]:
    return json.loads(Path(path.replace(".mcap", ".truth.json")).read_text())


def _window(c: dict[str, Any], truth_t: np.ndarray, truth_s: np.ndarray) -> tuple[float, float]:
    lo, hi = c["t_enter_s"] - SLACK_S, c["t_exit_s"] + SLACK_S
    if truth_t.size:
        s0 = np.interp(c["t_enter_s"], truth_t, truth_s) - SLACK_M
        s1 = np.interp(c["t_exit_s"], truth_t, truth_s) + SLACK_M
        lo = min(lo, float(np.interp(s0, truth_s, truth_t)))
        hi = max(hi, float(truth_t[min(np.searchsorted(truth_s, s1), truth_t.size - 1)]))
    return lo, hi


@dataclass(frozen=True)
class JunctionScore:
    """Counts over a set of trips: true crossings (all / turning ≥ 30°) found, detections matching any crossing."""

    n_true: int
    n_found: int
    n_turning: int
    n_turning_found: int
    n_det: int
    n_det_matched: int

    @property
    def recall(self) -> float:
        return self.n_found / max(self.n_true, 1)

    @property
    def recall_turning(self) -> float:
        return self.n_turning_found / max(self.n_turning, 1)

    @property
    def precision(self) -> float:
        return self.n_det_matched / max(self.n_det, 1)

    def __add__(self, o: JunctionScore) -> JunctionScore:
        return JunctionScore(*(a + b for a, b in zip(self.astuple(), o.astuple(), strict=True)))

    def astuple(self) -> tuple[int, ...]:
        return (self.n_true, self.n_found, self.n_turning, self.n_turning_found, self.n_det, self.n_det_matched)


def score_trip_junctions(truth: dict[str, Any], det_t: np.ndarray, truth_samples: pd.DataFrame | None) -> JunctionScore:
    gaps = truth.get("gaps", [])
    cr = [
        c
        for c in truth["crossings"]
        if not any(g["t_start_s"] <= c["t_exit_s"] + SLACK_S and g["t_end_s"] >= c["t_enter_s"] - SLACK_S for g in gaps)
    ]
    tt = truth_samples["t_s"].to_numpy() if truth_samples is not None else np.zeros(0)
    ss = truth_samples["distance_m"].to_numpy() if truth_samples is not None else np.zeros(0)
    win = np.array([_window(c, tt, ss) for c in cr]).reshape(-1, 2)
    turning = np.array(
        [c["kind"] == "roundabout" or abs(c.get("turn_deg", 0.0)) >= MIN_TURN_DEG for c in cr], dtype=bool
    )
    mid = win.mean(axis=1) if len(cr) else np.zeros(0)
    # greedy one-to-one matching, nearest pairs first
    pairs = [
        (abs(det_t[i] - mid[j]), i, j)
        for i in range(det_t.size)
        for j in np.flatnonzero((det_t[i] >= win[:, 0]) & (det_t[i] <= win[:, 1]))
    ]
    used_d: set[int] = set()
    used_c: set[int] = set()
    for _, i, j in sorted(pairs):
        if i in used_d or j in used_c:
            continue
        used_d.add(i)
        used_c.add(int(j))
    found = np.zeros(len(cr), dtype=bool)
    found[list(used_c)] = True
    # detections in a window of any crossing (also gap ones) are not false: they found a real junction
    return JunctionScore(
        len(cr), int(found.sum()), int(turning.sum()), int((found & turning).sum()), int(det_t.size), len(used_d)
    )


def score_junctions(out_parquet: Path) -> JunctionScore:
    df = pd.read_parquet(out_parquet)
    total = JunctionScore(0, 0, 0, 0, 0, 0)
    for _, row in df.iterrows():  # one row per trip
        if row.get("error"):
            continue
        truth = _truth_for(row["path"])
        samples = pd.read_parquet(row["path"].replace(".mcap", ".truth.parquet"), columns=["t_s", "distance_m"])
        det = np.array([e["t_s"] for e in json.loads(row["junctions"])], dtype=np.float64)
        total = total + score_trip_junctions(truth, det, samples)
    return total


@dataclass(frozen=True)
class MassScore:
    """Per-trip mass errors [%] of the improved estimate and eq 2.2, and whether the 95 % interval covers the truth."""

    err_improved_pct: np.ndarray
    err_eq22_pct: np.ndarray
    covered: np.ndarray

    @property
    def median_improved(self) -> float:
        return float(np.nanmedian(np.abs(self.err_improved_pct)))

    @property
    def median_eq22(self) -> float:
        return float(np.nanmedian(np.abs(self.err_eq22_pct)))

    @property
    def coverage(self) -> float:
        return float(np.mean(self.covered)) if self.covered.size else float("nan")


def score_mass(out_parquet: Path) -> MassScore:
    df = pd.read_parquet(out_parquet)
    imp, e22, cov = [], [], []
    for _, row in df.iterrows():
        if row.get("error"):
            continue
        m = float(_truth_for(row["path"])["weighbridge_mass_kg"])
        im = row.get("improved_mass_kg")
        imp.append(100 * (im - m) / m if im is not None and np.isfinite(im) else np.nan)
        eq = row.get("eq22_mass_kg")
        e22.append(100 * (eq - m) / m if eq is not None and np.isfinite(eq) else np.nan)
        ci = json.loads(row["mass_ci_kg"]) if isinstance(row.get("mass_ci_kg"), str) else None
        cov.append(bool(ci and ci[0] <= m <= ci[1]))
    return MassScore(np.asarray(imp), np.asarray(e22), np.asarray(cov))
