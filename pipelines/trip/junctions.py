"""Junction and roundabout detection from lateral acceleration and path curvature (thesis §2.3.2).

Two detectors, combined as in the thesis:

- **accelerometer**: peaks of the (filtered) lateral acceleration beyond a threshold [m/s²];
- **curvature**: from a = v²/r, the path radius r = v / |ψ̇| with the heading rate ψ̇ from the GPS —
  the logged course over ground where there is one (Doppler-based, far less noisy at junction
  speeds), else the track projected to a local metric frame with pyproj — low-pass filtered and
  differentiated, so a trip without accelerometer still works. Curvature copes better with slow
  manoeuvres, where the lateral acceleration is low (§2.3.2).

Flagged samples of either detector turning the same way are merged into events: holes shorter than
``merge_gap_s`` closed, same-direction pieces closer than ``merge_m`` metres (local frame) joined,
events shorter than ``min_duration_s`` dropped. Splitting by turning direction keeps two roundabouts in
quick succession apart and leaves a roundabout's entry/exit deflections as small events that the
``min_turn_deg`` filter removes. Touching pieces with the yaw pattern of a ring pass (one way, the other
way, back: entry deflection, circulation, exit deflection) are then one manoeuvre (:func:`group_manoeuvres`).
Also dropped: bends (tightest radius above ``max_radius_m``; without a map the two rules of :func:`is_bend`:
an arc at road speed, a curve of a winding road), GPS-only events the accelerometer contradicts, and yard
manoeuvres near long stops and the trip ends. Each event gets its time and position (where half of its
turning is done, :func:`turning_centre`), speed, peak lateral acceleration, minimum radius, which
detector(s) fired, and a type hint: *roundabout* for sustained turning (accumulated |Δψ| ≥
``roundabout_turn_deg``) or a ring's yaw pattern, else *turn*. Thresholds were tuned on emulated trips, as
the thesis tuned its own (issue 16's on real-road trips: see :class:`JunctionParams`).

Without a map the detector cannot tell a junction corner from a road corner of the same shape taken at the
same speed; on the emulator's OSM trips such corners and junction nodes strung along one curve are what
keeps its precision and recall of turning crossings below issue 16's targets (README, "Figures").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines.roadmap import RoadMap, junction_passes
from pipelines.trip.filtering import derivative, lowpass_runs
from pipelines.trip.mapmatch import MatchedPath, MatchParams, match_trace
from pipelines.trip.resample import valid_runs

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

JUNCTION_COLUMNS = (
    "t_s",
    "lat_deg",
    "lon_deg",
    "speed_mps",
    "kind",
    "peak_lat_accel",
    "min_radius_m",
    "detector",
    "t_start_s",
    "t_end_s",
    "turn_deg",
    "net_turn_deg",
    "junction_id",
    "map_kind",
    "entry_arm",
    "exit_arm",
    "n_arms",
    "node_distance_m",
)
_TEXT_COLUMNS = frozenset({"kind", "detector", "junction_id", "map_kind", "entry_arm", "exit_arm"})


def empty_events() -> pd.DataFrame:
    """An event table with no rows and the columns of :data:`JUNCTION_COLUMNS`."""
    return pd.DataFrame({c: pd.Series(dtype="object" if c in _TEXT_COLUMNS else "float64") for c in JUNCTION_COLUMNS})


@dataclass(frozen=True)
class JunctionParams:
    """Thresholds of the junction detectors (tuned, as in §2.3.2).

    Attributes
    ----------
    lat_accel_threshold_mps2 : |a_lat| above this flags a sample [m/s²]
    radius_threshold_m : path radius below this flags a sample [m]
    min_speed_mps : curvature is ignored below this speed [m/s] (heading ill-defined)
    min_yaw_rate_radps : and below this heading rate [rad/s]
    gps_cutoff_hz : low-pass cut-off for the projected GPS track before differentiation [Hz]
    merge_gap_s : flagged runs separated by less than this are one event [s]
    min_duration_s : shorter events are dropped [s]
    merge_m : consecutive events whose peaks lie closer than this are one event [m]
    roundabout_turn_deg : accumulated absolute heading change that marks a roundabout [deg]
    yard_stop_s, yard_radius_m, yard_window_s : manoeuvres within ``yard_radius_m`` [m] (local metric
        frame; without GPS: within ``yard_window_s`` [s]) of where the trip starts or ends or the truck
        stood longer than ``yard_stop_s`` [s] (depot, customer yard at a delivery) are yard manoeuvres
        (turning loops, reversing), not junctions; they are dropped
    max_radius_m : events whose tightest radius (v²/|a_lat| or v/|ψ̇|) exceeds this are bends, not junctions [m]
    min_turn_deg : events with less accumulated heading change are dropped (a junction turns the truck) [deg]
    accel_veto_ratio : with an accelerometer, a GPS-only event whose peak |a_lat| is below this fraction
        of the v²/r the GPS curvature implies is dropped as GPS noise (the two must agree physically) [-]
    straight_deg : with a map, an intersection left with less net heading change is ``passed_straight`` [deg]
    bend_sustain_share, bend_stop_window_s, bend_stop_speed_mps, bend_dip_share : without a map, an event whose
        heading rate stays above half its peak over ≥ ``bend_sustain_share`` of it, with no stop (speed below
        ``bend_stop_speed_mps`` [m/s] within ``bend_stop_window_s`` [s]) and no speed dip (slowest speed not
        ``bend_dip_share`` below the speed before/after) is a bend and dropped (issue 16)
    group_gap_s : one-way turning runs at most this far apart [s] touch; three touching runs turning
        one way, the other, the first again are one ring pass (:func:`group_manoeuvres`)
    winding_reach_m, winding_turn_deg, winding_dip_ratio : an event with ≥ ``winding_turn_deg`` [deg] of
        further turning within ``winding_reach_m`` [m] of road before or after it, taken at ≥
        ``winding_dip_ratio`` of the speed before/after it, is a curve of a winding road (:func:`is_bend`)

    Issue 16: ``group_gap_s`` (1 s) and ``winding_reach_m`` (40 m, two truck lengths of junction approach) were
    set beforehand; ``winding_turn_deg`` and ``winding_dip_ratio`` were chosen on a grid (45/60/90/120°,
    0.6/0.65/0.7) on the tuning trips only (Monaco and Liechtenstein seed 1, ``bench/realroads/tune.py``): the
    highest lower precision of the two regions while their pooled recall of turning crossings stays within 5
    points of the detector before them. Seeds 2 and 3 of every region and all of Harrisburg are the check set
    (README "Figures").
    """

    lat_accel_threshold_mps2: float = 1.0
    radius_threshold_m: float = 60.0
    min_speed_mps: float = 2.5
    min_yaw_rate_radps: float = 0.04
    gps_cutoff_hz: float = 0.25
    merge_gap_s: float = 3.0
    min_duration_s: float = 1.0
    merge_m: float = 30.0
    roundabout_turn_deg: float = 140.0
    yard_stop_s: float = 300.0
    yard_radius_m: float = 45.0
    max_radius_m: float = 100.0
    yard_window_s: float = 30.0
    min_turn_deg: float = 25.0
    accel_veto_ratio: float = 0.5
    straight_deg: float = 30.0
    bend_sustain_share: float = 0.5
    bend_stop_window_s: float = 10.0
    bend_stop_speed_mps: float = 1.0
    bend_dip_share: float = 0.25
    group_gap_s: float = 1.0
    winding_reach_m: float = 40.0
    winding_turn_deg: float = 60.0
    winding_dip_ratio: float = 0.6


def local_xy_m(lat_deg: FloatArray, lon_deg: FloatArray, stride: int = 10) -> tuple[FloatArray, FloatArray]:
    """Project WGS84 positions to a local azimuthal-equidistant frame centred on their median [m] (east, north).

    pyproj transforms every ``stride``-th finite position (and the last); positions in between are
    linearly interpolated in the metric frame (over ``stride`` grid samples — 0.5 s at 20 Hz — the
    projection is linear to far below a millimetre, and grid positions are interpolated fixes anyway).
    """
    from pyproj import Transformer

    ok = np.isfinite(lat_deg) & np.isfinite(lon_deg)
    out_x = np.full(lat_deg.shape, np.nan)
    out_y = np.full(lat_deg.shape, np.nan)
    if not ok.any():
        return out_x, out_y
    idx = np.flatnonzero(ok)
    lat0, lon0 = float(np.median(lat_deg[idx])), float(np.median(lon_deg[idx]))
    tr = Transformer.from_crs(
        "EPSG:4326", f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m", always_xy=True
    )
    runs = valid_runs(ok)  # run ends are always projected, so nothing is interpolated across a gap
    pick = np.unique(np.concatenate((idx[:: max(stride, 1)], runs[:, 0], runs[:, 1] - 1)))
    x, y = tr.transform(lon_deg[pick], lat_deg[pick])
    out_x[idx] = np.interp(idx, pick, np.asarray(x, dtype=np.float64))
    out_y[idx] = np.interp(idx, pick, np.asarray(y, dtype=np.float64))
    return out_x, out_y


def heading_rate_from_track(
    x_m: FloatArray, y_m: FloatArray, rate_hz: float = 20.0, cutoff_hz: float = 0.25
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Heading ψ [rad] (clockwise from north, unwrapped), heading rate ψ̇ [rad/s] and track speed [m/s].

    The projected track is low-pass filtered per gap-free run and differentiated.
    """
    xf = lowpass_runs(x_m, cutoff_hz=cutoff_hz, rate_hz=rate_hz)
    yf = lowpass_runs(y_m, cutoff_hz=cutoff_hz, rate_hz=rate_hz)
    vx, vy = derivative(xf, rate_hz), derivative(yf, rate_hz)
    sp = np.hypot(vx, vy)
    psi = np.arctan2(vx, vy)
    ok = np.isfinite(psi)
    out = np.full(psi.shape, np.nan)
    for a, b in valid_runs(ok):  # per run, not per sample
        out[a:b] = np.unwrap(psi[a:b])
    return out, derivative(out, rate_hz), sp


