"""Engine model of the emulated DAF CF85: the VECTO generic 40 t engine scaled to thesis Table 2-2.

The emulator must be a *physical* model, not a replay of the thesis's fitted (speed, pedal) maps
(eqs. 2.3 and 2.5), so that fitting those maps back is a real test. Fuel therefore comes from a real
engine's steady-state fuel map — the VECTO generic 40 t long-haul engine (``.vmap``: engine speed
[rpm] × torque [N m] → fuel [g/h]; ``.vfld``: full-load and drag torque, PT1 torque build-up time) —
scaled to the DAF's Table 2-2 limits: 2100 N m between 104 and 151 rad/s and 320 kW between 151 and
178 rad/s. The VECTO engine's torque plateau (1000–1400 rpm ≈ 105–147 rad/s) already coincides with
Table 2-2's, so only the torque axis is scaled (by 2100/2300); fuel is scaled by the same factor, which
keeps the brake-specific fuel consumption at equal relative load.

Full-load torque (the limit the pedal scales, thesis eq. 3.1 ``T = φ/φ_max · T_max(ω)``)::

    T_full(ω) = min(T_max, P_max / ω)        for ω_T1 ≤ ω ≤ ω_P2     (Table 2-2)
              = VECTO shape × scale          below ω_T1 (turbo lag region)
              → 0 linearly up to the governed speed above ω_P2
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pipelines import DATA_DIR
from pipelines.truck import DAF_CF85, TruckSpec

FloatArray = npt.NDArray[np.float64]

VECTO_DIR = DATA_DIR / "vehicles" / "vecto-40t-long-haul"
DIESEL_DENSITY_KGPL = 0.835  # [kg/L] EN 590 diesel at 15 °C
_RPM = 2.0 * np.pi / 60.0


@dataclass(frozen=True)
class EngineMap:
    """Tabulated engine on regular grids (so the time-stepping core can interpolate bilinearly).

    Attributes
    ----------
    speed_radps : regular engine-speed grid [rad/s], shape (n,)
    torque_nm : regular torque grid [N m], shape (m,), from 0 upward
    fuel_gph : fuel mass rate on the grid [g/h], shape (n, m)
    full_torque_nm : full-load torque on ``speed_radps`` [N m], shape (n,)
    drag_torque_nm : motoring (drag) torque on ``speed_radps`` [N m] (negative), shape (n,)
    pt1_s : torque build-up time constant on ``speed_radps`` [s], shape (n,)
    idle_radps : idle speed [rad/s]
    inertia_kgm2 : engine rotational inertia [kg m²]
    """

    speed_radps: FloatArray
    torque_nm: FloatArray
    fuel_gph: FloatArray
    full_torque_nm: FloatArray
    drag_torque_nm: FloatArray
    pt1_s: FloatArray
    idle_radps: float
    inertia_kgm2: float

    def full_torque(self, speed_radps: npt.ArrayLike) -> FloatArray:
        """Full-load torque [N m] at engine speed [rad/s] (linear in the table, 0 outside its range)."""
        return np.interp(
            np.asarray(speed_radps, dtype=np.float64), self.speed_radps, self.full_torque_nm, left=0.0, right=0.0
        )

    def drag_torque(self, speed_radps: npt.ArrayLike) -> FloatArray:
        """Motoring torque [N m] (≤ 0) at engine speed [rad/s]."""
        return np.interp(np.asarray(speed_radps, dtype=np.float64), self.speed_radps, self.drag_torque_nm)

    def fuel_rate_gph(self, speed_radps: npt.ArrayLike, torque_nm: npt.ArrayLike) -> FloatArray:
        """Fuel mass rate [g/h] at engine speed [rad/s] and brake torque [N m], bilinear on the grid.

        Negative torque (motoring, overrun fuel cut-off) burns nothing; speed and torque are clamped
        to the grid.
        """
        w = np.clip(np.asarray(speed_radps, dtype=np.float64), self.speed_radps[0], self.speed_radps[-1])
        tq = np.asarray(torque_nm, dtype=np.float64)
        tc = np.clip(tq, self.torque_nm[0], self.torque_nm[-1])
        dw = self.speed_radps[1] - self.speed_radps[0]
        dt = self.torque_nm[1] - self.torque_nm[0]
        fi = np.minimum((w - self.speed_radps[0]) / dw, self.speed_radps.shape[0] - 1.000001)
        fj = np.minimum((tc - self.torque_nm[0]) / dt, self.torque_nm.shape[0] - 1.000001)
        i = fi.astype(np.int64)
        j = fj.astype(np.int64)
        u = fi - i
        v = fj - j
        f = self.fuel_gph
        out = (
            (1 - u) * (1 - v) * f[i, j]
            + u * (1 - v) * f[i + 1, j]
            + (1 - u) * v * f[i, j + 1]
            + u * v * f[i + 1, j + 1]
        )
        return np.where(tq < 0.0, 0.0, out)

    def fuel_rate_lph(self, speed_radps: npt.ArrayLike, torque_nm: npt.ArrayLike) -> FloatArray:
        """Fuel volume rate [L/h] (diesel at :data:`DIESEL_DENSITY_KGPL`)."""
        return self.fuel_rate_gph(speed_radps, torque_nm) / (1000.0 * DIESEL_DENSITY_KGPL)


def _read_csv(path: Path) -> FloatArray:
    with open(path, encoding="utf-8-sig") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
    return np.array([[float(x) for x in r] for r in rows[1:]], dtype=np.float64)


def read_vecto_engine(directory: Path = VECTO_DIR) -> tuple[FloatArray, FloatArray]:
    """The raw VECTO tables: fuel map rows ``(rpm, N m, g/h)`` and full-load rows ``(rpm, Mfull, Mdrag, PT1 s)``.

    Raises ``FileNotFoundError`` naming the missing file.
    """
    vmap = sorted(directory.glob("*.vmap"))
    vfld = sorted(directory.glob("*.vfld"))
    if not vmap or not vfld:
        raise FileNotFoundError(f"no .vmap/.vfld VECTO engine files in {directory}")
    return _read_csv(vmap[0]), _read_csv(vfld[0])


def table_2_2_full_torque(speed_radps: npt.ArrayLike, spec: TruckSpec = DAF_CF85) -> FloatArray:
    """Table 2-2 limit: ``min(T_max, P_max/ω)`` [N m]; meaningful for ω_T1 ≤ ω ≤ ω_P2."""
    w = np.maximum(np.asarray(speed_radps, dtype=np.float64), 1e-9)
    return np.minimum(spec.max_torque_nm, spec.max_power_w / w)


def build_engine_map(
    spec: TruckSpec = DAF_CF85, directory: Path = VECTO_DIR, d_speed_radps: float = 2.0, d_torque_nm: float = 25.0
) -> EngineMap:
    """Scale the VECTO 40 t engine to ``spec`` (Table 2-2) on regular grids.

    Parameters
    ----------
    spec : the truck whose ``max_torque_nm``, ``torque_band_radps``, ``max_power_w``, ``power_band_radps``,
        ``idle_speed_radps`` and ``max_engine_speed_radps`` define the limits
    directory : VECTO engine directory (``.vmap``, ``.vfld``, ``.veng``)
    d_speed_radps, d_torque_nm : grid steps [rad/s], [N m]
    """
    fmap, fld = read_vecto_engine(directory)
    vecto_tmax = float(fld[:, 1].max())
    k_t = spec.max_torque_nm / vecto_tmax  # torque (and fuel) scale
    w_lo = min(spec.idle_speed_radps, fld[0, 0] * _RPM) * 0.9
    w_hi = spec.max_engine_speed_radps
    speed = np.arange(w_lo, w_hi + d_speed_radps, d_speed_radps)
    torque = np.arange(0.0, spec.max_torque_nm * 1.1 + d_torque_nm, d_torque_nm)
    # fuel: interpolate each VECTO speed line over torque (linear extrapolation above full load), then
    # across speed lines; torque axis scaled by k_t, fuel by k_t (equal BSFC at equal relative load)
    lines_rpm = np.unique(fmap[:, 0])
    per_line = np.empty((lines_rpm.shape[0], torque.shape[0]))
    for i, rpm in enumerate(lines_rpm):
        rows = fmap[(fmap[:, 0] == rpm) & (fmap[:, 1] >= 0)]
        tq = rows[:, 1] * k_t
        fu = rows[:, 2] * k_t
        slope = (fu[-1] - fu[-2]) / (tq[-1] - tq[-2])
        per_line[i] = np.where(torque <= tq[-1], np.interp(torque, tq, fu), fu[-1] + slope * (torque - tq[-1]))
    line_w = lines_rpm * _RPM
    fuel = np.empty((speed.shape[0], torque.shape[0]))
    for j in range(torque.shape[0]):
        col = per_line[:, j]
        s_lo = (col[1] - col[0]) / (line_w[1] - line_w[0])
        fuel[:, j] = np.where(speed < line_w[0], col[0] + s_lo * (speed - line_w[0]), np.interp(speed, line_w, col))
    fuel = np.maximum(fuel, 0.0)
    # full load: Table 2-2 plateau/hyperbola inside the bands, VECTO shape below, linear cut-off above
    t1, _t2 = spec.torque_band_radps
    _p1, p2 = spec.power_band_radps
    vecto_shape = np.interp(speed, fld[:, 0] * _RPM, fld[:, 1]) * k_t
    vecto_at_t1 = float(np.interp(t1, fld[:, 0] * _RPM, fld[:, 1]) * k_t)
    low = vecto_shape * (table_2_2_full_torque(t1, spec) / vecto_at_t1)
    full = table_2_2_full_torque(speed, spec)
    full = np.where(speed < t1, np.minimum(low, spec.max_torque_nm), full)
    t_at_p2 = float(table_2_2_full_torque(p2, spec))
    above = t_at_p2 * np.clip((w_hi - speed) / (w_hi - p2), 0.0, 1.0)
    full = np.where(speed > p2, above, full)
    drag = np.interp(speed, fld[:, 0] * _RPM, fld[:, 2]) * k_t
    pt1 = np.interp(speed, fld[:, 0] * _RPM, fld[:, 3])
    inertia = 5.1471  # [kg m²] .veng "Inertia"
    return EngineMap(speed, torque, fuel, full, drag, pt1, float(spec.idle_speed_radps), inertia)
