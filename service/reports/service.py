"""Driver, truck and fleet reports from persisted per-trip aggregates (thesis §2.3.4, Figs 2-30…2-38).

A report over a period is the merge (:func:`pipelines.fleet.report_aggregates.merge`) of the period's
trip aggregates, so it is fast and consistent with the trip results. The fleet's period is loaded
once and merged per driver, per truck and in total (:class:`FleetPeriod`); it is cached under a
fingerprint of the period's trip results (:func:`repository.period_stamp`), so a rerun, a new trip
or a driver re-assignment is visible on the next request.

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

from pipelines.fleet import report_aggregates as ra
from service.deps import User, check_fleet
from service.errors import InsufficientData, NotFound
from service.params import check_period
from service.reports import repository as repo

SubjectKind = Literal["driver", "truck", "fleet"]
#: tank-to-wheel CO2 of diesel [kg/L] (EN 16258:2012 Table A.1, 2.67 kg CO2e per litre)
CO2_KG_PER_L = 2.67
MASS_EDGES_KG = np.arange(20_000.0, 50_001.0, 500.0)  # Fig 2-30 bins (0.5 t)
BANDS = tuple(ra.SPEED_BANDS_MPS)
CRUISE_BANDS = ("rural", "motorway")  # where cruise control applies
#: a driver is coached on an item only when behind the fleet median by at least this much
CRUISE_GAP, HIGH_PEDAL_GAP, IDLE_GAP = 0.05, 0.005, 0.02
NO_ROUNDABOUTS = "no roundabout analysis yet: the geofence crossing analysis (issue 6) has not produced results"


def _f(x: Any) -> float:
    return float(x) if x is not None else 0.0


def _band(g: Mapping[str, Any], key: str, bands: Iterable[str] = BANDS) -> float:
    d = g.get(key) or {}
    return float(sum(_f(d.get(b)) for b in bands))


def with_band_tonne_km(agg: Mapping[str, Any]) -> dict[str, Any]:
    """A trip's aggregates plus ``band_tkm`` (tonne-km per speed band, from the trip mass), mergeable."""
    out = dict(agg)
    m = agg.get("mass_kg")
    bm = agg.get("band_m") or {}
    out["band_tkm"] = {b: (_f(m) / 1000.0 * _f(bm.get(b)) / 1000.0 if m is not None else 0.0) for b in BANDS}
    return out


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


def _week(start_s: float) -> str:
    d = dt.datetime.fromtimestamp(start_s, dt.UTC).date()
    return (d - dt.timedelta(days=d.weekday())).isoformat()


def build_fleet_period(
    fleet_id: int,
    rows: list[repo.TripAggregateRow],
    drivers: Mapping[int, str],
    trucks: Mapping[int, str],
    from_s: float | None,
    to_s: float | None,
) -> FleetPeriod:
    """Merge the period's trip aggregates per driver, per truck, in total and per week (fuel trend)."""
    aggs = [with_band_tonne_km(r.aggregates) for r in rows]
    weeks: dict[int | None, dict[str, list[float]]] = {}
    for r, g in zip(rows, aggs, strict=True):
        if g.get("n_samples"):
            for who in {None, r.driver_id}:
                w = weeks.setdefault(who, {}).setdefault(_week(r.start_s), [0.0, 0.0, 0.0])
                w[0] += _f(g.get("distance_m"))
                w[1] += _f(g.get("fuel_used_l"))
                w[2] += 1

    def table(d: Mapping[str, list[float]]) -> list[dict[str, Any]]:
        return [
            {
                "week": k,
                "distance_km": v[0] / 1000,
                "fuel_used_l": v[1],
                "n_trips": int(v[2]),
                "l_per_100km": (v[1] / (v[0] / 1e5) if v[0] > 0 else None),
            }
            for k, v in sorted(d.items())
        ]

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
        table(weeks.get(None, {})),
        dict(drivers),
        dict(trucks),
        {k: table(v) for k, v in weeks.items() if k is not None},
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
        if g.get("n_samples") and sum(_f(v) for v in (g.get("band_fuel_l") or {}).values()) > 0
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


