"""Traction-force map from fleet data (thesis §2.2.6, eq 2.3 and 2.4, Table 2-3, Figs 2-13 to 2-15).

The traction force map relates the traction force a truck produces to its speed and the accelerator
pedal position, so that it covers engine *and* automated gearbox without a gear-change model (§2.2.6).
Samples where the pedal drives the truck (:mod:`pipelines.fleet.selection`) are binned over speed ×
pedal; the (2,2) polynomial of eq 2.3 is fitted by least squares to the bin means at the bin centres.
The vehicle responds to the pedal with a delay, so the pedal passes a first-order lag before the map;
the lag frequency is chosen to maximise r² of the map (thesis: 2.84 Hz, r² = 0.667). The simple map
of eq 2.4 (force proportional to pedal, maximum torque in a mid gear at 100 %) is scored on the same
bins (thesis r² = 0.38).

The machinery here (bins, lag, least squares on bin means, lag search, bootstrap) is shared with the
fuel map (:mod:`pipelines.fleet.fuel_map`, eq 2.5), which is the same method with cubic terms.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Literal

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import optimize, signal

from pipelines import columns as cols
from pipelines.fleet.selection import (
    InsufficientData,
    MapDataError,
    MapKind,
    SelectionReport,
    selection_masks,
)
from pipelines.truck import DAF_CF85, TruckSpec

FloatArray = npt.NDArray[np.float64]
Terms = tuple[tuple[int, int], ...]

#: Eq 2.3: exponents (i, j) of v^i φ^j, in the order p00, p10, p01, p20, p11, p02.
TRACTION_TERMS: Terms = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))

#: Thesis Table 2-3: dynamic traction-force surface, v in m/s, φ in % → F in N (lag 2.84 Hz, r² 0.667).
TABLE_2_3: Mapping[str, float] = {"p00": 1090.0, "p10": 703.0, "p01": 106.0, "p20": -23.2, "p11": -6.6, "p02": 1.1}
THESIS_TRACTION_LAG_HZ = 2.84  # §2.2.6
THESIS_TRACTION_R2 = 0.667  # §2.2.6
THESIS_SIMPLE_R2 = 0.38  # §2.2.6, eq 2.4

#: Default bins: speed 0–32 m/s in 2 m/s steps, pedal 0–100 % in 10 % steps.
DEFAULT_SPEED_EDGES_MPS: tuple[float, ...] = tuple(float(x) for x in np.arange(0.0, 32.1, 2.0))
DEFAULT_PEDAL_EDGES_PCT: tuple[float, ...] = tuple(float(x) for x in np.arange(0.0, 100.1, 10.0))
DEFAULT_MIN_BIN_COUNT = 20  # samples (1 s at 20 Hz) for a bin mean to enter the least squares
LAG_BOUNDS_HZ: tuple[float, float] = (0.05, 20.0)
#: Above this many selected samples the lag search runs on every m-th trip (the lag is a property of
#: the truck, and 1 M samples pin it to ≈ 2 %); the coefficients are always fitted on all samples.
MAX_LAG_SEARCH_SAMPLES = 1_000_000

LagSpec = Literal["fit"] | float | None
Weighting = Literal["none", "count"]
BinLocation = Literal["centre", "mean"]


def term_names(terms: Terms) -> tuple[str, ...]:
    """Coefficient names ``p{i}{j}`` of the thesis tables for exponent pairs (i, j) of v^i φ^j."""
    return tuple(f"p{i}{j}" for i, j in terms)


def coefficients_from_table(table: Mapping[str, float], terms: Terms) -> tuple[float, ...]:
    """Coefficients in ``terms`` order from a ``{"p00": …}`` table (e.g. :data:`TABLE_2_3`)."""
    try:
        return tuple(float(table[n]) for n in term_names(terms))
    except KeyError as exc:
        raise MapDataError(f"coefficient table lacks {exc.args[0]!r}; expected {term_names(terms)}") from None


def polynomial_design(speed_mps: npt.ArrayLike, pedal_pct: npt.ArrayLike, terms: Terms) -> FloatArray:
    """Design matrix of the map polynomial: column k is v^i φ^j for ``terms[k] = (i, j)`` (eq 2.3/2.5)."""
    v = np.asarray(speed_mps, dtype=float)
    p = np.asarray(pedal_pct, dtype=float)
    v, p = np.broadcast_arrays(v, p)
    return np.stack([v**i * p**j for i, j in terms], axis=-1)


def polynomial_surface(
    coefficients: Sequence[float] | FloatArray, terms: Terms, speed_mps: npt.ArrayLike, pedal_pct: npt.ArrayLike
) -> FloatArray:
    """Evaluate Σ p_ij v^i φ^j (eq 2.3 / eq 2.5) at speed [m/s] and pedal [%]."""
    v = np.asarray(speed_mps, dtype=float)
    p = np.asarray(pedal_pct, dtype=float)
    out = np.zeros(np.broadcast_shapes(v.shape, p.shape))
    for c, (i, j) in zip(coefficients, terms, strict=True):
        out = out + c * v**i * p**j
    return out


def r_squared(y: npt.ArrayLike, y_hat: npt.ArrayLike) -> float:
    """Coefficient of determination 1 − SS_res/SS_tot (NaN if fewer than 2 samples or constant y)."""
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    if y.size < 2:
        return math.nan
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    if ss_tot <= 0:
        return math.nan
    return 1.0 - float(np.sum((y - y_hat) ** 2)) / ss_tot


def squared_correlation(y: npt.ArrayLike, y_hat: npt.ArrayLike) -> float:
    """Squared Pearson correlation of ``y`` and ``y_hat`` (NaN if either is constant)."""
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    if y.size < 2 or np.std(y) == 0 or np.std(y_hat) == 0:
        return math.nan
    return float(np.corrcoef(y, y_hat)[0, 1] ** 2)


# --------------------------------------------------------------------------------------------- lag
def lag_coefficients(lag_hz: float, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """Digital filter ``(b, a)`` of the first-order lag 1/(τs + 1), τ = 1/(2π f), at sample time ``dt_s``.

    Discretised exactly for an input linear between samples (first-order hold), so the fitted lag
    frequency is the continuous-time one and not an artefact of the 20 Hz sampling (a zero-order-hold
    form would put a 5 Hz lag ~60 % off at 20 Hz). Unit DC gain, non-negative taps (no overshoot).
    """
    if not (lag_hz > 0 and math.isfinite(lag_hz)):
        raise MapDataError(f"lag_hz must be a positive finite frequency [Hz], got {lag_hz!r}")
    if not dt_s > 0:
        raise MapDataError(f"dt_s must be > 0 s, got {dt_s!r}")
    tau = 1.0 / (2.0 * math.pi * lag_hz)
    e = math.exp(-dt_s / tau)
    k = tau / dt_s * (1.0 - e)
    return np.array([1.0 - k, k - e]), np.array([1.0, -e])


def first_order_lag(pedal_pct: npt.ArrayLike, dt_s: float, lag_hz: float | None) -> FloatArray:
    """Pedal position after a first-order lag of corner frequency ``lag_hz`` [Hz] (§2.2.6, §2.2.7).

    The vehicle responds to the pedal later than the pedal moves (engine controller), so the maps
    (eq 2.3, 2.5) take the lagged pedal. The filter starts in steady state at the first sample.
    ``lag_hz=None`` returns a copy of the input (no lag). NaNs are held at the last finite value.
    """
    p = np.asarray(pedal_pct, dtype=float)
    if lag_hz is None or p.size == 0:
        return p.copy()
    if not np.all(np.isfinite(p)):
        p = pd.Series(p).ffill().bfill().fillna(0.0).to_numpy()
    b, a = lag_coefficients(float(lag_hz), dt_s)
    zi = signal.lfilter_zi(b, a) * p[0]
    y, _ = signal.lfilter(b, a, p, zi=zi)
    return y


def sample_time_s(t_s: npt.ArrayLike) -> float:
    """Median sample interval of a trip's time column [s] (1/20 s for the trip frames)."""
    t = np.asarray(t_s, dtype=float)
    if t.size < 2:
        return 1.0 / cols.RATE_HZ
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise MapDataError(f"t_s must be increasing, got a median step of {dt!r} s")
    return dt


