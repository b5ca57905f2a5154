"""Driver, truck and fleet reports from persisted per-trip aggregates (thesis §2.3.4, Figs 2-30…2-38).

A report over a period is the merge (:func:`pipelines.fleet.report_aggregates.merge`) of the period's
trip aggregates, so it is fast and consistent with the trip results. The fleet's period is loaded
once and merged per driver, per truck and in total (:class:`FleetPeriod`); it is cached under the
fleet's report data version (:func:`repository.report_version`, kept by database triggers), so a rerun,
a new trip or a driver re-assignment is visible on the next request.

Fair comparison
    Fuel depends on the work: gross mass and the speed-band (urban/rural/motorway) mix. The fleet's own
    data give the fuel per tonne-kilometre of average driving in each speed band ``k_b``, fitted over the
    period's trips jointly with a per-driver efficiency factor (so a driver who alone drives a band does
    not set its reference; :func:`pipelines.fleet.report_aggregates.fit_band_fuel_model`). A driver's
    *expected* fuel is ``Σ_b k_b (m·d)_{driver,b}`` and the ranking figure is the fleet's L/100 km scaled by
    the driver's actual/expected ratio (relative to the fleet's own ratio): the L/100 km the driver would
    have on the fleet's average work. Idle fuel is in the actual but not the expected fuel, so idling
    counts against the driver.

Coaching findings
    Each finding compares the driver with the fleet median and estimates its saving from the fleet's
    data — fuel per metre with and without cruise control in the same band, fuel per metre at full
    pedal at speed against the rest of the high-speed driving, and the fleet's idle fuel rate — never a
    constant.
"""

from __future__ import annotations

import datetime as dt
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy import stats
from sqlalchemy.orm import Session

from pipelines.fleet import difficulty as dd
from pipelines.fleet import driver_score as ds
from pipelines.fleet import overspeed as osp
from pipelines.fleet import report_aggregates as ra
from pipelines.fleet import report_rollup as rr
from pipelines.fleet.report_rollup import with_band_tonne_km
from service.deps import User, check_fleet
from service.errors import InsufficientData, NotFound
from service.params import check_period
from service.reports import repository as repo
from service.reports import rollup

SubjectKind = Literal["driver", "truck", "fleet"]
FigureStatus = Literal["measured", "missing", "assumed", "estimated"]
RankingSort = Literal["adjusted_fuel", "score", "adjusted_score"]
#: tank-to-wheel CO2 of diesel [kg/L] (EN 16258:2012 Table A.1, 2.67 kg CO2e per litre)
CO2_KG_PER_L = 2.67
MASS_EDGES_KG = np.arange(20_000.0, 50_001.0, 500.0)  # Fig 2-30 bins (0.5 t)
BANDS = tuple(ra.SPEED_BANDS_MPS)
CRUISE_BANDS = ("rural", "motorway")  # where cruise control applies
#: a driver is coached on an item only when behind the fleet median by at least this much
CRUISE_GAP, HIGH_PEDAL_GAP, IDLE_GAP = 0.05, 0.005, 0.02
#: harsh braking is coached at this many per 100 km and this far above the fleet median [per 100 km]
HARSH_BRAKE_MIN, HARSH_BRAKE_GAP = 1.0, 0.5
NO_ROUNDABOUTS = (
    "no roundabout results yet: no complete crossings of the fleet's active roundabout geofences in this period"
)


def _f(x: Any) -> float:
    return float(x) if x is not None else 0.0


def _band(g: Mapping[str, Any], key: str, bands: Iterable[str] = BANDS) -> float:
    d = g.get(key) or {}
    return float(sum(_f(d.get(b)) for b in bands))


@dataclass(frozen=True)
class FleetPeriod:
    """The fleet's merged aggregates over a period: in total, per driver, per truck, and per week."""

    fleet_id: int
    from_s: float | None
    to_s: float | None
    total: dict[str, Any]
    by_driver: dict[int, dict[str, Any]]
    by_truck: dict[int, dict[str, Any]]
    weekly: list[dict[str, Any]]
    drivers: dict[int, str] = field(default_factory=dict)
    trucks: dict[int, str] = field(default_factory=dict)
    weekly_by_driver: dict[int, list[dict[str, Any]]] = field(default_factory=dict)
    #: fitted fleet fuel per tonne-km per band (:func:`fit_band_k`) [L/(t·km)]
    band_k: dict[str, float] = field(default_factory=dict)
    #: documents already built from this period (reports, ranking, their JSON); read-only once stored
    memo: dict[tuple[Any, ...], Any] = field(default_factory=dict, compare=False, repr=False)

    def cached(self, key: tuple[Any, ...], build: Callable[[], Any]) -> Any:
        """``build()`` once per key (a race builds twice and keeps one: the documents are equal)."""
        hit = self.memo.get(key)
        if hit is None:
            hit = self.memo.setdefault(key, build())
        return hit


def _week_table(d: Mapping[str, list[float]]) -> list[dict[str, Any]]:
    """The weekly fuel-trend rows of week → [distance m, fuel L, trips, distance with fuel m, trips with fuel]."""
    return [
        {
            "week": k,
            "distance_km": v[0] / 1000,
            "fuel_used_l": figure(v[1] if v[4] else None, "L", reason="no fuel signal on any trip of the week"),
            "n_trips": int(v[2]),
            "l_per_100km": figure(
                v[1] / (v[3] / 1e5) if v[3] > 0 else None,
                "L/100 km",
                reason=None if v[4] == v[2] else f"fuel measured on {int(v[4])} of {int(v[2])} trips",
            )
            if v[3] > 0
            else figure(None, "L/100 km", reason="no fuel signal on any trip of the week"),
        }
        for k, v in sorted(d.items())
    ]


def build_fleet_period(
    fleet_id: int,
    rows: list[repo.TripAggregateRow],
    drivers: Mapping[int, str],
    trucks: Mapping[int, str],
    from_s: float | None,
    to_s: float | None,
    include_assumed_mass: bool = False,
    time_zone: str = "UTC",
) -> FleetPeriod:
    """Merge the period's trip aggregates per driver, per truck, in total and per week of the fleet's
    ``time_zone`` (fuel trend)."""
    aggs = [with_band_tonne_km(r.aggregates, include_assumed_mass) for r in rows]
    weeks: dict[int | None, dict[str, list[float]]] = {}
    for r, g in zip(rows, aggs, strict=True):
        if g.get("n_samples"):
            for who in {None, r.driver_id}:
                w = weeks.setdefault(who, {}).setdefault(rr.week_of(r.start_s, time_zone), [0.0, 0.0, 0.0, 0.0, 0.0])
                w[0] += _f(g.get("distance_m"))
                w[1] += _f(g.get("fuel_used_l"))
                w[2] += 1
                if g.get("fuel_used_l") is not None:  # L/100 km over the distance that has a fuel signal
                    w[3] += _f(g.get("distance_m"))
                    w[4] += 1

    groups: dict[tuple[str, int | None], list[int]] = {("total", None): list(range(len(rows)))}
    for i, r in enumerate(rows):
        if r.driver_id is not None:
            groups.setdefault(("driver", r.driver_id), []).append(i)
        groups.setdefault(("truck", r.truck_id), []).append(i)
    merged = ra.merge_groups(list[Mapping[str, Any]](aggs), {k: np.asarray(v, np.int64) for k, v in groups.items()})
    total = merged[("total", None)]
    return FleetPeriod(
        fleet_id,
        from_s,
        to_s,
        total,
        {k[1]: v for k, v in merged.items() if k[0] == "driver" and k[1] is not None},
        {k[1]: v for k, v in merged.items() if k[0] == "truck" and k[1] is not None},
        _week_table(weeks.get(None, {})),
        dict(drivers),
        dict(trucks),
        {k: _week_table(v) for k, v in weeks.items() if k is not None},
        fit_band_k(rows, aggs, total),
    )


def fit_band_k(
    rows: list[repo.TripAggregateRow], aggs: list[dict[str, Any]], total: Mapping[str, Any]
) -> dict[str, float]:
    """Fleet fuel per tonne-km per band, fitted jointly with per-driver efficiencies
    (:func:`pipelines.fleet.report_aggregates.fit_band_fuel_model`) on trips with fuel-rate data; the
    pooled :func:`band_fuel_per_tkm` when no trip has band fuel."""
    use = [
        (r, g)
        for r, g in zip(rows, aggs, strict=True)
        if g.get("n_samples")
        and sum(_f(v) for v in (g.get("band_fuel_l") or {}).values()) > 0
        and sum(_f(v) for v in (g.get("band_tkm") or {}).values()) > 0
    ]
    if not use:
        return band_fuel_per_tkm(total)
    ids = sorted({r.driver_id if r.driver_id is not None else -1 for r, _ in use})
    index = {d: i for i, d in enumerate(ids)}
    x = np.array([[_f(g["band_tkm"].get(b)) for b in BANDS] for _, g in use])
    fuel = np.array([_band(g, "band_fuel_l") for _, g in use])
    who = np.array([index[r.driver_id if r.driver_id is not None else -1] for r, _ in use])
    k, _e = ra.fit_band_fuel_model(x, fuel, who, len(ids))
    pooled = band_fuel_per_tkm(total)
    # a band none of the fitted trips drove keeps the pooled rate (it multiplies zero tonne-km there anyway)
    return {b: (float(k[i]) if x[:, i].sum() > 0 else pooled[b]) for i, b in enumerate(BANDS)}


