"""The wheel-based speed's scale error, calibrated against GPS speed.

The FMS wheel-based speed (CCVS1) is the wheel's rotation times a rolling radius programmed into the
tachograph; tyre wear and pressure make it read ≈ 1 % (up to a few %) high or low for a whole trip. GPS
Doppler speed has no such scale error (its noise is ≈ 0.1–0.2 m/s and unbiased), so the median ratio
GPS / wheel over steady driving above walking pace estimates the scale to ≈ 0.05 % on an hour of driving.

Figures judged against an absolute threshold (harsh accelerations and brakings, pipelines/fleet/
report_aggregates.py) multiply the wheel-based acceleration by this scale, so a 1.5 m/s² threshold means
1.5 m/s² of the truck and not of a tyre's programmed radius. The trip's speed, distance and forces keep the
measured wheel speed (the tachograph's own figure), and the scale is reported as ``wheel_speed_scale``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

#: the calibration uses samples where both speeds are above this [m/s] (GPS speed is noisy near standstill)
MIN_SPEED_MPS = 5.0
#: ... and the wheel speed changes by less than this over ±1 s [m/s²] (GPS speed lags the wheel in transients)
MAX_ACCEL_MPS2 = 0.3
#: ... and at least this many such samples (60 s at 20 Hz); fewer gives no scale
MIN_SAMPLES = 1200
#: a scale outside this band is not a tyre's error but a wrong signal (a mis-set tachograph, a GPS glitch)
PLAUSIBLE = (0.9, 1.1)


def wheel_speed_scale(
    wheel_mps: npt.ArrayLike, gps_mps: npt.ArrayLike, rate_hz: float = 20.0, min_samples: int = MIN_SAMPLES
) -> float | None:
    """The factor k with v_true ≈ k · v_wheel: the median of v_gps / v_wheel over steady driving.

    Parameters
    ----------
    wheel_mps, gps_mps : wheel-based and GPS speed on one uniform grid [m/s] (NaN where not logged)
    rate_hz : grid rate [Hz]; min_samples : fewest steady samples that give a scale

    Returns ``None`` without enough steady samples with both speeds, or when the ratio is implausible
    (outside :data:`PLAUSIBLE`).
    """
    w = np.asarray(wheel_mps, dtype=np.float64)
    g = np.asarray(gps_mps, dtype=np.float64)
    if w.shape != g.shape or w.size < 3:
        return None
    h = max(1, round(rate_hz))
    slope = np.full(w.shape, np.nan)
    slope[h:-h] = (w[2 * h :] - w[: -2 * h]) / 2.0 if w.size > 2 * h else np.nan
    with np.errstate(invalid="ignore"):
        steady = (w > MIN_SPEED_MPS) & (g > MIN_SPEED_MPS) & (np.abs(slope) < MAX_ACCEL_MPS2)
    if int(np.count_nonzero(steady)) < min_samples:
        return None
    k = float(np.median(g[steady] / w[steady]))
    return k if PLAUSIBLE[0] <= k <= PLAUSIBLE[1] else None
