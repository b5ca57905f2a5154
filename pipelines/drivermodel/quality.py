"""Quality of a driver-model fit: a verdict with its reasons, and the fitted weight's interval (thesis §3.5).

A fit always returns numbers; whether they mean anything is a separate question this module answers
from documented criteria (:class:`QualityCriteria`), each a measured value with its threshold:

* **Γ level** against the thesis's drivers' residual (Γ_DC = 0.0134, Table 3-4; Γ_CF = 0.0808,
  Table 3-5; the thesis calls Γ = 0.05 "twenty times better than the no-action case", §3.6): good up
  to ``good_gamma_ratio`` times the reference (capped at ``good_gamma_max``), failed above
  ``failed_gamma`` (the model then explains less than 60 % of what the standing-still run misses;
  the issue-19 on-road fit had Γ = 0.917).
* **Identifiability** (the Γ / prediction-error curve's curvature): the weights whose objective is
  within the likelihood-ratio threshold of the minimum (:func:`likelihood_interval`; the residual's
  autocorrelation sets the effective number of independent samples). The thesis reads a fit as a
  lower bound (§3.5: "the optimal value ... can be treated as a lower bound"; weights above it change
  the model's behaviour little), so the check is on the lower side: an open lower end, or one more
  than ``max_good_lower_decades`` below the estimate, is weak; the upper end is reported.
* **Bounds hit**: a weight at its search bound is a bound, not a point (weak).
* **Does the fitted model move the vehicle like the recording**: the fitted model re-run on the
  session's task (the replay of Γ) must cover the recorded distance and follow the recorded speed:
  distance ratio and RMS speed difference relative to the recorded RMS speed. A model that barely
  moves (ratio < ``failed_distance_ratio``) is failed whatever its Γ.

The verdict is the worst of the checks: ``good``, ``weak`` (usable, with the reasons shown), or
``failed`` (never feeds a simulation unless the request says ``allow_unreliable``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import numpy.typing as npt
from scipy import stats
from scipy.optimize import brentq

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.tasks import TaskKind

FloatArray = npt.NDArray[np.float64]

#: The thesis's drivers' mean residual: Γ_DC (Table 3-4, q1s-only cost) and Γ_CF (Table 3-5, q1d-only cost).
THESIS_GAMMA_DC = 0.0134
THESIS_GAMMA_CF = 0.0808


class Verdict(StrEnum):
    """How far a fit can be trusted."""

    GOOD = "good"
    WEAK = "weak"
    FAILED = "failed"


_ORDER = {Verdict.GOOD: 0, Verdict.WEAK: 1, Verdict.FAILED: 2}


def worst(*verdicts: Verdict) -> Verdict:
    """The least trustworthy of ``verdicts`` (good < weak < failed)."""
    return max(verdicts, key=lambda v: _ORDER[v], default=Verdict.GOOD)


class Identifiability(StrEnum):
    """Shape of the fitted weight's likelihood interval on the search range."""

    POINT = "point"  # closed on both sides
    LOWER_BOUND = "lower-bound"  # closed below, open above: the thesis's reading (§3.5)
    UPPER_BOUND = "upper-bound"  # open below
    FLAT = "flat"  # open on both sides: the data do not pin the weight


@dataclass(frozen=True)
class QualityCriteria:
    """Thresholds of the verdict (module docstring); every one is reported with the measured value.

    Attributes
    ----------
    gamma_reference : the thesis drivers' residual per task (Tables 3-4 / 3-5)
    good_gamma_ratio : good while Γ ≤ ratio × reference ...
    good_gamma_max : ... and Γ ≤ this
    failed_gamma : failed above this Γ
    level : confidence level of the weight's likelihood interval
    max_good_lower_decades : weak when the interval reaches more than this many decades (log10) below the
        estimate; its upper side is not held against a fit, as the thesis reads its fits as lower bounds
        (§3.5: weights above them change the model's behaviour little)
    good_distance_ratio : good while the replay's distance / the recorded distance is within ±this of 1
    failed_distance_ratio : failed when the replay covers less than this share of the recorded distance
    good_speed_error : good while RMS(v_model − v_recorded) / RMS(v_recorded) ≤ this
    failed_speed_error : failed above this
    """

    gamma_reference: dict[str, float] = field(
        default_factory=lambda: {
            str(TaskKind.DRIVE_CYCLE): THESIS_GAMMA_DC,
            str(TaskKind.CAR_FOLLOWING): THESIS_GAMMA_CF,
        }
    )
    good_gamma_ratio: float = 4.0
    good_gamma_max: float = 0.15
    failed_gamma: float = 0.4
    level: float = 0.95
    max_good_lower_decades: float = 1.0
    good_distance_ratio: float = 0.1
    failed_distance_ratio: float = 0.5
    good_speed_error: float = 0.1
    failed_speed_error: float = 0.3

    def good_gamma(self, task: TaskKind | str) -> float:
        """Largest Γ a good fit of ``task`` may have."""
        return min(self.good_gamma_ratio * self.gamma_reference[str(TaskKind(task))], self.good_gamma_max)

    def as_dict(self) -> dict[str, object]:
        return dict(self.__dict__)