def heading_rate_from_bearing(
    heading_deg: FloatArray, rate_hz: float = 20.0, cutoff_hz: float = 0.25
) -> tuple[FloatArray, FloatArray]:
    """Heading ψ [rad] (unwrapped per run) and heading rate ψ̇ [rad/s] from the GPS course over ground.

    A phone's course comes from Doppler velocity and is far less noisy than differencing noisy
    positions at junction speeds, so it is preferred when logged; it is low-pass filtered per run.
    """
    h = np.radians(np.asarray(heading_deg, dtype=np.float64))
    psi = np.full(h.shape, np.nan)
    for a, b in valid_runs(np.isfinite(h)):  # per run, not per sample
        psi[a:b] = np.unwrap(h[a:b])
    psi = lowpass_runs(psi, cutoff_hz=cutoff_hz, rate_hz=rate_hz)
    return psi, derivative(psi, rate_hz)


def _event_runs(flag: BoolArray, merge_gap: int, min_len: int) -> npt.NDArray[np.int64]:
    runs = valid_runs(flag)
    if runs.size == 0:
        return runs
    new = np.concatenate(([True], runs[1:, 0] - runs[:-1, 1] >= merge_gap))
    gid = np.cumsum(new) - 1
    starts = runs[new, 0]
    ends = np.zeros(starts.size, dtype=np.int64)
    np.maximum.at(ends, gid, runs[:, 1])
    keep = (ends - starts) >= min_len
    return np.column_stack((starts[keep], ends[keep]))