class _PeriodCache:
    """LRU of :class:`FleetPeriod` keyed by (fleet, period, fingerprint of the period's trip results)."""

    def __init__(self, size: int = 64) -> None:
        self.size = size
        self._d: OrderedDict[tuple[Any, ...], FleetPeriod] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple[Any, ...]) -> FleetPeriod | None:
        with self._lock:
            hit = self._d.get(key)
            if hit is not None:
                self._d.move_to_end(key)
            return hit

    def put(self, key: tuple[Any, ...], value: FleetPeriod) -> None:
        with self._lock:
            self._d[key] = value
            self._d.move_to_end(key)
            while len(self._d) > self.size:
                self._d.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._d.clear()


PERIOD_CACHE = _PeriodCache()


#: ``fleet_period(version=...)`` default: read the fleet's report data version
LOOKUP: Any = object()


def fleet_period(
    session: Session,
    fleet_id: int,
    from_s: float | None,
    to_s: float | None,
    include_assumed_mass: bool = False,
    version: Any = LOOKUP,
) -> FleetPeriod:
    """The fleet's period, from the cache while the fleet's report data version is unchanged
    (:func:`repository.report_version`: raised by database triggers on every change of a trip result or
    of a processed trip's driver, start or fleet); ``version``: that version, already read in this
    request (:func:`repository.report_stamps`)."""
    tz = fleet_time_zone(session, fleet_id)  # the fleet's days and weeks (read with the stamps when warm)
    key = (
        fleet_id,
        from_s,
        to_s,
        include_assumed_mass,
        session.get_bind().engine.url.render_as_string(),
        repo.report_version(session, fleet_id) if version is LOOKUP else version,
        tz,
    )
    hit = PERIOD_CACHE.get(key)
    if hit is not None:
        return hit
    drivers, trucks = dict(repo.fleet_drivers(session, fleet_id)), dict(repo.fleet_trucks(session, fleet_id))
    parts = rollup.period_parts(session, fleet_id, from_s, to_s, include_assumed_mass, tz)
    if parts is not None:
        fp = fleet_period_from_parts(fleet_id, parts, drivers, trucks, from_s, to_s)
    else:
        rows = repo.period_rows(session, fleet_id, from_s, to_s)
        fp = build_fleet_period(fleet_id, rows, drivers, trucks, from_s, to_s, include_assumed_mass, tz)
    PERIOD_CACHE.put(key, fp)
    return fp


# ------------------------------------------------------------- report rollup (issue 15 item 8)


def fleet_period_from_parts(
    fleet_id: int,
    parts: list[rr.Part],
    drivers: Mapping[int, str],
    trucks: Mapping[int, str],
    from_s: float | None,
    to_s: float | None,
) -> FleetPeriod:
    """:func:`build_fleet_period` from report parts (rollup rows and trip parts, :mod:`service.reports.rollup`)
    instead of the trips: the same merge per driver, per truck, in total and per week, and the same fit."""
    groups: dict[tuple[str, int | None], list[int]] = {("total", None): list(range(len(parts)))}
    for i, p in enumerate(parts):
        if p.driver_id is not None:
            groups.setdefault(("driver", p.driver_id), []).append(i)
        groups.setdefault(("truck", p.truck_id), []).append(i)
    merged = rr.combine(parts, groups)
    total = rr.merged_aggregates(merged[("total", None)])
    fit: dict[int, np.ndarray] = {}  # driver (-1: none) → the sufficient statistics of its fitted trips
    for p in parts:
        if p.fit:
            d = p.driver_id if p.driver_id is not None else -1
            fit[d] = fit[d] + np.asarray(p.fit) if d in fit else np.asarray(p.fit, float)
    band_k = band_fuel_per_tkm(total)
    if fit:
        st = np.array([fit[d] for d in sorted(fit)])
        k, _e = rr.fit_band_fuel_model_gram(st)
        xs = st[:, 1 : 1 + len(BANDS)].sum(axis=0)
        band_k = {b: (float(k[i]) if xs[i] > 0 else band_k[b]) for i, b in enumerate(BANDS)}
    return FleetPeriod(
        fleet_id,
        from_s,
        to_s,
        total,
        {k[1]: rr.merged_aggregates(v) for k, v in merged.items() if k[0] == "driver" and k[1] is not None},
        {k[1]: rr.merged_aggregates(v) for k, v in merged.items() if k[0] == "truck" and k[1] is not None},
        _week_table(merged[("total", None)].weeks),
        dict(drivers),
        dict(trucks),
        {k[1]: _week_table(v.weeks) for k, v in merged.items() if k[0] == "driver" and k[1] is not None and v.weeks},
        band_k,
    )


def rebuild_rollup(session: Session, fleet_id: int | None = None) -> dict[int, int]:
    """Rebuild the report rollup from the trips (``haulwise reports rebuild-rollup``); fleet id → rows."""
    if fleet_id is not None and repo.subject_fleet_id(session, "fleet", fleet_id) is None:
        raise NotFound(f"fleet {fleet_id} not found")
    out = rollup.rebuild(session, fleet_id)
    session.commit()
    PERIOD_CACHE.clear()
    return out


# --------------------------------------------------------------------------------------------- figures


def mass_statistics(masses_kg: Iterable[float]) -> dict[str, Any]:
    """Gross mass statistics of Table 2-8 (mean, median, mode of the 0.5 t histogram, σ) and Fig 2-30's PDF."""
    m = np.asarray(list(masses_kg), float)
    m = m[np.isfinite(m)]
    if m.size == 0:
        return {
            "n": 0,
            "mean_kg": None,
            "median_kg": None,
            "mode_kg": None,
            "std_kg": None,
            "edges_kg": MASS_EDGES_KG.tolist(),
            "pdf": [0.0] * (MASS_EDGES_KG.size - 1),
        }
    counts = np.histogram(m, MASS_EDGES_KG)[0]
    k = int(np.argmax(counts))
    return {
        "n": int(m.size),
        "mean_kg": float(m.mean()),
        "median_kg": float(np.median(m)),
        "mode_kg": float(0.5 * (MASS_EDGES_KG[k] + MASS_EDGES_KG[k + 1])) if counts.sum() else None,
        "std_kg": float(m.std(ddof=1)) if m.size > 1 else 0.0,
        "edges_kg": MASS_EDGES_KG.tolist(),
        "pdf": ra.pdf(counts.astype(float).tolist(), MASS_EDGES_KG),
    }


def welch_t_test(a_kg: Iterable[float], b_kg: Iterable[float]) -> dict[str, Any]:
    """Heteroscedastic (Welch) t-test of two drivers' trip masses, as §2.3.4 does for Table 2-8."""
    a, b = np.asarray(list(a_kg), float), np.asarray(list(b_kg), float)
    if a.size < 2 or b.size < 2:
        return {
            "t": None,
            "p_value": None,
            "df": None,
            "n_a": int(a.size),
            "n_b": int(b.size),
            "note": "needs at least two trips with a mass for each driver",
        }
    r = stats.ttest_ind(a, b, equal_var=False)
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1)) if va + vb > 0 else None
    return {
        "t": float(r.statistic),
        "p_value": float(r.pvalue),
        "df": float(df) if df else None,
        "n_a": int(a.size),
        "n_b": int(b.size),
        "significant_5pct": bool(r.pvalue < 0.05),
        "note": "Welch (unequal variances) t-test on trip masses",
    }


def _hist_pdf(g: Mapping[str, Any], key: str, edges: np.ndarray, norm_key: str | None = None) -> list[float]:
    """PDF of histogram ``key``; with ``norm_key`` the density is relative to that histogram's total,
    so the area is the share of ``norm_key``'s samples (Figs 2-37/2-38: cruise given non-zero speed)."""
    c = np.asarray(g.get(key) or np.zeros(edges.size - 1), float)
    if norm_key is None:
        return ra.pdf(c.tolist(), edges)
    tot = float(np.sum(g.get(norm_key) or 0.0))
    return (c / (tot * np.diff(edges))).tolist() if tot > 0 else np.zeros_like(c).tolist()


#: what a not-measured figure lacks, by ``missing_n`` key of the aggregates (manager wording)
SIGNAL_WORDS = {
    "pedal": "accelerator pedal signal",
    "cruise": "cruise control signal",
    "brake": "brake switch signal",
    "fuel_rate": "fuel rate signal",
    "fuel": "fuel signal",
    "pto": "PTO signal",
    "engine_on": "engine speed or ignition signal",
    "engine_torque": "engine torque signal",
}


def figure(
    value: float | None,
    unit: str,
    status: FigureStatus = "measured",
    reason: str | None = None,
) -> dict[str, Any]:
    """One report figure (the ``Figure`` schema): a value with its unit and status; a ``None`` value is
    always ``missing`` with a reason, never 0."""
    if value is None or not np.isfinite(value):
        return {"value": None, "status": "missing", "reason": reason or "not measured", "unit": unit}
    return {"value": float(value), "status": status, "reason": reason, "unit": unit}


