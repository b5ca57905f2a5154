"""What-if simulations, pedal-strategy optimisation and the JSON entry point (issue 9 items 4–5)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from pipelines.drivermodel.errors import SimulationSpecError
from pipelines.drivermodel.tasks import DriverWeights
from pipelines.drivermodel.whatif import (
    StrategyLimits,
    StrategyPoint,
    cycle_scenario,
    mean_ci,
    optimise_pedal_strategy,
    pareto_front,
    run_simulation,
    run_whatif,
    validate_simulation_spec,
)

GOOD = {"driver": {"weights": {"q1s": 300}}, "frameworks": ["decentralised", "one-sided"], "rho1": 0.75,
        "scenarios": [{"cycle": "cshvr", "duration_s": 120}]}


def test_run_simulation_is_json_in_json_out() -> None:
    out = run_simulation(GOOD)
    json.dumps(out)
    d = out["whatif"]["differences"]
    assert set(d) == {"decentralised", "one-sided"}
    runs = out["whatif"]["runs"]["none"]
    assert runs[0]["fuel_l"] > 0 and runs[0]["rms_feedback_force_n"] == 0.0


@pytest.mark.parametrize(("change", "field"), [
    ({"frameworks": ["telepathic"]}, "framework"),
    ({"rho1": 1.5}, "rho1"),
    ({"horizon_s": 0}, "horizon_s"),
    ({"driver": {"weights": {"q1s": -5}}}, "driver.weights.q1s"),
    ({"driver": None}, "driver"),
    ({"driver": {"weights": {"q1s": 0}}}, "driver.weights.q1s"),
    ({"scenarios": [{"cycle": "nowhere"}]}, "scenarios[0].cycle"),
    ({"optimise": {"limits": {"max_rms_feedback_force_n": 0}}}, "optimise.limits"),
    ({"optimise": {"limits": {"max_added_time_s": -1}}}, "optimise.limits.max_added_time_s"),
    ({"frameworks": ["cooperative"], "rho1": 1.0}, "rho1"),
    ({"colour": "red"}, "colour"),
])
def test_bad_specs_are_rejected_with_the_field(change: dict, field: str) -> None:  # type: ignore[type-arg]
    spec = {**GOOD, **change}
    with pytest.raises(SimulationSpecError) as e:
        validate_simulation_spec(spec)
    assert e.value.field == field


def test_mean_ci_matches_the_t_interval() -> None:
    d = mean_ci([1.0, 2.0, 3.0])
    h = stats.t.ppf(0.975, 2) * 1.0 / np.sqrt(3)
    assert d.mean == 2.0 and d.ci_low == pytest.approx(2.0 - h) and d.ci_high == pytest.approx(2.0 + h)


@settings(max_examples=50, deadline=None)
@given(pts=st.lists(st.tuples(st.floats(-10, 10), st.floats(0, 50)), min_size=1, max_size=30))
def test_pareto_front_is_non_dominated_and_dominates_the_rest(pts: list[tuple[float, float]]) -> None:
    cands = [StrategyPoint(1, 1, s, f, 0, 0, True) for s, f in pts]
    front = pareto_front(cands)
    for p in front:
        assert not any(q.fuel_saving_pct > p.fuel_saving_pct and q.rms_feedback_force_n <= p.rms_feedback_force_n
                       for q in cands)
    for q in cands:
        assert any(p.fuel_saving_pct >= q.fuel_saving_pct and p.rms_feedback_force_n <= q.rms_feedback_force_n
                   for p in front)


def test_strategy_optimisation_respects_limits() -> None:
    sc = [cycle_scenario("cshvr", duration_s=120.0)]
    lim = StrategyLimits(max_rms_feedback_force_n=3.0, max_added_time_s=5.0, max_speed_error_increase_mps=0.3)
    res = optimise_pedal_strategy(DriverWeights(q1s=300.0), sc, limits=lim, q2s_grid=(0.0, 80.0),
                                  q2phi_grid=(50.0, 1e5))
    assert len(res.points) == 4 and res.pareto
    for p in res.points:
        assert p.feasible == (p.rms_feedback_force_n <= 3.0 and p.added_time_s <= 5.0
                              and p.speed_error_increase_mps <= 0.3)
    if res.best is not None:
        assert res.best.feasible
        assert all(res.best.fuel_saving_pct >= p.fuel_saving_pct for p in res.points if p.feasible)


def test_whatif_reports_confidence_intervals_across_trips() -> None:
    t = np.arange(0.0, 121.0)
    trips = [cycle_scenario("cshvr", duration_s=120.0), cycle_scenario("wvusub", duration_s=120.0)]
    from pipelines.drivermodel.whatif import WhatIfScenario

    trips.append(WhatIfScenario("own-trip", t, np.clip(t / 8.0, 0, 12.0)))
    rep = run_whatif(DriverWeights(q1s=300.0), trips, ["decentralised"])
    d = rep.differences["decentralised"]["fuel_saving_pct"]
    assert d.n == 3 and d.ci_low <= d.mean <= d.ci_high
    assert len(rep.runs["none"]) == 3
