"""A driver score 0–100 with sub-scores, from a driver's measured report figures (ours, not the thesis's).

Every sub-score maps one measured figure linearly onto 0–100 between a *best* and a *worst* value and is
clipped there (``score = 100 · (worst − x) / (worst − best)``, clipped to [0, 100]); a sub-score whose figure
was not measured (its signal was not logged) is left out and named in ``left_out``. The score is the
weighted mean of the sub-scores present (weights renormalised over them).

======================  ===========================================================  =========  =========  ======
sub-score               figure                                                        best       worst      weight
======================  ===========================================================  =========  =========  ======
anticipation            coasting share of the time off the pedal while moving:         1.0        0.5        20
                        coasting / (coasting + braking) [time]
pedal_at_speed          share of driving time with pedal > 90 % above 72 km/h          0          0.05       15
cruise                  cruise-control share of rural and motorway distance            0.6        0          15
idling                  idle share of engine time (PTO / working time excluded)        0.05       0.25       15
harsh_events            harsh accelerations (> 1.5 m/s² for ≥ 0.5 s) plus harsh        0          10 /100 km 20
                        brakings (< −2 m/s² for ≥ 0.5 s) per 100 km
overspeed               share of driving time above the configured speed limit         0          0.10       15
======================  ===========================================================  =========  =========  ======

The best/worst values are round numbers a fleet manager can check against a truck maker's coaching
targets (cruise ≥ 60 % of non-urban distance, idling ≤ 5 % of engine time, no harsh events); they were
chosen before the emulated fleets were scored and are not fitted to them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SubScoreSpec:
    """One sub-score: the figure behind it, its best and worst value, weight and description."""

    name: str
    figure: str
    best: float
    worst: float
    weight: float
    description: str


SUB_SCORES: tuple[SubScoreSpec, ...] = (
    SubScoreSpec(
        "anticipation",
        "coasting_vs_braking",
        1.0,
        0.5,
        20.0,
        "coasting share of the time off the pedal while moving (coasting / (coasting + braking))",
    ),
    SubScoreSpec(
        "pedal_at_speed",
        "high_pedal_high_speed_share",
        0.0,
        0.05,
        15.0,
        "pedal > 90 % above 72 km/h, % of driving time",
    ),
    SubScoreSpec(
        "cruise", "cruise_share_non_urban", 0.6, 0.0, 15.0, "cruise control, % of rural and motorway distance"
    ),
    SubScoreSpec("idling", "idle_share", 0.05, 0.25, 15.0, "idling (PTO excluded), % of engine time"),
    SubScoreSpec("harsh_events", "harsh_per_100km", 0.0, 10.0, 20.0, "harsh accelerations + harsh brakings per 100 km"),
    SubScoreSpec("overspeed", "overspeed_share", 0.0, 0.10, 15.0, "driving time above the speed limit, %"),
)


def sub_score(x: float, best: float, worst: float) -> float:
    """``100 · (worst − x) / (worst − best)`` clipped to [0, 100]."""
    return float(np.clip(100.0 * (worst - x) / (worst - best), 0.0, 100.0))


def overspeed_share(speed_hist: list[float] | None, edges_mps: np.ndarray, limit_mps: float) -> float | None:
    """Share of moving time above ``limit_mps`` from a speed histogram (linear within the bin holding it)."""
    if speed_hist is None:
        return None
    c = np.asarray(speed_hist, float)
    tot = c.sum()
    if tot <= 0:
        return None
    lo, hi = edges_mps[:-1], edges_mps[1:]
    frac = np.clip((hi - limit_mps) / (hi - lo), 0.0, 1.0)
    return float((c * frac).sum() / tot)


@dataclass(frozen=True)
class Score:
    """The score (``None`` when no sub-score could be computed) and its parts."""

    score: float | None
    sub_scores: dict[str, float]
    inputs: dict[str, float]
    left_out: dict[str, str]


def driver_score(figures: Mapping[str, float | None], missing_reasons: Mapping[str, str] | None = None) -> Score:
    """The score of measured figure values ``figures`` (keys: :attr:`SubScoreSpec.figure`; ``None`` = not
    measured). ``missing_reasons`` names why a figure is missing (shown in ``left_out``)."""
    subs: dict[str, float] = {}
    inputs: dict[str, float] = {}
    left: dict[str, str] = {}
    for s in SUB_SCORES:
        x = figures.get(s.figure)
        if x is None or not np.isfinite(x):
            left[s.name] = (missing_reasons or {}).get(s.figure) or "not measured"
            continue
        inputs[s.figure] = float(x)
        subs[s.name] = sub_score(float(x), s.best, s.worst)
    w = {s.name: s.weight for s in SUB_SCORES if s.name in subs}
    total = sum(w.values())
    score = sum(subs[k] * w[k] for k in subs) / total if total > 0 else None
    return Score(score, subs, inputs, left)