def _legacy(g: Mapping[str, Any]) -> bool:
    """Aggregates stored before signal coverage was recorded (every signal then counts as logged)."""
    return g.get("cov_s") is None


def _missing_reason(g: Mapping[str, Any], *keys: str) -> str | None:
    """``not measured: no <signal> on n of N trips`` for the first of ``keys`` some trip lacks."""
    n_trips = int(g.get("n_trips") or 0)
    miss = g.get("missing_n") or {}
    for k in keys:
        n = round(_f(miss.get(k)))
        if n:
            word = SIGNAL_WORDS.get(k, k)
            return f"no {word}" + (" on any trip" if n >= n_trips else f" on {n} of {n_trips} trips")
    return None


def _covered(g: Mapping[str, Any], key: str, default: float) -> float:
    """Time or distance over which signal ``key`` was logged (``cov_s``), ``default`` for legacy aggregates."""
    if _legacy(g):
        return default
    return _f((g.get("cov_s") or {}).get(key))


def _share(
    num: float | None, den: float, g: Mapping[str, Any], *keys: str, status: FigureStatus = "measured"
) -> dict[str, Any]:
    """``num / den`` as a share figure: missing (with the reason) when the signal was never logged; a
    partial coverage says over which trips it was measured."""
    if num is None or den <= 0:
        return figure(None, "fraction", reason=_missing_reason(g, *keys) or "no data")
    return figure(num / den, "fraction", status, _missing_reason(g, *keys))


def figures(g: Mapping[str, Any]) -> dict[str, Any]:
    """The report figures of merged aggregates ``g`` (SI units, shares as fractions), each a ``Figure``.

    A figure whose inputs no trip logged is ``missing`` (value ``None``, never 0) with the reason; a figure
    from some trips only is computed over those trips' time or distance (the reason says how many lack
    it); figures from an assumed mass are ``assumed``; idle time without a PTO signal is ``estimated``.
    """
    dist_m = _f(g.get("distance_m"))
    fuel = g.get("fuel_used_l")
    fuel_m = _f((g.get("cov_m") or {}).get("fuel")) if not _legacy(g) else dist_m
    tkm = _f(g.get("tonne_km"))
    n_assumed = int(g.get("n_mass_assumed_included") or 0)
    mass_status: FigureStatus = "assumed" if n_assumed else "measured"
    mass_reason = f"includes the nominal mass of {n_assumed} trips without a mass measurement" if n_assumed else None
    fuel_tkm = g.get("fuel_with_mass_l") if not _legacy(g) else fuel
    engine_on = _f(g.get("engine_on_s"))
    engine_cov = _covered(g, "engine_on", engine_on)
    moving = _f(g.get("moving_s"))
    sp = np.asarray(
        g.get("speed_pedal_nonzero_hist")
        or g.get("speed_pedal_hist")
        or np.zeros((ra.SPEED_EDGES_MPS.size - 1, ra.PEDAL_EDGES_PCT.size - 1)),
        float,
    )
    sp_tot = sp.sum()
    area = np.outer(np.diff(ra.SPEED_EDGES_MPS), np.diff(ra.PEDAL_EDGES_PCT))
    band_m = {b: _f((g.get("band_m") or {}).get(b)) for b in BANDS}
    band_tot = sum(band_m.values())
    cov_band = g.get("cov_band_m") or {}
    cruise_band = g.get("cruise_band_m")
    cruise_cov_m = {b: (_f(cov_band.get(f"cruise.{b}")) if not _legacy(g) else band_m[b]) for b in BANDS}
    # idle: stationary engine-on time less PTO / working time
    idle_s = g.get("idle_s")
    est = _f(g.get("idle_estimated_s"))
    unclassified = _f(g.get("idle_unclassified_s"))
    idle_status: FigureStatus = "estimated" if est > 0 else "measured"
    idle_reason = None
    if unclassified > 0:
        idle_reason = (
            "no PTO, fuel rate or engine torque signal on some trips: all their stationary engine time counts as idle"
        )
    elif est > 0:
        idle_reason = (
            "no PTO signal on some trips: their stationary engine time is split into idling and working "
            "(PTO/body equipment) by fuel rate and engine torque"
        )
    if idle_s is None or engine_cov <= 0:
        idle_s = None
        idle_reason = _missing_reason(g, "engine_on") or "no engine-on time"
    sb = g.get("state_b_s")
    sb_tot = sum(_f(v) for v in (sb or {}).values())
    sb_m = g.get("state_b_m")
    hp = g.get("high_pedal_high_speed_s")
    pedal_cov = _covered(g, "pedal", moving)
    cruise_cov = _covered(g, "cruise", moving)
    cruise_s = g.get("cruise_s") if not _legacy(g) else _f((sb or {}).get("cruise"))
    idle_fuel = g.get("idle_fuel_l")
    pto_s = g.get("pto_s")
    n_trips = int(g.get("n_trips") or 0)
    return {
        "n_trips": n_trips,
        "distance_km": figure(dist_m / 1000 if n_trips else None, "km", reason="no trips"),
        "driving_time_s": figure(moving if n_trips else None, "s", reason="no trips"),
        "engine_on_s": figure(engine_on if engine_cov > 0 else None, "s", reason=_missing_reason(g, "engine_on")),
        "duration_s": figure(_f(g.get("duration_s")) if n_trips else None, "s", reason="no trips"),
        "fuel_used_l": figure(
            float(fuel) if fuel is not None else None, "L", reason=_missing_reason(g, "fuel") or "no fuel signal"
        ),
        "l_per_100km": figure(
            float(fuel) / (fuel_m / 1e5) if fuel is not None and fuel_m > 0 else None,
            "L/100 km",
            reason=_missing_reason(g, "fuel") or "no fuel signal",
        ),
        "l_per_100tkm": figure(
            float(fuel_tkm) / (tkm / 100) if fuel_tkm is not None and tkm > 0 else None,
            "L/100 t·km",
            mass_status,
            mass_reason
            or ("no trip with both a fuel signal and a measured mass" if not tkm or fuel_tkm is None else None),
        ),
        "co2_kg": figure(
            float(fuel) * CO2_KG_PER_L if fuel is not None else None,
            "kg",
            reason=_missing_reason(g, "fuel") or "no fuel signal",
        ),
        "tonne_km": figure(tkm if tkm > 0 else None, "t·km", mass_status, mass_reason or "no measured mass"),
        "idle_s": figure(idle_s, "s", idle_status, idle_reason),
        "idle_share": figure(
            float(idle_s) / engine_on if idle_s is not None and engine_on > 0 else None,
            "fraction",
            idle_status,
            idle_reason,
        ),
        "idle_fuel_l": figure(
            idle_fuel if idle_s is not None else None,
            "L",
            idle_status,
            (idle_reason if idle_fuel is not None else _missing_reason(g, "fuel_rate")) or idle_reason,
        ),
        "pto_s": figure(pto_s, "s", reason=_missing_reason(g, "pto") or "no PTO signal"),
        "working_s": figure(
            g.get("working_s") if g.get("working_s") is not None and est > 0 else None,
            "s",
            "estimated",
            "stationary engine time classified as working (PTO/body equipment) from fuel rate and engine torque"
            if est > 0
            else "no trip without a PTO signal",
        ),
        "state_a_share": {
            k: figure(v, "fraction")
            for k, v in ra.shares(g.get("state_a_s") or dict.fromkeys(ra.STATES_A, 0.0)).items()
        }
        if n_trips
        else {k: figure(None, "fraction", reason="no trips") for k in ra.STATES_A},
        "state_b_share": {
            k: _share(_f((sb or {}).get(k)) if sb else None, sb_tot, g, "pedal", "brake", "cruise") for k in ra.STATES_B
        },
        "state_b_distance_share": {
            k: _share(
                _f((sb_m or {}).get(k)) if sb_m else None,
                sum(_f(v) for v in (sb_m or {}).values()),
                g,
                "pedal",
                "brake",
                "cruise",
            )
            for k in ra.STATES_B
        },
        "speed_pdf": _hist_pdf(g, "speed_hist", ra.SPEED_EDGES_MPS),
        "accel_pdf": _hist_pdf(g, "accel_hist", ra.ACCEL_EDGES_MPS2),
        "pedal_pdf": _hist_pdf(g, "pedal_hist", ra.PEDAL_EDGES_PCT)
        if g.get("pedal_hist") is not None or _legacy(g)
        else [],
        "speed_pedal_pdf": (sp / (sp_tot * area)).tolist() if sp_tot > 0 else [],
        "cruise_speed_pdf": _hist_pdf(g, "cruise_by_speed", ra.SPEED_EDGES_MPS, "speed_hist")
        if g.get("cruise_by_speed") is not None
        else [],
        "cruise_accel_pdf": _hist_pdf(g, "cruise_by_accel", ra.ACCEL_EDGES_MPS2, "accel_hist")
        if g.get("cruise_by_accel") is not None
        else [],
        "cruise_share_time": _share(cruise_s, cruise_cov, g, "cruise"),
        "cruise_share_by_band": {
            b: _share(_f(cruise_band.get(b)) if cruise_band is not None else None, cruise_cov_m[b], g, "cruise")
            for b in BANDS
        },
        "high_pedal_high_speed_share": _share(hp, pedal_cov, g, "pedal"),
        "harsh_accel_per_100km": figure(
            _f(g.get("harsh_accel")) / (dist_m / 1e5) if dist_m > 0 else None, "per 100 km", reason="no distance"
        ),
        "harsh_brake_per_100km": figure(
            _f(g.get("harsh_brake")) / (dist_m / 1e5) if dist_m > 0 else None, "per 100 km", reason="no distance"
        ),
        "band_distance_share": {
            b: figure(band_m[b] / band_tot if band_tot > 0 else None, "fraction", reason="no distance") for b in BANDS
        },
        "mass": mass_statistics(g.get("trip_masses_kg") or [])
        | {
            "status": mass_status if g.get("trip_masses_kg") else "missing",
            "n_assumed": n_assumed,
            "reason": mass_reason if g.get("trip_masses_kg") else "no measured mass (nominal masses are left out)",
        },
        "coverage": coverage(g),
    }


