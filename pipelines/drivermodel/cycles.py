"""Standard heavy-vehicle drive cycles and the thesis's stop-free modification (§3.3.1).

Shipped cycles (``pipelines.DATA_DIR / "cycles"``; see ``pipelines/data/README.md``):

* VECTO mission profiles (``vecto/*.vdri``, EUPL 1.1, CLIMA-VECTO/vecto-sim V3.0.1): distance-based
  target speed, grade and stop times, converted here to a time trace with acceleration limits;
* ADVISOR heavy-vehicle cycles (``advisor/CYC_*.mat``, NREL ADVISOR licence): HHDDT65, CSHVR, UK bus,
  CBD truck, NYC truck, UDDS-HDV, WVU city/suburban/interstate (time [s], speed [mph]);
* the FASTSim 23 h long-haul cycle with grade (``fastsim/longHaulDriveCycle.csv``, Apache-2.0).

The Millbrook Suburban HGV cycle the thesis used is not available as a table; :func:`modify_cycle`
applies the thesis's construction (keep the sections that do not decelerate to a stop, re-join them
continuous in speed) to any cycle.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import scipy.io

from pipelines import DATA_DIR
from pipelines.drivermodel.errors import CycleError

FloatArray = npt.NDArray[np.float64]
MPH_TO_MPS = 0.44704
KMH_TO_MPS = 1 / 3.6
CYCLES_DIR = DATA_DIR / "cycles"

_VECTO_LICENCE = "EUPL 1.1 (cycles/vecto/LICENSE-EUPL-1.1.txt)"
_VECTO_SOURCE = "CLIMA-VECTO/vecto-sim Release V3.0.1.315, declaration mission profile"
_ADVISOR_LICENCE = "ADVISOR licence, permissive (cycles/advisor/ADVISOR_license.txt)"
_ADVISOR_SOURCE = "NREL ADVISOR cycle library"

#: name → (relative path, source, licence, description)
CATALOGUE: dict[str, tuple[str, str, str, str]] = {
    "vecto-long-haul": ("vecto/LongHaul.vdri", _VECTO_SOURCE, _VECTO_LICENCE, "VECTO Long Haul (distance-based)"),
    "vecto-regional-delivery": (
        "vecto/RegionalDelivery.vdri",
        _VECTO_SOURCE,
        _VECTO_LICENCE,
        "VECTO Regional Delivery",
    ),
    "vecto-urban-delivery": ("vecto/UrbanDelivery.vdri", _VECTO_SOURCE, _VECTO_LICENCE, "VECTO Urban Delivery"),
    "vecto-suburban": ("vecto/Suburban.vdri", _VECTO_SOURCE, _VECTO_LICENCE, "VECTO Suburban"),
    "vecto-interurban": ("vecto/Interurban.vdri", _VECTO_SOURCE, _VECTO_LICENCE, "VECTO Interurban"),
    "hhddt65": ("advisor/CYC_HHDDT65.mat", _ADVISOR_SOURCE, _ADVISOR_LICENCE, "Heavy Heavy-Duty Diesel Truck, 65 mph"),
    "cshvr": ("advisor/CYC_CSHVR_Vehicle.mat", _ADVISOR_SOURCE, _ADVISOR_LICENCE, "City Suburban Heavy Vehicle Route"),
    "ukbus6": ("advisor/CYC_UKBUS6.mat", _ADVISOR_SOURCE, _ADVISOR_LICENCE, "UK bus cycle"),
    "cbdtruck": ("advisor/CYC_CBDTRUCK.mat", _ADVISOR_SOURCE, _ADVISOR_LICENCE, "Central business district truck"),
    "nyctruck": ("advisor/CYC_NYCTRUCK.mat", _ADVISOR_SOURCE, _ADVISOR_LICENCE, "New York City truck"),
    "uddshdv": ("advisor/CYC_UDDSHDV.mat", _ADVISOR_SOURCE, _ADVISOR_LICENCE, "EPA UDDS heavy-duty vehicle"),
    "wvucity": ("advisor/CYC_WVUCITY.mat", _ADVISOR_SOURCE, _ADVISOR_LICENCE, "West Virginia University city"),
    "wvusub": ("advisor/CYC_WVUSUB.mat", _ADVISOR_SOURCE, _ADVISOR_LICENCE, "West Virginia University suburban"),
    "wvuinter": ("advisor/CYC_WVUINTER.mat", _ADVISOR_SOURCE, _ADVISOR_LICENCE, "West Virginia University interstate"),
    "fastsim-long-haul": (
        "fastsim/longHaulDriveCycle.csv",
        "NREL FASTSim 2.1.5",
        "Apache-2.0 (cycles/fastsim/LICENSE)",
        "23 h / 805 km long-haul truck cycle with grade, 1 Hz",
    ),
}


@dataclass(frozen=True)
class DriveCycle:
    """A time–speed drive cycle.

    Attributes
    ----------
    name : catalogue name or file stem
    t_s : sample times [s], strictly increasing, starting at 0
    speed_mps : target speed [m/s]
    grade_rad : road grade [rad] (0 where the source has none)
    source, licence, description : provenance
    """

    name: str
    t_s: FloatArray
    speed_mps: FloatArray
    grade_rad: FloatArray
    source: str = ""
    licence: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        if not (self.t_s.ndim == 1 and self.t_s.shape == self.speed_mps.shape == self.grade_rad.shape):
            raise CycleError(f"cycle {self.name!r}: t_s, speed_mps and grade_rad must be 1-D of one length")
        if self.t_s.shape[0] < 2 or np.any(np.diff(self.t_s) <= 0):
            raise CycleError(f"cycle {self.name!r}: t_s must be strictly increasing with >= 2 samples")
        if np.any(self.speed_mps < 0) or np.any(~np.isfinite(self.speed_mps)):
            raise CycleError(f"cycle {self.name!r}: speed_mps must be finite and >= 0")

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def distance_m(self) -> float:
        return float(np.trapezoid(self.speed_mps, self.t_s))

    def resample(self, dt_s: float) -> DriveCycle:
        """The cycle on a uniform grid of ``dt_s`` [s] (linear interpolation)."""
        if not dt_s > 0:
            raise CycleError(f"dt_s must be > 0, got {dt_s!r}")
        t = self.t_s[0] + dt_s * np.arange(math.floor(self.duration_s / dt_s + 1e-9) + 1)
        return DriveCycle(
            self.name,
            t - t[0],
            np.interp(t, self.t_s, self.speed_mps),
            np.interp(t, self.t_s, self.grade_rad),
            self.source,
            self.licence,
            self.description,
        )

    def truncate(self, duration_s: float) -> DriveCycle:
        """The first ``duration_s`` seconds."""
        keep = self.t_s - self.t_s[0] <= duration_s + 1e-9
        return DriveCycle(
            self.name,
            self.t_s[keep],
            self.speed_mps[keep],
            self.grade_rad[keep],
            self.source,
            self.licence,
            self.description,
        )


@dataclass(frozen=True)
class CycleInfo:
    """Catalogue entry of :func:`list_cycles`."""

    name: str
    path: str
    source: str
    licence: str
    description: str


def list_cycles() -> list[CycleInfo]:
    """The shipped cycles with source and licence."""
    return [CycleInfo(n, p, s, lic, d) for n, (p, s, lic, d) in CATALOGUE.items()]


def distance_profile_to_time(
    s_m: FloatArray,
    v_target_mps: FloatArray,
    grade_rad: FloatArray,
    stop_s: FloatArray,
    accel_mps2: float = 0.4,
    decel_mps2: float = 0.5,
    ds_m: float = 1.0,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Convert a distance-based target (VECTO ``.vdri``) into time, speed and grade traces.

    The target speed holds from each row to the next; acceleration and deceleration are limited by
    ``v² ≤ v_j² + 2 a (s − s_j)``, evaluated for all j at once with a running minimum (forward for
    acceleration, backward for braking). Stops insert their dwell time at zero speed.
    """
    s = np.arange(0.0, float(s_m[-1]) + ds_m, ds_m)
    idx = np.clip(np.searchsorted(s_m, s, side="right") - 1, 0, len(s_m) - 1)
    # a zero-speed (stop) row means "stop here", not "crawl to the next row": it takes the next non-zero target
    vr = np.asarray(v_target_mps, dtype=float)
    nz = np.flatnonzero(vr > 0)
    nxt = np.searchsorted(nz, np.arange(len(vr)))
    fill = np.where(nxt < nz.size, vr[nz[np.minimum(nxt, max(nz.size - 1, 0))]] if nz.size else 0.0, 0.0)
    vt = np.where(vr > 0, vr, fill)[idx]
    stop_rows = np.flatnonzero(stop_s > 0)
    stop_pos = np.clip(np.round(s_m[stop_rows] / ds_m).astype(int), 0, len(s) - 1)
    vt[stop_pos] = 0.0
    vt[0] = 0.0
    v2 = vt**2
    fwd = 2 * accel_mps2 * s + np.minimum.accumulate(v2 - 2 * accel_mps2 * s)
    bwd = -2 * decel_mps2 * s + np.minimum.accumulate((v2 + 2 * decel_mps2 * s)[::-1])[::-1]
    v = np.sqrt(np.clip(np.minimum(np.minimum(fwd, bwd), v2), 0, None))
    v_mid = np.maximum(0.5 * (v[1:] + v[:-1]), 0.05)
    t = np.concatenate([[0.0], np.cumsum(ds_m / v_mid)])
    g = grade_rad[idx]
    dwell = np.zeros_like(s)
    dwell[stop_pos] = stop_s[stop_rows]
    shift = np.cumsum(dwell)  # time after each stop point moves on by the dwell
    t_after = t + shift
    t_before = t_after - dwell
    has = dwell > 0
    tt = np.concatenate([t_before, t_after[has]])
    vv = np.concatenate([v, v[has]])
    gg = np.concatenate([g, g[has]])
    order = np.argsort(tt, kind="stable")
    tt, vv, gg = tt[order], vv[order], gg[order]
    keep = np.concatenate([[True], np.diff(tt) > 1e-9])
    return tt[keep], vv[keep], gg[keep]