DEFAULT_CRITERIA = QualityCriteria()


@dataclass(frozen=True)
class Check:
    """One criterion: what was measured, the threshold and the verdict it gives."""

    name: str
    verdict: Verdict
    value: float | str | None
    reason: str

    def as_dict(self) -> dict[str, object]:
        return {"name": self.name, "verdict": str(self.verdict), "value": self.value, "reason": self.reason}


@dataclass(frozen=True)
class WeightInterval:
    """Likelihood interval of the first fitted weight (log10), with the effective sample count behind it.

    ``low``/``high`` are the weight's bounds [weight units]; an open side is at the search bound and
    flagged. ``n_effective`` is the number of independent samples the residual's autocorrelation allows.
    """

    name: str
    estimate: float
    low: float
    high: float
    low_open: bool
    high_open: bool
    level: float
    n_effective: float
    identifiability: Identifiability

    @property
    def width_decades(self) -> float:
        return float(math.log10(self.high) - math.log10(self.low))

    def as_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "estimate": self.estimate,
            "low": self.low,
            "high": self.high,
            "low_open": self.low_open,
            "high_open": self.high_open,
            "level": self.level,
            "n_effective": self.n_effective,
            "identifiability": str(self.identifiability),
        }


@dataclass(frozen=True)
class FitQuality:
    """The verdict of a fit, the reasons behind it (one per failed or weak check) and every check made."""

    verdict: Verdict
    reasons: tuple[str, ...]
    checks: tuple[Check, ...]

    def as_dict(self) -> dict[str, object]:
        return {
            "verdict": str(self.verdict),
            "reasons": list(self.reasons),
            "checks": [c.as_dict() for c in self.checks],
        }


