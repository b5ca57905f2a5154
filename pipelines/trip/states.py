"""Driving states: Group A per Douglas-Peucker segment, Group B per sample (thesis §2.3.1).

Group A (Table 2-5) comes from the speed segments of :mod:`pipelines.trip.segmentation`; each sample
inherits the state of its segment, and samples slower than 0.5 m/s are stationary. Group B
(Table 2-6) reflects the driver's control: braking; cruise control (no braking); accelerator
(φ > 5 %, no braking or cruise); coasting (φ < 5 %, no braking or cruise). Group B is defined for
moving samples only ('' when stationary). Shares follow thesis Figs 2-31/2-32: Group A of engine-on
time, Group B of non-stationary time.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines.trip.segmentation import StateA

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class StateB(StrEnum):
    """Group B driver-control states (thesis Table 2-6)."""

    BRAKING = "braking"
    CRUISE = "cruise"
    ACCELERATOR = "accelerator"
    COASTING = "coasting"


STATES_A: tuple[str, ...] = (*(x.value for x in StateA), "")
STATES_B: tuple[str, ...] = (*(x.value for x in StateB), "")


def state_a_per_sample(
    n: int, segments: pd.DataFrame, speed_mps: npt.ArrayLike, stationary_speed_mps: float = 0.5
) -> pd.Categorical:
    """Spread segment states (columns ``i_start``, ``i_end``, ``state_a``) onto ``n`` samples.

    A sample belongs to the segment that starts at or before it (the last kept point belongs to the
    previous segment); samples outside any segment are ''. |v| < ``stationary_speed_mps`` [m/s] →
    stationary (Table 2-5). Returns a categorical over :data:`STATES_A`.
    """
    none = len(STATES_A) - 1
    codes = np.full(n, none, dtype=np.int8)
    if len(segments):
        i0 = segments["i_start"].to_numpy(np.int64)
        i1 = segments["i_end"].to_numpy(np.int64)
        lookup = {name: k for k, name in enumerate(STATES_A)}
        seg_codes = np.array([lookup[x] for x in segments["state_a"].tolist()], dtype=np.int8)  # per segment
        cover = np.zeros(n + 1, dtype=np.int64)
        np.add.at(cover, i0, 1)
        np.add.at(cover, i1 + 1, -1)
        inside = np.cumsum(cover[:-1]) > 0
        idx = np.searchsorted(i0, np.arange(n), side="right") - 1
        codes[inside] = seg_codes[np.clip(idx[inside], 0, len(seg_codes) - 1)]
    v = np.asarray(speed_mps, dtype=np.float64)
    codes[(codes != none) & (np.abs(v) < stationary_speed_mps)] = STATES_A.index(StateA.STATIONARY.value)
    return pd.Categorical.from_codes(codes, categories=list(STATES_A))


def state_b_per_sample(
    brake: npt.ArrayLike,
    cruise: npt.ArrayLike,
    pedal_pct: npt.ArrayLike,
    moving: npt.ArrayLike,
    pedal_threshold_pct: float = 5.0,
) -> pd.Categorical:
    """Group B state per sample (Table 2-6); '' where not ``moving`` or where the inputs are missing.

    ``brake``/``cruise`` are switches (NaN = unknown, treated as off); ``pedal_pct`` φ [%]. Samples
    with no pedal reading and neither brake nor cruise are ''. Returns a categorical over :data:`STATES_B`.
    """
    b = np.nan_to_num(np.asarray(brake, dtype=np.float64), nan=0.0) > 0.5
    c = np.nan_to_num(np.asarray(cruise, dtype=np.float64), nan=0.0) > 0.5
    p = np.asarray(pedal_pct, dtype=np.float64)
    m = np.asarray(moving, dtype=bool)
    codes = np.select([~m, b, c, p > pedal_threshold_pct, p <= pedal_threshold_pct], [4, 0, 1, 2, 3], 4)
    return pd.Categorical.from_codes(codes.astype(np.int8), categories=list(STATES_B))


def state_shares(
    states: npt.ArrayLike | pd.Categorical,
    base: npt.ArrayLike,
    speed_mps: npt.ArrayLike,
    names: list[str],
    rate_hz: float = 20.0,
) -> dict[str, dict[str, float]]:
    """Seconds, share of the ``base`` time and distance per state.

    Parameters
    ----------
    states : per-sample state labels (array or categorical)
    base : mask of the samples the shares refer to (Group A: engine on; Group B: non-stationary)
    speed_mps : speed for the distance per state [m/s]
    names : states to report (all of them, zero if absent)
    rate_hz : grid rate; each sample stands for 1/rate_hz seconds
    """
    cat = states if isinstance(states, pd.Categorical) else pd.Categorical(np.asarray(states, dtype=object))
    cats = list(cat.categories)
    codes = np.asarray(cat.codes, dtype=np.int64)
    bm = np.asarray(base, dtype=bool)
    v = np.nan_to_num(np.asarray(speed_mps, dtype=np.float64), nan=0.0)
    dt = 1.0 / rate_hz
    sel = bm & (codes >= 0)
    counts = np.bincount(codes[sel], minlength=len(cats)).astype(np.float64)
    dist = np.bincount(codes[sel], weights=v[sel], minlength=len(cats))
    empty = cats.index("") if "" in cats else -1
    total = float(counts.sum() - (counts[empty] if empty >= 0 else 0.0)) * dt
    out: dict[str, dict[str, float]] = {}
    for name in names:  # a handful of states, not samples
        k = cats.index(name) if name in cats else -1
        sec = float(counts[k]) * dt if k >= 0 else 0.0
        out[name] = {
            "seconds": sec,
            "share": sec / total if total > 0 else float("nan"),
            "distance_m": float(dist[k] * dt) if k >= 0 else 0.0,
        }
    return out
