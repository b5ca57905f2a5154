"""Issue-19 item 1: car-following fits from what a user has — the headway estimated jointly with the weight.

No test here hands the fit the true headway. The sessions come from the model itself with planted weights and
headway (2.0 s + 5.0 m), human-like force noise (0.65 N + 6.5 %, the thesis drivers' residual; test_fitting),
a 0.3 s hold and sensor noise. Tuning: the joint search (scan, Nelder-Mead, re-scan) was developed on the
reference cycle (the modified CSHVR, the thesis-style cycle) with seeds 300–302; checked here on cycles it was
never tuned on (UK bus, WVU suburban, NYC truck) and other seeds.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipelines.drivermodel.cycles import DriveCycle, limit_deceleration, load_cycle, modify_cycle, reference_cycle
from pipelines.drivermodel.fitting import fit_driver, fit_driver_sessions
from pipelines.drivermodel.sessions import Session, estimate_headway, session_from_result, write_session_csv
from pipelines.drivermodel.tasks import (
    DriverWeights,
    Headway,
    SensorimotorNoise,
    SimulationOptions,
    simulate_car_following,
)

HUMAN_NOISE = SensorimotorNoise(additive_n=0.65, relative=0.065)
PLANTED = Headway(2.0, 5.0)


def _cycle(name: str, dt_s: float = 0.1) -> DriveCycle:
    if name == "reference":
        return reference_cycle(dt_s)
    return limit_deceleration(modify_cycle(load_cycle(name), duration_s=240.0), 0.1).resample(dt_s)


def _session(cycle: DriveCycle, q1d: float, seed: int, dt_s: float = 0.1, headway: Headway = PLANTED) -> Session:
    rng = np.random.default_rng(seed)
    opts = SimulationOptions(hold_s=0.3, noise=HUMAN_NOISE, headway=headway)
    r = simulate_car_following(cycle.speed_mps, dt_s, DriverWeights(q1d=q1d), options=opts, rng=rng)
    return session_from_result(r, measurement_noise=(0.002, 0.02), rng=rng)


def test_least_squares_headway_is_biased_and_absorbed_by_the_weight() -> None:
    """The cause of the issue-19 bias: the (speed, gap) line is off because a steady force needs a steady gap error,
    and a fit handed that headway lets q1d absorb it (planted 300 → ≈ 0.03×)."""
    s = _session(_cycle("reference"), 300.0, 301)
    ls = estimate_headway(s)
    assert ls.t_thw_s > 2.02 and ls.l_thw_m < 4.6
    biased = fit_driver(s, headway=ls)
    assert biased.weights.q1d < 300.0 / 5
    joint = fit_driver(s)
    assert joint.headway_source == "joint"
    assert 300.0 / 1.5 <= joint.weights.q1d <= 300.0 * 1.5


@pytest.mark.parametrize("cycle_name", ["reference", "ukbus6", "wvusub", "nyctruck"])
@pytest.mark.parametrize("q1d", [25.0, 300.0, 2200.0])
def test_joint_headway_fit_recovers_planted_weight_and_headway(cycle_name: str, q1d: float) -> None:
    """Within 1.5x of the planted q1d over the thesis's range, the headway within 2 % and 0.3 m, verdict good.

    Seed 7 (not a tuning seed) on the reference cycle; the three other cycles were never used in tuning.
    """
    s = _session(_cycle(cycle_name), q1d, 7 + int(q1d))
    fit = fit_driver(s)
    assert fit.method == "prediction-error" and fit.headway_source == "joint"
    assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5
    assert fit.headway is not None
    assert fit.headway.t_thw_s == pytest.approx(2.0, rel=0.02)
    assert fit.headway.l_thw_m == pytest.approx(5.0, abs=0.3)
    assert fit.verdict == "good", fit.quality
    assert fit.interval is not None and fit.interval.low < fit.weights.q1d < fit.interval.high


def test_a_different_planted_headway_is_found() -> None:
    """Not a prior pulled towards 2 s + 5 m: a driver keeping 1.4 s + 8 m is recovered as such (NYC truck cycle)."""
    hw = Headway(1.4, 8.0)
    fit = fit_driver(_session(_cycle("nyctruck"), 600.0, 11, headway=hw))
    assert fit.headway is not None
    assert fit.headway.t_thw_s == pytest.approx(1.4, rel=0.03) and fit.headway.l_thw_m == pytest.approx(8.0, abs=0.4)
    assert 400.0 <= fit.weights.q1d <= 900.0


def test_three_runs_pooled_share_one_headway() -> None:
    runs = [_session(_cycle("wvusub"), 2200.0, 40 + k) for k in range(3)]
    fit = fit_driver_sessions(runs)
    assert fit.headway_source == "joint" and fit.headway is not None
    assert fit.headway.t_thw_s == pytest.approx(2.0, rel=0.02)
    assert 2200.0 / 1.5 <= fit.weights.q1d <= 2200.0 * 1.5


@pytest.mark.slow
@pytest.mark.parametrize("q1d", [25.0, 2200.0])
def test_joint_headway_fit_at_the_simulator_rate(q1d: float) -> None:
    """50 Hz (the thesis's simulator), UK bus cycle (not tuned on)."""
    fit = fit_driver(_session(_cycle("ukbus6", 0.02), q1d, 3, dt_s=0.02))
    assert q1d / 1.5 <= fit.weights.q1d <= q1d * 1.5
    assert fit.headway is not None and fit.headway.t_thw_s == pytest.approx(2.0, rel=0.02)


def test_drivermodel_fit_cli_on_a_session_file(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    """The user's path: a session CSV (no headway in it) through ``drivermodel fit --session FILE --json``."""
    import argparse

    from service.cli.drivermodel import register

    f = tmp_path / "cf.csv"
    write_session_csv(_session(_cycle("ukbus6"), 300.0, 21), f)
    parser = argparse.ArgumentParser(prog="haulwise")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["drivermodel", "fit", "--session", str(f), "--json"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert 200.0 <= out["weights"]["q1d"] <= 450.0
    assert out["headway"]["t_thw_s"] == pytest.approx(2.0, rel=0.02) and out["headway_source"] == "joint"
    assert out["verdict"] == "good"