def effective_sample_size(residual: FloatArray, max_lag: int | None = None) -> float:
    """Independent samples in an autocorrelated residual: ``n / (1 + 2 Σ ρ_k)`` over the initial positive lags.

    The residual of a closed-loop fit drifts for seconds (output error) and an intermittent driver's
    prediction error repeats over a hold; counting every sample would make the likelihood interval
    far too narrow. The sum stops at the first lag with ρ_k ≤ 0 (Geyer's initial positive sequence).
    """
    e = np.asarray(residual, float)
    e = e[np.isfinite(e)]
    n = e.size
    if n < 4:
        return float(max(n, 1))
    e = e - e.mean()
    var = float(e @ e) / n
    if var <= 0:
        return float(n)
    kmax = min(n - 1, max_lag or n // 4)
    f = np.fft.rfft(e, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[: kmax + 1] / (n * var)
    stop = np.flatnonzero(acf[1:] <= 0)
    k = int(stop[0]) if stop.size else kmax
    tau = 1.0 + 2.0 * float(np.sum(acf[1 : k + 1]))
    return float(np.clip(n / max(tau, 1.0), 1.0, n))


def likelihood_interval(
    objective: Callable[[float], float],
    z_fit: float,
    j_fit: float,
    n_effective: float,
    bounds_log10: tuple[float, float],
    level: float = 0.95,
    step_log10: float = 0.25,
) -> tuple[float, float, bool, bool]:
    """The log10-weight interval where ``n_eff · log(J(z) / J_fit) ≤ χ²₁(level)`` (a likelihood-ratio set).

    For Gaussian residuals with ``n_eff`` independent samples the objective (a normalised sum of
    squares) gives the profile likelihood, so this is the usual likelihood-ratio interval. The
    objective is stepped out from the fit by ``step_log10`` until it crosses the threshold or
    reaches a bound, then the crossing is found by Brent's method. Returns ``(low, high, low_open,
    high_open)`` in log10.
    """
    if not j_fit > 0 or not n_effective > 0:
        raise DriverModelError(
            f"likelihood_interval needs J_fit > 0 and n_effective > 0, got {j_fit!r}, {n_effective!r}"
        )
    thr = j_fit * math.exp(float(stats.chi2.ppf(level, 1)) / n_effective)
    lo_b, hi_b = bounds_log10

    def g(z: float) -> float:
        return objective(z) - thr

    def side(direction: float) -> tuple[float, bool]:
        z_in = z_fit
        while True:
            z_out = min(max(z_in + direction * step_log10, lo_b), hi_b)
            if g(z_out) > 0:
                return float(brentq(g, min(z_in, z_out), max(z_in, z_out), xtol=1e-3)), False
            if z_out in (lo_b, hi_b):
                return z_out, True
            z_in = z_out

    lo, lo_open = side(-1.0)
    hi, hi_open = side(+1.0)
    return lo, hi, lo_open, hi_open


def classify(low_open: bool, high_open: bool) -> Identifiability:
    """Shape of an interval from which of its ends are open."""
    if low_open and high_open:
        return Identifiability.FLAT
    if low_open:
        return Identifiability.UPPER_BOUND
    if high_open:
        return Identifiability.LOWER_BOUND
    return Identifiability.POINT


def check_gamma(gamma: float, task: TaskKind | str, c: QualityCriteria = DEFAULT_CRITERIA) -> Check:
    """Γ against the thesis's drivers' residual (Tables 3-4/3-5)."""
    ref, good = c.gamma_reference[str(TaskKind(task))], c.good_gamma(task)
    if not math.isfinite(gamma) or gamma > c.failed_gamma:
        return Check(
            "gamma",
            Verdict.FAILED,
            gamma,
            f"Γ = {gamma:.3f} > {c.failed_gamma}: the fitted model explains less than "
            f"{100 * (1 - c.failed_gamma):.0f} % of what a standing-still model misses (1 = never moves)",
        )
    if gamma > good:
        return Check(
            "gamma",
            Verdict.WEAK,
            gamma,
            f"Γ = {gamma:.3f} is {gamma / ref:.1f}× the thesis drivers' residual {ref} (good up to {good:.3f})",
        )
    return Check("gamma", Verdict.GOOD, gamma, f"Γ = {gamma:.4f} ≤ {good:.3f} ({gamma / ref:.1f}× the thesis's {ref})")


def check_identifiability(w: WeightInterval, c: QualityCriteria = DEFAULT_CRITERIA) -> Check:
    """The fitted weight's likelihood interval: closed (or the thesis's lower bound) and not too wide."""
    span = f"{w.name} {w.level:.0%} interval [{w.low:.3g}{'(open)' if w.low_open else ''}, "
    span += f"{w.high:.3g}{'(open)' if w.high_open else ''}] from {w.n_effective:.0f} effective samples"
    if w.identifiability is Identifiability.FLAT:
        return Check("identifiability", Verdict.WEAK, str(w.identifiability), f"not identified: {span}")
    if w.identifiability is Identifiability.UPPER_BOUND:
        return Check(
            "identifiability",
            Verdict.WEAK,
            str(w.identifiability),
            f"no lower bound (smaller weights fit as well): {span}",
        )
    below = math.log10(w.estimate) - math.log10(w.low)
    if below > c.max_good_lower_decades:
        return Check(
            "identifiability",
            Verdict.WEAK,
            below,
            f"weights {10**below:.0f}× lower fit as well ({below:.1f} decades > {c.max_good_lower_decades}): {span}",
        )
    what = "a lower bound (thesis §3.5)" if w.identifiability is Identifiability.LOWER_BOUND else "identified"
    return Check("identifiability", Verdict.GOOD, str(w.identifiability), f"{what}: {span}")


def check_bounds(at_bound: tuple[str, ...]) -> Check:
    """A weight at its search bound is a bound, not a point."""
    if at_bound:
        return Check(
            "bounds",
            Verdict.WEAK,
            ",".join(at_bound),
            f"{', '.join(at_bound)} at the search bound: a bound, not a value",
        )
    return Check("bounds", Verdict.GOOD, None, "no weight at a search bound")


def check_motion(
    model_speed_mps: FloatArray,
    model_distance_m: float,
    recorded_speed_mps: FloatArray,
    recorded_distance_m: float,
    c: QualityCriteria = DEFAULT_CRITERIA,
) -> tuple[Check, Check]:
    """Does the fitted model move the vehicle like the recording: distance ratio and relative RMS speed difference."""
    ratio = model_distance_m / recorded_distance_m if recorded_distance_m > 0 else math.nan
    if not math.isfinite(ratio) or ratio < c.failed_distance_ratio:
        d = Check(
            "distance",
            Verdict.FAILED,
            ratio,
            f"the fitted model covers {ratio:.0%} of the recorded {recorded_distance_m:.0f} m (it barely moves)",
        )
    elif abs(ratio - 1) > c.good_distance_ratio:
        d = Check("distance", Verdict.WEAK, ratio, f"the fitted model covers {ratio:.0%} of the recorded distance")
    else:
        d = Check("distance", Verdict.GOOD, ratio, f"the fitted model covers {ratio:.1%} of the recorded distance")
    v_rec = np.asarray(recorded_speed_mps, float)
    n = min(v_rec.size, np.asarray(model_speed_mps).size)
    rms_rec = float(np.sqrt(np.mean(v_rec[:n] ** 2)))
    err = float(np.sqrt(np.mean((np.asarray(model_speed_mps, float)[:n] - v_rec[:n]) ** 2))) / max(rms_rec, 1e-9)
    v = Verdict.GOOD if err <= c.good_speed_error else (Verdict.WEAK if err <= c.failed_speed_error else Verdict.FAILED)
    return d, Check("speed", v, err, f"RMS speed difference {err:.1%} of the recorded RMS speed")


def verdict_of(checks: tuple[Check, ...]) -> FitQuality:
    """Combine checks: the worst verdict, with the reasons of every check that is not good."""
    v = worst(*(c.verdict for c in checks))
    reasons = tuple(c.reason for c in checks if c.verdict is not Verdict.GOOD)
    return FitQuality(v, reasons, checks)