def group_manoeuvres(
    runs: npt.NDArray[np.int64],
    sign: FloatArray,
    *,
    gap_samples: int,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Join one-way turning pieces into manoeuvres (issue 16; the event merging of thesis §2.3.2 across a sign flip).

    The detectors cut a trace into runs of turning one way (``sign`` +1/−1 per run, ``runs`` [start, end)
    sample indices sorted by start). A roundabout pass is three such runs that touch: the entry deflection
    (away from the ring), the circulation (the other way) and the exit deflection (away again) — the
    right-left-right yaw pattern of a ring under right-hand traffic, left-right-left under left-hand traffic.
    A run joins the manoeuvre before it when

    * it overlaps that manoeuvre (a hole-closing of one direction spans a short piece of the other: the
      same samples cannot be two manoeuvres), or
    * it completes a ring pattern: it starts at most ``gap_samples`` after the manoeuvre's end (the truck
      never drove straight in between), turns against the manoeuvre's last run, and either the next run
      touches it and turns back (it is the circulation) or it is the turn back after a circulation (the exit
      deflection). At a large ring the deflections reach 80–90°, so size does not enter; two touching opposite
      turns without a third (an S through two junctions) stay two events.

    Returns the manoeuvres' [start, end) index pairs, their number of pieces and of direction flips.
    """
    runs = np.asarray(runs, dtype=np.int64).reshape(-1, 2)
    if runs.shape[0] == 0:
        z = np.zeros(0, dtype=np.int64)
        return runs, z, z
    out: list[list[int]] = [[int(runs[0, 0]), int(runs[0, 1])]]
    pieces, flips = [1], [0]
    n = runs.shape[0]
    last_sign = float(sign[0])
    after_middle = False  # the last piece joined was the middle of a ring pattern
    for k in range(1, n):  # per run (tens per trip)
        a, b = int(runs[k, 0]), int(runs[k, 1])
        overlaps = a < out[-1][1]  # the same samples cannot be two manoeuvres
        touches = a - out[-1][1] <= gap_samples
        flip = float(sign[k]) != last_sign
        # ring pattern: this run turns against the one before and the next run, touching it, turns back
        middle = k + 1 < n and runs[k + 1, 0] - b <= gap_samples and float(sign[k + 1]) == last_sign
        joined = overlaps or (touches and flip and (middle or after_middle))
        if joined:
            out[-1][1] = max(out[-1][1], b)
            pieces[-1] += 1
            flips[-1] += int(flip)
        else:
            out.append([a, b])
            pieces.append(1)
            flips.append(0)
        after_middle = joined and touches and flip and middle and not after_middle
        last_sign = float(sign[k])
    return np.asarray(out, dtype=np.int64), np.asarray(pieces, dtype=np.int64), np.asarray(flips, dtype=np.int64)


def turning_centre(cum_turn: FloatArray, runs: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Index in each event [start, end) where half of its accumulated turning is done.

    ``cum_turn`` is the accumulated |heading change| at sample boundaries (length n + 1, non-decreasing);
    an event without turning gets its middle sample.
    """
    runs = np.asarray(runs, dtype=np.int64).reshape(-1, 2)
    a, b = runs[:, 0], runs[:, 1]
    half = 0.5 * (cum_turn[a] + cum_turn[b])
    idx = np.searchsorted(cum_turn, half, side="left") - 1  # boundary j+1 is the first at/after half: sample j
    flat = cum_turn[b] <= cum_turn[a]
    idx = np.where(flat, (a + b - 1) // 2, idx)
    return np.clip(idx, a, b - 1)


def _near_long_stop(
    t_s: FloatArray,
    v: FloatArray,
    x_m: FloatArray,
    y_m: FloatArray,
    runs: npt.NDArray[np.int64],
    peak: npt.NDArray[np.int64],
    params: JunctionParams,
    rate_hz: float,
) -> BoolArray:
    """Yard manoeuvres: events near where the trip starts or ends or the truck stood longer than ``yard_stop_s``.

    With positions, "near" is within ``yard_radius_m`` in the local metric frame; without, within
    ``yard_window_s`` in time.
    """
    still = ~(np.nan_to_num(v, nan=0.0) > params.min_speed_mps)
    stops = valid_runs(still)
    long = stops[(stops[:, 1] - stops[:, 0]) >= params.yard_stop_s * rate_hz] if stops.size else stops
    idx = [0, t_s.size - 1]
    for a, b in long:  # a few long stops per trip
        idx.extend((int(a), int(b) - 1))
    marks = np.asarray(idx)
    if np.isfinite(x_m).any():
        ok = np.flatnonzero(np.isfinite(x_m))
        # nearest finite position to each mark (the trip may start before the first GPS fix)
        near = ok[np.clip(np.searchsorted(ok, marks), 0, ok.size - 1)]
        d = np.hypot(x_m[peak][:, None] - x_m[near][None, :], y_m[peak][:, None] - y_m[near][None, :])
        return np.any(d < params.yard_radius_m, axis=1)
    t0, t1 = t_s[runs[:, 0]], t_s[runs[:, 1] - 1]
    m = t_s[marks]
    w = params.yard_window_s
    return np.any((t1[:, None] >= m[None, :] - w) & (t0[:, None] <= m[None, :] + w), axis=1)


@dataclass(frozen=True)
class ManoeuvreFeatures:
    """What a logger without a map knows of each candidate manoeuvre (issue 16; thesis §2.3.2 signals).

    Attributes (one entry per event)
    --------------------------------
    sustained_share : share of the event whose heading rate stays ≥ half its peak [-] (a constant-curvature arc
        is near 1, a sharp corner lower)
    stop : the truck stood (speed < ``bend_stop_speed_mps``) within ``bend_stop_window_s`` of the event
    dip_ratio : slowest speed in the event / the larger median speed 3–15 s before and after it [-]
        (1 = taken at road speed; a junction turn from a street is taken far slower than the street)
    approach_turn_deg, exit_turn_deg : accumulated heading change ∫|ψ̇| over the ``winding_reach_m`` of road
        before the event's start and after its end [deg] (a junction is reached and left on straight road; a
        curve of a winding road is reached from and left into further curves)
    """

    sustained_share: FloatArray
    stop: BoolArray
    dip_ratio: FloatArray
    approach_turn_deg: FloatArray
    exit_turn_deg: FloatArray


def manoeuvre_features(
    t_s: FloatArray,
    v: FloatArray,
    w_abs: FloatArray,
    runs: npt.NDArray[np.int64],
    params: JunctionParams,
    rate_hz: float,
) -> ManoeuvreFeatures:
    """The :class:`ManoeuvreFeatures` of events ``runs`` ([start, end) indices) from speed ``v`` [m/s] and the
    absolute heading rate ``w_abs`` [rad/s] (0 where ψ̇ is ill-defined); arc length is ∫v dt."""
    k = len(runs)
    vv = np.nan_to_num(np.asarray(v, dtype=np.float64), nan=0.0)
    ww = np.nan_to_num(np.asarray(w_abs, dtype=np.float64), nan=0.0)
    s = np.concatenate(([0.0], np.cumsum(vv) / rate_hz))  # arc length at sample boundaries [m]
    cw = np.concatenate(([0.0], np.cumsum(ww) / rate_hz))  # accumulated |heading change| [rad]
    sus, dip = np.zeros(k), np.ones(k)
    stop = np.zeros(k, dtype=bool)
    for i, (a, b) in enumerate(runs):  # per event (tens per trip)
        w = ww[a:b]
        peak = float(np.max(w)) if w.size else 0.0
        sus[i] = float(np.mean(w >= 0.5 * peak)) if peak > 0 else 0.0
        t0, t1 = t_s[a], t_s[b - 1]
        near = (t_s >= t0 - params.bend_stop_window_s) & (t_s <= t1 + params.bend_stop_window_s)
        stop[i] = bool(np.any(vv[near] < params.bend_stop_speed_mps))
        before = vv[(t_s >= t0 - 15.0) & (t_s < t0 - 3.0)]
        after = vv[(t_s > t1 + 3.0) & (t_s <= t1 + 15.0)]
        ref = max(float(np.median(before)) if before.size else 0.0, float(np.median(after)) if after.size else 0.0)
        dip[i] = float(np.min(vv[a:b])) / ref if ref > 0 else 1.0
    a_idx, b_idx = runs[:, 0], runs[:, 1]
    reach = params.winding_reach_m
    lo = np.searchsorted(s, s[a_idx] - reach)
    hi = np.minimum(np.searchsorted(s, s[b_idx] + reach), s.size - 1)
    return ManoeuvreFeatures(
        sus,
        stop,
        dip,
        np.degrees(cw[a_idx] - cw[lo]),
        np.degrees(cw[hi] - cw[b_idx]),
    )


def is_bend(f: ManoeuvreFeatures, turn_deg: FloatArray, ring: BoolArray, params: JunctionParams) -> BoolArray:
    """Events that are bends of the road, not junction turns (issue 16, without a map). Never an event where the
    truck stopped, one with the yaw pattern of a ring pass (``ring``) or one turning ≥ ``roundabout_turn_deg``
    (a full hairpin looks like a U-turn at a junction or a ring; on the tuning trips judging those too cost more
    turning crossings than it saved false events). Two rules:

    * **arc at road speed** (the rule of the first issue-16 change): the heading rate is sustained (≥ half its
      peak over ≥ ``bend_sustain_share`` of the event) and there is no speed dip (``dip_ratio`` ≥
      1 − ``bend_dip_share``);
    * **curve of a winding road**: the road turns ≥ ``winding_turn_deg`` within ``winding_reach_m`` before or
      after the event (a junction turn joins straight streets; hairpins and mountain curves come in series)
      and the truck is not slowed far below the road's own speed (``dip_ratio`` ≥ ``winding_dip_ratio``: a
      driver takes a run of curves at one curve speed, a junction turn from a street is a deep dip).
    """
    free = ~f.stop & ~np.asarray(ring, dtype=bool) & (np.asarray(turn_deg) < params.roundabout_turn_deg)
    arc = (f.sustained_share >= params.bend_sustain_share) & (f.dip_ratio >= 1.0 - params.bend_dip_share)
    winding = (np.maximum(f.approach_turn_deg, f.exit_turn_deg) >= params.winding_turn_deg) & (
        f.dip_ratio >= params.winding_dip_ratio
    )
    return free & (arc | winding)


def detect_junctions(
    t_s: FloatArray,
    speed_mps: FloatArray,
    *,
    accel_lat_mps2: FloatArray | None = None,
    lat_deg: FloatArray | None = None,
    lon_deg: FloatArray | None = None,
    heading_deg: FloatArray | None = None,
    rate_hz: float = 20.0,
    params: JunctionParams = JunctionParams(),
) -> pd.DataFrame:
    """Junction events of one trip (thesis §2.3.2); see the module docstring for the method.

    Parameters
    ----------
    t_s : grid times [s]; speed_mps : filtered speed [m/s]
    accel_lat_mps2 : filtered lateral acceleration [m/s²] or ``None``
    lat_deg, lon_deg : WGS84 position on the grid [deg] or ``None``
    heading_deg : GPS course over ground [deg] or ``None``; preferred over the track for ψ̇ where finite
    rate_hz : grid rate [Hz]
    params : thresholds

    Returns
    -------
    DataFrame with columns :data:`JUNCTION_COLUMNS` (empty if neither input is available).
    """
    n = t_s.size
    empty = empty_events()
    v = np.asarray(speed_mps, dtype=np.float64)
    acc_flag = np.zeros(n, dtype=bool)
    gps_flag = np.zeros(n, dtype=bool)
    a_lat = np.full(n, np.nan)
    if accel_lat_mps2 is not None:
        a_lat = np.asarray(accel_lat_mps2, dtype=np.float64)
        acc_flag = np.abs(a_lat) > params.lat_accel_threshold_mps2
    wrate = np.full(n, np.nan)
    x = y = np.full(n, np.nan)
    if lat_deg is not None and lon_deg is not None:
        x, y = local_xy_m(np.asarray(lat_deg, dtype=np.float64), np.asarray(lon_deg, dtype=np.float64))
        _, wrate, _ = heading_rate_from_track(x, y, rate_hz, params.gps_cutoff_hz)
        if heading_deg is not None and np.isfinite(heading_deg).any():
            _, w_brg = heading_rate_from_bearing(heading_deg, rate_hz, params.gps_cutoff_hz)
            wrate = np.where(np.isfinite(w_brg), w_brg, wrate)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            radius = v / np.abs(wrate)
        gps_flag = (
            (v > params.min_speed_mps)
            & (np.abs(wrate) > params.min_yaw_rate_radps)
            & (radius < params.radius_threshold_m)
        )
    if n == 0 or not (acc_flag.any() or gps_flag.any()):
        return empty
    # turning direction per sample: a_lat is left-positive, ψ̇ (clockwise from north) right-positive
    with np.errstate(invalid="ignore"):
        direction = np.where(np.isfinite(a_lat), np.sign(a_lat), -np.sign(np.nan_to_num(wrate)))
    flag = acc_flag | gps_flag
    gap, min_len = round(params.merge_gap_s * rate_hz), round(params.min_duration_s * rate_hz)
    parts, part_sign = [], []
    for sgn in (1.0, -1.0):  # events are runs of turning one way: a roundabout's circulating part, a turn
        r = _event_runs(flag & (direction == sgn), gap, min_len)
        if r.size and np.isfinite(x).any():  # join same-direction pieces closer than merge_m (metric frame)
            mid = (r[:, 0] + r[:, 1] - 1) // 2
            d = np.hypot(np.diff(x[mid]), np.diff(y[mid]))
            new = np.concatenate(([True], ~(d < params.merge_m)))
            gid = np.cumsum(new) - 1
            ends = np.zeros(int(new.sum()), dtype=np.int64)
            np.maximum.at(ends, gid, r[:, 1])
            r = np.column_stack((r[new, 0], ends))
        parts.append(r.reshape(-1, 2))
        part_sign.append(np.full(len(parts[-1]), sgn))
    runs = np.concatenate(parts)
    order = np.argsort(runs[:, 0], kind="stable")
    runs, run_sign = runs[order], np.concatenate(part_sign)[order]
    if runs.size == 0:
        return empty
    # accumulated turning: ∫|ψ̇| dt from GPS, else from the accelerometer via ψ̇ = a_lat / v
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        w_acc = np.where(v > params.min_speed_mps, a_lat / v, 0.0)
    w_use = np.where(
        np.isfinite(wrate), np.where(v > params.min_speed_mps, np.abs(wrate), 0.0), np.abs(np.nan_to_num(w_acc))
    )
    cw = np.concatenate(([0.0], np.cumsum(np.nan_to_num(w_use)) / rate_hz))
    runs, _, n_flips = group_manoeuvres(runs, run_sign, gap_samples=round(params.group_gap_s * rate_hz))
    starts, stops = runs[:, 0], runs[:, 1]
    with np.errstate(invalid="ignore"):
        lat_gps = v * wrate
    strength = np.where(np.isfinite(a_lat), np.abs(a_lat), np.abs(np.nan_to_num(lat_gps)))
    strength = np.nan_to_num(strength, nan=0.0)
    peak = np.array([a + int(np.argmax(strength[a:b])) for a, b in runs])  # per event (few)
    ca = np.concatenate(([0], np.cumsum(acc_flag)))
    cg = np.concatenate(([0], np.cumsum(gps_flag)))
    acc_any = (ca[stops] - ca[starts]) > 0
    gps_any = (cg[stops] - cg[starts]) > 0
    detector = np.where(acc_any & gps_any, "both", np.where(acc_any, "accel", "gps"))
    turn_deg = np.degrees(cw[stops] - cw[starts])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r_gps = np.where(v > params.min_speed_mps, v / np.abs(wrate), np.nan)
        r_acc = np.where(v > params.min_speed_mps, v**2 / np.abs(a_lat), np.nan)
    r_all = np.where(np.isfinite(r_acc), r_acc, r_gps)  # the accelerometer radius when there is one
    min_r = np.array([np.nanmin(r_all[a:b]) if np.isfinite(r_all[a:b]).any() else np.nan for a, b in runs])
    peak_lat = np.where(np.isfinite(a_lat[peak]), np.abs(a_lat[peak]), np.abs(lat_gps[peak]))
    keep = (turn_deg >= params.min_turn_deg) & ~(min_r > params.max_radius_m)
    keep &= ~_near_long_stop(t_s, v, x, y, runs, peak, params, rate_hz)
    # bends: a sustained constant-curvature arc taken without a stop or a speed dip is the road, not a junction
    keep &= ~is_bend(manoeuvre_features(t_s, v, w_use, runs, params, rate_hz), turn_deg, n_flips >= 2, params)
    if accel_lat_mps2 is not None:
        # physical consistency: GPS-implied lateral acceleration v·ψ̇ vs the accelerometer
        pred = np.array([np.nanmax(np.abs(lat_gps[a:b])) if np.isfinite(lat_gps[a:b]).any() else 0.0 for a, b in runs])
        meas = np.array([np.nanmax(np.abs(a_lat[a:b])) if np.isfinite(a_lat[a:b]).any() else np.inf for a, b in runs])
        keep &= ~((detector == "gps") & (meas < params.accel_veto_ratio * pred))
    runs, peak, turn_deg, min_r, peak_lat, detector, n_flips = (
        runs[keep],
        peak[keep],
        turn_deg[keep],
        min_r[keep],
        peak_lat[keep],
        detector[keep],
        n_flips[keep],
    )
    # a roundabout: sustained turning, or the yaw pattern of a ring pass (deflect, circulate the other way,
    # deflect back: two flips of the turning direction within one manoeuvre)
    is_ring = (turn_deg >= params.roundabout_turn_deg) | (n_flips >= 2)
    starts, stops = runs[:, 0], runs[:, 1]
    # the event's time and place: where half of its turning is done (a corner's apex, a ring's middle), not the
    # sharpest sample (for a ring pass that is often the entry deflection, at the arm's junction, not the ring)
    centre = turning_centre(cw, runs)
    lat = np.full(n, np.nan) if lat_deg is None else np.asarray(lat_deg, dtype=np.float64)
    lon = np.full(n, np.nan) if lon_deg is None else np.asarray(lon_deg, dtype=np.float64)
    return pd.DataFrame(
        {
            "t_s": t_s[centre],
            "lat_deg": lat[centre],
            "lon_deg": lon[centre],
            "speed_mps": v[centre],
            "kind": np.where(is_ring, "roundabout", "turn").astype(object),
            "peak_lat_accel": peak_lat,
            "min_radius_m": min_r,
            "detector": detector.astype(object),
            "t_start_s": t_s[starts],
            "t_end_s": t_s[stops - 1],
            "turn_deg": turn_deg,
            "net_turn_deg": np.full(len(runs), np.nan),
            "junction_id": np.full(len(runs), "", dtype=object),
            "map_kind": np.full(len(runs), "", dtype=object),
            "entry_arm": np.full(len(runs), "", dtype=object),
            "exit_arm": np.full(len(runs), "", dtype=object),
            "n_arms": np.full(len(runs), np.nan),
            "node_distance_m": np.full(len(runs), np.nan),
        },
        columns=list(JUNCTION_COLUMNS),
    )


# --------------------------------------------------------------------------------------------- with a map
def _path_bearing_deg(x: FloatArray, y: FloatArray, cum: FloatArray, k: int, reach_m: float, step: int) -> float:
    """Bearing [deg] of the matched path between node ``k`` and the point ``reach_m`` along it (backwards for
    ``step = −1``), measured in the travel direction."""
    target = cum[k] + step * reach_m
    j = k
    while 0 <= j + step < cum.size and (cum[j] > target if step < 0 else cum[j] < target):
        j += step
    if j == k:
        return float("nan")
    ax, ay, bx, by = (x[j], y[j], x[k], y[k]) if step < 0 else (x[k], y[k], x[j], y[j])
    return float(np.degrees(np.arctan2(bx - ax, by - ay)))


def match_grid(
    road_map: RoadMap,
    t_s: FloatArray,
    lat_deg: FloatArray,
    lon_deg: FloatArray,
    distance_m: FloatArray | None,
    rate_hz: float = 20.0,
    match: MatchParams = MatchParams(),
) -> MatchedPath:
    """The trip's grid trace matched to the map on ≈ 1 Hz fixes (the grid interpolates the GPS anyway)."""
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    ok = np.isfinite(lat) & np.isfinite(lon)
    step = max(round(rate_hz), 1)
    sub = np.flatnonzero(ok)[::step]
    return match_trace(
        road_map, t_s[sub], lat[sub], lon[sub], match, distance_m=None if distance_m is None else distance_m[sub]
    )


def junctions_on_map(
    road_map: RoadMap,
    t_s: FloatArray,
    speed_mps: FloatArray,
    lat_deg: FloatArray,
    lon_deg: FloatArray,
    *,
    distance_m: FloatArray | None = None,
    accel_lat_mps2: FloatArray | None = None,
    heading_deg: FloatArray | None = None,
    rate_hz: float = 20.0,
    params: JunctionParams = JunctionParams(),
    match: MatchParams = MatchParams(),
    matched: MatchedPath | None = None,
) -> pd.DataFrame:
    """Junction events of one trip from the road map (beyond thesis §2.3.2).

    The trace is matched to the map (:func:`~pipelines.trip.mapmatch.match_trace`); every junction of the map
    the matched path passes is an event, whether the truck turned or not: ``kind`` is ``roundabout`` (a ring),
    ``mini_roundabout``, ``turn`` (an intersection left with ≥ ``straight_deg`` of net heading change on the
    matched path) or ``passed_straight``. Each event carries the map junction's id and kind, the arms taken,
    its number of arms, and the distance of the GPS fixes to the junction's nearest node. ``t_s`` is the middle
    of the pass (first to last junction node), its position the fix at that time; peak lateral acceleration,
    tightest radius and accumulated turning come from the lateral dynamics over the pass (± 3 s).

    Parameters
    ----------
    road_map : the map; t_s : grid times [s]; speed_mps : filtered speed [m/s]
    lat_deg, lon_deg : grid positions [deg]; distance_m : odometer on the grid [m] (pass times along it)
    accel_lat_mps2 : filtered lateral acceleration [m/s²] or ``None``; heading_deg : GPS course [deg] or ``None``
    """
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    ok = np.isfinite(lat) & np.isfinite(lon)
    if not ok.any():
        return empty_events()
    mp = matched if matched is not None else match_grid(road_map, t_s, lat, lon, distance_m, rate_hz, match)
    passes = junction_passes(road_map, mp.nodes)
    passes = [p for p in passes if mp.run[p.k_first] == mp.run[p.k_last]]
    if not passes:
        return empty_events()
    n = t_s.size
    v = np.asarray(speed_mps, dtype=np.float64)
    x, y = road_map.to_local(lat, lon)
    # lateral dynamics, for the measured figures of each pass
    wrate = np.full(n, np.nan)
    _, wrate, _ = heading_rate_from_track(
        np.where(ok, x - np.nanmean(x), np.nan), np.where(ok, y - np.nanmean(y), np.nan), rate_hz, params.gps_cutoff_hz
    )
    if heading_deg is not None and np.isfinite(heading_deg).any():
        _, w_brg = heading_rate_from_bearing(heading_deg, rate_hz, params.gps_cutoff_hz)
        wrate = np.where(np.isfinite(w_brg), w_brg, wrate)
    a_lat = np.full(n, np.nan) if accel_lat_mps2 is None else np.asarray(accel_lat_mps2, dtype=np.float64)
    fast = v > params.min_speed_mps
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        w_use = np.where(fast, np.abs(np.nan_to_num(wrate)), 0.0)
        r_gps = np.where(fast, v / np.abs(wrate), np.nan)
        r_acc = np.where(fast, v**2 / np.abs(a_lat), np.nan)
    r_all = np.where(np.isfinite(r_acc), r_acc, r_gps)
    lat_gps = v * np.nan_to_num(wrate)
    strength = np.where(np.isfinite(a_lat), np.abs(a_lat), np.abs(lat_gps))
    cw = np.concatenate(([0.0], np.cumsum(w_use) / rate_hz))
    nx, ny = road_map.x_m[mp.nodes], road_map.y_m[mp.nodes]
    cum = np.r_[0.0, np.cumsum(np.hypot(np.diff(nx), np.diff(ny)))]
    rows = []
    for p in passes:  # per junction passed (tens to hundreds per trip)
        j = road_map.junctions[p.junction]
        t0, t1 = float(mp.t_s[p.k_first]), float(mp.t_s[p.k_last])
        tm = 0.5 * (t0 + t1)
        a = int(np.searchsorted(t_s, t0 - 3.0))
        b = max(int(np.searchsorted(t_s, t1 + 3.0, side="right")), a + 1)
        b = min(b, n)
        k = min(int(np.searchsorted(t_s, tm)), n - 1)
        b_in = _path_bearing_deg(nx, ny, cum, p.k_first, 20.0, -1)
        b_out = _path_bearing_deg(nx, ny, cum, p.k_last, 20.0, +1)
        net = -float((b_out - b_in + 180.0) % 360.0 - 180.0) if np.isfinite(b_in + b_out) else float("nan")
        if j.kind in ("roundabout", "mini_roundabout"):
            kind = j.kind
        else:
            kind = "turn" if abs(net) >= params.straight_deg else "passed_straight"
        win = slice(a, b)
        okw = ok[win]
        jx, jy = road_map.x_m[list(j.nodes)], road_map.y_m[list(j.nodes)]
        d_node = (
            float(np.min(np.hypot(x[win][okw][:, None] - jx[None, :], y[win][okw][:, None] - jy[None, :])))
            if okw.any()
            else float("nan")
        )
        rr = r_all[win]
        rows.append(
            {
                "t_s": tm,
                "lat_deg": lat[k],
                "lon_deg": lon[k],
                "speed_mps": v[k],
                "kind": kind,
                "peak_lat_accel": float(np.nanmax(strength[win])) if np.isfinite(strength[win]).any() else np.nan,
                "min_radius_m": float(np.nanmin(rr)) if np.isfinite(rr).any() else np.nan,
                "detector": "map",
                "t_start_s": t0,
                "t_end_s": t1,
                "turn_deg": float(np.degrees(cw[b] - cw[a])),
                "net_turn_deg": net,
                "junction_id": j.id,
                "map_kind": j.kind,
                "entry_arm": p.entry_arm,
                "exit_arm": p.exit_arm,
                "n_arms": float(len(j.arms)),
                "node_distance_m": d_node,
            }
        )
    return pd.DataFrame(rows, columns=list(JUNCTION_COLUMNS))
