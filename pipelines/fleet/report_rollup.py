"""Mergeable report parts: the per-driver-per-day rollup behind fast reports (issue 15 item 8).

A *part* is what a report needs from a set of trips of one driver and truck: their merged aggregates
(:func:`pipelines.fleet.report_aggregates.merge_groups` of the trips' :func:`with_band_tonne_km`
aggregates), the trip masses (mass statistics and the t-test need each trip's mass), the weekly fuel-trend
sums and, per trip with band fuel and tonne-km, the four numbers the fleet's band fuel model is fitted on.
Parts add: the part of a month is the sum of its days' parts, and a report built from parts has the same
figures as one built from the trips (up to the order of floating-point additions).
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any
from zoneinfo import ZoneInfo

import numpy as np

from pipelines.fleet import report_aggregates as ra

BANDS = tuple(ra.SPEED_BANDS_MPS)
#: the driver fingerprint of a trip, as :func:`service.reports.repository.trip_id_stamp` sums it
STAMP_MOD = 1000003


def _f(x: Any) -> float:
    return float(x) if x is not None else 0.0


def with_band_tonne_km(agg: Mapping[str, Any], include_assumed_mass: bool = False) -> dict[str, Any]:
    """A trip's aggregates plus ``band_tkm`` (tonne-km per speed band, from the trip mass), mergeable.

    A trip whose mass is only assumed (the nominal mass: no weighbridge, no estimate) has no mass, no
    tonne-km and no per-tonne-km fuel unless ``include_assumed_mass`` (then ``n_mass_assumed_included``
    counts it and those figures are marked ``assumed``)."""
    out = dict(agg)
    if agg.get("mass_assumed"):
        if include_assumed_mass:
            out["n_mass_assumed_included"] = 1
            out["fuel_with_mass_l"] = agg.get("fuel_used_l")
        else:
            out["mass_kg"] = None
            out["tonne_km"] = None
    m = out.get("mass_kg") if agg.get("fuel_used_l") is not None else None  # the work whose fuel was measured
    bm = agg.get("band_m") or {}
    out["band_tkm"] = {b: (_f(m) / 1000.0 * _f(bm.get(b)) / 1000.0 if m is not None else 0.0) for b in BANDS}
    return out


def local_date(t_s: float, time_zone: str = "UTC") -> dt.date:
    """The calendar date of epoch ``t_s`` in the IANA ``time_zone`` (the fleet's: its report days and weeks)."""
    return dt.datetime.fromtimestamp(t_s, ZoneInfo(time_zone)).date()


def week_of(start_s: float, time_zone: str = "UTC") -> str:
    """Monday (local to ``time_zone``) of the week a trip starting at ``start_s`` belongs to, ISO date."""
    d = local_date(start_s, time_zone)
    return (d - dt.timedelta(days=d.weekday())).isoformat()


def day_of(start_s: float, time_zone: str = "UTC") -> str:
    """The day (local to ``time_zone``) of ``start_s``, ISO date."""
    return local_date(start_s, time_zone).isoformat()


@dataclass
class Part:
    """Report inputs of a set of trips of one driver (``None``: unattributed) and truck.

    ``agg`` merged aggregates without ``trip_masses_kg``/``n_trips``; ``masses`` the trips' masses
    [kg]; ``weeks`` week → [distance m, fuel L, trips, distance with fuel m, trips with fuel];
    ``fit`` the :func:`fit_stats` of the trips with band fuel and tonne-km (empty: none);
    ``n_rows``/``id_sum``/``drv_sum`` the count and id fingerprints of the trips (processed trips, empty ones
    included)."""

    driver_id: int | None
    truck_id: int
    agg: dict[str, Any] = field(default_factory=dict)
    n_trips: int = 0
    masses: list[float] = field(default_factory=list)
    weeks: dict[str, list[float]] = field(default_factory=dict)
    fit: list[float] = field(default_factory=list)
    n_rows: int = 0
    id_sum: int = 0
    drv_sum: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"agg": self.agg, "n_trips": self.n_trips, "masses": self.masses, "weeks": self.weeks, "fit": self.fit}

    def encode(self) -> tuple[dict[str, Any], bytes]:
        """The part as stored in a rollup row: a small JSON document (the aggregates' layout, the masses,
        weeks and fit) and the aggregates' numbers as little-endian float64 bytes (:func:`encode_agg`)."""
        layout, values = encode_agg(self.agg)
        doc = {"layout": layout, "n_trips": self.n_trips, "masses": self.masses, "weeks": self.weeks, "fit": self.fit}
        return doc, values

    @classmethod
    def from_json(
        cls,
        driver_id: int | None,
        truck_id: int,
        d: Mapping[str, Any],
        n_rows: int,
        id_sum: int,
        drv_sum: int,
        values: bytes | None = None,
    ) -> Part:
        """A stored part: :meth:`encode`'s document and bytes, or (``values`` ``None``) a document of
        :meth:`to_json` (rows written before the binary layout)."""
        return cls(
            driver_id,
            truck_id,
            decode_agg(d["layout"], values) if values is not None else dict(d.get("agg") or {}),
            int(d.get("n_trips") or 0),
            [float(x) for x in d.get("masses") or []],
            {k: [float(x) for x in v] for k, v in (d.get("weeks") or {}).items()},
            [float(x) for x in d.get("fit") or []],
            n_rows,
            id_sum,
            drv_sum,
        )


