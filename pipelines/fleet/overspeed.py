"""Overspeed: time above the posted limit of the map-matched road where the fleet's OSM map gives one, above
the configured truck limit elsewhere.

Per trip the aggregates hold ``overspeed_map_n`` (moving samples above their way's OSM limit — its
``maxspeed`` tag, else the road class's default for a heavy truck, :mod:`pipelines.trip.speedlimit` — by more
than :data:`MAP_MARGIN_KMH`) and ``speed_hist_no_map`` (the speed histogram of the moving samples without
a map limit); the overspeed share of a period is ``(Σ overspeed_map_n + Σ time of speed_hist_no_map above the
configured limit) / Σ moving samples``, the configured part linear within the 1 m/s bin holding the limit.

The margin: the emulated drivers hold the posted limit (speed factor ≤ 1), and with no margin the filtered
wheel speed's noise around it counted 4.9–5.1 % of the driving time above the limit on the Monaco trips
checked (truth 2.2–3.1 %, all of it within 1 km/h of the limit); above +2 km/h both are ≤ 0.05 %.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: a sample is over its map limit when faster than the limit plus this [km/h]
MAP_MARGIN_KMH = 2.0


def overspeed_share(
    speed_hist_no_map: Any, overspeed_map_n: float, moving_n: float, configured_mps: float, edges_mps: np.ndarray
) -> float | None:
    """Share of the ``moving_n`` moving samples over the limit: ``overspeed_map_n`` on the map plus the part
    of ``speed_hist_no_map`` above ``configured_mps``. ``None`` without moving samples."""
    if moving_n <= 0:
        return None
    h = np.asarray(speed_hist_no_map, float)
    return float((overspeed_map_n + h @ configured_fraction(configured_mps, edges_mps)) / moving_n)


def configured_fraction(configured_mps: float, edges_mps: np.ndarray) -> np.ndarray:
    """Per speed bin the fraction above ``configured_mps`` (linear within the bin holding it)."""
    lo, hi = edges_mps[:-1], edges_mps[1:]
    return np.clip((hi - configured_mps) / (hi - lo), 0.0, 1.0)
