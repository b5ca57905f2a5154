"""Report figures as PNG or SVG (matplotlib, Agg backend), in the style of thesis Figs 2-30…2-38.

Every chart is drawn from a report document (:func:`service.reports.service.report`), so a chart shows
exactly the numbers of the JSON report.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Mapping
from enum import StrEnum
from typing import Any, Literal

import matplotlib

matplotlib.use("Agg")
import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure


class ChartName(StrEnum):
    """The report's figures (thesis figure in brackets)."""

    state_a = "state_a"  # Fig 2-31: Group A shares of engine-on time
    state_b = "state_b"  # Fig 2-32: Group B shares of non-stationary time
    speed_pdf = "speed_pdf"  # Fig 2-33
    accel_pdf = "accel_pdf"  # Fig 2-34
    pedal_pdf = "pedal_pdf"  # Fig 2-35
    speed_pedal = "speed_pedal"  # Fig 2-36
    cruise_speed = "cruise_speed"  # Fig 2-37
    cruise_accel = "cruise_accel"  # Fig 2-38
    mass_pdf = "mass_pdf"  # Fig 2-30
    fuel_trend = "fuel_trend"  # weekly L/100 km of the subject's fleet period


def _pie(ax: Any, shares: Mapping[str, float], title: str) -> None:
    labels = [k for k, v in shares.items() if v > 0]
    vals = [shares[k] for k in labels]
    if not vals:
        ax.text(0.5, 0.5, "no data", ha="center", va="center")
        ax.axis("off")
    else:
        ax.pie(vals, labels=labels, autopct="%1.0f%%", startangle=90, counterclock=False)
    ax.set_title(title)


def _bars(ax: Any, edges: list[float], pdf: list[float], xlabel: str, title: str) -> None:
    e = np.asarray(edges)
    ax.bar(e[:-1], pdf, width=np.diff(e), align="edge", edgecolor="k", linewidth=0.3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("probability density")
    ax.set_title(title)
    ax.grid(alpha=0.3)


def _draw(name: ChartName, doc: Mapping[str, Any], fig: Figure) -> None:
    f = doc["figures"]
    e = doc["edges"]
    ax = fig.add_subplot(1, 1, 1)
    who = doc["subject"]["name"] or f"{doc['subject']['kind']} {doc['subject']['id']}"
    draw: dict[ChartName, Callable[[], None]] = {
        ChartName.state_a: lambda: _pie(ax, f["state_a_share"], f"Group A states (% of engine-on time) — {who}"),
        ChartName.state_b: lambda: _pie(ax, f["state_b_share"], f"Group B states (% of non-stationary time) — {who}"),
        ChartName.speed_pdf: lambda: _bars(
            ax, e["speed_mps"], f["speed_pdf"], "vehicle speed [m/s]", f"Speed PDF given non-zero speed — {who}"
        ),
        ChartName.accel_pdf: lambda: _bars(
            ax, e["accel_mps2"], f["accel_pdf"], "acceleration [m/s²]", f"Acceleration PDF — {who}"
        ),
        ChartName.pedal_pdf: lambda: _bars(
            ax, e["pedal_pct"], f["pedal_pdf"], "pedal position [%]", f"Pedal PDF given non-zero pedal — {who}"
        ),
        ChartName.cruise_speed: lambda: _bars(
            ax,
            e["speed_mps"],
            f["cruise_speed_pdf"],
            "vehicle speed [m/s]",
            f"Cruise control with speed, given non-zero speed — {who}",
        ),
        ChartName.cruise_accel: lambda: _bars(
            ax,
            e["accel_mps2"],
            f["cruise_accel_pdf"],
            "acceleration [m/s²]",
            f"Cruise control with acceleration, given non-zero speed — {who}",
        ),
        ChartName.mass_pdf: lambda: _bars(
            ax,
            [x / 1000 for x in f["mass"]["edges_kg"]],
            [p * 1000 for p in f["mass"]["pdf"]],
            "gross mass [t]",
            f"Gross mass PDF (n={f['mass']['n']}) — {who}",
        ),
    }
    if name in draw:
        draw[name]()
    elif name == ChartName.speed_pedal:
        z = np.asarray(f["speed_pedal_pdf"], float)
        pos = z[z > 0]
        norm = LogNorm(vmin=float(pos.min()), vmax=float(pos.max())) if pos.size and pos.max() > pos.min() else None
        mesh = ax.pcolormesh(
            e["speed_mps"], e["pedal_pct"], np.ma.masked_less_equal(z.T, 0.0), cmap="viridis", shading="flat", norm=norm
        )
        fig.colorbar(mesh, ax=ax, label="probability density [1/(m/s·%)]")
        ax.set_xlabel("vehicle speed [m/s]")
        ax.set_ylabel("pedal position [%]")
        ax.set_title(f"Speed × pedal PDF given non-zero pedal — {who}")
    elif name == ChartName.fuel_trend:
        weeks = doc.get("weekly") or []
        xs = [w["week"] for w in weeks]
        ys = [w["l_per_100km"] if w["l_per_100km"] is not None else np.nan for w in weeks]
        ax.plot(xs, ys, marker="o")
        ax.set_ylabel("fuel [L/100 km]")
        ax.set_xlabel("week starting")
        ax.set_title(f"Weekly fuel consumption — {who}")
        ax.grid(alpha=0.3)
        fig.autofmt_xdate()


def render(name: str | ChartName, doc: Mapping[str, Any], fmt: Literal["png", "svg"]) -> bytes:
    """Render chart ``name`` of report ``doc`` as PNG or SVG bytes.

    Raises
    ------
    ValueError
        ``name`` is not a :class:`ChartName` or ``fmt`` is neither ``png`` nor ``svg``.
    """
    chart = ChartName(name)
    if fmt not in ("png", "svg"):
        raise ValueError(f"chart format: {fmt!r} is not one of 'png', 'svg'")
    fig = Figure(figsize=(7.0, 4.5), dpi=100)
    _draw(chart, doc, fig)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt)
    return buf.getvalue()