def encode_agg(agg: Mapping[str, Any]) -> tuple[list[list[Any]], bytes]:
    """Merged aggregates as ``(layout, float64 bytes)``: the numbers (scalars, the values of flat dicts of
    floats, float arrays such as the 35 × 50 speed–pedal histogram) go to one little-endian float64 array
    in key order; ``layout`` says per key how to read them back (``f`` float, ``i`` int, ``d`` dict with
    its keys, ``a`` array with its shape, ``n`` null) or, for anything else, holds the value itself
    (``j``). Decoding (:func:`decode_agg`) is a ``numpy.frombuffer`` instead of parsing ≈ 50 kB of JSON."""
    layout: list[list[Any]] = []
    chunks: list[np.ndarray] = []
    for k in sorted(agg):
        v = agg[k]
        if v is None:
            layout.append([k, "n"])
        elif isinstance(v, bool):
            layout.append([k, "j", v])
        elif isinstance(v, int):
            layout.append([k, "i"])
            chunks.append(np.asarray([v], "<f8"))
        elif isinstance(v, float):
            layout.append([k, "f"])
            chunks.append(np.asarray([v], "<f8"))
        elif isinstance(v, dict) and all(type(x) is float for x in v.values()):
            layout.append([k, "d", list(v)])
            chunks.append(np.asarray(list(v.values()), "<f8"))
        elif isinstance(v, list | np.ndarray) and len(v) and np.asarray(v).dtype == np.float64:
            a = np.asarray(v, "<f8")
            layout.append([k, "a", list(a.shape)])
            chunks.append(a.ravel())
        else:
            layout.append([k, "j", v])
    values = np.concatenate(chunks) if chunks else np.zeros(0, "<f8")
    return layout, values.astype("<f8", copy=False).tobytes()


def decode_agg(layout: Sequence[Sequence[Any]], values: bytes) -> dict[str, Any]:
    """:func:`encode_agg`'s aggregates back; arrays come back as (read-only) float64 ``numpy`` arrays, which
    :func:`~pipelines.fleet.report_aggregates.merge_groups` takes like lists."""
    x = np.frombuffer(values, "<f8")
    out: dict[str, Any] = {}
    o = 0
    for item in layout:
        k, kind = item[0], item[1]
        if kind == "n":
            out[k] = None
        elif kind == "j":
            out[k] = item[2]
        elif kind == "f":
            out[k] = float(x[o])
            o += 1
        elif kind == "i":
            out[k] = int(x[o])
            o += 1
        elif kind == "d":
            keys = item[2]
            out[k] = dict(zip(keys, x[o : o + len(keys)].tolist(), strict=True))
            o += len(keys)
        else:
            shape = tuple(item[2])
            n = math.prod(shape)
            out[k] = x[o : o + n].reshape(shape)
            o += n
    if o != x.size:
        raise ValueError(f"rollup values: {x.size} numbers for a layout of {o}")
    return out


def trip_part(
    trip_id: int,
    driver_id: int | None,
    truck_id: int,
    start_s: float,
    aggregates: Mapping[str, Any],
    include_assumed_mass: bool = False,
    time_zone: str = "UTC",
) -> Part:
    """The part of one processed trip (a trip without samples counts in ``n_rows`` only); its fuel-trend week
    is the local week of ``time_zone``."""
    g = with_band_tonne_km(aggregates or {}, include_assumed_mass)
    p = Part(
        driver_id,
        truck_id,
        agg=g,
        n_rows=1,
        id_sum=int(trip_id),
        drv_sum=int(trip_id) * int(driver_id or 0) % STAMP_MOD,
    )
    if not g.get("n_samples"):
        p.agg = {}
        return p
    p.n_trips = 1
    if g.get("mass_kg") is not None:
        p.masses = [float(g["mass_kg"])]
    fuel = g.get("fuel_used_l")
    p.weeks = {
        week_of(start_s, time_zone): [
            _f(g.get("distance_m")),
            _f(fuel),
            1.0,
            _f(g.get("distance_m")) if fuel is not None else 0.0,
            1.0 if fuel is not None else 0.0,
        ]
    }
    band_fuel = sum(_f(v) for v in (g.get("band_fuel_l") or {}).values())
    tkm = [_f((g.get("band_tkm") or {}).get(b)) for b in BANDS]
    if band_fuel > 0 and sum(tkm) > 0:
        p.fit = fit_stats(np.asarray([tkm]), np.asarray([sum(_f((g.get("band_fuel_l") or {}).get(b)) for b in BANDS)]))
    return p