# -------------------------------------------------------------------------------------------- bins
@dataclass(frozen=True, eq=False)
class BinStats:
    """Per-bin statistics over speed × pedal (Figs 2-13, 2-14, 2-18, 2-19).

    Attributes
    ----------
    speed_edges_mps : speed bin edges [m/s], length n_v + 1
    pedal_edges_pct : pedal bin edges [%], length n_φ + 1
    mean : (n_v, n_φ) bin means (unit of the mapped quantity; NaN where empty)
    std : (n_v, n_φ) sample standard deviations (ddof 1; NaN with < 2 samples)
    count : (n_v, n_φ) number of samples
    speed_mean_mps, pedal_mean_pct : (n_v, n_φ) mean speed and pedal of the samples in each bin
        (NaN where empty; None if not recorded)
    """

    speed_edges_mps: FloatArray
    pedal_edges_pct: FloatArray
    mean: FloatArray
    std: FloatArray
    count: npt.NDArray[np.int64]
    speed_mean_mps: FloatArray | None = None
    pedal_mean_pct: FloatArray | None = None

    def locations(self, where: BinLocation = "centre") -> tuple[FloatArray, FloatArray]:
        """Where each bin mean sits: the bin centres (thesis) or the samples' mean (v, φ) in the bin."""
        if where == "centre":
            return self.centres()
        if where != "mean":
            raise MapDataError(f"bin_location must be 'centre' or 'mean', got {where!r}")
        if self.speed_mean_mps is None or self.pedal_mean_pct is None:
            raise MapDataError("bin_location='mean' needs BinStats with speed_mean_mps and pedal_mean_pct")
        return self.speed_mean_mps, self.pedal_mean_pct

    def centres(self) -> tuple[FloatArray, FloatArray]:
        """Bin-centre grids (speed [m/s], pedal [%]), each of shape (n_v, n_φ)."""
        vc = 0.5 * (self.speed_edges_mps[1:] + self.speed_edges_mps[:-1])
        pc = 0.5 * (self.pedal_edges_pct[1:] + self.pedal_edges_pct[:-1])
        return np.meshgrid(vc, pc, indexing="ij")

    def filled(self, min_count: int) -> npt.NDArray[np.bool_]:
        """Bins with at least ``min_count`` samples."""
        return self.count >= min_count

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (NaN → None)."""
        return {
            "speed_edges_mps": self.speed_edges_mps.tolist(),
            "pedal_edges_pct": self.pedal_edges_pct.tolist(),
            "mean": _nan_to_none(self.mean),
            "std": _nan_to_none(self.std),
            "count": self.count.tolist(),
            "speed_mean_mps": None if self.speed_mean_mps is None else _nan_to_none(self.speed_mean_mps),
            "pedal_mean_pct": None if self.pedal_mean_pct is None else _nan_to_none(self.pedal_mean_pct),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> BinStats:
        """Inverse of :meth:`to_dict`."""
        return cls(
            speed_edges_mps=_ro(np.asarray(d["speed_edges_mps"], dtype=float)),
            pedal_edges_pct=_ro(np.asarray(d["pedal_edges_pct"], dtype=float)),
            mean=_ro(_none_to_nan(d["mean"])),
            std=_ro(_none_to_nan(d["std"])),
            count=_ro(np.asarray(d["count"], dtype=np.int64)),
            speed_mean_mps=None if d.get("speed_mean_mps") is None else _ro(_none_to_nan(d["speed_mean_mps"])),
            pedal_mean_pct=None if d.get("pedal_mean_pct") is None else _ro(_none_to_nan(d["pedal_mean_pct"])),
        )


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _nan_to_none(a: FloatArray) -> list[Any]:
    return [[None if not math.isfinite(x) else float(x) for x in row] for row in np.asarray(a, dtype=float)]


def _none_to_nan(rows: Sequence[Sequence[float | None]]) -> FloatArray:
    return np.array([[math.nan if x is None else float(x) for x in row] for row in rows], dtype=float)


def _check_edges(edges: Sequence[float], name: str) -> FloatArray:
    e = np.asarray(edges, dtype=float)
    if e.ndim != 1 or e.size < 2 or not np.all(np.isfinite(e)) or not np.all(np.diff(e) > 0):
        raise MapDataError(f"{name} must be ≥ 2 strictly increasing finite bin edges, got {list(e)!r}")
    return e


def bin_index(values: npt.ArrayLike, edges: FloatArray) -> npt.NDArray[np.int64]:
    """Bin of each value (−1 outside [edges[0], edges[-1]]; the top edge belongs to the last bin)."""
    x = np.asarray(values, dtype=float)
    i = np.searchsorted(edges, x, side="right") - 1
    i = np.where(x == edges[-1], edges.size - 2, i)
    return np.where((x >= edges[0]) & (x <= edges[-1]), i, -1).astype(np.int64)


def bin_statistics(
    speed_mps: npt.ArrayLike,
    pedal_pct: npt.ArrayLike,
    values: npt.ArrayLike,
    speed_edges_mps: Sequence[float] = DEFAULT_SPEED_EDGES_MPS,
    pedal_edges_pct: Sequence[float] = DEFAULT_PEDAL_EDGES_PCT,
) -> BinStats:
    """Mean, standard deviation and count of ``values`` per speed × pedal bin (§2.2.6).

    Samples outside the bin grid are ignored. Vectorised with ``np.bincount``.
    """
    ve = _check_edges(speed_edges_mps, "speed_edges_mps")
    pe = _check_edges(pedal_edges_pct, "pedal_edges_pct")
    v = np.asarray(speed_mps, dtype=float)
    p = np.asarray(pedal_pct, dtype=float)
    return _bin_stats_idx(bin_index(v, ve), bin_index(p, pe), np.asarray(values, dtype=float), ve, pe, v, p)


def _bin_stats_idx(
    iv: npt.NDArray[np.int64],
    ip: npt.NDArray[np.int64],
    y: FloatArray,
    ve: FloatArray,
    pe: FloatArray,
    v: FloatArray | None = None,
    p: FloatArray | None = None,
) -> BinStats:
    nv, npd = ve.size - 1, pe.size - 1
    ok = (iv >= 0) & (ip >= 0) & np.isfinite(y)
    flat = iv * npd + ip
    yy = y
    if not ok.all():
        flat = flat[ok]
        yy = y[ok]
        v = None if v is None else v[ok]
        p = None if p is None else p[ok]
    # one pass: sums of y − c and (y − c)² about a global shift c (removes most of the cancellation)
    c = float(yy.mean()) if yy.size else 0.0
    d = yy - c
    n = np.bincount(flat, minlength=nv * npd).astype(np.int64)
    s1 = np.bincount(flat, weights=d, minlength=nv * npd)
    s2 = np.bincount(flat, weights=d * d, minlength=nv * npd)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_d = s1 / n
        var = np.maximum(s2 - n * mean_d * mean_d, 0.0) / (n - 1)
    mean = np.where(n > 0, mean_d + c, np.nan)
    std = np.where(n > 1, np.sqrt(var), np.nan)
    shape = (nv, npd)
    locs: list[FloatArray | None] = [None, None]
    if v is not None and p is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            locs = [
                _ro(np.where(n > 0, np.bincount(flat, weights=x, minlength=nv * npd) / n, np.nan).reshape(shape))
                for x in (v, p)
            ]
    return BinStats(
        _ro(ve.copy()),
        _ro(pe.copy()),
        _ro(mean.reshape(shape)),
        _ro(std.reshape(shape)),
        _ro(n.reshape(shape)),
        locs[0],
        locs[1],
    )


def fit_bin_means(
    bins: BinStats,
    terms: Terms,
    min_count: int,
    *,
    what: str = "map",
    min_bins: int | None = None,
    weighting: Weighting = "none",
    location: BinLocation = "centre",
) -> FloatArray:
    """Least squares of the map polynomial on the bin means at the bin centres (§2.2.6, eq 2.3/2.5).

    ``location="centre"`` is the thesis (bin means placed at the bin centres); ``"mean"`` places each
    bin mean at the mean speed and pedal of its samples, which removes the bias of bins whose
    samples crowd one side — pedal bins at 0 % and 100 % above all, where the pedal rests.

    ``weighting="none"`` is the thesis's least squares: every filled bin counts once, so densely
    driven regions do not dominate the surface. ``"count"`` weights each bin mean by its sample count
    (√n on the rows), which is the sample least squares restricted to the bin-centre design: the
    surface is then most accurate where the truck actually drives, which is what cumulative fuel
    (§2.2.8) integrates over.

    Raises
    ------
    InsufficientData
        Fewer than ``min_bins`` (default 2 × the number of coefficients) bins hold ``min_count``
        samples, or the filled bins span too few speed or pedal levels for the polynomial's degree.
    """
    ok = bins.filled(min_count) & np.isfinite(bins.mean)
    k = len(terms)
    need = 2 * k if min_bins is None else int(min_bins)
    n_ok = int(ok.sum())
    if n_ok < need:
        raise InsufficientData(
            f"{what}: only {n_ok} speed×pedal bins hold ≥ {min_count} selected samples; need ≥ {need} "
            f"for the {k}-coefficient polynomial",
            missing="filled bins",
        )
    deg_v = max(i for i, _ in terms)
    deg_p = max(j for _, j in terms)
    n_v = int(np.any(ok, axis=1).sum())
    n_p = int(np.any(ok, axis=0).sum())
    if n_v <= deg_v or n_p <= deg_p:
        raise InsufficientData(
            f"{what}: filled bins span {n_v} speed and {n_p} pedal levels; the polynomial needs ≥ {deg_v + 1} "
            f"speed and ≥ {deg_p + 1} pedal levels",
            missing="speed/pedal coverage",
        )
    vc, pc = bins.locations(location)
    X = polynomial_design(vc[ok], pc[ok], terms)
    y = bins.mean[ok]
    if weighting == "count":
        w = np.sqrt(bins.count[ok].astype(float))
        X, y = X * w[:, None], y * w
    elif weighting != "none":
        raise MapDataError(f"weighting must be 'none' or 'count', got {weighting!r}")
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return np.asarray(coef, dtype=np.float64)


# ------------------------------------------------------------------------------------- lag search
@dataclass(frozen=True, eq=False)
class _Evaluation:
    lag_hz: float | None
    coefficients: FloatArray
    r2: float


class LaggedSurfaceProblem:
    """Fit of a lagged polynomial map: for a lag frequency, bin, fit bin means, score r² (§2.2.6).

    Holds each trip's full pedal signal (the lag runs over the continuous trip, not over the
    selection) and the selected samples; :meth:`evaluate` is one objective evaluation, :meth:`solve`
    maximises r² over the lag frequency (the thesis used fmincon; here a log-spaced grid brackets the
    maximum and a bounded Brent search refines it).

    Selected samples with a speed outside the bin grid are dropped; lagged pedal values are clipped to
    the pedal grid (the pedal is 0–100 %, so this only guards against out-of-range input). Everything
    that does not depend on the lag (speed bins, speed powers, SS_tot) is computed once, so an
    evaluation costs one lag filter, two ``bincount`` calls and one small matrix product per sample.
    """

    def __init__(
        self,
        frames: Sequence[pd.DataFrame],
        masks: Sequence[npt.NDArray[np.bool_]],
        target: str,
        terms: Terms,
        speed_edges_mps: Sequence[float],
        pedal_edges_pct: Sequence[float],
        min_count: int,
        what: str,
        min_bins: int | None = None,
        weighting: Weighting = "none",
        location: BinLocation = "centre",
    ) -> None:
        self.terms = terms
        self.weighting = weighting
        self.location = location
        self.min_count = int(min_count)
        self.min_bins = min_bins
        self.what = what
        self.ve = _check_edges(speed_edges_mps, "speed_edges_mps")
        self.pe = _check_edges(pedal_edges_pct, "pedal_edges_pct")
        self._pedal: list[FloatArray] = []
        self._dt: list[float] = []
        self._idx: list[npt.NDArray[np.intp]] = []
        v_parts: list[FloatArray] = []
        y_parts: list[FloatArray] = []
        for f, m in zip(frames, masks, strict=True):
            v = f[cols.SPEED_MPS].to_numpy(dtype=float)
            idx = np.flatnonzero(m & (v >= self.ve[0]) & (v <= self.ve[-1]))
            if idx.size == 0:
                continue
            self._pedal.append(f[cols.PEDAL_PCT].to_numpy(dtype=float, na_value=np.nan))
            self._dt.append(sample_time_s(f[cols.T_S].to_numpy(dtype=float)))
            self._idx.append(idx)
            v_parts.append(v[idx])
            y_parts.append(f[target].to_numpy(dtype=float)[idx])
        self.speed_mps = np.concatenate(v_parts) if v_parts else np.zeros(0)
        self.y = np.concatenate(y_parts) if y_parts else np.zeros(0)
        self._npd = self.pe.size - 1
        self._base = bin_index(self.speed_mps, self.ve) * self._npd
        self._deg_v = max(i for i, _ in terms)
        self._deg_p = max(j for _, j in terms)
        self._ss_tot = float(np.sum((self.y - self.y.mean()) ** 2)) if self.y.size else 0.0
        w = np.diff(self.pe)
        self._uniform_pedal = bool(np.allclose(w, w[0], rtol=1e-12, atol=0))
        self.history: list[tuple[float | None, float]] = []

    @property
    def n_samples(self) -> int:
        return int(self.y.size)

    def lagged_pedal(self, lag_hz: float | None) -> FloatArray:
        """Selected samples of the lagged pedal [%] (lag applied per trip over the whole trip), clipped to the grid."""
        if not self._pedal:
            return np.zeros(0)
        phi = np.concatenate(
            [first_order_lag(p, dt, lag_hz)[i] for p, dt, i in zip(self._pedal, self._dt, self._idx, strict=True)]
        )
        return np.clip(phi, self.pe[0], self.pe[-1], out=phi)

    def _pedal_bins(self, phi: FloatArray) -> npt.NDArray[np.int64]:
        """Pedal bin of the (clipped) lagged pedal; uniform edges arithmetically (a value exactly on an
        interior edge may land on either side by round-off, consistently within one fit)."""
        if self._uniform_pedal:
            k = ((phi - self.pe[0]) * (self._npd / (self.pe[-1] - self.pe[0]))).astype(np.int64)
            return np.minimum(k, self._npd - 1, out=k)
        return bin_index(phi, self.pe)

    def _coef_matrix(self, coefficients: Sequence[float] | FloatArray) -> FloatArray:
        Cm = np.zeros((self._deg_v + 1, self._deg_p + 1))
        for c, (i, j) in zip(coefficients, self.terms, strict=True):
            Cm[i, j] = c
        return Cm

    def predict_samples(self, coefficients: Sequence[float] | FloatArray, pedal_pct: FloatArray) -> FloatArray:
        """Map at the selected samples' speeds and the given pedal, by nested Horner (φ outer, v inner).

        Written as in-place vector operations (≈ 10 passes over the samples for eq 2.3): this is the
        inner loop of the lag search.
        """
        Cm = self._coef_matrix(coefficients)
        v = self.speed_mps
        out: FloatArray | None = None
        tmp = np.empty_like(v)
        for j in range(self._deg_p, -1, -1):
            col = Cm[:, j]
            top = int(np.max(np.flatnonzero(col), initial=0))
            if top > 0:  # Horner in v for the coefficient of φ^j, into tmp
                np.multiply(v, col[top], out=tmp)
                tmp += col[top - 1]
                for i in range(top - 2, -1, -1):
                    tmp *= v
                    tmp += col[i]
            if out is None:
                out = np.full_like(v, col[0]) if top == 0 else tmp.copy()
                continue
            out *= pedal_pct
            out += col[0] if top == 0 else tmp
        return np.zeros_like(v) if out is None else out

    def bins(self, lag_hz: float | None) -> BinStats:
        """Full bin statistics (mean, std, count) over speed × lagged pedal."""
        phi = self.lagged_pedal(lag_hz)
        return _bin_stats_idx(
            self._base // self._npd, self._pedal_bins(phi), self.y, self.ve, self.pe, self.speed_mps, phi
        )

    def evaluate(self, lag_hz: float | None) -> _Evaluation:
        """Bin, fit and score the map for one lag frequency [Hz] (None: no lag)."""
        return self._evaluate(self.lagged_pedal(lag_hz), lag_hz)

    def evaluate_with_bins(self, lag_hz: float | None) -> tuple[_Evaluation, BinStats]:
        """:meth:`evaluate` plus the full bin statistics (mean, std, count) at that lag."""
        phi = self.lagged_pedal(lag_hz)
        bins = _bin_stats_idx(
            self._base // self._npd, self._pedal_bins(phi), self.y, self.ve, self.pe, self.speed_mps, phi
        )
        coef = fit_bin_means(
            bins,
            self.terms,
            self.min_count,
            what=self.what,
            min_bins=self.min_bins,
            weighting=self.weighting,
            location=self.location,
        )
        return _Evaluation(lag_hz, coef, self._r2(coef, phi)), bins

    def _r2(self, coef: FloatArray, phi: FloatArray) -> float:
        if not (self._ss_tot > 0 and self.y.size > 1):
            return math.nan
        r = self.y - self.predict_samples(coef, phi)
        return 1.0 - float(np.dot(r, r)) / self._ss_tot

    def _evaluate(self, phi: FloatArray, lag_hz: float | None) -> _Evaluation:
        flat = self._base + self._pedal_bins(phi)
        nb = (self.ve.size - 1) * self._npd
        n = np.bincount(flat, minlength=nb)
        s1 = np.bincount(flat, weights=self.y, minlength=nb)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(n > 0, s1 / n, np.nan)
        shape = (self.ve.size - 1, self._npd)
        locs: list[FloatArray | None] = [None, None]
        if self.location == "mean":
            with np.errstate(invalid="ignore", divide="ignore"):
                locs = [(np.bincount(flat, weights=x, minlength=nb) / n).reshape(shape) for x in (self.speed_mps, phi)]
        stub = BinStats(self.ve, self.pe, mean.reshape(shape), mean.reshape(shape), n.reshape(shape), *locs)
        coef = fit_bin_means(
            stub,
            self.terms,
            self.min_count,
            what=self.what,
            min_bins=self.min_bins,
            weighting=self.weighting,
            location=self.location,
        )
        r2 = self._r2(coef, phi)
        self.history.append((lag_hz, r2))
        return _Evaluation(lag_hz, coef, r2)

    def solve(
        self,
        lag: LagSpec,
        bounds_hz: tuple[float, float] = LAG_BOUNDS_HZ,
        grid_points: int = 7,
        xatol_log: float = 0.01,
    ) -> _Evaluation:
        """Best map for ``lag``: ``"fit"`` maximises r² over the lag frequency, a number fixes it, None = no lag.

        The grid (``grid_points`` log-spaced over ``bounds_hz``) brackets the maximum; Brent's bounded
        search then refines log f to ``xatol_log`` (0.01 ≈ 1 % in frequency).
        """
        if lag is None:
            return self.evaluate(None)
        if lag != "fit":
            if isinstance(lag, str):
                raise MapDataError(f"lag must be 'fit', a frequency in Hz or None, got {lag!r}")
            return self.evaluate(float(lag))
        lo, hi = float(bounds_hz[0]), float(bounds_hz[1])
        if not 0 < lo < hi:
            raise MapDataError(f"lag bounds must be 0 < low < high [Hz], got {bounds_hz!r}")
        grid = np.geomspace(lo, hi, grid_points)
        evals = [self.evaluate(float(f)) for f in grid]
        r2 = np.array([e.r2 for e in evals])
        k = int(np.nanargmax(r2))
        a = math.log(grid[max(k - 1, 0)])
        b = math.log(grid[min(k + 1, grid.size - 1)])
        cache: dict[float, _Evaluation] = {}

        def neg_r2(logf: float) -> float:
            e = self.evaluate(math.exp(logf))
            cache[logf] = e
            return -e.r2 if math.isfinite(e.r2) else math.inf

        res = optimize.minimize_scalar(neg_r2, bounds=(a, b), method="bounded", options={"xatol": xatol_log})
        best = cache.get(float(res.x)) or self.evaluate(math.exp(float(res.x)))
        return best if best.r2 >= evals[k].r2 else evals[k]


def fit_window_s(frames: Sequence[pd.DataFrame], masks: Sequence[npt.NDArray[np.bool_]]) -> tuple[float, float]:
    """First and last time [s] of the selected samples (the data window a map was fitted on)."""
    ts = [f[cols.T_S].to_numpy(dtype=float)[m] for f, m in zip(frames, masks, strict=True) if m.any()]
    if not ts:
        return (math.nan, math.nan)
    return (float(min(t.min() for t in ts)), float(max(t.max() for t in ts)))


# --------------------------------------------------------------------------------------- bootstrap
@dataclass(frozen=True, eq=False)
class CoefficientBootstrap:
    """Bootstrap distribution of map coefficients (pairs bootstrap over the filled bins).

    Attributes
    ----------
    draws : (n_boot, k) coefficient replicates, columns in the map's ``terms`` order
    level : confidence level of ``lower`` / ``upper``
    lower, upper : percentile interval per coefficient
    """

    draws: FloatArray
    level: float
    lower: FloatArray
    upper: FloatArray


def bootstrap_bin_fit(
    bins: BinStats,
    terms: Terms,
    min_count: int,
    rng: np.random.Generator,
    n_boot: int = 500,
    level: float = 0.95,
    weighting: Weighting = "none",
    location: BinLocation = "centre",
) -> CoefficientBootstrap:
    """Bootstrap CIs of the bin-mean least squares (§2.2.6): resample filled bins with replacement.

    The lag frequency is held at its fitted value (refitting it per replicate would cost ``n_boot``
    full fits). Bins are the units of the thesis's least squares, and resampling them captures both
    the within-bin noise of the means and the lack of fit of the polynomial.
    """
    if not isinstance(rng, np.random.Generator):
        raise MapDataError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if n_boot < 2:
        raise MapDataError(f"n_boot must be ≥ 2, got {n_boot!r}")
    if not 0 < level < 1:
        raise MapDataError(f"level must be in (0, 1), got {level!r}")
    ok = bins.filled(min_count) & np.isfinite(bins.mean)
    vc, pc = bins.locations(location)
    X = polynomial_design(vc[ok], pc[ok], terms)
    y = bins.mean[ok]
    if weighting == "count":
        w = np.sqrt(bins.count[ok].astype(float))
        X, y = X * w[:, None], y * w
    n = y.size
    if n <= len(terms):
        raise InsufficientData(f"bootstrap: {n} filled bins for {len(terms)} coefficients", missing="filled bins")
    idx = rng.integers(0, n, size=(n_boot, n))
    Xb = X[idx]  # (B, n, k)
    yb = y[idx]
    # normal equations per replicate, solved in one batched call; a rank-deficient draw is dropped
    A = np.einsum("bnk,bnl->bkl", Xb, Xb)
    rhs = np.einsum("bnk,bn->bk", Xb, yb)
    cond = np.linalg.cond(A)
    good = np.isfinite(cond) & (cond < 1e14)
    draws = np.linalg.solve(A[good], rhs[good][..., None])[..., 0]
    a = (1 - level) / 2
    lo, hi = np.quantile(draws, [a, 1 - a], axis=0)
    return CoefficientBootstrap(_ro(draws), float(level), _ro(lo), _ro(hi))


# ----------------------------------------------------------------------------------- the map types
@dataclass(frozen=True, eq=False)
class LaggedPolynomialMap:
    """A polynomial map in (v, φ) with a first-order pedal lag, fitted on bin means (eq 2.3 / 2.5).

    Attributes
    ----------
    coefficients : p_ij in ``terms`` order (units of the mapped quantity per m/s^i per %^j)
    lag_hz : fitted (or fixed) pedal lag frequency [Hz]; None = no lag
    r2 : coefficient of determination of the lagged map on the selected samples (what the lag fit maximises)
    r2_bins : r² of the surface on the bin means it was fitted to
    bins : bin mean, std and count (of the lagged pedal)
    n_samples : selected samples the map was fitted on
    n_trips : trips contributing samples
    fit_window_s : (first, last) epoch time of the selected samples [s]
    min_bin_count : samples a bin needed to enter the least squares
    selection : the :class:`SelectionReport` of the fit's selection
    coefficient_ci : per-coefficient (low, high) bootstrap interval, or None
    ci_level : level of ``coefficient_ci``
    n_lag_search_samples : samples the lag search ran on (fewer than ``n_samples`` when the selection
        exceeded :data:`MAX_LAG_SEARCH_SAMPLES`; 0 when the lag was not fitted)
    weighting : least-squares weighting of the bin means (``"none"`` = thesis, ``"count"``)
    bin_location : where the bin means sit in the least squares (``"centre"`` = thesis, ``"mean"``)
    """

    kind: ClassVar[str] = "map"
    terms: ClassVar[Terms] = TRACTION_TERMS

    coefficients: tuple[float, ...]
    lag_hz: float | None
    r2: float
    r2_bins: float
    bins: BinStats
    n_samples: int
    n_trips: int
    fit_window_s: tuple[float, float]
    min_bin_count: int = DEFAULT_MIN_BIN_COUNT
    selection: SelectionReport | None = None
    coefficient_ci: tuple[tuple[float, float], ...] | None = None
    ci_level: float | None = None
    n_lag_search_samples: int = 0
    weighting: Weighting = "none"
    bin_location: BinLocation = "centre"

    def __post_init__(self) -> None:
        if len(self.coefficients) != len(self.terms):
            raise MapDataError(
                f"{type(self).__name__}.coefficients needs {len(self.terms)} values "
                f"{term_names(self.terms)}, got {len(self.coefficients)}"
            )

    def coefficient_dict(self) -> dict[str, float]:
        """Coefficients by thesis name (``p00``, ``p10`` …)."""
        return dict(zip(term_names(self.terms), self.coefficients, strict=True))

    def predict(self, speed_mps: npt.ArrayLike, pedal_pct: npt.ArrayLike) -> FloatArray:
        """Map value at speed [m/s] and (already lagged) pedal [%] — the surface of eq 2.3 / 2.5."""
        return polynomial_surface(self.coefficients, self.terms, speed_mps, pedal_pct)

    def lagged_pedal(self, t_s: npt.ArrayLike, pedal_pct: npt.ArrayLike) -> FloatArray:
        """The map's pedal lag applied to one trip's pedal series [%] sampled at ``t_s`` [s]."""
        return first_order_lag(pedal_pct, sample_time_s(t_s), self.lag_hz)

    def predict_series(self, t_s: npt.ArrayLike, speed_mps: npt.ArrayLike, pedal_pct: npt.ArrayLike) -> FloatArray:
        """Dynamic map over one trip: lag the measured pedal, then evaluate the surface."""
        return self.predict(speed_mps, self.lagged_pedal(t_s, pedal_pct))

    def with_bootstrap(self, rng: np.random.Generator, n_boot: int = 500, level: float = 0.95) -> Any:
        """A copy with bootstrap coefficient intervals (see :func:`bootstrap_bin_fit`)."""
        bs = bootstrap_bin_fit(
            self.bins, self.terms, self.min_bin_count, rng, n_boot, level, self.weighting, self.bin_location
        )
        ci = tuple((float(a), float(b)) for a, b in zip(bs.lower, bs.upper, strict=True))
        return replace(self, coefficient_ci=ci, ci_level=float(level))

    def bootstrap(self, rng: np.random.Generator, n_boot: int = 500, level: float = 0.95) -> CoefficientBootstrap:
        """Bootstrap replicates of the coefficients (for prediction intervals, see map_validation)."""
        return bootstrap_bin_fit(
            self.bins, self.terms, self.min_bin_count, rng, n_boot, level, self.weighting, self.bin_location
        )

    def _base_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "terms": [list(t) for t in self.terms],
            "coefficients": self.coefficient_dict(),
            "lag_hz": self.lag_hz,
            "r2": _num(self.r2),
            "r2_bins": _num(self.r2_bins),
            "bins": self.bins.to_dict(),
            "n_samples": self.n_samples,
            "n_trips": self.n_trips,
            "fit_window": {"t_start_s": _num(self.fit_window_s[0]), "t_end_s": _num(self.fit_window_s[1])},
            "min_bin_count": self.min_bin_count,
            "selection": None if self.selection is None else self.selection.to_dict(),
            "coefficient_ci": None
            if self.coefficient_ci is None
            else {n: list(ci) for n, ci in zip(term_names(self.terms), self.coefficient_ci, strict=True)},
            "ci_level": self.ci_level,
            "n_lag_search_samples": self.n_lag_search_samples,
            "weighting": self.weighting,
            "bin_location": self.bin_location,
        }

    @classmethod
    def _base_kwargs(cls, d: Mapping[str, Any]) -> dict[str, Any]:
        if d.get("kind") != cls.kind:
            raise MapDataError(f"{cls.__name__}.from_dict: kind must be {cls.kind!r}, got {d.get('kind')!r}")
        terms = tuple(tuple(t) for t in d["terms"])
        if terms != cls.terms:
            raise MapDataError(f"{cls.__name__}.from_dict: terms must be {cls.terms}, got {terms}")
        ci = d.get("coefficient_ci")
        sel = d.get("selection")
        fw = d["fit_window"]
        return {
            "coefficients": coefficients_from_table(d["coefficients"], cls.terms),
            "lag_hz": None if d["lag_hz"] is None else float(d["lag_hz"]),
            "r2": _flt(d["r2"]),
            "r2_bins": _flt(d["r2_bins"]),
            "bins": BinStats.from_dict(d["bins"]),
            "n_samples": int(d["n_samples"]),
            "n_trips": int(d["n_trips"]),
            "fit_window_s": (_flt(fw["t_start_s"]), _flt(fw["t_end_s"])),
            "min_bin_count": int(d["min_bin_count"]),
            "selection": None
            if sel is None
            else SelectionReport(
                **{**sel, "mass_band_kg": None if sel["mass_band_kg"] is None else tuple(sel["mass_band_kg"])}
            ),
            "coefficient_ci": None if ci is None else tuple(tuple(map(float, ci[n])) for n in term_names(cls.terms)),
            "ci_level": d.get("ci_level"),
            "n_lag_search_samples": int(d.get("n_lag_search_samples", 0)),
            "weighting": str(d.get("weighting", "none")),
            "bin_location": str(d.get("bin_location", "centre")),
        }


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _flt(x: float | None) -> float:
    return math.nan if x is None else float(x)


@dataclass(frozen=True, eq=False)
class TractionMap(LaggedPolynomialMap):
    """Traction-force map F(v, φ) [N] of eq 2.3 with its pedal lag, and the simple map eq 2.4 scored.

    Extra attributes
    ----------------
    simple_gain_n_per_pct : slope of the simple map eq 2.4, F = gain · φ [N/%]
    simple_r2 : squared correlation of eq 2.4 with the bin means (the thesis's sense: "correlates
        with the bin means", r² = 0.38; eq 2.4 over-predicts, so the coefficient of determination is
        reported separately and is usually negative)
    simple_r2_det : coefficient of determination of eq 2.4 on the bin means
    """

    kind: ClassVar[str] = "traction"
    terms: ClassVar[Terms] = TRACTION_TERMS

    simple_gain_n_per_pct: float = math.nan
    simple_r2: float = math.nan
    simple_r2_det: float = math.nan

    def invert_pedal(self, speed_mps: npt.ArrayLike, force_n: npt.ArrayLike) -> FloatArray:
        """Effective pedal position [%] that gives ``force_n`` at ``speed_mps`` (§2.2.8).

        Eq 2.3 is quadratic in φ: p02 φ² + (p01 + p11 v) φ + (p00 + p10 v + p20 v² − F) = 0. Of its two
        roots the thesis takes the one in 0–100 %; that is the root on the rising branch
        (∂F/∂φ = 2aφ + b = +√Δ ≥ 0), φ = (−b + √Δ)/2a, computed as −2c / (b + √Δ) where b ≥ 0 (no
        cancellation, and valid as p02 → 0). Forces beyond what the map reaches in 0–100 % are clipped to the
        pedal range (0 % for lower forces, 100 % for higher).
        """
        v = np.asarray(speed_mps, dtype=float)
        F = np.asarray(force_n, dtype=float)
        p00, p10, p01, p20, p11, p02 = self.coefficients
        a = p02
        b = p01 + p11 * v
        c = p00 + p10 * v + p20 * v**2 - F
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            # the same root in two forms, each used where it has no cancellation
            root = np.where(b >= 0, -2 * c / (b + sq), (-b + sq) / (2 * a))
        # no real root, or no rising branch: take the end of the pedal range that comes closest
        f0 = self.predict(v, 0.0)
        f100 = self.predict(v, 100.0)
        fallback = np.where(np.abs(F - f100) < np.abs(F - f0), 100.0, 0.0)
        root = np.where((disc >= 0) & np.isfinite(root), root, fallback)
        root = np.clip(root, 0.0, 100.0)
        return np.where(np.isfinite(v) & np.isfinite(F), root, np.nan)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (coefficients, lag, r², bins, fit window, counts, simple map)."""
        d = self._base_dict()
        d["simple_map"] = {
            "gain_n_per_pct": _num(self.simple_gain_n_per_pct),
            "r2": _num(self.simple_r2),
            "r2_det": _num(self.simple_r2_det),
        }
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TractionMap:
        """Inverse of :meth:`to_dict`."""
        s = d.get("simple_map") or {}
        return cls(
            **cls._base_kwargs(d),
            simple_gain_n_per_pct=_flt(s.get("gain_n_per_pct")),
            simple_r2=_flt(s.get("r2")),
            simple_r2_det=_flt(s.get("r2_det")),
        )


