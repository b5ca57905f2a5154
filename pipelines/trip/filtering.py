"""Zero-phase low-pass filtering and acceleration from speed (thesis §2.2.1, Fig 2-5).

The thesis filters the resampled data with a 4th-order Butterworth low-pass at 1 Hz and derives the
longitudinal acceleration by differentiating the *filtered* speed (the phone accelerometer is too
noisy). The filter runs forwards and backwards (``scipy.signal.sosfiltfilt``: zero phase, squared
magnitude response) separately on each gap-free run, so a gap never smears data across it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from scipy import signal as sps

from pipelines.trip import TripInputError
from pipelines.trip.resample import valid_runs

FloatArray = npt.NDArray[np.float64]


def butter_sos(order: int = 4, cutoff_hz: float = 1.0, rate_hz: float = 20.0) -> FloatArray:
    """Second-order sections of a Butterworth low-pass (thesis §2.2.1: order 4, 1 Hz)."""
    if order < 1:
        raise TripInputError(f"filter order must be >= 1, got {order!r}")
    if not 0 < cutoff_hz < rate_hz / 2:
        raise TripInputError(f"cutoff_hz must be in (0, {rate_hz / 2}) for rate {rate_hz} Hz, got {cutoff_hz!r}")
    return np.asarray(sps.butter(order, cutoff_hz, btype="low", fs=rate_hz, output="sos"))


def lowpass_runs(
    x: npt.ArrayLike,
    *,
    order: int = 4,
    cutoff_hz: float = 1.0,
    rate_hz: float = 20.0,
    valid: npt.ArrayLike | None = None,
) -> FloatArray:
    """Zero-phase Butterworth low-pass applied per run of finite (and ``valid``) samples (§2.2.1).

    Parameters
    ----------
    x : signal on a uniform grid (any unit; the result has the same unit)
    order, cutoff_hz : Butterworth order and −3 dB cut-off of the one-way filter [Hz]
    rate_hz : grid rate [Hz]
    valid : optional mask; samples outside it are NaN in the result and split the runs

    Runs too short for ``sosfiltfilt``'s edge padding are filtered with the padding they allow, and
    runs of fewer than 2 samples are passed through. The DC gain is one.
    """
    xa = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(xa)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    out = np.full(xa.shape, np.nan)
    sos = butter_sos(order, cutoff_hz, rate_hz)
    for a, b in valid_runs(ok):  # loop over runs (few), not samples
        seg = xa[a:b]
        if seg.size < 2:
            out[a:b] = seg
            continue
        padlen = min(3 * (2 * sos.shape[0] + 1), seg.size - 1)
        out[a:b] = sps.sosfiltfilt(sos, seg, padlen=padlen)
    return out


def derivative(x: npt.ArrayLike, rate_hz: float = 20.0) -> FloatArray:
    """Time derivative of a uniformly sampled signal [unit/s] by central differences (§2.2.1).

    NaN samples propagate to their neighbours only; one-sided differences at run edges.
    """
    xa = np.asarray(x, dtype=np.float64)
    if xa.size < 2:
        return np.full(xa.shape, np.nan)
    d = np.full(xa.shape, np.nan)
    d[1:-1] = (xa[2:] - xa[:-2]) * (rate_hz / 2.0)
    fwd = (xa[1:] - xa[:-1]) * rate_hz
    # one-sided where a central difference is unavailable (edges of runs)
    edge_l = np.isnan(d[:-1]) & np.isfinite(fwd)
    d[:-1][edge_l] = fwd[edge_l]
    edge_r = np.isnan(d[1:]) & np.isfinite(fwd)
    d[1:][edge_r] = fwd[edge_r]
    d[~np.isfinite(xa)] = np.nan
    return d