def fleet_period(session: Session, fleet_id: int, from_s: float | None, to_s: float | None) -> FleetPeriod:
    """The fleet's period, from the cache when the period's trip results have not changed."""
    key = (
        fleet_id,
        from_s,
        to_s,
        session.get_bind().engine.url.render_as_string(),
        *repo.period_stamp(session, fleet_id, from_s, to_s),
    )
    hit = PERIOD_CACHE.get(key)
    if hit is not None:
        return hit
    fp = build_fleet_period(
        fleet_id,
        repo.period_rows(session, fleet_id, from_s, to_s),
        dict(repo.fleet_drivers(session, fleet_id)),
        dict(repo.fleet_trucks(session, fleet_id)),
        from_s,
        to_s,
    )
    PERIOD_CACHE.put(key, fp)
    return fp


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


def figures(g: Mapping[str, Any]) -> dict[str, Any]:
    """The report figures of merged aggregates ``g`` (SI units, shares as fractions)."""
    dist_m = _f(g.get("distance_m"))
    fuel = g.get("fuel_used_l")
    tkm = _f(g.get("tonne_km"))
    engine_on = _f(g.get("engine_on_s"))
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
    cruise_m = {b: _f((g.get("cruise_band_m") or {}).get(b)) for b in BANDS}
    return {
        "distance_km": dist_m / 1000,
        "driving_time_s": moving,
        "engine_on_s": engine_on,
        "duration_s": _f(g.get("duration_s")),
        "fuel_used_l": float(fuel) if fuel is not None else None,
        "l_per_100km": float(fuel) / (dist_m / 1e5) if fuel is not None and dist_m > 0 else None,
        "l_per_100tkm": float(fuel) / (tkm / 100) if fuel is not None and tkm > 0 else None,
        "co2_kg": float(fuel) * CO2_KG_PER_L if fuel is not None else None,
        "tonne_km": tkm,
        "idle_s": _f(g.get("idle_s")),
        "idle_share": _f(g.get("idle_s")) / engine_on if engine_on > 0 else 0.0,
        "idle_fuel_l": g.get("idle_fuel_l"),
        "state_a_share": ra.shares(g.get("state_a_s") or dict.fromkeys(ra.STATES_A, 0.0)),
        "state_b_share": ra.shares(g.get("state_b_s") or dict.fromkeys(ra.STATES_B, 0.0)),
        "speed_pdf": _hist_pdf(g, "speed_hist", ra.SPEED_EDGES_MPS),
        "accel_pdf": _hist_pdf(g, "accel_hist", ra.ACCEL_EDGES_MPS2),
        "pedal_pdf": _hist_pdf(g, "pedal_hist", ra.PEDAL_EDGES_PCT),
        "speed_pedal_pdf": (sp / (sp_tot * area)).tolist() if sp_tot > 0 else sp.tolist(),
        "cruise_speed_pdf": _hist_pdf(g, "cruise_by_speed", ra.SPEED_EDGES_MPS, "speed_hist"),
        "cruise_accel_pdf": _hist_pdf(g, "cruise_by_accel", ra.ACCEL_EDGES_MPS2, "accel_hist"),
        "cruise_share_time": _f((g.get("state_b_s") or {}).get("cruise")) / moving if moving > 0 else 0.0,
        "cruise_share_by_band": {b: (cruise_m[b] / band_m[b] if band_m[b] > 0 else None) for b in BANDS},
        "high_pedal_high_speed_share": _f(g.get("high_pedal_high_speed_s")) / moving if moving > 0 else 0.0,
        "harsh_accel_per_100km": _f(g.get("harsh_accel")) / (dist_m / 1e5) if dist_m > 0 else None,
        "harsh_brake_per_100km": _f(g.get("harsh_brake")) / (dist_m / 1e5) if dist_m > 0 else None,
        "band_distance_share": {b: (band_m[b] / band_tot if band_tot > 0 else 0.0) for b in BANDS},
        "mass": mass_statistics(g.get("trip_masses_kg") or []),
        "n_trips": int(g.get("n_trips") or 0),
    }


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
    fuel_d, fuel_f, dist_f = g.get("fuel_used_l"), _f(total.get("fuel_used_l")), _f(total.get("distance_m"))
    if fuel_d is None or exp_d <= 0 or exp_f <= 0 or fuel_f <= 0 or dist_f <= 0:
        return None
    return float(fuel_f / (dist_f / 1e5) * (float(fuel_d) / exp_d) / (fuel_f / exp_f))