def thesis_traction_map() -> TractionMap:
    """The published map: Table 2-3 coefficients with the 2.84 Hz lag (no bins; for comparisons)."""
    empty = BinStats(
        _ro(np.array(DEFAULT_SPEED_EDGES_MPS)),
        _ro(np.array(DEFAULT_PEDAL_EDGES_PCT)),
        _ro(np.full((16, 10), np.nan)),
        _ro(np.full((16, 10), np.nan)),
        _ro(np.zeros((16, 10), dtype=np.int64)),
    )
    return TractionMap(
        coefficients_from_table(TABLE_2_3, TRACTION_TERMS),
        THESIS_TRACTION_LAG_HZ,
        THESIS_TRACTION_R2,
        math.nan,
        empty,
        0,
        0,
        (math.nan, math.nan),
    )


# ------------------------------------------------------------------------------------ simple map
def mid_gear_ratio(truck: TruckSpec) -> float:
    """Gearbox ratio of a "mid-range gear" (eq 2.4): the geometric middle of the truck's ratios."""
    r = np.asarray(truck.gear_ratios, dtype=float)
    return float(np.exp(np.median(np.log(r))))


def simple_traction_gain_n_per_pct(truck: TruckSpec = DAF_CF85, gear_ratio: float | None = None) -> float:
    """Slope of the simple map eq 2.4 [N per % pedal].

    Eq 2.4 reads F = φ/φ_max · T_max; as printed it equates a force with a torque, so the torque is
    taken to the wheel as in eq 3.1–3.3: F(100 %) = η · T_max · G_gear · G_FD / r_wheel, with
    G_gear a mid-range gear (§2.2.6: "maximum engine torque … reached at 100 % pedal position,
    assuming the vehicle is in a mid-range gear").
    """
    g = mid_gear_ratio(truck) if gear_ratio is None else float(gear_ratio)
    if not g > 0:
        raise MapDataError(f"gear_ratio must be > 0, got {gear_ratio!r}")
    return truck.drivetrain_efficiency * truck.max_torque_nm * g * truck.final_drive / truck.wheel_radius_m / 100.0


