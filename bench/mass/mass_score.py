"""Scoring of the mass estimates of ``haulwise pipeline run --archive`` against ``simulate-fleet`` truth (issue 16).

Reads only what a user has: the archive folder written by ``haulwise simulate-fleet --archive`` (each trip's
``.truth.json`` and ``.truth.parquet``) and what ``haulwise pipeline run --archive … --out X --frames F`` wrote
(the per-trip summaries and the 20 Hz result frames). Shared by ``bench/mass/run.py`` and the acceptance
tests (``tests/trip/test_mass_acceptance.py``).

Per trip:

* departure mass: the improved estimate (``improved_mass_kg``: force-balance posterior with the FMS
  gross-weight prior, no weighbridge) and the force-balance likelihood alone (``fb_mass_kg``) vs the true
  departure mass (the weighbridge of the truth file), with their 95 % intervals; eq 2.2 (``eq22_mass_kg``,
  only where full-power samples exist) the same way;
* after each payload drop: the mass of the trip's next ``mass_segments`` entry vs the true mass after the drop;
* force after the drop: the mean ``traction_force_n`` of the frame over driving samples after the drop vs
  the true force balance (true mass × acceleration + the truth's grade, aero and rolling forces) — and,
  for comparison, the frame's force at the departure mass (what the frame carried before the
  segment-wise mass: inertia, grade and rolling parts scaled back to it).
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


def haulwise(*args: str, env: dict[str, str] | None = None) -> str:
    """Run the ``haulwise`` CLI of this interpreter's environment; return stdout (raises on failure)."""
    exe = Path(sys.executable).with_name("haulwise")
    out = subprocess.run([str(exe), *args], check=True, capture_output=True, text=True, env=env)
    return out.stdout


def simulate(out: Path, seed: int, osm: str | None = None, dem: str | None = None) -> Path:
    """``haulwise simulate-fleet --archive OUT --seed S`` with default settings (generated roads: writes
    ``OUT/dem.tif``), or over the real roads of an OSM extract (``--osm``, with its ``--dem`` if given)."""
    args = ["simulate-fleet", "--archive", str(out), "--seed", str(seed)]
    args += ["--osm", osm] if osm else []
    args += ["--dem", dem] if dem else []
    haulwise(*args)
    return out


def pipeline(archive: Path, out: Path, frames: Path, *, dem: str | None, workers: int = 1) -> Path:
    """``haulwise pipeline run --archive A --out OUT --frames F --force [--dem DEM]``."""
    args = ["pipeline", "run", "--archive", str(archive), "--out", str(out), "--frames", str(frames), "--force"]
    args += ["--workers", str(workers)]
    if dem:
        args += ["--dem", dem]
    haulwise(*args)
    return out


def _truth(path: str) -> dict[str, Any]:
    return json.loads(Path(path.replace(".mcap", ".truth.json")).read_text())


def _loads(x: Any) -> Any:
    return json.loads(x) if isinstance(x, str) else None


def _err_pct(est: Any, true: float) -> float:
    return 100.0 * (float(est) - true) / true if est is not None and np.isfinite(est) else float("nan")


def _covers(ci: Any, true: float) -> bool:
    return bool(ci is not None and ci[0] <= true <= ci[1])


@dataclass(frozen=True)
class MassScore:
    """Per-trip figures of one ``pipeline run`` output (arrays over trips; NaN where not available).

    err_*_pct : departure-mass error [%] of the improved estimate, the likelihood alone and eq 2.2
    cover_* : the 95 % interval covers the true departure mass (``cover_fb``: NaN where the likelihood alone
        could not be formed — too few force-balance samples before the drop)
    post_err_pct, post_cover : the mass after the (first) payload drop and its interval
    force_err_pct, force_err_departure_pct : mean traction force after the drop, frame (segment mass) vs truth,
        and at the departure mass
    """

    err_improved_pct: np.ndarray
    err_fb_pct: np.ndarray
    err_eq22_pct: np.ndarray
    cover_improved: np.ndarray
    cover_fb: np.ndarray
    post_err_pct: np.ndarray
    post_cover: np.ndarray
    force_err_pct: np.ndarray
    force_err_departure_pct: np.ndarray

    @staticmethod
    def _med(x: np.ndarray) -> float:
        x = x[np.isfinite(x)]
        return float(np.median(np.abs(x))) if x.size else float("nan")

    @property
    def median_improved(self) -> float:
        return self._med(self.err_improved_pct)

    @property
    def median_eq22(self) -> float:
        return self._med(self.err_eq22_pct)

    @property
    def median_improved_where_eq22(self) -> float:
        """Median |error| of the improved estimate over the trips where eq 2.2 has an estimate."""
        return self._med(np.where(np.isfinite(self.err_eq22_pct), self.err_improved_pct, np.nan))

    @property
    def n_eq22(self) -> int:
        return int(np.isfinite(self.err_eq22_pct).sum())

    @property
    def coverage(self) -> float:
        return float(np.mean(self.cover_improved)) if self.cover_improved.size else float("nan")

    @property
    def coverage_fb(self) -> float:
        """Coverage of the likelihood-alone interval over the trips where it could be formed."""
        ok = np.isfinite(self.cover_fb)
        return float(np.mean(self.cover_fb[ok])) if ok.any() else float("nan")

    @property
    def post_coverage(self) -> float:
        ok = np.isfinite(self.post_err_pct)
        return float(np.mean(self.post_cover[ok])) if ok.any() else float("nan")


