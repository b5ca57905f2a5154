"""Fit quality (issue 19 item 2): the verdict's criteria, each against an oracle or a planted failure."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.drivermodel.cycles import DriveCycle
from pipelines.drivermodel.fitting import fit_driver, fit_on_road
from pipelines.drivermodel.quality import (
    Identifiability,
    Verdict,
    check_gamma,
    check_motion,
    classify,
    effective_sample_size,
    likelihood_interval,
    verdict_of,
)
from pipelines.drivermodel.sessions import session_from_result
from pipelines.drivermodel.tasks import DriverWeights, SimulationOptions, simulate_drive_cycle
from pipelines.drivermodel.vehicle import VehiclePedalModel


def test_effective_sample_size_of_an_ar1_residual() -> None:
    """Oracle: an AR(1) series with coefficient a has n (1 − a) / (1 + a) independent samples."""
    rng = np.random.default_rng(0)
    n, a = 200_000, 0.8
    e = np.empty(n)
    e[0] = 0.0
    w = rng.standard_normal(n)
    for k in range(1, n):
        e[k] = a * e[k - 1] + w[k]
    assert effective_sample_size(e) == pytest.approx(n * (1 - a) / (1 + a), rel=0.1)
    assert effective_sample_size(rng.standard_normal(5000)) == pytest.approx(5000, rel=0.1)


@settings(max_examples=40, deadline=None)
@given(
    z0=st.floats(-1.0, 4.0),
    curvature=st.floats(0.5, 20.0),
    n_eff=st.floats(5.0, 5000.0),
)
def test_likelihood_interval_of_a_quadratic_objective(z0: float, curvature: float, n_eff: float) -> None:
    """Oracle: J(z) = J0 (1 + c (z − z0)²) crosses J0 exp(χ²/n) at z0 ± sqrt((exp(χ²/n) − 1) / c)."""
    j0 = 0.02
    lo, hi, lo_open, hi_open = likelihood_interval(
        lambda z: j0 * (1 + curvature * (z - z0) ** 2), z0, j0, n_eff, (-3.0, 6.0)
    )
    half = math.sqrt((math.exp(3.841458820694124 / n_eff) - 1) / curvature)
    if z0 - half > -3.0:
        assert not lo_open and lo == pytest.approx(z0 - half, abs=2e-3)
    if z0 + half < 6.0:
        assert not hi_open and hi == pytest.approx(z0 + half, abs=2e-3)
    assert lo <= z0 <= hi


def test_a_flat_objective_is_not_identified() -> None:
    lo, hi, lo_open, hi_open = likelihood_interval(lambda z: 0.1, 2.0, 0.1, 50.0, (-3.0, 6.0))
    assert (lo, hi, lo_open, hi_open) == (-3.0, 6.0, True, True)
    assert classify(lo_open, hi_open) is Identifiability.FLAT
    assert classify(False, True) is Identifiability.LOWER_BOUND


def test_gamma_levels_against_the_thesis_drivers() -> None:
    assert check_gamma(0.013, "drive-cycle").verdict is Verdict.GOOD
    assert check_gamma(0.1, "drive-cycle").verdict is Verdict.WEAK
    assert check_gamma(0.917, "drive-cycle").verdict is Verdict.FAILED  # the issue-19 on-road fit
    assert check_gamma(0.08, "car-following").verdict is Verdict.GOOD  # the thesis's Table 3-5 mean
    assert check_gamma(float("nan"), "car-following").verdict is Verdict.FAILED


def test_a_model_that_does_not_move_fails() -> None:
    v = np.full(100, 15.0)
    d, s = check_motion(np.zeros(100), 0.0, v, 1500.0)
    assert d.verdict is Verdict.FAILED and s.verdict is Verdict.FAILED
    q = verdict_of((check_gamma(0.01, "drive-cycle"), d, s))
    assert q.verdict is Verdict.FAILED and len(q.reasons) == 2


def test_the_issue_19_on_road_failure_is_failed(cycle_10hz: DriveCycle) -> None:
    """A cruise-control stretch (pedal 0 % while the truck runs at 17–22 m/s) fed to the thesis-pedal fit: the
    fit converges, but the model never moves — failed, naming Γ and the distance."""
    t = np.arange(0.0, 300.0, 0.05)
    v = 19.5 + 2.5 * np.sin(2 * np.pi * t / 120.0)
    pedal = np.where((t > 100) & (t < 104), 3.0, 0.0)  # the driver touches the pedal once (issue: mean 0 %)
    fit = fit_on_road(t, v, pedal, VehiclePedalModel())
    assert fit.status.converged
    assert fit.verdict == "failed"
    assert any("distance" in r or "Γ" in r for r in fit.quality.reasons)  # type: ignore[union-attr]


def test_a_good_session_fit_is_good(cycle_10hz: DriveCycle) -> None:
    r = simulate_drive_cycle(cycle_10hz.speed_mps, 0.1, DriverWeights(q1s=300.0), options=SimulationOptions())
    fit = fit_driver(session_from_result(r))
    assert fit.verdict == "good" and fit.quality is not None and not fit.quality.reasons
    assert {c.name for c in fit.quality.checks} == {"gamma", "identifiability", "bounds", "distance", "speed"}
    d = fit.as_dict()
    assert d["verdict"] == "good" and d["interval"]["identifiability"] == "point"  # type: ignore[index]