def simple_traction_force_n(
    pedal_pct: npt.ArrayLike, truck: TruckSpec = DAF_CF85, gear_ratio: float | None = None
) -> FloatArray:
    """Simple traction map eq 2.4: force proportional to pedal, independent of speed [N]."""
    return simple_traction_gain_n_per_pct(truck, gear_ratio) * np.asarray(pedal_pct, dtype=float)


# ---------------------------------------------------------------------------------------- fitting
def _check_min_count(min_bin_count: int) -> int:
    if int(min_bin_count) < 1:
        raise MapDataError(f"min_bin_count must be ≥ 1 sample, got {min_bin_count!r}")
    return int(min_bin_count)


def fit_traction_map(
    frames: Sequence[pd.DataFrame],
    *,
    bins: tuple[Sequence[float], Sequence[float]] = (DEFAULT_SPEED_EDGES_MPS, DEFAULT_PEDAL_EDGES_PCT),
    lag: LagSpec = "fit",
    min_bin_count: int = DEFAULT_MIN_BIN_COUNT,
    min_bins: int | None = None,
    lag_bounds_hz: tuple[float, float] = LAG_BOUNDS_HZ,
    truck: TruckSpec = DAF_CF85,
    simple_gear_ratio: float | None = None,
    min_speed_mps: float | None = None,
    bootstrap: int = 0,
    rng: np.random.Generator | None = None,
    ci_level: float = 0.95,
    max_lag_search_samples: int | None = None,
    weighting: Weighting = "none",
    bin_location: BinLocation = "centre",
) -> TractionMap:
    """Fit the traction-force map of eq 2.3 (Table 2-3) to a truck's trips (§2.2.6).

    Selection: :func:`~pipelines.fleet.selection.select_samples` with ``kind="traction"`` (no cruise,
    no brake, no gear change within 2 s). For each candidate lag frequency the pedal of each trip is
    lagged (first order), the selected samples are binned over speed × lagged pedal, eq 2.3 is
    fitted to the bin means at the bin centres, and r² is computed on the samples; ``lag="fit"``
    maximises it (thesis 2.84 Hz, r² 0.667). The simple map eq 2.4 is scored on the same bins.

    Parameters
    ----------
    frames : 20 Hz trip frames (:mod:`pipelines.columns`) of one truck or of identical trucks
    bins : (speed edges [m/s], pedal edges [%])
    lag : ``"fit"``, a fixed lag frequency [Hz], or None for no lag
    min_bin_count : samples a bin needs to enter the least squares
    min_bins : filled bins needed (default 2 × 6 coefficients)
    lag_bounds_hz : search range of the lag frequency [Hz]
    truck : truck for the simple map (T_max, ratios, wheel radius, η)
    simple_gear_ratio : gearbox ratio of the simple map's "mid gear" (default: geometric middle)
    min_speed_mps : minimum sample speed [m/s] (default :data:`~pipelines.fleet.selection.MIN_SPEED_MPS`)
    bootstrap : number of bootstrap replicates for coefficient intervals (0 = none); needs ``rng``
    rng : random generator for the bootstrap
    ci_level : level of the bootstrap intervals
    max_lag_search_samples : selections larger than this run the lag search on every m-th trip
        (default :data:`MAX_LAG_SEARCH_SAMPLES`); coefficients and r² always use every sample
    weighting : ``"none"`` (thesis: each filled bin counts once) or ``"count"`` (bins weighted by samples)
    bin_location : ``"centre"`` (thesis: bin means at the bin centres) or ``"mean"`` (at the samples'
        mean speed and pedal in each bin; see :func:`fit_bin_means`)

    Raises
    ------
    InsufficientData
        No selected samples, too few filled bins, or too little speed/pedal coverage.
    MapDataError
        Missing columns or bad parameters.
    """
    return _fit_lagged(
        TractionMap,
        frames,
        "traction",
        None,
        bins=bins,
        lag=lag,
        min_bin_count=min_bin_count,
        min_bins=min_bins,
        lag_bounds_hz=lag_bounds_hz,
        min_speed_mps=min_speed_mps,
        bootstrap=bootstrap,
        rng=rng,
        ci_level=ci_level,
        max_search_samples=max_lag_search_samples,
        weighting=weighting,
        bin_location=bin_location,
        extra=lambda b: _simple_scores(b, _check_min_count(min_bin_count), truck, simple_gear_ratio),
    )