def fit_stats(x: np.ndarray, fuel: np.ndarray) -> list[float]:
    """Sufficient statistics of trips for :func:`fit_band_fuel_model_gram`: [n, Σx (B), Σ x·fuel (B), Σ x xᵀ (B²)]."""
    return [float(len(fuel)), *x.sum(axis=0).tolist(), *(x.T @ fuel).tolist(), *(x.T @ x).ravel().tolist()]


def _nnls_gram(a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``argmin_{k >= 0} ||X k - f||²`` from ``a = XᵀX`` and ``c = Xᵀf`` (``c`` lies in the range of ``a``)."""
    from scipy.optimize import nnls

    lam, v = np.linalg.eigh(a)
    keep = lam > max(float(lam.max()), 0.0) * 1e-13
    if not keep.any():
        return np.zeros(a.shape[0])
    r = np.sqrt(lam[keep])
    return np.asarray(nnls(r[:, None] * v[:, keep].T, (v[:, keep].T @ c) / r)[0])


def fit_band_fuel_model_gram(
    stats: np.ndarray, *, max_iter: int = 200, tol: float = 1e-12
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pipelines.fleet.report_aggregates.fit_band_fuel_model` from per-group sufficient statistics
    (:func:`fit_stats` rows, one per group): the same alternating least squares, each NNLS step solved from
    ``Σ_g e_g² X_gᵀX_g`` and ``Σ_g e_g X_gᵀf_g`` (the least-squares objective depends on the trips only
    through them), so the result equals the per-trip fit up to rounding.

    Returns ``k`` (B,) and ``e`` (n_groups,)."""
    st = np.asarray(stats, float)
    n_b = math.isqrt(st.shape[1]) - 1  # 1 + B + B + B² = (B + 1)² columns
    xs, xf = st[:, 1 : 1 + n_b], st[:, 1 + n_b : 1 + 2 * n_b]
    xx = st[:, 1 + 2 * n_b :].reshape(-1, n_b, n_b)
    e = np.ones(st.shape[0])
    if st[:, 0].sum() == 0 or xs.sum() <= 0:
        return np.zeros(n_b), e
    w = xs.sum(axis=1)

    def solve(e: np.ndarray) -> np.ndarray:
        return _nnls_gram(np.einsum("g,gij->ij", e * e, xx), e @ xf)

    for _ in range(max_iter):
        k = solve(e)
        num, den = xf @ k, np.einsum("gij,i,j->g", xx, k, k)
        e, done = ra.efficiency_update(num, den, w, e, tol)
        if done:
            break
    return solve(e), e


def combine(parts: Sequence[Part], groups: Mapping[Any, Sequence[int]]) -> dict[Any, Part]:
    """The sum of ``parts[i]`` for ``i`` in each group (one vectorised merge of the aggregates).

    A group's ``agg`` equals ``merge_groups`` over the trips behind its parts; its driver/truck are the
    first part's (callers group parts of one driver and truck, or use only the sums)."""
    merged = ra.merge_groups([p.agg for p in parts], {k: np.asarray(v, np.int64) for k, v in groups.items()})
    out: dict[Any, Part] = {}
    for k, idx in groups.items():
        ps = [parts[i] for i in idx]
        agg = dict(merged[k])
        agg.pop("trip_masses_kg", None)
        agg.pop("n_trips", None)
        weeks: dict[str, list[float]] = {}
        for p in ps:
            for w, v in p.weeks.items():
                acc = weeks.setdefault(w, [0.0] * 5)
                for j in range(5):
                    acc[j] += v[j]
        out[k] = Part(
            ps[0].driver_id if ps else None,
            ps[0].truck_id if ps else 0,
            agg if any(p.n_trips for p in ps) else {},
            sum(p.n_trips for p in ps),
            [m for p in ps for m in p.masses],
            weeks,
            _sum_fit([p.fit for p in ps]),
            sum(p.n_rows for p in ps),
            sum(p.id_sum for p in ps),
            sum(p.drv_sum for p in ps),
        )
    return out


def _sum_fit(fits: list[list[float]]) -> list[float]:
    rows = [f for f in fits if f]
    return np.sum(np.asarray(rows, float), axis=0).tolist() if rows else []


def merged_aggregates(p: Part) -> dict[str, Any]:
    """``p``'s aggregates in the form of :func:`~pipelines.fleet.report_aggregates.merge_groups` output."""
    if not p.n_trips:
        return {"trip_masses_kg": [], "n_trips": 0}
    return {**p.agg, "trip_masses_kg": list(p.masses), "n_trips": p.n_trips}
