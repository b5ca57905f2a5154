"""PNG charts of the roundabout analysis (thesis Figs 2-25…2-29 and Table 2-7), as bytes for the HTTP API.

Figures are built with matplotlib's object API on the Agg canvas (no pyplot global state), one function per
figure, each taking the results of :mod:`pipelines.fleet.roundabouts` and returning PNG bytes.
"""

from __future__ import annotations

import io

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pipelines.fleet.report_aggregates import STATES_A, STATES_B
from pipelines.fleet.roundabouts import RouteComparison, max_traction_force_n, state_runs
from pipelines.truck import DAF_CF85, TruckSpec

_STATE_COLOURS = {
    "accelerating": "tab:green",
    "constant": "tab:blue",
    "decelerating": "tab:orange",
    "stationary": "tab:grey",
    "braking": "tab:red",
    "cruise": "tab:purple",
    "accelerator": "tab:green",
    "coasting": "tab:cyan",
    "": "white",
}


def _png(fig: Figure, dpi: int) -> bytes:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return buf.getvalue()


def states_png(comparison: RouteComparison, *, group: str = "A", dpi: int = 100) -> bytes:
    """Speed along distance of each driver's most typical pass, shaded by Group A or B state (Figs 2-25/2-26)."""
    if group not in ("A", "B"):
        raise ValueError(f"group must be 'A' or 'B', got {group!r}")
    names = STATES_A if group == "A" else STATES_B
    n = len(comparison.drivers)
    fig = Figure(figsize=(8, 2.6 * n))
    for k, d in enumerate(comparison.drivers):
        ax = fig.add_subplot(n, 1, k + 1)
        p = d.typical
        runs = state_runs(p.distance_m, p.state_a if group == "A" else p.state_b)
        for r in runs.itertuples(index=False):  # one span per state run
            ax.axvspan(r.start_m, r.end_m, color=_STATE_COLOURS.get(str(r.state), "white"), alpha=0.3, lw=0)
        ax.plot(p.distance_m, p.speed_mps, color="k", lw=1.2)
        ax.set_ylabel("speed [m/s]")
        ax.set_title(f"{d.driver}: most typical of {d.n_passes} passes, Group {group} states")
        handles = [ax.fill_between([], [], color=_STATE_COLOURS[s], alpha=0.3, label=s) for s in names]
        ax.legend(handles=handles, loc="upper right", fontsize=7, ncol=len(names))
    fig.axes[-1].set_xlabel("distance from entry [m]")
    return _png(fig, dpi)


def traction_png(
    comparison: RouteComparison,
    *,
    truck: TruckSpec = DAF_CF85,
    gears: tuple[int, ...] = (7, 8, 9, 10, 11, 12),
    dpi: int = 100,
) -> bytes:
    """Traction force against speed of each typical pass, gear marked, with max torque/power contours (Fig 2-28)."""
    fig = Figure(figsize=(8, 5))
    ax = fig.add_subplot(1, 1, 1)
    v = np.linspace(0.5, 30.0, 300)
    for g in gears:
        ax.plot(v, max_traction_force_n(v, g, truck) / 1e3, color="tab:blue", lw=0.8, alpha=0.7)
    markers = ["o", "*", "s", "^", "D"]
    for k, d in enumerate(comparison.drivers):
        p = d.typical
        ax.plot(p.speed_mps, p.traction_force_n / 1e3, lw=1.0, label=d.driver)
        step = max(p.speed_mps.size // 60, 1)
        sc = ax.scatter(
            p.speed_mps[::step],
            p.traction_force_n[::step] / 1e3,
            c=p.gear[::step],
            cmap="viridis",
            marker=markers[k % len(markers)],
            s=18,
            vmin=1,
            vmax=len(truck.gear_ratios),
        )
    if comparison.drivers:
        fig.colorbar(sc, ax=ax, label="gear")
    ax.set_xlabel("speed [m/s]")
    ax.set_ylabel("traction force [kN]")
    ax.set_title("Traction force vs speed; max torque/power contours per gear")
    ax.legend(fontsize=8)
    return _png(fig, dpi)


def fuel_png(comparison: RouteComparison, *, dpi: int = 100) -> bytes:
    """Cumulative fuel along distance of each driver's typical pass, with fuel and time differences (Fig 2-29)."""
    fig = Figure(figsize=(8, 4))
    ax = fig.add_subplot(1, 1, 1)
    for d in comparison.drivers:
        p = d.typical
        dfuel, dtime = comparison.fuel_diff_pct[d.driver], comparison.time_diff_pct[d.driver]
        label = (
            f"{d.driver}: {d.fuel_typical_l:.2f} L, {d.time_typical_s:.0f} s ({dfuel:+.0f} % fuel, {dtime:+.0f} % time)"
        )
        ax.plot(p.distance_m, p.fuel_l, label=label)
    ax.set_xlabel("distance from entry [m]")
    ax.set_ylabel("fuel used [L]")
    ax.set_title(
        f"{comparison.geofence_id}: {comparison.entry_gate} → {comparison.exit_gate} (vs {comparison.reference_driver})"
    )
    ax.legend(fontsize=8)
    return _png(fig, dpi)


def table_png(long: pd.DataFrame, *, dpi: int = 100) -> bytes:
    """Fuel per crossing by roundabout and driver, typical pass (bar) and all-pass mean with CI (Table 2-7)."""
    fig = Figure(figsize=(9, 4))
    ax = fig.add_subplot(1, 1, 1)
    if long.empty:
        ax.text(0.5, 0.5, "no crossings", ha="center", va="center", transform=ax.transAxes)
        return _png(fig, dpi)
    ids = list(dict.fromkeys(long["geofence_id"]))
    drivers = list(dict.fromkeys(long["driver"]))
    w = 0.8 / len(drivers)
    x = np.arange(len(ids))
    for k, d in enumerate(drivers):
        sub = long[long["driver"] == d].set_index("geofence_id").reindex(ids)
        ax.bar(x + k * w, sub["fuel_typical_l"], width=w, label=f"{d} (typical pass)", alpha=0.7)
        err = np.vstack([sub["fuel_mean_l"] - sub["fuel_ci_low_l"], sub["fuel_ci_high_l"] - sub["fuel_mean_l"]])
        ax.errorbar(x + k * w, sub["fuel_mean_l"], yerr=np.nan_to_num(err), fmt="k.", capsize=2)
    ax.set_xticks(
        x + 0.4 - w / 2,
        [
            f"{i}\n{a:.3f}, {b:.3f}"
            for i, a, b in long.drop_duplicates("geofence_id")[["geofence_id", "lat_deg", "lon_deg"]].itertuples(
                index=False
            )
        ],
        fontsize=6,
    )
    ax.set_ylabel("fuel per crossing [L]")
    ax.set_title("Fuel per roundabout crossing (bars: most typical pass; dots: mean of all passes, CI)")
    ax.legend(fontsize=8)
    return _png(fig, dpi)