def _read_vdri(path: Path) -> tuple[FloatArray, FloatArray, FloatArray]:
    rows = np.genfromtxt(path, delimiter=",", skip_header=1, encoding="utf-8-sig")
    s, v, grad, stop = rows[:, 0], rows[:, 1] * KMH_TO_MPS, np.arctan(rows[:, 2] / 100.0), rows[:, 3]
    return distance_profile_to_time(s, v, grad, stop)


def _read_mat(path: Path) -> tuple[FloatArray, FloatArray, FloatArray]:
    d = scipy.io.loadmat(path)
    if "cyc_mph" not in d:
        raise CycleError(f"{path.name}: ADVISOR cycle must contain 'cyc_mph', found {sorted(d)}")
    c = np.asarray(d["cyc_mph"], dtype=float)
    t = c[:, 0] - c[0, 0]
    return t, np.clip(c[:, 1] * MPH_TO_MPS, 0, None), np.zeros_like(t)


def _read_csv(path: Path) -> tuple[FloatArray, FloatArray, FloatArray]:
    with path.open(encoding="utf-8-sig", newline="") as fh:
        header = next(csv.reader(fh))
    cols = [h.strip() for h in header]
    data = np.genfromtxt(path, delimiter=",", skip_header=1, encoding="utf-8-sig")
    data = np.atleast_2d(data)
    if {"cycSecs", "cycMps"} <= set(cols):
        t, v = data[:, cols.index("cycSecs")], data[:, cols.index("cycMps")]
        g = np.arctan(data[:, cols.index("cycGrade")]) if "cycGrade" in cols else np.zeros_like(t)
    elif {"time_s", "speed_mps"} <= set(cols):
        t, v = data[:, cols.index("time_s")], data[:, cols.index("speed_mps")]
        g = data[:, cols.index("grade_rad")] if "grade_rad" in cols else np.zeros_like(t)
    else:
        raise CycleError(
            f"{path.name}: CSV cycle needs columns time_s,speed_mps[,grade_rad] (or FASTSim "
            f"cycSecs,cycMps[,cycGrade]); found {cols}"
        )
    return t - t[0], v, g


