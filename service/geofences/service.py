"""Geofences, crossings and roundabout analysis (issue 6; thesis §2.3.2–2.3.3, Table 2-7).

Geofences are stored as GeoJSON (:func:`pipelines.fleet.geofences.geofence_to_geojson`). When a trip's
pipeline runs, its 20 Hz frame is matched against the fleet's active geofences and every pass is stored
with its traces (distance, speed, Group A/B, cruise, fuel, traction force, gear), so per-route
comparisons and the Table 2-7 summary are computed from stored passes without re-running pipelines.
Creating a geofence re-queues the fleet's trips so past passes are matched too.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

import msgpack
import numpy as np
import pandas as pd
from sqlalchemy.orm import Session

from pipelines import columns as C
from pipelines.fleet import geofences as gf
from pipelines.fleet.crossings import build_index
from pipelines.fleet.roundabouts import (
    Pass,
    RoundaboutInputError,
    compare_route,
    extract_passes,
    most_frequent_route,
)
from pipelines.jsonsafe import json_clean
from service.errors import Conflict, NotFound, Unprocessable
from service.geofences import repository as repo
from service.geofences.schemas import (
    CrossingLog,
    CrossingPublic,
    GeofencePublic,
    ImportReport,
    ProposeReport,
    RouteComparison,
    SummaryPublic,
    SummaryRow,
)
from service.models import Crossing, GeofenceRow, Trip
from service.results import repository as results_repo
from service.roadmaps import service as roadmaps

PASS_ARRAYS = ("t_s", "distance_m", "speed_mps", "fuel_l", "traction_force_n")


# ----------------------------------------------------------------------------------------------- storage


def to_row(
    fleet_id: int, g: gf.Geofence, *, source: str, status: str = "active", info: dict[str, Any] | None = None
) -> GeofenceRow:
    return GeofenceRow(
        fleet_id=fleet_id,
        key=g.geofence_id,
        name=g.name,
        source=source,
        status=status,
        lat_deg=g.centre_lat_deg,
        lon_deg=g.centre_lon_deg,
        geojson=gf.geofence_to_geojson(g),
        info=info or {},
    )


def from_row(r: GeofenceRow) -> gf.Geofence:
    return gf.geofence_from_geojson(r.geojson)


def geofence_public(r: GeofenceRow, n_crossings: int | None = None) -> GeofencePublic:
    g = from_row(r)
    return GeofencePublic(
        id=r.id,
        key=r.key,
        name=r.name,
        source=r.source,  # type: ignore[arg-type]
        status=r.status,  # type: ignore[arg-type]
        lat_deg=r.lat_deg,
        lon_deg=r.lon_deg,
        entries=[x.name for x in g.entries],
        exits=[x.name for x in g.exits],
        info=r.info,
        n_crossings=n_crossings,
        geojson=r.geojson,
    )


def create_geofence(session: Session, fleet_id: int, doc: Any, *, source: str = "manual") -> GeofencePublic:
    """Validate GeoJSON (422 naming the problem: malformed, self-intersecting, gate outside), store it and
    queue the fleet's processed trips so their past passes are matched."""
    try:
        g = gf.geofence_from_geojson(doc)
    except gf.GeofenceError as exc:
        raise Unprocessable(f"geofence: {exc}") from None
    if repo.key_exists(session, fleet_id, g.geofence_id):
        raise Conflict(f"geofence {g.geofence_id!r} already exists in this fleet")
    row = to_row(fleet_id, g, source=source)
    session.add(row)
    session.flush()
    requeue_fleet_trips(session, fleet_id, [g])
    session.commit()
    return geofence_public(row, 0)


