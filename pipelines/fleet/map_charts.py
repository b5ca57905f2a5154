"""Charts of the fleet vehicle maps as PNG bytes (thesis Figs 2-13, 2-14, 2-18, 2-19, 2-20, 2-21).

Matplotlib's object API with an explicit Agg canvas — no pyplot and no backend switch, so no global
figure state and safe in a worker thread. Each function returns the PNG bytes for the service to store or serve.
"""

from __future__ import annotations

import io
from typing import Literal

import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3d projection)
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pipelines.fleet.fuel_map import FuelMap
from pipelines.fleet.map_validation import FuelPrediction
from pipelines.fleet.selection import MapDataError
from pipelines.fleet.traction_map import LaggedPolynomialMap, TractionMap
from pipelines.truck import DAF_CF85, TruckSpec

_UNITS = {"traction": ("traction force", "N"), "fuel": ("fuel rate", "L/h")}


def _png(fig: Figure, dpi: int) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def max_power_force_n(speed_mps: np.ndarray, truck: TruckSpec = DAF_CF85) -> np.ndarray:
    """Traction force at the engine's maximum power, η P_max / v [N] (the red contour of Fig 2-13)."""
    v = np.asarray(speed_mps, dtype=float)
    with np.errstate(divide="ignore"):
        return truck.drivetrain_efficiency * truck.max_power_w / v


def surface_chart_png(
    m: LaggedPolynomialMap, *, truck: TruckSpec | None = DAF_CF85, steady: bool = False, dpi: int = 100
) -> bytes:
    """Fitted surface over the bin means (circles), Fig 2-13 (traction) / Fig 2-18 (fuel).

    For a traction map the engine's maximum-power contour η P_max / v is drawn on the 100 % pedal
    plane (``truck=None`` omits it). ``steady=True`` draws a fuel map's steady-state surface.
    """
    label, unit = _UNITS.get(m.kind, ("value", ""))
    ve, pe = m.bins.speed_edges_mps, m.bins.pedal_edges_pct
    V, P = np.meshgrid(np.linspace(ve[0], ve[-1], 40), np.linspace(pe[0], pe[-1], 40), indexing="ij")
    bins = m.bins
    if steady:
        if not isinstance(m, FuelMap) or m.steady_bins is None:
            raise MapDataError("steady=True needs a FuelMap with a steady-state surface")
        Z = m.predict_steady(V, P)
        bins = m.steady_bins
    else:
        Z = m.predict(V, P)
    fig = Figure(figsize=(7.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    ax.plot_surface(V, P, Z, cmap="viridis", alpha=0.7, linewidth=0)
    ok = bins.filled(m.min_bin_count) & np.isfinite(bins.mean)
    vc, pc = bins.locations("mean") if bins.speed_mean_mps is not None else bins.centres()
    ax.scatter(vc[ok], pc[ok], bins.mean[ok], c="k", marker="o", s=14, label="bin means")
    if isinstance(m, TractionMap) and truck is not None:
        v = np.linspace(max(ve[0], 0.5), ve[-1], 100)
        f = max_power_force_n(v, truck)
        keep = f <= max(float(np.nanmax(Z)), float(np.nanmax(bins.mean[ok])) if ok.any() else 0.0) * 1.5
        ax.plot(v[keep], np.full(keep.sum(), pe[-1]), f[keep], "r-", lw=2, label="max engine power")
    ax.set_xlabel("speed [m/s]")
    ax.set_ylabel("pedal [%]")
    ax.set_zlabel(f"{label} [{unit}]")
    lag = "none" if m.lag_hz is None or steady else f"{m.lag_hz:.2f} Hz"
    r2 = m.r2_steady if steady and isinstance(m, FuelMap) else m.r2
    ax.set_title(f"{label} map ({'steady' if steady else 'dynamic'}), lag {lag}, r² = {r2:.3f}")
    ax.legend(loc="upper left")
    return _png(fig, dpi)


def bin_std_chart_png(m: LaggedPolynomialMap, *, relative: bool = False, steady: bool = False, dpi: int = 100) -> bytes:
    """Bin standard deviations over speed × pedal, Fig 2-14 (traction) / Fig 2-19 (fuel).

    ``relative=True`` shows std / mean (the thesis reads them as ≈ 20 % resp. 10–20 % of the mean).
    Bins with fewer than ``min_bin_count`` samples are blank.
    """
    label, unit = _UNITS.get(m.kind, ("value", ""))
    bins = m.bins
    if steady:
        if not isinstance(m, FuelMap) or m.steady_bins is None:
            raise MapDataError("steady=True needs a FuelMap with a steady-state surface")
        bins = m.steady_bins
    ok = bins.filled(m.min_bin_count)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = bins.std / np.abs(bins.mean) * 100.0 if relative else bins.std
    z = np.where(ok, z, np.nan)
    fig = Figure(figsize=(7.0, 4.8))
    ax = fig.add_subplot()
    mesh = ax.pcolormesh(bins.speed_edges_mps, bins.pedal_edges_pct, z.T, cmap="magma", shading="flat")
    fig.colorbar(mesh, ax=ax, label=f"std of {label} [{'% of mean' if relative else unit}]")
    ax.set_xlabel("speed [m/s]")
    ax.set_ylabel("pedal [%]")
    ax.set_title(f"{label} map: bin standard deviation")
    return _png(fig, dpi)


def fuel_timeseries_chart_png(
    pred: FuelPrediction,
    *,
    window_s: tuple[float, float] | None = None,
    methods: tuple[Literal["thesis", "power"], ...] = ("thesis", "power"),
    dpi: int = 100,
) -> bytes:
    """Measured vs predicted fuel rate over time, Fig 2-20; cruise control shaded grey (Fig 2-21).

    ``window_s`` = (start, end) relative to the trip start [s], e.g. a 500 s extract as in the thesis.
    """
    t = pred.t_s - (pred.t_s[0] if pred.t_s.size else 0.0)
    sel = np.ones(t.size, dtype=bool) if window_s is None else (t >= window_s[0]) & (t <= window_s[1])
    fig = Figure(figsize=(9.0, 4.0))
    ax = fig.add_subplot()
    ts = t[sel]
    cr = pred.cruise[sel]
    if cr.any():
        ax.fill_between(ts, 0, 1, where=cr, color="0.85", transform=ax.get_xaxis_transform(), label="cruise control")
    ax.plot(ts, pred.measured_lph[sel], "k-", lw=0.8, label="measured")
    if "thesis" in methods:
        ax.plot(ts, pred.thesis_lph[sel], "C0-", lw=0.8, label="fuel map (thesis)")
    if "power" in methods and pred.power_lph is not None:
        ax.plot(ts, pred.power_lph[sel], "C3-", lw=0.8, label="power-based map")
    ax.set_xlabel("time from trip start [s]")
    ax.set_ylabel("fuel rate [L/h]")
    ax.set_title("measured and estimated fuel rate")
    ax.legend(loc="upper right")
    return _png(fig, dpi)
