"""Automatic geofence proposals from junction detections across trips (beyond thesis §2.3.2–2.3.3).

The thesis drew each roundabout border by hand (§2.3.3) after detecting junctions per trip from lateral
acceleration and path curvature (§2.3.2). Here the detections of *all* trips are clustered with DBSCAN in a
local metric projection (so ``eps_m`` is metres, not degrees): a place where trucks repeatedly turn is a
junction worth a geofence; one-off detections (bends, lane changes — the thesis's "false detections" on the
M25) do not gather ``min_trips`` distinct trips and are left out. Proposals are ranked by how often the
place is crossed (distinct visits: one per trip and time window), for a manager to accept or edit.

Each proposal is a :class:`~pipelines.fleet.geofences.Geofence` (source ``proposed``) whose border is a disk
around the cluster. When GPS tracks are given, its gates are where the trucks really entered and left the
disk (the first/last fixes inside, clustered); without tracks, four compass gates (N, E, S, W) are placed
for the manager to move.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy.cluster.hierarchy import fcluster, linkage
from shapely.geometry import Polygon
from sklearn.cluster import DBSCAN

from pipelines.fleet.crossings import GateRule, Track, build_index
from pipelines.fleet.geofences import Gate, GateRole, Geofence, GeofenceSource, local_transformers

FloatArray = npt.NDArray[np.float64]

EVENT_COLUMNS = ("t_s", "lat_deg", "lon_deg", "trip_id")


class ProposalInputError(ValueError):
    """Bad junction events or proposal parameters."""


@dataclass(frozen=True)
class Proposal:
    """A proposed geofence and the evidence behind it.

    Attributes
    ----------
    geofence : the proposed border and gates (source ``proposed``)
    n_crossings : distinct visits (a trip's detections within ``visit_gap_s`` of each other count once)
    n_detections : junction events in the cluster
    n_trips : distinct trips
    radius_m : border radius [m]
    kinds : detection kinds and their counts (``roundabout``, ``turn`` …)
    """

    geofence: Geofence
    n_crossings: int
    n_detections: int
    n_trips: int
    radius_m: float
    kinds: Mapping[str, int]


def _disk(x0: float, y0: float, r: float, inv: object, n: int = 48) -> Polygon:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    lon, lat = inv.transform(x0 + r * np.cos(a), y0 + r * np.sin(a))  # type: ignore[attr-defined]
    return Polygon(np.c_[lon, lat])


def _single_link(p: FloatArray, eps_m: float, min_size: int) -> npt.NDArray[np.int64]:
    """Single-linkage clusters of points ``p`` [m] joined below ``eps_m``; clusters smaller than ``min_size``
    get label −1 (DBSCAN-like, without sklearn's per-call overhead for these tiny sets)."""
    if len(p) == 1:
        lab = np.zeros(1, dtype=np.int64)
    else:
        lab = fcluster(linkage(p, method="single"), t=eps_m, criterion="distance").astype(np.int64) - 1
    sizes = np.bincount(lab)
    return np.where(sizes[lab] >= min_size, lab, -1)


def _gates_from_passes(
    first_xy: FloatArray, last_xy: FloatArray, x0: float, y0: float, r: float, gate_eps_m: float, min_uses: int
) -> list[tuple[GateRole, float, float]]:
    """Gate positions [m]: clusters of the first (entry) and last (exit) fixes of passes through the disk."""
    out: list[tuple[GateRole, float, float]] = []
    for role, p in ((GateRole.ENTRY, first_xy), (GateRole.EXIT, last_xy)):
        if len(p) < min_uses:
            continue
        lab = _single_link(p, gate_eps_m, min_uses)
        for k in sorted(set(lab) - {-1}):
            c = p[lab == k].mean(axis=0)
            # pull the gate onto 0.9 r so it lies inside the border
            v = c - np.array([x0, y0])
            c = np.array([x0, y0]) + v * (0.9 * r / max(float(np.hypot(*v)), 1e-9))
            out.append((role, float(c[0]), float(c[1])))
    return out


def propose_geofences(
    events: pd.DataFrame,
    *,
    tracks: Iterable[Track] | None = None,
    eps_m: float = 30.0,
    min_trips: int = 3,
    visit_gap_s: float = 60.0,
    margin_m: float = 40.0,
    min_radius_m: float = 50.0,
    max_radius_m: float = 150.0,
    gate_eps_m: float = 20.0,
    min_gate_uses: int = 2,
    min_arms: int = 3,
    min_roundabout_share: float = 0.1,
    junction_lat_deg: npt.ArrayLike | None = None,
    junction_lon_deg: npt.ArrayLike | None = None,
    junction_radius_m: float = 30.0,
    max_junction_m: float = 80.0,
) -> tuple[Proposal, ...]:
    """Cluster junction detections of many trips into ranked geofence proposals.

    Parameters
    ----------
    events : junction events with columns ``t_s`` [s], ``lat_deg``, ``lon_deg`` [deg], ``trip_id`` and
        optionally ``kind`` (from :func:`pipelines.trip.junctions` per trip, concatenated)
    tracks : optional GPS tracks of the trips, for gates where trucks really enter and leave
    eps_m : DBSCAN neighbourhood radius in the local metric projection [m]
    min_trips : a cluster must contain detections of at least this many distinct trips (DBSCAN's
        ``min_samples`` uses the same number of detections)
    visit_gap_s : a trip's detections further apart than this in time are separate visits [s]
    margin_m : border radius = 90th-percentile distance of the detections from the centre + margin [m]
    min_radius_m, max_radius_m : bounds on the border radius [m]
    gate_eps_m, min_gate_uses : clustering of the entry/exit fixes into gates (metres, uses)
    min_arms, min_roundabout_share : a cluster is kept as a junction if the tracks enter/leave it at ≥
        ``min_arms`` distinct places (gates within ``gate_eps_m`` are one place), or if at least this share of
        its detections are of kind ``roundabout`` (sustained turning); a bend that every truck takes the same
        way has only two places and is dropped. Without tracks only the roundabout share applies.
    junction_lat_deg, junction_lon_deg : optional known junction positions (e.g. OSM nodes joining ≥ 3 road
        segments, :func:`pipelines.fleet.geofences.osm_junction_nodes`); when given, the map decides: a cluster
        is kept if and only if one lies within ``junction_radius_m`` [m] of its centre
    max_junction_m : a DBSCAN cluster wider than this [m] is split by complete linkage into groups at most
        this far across (single-link DBSCAN chains the detections of neighbouring junctions — two rings 100 m
        apart on one street — into one cluster whose centre lies between them, near neither)

    Returns
    -------
    Proposals sorted by ``n_crossings`` (most crossed first); empty if no cluster qualifies.

    Raises
    ------
    ProposalInputError
        for missing columns or non-positive parameters.
    """
    missing = [c for c in EVENT_COLUMNS if c not in events.columns]
    if missing:
        raise ProposalInputError(f"events lack column(s) {missing}; expected {list(EVENT_COLUMNS)}")
    for nm, v in (
        ("eps_m", eps_m),
        ("visit_gap_s", visit_gap_s),
        ("margin_m", margin_m),
        ("min_radius_m", min_radius_m),
        ("gate_eps_m", gate_eps_m),
        ("max_junction_m", max_junction_m),
    ):
        if not v > 0:
            raise ProposalInputError(f"{nm} must be > 0, got {v!r}")
    if min_trips < 1 or min_gate_uses < 1:
        raise ProposalInputError(f"min_trips and min_gate_uses must be >= 1, got {min_trips!r}, {min_gate_uses!r}")
    ev = events[np.isfinite(events["lat_deg"].to_numpy(float)) & np.isfinite(events["lon_deg"].to_numpy(float))]
    if ev.empty:
        return ()
    lat0, lon0 = float(ev["lat_deg"].median()), float(ev["lon_deg"].median())
    fwd, inv = local_transformers(lat0, lon0)
    x, y = fwd.transform(ev["lon_deg"].to_numpy(float), ev["lat_deg"].to_numpy(float))
    xy = np.c_[x, y]
    labels = DBSCAN(eps=eps_m, min_samples=min_trips).fit_predict(xy)
    jxy = None
    if junction_lat_deg is not None and junction_lon_deg is not None:
        jx, jy = fwd.transform(np.asarray(junction_lon_deg, float), np.asarray(junction_lat_deg, float))
        jxy = np.c_[jx, jy]
    kinds_all = ev["kind"].astype(str).to_numpy() if "kind" in ev else np.full(len(ev), "junction")
    trip = ev["trip_id"].astype(str).to_numpy()
    t = ev["t_s"].to_numpy(float)
    clusters = []
    groups = []
    for k in sorted(set(labels) - {-1}):
        m = labels == k
        sub = np.zeros(1, dtype=np.int64)
        if m.sum() > 1 and float(np.ptp(xy[m], axis=0).max()) > max_junction_m / np.sqrt(2):
            sub = fcluster(linkage(xy[m], method="complete"), t=max_junction_m, criterion="distance")
        if sub.size == 1 or np.unique(sub).size == 1:
            groups.append(m)
            continue
        where = np.flatnonzero(m)
        for j in np.unique(sub):
            g = np.zeros(len(xy), dtype=bool)
            g[where[sub == j]] = True
            groups.append(g)
    for m in groups:  # one iteration per cluster
        if len(set(trip[m])) < min_trips:
            continue
        c = xy[m].mean(axis=0)
        spread = float(np.percentile(np.hypot(*(xy[m] - c).T), 90))
        clusters.append((m, c, float(np.clip(spread + margin_m, min_radius_m, max_radius_m))))
    # passes of the tracks through every cluster's disk, found at once with the crossing matcher
    first_last: dict[int, tuple[FloatArray, FloatArray]] = {}
    if tracks is not None and clusters:
        disks = []
        for i, (_, c, r) in enumerate(clusters):
            clon, clat = inv.transform(c[0], c[1])
            centre = (
                Gate("c", GateRole.ENTRY, float(clat), float(clon)),
                Gate("c", GateRole.EXIT, float(clat), float(clon)),
            )
            disks.append(Geofence(str(i), str(i), _disk(c[0], c[1], r, inv), centre))
        cr = build_index(disks, gate_rule=GateRule.FIRST_LAST_FIX).match_tracks(tracks)
        cr = cr[cr["complete"]]
        if len(cr):
            ex, ey = fwd.transform(cr["entry_lon_deg"].to_numpy(), cr["entry_lat_deg"].to_numpy())
            xx, xy_ = fwd.transform(cr["exit_lon_deg"].to_numpy(), cr["exit_lat_deg"].to_numpy())
            gi = cr["geofence_id"].astype(int).to_numpy()
            for i in np.unique(gi):
                s_ = gi == i
                first_last[int(i)] = (np.c_[ex[s_], ey[s_]], np.c_[xx[s_], xy_[s_]])
    out: list[Proposal] = []
    for i, (m, c, r) in enumerate(clusters):
        n_trips = len(set(trip[m]))
        order = np.lexsort((t[m], trip[m]))
        tt, tp = t[m][order], trip[m][order]
        new_visit = np.r_[True, (tp[1:] != tp[:-1]) | (np.diff(tt) > visit_gap_s)]
        gates_xy = (
            _gates_from_passes(*first_last[i], c[0], c[1], r, gate_eps_m, min_gate_uses) if i in first_last else []
        )
        roles = {g[0] for g in gates_xy}
        places = 0
        if gates_xy:
            gp = np.array([[g[1], g[2]] for g in gates_xy])
            places = len(set(_single_link(gp, gate_eps_m, 1)))
        rb_share = float(np.mean(kinds_all[m] == "roundabout"))
        near_known = bool(jxy is not None and jxy.size and np.min(np.hypot(*(jxy - c).T)) <= junction_radius_m)
        is_junction = near_known if jxy is not None else (places >= min_arms or rb_share >= min_roundabout_share)
        if not is_junction:
            continue
        if roles != {GateRole.ENTRY, GateRole.EXIT}:
            compass = ((0, 1), (1, 0), (0, -1), (-1, 0))
            gates_xy = [(role, c[0] + 0.9 * r * dx, c[1] + 0.9 * r * dy) for dx, dy in compass for role in GateRole]
            names = [n for n in "NESW" for _ in GateRole]
        else:
            names = []
            for role in GateRole:
                names += [f"{role.value}{i + 1}" for i in range(sum(g[0] == role for g in gates_xy))]
            gates_xy = sorted(gates_xy, key=lambda g: list(GateRole).index(g[0]))
        gates = []
        for (role, gx, gy), name in zip(gates_xy, names, strict=True):
            glon, glat = inv.transform(gx, gy)
            gates.append(Gate(name, role, float(glat), float(glon)))
        clon, clat = inv.transform(c[0], c[1])
        border = _disk(c[0], c[1], r, inv)
        gid = f"proposed-{clat:.5f}-{clon:.5f}"
        gf = Geofence(
            gid,
            f"proposed junction at {clat:.5f}, {clon:.5f}",
            border,
            tuple(gates),
            core=None,
            source=GeofenceSource.PROPOSED,
        )
        kinds, counts = np.unique(kinds_all[m], return_counts=True)
        out.append(
            Proposal(
                gf,
                int(new_visit.sum()),
                int(m.sum()),
                n_trips,
                r,
                {str(a): int(b) for a, b in zip(kinds, counts, strict=True)},
            )
        )
    out.sort(key=lambda p: (-p.n_crossings, p.geofence.geofence_id))
    return tuple(out)