def import_osm(session: Session, fleet_id: int, path: str) -> ImportReport:
    """Every ``junction=roundabout`` ring of an OSM extract, with its arms, as an active geofence."""
    from pathlib import Path

    if not Path(path).is_file():
        raise Unprocessable(f"osm: {path!r} is not a readable file")
    try:
        fences = gf.geofences_from_osm(path)
    except (gf.GeofenceError, RuntimeError, OSError) as exc:  # osmium raises RuntimeError for unreadable input
        raise Unprocessable(f"osm: {path!r} is not a readable OSM extract ({exc})") from None
    road_map = roadmaps.store_fleet_map(session, fleet_id, path)
    existing = repo.fleet_keys(session, fleet_id)
    added = [g for g in fences if g.geofence_id not in existing]
    for g in added:
        session.add(to_row(fleet_id, g, source="osm", info={"osm_way_ids": list(g.osm_way_ids)}))
    session.flush()
    requeued, warning = 0, None
    if added:
        requeued = requeue_fleet_trips(session, fleet_id, added)
        warning = far_from_fleet_warning(session, fleet_id, added)
    if road_map is None:
        big = f"{path!r} is larger than {roadmaps.MAX_MAP_BYTES / 2**20:g} MiB: not kept as the fleet's road map"
        warning = f"{warning}; {big}" if warning else big
    session.commit()
    return ImportReport(
        found=len(fences),
        added=len(added),
        skipped_existing=len(fences) - len(added),
        trips_requeued=requeued,
        warning=warning,
        road_map=road_map,
    )


#: how far [deg] (≈ 200 m) a trip's GPS extent may lie from a geofence and still be re-matched against it
NEAR_MARGIN_DEG = 0.002


def _box(g: gf.Geofence) -> tuple[float, float, float, float]:
    lon0, lat0, lon1, lat1 = g.border.bounds  # border coordinates are (lon, lat)
    m = NEAR_MARGIN_DEG
    return lat0 - m, lon0 - m, lat1 + m, lon1 + m


def _overlaps(a: list[float], b: tuple[float, float, float, float]) -> bool:
    return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]


def requeue_fleet_trips(session: Session, fleet_id: int, near: Sequence[gf.Geofence] | None = None) -> int:
    """Queue the pipeline of the fleet's processed trips so they are matched against new geofences: only the
    trips whose GPS extent comes within :data:`NEAR_MARGIN_DEG` of one of ``near`` (every trip when ``near``
    is None; a trip whose extent is unknown — results from before trips carried it — is queued)."""
    from service.ingest.service import enqueue_pipeline

    boxes = [_box(g) for g in near] if near is not None else None
    ids = [
        t
        for t, ext in results_repo.fleet_result_extents(session, fleet_id)
        if boxes is None or ext is None or any(_overlaps(ext, b) for b in boxes)
    ]
    for trip_id in ids:
        enqueue_pipeline(session, trip_id, fleet_id, settle_s=0.0)
    return len(ids)


def far_from_fleet_warning(session: Session, fleet_id: int, fences: Sequence[gf.Geofence]) -> str | None:
    """A warning when the fleet has trips with a known extent and none of them passes near any of ``fences``
    (e.g. Monaco's roundabouts imported for a fleet that drives in Kent)."""
    known = [ext for _, ext in results_repo.fleet_result_extents(session, fleet_id) if ext is not None]
    if not known or not fences:
        return None
    boxes = [_box(g) for g in fences]
    if any(_overlaps(ext, b) for ext in known for b in boxes):
        return None
    lat = (min(b[0] for b in boxes), max(b[2] for b in boxes))
    lon = (min(b[1] for b in boxes), max(b[3] for b in boxes))
    tlat = (min(e[0] for e in known), max(e[2] for e in known))
    tlon = (min(e[1] for e in known), max(e[3] for e in known))
    return (
        f"none of the fleet's {len(known)} processed trips passes near these {len(fences)} geofences "
        f"(geofences lat {lat[0]:.3f}…{lat[1]:.3f}, lon {lon[0]:.3f}…{lon[1]:.3f}; trips lat {tlat[0]:.3f}…"
        f"{tlat[1]:.3f}, lon {tlon[0]:.3f}…{tlon[1]:.3f}): is this extract of the region the fleet drives in?"
    )


def list_geofences(session: Session, fleet_id: int | None, status: str | None = None) -> list[GeofencePublic]:
    counts = repo.crossing_counts(session)
    return [geofence_public(r, counts.get(r.id, 0)) for r in repo.list_geofences(session, fleet_id, status)]


