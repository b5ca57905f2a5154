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


def state_a_per_sample(n: int, segments: pd.DataFrame, speed_mps: npt.ArrayLike,
                       stationary_speed_mps: float = 0.5) -> npt.NDArray[np.object_]:
    """Spread segment states (columns ``i_start``, ``i_end``, ``state_a``) onto ``n`` samples.

    A sample belongs to the segment that starts at or before it (the last kept point belongs to the
    previous segment); samples outside any segment are ''. |v| < ``stationary_speed_mps`` [m/s] →
    stationary (Table 2-5).
    """
    out = np.full(n, "", dtype=object)
    if len(segments):
        i0 = segments["i_start"].to_numpy(np.int64)
        i1 = segments["i_end"].to_numpy(np.int64)
        st = segments["state_a"].to_numpy(object)
        cover = np.zeros(n + 1, dtype=np.int64)
        np.add.at(cover, i0, 1)
        np.add.at(cover, i1 + 1, -1)
        inside = np.cumsum(cover[:-1]) > 0
        idx = np.searchsorted(i0, np.arange(n), side="right") - 1
        out[inside] = st[np.clip(idx[inside], 0, len(st) - 1)]
    v = np.asarray(speed_mps, dtype=np.float64)
    out[(out != "") & (np.abs(v) < stationary_speed_mps)] = StateA.STATIONARY.value
    return out


def state_b_per_sample(brake: npt.ArrayLike, cruise: npt.ArrayLike, pedal_pct: npt.ArrayLike,
                       moving: npt.ArrayLike, pedal_threshold_pct: float = 5.0) -> npt.NDArray[np.object_]:
    """Group B state per sample (Table 2-6); '' where not ``moving`` or where the inputs are missing.

    ``brake``/``cruise`` are switches (NaN = unknown, treated as off); ``pedal_pct`` φ [%]. Samples
    with no pedal reading and neither brake nor cruise are ''.
    """
    b = np.nan_to_num(np.asarray(brake, dtype=np.float64), nan=0.0) > 0.5
    c = np.nan_to_num(np.asarray(cruise, dtype=np.float64), nan=0.0) > 0.5
    p = np.asarray(pedal_pct, dtype=np.float64)
    m = np.asarray(moving, dtype=bool)
    out = np.select([b, c, p > pedal_threshold_pct, p <= pedal_threshold_pct],
                    [StateB.BRAKING.value, StateB.CRUISE.value, StateB.ACCELERATOR.value, StateB.COASTING.value],
                    "").astype(object)
    out[~m] = ""
    return out


def state_shares(states: npt.ArrayLike, base: npt.ArrayLike, speed_mps: npt.ArrayLike, names: list[str],
                 rate_hz: float = 20.0) -> dict[str, dict[str, float]]:
    """Seconds, share of the ``base`` time and distance per state.

    Parameters
    ----------
    states : per-sample state labels
    base : mask of the samples the shares refer to (Group A: engine on; Group B: non-stationary)
    speed_mps : speed for the distance per state [m/s]
    names : states to report (all of them, zero if absent)
    rate_hz : grid rate; each sample stands for 1/rate_hz seconds
    """
    s = np.asarray(states, dtype=object)
    bm = np.asarray(base, dtype=bool)
    v = np.nan_to_num(np.asarray(speed_mps, dtype=np.float64), nan=0.0)
    dt = 1.0 / rate_hz
    total = float(np.count_nonzero(bm & (s != ""))) * dt
    out: dict[str, dict[str, float]] = {}
    for name in names:  # loop over a handful of states, not samples
        sel = bm & (s == name)
        sec = float(np.count_nonzero(sel)) * dt
        out[name] = {"seconds": sec, "share": sec / total if total > 0 else float("nan"),
                     "distance_m": float(np.sum(v[sel]) * dt)}
    return out
