"""Sample selection for the fleet vehicle maps (thesis §2.2.6 and §2.2.7).

The traction-force and fuel-rate maps relate the truck's response to the accelerator pedal, so only
samples where the pedal is what drives the truck may enter them (§2.2.6): cruise control off, brake
released, no gear change within 2 s. The fuel map adds the steady-state condition (low rate of change
of pedal position) and a narrow gross-mass band, 41.8–42.0 t at the weighbridge (§2.2.7); data after a
detected mass change is discarded (§2.2.5).

The per-trip frames are the 20 Hz frames of :mod:`pipelines.columns`. Selection never bridges trips: the
pedal lag of the maps (eq 2.3 and 2.5) is applied to each trip's continuous pedal signal, so the fits use
:func:`selection_masks` (a boolean mask per trip) and :func:`select_samples` is the pooled view of the
same selection.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
import pandas as pd

from pipelines import columns as cols

MapKind = Literal["traction", "fuel"]
BoolArray = npt.NDArray[np.bool_]

#: Thesis §2.2.7: gross mass band of the fuel map, as measured at the weighbridge [kg].
FUEL_MASS_BAND_KG: tuple[float, float] = (41800.0, 42000.0)

#: Pedal rate below which a sample counts as steady state [%/s]. The thesis gives no number
#: ("low rate of change of pedal position", §2.2.7); 10 %/s over a 1 s window keeps constant-pedal
#: cruising and slow squeezes and drops tip-ins, lift-offs and pedal pumping.
STEADY_PEDAL_RATE_PCT_PER_S = 10.0

#: Minimum speed of a map sample [m/s]: stationary samples carry no traction force and only idle fuel.
MIN_SPEED_MPS = 1.0


class MapDataError(ValueError):
    """Bad input to the fleet map fits (missing columns, wrong types, bad parameters)."""


class InsufficientData(MapDataError):
    """The selection holds too little data to fit a map (few bins filled, no steady-state samples …).

    ``missing`` names what was missing, ``report`` (if any) is the :class:`SelectionReport` of the
    selection that came up short, so a caller can show why.
    """

    def __init__(self, message: str, *, missing: str, report: SelectionReport | None = None) -> None:
        super().__init__(message)
        self.missing = missing
        self.report = report


@dataclass(frozen=True)
class SelectionReport:
    """How many samples each criterion removed (criteria overlap; each count is on its own).

    Attributes
    ----------
    kind : the map the selection is for (``"traction"`` or ``"fuel"``)
    steady_state : whether the steady-state (pedal rate) criterion was applied
    n_trips : number of trip frames
    n_total : number of samples in all frames
    n_invalid : ``valid`` is False (sample bridges a long gap) or a needed value is NaN
    n_stationary : speed below ``min_speed_mps``
    n_cruise : cruise control active
    n_brake : brake pressed
    n_clutch : clutch pressed (0 when the column is absent)
    n_gear_change : a gear change within ±2 s, or no gear engaged
    n_mass_changed : after a detected mass change (``mass_valid`` False)
    n_outside_mass_band : gross mass outside the mass band (fuel only, else 0)
    n_not_steady : |dφ/dt| above the steady-state limit (only when ``steady_state``)
    n_selected : samples passing every criterion
    mass_band_kg : the band used, or None
    """

    kind: str
    steady_state: bool
    n_trips: int
    n_total: int
    n_invalid: int
    n_stationary: int
    n_cruise: int
    n_brake: int
    n_clutch: int
    n_gear_change: int
    n_mass_changed: int
    n_outside_mass_band: int
    n_not_steady: int
    n_selected: int
    mass_band_kg: tuple[float, float] | None

    def to_dict(self) -> dict[str, object]:
        """JSON-serialisable dict of the counts."""
        d = asdict(self)
        d["mass_band_kg"] = None if self.mass_band_kg is None else list(self.mass_band_kg)
        return d

    def summary(self) -> str:
        """One line naming the counts, for error messages and logs."""
        parts = [f"{k}={v}" for k, v in self.to_dict().items() if k.startswith("n_")]
        return f"{self.kind} selection: " + ", ".join(parts)


_REQUIRED: dict[str, tuple[str, ...]] = {
    "traction": (
        cols.T_S,
        cols.SPEED_MPS,
        cols.PEDAL_PCT,
        cols.BRAKE,
        cols.CRUISE,
        cols.NO_GEAR_CHANGE_2S,
        cols.GEAR,
        cols.MASS_VALID,
        cols.VALID,
        cols.TRACTION_FORCE_N,
    ),
    "fuel": (
        cols.T_S,
        cols.SPEED_MPS,
        cols.PEDAL_PCT,
        cols.BRAKE,
        cols.CRUISE,
        cols.NO_GEAR_CHANGE_2S,
        cols.GEAR,
        cols.MASS_VALID,
        cols.VALID,
        cols.FUEL_RATE_LPH,
        cols.MASS_KG,
    ),
}


def _check_kind(kind: str) -> None:
    if kind not in _REQUIRED:
        raise MapDataError(f"kind must be one of {sorted(_REQUIRED)}, got {kind!r}")


def check_frame(frame: pd.DataFrame, kind: MapKind, index: int = 0) -> None:
    """Raise :class:`MapDataError` if ``frame`` lacks a column the ``kind`` selection needs."""
    _check_kind(kind)
    if not isinstance(frame, pd.DataFrame):
        raise MapDataError(f"frames[{index}] must be a pandas DataFrame, got {type(frame).__name__}")
    missing = [c for c in _REQUIRED[kind] if c not in frame.columns]
    if missing:
        raise MapDataError(
            f"frames[{index}] lacks column(s) {missing} needed for the {kind} map (see pipelines.columns)"
        )


def pedal_rate_pct_per_s(t_s: npt.ArrayLike, pedal_pct: npt.ArrayLike, window_s: float = 1.0) -> npt.NDArray:
    """Rate of change of pedal position dφ/dt [%/s] as a central difference over ``window_s`` [s].

    A central difference over a window, not sample to sample, so the 0.4 % quantisation of the FMS
    pedal signal does not read as pedal movement. Ends use the one-sided difference that fits.
    """
    t = np.asarray(t_s, dtype=float)
    p = np.asarray(pedal_pct, dtype=float)
    n = t.size
    if n < 2:
        return np.zeros(n)
    dt = float(np.median(np.diff(t)))
    h = max(1, round(0.5 * window_s / dt)) if dt > 0 else 1
    idx = np.arange(n)
    lo = np.clip(idx - h, 0, n - 1)
    hi = np.clip(idx + h, 0, n - 1)
    span = t[hi] - t[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(span > 0, (p[hi] - p[lo]) / span, 0.0)
    return rate


def _bool(frame: pd.DataFrame, name: str) -> BoolArray:
    s = frame[name]
    return s.fillna(False).to_numpy(dtype=bool) if s.dtype == object else s.to_numpy(dtype=bool, na_value=False)


def frame_mask(
    frame: pd.DataFrame,
    kind: MapKind,
    *,
    steady_state: bool | None = None,
    mass_band_kg: tuple[float, float] = FUEL_MASS_BAND_KG,
    max_pedal_rate_pct_per_s: float = STEADY_PEDAL_RATE_PCT_PER_S,
    min_speed_mps: float = MIN_SPEED_MPS,
) -> tuple[BoolArray, dict[str, int]]:
    """Selection mask of one trip frame and the per-criterion counts (see :func:`select_samples`).

    Returns
    -------
    mask : bool array, True where the sample enters the ``kind`` map
    counts : samples failing each criterion, keyed like the ``n_*`` fields of :class:`SelectionReport`
    """
    check_frame(frame, kind)
    steady = (kind == "fuel") if steady_state is None else bool(steady_state)
    v = frame[cols.SPEED_MPS].to_numpy(dtype=float, na_value=np.nan)
    phi = frame[cols.PEDAL_PCT].to_numpy(dtype=float, na_value=np.nan)
    target = cols.TRACTION_FORCE_N if kind == "traction" else cols.FUEL_RATE_LPH
    y = frame[target].to_numpy(dtype=float, na_value=np.nan)
    invalid = ~_bool(frame, cols.VALID) | ~np.isfinite(v) | ~np.isfinite(phi) | ~np.isfinite(y)
    stationary = ~(np.nan_to_num(v, nan=0.0) >= min_speed_mps)
    cruise = _bool(frame, cols.CRUISE)
    brake = _bool(frame, cols.BRAKE)
    clutch = _bool(frame, cols.CLUTCH) if cols.CLUTCH in frame.columns else np.zeros(len(frame), dtype=bool)
    gear = frame[cols.GEAR].to_numpy(dtype=float, na_value=0.0)
    gear_change = ~_bool(frame, cols.NO_GEAR_CHANGE_2S) | ~(gear > 0)
    mass_changed = ~_bool(frame, cols.MASS_VALID)
    out_band = np.zeros(len(frame), dtype=bool)
    if kind == "fuel":
        m = frame[cols.MASS_KG].to_numpy(dtype=float, na_value=np.nan)
        out_band = ~((m >= mass_band_kg[0]) & (m <= mass_band_kg[1]))
    not_steady = np.zeros(len(frame), dtype=bool)
    if steady:
        rate = pedal_rate_pct_per_s(frame[cols.T_S].to_numpy(dtype=float), np.nan_to_num(phi, nan=0.0))
        not_steady = ~(np.abs(rate) <= max_pedal_rate_pct_per_s)
    bad = {
        "n_invalid": invalid,
        "n_stationary": stationary,
        "n_cruise": cruise,
        "n_brake": brake,
        "n_clutch": clutch,
        "n_gear_change": gear_change,
        "n_mass_changed": mass_changed,
        "n_outside_mass_band": out_band,
        "n_not_steady": not_steady,
    }
    mask = ~np.logical_or.reduce(list(bad.values()))
    counts = {k: int(b.sum()) for k, b in bad.items()}
    counts["n_selected"] = int(mask.sum())
    return mask, counts


def selection_masks(
    frames: Sequence[pd.DataFrame],
    kind: MapKind,
    *,
    steady_state: bool | None = None,
    mass_band_kg: tuple[float, float] = FUEL_MASS_BAND_KG,
    max_pedal_rate_pct_per_s: float = STEADY_PEDAL_RATE_PCT_PER_S,
    min_speed_mps: float = MIN_SPEED_MPS,
) -> tuple[list[BoolArray], SelectionReport]:
    """Per-trip selection masks and the pooled :class:`SelectionReport` (parameters as :func:`select_samples`)."""
    _check_kind(kind)
    if isinstance(frames, pd.DataFrame):
        raise MapDataError("frames must be a sequence of trip DataFrames, got a single DataFrame (wrap it in a list)")
    lo, hi = (float(mass_band_kg[0]), float(mass_band_kg[1]))
    if not lo <= hi:
        raise MapDataError(f"mass_band_kg must be (low, high) with low <= high, got {mass_band_kg!r}")
    if not max_pedal_rate_pct_per_s > 0:
        raise MapDataError(f"max_pedal_rate_pct_per_s must be > 0 %/s, got {max_pedal_rate_pct_per_s!r}")
    masks: list[BoolArray] = []
    totals: dict[str, int] = {}
    for i, f in enumerate(frames):
        check_frame(f, kind, i)
        m, counts = frame_mask(
            f,
            kind,
            steady_state=steady_state,
            mass_band_kg=(lo, hi),
            max_pedal_rate_pct_per_s=max_pedal_rate_pct_per_s,
            min_speed_mps=min_speed_mps,
        )
        masks.append(m)
        for k, n in counts.items():
            totals[k] = totals.get(k, 0) + n
    steady = (kind == "fuel") if steady_state is None else bool(steady_state)
    keys = (
        "n_invalid",
        "n_stationary",
        "n_cruise",
        "n_brake",
        "n_clutch",
        "n_gear_change",
        "n_mass_changed",
        "n_outside_mass_band",
        "n_not_steady",
        "n_selected",
    )
    report = SelectionReport(
        kind=kind,
        steady_state=steady,
        n_trips=len(masks),
        n_total=int(sum(len(f) for f in frames)),
        **{k: totals.get(k, 0) for k in keys},
        mass_band_kg=(lo, hi) if kind == "fuel" else None,
    )
    return masks, report


def select_samples(
    frames: Sequence[pd.DataFrame],
    kind: MapKind,
    *,
    mass_band_kg: tuple[float, float] = FUEL_MASS_BAND_KG,
    steady_state: bool | None = None,
    max_pedal_rate_pct_per_s: float = STEADY_PEDAL_RATE_PCT_PER_S,
    min_speed_mps: float = MIN_SPEED_MPS,
) -> tuple[pd.DataFrame, SelectionReport]:
    """Pool the samples of many trips that may enter a traction (§2.2.6) or fuel (§2.2.7) map.

    Criteria (thesis §2.2.6): cruise control off, brake released, no gear change within 2 s (and a
    gear engaged, clutch released); the sample is valid, moving (``speed_mps >= min_speed_mps``) and
    before any detected mass change (§2.2.5). ``kind="fuel"`` adds the mass band on ``mass_kg``
    (§2.2.7: 41.8–42.0 t) and, by default, the steady-state condition |dφ/dt| <=
    ``max_pedal_rate_pct_per_s``.

    Parameters
    ----------
    frames : the 20 Hz trip frames (:mod:`pipelines.columns`) of one truck or of identical trucks
    kind : ``"traction"`` or ``"fuel"``
    mass_band_kg : gross mass band of the fuel selection [kg]
    steady_state : apply the steady-state criterion; None = only for ``"fuel"``. The dynamic fuel
        model (lag fit, §2.2.7) uses ``kind="fuel", steady_state=False``.
    max_pedal_rate_pct_per_s : steady-state limit on |dφ/dt| [%/s]
    min_speed_mps : minimum speed [m/s]

    Returns
    -------
    samples : the selected rows of all frames (copies), with a ``trip`` column (index into ``frames``)
    report : :class:`SelectionReport` with the count removed by each criterion

    Raises
    ------
    MapDataError
        A frame lacks a needed column, or a parameter is out of range.
    """
    masks, report = selection_masks(
        frames,
        kind,
        steady_state=steady_state,
        mass_band_kg=mass_band_kg,
        max_pedal_rate_pct_per_s=max_pedal_rate_pct_per_s,
        min_speed_mps=min_speed_mps,
    )
    parts = [f.loc[m].assign(trip=i) for i, (f, m) in enumerate(zip(frames, masks, strict=True))]
    if not parts:
        return pd.DataFrame(columns=[*_REQUIRED[kind], "trip"]), report
    return pd.concat(parts, ignore_index=True), report


def busiest_mass_band(
    frames: Sequence[pd.DataFrame],
    width_kg: float = FUEL_MASS_BAND_KG[1] - FUEL_MASS_BAND_KG[0],
    min_speed_mps: float = MIN_SPEED_MPS,
) -> tuple[float, float] | None:
    """The ``width_kg`` gross-mass band holding the most moving samples with a valid mass estimate (the
    default fuel-map band of a truck's own data: the thesis' 41 800–42 000 kg band is of the same width,
    but a truck loaded at 38.7–41.2 t has no sample in it). None when no sample has a mass.

    The band starts at a sample's mass (a sliding window over the sorted masses), so it always holds
    at least one sample; ties go to the lightest band.
    """
    masses = []
    for f in frames:
        if cols.MASS_KG not in f.columns:
            continue
        m = f[cols.MASS_KG].to_numpy(dtype=float, na_value=np.nan)
        ok = np.isfinite(m)
        if cols.MASS_VALID in f.columns:
            ok &= _bool(f, cols.MASS_VALID)
        if cols.SPEED_MPS in f.columns:
            ok &= np.nan_to_num(f[cols.SPEED_MPS].to_numpy(dtype=float, na_value=np.nan), nan=0.0) >= min_speed_mps
        masses.append(m[ok])
    if not masses:
        return None
    m = np.sort(np.concatenate(masses))
    if m.size == 0:
        return None
    counts = np.searchsorted(m, m + width_kg, side="right") - np.arange(m.size)
    lo = float(m[int(np.argmax(counts))])
    return lo, lo + float(width_kg)