def _simple_scores(b: BinStats, min_count: int, truck: TruckSpec, gear_ratio: float | None) -> dict[str, float]:
    ok = b.filled(min_count) & np.isfinite(b.mean)
    _, pc = b.centres()
    gain = simple_traction_gain_n_per_pct(truck, gear_ratio)
    pred = gain * pc[ok]
    return {
        "simple_gain_n_per_pct": gain,
        "simple_r2": squared_correlation(b.mean[ok], pred),
        "simple_r2_det": r_squared(b.mean[ok], pred),
    }


def _fit_lagged(
    cls: type[Any],
    frames: Sequence[pd.DataFrame],
    kind: MapKind,
    steady_state: bool | None,
    *,
    bins: tuple[Sequence[float], Sequence[float]],
    lag: LagSpec,
    min_bin_count: int,
    min_bins: int | None,
    lag_bounds_hz: tuple[float, float],
    min_speed_mps: float | None,
    bootstrap: int,
    rng: np.random.Generator | None,
    ci_level: float,
    extra: Any = None,
    selection_kwargs: Mapping[str, Any] | None = None,
    what: str | None = None,
    max_search_samples: int | None = None,
    weighting: Weighting = "none",
    bin_location: BinLocation = "centre",
) -> Any:
    """Shared fit of a lagged polynomial map (traction eq 2.3, fuel eq 2.5)."""
    max_search_samples = MAX_LAG_SEARCH_SAMPLES if max_search_samples is None else int(max_search_samples)
    min_count = _check_min_count(min_bin_count)
    if bootstrap and not isinstance(rng, np.random.Generator):
        raise MapDataError(f"bootstrap={bootstrap} needs rng=np.random.Generator, got {type(rng).__name__}")
    kw: dict[str, Any] = dict(selection_kwargs or {})
    if min_speed_mps is not None:
        kw["min_speed_mps"] = float(min_speed_mps)
    masks, report = selection_masks(frames, kind, steady_state=steady_state, **kw)
    what = what or f"{cls.kind} map"
    if report.n_selected == 0:
        missing = "selected samples"
        if kind == "fuel":
            band = report.mass_band_kg
            missing = ("steady-state samples" if report.steady_state else "samples") + (
                f" in the mass band {band[0]:.0f}–{band[1]:.0f} kg" if band is not None else ""
            )
        raise InsufficientData(
            f"{what}: no {missing} pass the selection ({report.summary()})", missing=missing, report=report
        )
    target = cols.TRACTION_FORCE_N if kind == "traction" else cols.FUEL_RATE_LPH
    if isinstance(lag, str) and lag != "fit":
        raise MapDataError(f"lag must be 'fit', a frequency in Hz or None, got {lag!r}")
    n_search = 0
    try:
        search_trips = _search_subset(masks, lag, max_search_samples)
        if search_trips is not None:
            # lag search on every m-th trip, coefficients and r² on all trips at the found lag
            sub = LaggedSurfaceProblem(
                [frames[i] for i in search_trips],
                [masks[i] for i in search_trips],
                target,
                cls.terms,
                bins[0],
                bins[1],
                min_count,
                what,
                min_bins,
                weighting,
                bin_location,
            )
            lag = sub.solve(lag, lag_bounds_hz).lag_hz
            n_search = sub.n_samples
            del sub
        problem = LaggedSurfaceProblem(
            frames, masks, target, cls.terms, bins[0], bins[1], min_count, what, min_bins, weighting, bin_location
        )
        if lag == "fit":
            best = problem.solve(lag, lag_bounds_hz)
            best_bins = problem.bins(best.lag_hz)
            n_search = problem.n_samples
        else:
            best, best_bins = problem.evaluate_with_bins(None if lag is None else float(lag))
    except InsufficientData as exc:
        raise InsufficientData(f"{exc} ({report.summary()})", missing=exc.missing, report=report) from None
    fields: dict[str, Any] = {} if extra is None else dict(extra(best_bins))
    m = cls(
        coefficients=tuple(float(c) for c in best.coefficients),
        lag_hz=best.lag_hz,
        r2=float(best.r2),
        r2_bins=_bins_r2(best_bins, best.coefficients, cls.terms, min_count, bin_location),
        bins=best_bins,
        n_samples=problem.n_samples,
        n_trips=int(sum(bool(x.any()) for x in masks)),
        fit_window_s=fit_window_s(frames, masks),
        min_bin_count=min_count,
        selection=report,
        n_lag_search_samples=int(n_search),
        weighting=weighting,
        bin_location=bin_location,
        **fields,
    )
    if bootstrap:
        m = m.with_bootstrap(rng, int(bootstrap), ci_level)
    return m