def get_geofence(session: Session, geofence_id: int, fleet_id: int | None) -> GeofenceRow:
    r = repo.get_geofence(session, geofence_id)
    if r is None or (fleet_id is not None and r.fleet_id != fleet_id):
        raise NotFound(f"geofence {geofence_id} not found")
    return r


def show_geofence(session: Session, geofence_id: int, fleet_id: int | None) -> GeofencePublic:
    return geofence_public(get_geofence(session, geofence_id, fleet_id))


def accept_proposal(session: Session, geofence_id: int, fleet_id: int | None) -> GeofencePublic:
    r = get_geofence(session, geofence_id, fleet_id)
    if r.status != "proposed":
        raise Unprocessable(f"geofence {geofence_id} is {r.status}, not a proposal")
    r.status = "active"
    requeue_fleet_trips(session, r.fleet_id, [gf.geofence_from_geojson(r.geojson)])
    session.commit()
    return geofence_public(r, 0)


# ---------------------------------------------------------------------------------------------- matching


def _pack(p: Pass) -> bytes:
    d: dict[str, Any] = {k: np.ascontiguousarray(getattr(p, k), "<f8").tobytes() for k in PASS_ARRAYS}
    d["gear"] = np.ascontiguousarray(p.gear, "<i2").tobytes()
    d["cruise"] = np.ascontiguousarray(p.cruise, "u1").tobytes()
    d["state_a"] = [str(x) for x in p.state_a]
    d["state_b"] = [str(x) for x in p.state_b]
    return msgpack.packb(d, use_bin_type=True)


def _unpack(c: Crossing, key: str, driver: str) -> Pass:
    d = msgpack.unpackb(c.pass_data, raw=False)
    arr = {k: np.frombuffer(d[k], "<f8").astype(float) for k in PASS_ARRAYS}
    return Pass(
        key,
        c.entry_gate or "",
        c.exit_gate or "",
        driver,
        str(c.trip_id),
        arr["t_s"],
        arr["distance_m"],
        arr["speed_mps"],
        np.asarray(d["state_a"], dtype=object),
        np.asarray(d["state_b"], dtype=object),
        np.frombuffer(d["cruise"], "u1").astype(bool),
        arr["fuel_l"],
        arr["traction_force_n"],
        np.frombuffer(d["gear"], "<i2").astype(np.int64),
    )


def match_trip(session: Session, trip: Trip, frame: pd.DataFrame, mass_kg: float | None) -> int:
    """Replace the trip's crossings by matching its frame against the fleet's active geofences."""
    repo.delete_trip_crossings(session, trip.id)
    rows = repo.active_geofences(session, trip.fleet_id)
    if not rows or C.LAT_DEG not in frame or not np.isfinite(frame[C.LAT_DEG].to_numpy(float)).any():
        return 0
    by_key = {r.key: r for r in rows}
    index = build_index([from_row(r) for r in rows])
    found = index.match_frame(frame, trip_id=str(trip.id), driver=str(trip.driver_id))
    if found.empty:
        return 0
    frames = {str(trip.id): frame}
    n = 0
    for k, r in enumerate(found.itertuples(index=False)):
        g = by_key[str(r.geofence_id)]
        p = extract_passes(found.iloc[[k]], frames, complete_only=False)[0] if bool(r.complete) else None
        session.add(
            Crossing(
                fleet_id=trip.fleet_id,
                geofence_id=g.id,
                trip_id=trip.id,
                driver_id=trip.driver_id,
                truck_id=trip.truck_id,
                t_enter_s=float(r.entry_t_s),
                t_exit_s=float(r.exit_t_s),
                entry_gate=_s(getattr(r, "entry_gate", None)),
                exit_gate=_s(getattr(r, "exit_gate", None)),
                entry_lat_deg=_f(getattr(r, "entry_lat_deg", None)),
                entry_lon_deg=_f(getattr(r, "entry_lon_deg", None)),
                exit_lat_deg=_f(getattr(r, "exit_lat_deg", None)),
                exit_lon_deg=_f(getattr(r, "exit_lon_deg", None)),
                complete=bool(r.complete),
                mass_kg=mass_kg,
                time_s=p.time_s if p else None,
                length_m=p.length_m if p else None,
                fuel_l=_f(p.fuel_used_l) if p else None,
                cruise_share=_f(p.cruise_distance_share) if p else None,
                pass_data=_pack(p) if p else None,
            )
        )
        n += 1
    return n