def comparability(groups: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
    """How comparable the drivers' work was: spread of mean gross mass and of urban/motorway shares."""
    rows = []
    for gid, g in groups.items():
        fig = figures(g)
        rows.append((gid, fig["mass"]["mean_kg"], fig["band_distance_share"]))
    masses = [m for _, m, _ in rows if m is not None]
    urban = [s["urban"] for _, _, s in rows]
    motorway = [s["motorway"] for _, _, s in rows]
    mass_spread = (max(masses) - min(masses)) if masses else None
    urban_spread = (max(urban) - min(urban)) if urban else None
    mw_spread = (max(motorway) - min(motorway)) if motorway else None
    comparable = bool((mass_spread or 0.0) <= 3000.0 and (urban_spread or 0.0) <= 0.15 and (mw_spread or 0.0) <= 0.15)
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


def _cruise_share(g: Mapping[str, Any]) -> float | None:
    d = _band(g, "band_m", CRUISE_BANDS)
    return _band(g, "cruise_band_m", CRUISE_BANDS) / d if d > 0 else None


def _hp_share(g: Mapping[str, Any]) -> float | None:
    mv = _f(g.get("moving_s"))
    return _f(g.get("high_pedal_high_speed_s")) / mv if mv > 0 else None


def _idle_share(g: Mapping[str, Any]) -> float | None:
    on = _f(g.get("engine_on_s"))
    return _f(g.get("idle_s")) / on if on > 0 else None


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
            dm, cm = _f((tot.get("band_m") or {}).get(b)), _f((tot.get("cruise_band_m") or {}).get(b))
            df, cf = _f((tot.get("band_fuel_l") or {}).get(b)), _f((tot.get("cruise_band_fuel_l") or {}).get(b))
            if cm > 0 and dm - cm > 0:
                f_cruise, f_manual = cf / cm, (df - cf) / (dm - cm)
                per_band[b] = {"fleet_l_per_100km_cruise": 1e5 * f_cruise, "fleet_l_per_100km_manual": 1e5 * f_manual}
                saved += max(f_manual - f_cruise, 0.0) * (med - share) * _f((g.get("band_m") or {}).get(b))
        out.append(
            {
                "kind": "cruise_control",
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
            "fleet fuel per km at pedal > 90 % above 20 m/s vs the rest of the fleet's driving above "
            "50 km/h, times the driver's excess high-pedal distance"
        )
        out.append(
            {
                "kind": "high_pedal",
                "saving_l_per_1000km": saved * per_1000,
                "message": f"pedal above {ra.HIGH_PEDAL_PCT:.0f} % at speeds above {ra.HIGH_SPEED_MPS:.0f} m/s "
                f"for {100 * share:.1f} % of driving time vs fleet median {100 * med:.1f} %",
                "evidence": ev,
            }
        )

    # idling
    share, med = _idle_share(g), _median(_idle_share(d) for d in fleet.by_driver.values())
    if share is not None and med is not None and share - med >= IDLE_GAP:
        idle_s, idle_f = _f(tot.get("idle_s")), _f(tot.get("idle_fuel_l"))
        rate_lph = idle_f / idle_s * 3600 if idle_s > 0 else 0.0
        excess_s = (share - med) * _f(g.get("engine_on_s"))
        out.append(
            {
                "kind": "idling",
                "saving_l_per_1000km": rate_lph * excess_s / 3600 * per_1000,
                "message": f"stationary with engine on {100 * share:.0f} % of engine time vs fleet median "
                f"{100 * med:.0f} %",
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
    return sorted(out, key=lambda f: -f["saving_l_per_1000km"])


# ---------------------------------------------------------------------------------------------- reports


def _authorised_fleet(session: Session, user: User, kind: SubjectKind, subject_id: int) -> int:
    fleet_id = repo.subject_fleet_id(session, kind, subject_id)
    check_fleet(user, fleet_id, f"{kind} {subject_id}")
    assert fleet_id is not None
    return fleet_id


def _iso(t: float | None) -> str | None:
    return dt.datetime.fromtimestamp(t, dt.UTC).isoformat() if t is not None else None


def report(
    session: Session,
    user: User,
    kind: SubjectKind,
    subject_id: int,
    from_s: float | None,
    to_s: float | None,
    compare_to: int | None = None,
) -> dict[str, Any]:
    """The report of a driver, truck or fleet over ``[from_s, to_s)`` (the ``ReportPublic`` document).

    The returned document is shared (memoised on the cached period): do not modify it.
    """
    fp, name = _report_period(session, user, kind, subject_id, from_s, to_s, compare_to)
    return fp.cached(
        ("report", kind, subject_id, compare_to),
        lambda: report_doc(fp, kind, subject_id, name, compare_to),
    )


def report_json(
    session: Session,
    user: User,
    kind: SubjectKind,
    subject_id: int,
    from_s: float | None,
    to_s: float | None,
    compare_to: int | None = None,
) -> bytes:
    """:func:`report` validated against ``ReportPublic`` and serialised (memoised with the period)."""
    from service.reports.schemas import ReportPublic

    fp, name = _report_period(session, user, kind, subject_id, from_s, to_s, compare_to)
    return fp.cached(
        ("report.json", kind, subject_id, compare_to),
        lambda: (
            ReportPublic.model_validate(
                fp.cached(
                    ("report", kind, subject_id, compare_to), lambda: report_doc(fp, kind, subject_id, name, compare_to)
                )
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
) -> tuple[FleetPeriod, str]:
    """Check the period and access, and return the subject's fleet period and the subject's name."""
    check_period(from_s, to_s)
    fleet_id = _authorised_fleet(session, user, kind, subject_id)
    if compare_to is not None:
        if kind != "driver":
            raise InsufficientData(
                "query parameter 'compare_to': only driver reports compare with another driver",
                details=[{"parameter": "compare_to", "reason": "driver reports only"}],
            )
        if repo.subject_fleet_id(session, "driver", compare_to) != fleet_id:
            raise NotFound(f"driver {compare_to} not found")
    fp = fleet_period(session, fleet_id, from_s, to_s)
    names = {"driver": fp.drivers, "truck": fp.trucks}.get(kind, {})
    name = names.get(subject_id) if kind != "fleet" else None
    return fp, name if name is not None else repo.subject_name(session, kind, subject_id)


def report_doc(
    fp: FleetPeriod, kind: SubjectKind, subject_id: int, name: str, compare_to: int | None = None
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
        "period": {"from": _iso(fp.from_s), "to": _iso(fp.to_s), "from_s": fp.from_s, "to_s": fp.to_s},
        "has_data": has,
        "message": None if has else "no processed trips in this period",
        "figures": fig,
        "adjusted_l_per_100km": adjusted_l_per_100km(g, fp.total, k) if has else None,
        "expected_fuel_l": expected_fuel_l(g, k) if has else None,
        "band_fuel_per_tkm": k,
        "edges": {
            "speed_mps": ra.SPEED_EDGES_MPS.tolist(),
            "accel_mps2": ra.ACCEL_EDGES_MPS2.tolist(),
            "pedal_pct": ra.PEDAL_EDGES_PCT.tolist(),
        },
        "findings": findings(g, fp) if kind == "driver" and has else [],
        "roundabouts": {"available": False, "message": NO_ROUNDABOUTS, "rows": []},
        "comparison": None,
    }
    if kind == "fleet":
        out["weekly"] = fp.weekly
    elif kind == "driver":
        out["weekly"] = fp.weekly_by_driver.get(subject_id, [])
    if compare_to is not None:
        other = fp.by_driver.get(compare_to, {})
        out["comparison"] = {
            "driver_id": compare_to,
            "name": fp.drivers.get(compare_to, ""),
            "mass_welch_t_test": welch_t_test(g.get("trip_masses_kg") or [], other.get("trip_masses_kg") or []),
            "mass": mass_statistics(other.get("trip_masses_kg") or []),
        }
    return out


def ranking(session: Session, user: User, fleet_id: int, from_s: float | None, to_s: float | None) -> dict[str, Any]:
    """The fleet's drivers ranked on mass-and-route-adjusted L/100 km (lowest first), with the raw figures
    and how comparable their work was."""
    fleet_id = _authorised_fleet(session, user, "fleet", fleet_id)
    fp = fleet_period(session, fleet_id, from_s, to_s)
    return fp.cached(("ranking",), lambda: ranking_doc(fp))


def ranking_json(session: Session, user: User, fleet_id: int, from_s: float | None, to_s: float | None) -> bytes:
    """:func:`ranking` validated against ``RankingPublic`` and serialised (memoised with the period)."""
    from service.reports.schemas import RankingPublic

    fleet_id = _authorised_fleet(session, user, "fleet", fleet_id)
    fp = fleet_period(session, fleet_id, from_s, to_s)
    return fp.cached(
        ("ranking.json",),
        lambda: (
            RankingPublic.model_validate(fp.cached(("ranking",), lambda: ranking_doc(fp)))
            .model_dump_json(by_alias=True)
            .encode()
        ),
    )


def ranking_doc(fp: FleetPeriod) -> dict[str, Any]:
    """The ``RankingPublic`` document of the fleet period ``fp`` (no database access)."""
    fleet_id, from_s, to_s = fp.fleet_id, fp.from_s, fp.to_s
    k = fp.band_k or band_fuel_per_tkm(fp.total)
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
                "adjusted_l_per_100km": adjusted_l_per_100km(g, fp.total, k),
                "mean_mass_kg": fig["mass"]["mean_kg"],
                "band_distance_share": fig["band_distance_share"],
                "idle_share": fig["idle_share"],
                "cruise_share_time": fig["cruise_share_time"],
                "high_pedal_high_speed_share": fig["high_pedal_high_speed_share"],
                "harsh_brake_per_100km": fig["harsh_brake_per_100km"],
            }
        )
    rows.sort(key=lambda r: (r["adjusted_l_per_100km"] is None, r["adjusted_l_per_100km"] or 0.0))
    for i, r in enumerate(rows):
        r["rank"] = i + 1
    total = figures(fp.total)
    return {
        "fleet_id": fleet_id,
        "period": {"from": _iso(from_s), "to": _iso(to_s), "from_s": from_s, "to_s": to_s},
        "has_data": bool(rows),
        "message": None if rows else "no processed trips in this period",
        "fleet_l_per_100km": total["l_per_100km"],
        "band_fuel_per_tkm": k,
        "comparability": comparability({r["driver_id"]: fp.by_driver[r["driver_id"]] for r in rows}),
        "drivers": rows,
        "weekly": fp.weekly,
    }


def report_csv(doc: Mapping[str, Any]) -> str:
    """Flat ``section,key,value`` CSV of a report: scalars, shares, findings, and every PDF bin."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["section", "key", "value"])
    s = doc["subject"]
    w.writerows(
        [
            ["subject", "kind", s["kind"]],
            ["subject", "id", s["id"]],
            ["subject", "name", s["name"]],
            ["period", "from", doc["period"]["from"] or ""],
            ["period", "to", doc["period"]["to"] or ""],
            ["report", "has_data", doc["has_data"]],
            ["report", "adjusted_l_per_100km", doc["adjusted_l_per_100km"]],
        ]
    )
    fig = doc["figures"]
    for key, val in fig.items():
        if isinstance(val, dict) and key != "mass":
            w.writerows([[key, k2, v2] for k2, v2 in val.items()])
        elif key == "mass":
            w.writerows([["mass", k2, v2] for k2, v2 in val.items() if not isinstance(v2, list)])
        elif isinstance(val, list):
            edges = {
                "speed_pdf": "speed_mps",
                "cruise_speed_pdf": "speed_mps",
                "accel_pdf": "accel_mps2",
                "cruise_accel_pdf": "accel_mps2",
                "pedal_pdf": "pedal_pct",
            }.get(key)
            if edges:
                e = doc["edges"][edges]
                w.writerows([[key, f"{e[i]:g}..{e[i + 1]:g}", v] for i, v in enumerate(val)])
        else:
            w.writerow(["figures", key, "" if val is None else val])
    for f in doc["findings"]:
        w.writerow(["finding", f["kind"], f"{f['message']} (saving {f['saving_l_per_1000km']:.1f} L/1000 km)"])
    return buf.getvalue()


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