def load_cycle(name_or_path: str | Path) -> DriveCycle:
    """Load a shipped cycle by catalogue name (:func:`list_cycles`) or a ``.vdri``/``.mat``/``.csv`` file.

    Raises
    ------
    CycleError
        Unknown name, missing file, unsupported format or malformed content.
    """
    key = str(name_or_path)
    if key in CATALOGUE:
        rel, source, licence, desc = CATALOGUE[key]
        path, name = CYCLES_DIR / rel, key
    else:
        path = Path(key)
        if not path.is_file():
            raise CycleError(f"cycle {key!r} is neither a shipped cycle ({', '.join(CATALOGUE)}) nor a file")
        name, source, licence, desc = path.stem, str(path), "", "user file"
    readers = {".vdri": _read_vdri, ".mat": _read_mat, ".csv": _read_csv}
    reader = readers.get(path.suffix.lower())
    if reader is None:
        raise CycleError(f"cycle file {path.name!r}: unsupported extension, expected one of {sorted(readers)}")
    t, v, g = reader(path)
    return DriveCycle(name, np.asarray(t, float), np.asarray(v, float), np.asarray(g, float), source, licence, desc)


def _final_deceleration_start(v: FloatArray) -> int:
    """Index where the last monotone decrease of ``v`` (to its end) begins."""
    rising = np.flatnonzero(np.diff(v) > 0)
    return int(rising[-1] + 1) if rising.size else 0


