"""Issue-19 item 3: assisted fits (framework, weights, ρ1) from sessions with planted truth, and the Chapter 4 prior.

Synthetic assisted sessions come from the model's own assisted closed loop (aap.simulate_assisted) with planted
framework, weight and ρ1, the human-like noise of test_fitting (0.65 N + 6.5 %, 0.3 s hold) and sensor noise.
Seeds 5 and 9 were used while developing the fit; 13, 17 and 23 only here.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.drivermodel.aap import Framework, simulate_assisted
from pipelines.drivermodel.adaptation import THESIS_PRIOR, adapted_case, fit_adaptation
from pipelines.drivermodel.cycles import DriveCycle
from pipelines.drivermodel.fitting import fit_driver
from pipelines.drivermodel.sessions import Session, session_from_result
from pipelines.drivermodel.tasks import (
    DriverWeights,
    Headway,
    SensorimotorNoise,
    SimulationOptions,
    TaskKind,
    car_following_scenario,
    drive_cycle_scenario,
    simulate,
)

HUMAN = SimulationOptions(hold_s=0.3, noise=SensorimotorNoise(0.65, 0.065), headway=Headway(2.0, 5.0))


def _session(cycle: DriveCycle, task: TaskKind, q: float, fw: str, rho1: float, seed: int) -> Session:
    rng = np.random.default_rng(seed)
    if task is TaskKind.CAR_FOLLOWING:
        sc = car_following_scenario(cycle.speed_mps, 0.1, 5.0 + 2.0 * float(cycle.speed_mps[0]))
        w = DriverWeights(q1d=q)
    else:
        sc = drive_cycle_scenario(cycle.speed_mps, 0.1)
        w = DriverWeights(q1s=q)
    r = (
        simulate(sc, w, options=HUMAN, rng=rng)
        if fw == "none"
        else simulate_assisted(sc, w, fw, rho1, options=HUMAN, rng=rng)
    )
    return session_from_result(r, measurement_noise=(0.002, 0.02), rng=rng)


@pytest.mark.parametrize(("fw", "rho1", "q"), [("decentralised", 1.0, 300.0), ("one-sided", 0.5, 300.0)])
def test_drive_cycle_assisted_fit_recovers_framework_rho_and_weight(
    cycle_10hz: DriveCycle, fw: str, rho1: float, q: float
) -> None:
    af = fit_adaptation([_session(cycle_10hz, TaskKind.DRIVE_CYCLE, q, fw, rho1, 13)])
    assert af.best.framework == Framework(fw)
    assert af.best.rho1 == pytest.approx(rho1, abs=0.1)
    assert q / 1.5 <= af.best.fit.weights.q1s <= q * 1.5
    assert af.best.fit.verdict == "good"
    assert af.lr_statistic is not None and (af.lr_statistic > 3.84) == (fw == "one-sided")


@pytest.mark.slow
def test_car_following_cooperative_driver_is_identified_with_the_unassisted_headway(cycle_10hz: DriveCycle) -> None:
    """The thesis's §4.5.2 procedure: the unassisted fit (its jointly estimated headway), then the assisted fit."""
    un = fit_driver(_session(cycle_10hz, TaskKind.CAR_FOLLOWING, 300.0, "none", 1.0, 17))
    af = fit_adaptation([_session(cycle_10hz, TaskKind.CAR_FOLLOWING, 300.0, "one-sided", 0.5, 23)], un)
    assert af.best.framework is Framework.ONE_SIDED and af.best.rho1 == pytest.approx(0.5, abs=0.1)
    assert 200.0 <= af.best.fit.weights.q1d <= 450.0
    assert af.weight_ratio is not None and 0.6 < af.weight_ratio < 1.5  # planted: unchanged weight
    assert af.headway == un.headway


