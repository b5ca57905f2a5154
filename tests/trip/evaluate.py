"""Scoring of trip-pipeline results against generator truth (shared by the acceptance tests and the bench)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from pipelines.flows import TripResult


def truth_on_grid(truth: pd.DataFrame, t_s: np.ndarray, col: str, kind: str = "linear") -> np.ndarray:
    tt = truth["t_s"].to_numpy()
    y = truth[col].to_numpy()
    if kind == "linear":
        return np.interp(t_s, tt, y.astype(float), left=np.nan, right=np.nan)
    idx = np.clip(np.searchsorted(tt, t_s + 1e-6, side="right") - 1, 0, len(tt) - 1)
    return y[idx]


def gear_accuracy(res: TripResult, truth: pd.DataFrame) -> float:
    """Share of moving samples (true gear engaged, v > 1 m/s) whose identified gear is the true one."""
    f = res.frame
    g_true = truth_on_grid(truth, f["t_s"].to_numpy(), "gear", "previous").astype(int)
    v_true = truth_on_grid(truth, f["t_s"].to_numpy(), "speed_mps")
    sel = (g_true > 0) & (v_true > 1.0)
    # exclude the 0.1 s around a shift where the raw samples straddle two gears
    shift = np.convolve(np.diff(g_true, prepend=g_true[0]) != 0, np.ones(5), mode="same") > 0
    sel &= ~shift
    return float(np.mean(f["gear"].to_numpy()[sel] == g_true[sel]))


def junction_scores(res: TripResult, junctions: pd.DataFrame, slack_s: float = 5.0) -> tuple[float, float]:
    """Recall and precision: a detection matches a true junction if its time lies in [entry − slack, exit + slack]."""
    det = res.junctions["t_s"].to_numpy()
    if len(junctions) == 0:
        return 1.0, (1.0 if det.size == 0 else 0.0)
    a = junctions["t_start_s"].to_numpy() - slack_s
    b = junctions["t_end_s"].to_numpy() + slack_s
    hit = (det[:, None] >= a[None, :]) & (det[:, None] <= b[None, :])
    recall = float(np.mean(hit.any(axis=0)))
    precision = float(np.mean(hit.any(axis=1))) if det.size else 0.0
    return recall, precision


def grade_rms(grade_rad: np.ndarray, res: TripResult, truth: pd.DataFrame, min_speed_mps: float = 2.0) -> float:
    f = res.frame
    g_true = truth_on_grid(truth, f["t_s"].to_numpy(), "grade_rad")
    sel = np.isfinite(g_true) & np.isfinite(grade_rad) & (f["speed_mps"].to_numpy() > min_speed_mps)
    return float(np.sqrt(np.mean((grade_rad[sel] - g_true[sel]) ** 2)))


def truth_shares(truth: pd.DataFrame) -> tuple[dict[str, float], dict[str, float]]:
    a = truth["state_a"].value_counts(normalize=True).to_dict()
    b = truth.loc[truth["state_b"] != "", "state_b"].value_counts(normalize=True).to_dict()
    return a, b