def _force_errors(frame_path: str, archive_path: str, drop_end_s: float, m_dep: float) -> tuple[float, float]:
    f = pd.read_parquet(
        frame_path, columns=["t_s", "valid", "speed_mps", "traction_force_n", "f_aero_n", "mass_kg", "gear", "brake"]
    )
    cols = ["t_s", "mass_kg", "accel_mps2", "f_grade_n", "f_aero_n", "f_roll_n"]
    tr = pd.read_parquet(archive_path.replace(".mcap", ".truth.parquet"), columns=cols)
    t = f["t_s"].to_numpy()
    F = f["traction_force_n"].to_numpy()
    # the force balance of §2.2.6 with the true mass, gradient, wind and acceleration (what the frame estimates;
    # the truth's engine force differs from it by the brake and retarder forces)
    fb_true = tr["mass_kg"] * tr["accel_mps2"] + tr["f_grade_n"] + tr["f_aero_n"] + tr["f_roll_n"]
    F_true = np.interp(t, tr["t_s"].to_numpy(), fb_true.to_numpy())
    drive = (
        (t > drop_end_s)
        & f["valid"].to_numpy(dtype=bool)
        & (f["speed_mps"].to_numpy() > 3.0)
        & (f["gear"].to_numpy() > 0)
        & ~f["brake"].to_numpy(dtype=bool)
        & np.isfinite(F)
    )
    if drive.sum() < 200:
        return float("nan"), float("nan")
    m = f["mass_kg"].to_numpy()
    aero = f["f_aero_n"].to_numpy()
    F_dep = aero + (F - aero) * m_dep / m  # inertia, grade and rolling parts are ∝ the mass
    mt = float(F_true[drive].mean())
    return 100 * (float(F[drive].mean()) - mt) / mt, 100 * (float(F_dep[drive].mean()) - mt) / mt


def score_mass(out_parquet: Path, *, forces: bool = True) -> MassScore:
    """Score one ``pipeline run --out`` file (and the frames it names) against the truth files."""
    df = pd.read_parquet(out_parquet)
    rows: list[list[float]] = []
    for _, row in df.iterrows():
        if row.get("error"):
            continue
        tr = _truth(row["path"])
        m = float(tr["weighbridge_mass_kg"])
        ci = _loads(row.get("mass_ci_kg"))
        fb_ci = _loads(row.get("fb_mass_ci_kg"))
        post_err, post_cov, f_err, f_dep = float("nan"), float("nan"), float("nan"), float("nan")
        drops = tr.get("payload_drops") or []
        segs = _loads(row.get("mass_segments")) or []
        if drops:
            d0 = drops[0]
            after = [s for s in segs if s["t_start_s"] >= d0["t_start_s"] - 1.0]
            if after:
                s = after[0]
                post_err = _err_pct(s["mass_kg"], float(d0["mass_after_kg"]))
                post_cov = float(_covers(s["ci_kg"], float(d0["mass_after_kg"])))
            if forces and isinstance(row.get("frame_path"), str):
                f_err, f_dep = _force_errors(row["frame_path"], row["path"], float(d0["t_end_s"]), m)
        rows.append(
            [
                _err_pct(row.get("improved_mass_kg"), m),
                _err_pct(row.get("fb_mass_kg"), m),
                _err_pct(row.get("eq22_mass_kg"), m),
                float(_covers(ci, m)),
                float(_covers(fb_ci, m)) if fb_ci is not None else float("nan"),
                post_err,
                post_cov,
                f_err,
                f_dep,
            ]
        )
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 9)
    return MassScore(a[:, 0], a[:, 1], a[:, 2], a[:, 3].astype(bool), a[:, 4], a[:, 5], a[:, 6], a[:, 7], a[:, 8])


@dataclass(frozen=True)
class SeedOdds:
    """How often the improved estimate beats eq 2.2 per seed, observed and expected from the per-trip errors.

    A seed's verdict compares two medians over its eq-2.2 trips (those with full-power samples, 2–3 on a
    default fleet). ``expected_win`` resamples seeds of the observed sizes from the pooled *pairs* of per-trip
    errors (improved, eq 2.2 on the same trip), so it is the chance a seed is won when both estimators have
    the accuracy they showed over all trips; with a 1 %-typical improved estimate and an eq 2.2 that is at
    times 0.3 % off by luck it stays below 1, however well the improved estimate does pooled.
    """

    n_seeds: int
    n_won: int
    expected_win: float
    pooled_improved_pct: float
    pooled_eq22_pct: float
    n_pairs: int


def seed_odds(scores: list[MassScore], draws: int = 20000, seed: int = 0) -> SeedOdds:
    """Observed and resampled per-seed win rate of the improved estimate over eq 2.2 (see :class:`SeedOdds`)."""
    pairs, sizes, won = [], [], 0
    for s in scores:
        ok = np.isfinite(s.err_eq22_pct) & np.isfinite(s.err_improved_pct)
        if not ok.any():
            continue
        imp, e22 = np.abs(s.err_improved_pct[ok]), np.abs(s.err_eq22_pct[ok])
        pairs.append(np.column_stack((imp, e22)))
        sizes.append(int(ok.sum()))
        won += int(np.median(imp) < np.median(e22))
    if not pairs:
        return SeedOdds(0, 0, float("nan"), float("nan"), float("nan"), 0)
    p = np.concatenate(pairs)
    rng = np.random.default_rng(seed)
    n = rng.choice(np.asarray(sizes), draws)
    wins = 0
    for k in np.unique(n):
        m = int((n == k).sum())
        idx = rng.integers(0, len(p), (m, int(k)))
        wins += int((np.median(p[idx, 0], axis=1) < np.median(p[idx, 1], axis=1)).sum())
    return SeedOdds(len(sizes), won, wins / draws, float(np.median(p[:, 0])), float(np.median(p[:, 1])), len(p))
