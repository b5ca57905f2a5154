"""Reader of the DrivePlotR naturalistic-driving drives (28 real car drives, Iowa/Nebraska, 1 Hz GPS + IMU).

The file ``pipelines/data/trips/driveplotr-nds-28-drives.csv`` is the ``nds_data`` set of the DrivePlotR R
package (hardtme/DrivePlotR, MIT licence, ``LICENSE-MIT-DrivePlotR.md``); its columns and units are those of
the package's ``R/data.R``: one row per second, ``drive`` (a drive = engine start to stop), ``time_cst``
(epoch seconds), ``gps_lat``/``gps_long`` [deg, WGS84], ``gps_elevation`` [m], ``gps_heading_raw`` [deg,
clockwise from north], ``gps_fix`` (3 = 3-D fix), ``speed_mph`` [mph, GPS], ``distance_miles`` [mi travelled
in the row's second], ``accel_x`` (longitudinal, forward positive), ``accel_y`` (lateral, **right** positive
— checked against the GPS yaw rate: corr(accel_y, left-positive v·ψ̇) ≈ −0.8 on every long drive), ``accel_z``
[g], gyro rates, and ``engine_rpm``/``engine_throttle`` from the car's OBD port on some drives.

:func:`read_driveplotr` turns each drive into a phone-only :class:`~pipelines.tripdata.RawTrip` in the
logger's wire units (:mod:`pipelines.signals`): ``latitude``, ``longitude``, ``altitude``, ``bearing``,
``gps_speed`` [m/s], ``accel_long``/``accel_lat``/``accel_vert`` [m/s², lateral left positive as the SRF
logger's phone] and ``ignition`` on/off at the drive's first/last sample. The car's OBD engine speed is
left out unless asked for (it is not a truck's FMS: no torque, no fuel, no gears of a known gearbox).
:func:`write_drive_csvs` writes them in the long CSV format ``haulwise replay`` posts like a logger;
:func:`drive_references` gives each drive's own figures (distance, path, gaps) to check results against.

Command line: ``python -m pipelines.iotools.driveplotr [CSV] --out DIR`` writes ``DIR/drive-<n>.csv``.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines import DATA_DIR
from pipelines.tripdata import RawTrip, from_columns, write_long_csv

FloatArray = npt.NDArray[np.float64]

#: the copy of the DrivePlotR drives shipped with the project
DRIVEPLOTR_CSV = DATA_DIR / "trips" / "driveplotr-nds-28-drives.csv"
MPH_MPS = 0.44704  # [m/s per mph]
MILE_M = 1609.344  # [m per mile]
G_STD = 9.80665  # [m/s² per g]
EARTH_RADIUS_M = 6371008.8  # mean Earth radius (IUGG) [m]
#: columns the reader needs
REQUIRED = ("drive", "time_cst", "gps_lat", "gps_long", "gps_elevation", "gps_heading_raw", "gps_fix", "speed_mph")


class DrivePlotRError(ValueError):
    """The file is not a DrivePlotR drive table (names the column or value at fault)."""


def load_table(path: str | Path = DRIVEPLOTR_CSV) -> pd.DataFrame:
    """The drive table sorted by drive and time; raises :class:`DrivePlotRError` if a needed column is missing."""
    df = pd.read_csv(path)
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise DrivePlotRError(f"{path}: missing DrivePlotR column(s) {missing}")
    if df["drive"].isna().any():
        raise DrivePlotRError(f"{path}: column 'drive' has empty values")
    t = pd.to_numeric(df["time_cst"], errors="coerce")
    if t.isna().any():
        bad = int(np.flatnonzero(t.isna().to_numpy())[0])
        raise DrivePlotRError(
            f"{path}: column 'time_cst' row {bad + 2} is not epoch seconds: {df['time_cst'].iloc[bad]!r}"
        )
    return df.assign(time_cst=t, drive=df["drive"].astype(int)).sort_values(["drive", "time_cst"], kind="stable")


def _drive_trip(g: pd.DataFrame, drive: int, *, obd: bool) -> RawTrip:
    t = g["time_cst"].to_numpy(np.float64)
    fix = g["gps_fix"].to_numpy(np.float64) >= 2  # 2-D or 3-D fix
    cols: dict[str, tuple[FloatArray, FloatArray]] = {}

    def put(name: str, values: npt.ArrayLike, ok: npt.ArrayLike | None = None) -> None:
        v = np.asarray(values, dtype=np.float64)
        m = np.isfinite(v) if ok is None else np.isfinite(v) & np.asarray(ok, dtype=bool)
        if m.any():
            cols[name] = (t[m], v[m])

    put("latitude", g["gps_lat"], fix)
    put("longitude", g["gps_long"], fix)
    put("altitude", g["gps_elevation"], fix)
    put("bearing", np.mod(g["gps_heading_raw"].to_numpy(np.float64), 360.0), fix)
    put("gps_speed", g["speed_mph"].to_numpy(np.float64) * MPH_MPS)
    if "accel_x" in g:
        put("accel_long", g["accel_x"].to_numpy(np.float64) * G_STD)
    if "accel_y" in g:
        put("accel_lat", -g["accel_y"].to_numpy(np.float64) * G_STD)  # right positive → left positive
    if "accel_z" in g:
        put("accel_vert", g["accel_z"].to_numpy(np.float64) * G_STD)
    if obd and "engine_rpm" in g:
        put("engine_speed", g["engine_rpm"])
    cols["ignition"] = (np.array([t[0], t[-1]]), np.array([1.0, 0.0]))
    return from_columns(cols, {"source": "DrivePlotR nds_data", "drive": drive, "trip_code": f"driveplotr-{drive}"})


def read_driveplotr(path: str | Path = DRIVEPLOTR_CSV, *, obd: bool = False) -> dict[int, RawTrip]:
    """Every drive of the file as a phone-only :class:`RawTrip` (module docstring), keyed by drive number.

    ``obd`` adds the car's OBD engine speed where it was logged (``engine_speed``, rpm).
    """
    df = load_table(path)
    return {int(d): _drive_trip(g, int(d), obd=obd) for d, g in df.groupby("drive", sort=True)}


@dataclass(frozen=True)
class DriveReference:
    """A drive's own figures, computed from the source columns alone.

    Attributes
    ----------
    drive, n_samples : drive number and rows
    t_start_s, t_end_s : first and last time [epoch s]
    distance_m : the source's distance: Σ ``distance_miles`` (its GPS speed × 1 s per row; outages add nothing) [m]
    speed_integral_m : trapezoid integral of ``speed_mph`` over rows at most ``max_step_s`` apart [m]
    path_m : haversine length of the fixes' path over the same steps [m]
    gaps : number of outages (steps longer than ``max_step_s``) and their total [s]
    """

    drive: int
    n_samples: int
    t_start_s: float
    t_end_s: float
    distance_m: float
    speed_integral_m: float
    path_m: float
    n_gaps: int
    gap_s: float


def haversine_m(lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike) -> FloatArray:
    """Great-circle length of each step between consecutive points [m] (spherical Earth, mean radius)."""
    la = np.radians(np.asarray(lat_deg, dtype=np.float64))
    lo = np.radians(np.asarray(lon_deg, dtype=np.float64))
    h = np.sin(np.diff(la) / 2) ** 2 + np.cos(la[1:]) * np.cos(la[:-1]) * np.sin(np.diff(lo) / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))


def drive_references(path: str | Path = DRIVEPLOTR_CSV, *, max_step_s: float = 2.0) -> dict[int, DriveReference]:
    """Each drive's own distance figures (:class:`DriveReference`), keyed by drive number."""
    out: dict[int, DriveReference] = {}
    for d, g in load_table(path).groupby("drive", sort=True):
        t = g["time_cst"].to_numpy(np.float64)
        dt = np.diff(t)
        step = (dt > 0) & (dt <= max_step_s)
        v = g["speed_mph"].to_numpy(np.float64) * MPH_MPS
        vi = 0.5 * (v[1:] + v[:-1]) * dt
        hv = haversine_m(g["gps_lat"].to_numpy(np.float64), g["gps_long"].to_numpy(np.float64))
        dist = g["distance_miles"].to_numpy(np.float64) if "distance_miles" in g else np.full(t.size, np.nan)
        out[int(d)] = DriveReference(
            int(d),
            int(t.size),
            float(t[0]),
            float(t[-1]),
            float(np.nansum(dist) * MILE_M),
            float(np.nansum(vi[step])),
            float(np.nansum(hv[step])),
            int(np.count_nonzero(dt > max_step_s)),
            float(dt[dt > max_step_s].sum()),
        )
    return out


def write_drive_csvs(trips: Mapping[int, RawTrip], out_dir: str | Path) -> list[Path]:
    """Write each drive as ``out_dir/drive-<n>.csv`` in the long CSV format of ``haulwise replay``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for d, trip in sorted(trips.items()):
        p = out / f"drive-{d}.csv"
        write_long_csv(trip, p)
        paths.append(p)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="DrivePlotR drives → long CSV trip files for `haulwise replay`")
    ap.add_argument("csv", nargs="?", default=str(DRIVEPLOTR_CSV))
    ap.add_argument("--out", required=True, help="folder for drive-<n>.csv")
    ap.add_argument("--obd", action="store_true", help="include the car's OBD engine speed")
    a = ap.parse_args(argv)
    paths = write_drive_csvs(read_driveplotr(a.csv, obd=a.obd), a.out)
    print(f"wrote {len(paths)} drives to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