def modify_cycle(
    cycle: DriveCycle, stop_speed_mps: float = 0.5, duration_s: float | None = None, dt_s: float = 0.1
) -> DriveCycle:
    """The thesis's stop-free cycle (§3.3.1, Figs 3-16/3-17) from any cycle.

    The cycle is split at its stops (speed below ``stop_speed_mps``). From every moving section the
    final deceleration to a stop is removed; the remaining sections are re-joined so that speed is
    continuous: each following section enters at the first sample where its speed reaches the end
    speed of the kept cycle so far (sections that never reach it are dropped). The result starts from
    the cycle's first move-off, so it begins at (near) rest and never stops again. Acceleration may
    be discontinuous at the joins, as in the thesis.

    Raises
    ------
    CycleError
        If the cycle never moves.
    """
    c = cycle.resample(dt_s)
    v = c.speed_mps
    moving = v >= stop_speed_mps
    if not np.any(moving):
        raise CycleError(f"cycle {cycle.name!r} never exceeds {stop_speed_mps} m/s; nothing to keep")
    edges = np.diff(np.concatenate([[0], moving.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    pieces_v: list[FloatArray] = []
    pieces_g: list[FloatArray] = []
    v_end = None
    prev_end = 0
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):  # loop over sections (a handful), not samples
        # start from the slowest (last, on ties) standstill sample before the move-off, so the cycle starts at rest
        a0 = a - 1 - int(np.argmin(v[prev_end:a][::-1])) if a > prev_end else a
        prev_end = b
        seg_v, seg_g = v[a0:b], c.grade_rad[a0:b]
        if b < len(v):  # the section ends in a stop: drop its final deceleration
            cut = _final_deceleration_start(seg_v)
            seg_v, seg_g = seg_v[: cut + 1], seg_g[: cut + 1]
        if seg_v.size < 2:
            continue
        if v_end is not None:
            reach = np.flatnonzero(seg_v >= v_end)
            if reach.size == 0:
                continue
            seg_v, seg_g = seg_v[reach[0] :], seg_g[reach[0] :]
            if seg_v.size == 0:
                continue
        pieces_v.append(seg_v)
        pieces_g.append(seg_g)
        v_end = float(seg_v[-1])
    sv, sg = np.concatenate(pieces_v), np.concatenate(pieces_g)
    t = (dt_s * np.arange(sv.size)).astype(np.float64)
    out = DriveCycle(
        f"{cycle.name}-modified",
        t,
        sv,
        sg,
        cycle.source,
        cycle.licence,
        f"{cycle.description} with stops removed (thesis §3.3.1)",
    )
    return out.truncate(duration_s) if duration_s is not None else out


def limit_deceleration(cycle: DriveCycle, max_decel_mps2: float) -> DriveCycle:
    """A coastable version of ``cycle``: decelerations limited to ``max_decel_mps2`` [m/s²] by raising speed.

    The thesis's drivers had no brake pedal (§3.3.1); a cycle whose decelerations exceed the truck's
    coast-down (rolling resistance + drag, ≈ 0.1 m/s² for Table 3-1) cannot be followed, and a lead
    vehicle braking harder than that cannot be followed without collision. ``v'(t) = max_{τ ≤ t}
    (v(τ) + d τ) − d t`` (a running maximum) is the smallest speed profile ≥ v that decelerates at most
    at ``d``.
    """
    if not max_decel_mps2 > 0:
        raise CycleError(f"max_decel_mps2 must be > 0, got {max_decel_mps2!r}")
    t = cycle.t_s - cycle.t_s[0]
    v = np.maximum.accumulate(cycle.speed_mps + max_decel_mps2 * t) - max_decel_mps2 * t
    return DriveCycle(
        cycle.name + f"-coast{max_decel_mps2:g}",
        cycle.t_s.copy(),
        v,
        cycle.grade_rad.copy(),
        cycle.source,
        cycle.licence,
        cycle.description + f", decelerations <= {max_decel_mps2:g} m/s²",
    )


#: The stand-in for the thesis's modified Millbrook Suburban cycle (not available as a table): the CSHVR
#: suburban heavy-vehicle route, stops removed (§3.3.1), 240 s, made coastable at 0.1 m/s².
REFERENCE_CYCLE = ("cshvr", 240.0, 0.1)


def reference_cycle(dt_s: float = 0.02) -> DriveCycle:
    """The 4-minute stop-free, coastable suburban cycle used for the thesis-style experiments, at ``dt_s``."""
    name, duration_s, decel = REFERENCE_CYCLE
    return limit_deceleration(modify_cycle(load_cycle(name), duration_s=duration_s), decel).resample(dt_s)
