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


def test_pull_on_a_released_pedal_does_not_brake_the_vehicle():
    """Analytical oracle: with the pedal at its released stop the vehicle coasts, v̇ = −a v − c, whatever the pull.

    Before the stop was modelled in the step, a feedback motor pulling a released pedal (f2 < 0) drove the
    pedal angle through the stop inside the step and the linear traction turned it into a phantom brake.
    """
    from pipelines.drivermodel.mpc import simulate_closed_loop
    from pipelines.drivermodel.vehicle import IDX_ONE, IDX_V, VehiclePedalModel, initial_state

    model = VehiclePedalModel()
    dt, n, v0 = 0.1, 300, 20.0
    A, B = model.discretise(dt)
    zero = np.zeros(5)
    pull = np.full(n, -80.0)  # the motor pulls on the released pedal for 30 s
    tr = simulate_closed_loop(A, B, initial_state(v0), zero, np.zeros(n), zero, pull, max_travel_rad=0.36)
    Ac, _ = model.continuous()
    a, c = -Ac[IDX_V, IDX_V], -Ac[IDX_V, IDX_ONE]
    t = np.arange(n + 1) * dt
    v_coast = (v0 + c / a) * np.exp(-a * t) - c / a  # eq 3.5 linearised, pedal at 0
    assert np.all(tr.x[:, 0] == 0.0)
    np.testing.assert_allclose(tr.x[:, IDX_V], v_coast, rtol=1e-9, atol=1e-9)
    assert np.all(tr.f2_n == -80.0)


def test_push_beyond_full_travel_adds_no_traction():
    """At the full-travel stop the vehicle accelerates as with the pedal held at φ_max (eq 3.1–3.3), not more."""
    from pipelines.drivermodel.mpc import simulate_closed_loop
    from pipelines.drivermodel.vehicle import IDX_ONE, IDX_PHI, IDX_V, VehiclePedalModel, initial_state

    model = VehiclePedalModel()
    pmax = model.pedal.max_travel_rad
    dt, n, v0 = 0.1, 200, 5.0
    A, B = model.discretise(dt)
    zero = np.zeros(5)
    push = np.full(n, 500.0)  # far more than holds the pedal at full travel
    tr = simulate_closed_loop(A, B, initial_state(v0, pedal_rad=pmax), zero, push, max_travel_rad=pmax)
    Ac, _ = model.continuous()
    a, c = -Ac[IDX_V, IDX_V], -(Ac[IDX_V, IDX_ONE] + Ac[IDX_V, IDX_PHI] * pmax)
    t = np.arange(n + 1) * dt
    v_full = (v0 + c / a) * np.exp(-a * t) - c / a
    np.testing.assert_allclose(tr.x[:, IDX_V], v_full, rtol=1e-9, atol=1e-9)


def test_fuel_model_from_a_trucks_fitted_maps():
    """The spec's ``maps`` pick the truck's power map first, then its eq 2.5 map, else VECTO (named)."""
    from pipelines.drivermodel.nmpc import FuelMap, Powertrain
    from pipelines.drivermodel.whatif import PedalMapFuel, PowerMapFuel, fuel_model_from_maps
    from pipelines.fleet.fuel_map import POWER_TERMS, TABLE_2_4, PowerFuelMap

    pt = Powertrain()
    coefs = {f"q{i}{j}": c for (i, j), c in zip(POWER_TERMS, (1.0, 0.01, 1e-5, 20.0, 0.02, -1.0), strict=True)}
    model, desc = fuel_model_from_maps({"truck_id": 4, "version": 2, "power_fuel": {"coefficients": coefs},
                                        "fuel": {"steady": {"coefficients": dict(TABLE_2_4)}}}, pt)
    assert isinstance(model, PowerMapFuel) and "truck 4 map v2" in desc
    ref = PowerFuelMap(tuple(coefs[f"q{i}{j}"] for i, j in POWER_TERMS), 0.9, 10, (0.0, 1.0))
    w, T = np.array([100.0, 150.0, 200.0]), np.array([300.0, 1200.0, 2000.0])
    eta = pt.truck.drivetrain_efficiency
    np.testing.assert_allclose(model.fuel_rate_lph(w, T), ref.predict(w, eta * T * w), rtol=1e-12)
    model, desc = fuel_model_from_maps({"fuel": {"steady": {"coefficients": dict(TABLE_2_4)}}}, pt)
    assert isinstance(model, PedalMapFuel) and "eq 2.5" in desc
    v, phi = 20.0, 50.0  # Table 2-4 by hand
    c = TABLE_2_4
    by_hand = (c["p00"] + c["p10"] * v + c["p01"] * phi + c["p20"] * v**2 + c["p11"] * v * phi + c["p02"] * phi**2
               + c["p30"] * v**3 + c["p21"] * v**2 * phi + c["p12"] * v * phi**2)
    assert model.fuel_rate_lph_speed_pedal(np.array([v]), np.array([phi]))[0] == pytest.approx(by_hand, rel=1e-12)
    model, desc = fuel_model_from_maps(None, pt)
    assert isinstance(model, FuelMap) and "VECTO" in desc


@pytest.mark.parametrize("maps, field", [({"power_fuel": {"coefficients": {"q00": 1.0}}}, "maps.power_fuel"),
                                         ({"traction": {}}, "maps"), ("truck", "maps"),
                                         ({"fuel": {"coefficients": {"p00": "x"}}}, "maps.fuel")])
def test_bad_maps_are_rejected_at_validation(maps, field):
    spec = {"driver": {"weights": {"q1s": 300.0}}, "scenarios": [{"cycle": "cshvr", "duration_s": 30}],
            "maps": maps}
    with pytest.raises(SimulationSpecError, match=field):
        validate_simulation_spec(spec)


def test_run_simulation_reports_the_fuel_model_it_used():
    from pipelines.fleet.fuel_map import TABLE_2_4

    spec = {"driver": {"weights": {"q1s": 300.0}}, "scenarios": [{"cycle": "cshvr", "duration_s": 60}],
            "maps": {"truck_id": 1, "version": 1, "fuel": {"steady": {"coefficients": dict(TABLE_2_4)}}}}
    out = run_simulation(spec)
    assert "eq 2.5" in out["fuel_model"]
    assert out["whatif"]["runs"]["none"][0]["fuel_l"] > 0
