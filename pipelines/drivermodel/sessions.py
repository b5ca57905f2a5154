"""Driving-simulator sessions: the CSV format, validation, metrics and cost diagrams (thesis §3.4, eq 3.45).

CSV format (one session per file, header row, SI units, comment lines starting with ``#`` allowed):

==========================  ========  ===========================================================
column                      required  meaning
==========================  ========  ===========================================================
``time_s``                  yes       sample time [s], strictly increasing (the simulator logs 50 Hz)
``pedal_position_rad``      yes       pedal angle φ [rad], 0 … φ_max (0.36)
``pedal_force_n``           yes       driver's force on the pad [N], ≥ 0
``feedback_force_n``        yes       feedback (AAP motor) force at the pad [N]; 0 when unassisted
``speed_mps``               yes       vehicle speed [m/s]
``position_m``              no        vehicle position [m] (integrated from speed when absent)
``target_speed_mps``        no        the drive cycle's target speed [m/s] (drive-cycle sessions)
``lead_position_m``         no        lead-vehicle position [m], same frame (car-following sessions)
==========================  ========  ===========================================================

A session with ``lead_position_m`` is a car-following session; otherwise it needs
``target_speed_mps``. Wrong units are detected by range: a pedal column above 0.5 rad is
percent (or degrees), a speed above 45 m/s is km/h.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pipelines.drivermodel.errors import SessionFormatError
from pipelines.drivermodel.tasks import (
    DriveMetrics,
    Headway,
    Scenario,
    SimulationResult,
    TaskKind,
    drive_metrics,
)
from pipelines.drivermodel.vehicle import initial_state

FloatArray = npt.NDArray[np.float64]

REQUIRED_COLUMNS = ("time_s", "pedal_position_rad", "pedal_force_n", "feedback_force_n", "speed_mps")
OPTIONAL_COLUMNS = ("position_m", "target_speed_mps", "lead_position_m")
MIN_DURATION_S = 20.0
MIN_SAMPLES = 100
MAX_PEDAL_RAD = 0.5
MAX_SPEED_MPS = 45.0
MAX_FORCE_N = 1000.0


@dataclass(frozen=True)
class Session:
    """One simulator session (or a recorded drive) on its own time grid.

    Attributes
    ----------
    t_s, pedal_rad, pedal_force_n, feedback_force_n, speed_mps, position_m : (n,) traces
    target_speed_mps : (n,) drive-cycle target or None
    lead_position_m : (n,) lead-vehicle position or None
    name : label (file stem, driver/run id)
    """

    t_s: FloatArray
    pedal_rad: FloatArray
    pedal_force_n: FloatArray
    feedback_force_n: FloatArray
    speed_mps: FloatArray
    position_m: FloatArray
    target_speed_mps: FloatArray | None = None
    lead_position_m: FloatArray | None = None
    name: str = "session"

    def __post_init__(self) -> None:
        validate_session_arrays(self)

    @property
    def task(self) -> TaskKind:
        """Car following when the lead vehicle is recorded, else drive-cycle following."""
        return TaskKind.CAR_FOLLOWING if self.lead_position_m is not None else TaskKind.DRIVE_CYCLE

    @property
    def dt_s(self) -> float:
        return float(np.median(np.diff(self.t_s)))

    @property
    def assisted(self) -> bool:
        return bool(np.any(np.abs(self.feedback_force_n) > 1e-9))

    def resample(self, dt_s: float) -> Session:
        """The session on a uniform grid of ``dt_s`` from its first sample (linear interpolation)."""
        t = self.t_s[0] + dt_s * np.arange(int(np.floor((self.t_s[-1] - self.t_s[0]) / dt_s + 1e-9)) + 1)

        def f(a: FloatArray) -> FloatArray:
            return np.interp(t, self.t_s, a)

        def f_opt(a: FloatArray | None) -> FloatArray | None:
            return None if a is None else f(a)

        return Session(
            t - t[0],
            f(self.pedal_rad),
            f(self.pedal_force_n),
            f(self.feedback_force_n),
            f(self.speed_mps),
            f(self.position_m),
            f_opt(self.target_speed_mps),
            f_opt(self.lead_position_m),
            self.name,
        )

    def scenario(self, dt_s: float | None = None) -> Scenario:
        """The task the session's driver performed, as a :class:`Scenario` on a uniform grid.

        The model starts from the recorded initial state (pedal, speed, position).
        """
        s = self.resample(dt_s or self.dt_s)
        x0 = initial_state(
            speed_mps=float(s.speed_mps[0]), position_m=float(s.position_m[0]), pedal_rad=float(s.pedal_rad[0])
        )
        if s.task is TaskKind.CAR_FOLLOWING:
            lead = s.lead_position_m
            assert lead is not None  # the car-following task is the one with a lead vehicle
            dt = s.dt_s
            v_lead = np.empty_like(lead)  # inverse of the position integration in car_following_scenario
            v_lead[:-1] = np.diff(lead) / dt
            v_lead[-1] = v_lead[-2]
            return Scenario(TaskKind.CAR_FOLLOWING, dt, np.clip(v_lead, 0, None), lead, x0)
        if s.target_speed_mps is None:
            raise SessionFormatError(
                f"{self.name}: a drive-cycle session needs target_speed_mps (or lead_position_m for car following)"
            )
        return Scenario(TaskKind.DRIVE_CYCLE, s.dt_s, s.target_speed_mps, None, x0)


def validate_session_arrays(s: Session) -> None:
    """Check shapes, finiteness, monotonic time, units by range and length (raises :class:`SessionFormatError`)."""
    n = s.t_s.shape[0]
    cols = {
        "time_s": s.t_s,
        "pedal_position_rad": s.pedal_rad,
        "pedal_force_n": s.pedal_force_n,
        "feedback_force_n": s.feedback_force_n,
        "speed_mps": s.speed_mps,
        "position_m": s.position_m,
        "target_speed_mps": s.target_speed_mps,
        "lead_position_m": s.lead_position_m,
    }
    for name, a in cols.items():
        if a is None:
            continue
        if a.ndim != 1 or a.shape[0] != n:
            raise SessionFormatError(f"{s.name}: column {name} must have {n} samples, got shape {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise SessionFormatError(f"{s.name}: column {name} has a non-finite value at row {int(bad[0])}")
    dt = np.diff(s.t_s)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0])
        raise SessionFormatError(
            f"{s.name}: time_s must be strictly increasing; row {i + 1} has {s.t_s[i + 1]!r} after {s.t_s[i]!r}"
        )
    if n < MIN_SAMPLES or s.t_s[-1] - s.t_s[0] < MIN_DURATION_S:
        raise SessionFormatError(
            f"{s.name}: too short to analyse or fit: {n} samples over "
            f"{s.t_s[-1] - s.t_s[0]:.1f} s, expected >= {MIN_SAMPLES} samples and "
            f">= {MIN_DURATION_S:.0f} s"
        )
    pmax, pmin = float(np.max(s.pedal_rad)), float(np.min(s.pedal_rad))
    if pmax > MAX_PEDAL_RAD:
        raise SessionFormatError(
            f"{s.name}: pedal_position_rad reaches {pmax:.3g}, expected radians in "
            f"[0, 0.36]; the column looks like percent or degrees"
        )
    if pmin < -0.05:
        raise SessionFormatError(f"{s.name}: pedal_position_rad has {pmin:.3g}, expected >= 0 rad")
    for name in ("speed_mps", "target_speed_mps"):
        a = cols[name]
        if a is not None and float(np.max(a)) > MAX_SPEED_MPS:
            raise SessionFormatError(
                f"{s.name}: {name} reaches {float(np.max(a)):.3g}, expected m/s <= "
                f"{MAX_SPEED_MPS:.0f}; the column looks like km/h"
            )
        if a is not None and float(np.min(a)) < -0.5:
            raise SessionFormatError(f"{s.name}: {name} has {float(np.min(a)):.3g}, expected >= 0 m/s")
    for name in ("pedal_force_n", "feedback_force_n"):
        m = float(np.max(np.abs(cols[name])))  # type: ignore[arg-type]
        if m > MAX_FORCE_N:
            raise SessionFormatError(f"{s.name}: |{name}| reaches {m:.3g}, expected newtons <= {MAX_FORCE_N:.0f}")
    if s.target_speed_mps is None and s.lead_position_m is None:
        raise SessionFormatError(
            f"{s.name}: needs target_speed_mps (drive cycle) or lead_position_m (car following); found neither"
        )


def _position_from_speed(t_s: FloatArray, v: FloatArray) -> FloatArray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t_s))])


def parse_session_csv(text: str, name: str = "session") -> Session:
    """Parse the session CSV format (module docstring) from text (what the API receives).

    Raises
    ------
    SessionFormatError
        Missing columns, unparsable values, non-monotonic time, wrong units, too short.
    """
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise SessionFormatError(f"{name}: empty session file")
    reader = csv.reader(io.StringIO("\n".join(lines)))
    header = [h.strip() for h in next(reader)]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise SessionFormatError(
            f"{name}: missing column(s) {', '.join(missing)}; required: {', '.join(REQUIRED_COLUMNS)}"
        )
    rows = list(reader)
    try:
        data = np.array([[float(x) for x in r] for r in rows], dtype=float)
    except ValueError as exc:
        raise SessionFormatError(f"{name}: non-numeric value ({exc})") from exc
    if data.ndim != 2 or data.shape[0] == 0 or data.shape[1] != len(header):
        raise SessionFormatError(f"{name}: every row must have {len(header)} values")

    def col(c: str) -> FloatArray | None:
        return data[:, header.index(c)].copy() if c in header else None

    def req(c: str) -> FloatArray:  # a REQUIRED_COLUMNS column (checked above) or zeros
        a = col(c)
        return np.zeros(data.shape[0]) if a is None else a

    t = req("time_s")
    v = req("speed_mps")
    pos = col("position_m")
    if pos is None and t.size > 1 and np.all(np.diff(t) > 0):
        pos = _position_from_speed(t, v)
    elif pos is None:
        pos = np.zeros_like(t)
    return Session(
        t,
        req("pedal_position_rad"),
        req("pedal_force_n"),
        req("feedback_force_n"),
        v,
        pos,
        col("target_speed_mps"),
        col("lead_position_m"),
        name,
    )


def read_session_csv(path: str | Path) -> Session:
    """Read a session CSV file (format in the module docstring); see :func:`parse_session_csv`."""
    p = Path(path)
    if not p.is_file():
        raise SessionFormatError(f"session file {str(p)!r} does not exist")
    return parse_session_csv(p.read_text(encoding="utf-8-sig"), name=p.stem)


def session_to_csv(s: Session) -> str:
    """Serialise a session to the CSV format (inverse of :func:`parse_session_csv`)."""
    cols: dict[str, FloatArray | None] = {
        "time_s": s.t_s,
        "pedal_position_rad": s.pedal_rad,
        "pedal_force_n": s.pedal_force_n,
        "feedback_force_n": s.feedback_force_n,
        "speed_mps": s.speed_mps,
        "position_m": s.position_m,
        "target_speed_mps": s.target_speed_mps,
        "lead_position_m": s.lead_position_m,
    }
    names = [k for k, v in cols.items() if v is not None]
    arr = np.column_stack([v for v in cols.values() if v is not None])
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, arr, delimiter=",", fmt="%.10g")
    return buf.getvalue()


def write_session_csv(s: Session, path: str | Path) -> None:
    """Write a session CSV file."""
    Path(path).write_text(session_to_csv(s), encoding="utf-8")


def session_from_result(
    r: SimulationResult,
    name: str = "synthetic",
    measurement_noise: tuple[float, float] = (0, 0),
    rng: np.random.Generator | None = None,
) -> Session:
    """A session recorded from a simulated run (e.g. synthetic ground-truth sessions for identifiability).

    ``measurement_noise = (σ_pedal [rad], σ_speed [m/s])`` adds sensor noise (needs ``rng``).
    """
    phi, v = r.pedal_rad.copy(), r.speed_mps.copy()
    if any(measurement_noise):
        if rng is None:
            raise SessionFormatError("measurement noise requested but no np.random.Generator given")
        phi = np.clip(phi + measurement_noise[0] * rng.standard_normal(phi.size), 0, None)
        v = np.clip(v + measurement_noise[1] * rng.standard_normal(v.size), 0, None)
    f1 = np.concatenate([r.driver_force_n, r.driver_force_n[-1:]])
    f2 = np.concatenate([r.feedback_force_n, r.feedback_force_n[-1:]])
    target = None if r.lead_position_m is not None else r.target_speed_mps
    return Session(r.t_s, phi, f1, f2, v, r.position_m, target, r.lead_position_m, name)


def estimate_headway(s: Session, t_from_s: float = 60.0, t_to_s: float = 240.0) -> Headway:
    """The driver's constant-time-headway target ``gap ≈ t_THW v + l_THW`` (eq 3.38) by least squares over 60–240 s.

    Falls back to the mean THW of eq 3.45 with ``l_THW = 0`` when speed hardly varies.
    """
    if s.lead_position_m is None:
        raise SessionFormatError(f"{s.name}: headway needs lead_position_m (a car-following session)")
    gap = s.lead_position_m - s.position_m
    sel = (s.t_s >= t_from_s) & (s.t_s <= t_to_s) & (s.speed_mps > 0.5)
    if sel.sum() < 10:
        sel = s.speed_mps > 0.5
    if sel.sum() < 10:
        raise SessionFormatError(f"{s.name}: the vehicle hardly moves; cannot estimate the headway target")
    v, g = s.speed_mps[sel], gap[sel]
    if np.std(v) > 0.5:
        t_thw, l_thw = np.linalg.lstsq(np.column_stack([v, np.ones_like(v)]), g, rcond=None)[0]
        if 0 <= t_thw <= 10 and 0 <= l_thw <= 200:
            return Headway(float(t_thw), float(l_thw))
    return Headway(float(np.clip(np.mean(g / v), 0, 10)), 0.0)


def session_metrics(s: Session, headway: Headway | None = None) -> DriveMetrics:
    """RMS pedal force, RMS speed error, RMS following-distance error, peak pedal and mean THW (§3.4, eq 3.45).

    For car following the speed error is against the lead vehicle's speed and the distance error is
    about the driver's own headway target (:func:`estimate_headway` unless given), as in §3.4.5.
    """
    if s.task is TaskKind.CAR_FOLLOWING:
        hw = headway or estimate_headway(s)
        target = np.clip(np.gradient(s.lead_position_m, s.t_s), 0, None)  # type: ignore[arg-type]
    else:
        hw = headway or Headway()
        target = s.target_speed_mps
    return drive_metrics(
        s.t_s,
        s.speed_mps,
        target,
        s.pedal_rad,
        s.pedal_force_n,
        s.feedback_force_n,
        s.position_m,
        s.lead_position_m,
        hw,
    )


def cost_diagram_png(points: dict[str, DriveMetrics], task: TaskKind = TaskKind.DRIVE_CYCLE) -> bytes:
    """Cost diagram (Figs 3-24, 3-31): RMS pedal force against RMS speed (or distance) error per driver, PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    for label, m in points.items():
        err = m.rms_distance_error_m if task is TaskKind.CAR_FOLLOWING else m.rms_speed_error_mps
        if err is None:  # the session did not record the task's reference (no point to place)
            continue
        ax.scatter([err], [m.rms_pedal_force_n], label=label)
    ax.set_xlabel("RMS following-distance error [m]" if task is TaskKind.CAR_FOLLOWING else "RMS speed error [m/s]")
    ax.set_ylabel("RMS pedal force [N]")
    ax.legend(fontsize=7)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def driver_metrics(sessions: list[Session], headway: Headway | None = None) -> DriveMetrics:
    """Per-driver summary: the mean of each session metric over the driver's runs (§3.4: three runs each)."""
    if not sessions:
        raise SessionFormatError("driver_metrics needs at least one session")
    ms = [session_metrics(s, headway) for s in sessions]

    def mean(name: str) -> float | None:
        vals = [getattr(m, name) for m in ms if getattr(m, name) is not None]
        return float(np.mean(vals)) if vals else None

    return DriveMetrics(**{k: mean(k) for k in DriveMetrics.__dataclass_fields__})  # type: ignore[arg-type]