def _f(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


def _s(x: Any) -> str | None:
    return None if x is None or (isinstance(x, float) and not np.isfinite(x)) else str(x)


# ---------------------------------------------------------------------------------------------- analysis


def crossing_log(session: Session, geofence_id: int, fleet_id: int | None, limit: int = 1000) -> CrossingLog:
    g = get_geofence(session, geofence_id, fleet_id)
    out = [CrossingPublic.model_validate(c) for c in repo.crossings(session, g.id, limit)]
    reason = None if out else "no crossings yet: no processed trip of this fleet passed through the border"
    return CrossingLog(geofence_id=g.id, name=g.name, n=len(out), crossings=out, reason=reason)


def _driver_names(session: Session, ids: set[int | None]) -> dict[int | None, str]:
    names = repo.driver_names(session, ids)
    return {i: names.get(i, f"driver {i}") if i else f"driver {i}" for i in ids}


def _passes(
    session: Session,
    g: GeofenceRow,
    entry: str | None = None,
    exit_: str | None = None,
    driver_ids: Sequence[int] | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
) -> tuple[list[Pass], dict[int | None, str]]:
    rows = repo.complete_passes(session, g.id, entry, exit_, driver_ids, from_s, to_s)
    names = _driver_names(session, {c.driver_id for c in rows})
    return [_unpack(c, g.key, names[c.driver_id]) for c in rows], names


def _route_doc(cmp: Any) -> RouteComparison:
    drivers = []
    for d in cmp.drivers:
        p = d.typical
        drivers.append(
            {
                "driver": d.driver,
                "n_passes": d.n_passes,
                "typical_trip_id": p.trip_id,
                "typical_score": d.typical_score,
                "fuel_typical_l": d.fuel_typical_l,
                "time_typical_s": d.time_typical_s,
                "cruise_pct_typical": d.cruise_pct_typical,
                "fuel_mean_l": d.fuel_mean_l,
                "fuel_ci_l": list(d.fuel_ci_l),
                "time_mean_s": d.time_mean_s,
                "cruise_pct_mean": d.cruise_pct_mean,
                "cruise_pct_ci": list(d.cruise_pct_ci),
                "typical_pass": {
                    "distance_m": p.distance_m.tolist(),
                    "speed_mps": p.speed_mps.tolist(),
                    "fuel_l": p.fuel_l.tolist(),
                    "state_a": [str(x) for x in p.state_a],
                    "state_b": [str(x) for x in p.state_b],
                    "gear": p.gear.tolist(),
                    "traction_force_n": p.traction_force_n.tolist(),
                },
            }
        )
    return RouteComparison.model_validate(
        json_clean(
            {
                "geofence": cmp.geofence_id,
                "entry": cmp.entry_gate,
                "exit": cmp.exit_gate,
                "reference_driver": cmp.reference_driver,
                "drivers": drivers,
                "fuel_diff_pct": dict(cmp.fuel_diff_pct),
                "time_diff_pct": dict(cmp.time_diff_pct),
                "fuel_mean_diff_pct": dict(cmp.fuel_mean_diff_pct),
                "fuel_mean_diff_ci_pct": {k: list(v) for k, v in cmp.fuel_mean_diff_ci_pct.items()},
            }
        )
    )


def _comparison(
    session: Session, geofence_id: int, entry: str, exit_: str, fleet_id: int | None, driver_ids: Sequence[int] | None
) -> tuple[GeofenceRow, Any]:
    g = get_geofence(session, geofence_id, fleet_id)
    gate_names = {x.name for x in from_row(g).gates}
    for name, v in (("entry", entry), ("exit", exit_)):
        if v not in gate_names:
            raise NotFound(f"{name} gate {v!r} not found in geofence {geofence_id}; gates: {sorted(gate_names)}")
    passes, _ = _passes(session, g, entry, exit_, driver_ids)
    if not passes:
        return g, None
    try:
        return g, compare_route(passes)
    except RoundaboutInputError as exc:
        raise Unprocessable(f"route: {exc}") from None


def route_comparison(
    session: Session,
    geofence_id: int,
    entry: str,
    exit_: str,
    fleet_id: int | None,
    driver_ids: Sequence[int] | None = None,
) -> RouteComparison:
    """The thesis's per-route comparison (most typical pass per driver, Figs 2-25…2-29)."""
    g, cmp = _comparison(session, geofence_id, entry, exit_, fleet_id, driver_ids)
    if cmp is None:
        return RouteComparison(
            geofence=g.key, entry=entry, exit=exit_, drivers=[], reason="no complete crossings on this route yet"
        )
    return _route_doc(cmp)


ROUTE_CHARTS = ("states_a", "states_b", "traction", "fuel")


def route_chart(
    session: Session,
    geofence_id: int,
    entry: str,
    exit_: str,
    name: str,
    fleet_id: int | None,
    driver_ids: Sequence[int] | None = None,
) -> bytes:
    """Group A/B states along distance, traction force vs speed by gear (Fig 2-28), cumulative fuel (Fig 2-29)."""
    from pipelines.fleet import roundabout_charts as rc

    if name not in ROUTE_CHARTS:
        raise NotFound(f"chart {name!r} not found; charts: {', '.join(ROUTE_CHARTS)}")
    _g, cmp = _comparison(session, geofence_id, entry, exit_, fleet_id, driver_ids)
    if cmp is None:
        raise Unprocessable(f"route {entry}→{exit_} of geofence {geofence_id}: no complete crossings yet")
    if name == "states_a":
        return rc.states_png(cmp, group="A")
    if name == "states_b":
        return rc.states_png(cmp, group="B")
    return rc.traction_png(cmp) if name == "traction" else rc.fuel_png(cmp)


def summary(
    session: Session,
    fleet_id: int | None,
    driver_ids: Sequence[int] | None = None,
    min_passes: int = 1,
    from_s: float | None = None,
    to_s: float | None = None,
) -> SummaryPublic:
    """The Table 2-7 summary as rows (see :func:`summary_table`)."""
    df = summary_table(session, fleet_id, driver_ids, min_passes, from_s, to_s)
    rows = [SummaryRow.model_validate(r) for r in json_clean(df.to_dict(orient="records"))]
    return SummaryPublic(rows=rows, reason=None if rows else "no complete crossings of active geofences yet")


def summary_chart(
    session: Session, fleet_id: int | None, driver_ids: Sequence[int] | None = None, min_passes: int = 1
) -> bytes:
    """The Table 2-7 summary drawn as a chart (PNG)."""
    from pipelines.fleet.roundabout_charts import table_png

    df = summary_table(session, fleet_id, driver_ids, min_passes)
    if df.empty:
        raise Unprocessable("summary: no complete crossings of active geofences yet")
    return table_png(df)


def summary_table(
    session: Session,
    fleet_id: int | None,
    driver_ids: Sequence[int] | None = None,
    min_passes: int = 1,
    from_s: float | None = None,
    to_s: float | None = None,
) -> pd.DataFrame:
    """The multi-roundabout table (Table 2-7, long format): per geofence's most frequent route and driver
    (crossings entered in ``[from_s, to_s)`` when given)."""
    rows = []
    for g in repo.active_geofences(session, fleet_id):
        passes, _ = _passes(session, g, driver_ids=driver_ids, from_s=from_s, to_s=to_s)
        if not passes:
            continue
        log = pd.DataFrame(
            {
                "geofence_id": [p.geofence_id for p in passes],
                "entry_gate": [p.entry_gate for p in passes],
                "exit_gate": [p.exit_gate for p in passes],
                "complete": True,
            }
        )
        entry, exit_ = most_frequent_route(log, g.key)
        route = [p for p in passes if (p.entry_gate, p.exit_gate) == (entry, exit_)]
        counts: dict[str, int] = {}
        for p in route:
            counts[p.driver] = counts.get(p.driver, 0) + 1
        route = [p for p in route if counts[p.driver] >= min_passes]
        if not route:
            continue
        cmp = compare_route(route)
        for d in cmp.drivers:
            rows.append(
                {
                    "geofence_id": g.id,
                    "name": g.name,
                    "lat_deg": g.lat_deg,
                    "lon_deg": g.lon_deg,
                    "entry_gate": entry,
                    "exit_gate": exit_,
                    "route_passes": len(route),
                    "driver": d.driver,
                    "n_passes": d.n_passes,
                    "cruise_pct_mean": d.cruise_pct_mean,
                    "cruise_pct_ci_low": d.cruise_pct_ci[0],
                    "cruise_pct_ci_high": d.cruise_pct_ci[1],
                    "fuel_typical_l": d.fuel_typical_l,
                    "fuel_mean_l": d.fuel_mean_l,
                    "fuel_ci_low_l": d.fuel_ci_l[0],
                    "fuel_ci_high_l": d.fuel_ci_l[1],
                    "time_typical_s": d.time_typical_s,
                    "fuel_diff_typical_pct": cmp.fuel_diff_pct.get(d.driver),
                    "fuel_diff_mean_pct": cmp.fuel_mean_diff_pct.get(d.driver),
                    "reference_driver": cmp.reference_driver,
                }
            )
    return pd.DataFrame(rows)


def summary_csv(
    session: Session, fleet_id: int | None, driver_ids: Sequence[int] | None = None, min_passes: int = 1
) -> str:
    """The Table 2-7 summary as CSV (one row per geofence route and driver)."""
    buf = io.StringIO()
    summary_table(session, fleet_id, driver_ids, min_passes).to_csv(buf, index=False)
    return buf.getvalue()


def propose(session: Session, fleet_id: int, osm_path: str | None = None, **params: Any) -> ProposeReport:
    """Cluster the fleet's junction detections (stored with trip results) into proposed geofences; with an
    OSM extract, clusters are kept only where the map has a junction (three or more road segments)."""
    from pipelines.fleet.proposals import ProposalInputError, propose_geofences

    events = []
    for trip_id, junctions in results_repo.fleet_junctions(session, fleet_id):
        for j in junctions:
            if j.get("lat_deg") is not None and j.get("lon_deg") is not None:
                events.append(
                    {
                        "t_s": j["t_s"],
                        "lat_deg": j["lat_deg"],
                        "lon_deg": j["lon_deg"],
                        "kind": j.get("kind", "turn"),
                        "trip_id": str(trip_id),
                    }
                )
    if not events:
        return ProposeReport(proposed=0, reason="no junction detections in processed trips yet")
    if osm_path is not None:
        try:
            lat, lon = gf.osm_junction_nodes(osm_path)
        except (FileNotFoundError, RuntimeError, OSError) as exc:
            raise Unprocessable(f"osm: {osm_path!r} is not a readable OSM extract ({exc})") from None
        params = {**params, "junction_lat_deg": lat, "junction_lon_deg": lon}
    try:
        proposals = propose_geofences(pd.DataFrame(events), **params)
    except ProposalInputError as exc:
        raise Unprocessable(f"propose: {exc}") from None
    existing = repo.fleet_geofences(session, fleet_id)
    added = 0
    for k, p in enumerate(proposals):
        g = p.geofence
        if any(from_row(e).border.intersects(g.border) for e in existing):
            continue  # already covered by an existing (or earlier proposed) geofence
        row = to_row(
            fleet_id,
            g,
            source="proposal",
            status="proposed",
            info={
                "rank": k + 1,
                "n_crossings": p.n_crossings,
                "n_detections": p.n_detections,
                "n_trips": p.n_trips,
                "radius_m": p.radius_m,
                "kinds": dict(p.kinds),
            },
        )
        session.add(row)
        existing.append(row)
        added += 1
    session.commit()
    return ProposeReport(clusters=len(proposals), proposed=added)