def test_car_following_without_an_unassisted_fit_says_rho_is_not_identifiable(cycle_10hz: DriveCycle) -> None:
    af = fit_adaptation([_session(cycle_10hz, TaskKind.CAR_FOLLOWING, 300.0, "decentralised", 1.0, 13)])
    assert set(af.fits) == {"decentralised"} and af.notes and "not identifiable" in af.notes[0]
    assert 200.0 <= af.best.fit.weights.q1d <= 450.0
    assert af.headway is not None and af.headway.t_thw_s == pytest.approx(2.0, rel=0.03)


def test_thesis_prior_draws_follow_the_documented_groups() -> None:
    p = THESIS_PRIOR[TaskKind.CAR_FOLLOWING]
    ratio, rho = p.draw(np.random.default_rng(0), 20000)
    assert np.median(ratio) == pytest.approx(p.weight_ratio_median, rel=0.03)
    coop = rho < 0.8
    assert coop.mean() == pytest.approx(1 / 9, abs=0.01)
    assert np.mean(rho[coop]) == pytest.approx(0.5, abs=0.01) and rho[~coop].min() >= 0.85
    _, dc_rho = THESIS_PRIOR[TaskKind.DRIVE_CYCLE].draw(np.random.default_rng(1), 100)
    assert np.all(dc_rho == 1.0) and THESIS_PRIOR[TaskKind.DRIVE_CYCLE].framework is Framework.DECENTRALISED
    assert all("assumed" in " ".join(q.notes) for q in THESIS_PRIOR.values())


def test_adapted_case_uses_the_own_fit_where_it_exists(cycle_10hz: DriveCycle) -> None:
    w = DriverWeights(q1s=300.0)
    prior = adapted_case(w, "drive-cycle", None, np.random.default_rng(2), 6)
    assert prior.source == "thesis Chapter 4 prior" and len(prior.draws) == 6
    af = fit_adaptation([_session(cycle_10hz, TaskKind.DRIVE_CYCLE, 300.0, "one-sided", 0.5, 13)])
    own = adapted_case(w, "drive-cycle", af, np.random.default_rng(2), 6)
    assert own.source == "own assisted fit" and own.framework is Framework.ONE_SIDED
    assert own.point[1] == pytest.approx(af.best.rho1)


def test_peak_pedal_with_feedback_in_car_following_against_the_thesis(capsys: pytest.CaptureFixture[str]) -> None:
    """The thesis's finding (§4.6): peak pedal ≈ 20 % lower with feedback. In the model: nine drivers over the thesis
    range q1d 25–2200, the reference cycle, the thesis controller; ``fixed`` and ``adapted`` (the Chapter 4 prior,
    8 draws each). Measured: the peak falls on average, by 14–22 % for the loose third (q1d ≤ 80), ~0 for tight
    drivers whose peak is the lead vehicle's launch, and adaptation adds little to it (README, limitations)."""
    from pipelines.drivermodel.cases import DriverModel, run_whatif_cases
    from pipelines.drivermodel.whatif import cycle_scenario

    fixed, adapted = [], []
    for i, q in enumerate(np.geomspace(25.0, 2200.0, 9)):
        w = DriverWeights(q1d=float(q))
        dm = DriverModel(w, None, adapted=adapted_case(w, "car-following", None, np.random.default_rng(i), 8))
        out = run_whatif_cases(
            dm, [cycle_scenario("cshvr")], ["decentralised"], "car-following", headway=Headway(2.0, 5.0)
        )
        fixed.append(out.cases["fixed"].differences["decentralised"]["peak_pedal_change_pct"].expected)
        adapted.append(out.cases["adapted"].differences["one-sided"]["peak_pedal_change_pct"].expected)
    with capsys.disabled():
        print(
            f"\npeak pedal with feedback, car following, thesis drivers q1d 25–2200: fixed {np.mean(fixed):+.1f} %, "
            f"adapted {np.mean(adapted):+.1f} % (loose third {np.mean(adapted[:3]):+.1f} %); thesis ≈ −20 %"
        )
    assert np.mean(adapted) < 0 and np.mean(fixed) < 0
    assert np.mean(adapted[:3]) < -10.0