def coverage(g: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Share of the subject's driving time each signal was logged for (``Figure`` per signal)."""
    moving = _f(g.get("moving_s"))
    if _legacy(g) or not g.get("n_trips"):
        return {}
    cov = g.get("cov_s") or {}
    out = {
        k: _share(_f(cov.get(k)), moving, g, k)
        if _f(cov.get(k)) > 0
        else figure(None, "fraction", reason=_missing_reason(g, k))
        for k in ("pedal", "cruise", "brake", "fuel_rate")
    }
    n = int(g.get("n_trips") or 0)
    sig = g.get("signals") or {}
    out["pto"] = (
        figure(_f(sig.get("pto")) / n, "fraction of trips", reason=_missing_reason(g, "pto"))
        if _f(sig.get("pto")) > 0
        else figure(None, "fraction of trips", reason=_missing_reason(g, "pto"))
    )
    fm = _f((g.get("cov_m") or {}).get("fuel"))
    dist = _f(g.get("distance_m"))
    out["fuel"] = figure(
        fm / dist if fm > 0 and dist > 0 else None, "fraction of distance", reason=_missing_reason(g, "fuel")
    )
    return out


def fv(x: Any) -> float | None:
    """The value of a ``Figure`` dict (or a plain number)."""
    if isinstance(x, dict):
        v = x.get("value")
        return float(v) if v is not None else None
    return float(x) if x is not None else None


# ------------------------------------------------------------------------------------- fair comparison


def band_fuel_per_tkm(total: Mapping[str, Any]) -> dict[str, float]:
    """Fleet fuel per tonne-km in each speed band, ``k_b = Σ fuel_b / Σ (m·d)_b`` [L/(t·km)].

    Without fuel-rate data (no ``band_fuel_l``) every band gets the fleet's overall fuel per tonne-km.
    """
    tkm = {b: _f((total.get("band_tkm") or {}).get(b)) for b in BANDS}
    fuel = {b: _f((total.get("band_fuel_l") or {}).get(b)) for b in BANDS}
    overall = _f(total.get("fuel_used_l")) / sum(tkm.values()) if sum(tkm.values()) > 0 else 0.0
    if sum(fuel.values()) <= 0:
        return dict.fromkeys(BANDS, overall)
    return {b: (fuel[b] / tkm[b] if tkm[b] > 0 else overall) for b in BANDS}


def expected_fuel_l(g: Mapping[str, Any], k: Mapping[str, float]) -> float:
    """Fuel the fleet's average driving would use on ``g``'s work: ``Σ_b k_b (m·d)_b`` [L]."""
    return float(sum(k[b] * _f((g.get("band_tkm") or {}).get(b)) for b in BANDS))


def adjusted_l_per_100km(g: Mapping[str, Any], total: Mapping[str, Any], k: Mapping[str, float]) -> float | None:
    """Mass-and-route-adjusted L/100 km: the fleet's L/100 km × (actual/expected) / (fleet actual/expected)."""
    exp_d, exp_f = expected_fuel_l(g, k), expected_fuel_l(total, k)
    fuel_d, fuel_f = g.get("fuel_used_l"), _f(total.get("fuel_used_l"))
    dist_f = _f(total.get("distance_m")) if _legacy(total) else _f((total.get("cov_m") or {}).get("fuel"))
    if fuel_d is None or exp_d <= 0 or exp_f <= 0 or fuel_f <= 0 or dist_f <= 0:
        return None
    return float(fuel_f / (dist_f / 1e5) * (float(fuel_d) / exp_d) / (fuel_f / exp_f))


def adjusted_figure(g: Mapping[str, Any], total: Mapping[str, Any], k: Mapping[str, float]) -> dict[str, Any]:
    """:func:`adjusted_l_per_100km` as a ``Figure`` (``assumed`` when nominal masses were included)."""
    n_assumed = int(g.get("n_mass_assumed_included") or 0)
    value = adjusted_l_per_100km(g, total, k) if g.get("n_trips") else None
    reason = None
    if value is None:
        reason = _missing_reason(g, "fuel") or "needs trips with a fuel signal and a measured mass"
    elif n_assumed:
        reason = f"includes the nominal mass of {n_assumed} trips without a mass measurement"
    return figure(value, "L/100 km", "assumed" if n_assumed else "measured", reason)


def comparability(groups: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
    """How comparable the drivers' work was: spread of mean gross mass and of urban/motorway shares."""
    rows = []
    for gid, g in groups.items():
        fig = figures(g)
        rows.append((gid, fig["mass"]["mean_kg"], fig["band_distance_share"]))
    masses = [m for _, m, _ in rows if m is not None]
    urban = [v for _, _, s in rows if (v := fv(s["urban"])) is not None]
    motorway = [v for _, _, s in rows if (v := fv(s["motorway"])) is not None]
    mass_spread = (max(masses) - min(masses)) if masses else None
    urban_spread = (max(urban) - min(urban)) if urban else None
    mw_spread = (max(motorway) - min(motorway)) if motorway else None
    comparable = bool((mass_spread or 0.0) <= 3000.0 and (urban_spread or 0.0) <= 0.15 and (mw_spread or 0.0) <= 0.15)
    if not rows:
        return {
            "comparable": False,
            "mass_spread_kg": None,
            "urban_share_spread": None,
            "motorway_share_spread": None,
            "summary": "no drivers with trips in this period: nothing to compare",
        }
    text = (
        ("the drivers' work was comparable" if comparable else "the drivers' work differed")
        + (
            f": mean gross mass spread {mass_spread / 1000:.1f} t, urban share spread {100 * urban_spread:.0f} points, "
            f"motorway share spread {100 * mw_spread:.0f} points"
            if mass_spread is not None and urban_spread is not None and mw_spread is not None
            else ""
        )
        + "; the ranking uses the mass-and-route-adjusted fuel figure"
    )
    return {
        "comparable": comparable,
        "mass_spread_kg": mass_spread,
        "urban_share_spread": urban_spread,
        "motorway_share_spread": mw_spread,
        "summary": text,
    }


# -------------------------------------------------------------------------------------------- coaching


def _median(values: Iterable[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.median(v)) if v else None


def _cruise_cov_m(g: Mapping[str, Any], bands: Iterable[str] = CRUISE_BANDS) -> float:
    """Distance in ``bands`` driven with a cruise control signal logged [m]."""
    if _legacy(g):
        return _band(g, "band_m", bands)
    cov = g.get("cov_band_m") or {}
    return float(sum(_f(cov.get(f"cruise.{b}")) for b in bands))


def _cruise_share(g: Mapping[str, Any]) -> float | None:
    """Cruise share of rural and motorway distance, over the distance with a cruise signal (None: no signal)."""
    d = _cruise_cov_m(g)
    if g.get("cruise_band_m") is None or d <= 0:
        return None
    return _band(g, "cruise_band_m", CRUISE_BANDS) / d


def _hp_share(g: Mapping[str, Any]) -> float | None:
    """Share of driving time at full pedal at speed, over the time with a pedal signal (None: no signal)."""
    mv = _covered(g, "pedal", _f(g.get("moving_s")))
    hp = g.get("high_pedal_high_speed_s")
    return _f(hp) / mv if hp is not None and mv > 0 else None


def _idle_share(g: Mapping[str, Any]) -> float | None:
    """Idle (PTO/working time excluded) share of engine-on time (None: engine-on time not measured)."""
    on = _covered(g, "engine_on", _f(g.get("engine_on_s")))
    idle = g.get("idle_s")
    return _f(idle) / _f(g.get("engine_on_s")) if idle is not None and on > 0 else None


def findings(g: Mapping[str, Any], fleet: FleetPeriod) -> list[dict[str, Any]]:
    """Quantified coaching items for one driver's merged aggregates ``g`` against the fleet's drivers.

    Savings [L per 1,000 km of the driver's distance] come from the fleet's own data over the period.
    """
    dist_km = _f(g.get("distance_m")) / 1000
    if dist_km <= 0 or not fleet.by_driver:
        return []
    tot = fleet.total
    out: list[dict[str, Any]] = []
    per_1000 = 1000.0 / dist_km

    # cruise control on rural and motorway roads
    share, med = _cruise_share(g), _median(_cruise_share(d) for d in fleet.by_driver.values())
    if share is not None and med is not None and med - share >= CRUISE_GAP:
        saved = 0.0
        per_band = {}
        for b in CRUISE_BANDS:
            dm, cm = _cruise_cov_m(tot, (b,)), _f((tot.get("cruise_band_m") or {}).get(b))
            df, cf = _f((tot.get("band_fuel_l") or {}).get(b)), _f((tot.get("cruise_band_fuel_l") or {}).get(b))
            if cm > 0 and dm - cm > 0:
                f_cruise, f_manual = cf / cm, (df - cf) / (dm - cm)
                per_band[b] = {"fleet_l_per_100km_cruise": 1e5 * f_cruise, "fleet_l_per_100km_manual": 1e5 * f_manual}
                saved += max(f_manual - f_cruise, 0.0) * (med - share) * _cruise_cov_m(g, (b,))
        out.append(
            {
                "kind": "cruise_control",
                "status": "measured",
                "saving_l_per_1000km": saved * per_1000,
                "message": f"uses cruise control on {100 * share:.0f} % of rural and motorway distance vs "
                f"fleet median {100 * med:.0f} %",
                "evidence": {
                    "driver_share": share,
                    "fleet_median_share": med,
                    "per_band": per_band,
                    "method": "fleet fuel per km with vs without cruise in the same band, times the "
                    "distance the driver would move to cruise at the fleet median share",
                },
            }
        )

    # full pedal at high speed
    share, med = _hp_share(g), _median(_hp_share(d) for d in fleet.by_driver.values())
    if share is not None and med is not None and share - med >= HIGH_PEDAL_GAP:
        hp_m, hp_f = _f(tot.get("high_pedal_high_speed_m")), _f(tot.get("high_pedal_high_speed_fuel_l"))
        fast_m = _band(tot, "band_m", CRUISE_BANDS) - hp_m
        fast_f = _band(tot, "band_fuel_l", CRUISE_BANDS) - hp_f
        saved = 0.0
        ev: dict[str, Any] = {"driver_share": share, "fleet_median_share": med}
        if hp_m > 0 and fast_m > 0:
            f_hp, f_rest = hp_f / hp_m, fast_f / fast_m
            excess_m = _f(g.get("high_pedal_high_speed_m")) * (1.0 - med / share)
            saved = max(f_hp - f_rest, 0.0) * excess_m
            ev |= {
                "fleet_l_per_100km_high_pedal": 1e5 * f_hp,
                "fleet_l_per_100km_other_fast": 1e5 * f_rest,
                "excess_distance_km": excess_m / 1000,
            }
        ev["method"] = (
            "fleet fuel per km at pedal > 90 % above 72 km/h vs the rest of the fleet's driving above "
            "50 km/h, times the driver's excess high-pedal distance"
        )
        out.append(
            {
                "kind": "high_pedal",
                "saving_l_per_1000km": saved * per_1000,
                "status": "measured",
                "message": f"pedal above {ra.HIGH_PEDAL_PCT:.0f} % at speeds above {3.6 * ra.HIGH_SPEED_MPS:.0f} km/h "
                f"for {100 * share:.1f} % of driving time vs fleet median {100 * med:.1f} %",
                "evidence": ev,
            }
        )

    # idling
    share, med = _idle_share(g), _median(_idle_share(d) for d in fleet.by_driver.values())
    if share is not None and med is not None and share - med >= IDLE_GAP:
        idle_s = _covered(tot, "idle_fuel", _f(tot.get("idle_s")))
        idle_f = _f(tot.get("idle_fuel_l"))
        rate_lph = idle_f / idle_s * 3600 if idle_s > 0 else 0.0
        excess_s = (share - med) * _f(g.get("engine_on_s"))
        estimated = _f(g.get("idle_estimated_s")) > 0
        out.append(
            {
                "kind": "idling",
                "status": "estimated" if estimated else "measured",
                "saving_l_per_1000km": rate_lph * excess_s / 3600 * per_1000,
                "message": f"engine idling (stationary, no PTO work) {100 * share:.0f} % of engine time vs fleet "
                f"median {100 * med:.0f} %" + (" (estimated: no PTO signal on some trips)" if estimated else ""),
                "evidence": {
                    "driver_share": share,
                    "fleet_median_share": med,
                    "fleet_idle_rate_lph": rate_lph,
                    "excess_idle_s": excess_s,
                    "method": "fleet's measured idle fuel rate times the driver's idle time above the "
                    "fleet median share",
                },
            }
        )
    # harsh braking (a safety and wear item: no fuel saving is claimed)
    rate = _harsh_rate(g)
    med = _median(_harsh_rate(d) for d in fleet.by_driver.values())
    if rate is not None and med is not None and rate >= HARSH_BRAKE_MIN and rate - med >= HARSH_BRAKE_GAP:
        out.append(
            {
                "kind": "harsh_braking",
                "status": "measured",
                "saving_l_per_1000km": 0.0,
                "message": f"{rate:.1f} harsh brakings per 100 km vs fleet median {med:.1f}: look further ahead "
                "and ease off earlier",
                "evidence": {
                    "driver_per_100km": rate,
                    "fleet_median_per_100km": med,
                    "threshold_mps2": -ra.HARSH_BRAKE_MPS2,
                    "method": f"decelerations stronger than {-ra.HARSH_BRAKE_MPS2:g} m/s² for at least 0.5 s, per "
                    f"100 km; coached at ≥ {HARSH_BRAKE_MIN:g} per 100 km and ≥ {HARSH_BRAKE_GAP:g} above the fleet "
                    "median (safety and wear: no fuel saving is estimated)",
                },
            }
        )
    return sorted(out, key=lambda f: -f["saving_l_per_1000km"])


def _harsh_rate(g: Mapping[str, Any]) -> float | None:
    d = _f(g.get("distance_m"))
    return _f(g.get("harsh_brake")) / (d / 1e5) if d > 0 else None


# ----------------------------------------------------------------------------------------------- score


def speed_limit_kmh() -> float:
    from service.settings import get_settings

    return float(get_settings().report_speed_limit_kmh)


def score_inputs(g: Mapping[str, Any], limit_kmh: float) -> tuple[dict[str, float | None], dict[str, str], bool]:
    """The measured figures behind the driver score (:mod:`pipelines.fleet.driver_score`), why any is
    missing, and whether one is estimated."""
    fig = figures(g)
    sb = g.get("state_b_s")
    coast = brake = None
    if sb:
        coast, brake = _f(sb.get("coasting")), _f(sb.get("braking"))
    dist = _f(g.get("distance_m"))
    harsh = (_f(g.get("harsh_accel")) + _f(g.get("harsh_brake"))) / (dist / 1e5) if dist > 0 else None
    vals: dict[str, float | None] = {
        "coasting_vs_braking": coast / (coast + brake)
        if coast is not None and brake is not None and coast + brake > 0
        else None,
        "high_pedal_high_speed_share": fv(fig["high_pedal_high_speed_share"]),
        "cruise_share_non_urban": _cruise_share(g),
        "idle_share": fv(fig["idle_share"]),
        "harsh_per_100km": harsh,
        "overspeed_share": osp.overspeed_share(
            g["speed_hist_no_map"],
            _f(g.get("overspeed_map_n")),
            float(np.sum(g.get("speed_hist") or [0.0])),
            limit_kmh / 3.6,
            ra.SPEED_EDGES_MPS,
        )
        if g.get("speed_hist_no_map") is not None
        else ds.overspeed_share(g.get("speed_hist"), ra.SPEED_EDGES_MPS, limit_kmh / 3.6),
    }
    reasons = {
        "coasting_vs_braking": _missing_reason(g, "pedal", "brake", "cruise") or "no time off the pedal",
        "high_pedal_high_speed_share": fig["high_pedal_high_speed_share"]["reason"] or "not measured",
        "cruise_share_non_urban": _missing_reason(g, "cruise") or "no rural or motorway distance",
        "idle_share": fig["idle_share"]["reason"] or "not measured",
        "harsh_per_100km": "no distance",
        "overspeed_share": "no driving time",
    }
    return vals, reasons, fig["idle_share"]["status"] == "estimated"


def speed_limit_source(g: Mapping[str, Any], limit_kmh: float) -> dict[str, Any]:
    """Which limit the overspeed sub-score used: the OSM limit of the map-matched roads over the driving time
    on the fleet's map (:mod:`pipelines.fleet.overspeed`), the configured limit elsewhere."""
    moving = _f(g.get("moving_s"))
    on_map = _f(g.get("map_limit_s"))
    tagged = _f(g.get("map_limit_tagged_s"))
    share = on_map / moving if moving > 0 else None
    if not on_map:
        source = "configured"
        note = (
            f"configured limit {limit_kmh:g} km/h (setting report_speed_limit_kmh): no trip of the period was "
            "matched to an OSM map (the fleet's geofences import-osm, or HAULWISE_OSM_PATH)"
        )
    else:
        source = "osm_maxspeed" if share is not None and share >= 0.999 else "osm_maxspeed+configured"
        note = (
            f"OSM limits of the map-matched roads (+{osp.MAP_MARGIN_KMH:g} km/h margin) over "
            f"{100 * (share or 0):.0f} % of the driving time ({100 * tagged / on_map:.0f} % of it on roads with a "
            f"maxspeed tag, the rest at the road class's default); the configured {limit_kmh:g} km/h elsewhere"
        )
    return {
        "source": source,
        "osm_share": share,
        "osm_tagged_share": tagged / on_map if on_map > 0 else None,
        "configured_kmh": limit_kmh,
        "note": note,
    }


def difficulty_model(fp: FleetPeriod, limit_kmh: float) -> dd.DifficultyModel:
    """The fleet period's difficulty slopes (:func:`pipelines.fleet.difficulty.fit`), memoised with it."""
    return fp.cached(
        ("difficulty", limit_kmh),
        lambda: dd.fit([g for g in fp.by_driver.values() if g.get("n_trips")], limit_kmh / 3.6, ra.SPEED_EDGES_MPS),
    )


DIFFICULTY_UNITS = {"mass_t": "t", "urban_share": "fraction", "stops_per_km": "per km"}
DIFFICULTY_METHOD = (
    "each sub-score's figure minus its within-driver slope on the trip's gross mass, urban share of distance "
    "(speed < 50 km/h) and stops per km times the driver's difference from the fleet's mean of those, scored "
    "with the same best/worst values and weights (pipelines/fleet/difficulty.py)"
)


def difficulty_doc(
    g: Mapping[str, Any],
    vals: Mapping[str, float | None],
    sc: ds.Score,
    model: dd.DifficultyModel | None,
    limit_kmh: float,
) -> dict[str, Any]:
    """The ``DifficultyAdjustment`` document: the score of the driver's difficulty-adjusted figures, the
    inputs it used, or (value null) why there is no adjustment."""
    zbar = dd.mean_covariates(g)
    inputs = {
        c: figure(zbar[c] if zbar else None, DIFFICULTY_UNITS[c], reason="no trip with a measured mass")
        for c in dd.COVARIATES
    }
    doc: dict[str, Any] = {
        "inputs": inputs,
        "fleet_reference": {},
        "n_trips": int(g.get("difficulty_n") or 0),
        "fleet_n_trips": model.n_trips if model is not None else 0,
        "sub_scores": {},
        "method": DIFFICULTY_METHOD,
    }
    reason = None
    if model is None:
        reason = "no fleet model for the difficulty adjustment"
    elif model.reason:
        reason = model.reason
    elif sc.score is None:
        reason = "no measured sub-score"
    elif zbar is None:
        reason = "no trip of this driver has a measured mass (weighbridge or estimate): difficulty unknown"
    if reason is not None or model is None:
        doc["adjusted_score"] = figure(None, "points", reason=reason)
        doc["adjustment"] = figure(None, "points", reason=reason)
        return doc
    adj = dd.adjust(model, g, limit_kmh / 3.6, ra.SPEED_EDGES_MPS)
    ref = model.figures.get("harsh_per_100km")
    doc["fleet_reference"] = {c: float(ref.z_ref[j]) for j, c in enumerate(dd.COVARIATES)} if ref else {}
    adjusted = dict(vals)
    not_adjusted = []
    for spec in ds.SUB_SCORES:
        x = vals.get(spec.figure)
        if x is None or spec.name not in sc.sub_scores:
            continue
        a = adj.get(spec.figure)
        if a is None:
            not_adjusted.append(spec.name)
            continue
        adjusted[spec.figure] = x + a.delta
        fm = model.figures[spec.figure]
        doc["sub_scores"][spec.name] = {
            "input_adjustment": a.delta,
            "input_adjustment_se": a.se if np.isfinite(a.se) else None,
            "adjusted_input": x + a.delta,
            "adjusted_score": ds.sub_score(x + a.delta, spec.best, spec.worst),
            "coefficients": {c: float(fm.beta[j]) for j, c in enumerate(dd.COVARIATES)},
        }
    asc = ds.driver_score(adjusted).score
    why = f"not adjusted (too few trips): {', '.join(not_adjusted)}" if not_adjusted else None
    doc["adjusted_score"] = figure(asc, "points", "estimated", why)
    doc["adjustment"] = figure(
        asc - sc.score if asc is not None and sc.score is not None else None, "points", "estimated", why
    )
    return doc


def score_doc(
    g: Mapping[str, Any],
    prev: Mapping[str, Any] | None,
    limit_kmh: float,
    prev_period: Any,
    model: dd.DifficultyModel | None = None,
) -> dict[str, Any]:
    """The ``DriverScore`` document of merged aggregates ``g`` (and of the previous equal period ``prev``);
    ``model`` the period's difficulty slopes (:func:`difficulty_model`) for the adjusted score."""
    vals, reasons, est = score_inputs(g, limit_kmh) if g.get("n_trips") else ({}, {}, False)
    sc = ds.driver_score(vals, reasons)
    subs = {}
    for spec in ds.SUB_SCORES:
        if spec.name not in sc.sub_scores:
            continue
        status: FigureStatus = "estimated" if est and spec.name == "idling" else "measured"
        subs[spec.name] = {
            "score": figure(sc.sub_scores[spec.name], "points", status),
            "figure": spec.figure,
            "input": figure(
                sc.inputs[spec.figure], "per 100 km" if spec.figure == "harsh_per_100km" else "fraction", status
            ),
            "best": spec.best,
            "worst": spec.worst,
            "weight": spec.weight,
            "description": spec.description,
        }
    status_all: FigureStatus = "estimated" if est and "idling" in subs else "measured"
    reason = None
    if sc.left_out and sc.score is not None:
        reason = "left out (not measured): " + ", ".join(f"{k} ({v})" for k, v in sc.left_out.items())
    score = figure(sc.score, "points", status_all, reason if sc.score is not None else "no measured sub-score")
    change = figure(None, "points", reason="needs a period with both 'from' and 'to'")
    if prev_period is not None:
        prev_sc = ds.driver_score(score_inputs(prev, limit_kmh)[0]).score if prev and prev.get("n_trips") else None
        if sc.score is None or prev_sc is None:
            change = figure(None, "points", reason="no score in the previous period of equal length")
        else:
            change = figure(sc.score - prev_sc, "points", status_all)
    return {
        "score": score,
        "sub_scores": subs,
        "left_out": sc.left_out,
        "change": change,
        "previous_period": prev_period,
        "speed_limit_kmh": limit_kmh,
        "speed_limit_source": speed_limit_source(g, limit_kmh),
        "method": "weighted mean of the measured sub-scores, each linear between its best (100) and worst (0) "
        "value; sub-scores whose signal was not measured are left out and the weights renormalised",
        "difficulty": difficulty_doc(g, vals, sc, model, limit_kmh),
    }


def previous_period(
    session: Session, fp: FleetPeriod, include_assumed_mass: bool, version: Any = LOOKUP
) -> FleetPeriod | None:
    """The fleet's period of equal length just before ``fp`` (``None`` for an open period)."""
    if fp.from_s is None or fp.to_s is None:
        return None
    length = fp.to_s - fp.from_s
    return fleet_period(session, fp.fleet_id, fp.from_s - length, fp.from_s, include_assumed_mass, version)


def _prev_key(fp: FleetPeriod, prev: FleetPeriod | None) -> int:
    """A memo-key part for the previous period ``prev`` of ``fp``: its id, kept valid by holding a reference
    to it in ``fp``'s memo (a new trip in the previous period makes a new object, hence a new key)."""
    if prev is None:
        return 0
    fp.cached(("previous-period", id(prev)), lambda: prev)
    return id(prev)


def _period_doc(fp: FleetPeriod | None) -> dict[str, Any] | None:
    if fp is None:
        return None
    return {"from": _iso(fp.from_s), "to": _iso(fp.to_s), "from_s": fp.from_s, "to_s": fp.to_s}


# ---------------------------------------------------------------------------------------------- reports


def _authorised_stamps(
    session: Session, user: User, kind: SubjectKind, subject_id: int
) -> tuple[int, int | None, tuple[Any, ...]]:
    """The subject's fleet (404 unless the user may see it), the fleet's report data version and its
    geofence stamp, in one round trip (:func:`repository.report_stamps`). The fleet's time zone comes with
    them and is kept for :func:`fleet_time_zone` in the request's session (``session.info``), so a warm
    report costs no further statement."""
    memo = session.info.setdefault(_STAMPS, {})
    if (kind, subject_id) not in memo:  # read once per request (see caller_zone)
        memo[(kind, subject_id)] = repo.report_stamps(session, kind, subject_id)
    fleet_id, version, stamp, time_zone, _name = memo[(kind, subject_id)]
    check_fleet(user, fleet_id, f"{kind} {subject_id}")
    assert fleet_id is not None
    session.info.setdefault(_FLEET_TZ, {})[fleet_id] = time_zone
    return fleet_id, version, stamp


def _iso(t: float | None) -> str | None:
    return dt.datetime.fromtimestamp(t, dt.UTC).isoformat() if t is not None else None


def _local_period(from_s: float | None, to_s: float | None, time_zone: str | None) -> dict[str, Any]:
    """The period document: UTC bounds, and their local times in the fleet's ``time_zone``."""
    out: dict[str, Any] = {"from": _iso(from_s), "to": _iso(to_s), "from_s": from_s, "to_s": to_s}
    if time_zone is not None:
        from zoneinfo import ZoneInfo

        z = ZoneInfo(time_zone)
        out["time_zone"] = time_zone
        out["from_local"] = dt.datetime.fromtimestamp(from_s, z).isoformat() if from_s is not None else None
        out["to_local"] = dt.datetime.fromtimestamp(to_s, z).isoformat() if to_s is not None else None
    return out


#: ``session.info`` key: {fleet id: its time zone or None}, as read with the report stamps of this session
_FLEET_TZ = "haulwise.fleet_time_zone"
#: ``session.info`` key: {(kind, subject id): :func:`repository.report_stamps`} of this session (one request)
_STAMPS = "haulwise.report_stamps"


def caller_zone(
    session: Session, user: User, kind: SubjectKind | None = None, subject_id: int | None = None
) -> Callable[[], str]:
    """The caller's fleet's time zone, looked up only when called (a period given with no offset is read in
    it: ``2025-03-01`` is the fleet's local midnight); the setting ``trip_timezone`` for a caller of no fleet.

    With the request's subject (``kind``, ``subject_id``) the zone is read with the subject's report stamps
    (:func:`_authorised_stamps`, which the report reads anyway): a warm report then costs one statement for
    its data, not two. A subject the caller may not see is a 404 here already."""
    from service.settings import get_settings

    def zone() -> str:
        if user.fleet_id is None:
            return get_settings().trip_timezone
        if kind is not None and subject_id is not None:
            _authorised_stamps(session, user, kind, subject_id)
        return fleet_time_zone(session, user.fleet_id)

    return zone


def fleet_time_zone(session: Session, fleet_id: int) -> str:
    """The fleet's time zone (the setting ``trip_timezone`` when it has none); read with the report stamps
    where :func:`_authorised_stamps` ran in this session, else from the fleet row."""
    from service.admin import repository as admin_repo
    from service.settings import get_settings

    known = session.info.get(_FLEET_TZ, {})
    if fleet_id in known:
        return known[fleet_id] or get_settings().trip_timezone
    return admin_repo.fleet_time_zone(session, fleet_id, get_settings().trip_timezone)


def report(
    session: Session,
    user: User,
    kind: SubjectKind,
    subject_id: int,
    from_s: float | None,
    to_s: float | None,
    compare_to: int | None = None,
    include_assumed_mass: bool = False,
) -> dict[str, Any]:
    """The report of a driver, truck or fleet over ``[from_s, to_s)`` (the ``ReportPublic`` document).

    The returned document is shared (memoised on the cached period): do not modify it.
    """
    fp, name, version, stamp = _report_period(
        session, user, kind, subject_id, from_s, to_s, compare_to, include_assumed_mass
    )
    rb = _roundabouts(session, fp, kind, subject_id, name, stamp)
    prev = previous_period(session, fp, include_assumed_mass, version) if kind == "driver" else None
    limit = speed_limit_kmh()
    tz = fleet_time_zone(session, fp.fleet_id)
    return fp.cached(
        ("report", kind, subject_id, compare_to, stamp, _prev_key(fp, prev), limit, tz),
        lambda: report_doc(fp, kind, subject_id, name, compare_to, rb, prev, limit, tz),
    )


def _roundabouts(
    session: Session, fp: FleetPeriod, kind: SubjectKind, subject_id: int, name: str, stamp: tuple[Any, ...]
) -> Any:
    """The roundabout section, memoised with the period while the fleet's crossings and geofences are unchanged."""
    return fp.cached(
        ("roundabouts", kind, subject_id, stamp),
        lambda: roundabouts_section(session, fp, kind, subject_id, name),
    )


def report_json(
    session: Session,
    user: User,
    kind: SubjectKind,
    subject_id: int,
    from_s: float | None,
    to_s: float | None,
    compare_to: int | None = None,
    include_assumed_mass: bool = False,
) -> bytes:
    """:func:`report` validated against ``ReportPublic`` and serialised (memoised with the period)."""
    from service.reports.schemas import ReportPublic

    fp, name, version, stamp = _report_period(
        session, user, kind, subject_id, from_s, to_s, compare_to, include_assumed_mass
    )
    rb = _roundabouts(session, fp, kind, subject_id, name, stamp)
    prev = previous_period(session, fp, include_assumed_mass, version) if kind == "driver" else None
    limit = speed_limit_kmh()
    tz = fleet_time_zone(session, fp.fleet_id)
    key = ("report", kind, subject_id, compare_to, stamp, _prev_key(fp, prev), limit, tz)
    return fp.cached(
        ("report.json", *key[1:]),
        lambda: (
            ReportPublic.model_validate(
                fp.cached(key, lambda: report_doc(fp, kind, subject_id, name, compare_to, rb, prev, limit, tz))
            )
            .model_dump_json(by_alias=True)
            .encode()
        ),
    )


def _report_period(
    session: Session,
    user: User,
    kind: SubjectKind,
    subject_id: int,
    from_s: float | None,
    to_s: float | None,
    compare_to: int | None,
    include_assumed_mass: bool = False,
) -> tuple[FleetPeriod, str, int | None, tuple[Any, ...]]:
    """Check the period and access, and return the subject's fleet period, the subject's name, the fleet's
    report data version and its geofence stamp."""
    check_period(from_s, to_s)
    fleet_id, version, stamp = _authorised_stamps(session, user, kind, subject_id)
    if compare_to is not None:
        if kind != "driver":
            raise InsufficientData(
                "query parameter 'compare_to': only driver reports compare with another driver",
                details=[{"parameter": "compare_to", "reason": "driver reports only"}],
            )
        if repo.subject_fleet_id(session, "driver", compare_to) != fleet_id:
            raise NotFound(f"driver {compare_to} not found")
    fp = fleet_period(session, fleet_id, from_s, to_s, include_assumed_mass, version)
    name = session.info[_STAMPS][(kind, subject_id)][4]  # read with the stamps
    return fp, name, version, stamp


def roundabouts_section(
    session: Session, fp: FleetPeriod, kind: SubjectKind, subject_id: int, name: str
) -> dict[str, Any]:
    """The report's roundabout section, from the geofence summary (:func:`service.geofences.service.summary`)
    of the fleet's crossings in the period: every driver's row on each roundabout's most frequent route for a
    fleet report, the driver's own rows (compared with the route's reference driver) for a driver report."""
    from service.geofences.service import summary

    if kind == "truck":
        return {"available": False, "message": "roundabout results are per driver and fleet", "rows": []}
    doc = summary(session, fp.fleet_id, None, 1, fp.from_s, fp.to_s).model_dump(mode="json")
    rows = doc["rows"]
    if kind == "driver":
        rows = [r for r in rows if r["driver"] == name]
    if not rows:
        msg = NO_ROUNDABOUTS if kind == "fleet" or not doc["rows"] else f"{name} has no complete roundabout crossings"
        return {"available": False, "message": msg, "rows": []}
    return {"available": True, "message": None, "rows": rows}


def report_doc(
    fp: FleetPeriod,
    kind: SubjectKind,
    subject_id: int,
    name: str,
    compare_to: int | None = None,
    roundabouts: Mapping[str, Any] | None = None,
    previous: FleetPeriod | None = None,
    limit_kmh: float = 90.0,
    time_zone: str | None = None,
) -> dict[str, Any]:
    """The ``ReportPublic`` document of a subject of the fleet period ``fp`` (no database access)."""
    g = (
        {"driver": fp.by_driver, "truck": fp.by_truck}.get(kind, {}).get(subject_id, {})
        if kind != "fleet"
        else fp.total
    )
    g = g or {}
    fig = figures(g)
    k = fp.band_k or band_fuel_per_tkm(fp.total)
    has = bool(g.get("n_trips"))
    out: dict[str, Any] = {
        "subject": {"kind": kind, "id": subject_id, "name": name, "fleet_id": fp.fleet_id},
        "period": _local_period(fp.from_s, fp.to_s, time_zone),
        "has_data": has,
        "message": None if has else "no processed trips in this period",
        "figures": fig,
        "adjusted_l_per_100km": adjusted_figure(g, fp.total, k),
        "expected_fuel_l": expected_fuel_l(g, k) if has else None,
        "band_fuel_per_tkm": k,
        "edges": {
            "speed_mps": ra.SPEED_EDGES_MPS.tolist(),
            "accel_mps2": ra.ACCEL_EDGES_MPS2.tolist(),
            "pedal_pct": ra.PEDAL_EDGES_PCT.tolist(),
        },
        "findings": findings(g, fp) if kind == "driver" and has else [],
        "roundabouts": dict(roundabouts)
        if roundabouts is not None
        else {
            "available": False,
            "message": NO_ROUNDABOUTS,
            "rows": [],
        },
        "comparison": None,
    }
    if kind == "fleet":
        out["weekly"] = fp.weekly
    elif kind == "driver":
        out["weekly"] = fp.weekly_by_driver.get(subject_id, [])
        prev = previous.by_driver.get(subject_id) if previous is not None else None
        out["score"] = score_doc(g, prev, limit_kmh, _period_doc(previous), difficulty_model(fp, limit_kmh))
    if compare_to is not None:
        other = fp.by_driver.get(compare_to, {})
        out["comparison"] = {
            "driver_id": compare_to,
            "name": fp.drivers.get(compare_to, ""),
            "mass_welch_t_test": welch_t_test(g.get("trip_masses_kg") or [], other.get("trip_masses_kg") or []),
            "mass": mass_statistics(other.get("trip_masses_kg") or []),
        }
    return out


def ranking(
    session: Session,
    user: User,
    fleet_id: int,
    from_s: float | None,
    to_s: float | None,
    include_assumed_mass: bool = False,
    sort: RankingSort = "adjusted_fuel",
) -> dict[str, Any]:
    """The fleet's drivers ranked on mass-and-route-adjusted L/100 km (lowest first) or on the driver score
    (highest first), with the raw figures, the score and its change, and how comparable their work was."""
    fleet_id, version, _stamp = _authorised_stamps(session, user, "fleet", fleet_id)
    fp = fleet_period(session, fleet_id, from_s, to_s, include_assumed_mass, version)
    prev = previous_period(session, fp, include_assumed_mass, version)
    limit = speed_limit_kmh()
    tz = fleet_time_zone(session, fp.fleet_id)
    return fp.cached(("ranking", sort, _prev_key(fp, prev), limit, tz), lambda: ranking_doc(fp, prev, limit, sort, tz))


def ranking_json(
    session: Session,
    user: User,
    fleet_id: int,
    from_s: float | None,
    to_s: float | None,
    include_assumed_mass: bool = False,
    sort: RankingSort = "adjusted_fuel",
) -> bytes:
    """:func:`ranking` validated against ``RankingPublic`` and serialised (memoised with the period)."""
    from service.reports.schemas import RankingPublic

    fleet_id, version, _stamp = _authorised_stamps(session, user, "fleet", fleet_id)
    fp = fleet_period(session, fleet_id, from_s, to_s, include_assumed_mass, version)
    prev = previous_period(session, fp, include_assumed_mass, version)
    limit = speed_limit_kmh()
    tz = fleet_time_zone(session, fp.fleet_id)
    key = ("ranking", sort, _prev_key(fp, prev), limit, tz)
    return fp.cached(
        ("ranking.json", *key[1:]),
        lambda: (
            RankingPublic.model_validate(fp.cached(key, lambda: ranking_doc(fp, prev, limit, sort, tz)))
            .model_dump_json(by_alias=True)
            .encode()
        ),
    )


def ranking_doc(
    fp: FleetPeriod,
    previous: FleetPeriod | None = None,
    limit_kmh: float = 90.0,
    sort: RankingSort = "adjusted_fuel",
    time_zone: str | None = None,
) -> dict[str, Any]:
    """The ``RankingPublic`` document of the fleet period ``fp`` (no database access); ``previous`` is the
    period of equal length before it (for the score's change)."""
    fleet_id, from_s, to_s = fp.fleet_id, fp.from_s, fp.to_s
    k = fp.band_k or band_fuel_per_tkm(fp.total)
    model = difficulty_model(fp, limit_kmh)
    rows = []
    for did, g in fp.by_driver.items():
        if not g.get("n_trips"):
            continue
        fig = figures(g)
        rows.append(
            {
                "driver_id": did,
                "name": fp.drivers.get(did, ""),
                "n_trips": fig["n_trips"],
                "distance_km": fig["distance_km"],
                "fuel_used_l": fig["fuel_used_l"],
                "l_per_100km": fig["l_per_100km"],
                "l_per_100tkm": fig["l_per_100tkm"],
                "adjusted_l_per_100km": adjusted_figure(g, fp.total, k),
                "mean_mass_kg": figure(fig["mass"]["mean_kg"], "kg", fig["mass"]["status"], fig["mass"]["reason"]),
                "band_distance_share": fig["band_distance_share"],
                "idle_share": fig["idle_share"],
                "cruise_share_time": fig["cruise_share_time"],
                "high_pedal_high_speed_share": fig["high_pedal_high_speed_share"],
                "harsh_accel_per_100km": fig["harsh_accel_per_100km"],
                "harsh_brake_per_100km": fig["harsh_brake_per_100km"],
            }
        )
        sc = score_doc(
            g, previous.by_driver.get(did) if previous is not None else None, limit_kmh, _period_doc(previous), model
        )
        rows[-1] |= {
            "score": sc["score"],
            "adjusted_score": sc["difficulty"]["adjusted_score"],
            "score_change": sc["change"],
            "sub_scores": {k: v["score"] for k, v in sc["sub_scores"].items()},
        }
    if sort in ("score", "adjusted_score"):
        rows.sort(key=lambda r: (fv(r[sort]) is None, -(fv(r[sort]) or 0.0)))
    else:
        rows.sort(key=lambda r: (fv(r["adjusted_l_per_100km"]) is None, fv(r["adjusted_l_per_100km"]) or 0.0))
    for i, r in enumerate(rows):
        r["rank"] = i + 1
    total = figures(fp.total)
    return {
        "fleet_id": fleet_id,
        "period": _local_period(from_s, to_s, time_zone),
        "has_data": bool(rows),
        "message": None if rows else "no processed trips in this period",
        "fleet_l_per_100km": total["l_per_100km"],
        "band_fuel_per_tkm": k,
        "comparability": comparability({r["driver_id"]: fp.by_driver[r["driver_id"]] for r in rows}),
        "drivers": rows,
        "weekly": fp.weekly,
        "sort": sort,
        "previous_period": _period_doc(previous),
    }


def _export_row(fp: FleetPeriod, g: Mapping[str, Any], kind: str, sid: int | None, name: str) -> dict[str, Any]:
    """One wide-table row of a subject's merged aggregates: its figures, adjusted fuel and coaching."""
    k = fp.band_k or band_fuel_per_tkm(fp.total)
    fig = figures(g)
    mass = fig.pop("mass")
    row: dict[str, Any] = {
        "kind": kind,
        "id": "" if sid is None else sid,
        "name": name,
        "from": _iso(fp.from_s) or "",
        "to": _iso(fp.to_s) or "",
        "n_trips": fig.pop("n_trips"),
        "adjusted_l_per_100km": adjusted_figure(g, fp.total, k),
        "mean_mass_kg": figure(mass["mean_kg"], "kg", mass["status"], mass["reason"]),
    }
    row |= fig
    if kind == "driver" and g.get("n_trips"):
        row["coaching"] = "; ".join(f["message"] for f in findings(g, fp))
    return row


def report_rows(fp: FleetPeriod, kind: SubjectKind, subject_id: int, name: str) -> list[dict[str, Any]]:
    """The wide table of a report: one row for a driver or truck; for a fleet one row per driver with trips
    in the period and a last row for the fleet in total."""
    if kind == "driver":
        return [_export_row(fp, fp.by_driver.get(subject_id, {}), "driver", subject_id, name)]
    if kind == "truck":
        return [_export_row(fp, fp.by_truck.get(subject_id, {}), "truck", subject_id, name)]
    rows = [
        _export_row(fp, g, "driver", did, fp.drivers.get(did, ""))
        for did, g in sorted(fp.by_driver.items())
        if g.get("n_trips")
    ]
    return [*rows, _export_row(fp, fp.total, "fleet", subject_id, name or "fleet total")]


def report_export(
    session: Session,
    user: User,
    kind: SubjectKind,
    subject_id: int,
    from_s: float | None,
    to_s: float | None,
    fmt: str,
    include_assumed_mass: bool = False,
) -> tuple[bytes, str]:
    """The report as a wide CSV or XLSX table (:func:`report_rows`): ``(body, media type)``."""
    from service.tables import export

    fp, name, _v, _stamp = _report_period(session, user, kind, subject_id, from_s, to_s, None, include_assumed_mass)
    return export(report_rows(fp, kind, subject_id, name), fmt, f"{kind} report")


def ranking_rows(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The ranking as a wide table: one row per driver, in rank order."""
    return [dict(r) for r in doc["drivers"]]


def chart(
    session: Session,
    user: User,
    driver_id: int,
    name: str,
    fmt: Literal["png", "svg"],
    from_s: float | None,
    to_s: float | None,
) -> bytes:
    """A figure of the driver's report rendered as PNG or SVG (see :mod:`service.reports.charts`)."""
    from service.reports import charts

    doc = report(session, user, "driver", driver_id, from_s, to_s)
    return charts.render(name, doc, fmt)


def me(session: Session, user: User) -> dict[str, Any]:
    """The token's role and fleet with the fleet's drivers and trucks (empty lists for a global admin)."""
    fid = user.fleet_id
    drivers = repo.fleet_drivers(session, fid) if fid is not None else []
    trucks = repo.fleet_trucks(session, fid) if fid is not None else []
    return {
        "role": user.role.value,
        "fleet_id": fid,
        "drivers": [{"id": i, "name": n} for i, n in drivers],
        "trucks": [{"id": i, "name": n} for i, n in trucks],
    }