def _search_subset(masks: Sequence[npt.NDArray[np.bool_]], lag: LagSpec, max_samples: int) -> list[int] | None:
    """Trips for the lag search when the selection is larger than ``max_samples`` (None: use all)."""
    if lag != "fit":
        return None
    counts = np.array([int(m.sum()) for m in masks])
    total = int(counts.sum())
    if total <= max_samples:
        return None
    trips = np.flatnonzero(counts)
    step = math.ceil(total / max_samples)
    chosen = trips[::step].tolist()
    return chosen if len(chosen) >= 2 else None


def _bins_r2(
    b: BinStats, coef: Sequence[float] | FloatArray, terms: Terms, min_count: int, location: BinLocation = "centre"
) -> float:
    ok = b.filled(min_count) & np.isfinite(b.mean)
    vc, pc = b.locations(location)
    return r_squared(b.mean[ok], polynomial_surface(coef, terms, vc[ok], pc[ok]))


__all__ = [
    "DEFAULT_MIN_BIN_COUNT",
    "DEFAULT_PEDAL_EDGES_PCT",
    "DEFAULT_SPEED_EDGES_MPS",
    "TABLE_2_3",
    "THESIS_SIMPLE_R2",
    "THESIS_TRACTION_LAG_HZ",
    "THESIS_TRACTION_R2",
    "TRACTION_TERMS",
    "BinStats",
    "CoefficientBootstrap",
    "InsufficientData",
    "LaggedPolynomialMap",
    "LaggedSurfaceProblem",
    "MapDataError",
    "TractionMap",
    "bin_statistics",
    "bootstrap_bin_fit",
    "coefficients_from_table",
    "first_order_lag",
    "fit_bin_means",
    "fit_traction_map",
    "lag_coefficients",
    "mid_gear_ratio",
    "polynomial_design",
    "polynomial_surface",
    "r_squared",
    "simple_traction_force_n",
    "simple_traction_gain_n_per_pct",
    "squared_correlation",
    "thesis_traction_map",
]
