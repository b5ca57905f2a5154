"""Report charts as PNG or SVG (matplotlib, Agg backend) for the manager pages (thesis Figs 2-30…2-38 in
manager units: speed in km/h, histograms as % of driving time).

Every chart is drawn from a report document (:func:`service.reports.service.report`), so a chart shows
exactly the numbers of the JSON report; a figure that was not measured is drawn as "not measured", never 0.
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


NOT_MEASURED = "not measured"


def _value(x: Any) -> float | None:
    """The value of a report ``Figure`` (or a plain number)."""
    if isinstance(x, Mapping):
        v = x.get("value")
        return float(v) if v is not None else None
    return float(x) if x is not None else None


def _reason(shares: Mapping[str, Any]) -> str:
    for v in shares.values():
        if isinstance(v, Mapping) and v.get("reason"):
            return str(v["reason"])
    return ""


def _blank(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True)
    ax.axis("off")


def _pie(ax: Any, shares: Mapping[str, Any], title: str) -> None:
    vals = {k: _value(v) for k, v in shares.items()}
    if any(v is None for v in vals.values()):
        _blank(ax, f"{NOT_MEASURED}: {_reason(shares)}")
    elif not any((v or 0.0) > 0 for v in vals.values()):
        _blank(ax, "no data")
    else:
        labels = [k for k, v in vals.items() if (v or 0.0) > 0]
        ax.pie([vals[k] for k in labels], labels=labels, autopct="%1.0f%%", startangle=90, counterclock=False)
    ax.set_title(title)


def _bars(
    ax: Any, edges: list[float], pdf: list[float], xlabel: str, title: str, scale: float = 1.0, what: str = ""
) -> None:
    """A histogram as percent of time per bin (density × bin width × 100); ``scale`` converts the edges
    (3.6: m/s → km/h); an empty ``pdf`` is a signal that was not measured."""
    if not pdf:
        _blank(ax, f"{NOT_MEASURED}{': ' + what if what else ''}")
        ax.set_title(title)
        return
    e = np.asarray(edges, float)
    share = 100.0 * np.asarray(pdf, float) * np.diff(e)
    ax.bar(e[:-1] * scale, share, width=np.diff(e) * scale, align="edge", edgecolor="k", linewidth=0.3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("% of driving time")
    ax.set_title(title)
    ax.grid(alpha=0.3)


def _draw(name: ChartName, doc: Mapping[str, Any], fig: Figure) -> None:
    f = doc["figures"]
    e = doc["edges"]
    ax = fig.add_subplot(1, 1, 1)
    who = doc["subject"]["name"] or f"{doc['subject']['kind']} {doc['subject']['id']}"
    draw: dict[ChartName, Callable[[], None]] = {
        ChartName.state_a: lambda: _pie(
            ax, f["state_a_share"], f"Accelerating, steady, slowing, stopped (% of engine time) — {who}"
        ),
        ChartName.state_b: lambda: _pie(
            ax, f["state_b_share"], f"Braking, cruise, pedal, coasting (% of driving time) — {who}"
        ),
        ChartName.speed_pdf: lambda: _bars(
            ax, e["speed_mps"], f["speed_pdf"], "speed [km/h]", f"Speed while moving — {who}", 3.6
        ),
        ChartName.accel_pdf: lambda: _bars(
            ax, e["accel_mps2"], f["accel_pdf"], "acceleration [m/s²]", f"Acceleration while moving — {who}"
        ),
        ChartName.pedal_pdf: lambda: _bars(
            ax,
            e["pedal_pct"],
            f["pedal_pdf"],
            "accelerator pedal [%]",
            f"Accelerator pedal when pressed — {who}",
            what="no accelerator pedal signal",
        ),
        ChartName.cruise_speed: lambda: _bars(
            ax,
            e["speed_mps"],
            f["cruise_speed_pdf"],
            "speed [km/h]",
            f"Cruise control use by speed — {who}",
            3.6,
            "no cruise control signal",
        ),
        ChartName.cruise_accel: lambda: _bars(
            ax,
            e["accel_mps2"],
            f["cruise_accel_pdf"],
            "acceleration [m/s²]",
            f"Cruise control use by acceleration — {who}",
            what="no cruise control signal",
        ),
    }
    if name in draw:
        draw[name]()
    elif name == ChartName.mass_pdf:
        m = f["mass"]
        if not m["n"]:
            _blank(ax, f"{NOT_MEASURED}: {m.get('reason') or 'no measured mass'}")
        else:
            edges = np.asarray(m["edges_kg"], float)
            share = 100.0 * np.asarray(m["pdf"], float) * np.diff(edges)
            ax.bar(edges[:-1] / 1000, share, width=np.diff(edges) / 1000, align="edge", edgecolor="k", linewidth=0.3)
            ax.set_xlabel("gross mass [t]")
            ax.set_ylabel("% of trips")
            ax.grid(alpha=0.3)
        ax.set_title(f"Gross mass of the trips (n={m['n']}) — {who}")
    elif name == ChartName.speed_pedal:
        z = np.asarray(f["speed_pedal_pdf"], float)
        if z.size == 0:
            _blank(ax, f"{NOT_MEASURED}: no accelerator pedal signal")
        else:
            share = 100.0 * z * np.outer(np.diff(e["speed_mps"]), np.diff(e["pedal_pct"]))
            pos = share[share > 0]
            norm = LogNorm(vmin=float(pos.min()), vmax=float(pos.max())) if pos.size and pos.max() > pos.min() else None
            mesh = ax.pcolormesh(
                np.asarray(e["speed_mps"]) * 3.6,
                e["pedal_pct"],
                np.ma.masked_less_equal(share.T, 0.0),
                cmap="viridis",
                shading="flat",
                norm=norm,
            )
            fig.colorbar(mesh, ax=ax, label="% of pedal time")
            ax.set_xlabel("speed [km/h]")
            ax.set_ylabel("accelerator pedal [%]")
        ax.set_title(f"Pedal by speed — {who}")
    elif name == ChartName.fuel_trend:
        weeks = doc.get("weekly") or []
        pts: list[tuple[str, float]] = [(w["week"], v) for w in weeks if (v := _value(w["l_per_100km"])) is not None]
        if not pts:
            _blank(ax, f"{NOT_MEASURED}: no fuel signal" if weeks else "no data")
        else:
            ax.plot([k for k, _ in pts], [v for _, v in pts], marker="o")
            ax.set_ylabel("fuel [L/100 km]")
            ax.set_xlabel("week starting")
            ax.grid(alpha=0.3)
            fig.autofmt_xdate()
        ax.set_title(f"Weekly fuel consumption — {who}")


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
