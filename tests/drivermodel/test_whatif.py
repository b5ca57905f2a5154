"""What-if simulations, pedal-strategy optimisation and the typed entry point (issue 9 items 4–5).

The request validation (every field named when bad) moved with the schema to
``tests/service/test_simulation_schemas.py``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from pipelines.drivermodel.aap import Framework
from pipelines.drivermodel.simulation import run_simulation
from pipelines.drivermodel.tasks import DriverWeights
from pipelines.drivermodel.whatif import (
    StrategyLimits,
    StrategyPoint,
    WhatIfSpec,
    cycle_scenario,
    mean_ci,
    optimise_pedal_strategy,
    pareto_front,
    run_whatif,
)

GOOD = WhatIfSpec(
    DriverWeights(q1s=300.0),
    (cycle_scenario("cshvr", duration_s=120.0),),
    (Framework.DECENTRALISED, Framework.ONE_SIDED),
    rho1=0.75,
)


def test_run_simulation_gives_json_ready_results() -> None:
    out = run_simulation(GOOD)
    json.dumps(out)
    d = out["whatif"]["differences"]
    assert set(d) == {"decentralised", "one-sided"}
    runs = out["whatif"]["runs"]["none"]
    assert runs[0]["fuel_l"] > 0 and runs[0]["rms_feedback_force_n"] == 0.0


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
        assert not any(
            q.fuel_saving_pct > p.fuel_saving_pct and q.rms_feedback_force_n <= p.rms_feedback_force_n for q in cands
        )
    for q in cands:
        assert any(
            p.fuel_saving_pct >= q.fuel_saving_pct and p.rms_feedback_force_n <= q.rms_feedback_force_n for p in front
        )


def test_strategy_optimisation_respects_limits() -> None:
    sc = [cycle_scenario("cshvr", duration_s=120.0)]
    lim = StrategyLimits(max_rms_feedback_force_n=3.0, max_added_time_s=5.0, max_speed_error_increase_mps=0.3)
    res = optimise_pedal_strategy(
        DriverWeights(q1s=300.0), sc, limits=lim, q2s_grid=(0.0, 80.0), q2phi_grid=(50.0, 1e5)
    )
    assert len(res.points) == 4 and res.pareto
    for p in res.points:
        assert p.feasible == (
            p.rms_feedback_force_n <= 3.0 and p.added_time_s <= 5.0 and p.speed_error_increase_mps <= 0.3
        )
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
    from pipelines.drivermodel.fuelmodels import PedalMapFuel, PowerMapFuel, fuel_model_from_maps
    from pipelines.drivermodel.nmpc import FuelMap, Powertrain
    from pipelines.fleet.fuel_map import POWER_TERMS, TABLE_2_4, PowerFuelMap

    pt = Powertrain()
    coefs = {f"q{i}{j}": c for (i, j), c in zip(POWER_TERMS, (1.0, 0.01, 1e-5, 20.0, 0.02, -1.0), strict=True)}
    model, desc = fuel_model_from_maps(
        {
            "truck_id": 4,
            "version": 2,
            "power_fuel": {"coefficients": coefs},
            "fuel": {"steady": {"coefficients": dict(TABLE_2_4)}},
        },
        pt,
    )
    assert isinstance(model, PowerMapFuel) and "truck 4 map v2" in desc
    ref = PowerFuelMap(tuple(coefs[f"q{i}{j}"] for i, j in POWER_TERMS), 0.9, 10, (0.0, 1.0))
    w, T = np.array([100.0, 150.0, 200.0]), np.array([300.0, 1200.0, 2000.0])
    eta = pt.truck.drivetrain_efficiency
    np.testing.assert_allclose(model.fuel_rate_lph(w, T), ref.predict(w, eta * T * w), rtol=1e-12)
    model, desc = fuel_model_from_maps({"fuel": {"steady": {"coefficients": dict(TABLE_2_4)}}}, pt)
    assert isinstance(model, PedalMapFuel) and "eq 2.5" in desc
    v, phi = 20.0, 50.0  # Table 2-4 by hand
    c = TABLE_2_4
    by_hand = (
        c["p00"]
        + c["p10"] * v
        + c["p01"] * phi
        + c["p20"] * v**2
        + c["p11"] * v * phi
        + c["p02"] * phi**2
        + c["p30"] * v**3
        + c["p21"] * v**2 * phi
        + c["p12"] * v * phi**2
    )
    assert model.fuel_rate_lph_speed_pedal(np.array([v]), np.array([phi]))[0] == pytest.approx(by_hand, rel=1e-12)
    model, desc = fuel_model_from_maps(None, pt)
    assert isinstance(model, FuelMap) and "VECTO" in desc


def test_run_simulation_reports_the_fuel_model_it_used():
    from pipelines.fleet.fuel_map import TABLE_2_4

    spec = WhatIfSpec(
        DriverWeights(q1s=300.0),
        (cycle_scenario("cshvr", duration_s=60.0),),
        maps={"truck_id": 1, "version": 1, "fuel": {"steady": {"coefficients": dict(TABLE_2_4)}}},
    )
    out = run_simulation(spec)
    assert "eq 2.5" in out["fuel_model"]
    assert out["whatif"]["runs"]["none"][0]["fuel_l"] > 0


# --- pedal settings (eco target, haptic motor) and the braking driver ---------------------------------------


def _stop_and_go(dt_s: float = 0.1) -> np.ndarray:
    """A recorded-trip-like profile [m/s]: 0 → 20 m/s at 0.8 m/s², cruise, brake at 1.2 m/s² to a stop, again."""
    t = np.arange(0.0, 200.0 + 1e-9, dt_s)
    v = np.minimum(0.8 * t, 20.0)
    v = np.where(t > 60, np.maximum(20.0 - 1.2 * (t - 60), 0.0), v)
    return np.where(t > 90, np.minimum(0.8 * (t - 90), 20.0), v)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.0, 40.0), min_size=3, max_size=60), st.floats(1.0, 40.0), st.floats(0.05, 3.0))
def test_eco_profile_is_the_largest_capped_rate_limited_profile_below_the_drivers(vs, vmax, a):  # type: ignore[no-untyped-def]
    from pipelines.drivermodel.whatif import eco_speed_profile

    v = np.asarray(vs)
    t = np.arange(v.size, dtype=float)
    w = eco_speed_profile(t, v, vmax, a)
    assert np.all(w <= np.minimum(v, vmax) + 1e-9)
    assert np.all(np.diff(w) <= a + 1e-9)
    # the largest such profile: each sample is bound by one earlier sample of min(v, vmax) plus a ramp at a
    u = np.minimum(v, vmax)
    brute = np.array([min(u[j] + a * (t[i] - t[j]) for j in range(i + 1)) for i in range(v.size)])
    np.testing.assert_allclose(w, brute, atol=1e-9)


def test_eco_profile_leaves_an_eco_drivers_profile_alone():
    from pipelines.drivermodel.whatif import eco_speed_profile

    t = np.arange(0.0, 100.0, 0.5)
    v = np.minimum(0.2 * t, 15.0)  # accelerates at 0.2 m/s², cruises at 15 m/s
    np.testing.assert_array_equal(eco_speed_profile(t, v, 22.2, 0.3), v)


def test_thesis_pedal_setting_is_the_default_and_bit_identical():
    """``feedback_speed_mps`` = the driver's own target and haptic/brake off reproduce the thesis's loop exactly."""
    from pipelines.drivermodel.aap import simulate_assisted
    from pipelines.drivermodel.tasks import drive_cycle_scenario

    v = _stop_and_go()
    scen = drive_cycle_scenario(v, 0.1)
    w = DriverWeights(q1s=1000.0)
    for fw in ("decentralised", "one-sided", "cooperative"):
        a = simulate_assisted(scen, w, fw, 0.75)
        b = simulate_assisted(scen, w, fw, 0.75, feedback_speed_mps=v.copy())
        np.testing.assert_array_equal(a.speed_mps, b.speed_mps)
        np.testing.assert_array_equal(a.feedback_force_n, b.feedback_force_n)


def test_haptic_motor_cannot_press_a_released_pedal():
    from pipelines.drivermodel.aap import FeedbackWeights, simulate_assisted
    from pipelines.drivermodel.tasks import SimulationOptions, drive_cycle_scenario

    scen = drive_cycle_scenario(_stop_and_go(), 0.1)
    w = DriverWeights(q1s=1000.0)
    opts = SimulationOptions(brake=True)
    thesis = simulate_assisted(scen, w, "decentralised", options=opts)
    off = thesis.driver_force_n == 0.0
    assert np.any(thesis.feedback_force_n[off] > 1.0)  # the thesis's loop: the motor alone presses the pedal
    hap = simulate_assisted(scen, w, "decentralised", feedback=FeedbackWeights(haptic=True), options=opts)
    assert np.all(hap.feedback_force_n[hap.driver_force_n == 0.0] <= 0.0)


def test_braking_driver_follows_a_stop_the_brake_less_model_overshoots():
    """Without a brake the model coasts through a 1.2 m/s² stop (§3.3.1: coast-down ≈ 0.1 m/s²); with it, it stops."""
    from pipelines.drivermodel.tasks import SimulationOptions, drive_cycle_scenario, simulate

    v = _stop_and_go()
    scen = drive_cycle_scenario(v, 0.1)
    w = DriverWeights(q1s=1000.0)
    coast = simulate(scen, w)
    braked = simulate(scen, w, options=SimulationOptions(brake=True, max_brake_mps2=3.0))
    t = scen.t_s
    assert coast.speed_mps[np.searchsorted(t, 80.0)] > 10.0  # still rolling where the target has stopped
    assert braked.metrics.rms_speed_error_mps < 0.2 < coast.metrics.rms_speed_error_mps
    dv = np.diff(braked.speed_mps) / 0.1
    assert dv.min() >= -3.0 - 0.2  # coasting plus at most max_brake_mps2
    np.testing.assert_array_equal(simulate(scen, w, options=SimulationOptions(brake=False)).speed_mps, coast.speed_mps)


@pytest.mark.parametrize("q1s", [300.0, 1000.0, 3000.0])
def test_eco_pedal_on_a_cruise_moves_the_steady_speed_towards_eco_by_the_weight_share(q1s: float) -> None:
    """Oracle of the decentralised game (eq 4.4–4.7) at a steady cruise above the eco speed.

    The driver wants v1 (weight q1s), the controller v2 < v1 (q2s = 80): the steady speed lies between, shifted
    from v1 by a share of the gap at most q2s / (q1s + q2s) (the players' force costs take the rest), so a
    driver who tracks their trace tightly is pushed back less. Below the eco speed the eco target is the
    driver's own target, and the prediction is the thesis setting's.
    """
    from pipelines.drivermodel.aap import FeedbackWeights, simulate_assisted
    from pipelines.drivermodel.tasks import SimulationOptions, drive_cycle_scenario
    from pipelines.drivermodel.whatif import ECO_SPEED_MPS, FeedbackTargetKind, PedalSetting, WhatIfScenario

    t = np.arange(0.0, 600.0 + 1e-9, 0.1)
    v1, v2 = 24.0, ECO_SPEED_MPS
    scen = drive_cycle_scenario(np.full(t.size, v1), 0.1)
    r = simulate_assisted(
        scen,
        DriverWeights(q1s=q1s),
        "decentralised",
        feedback=FeedbackWeights(haptic=True),
        options=SimulationOptions(brake=True),
        feedback_speed_mps=np.full(t.size, v2),
    )
    share = (v1 - float(np.mean(r.speed_mps[-100:]))) / (v1 - v2)
    bound = 80.0 / (q1s + 80.0)
    assert 0.5 * bound < share < bound, (share, bound)

    w = DriverWeights(q1s=q1s)
    eco, thesis = PedalSetting(FeedbackTargetKind.ECO, haptic=True), PedalSetting(haptic=True)
    fast = run_whatif(w, [WhatIfScenario("fast", t, np.full(t.size, v1))], ["decentralised"], pedal=eco, brake=True)
    slow = [
        run_whatif(w, [WhatIfScenario("slow", t, np.full(t.size, 20.0))], ["decentralised"], pedal=p, brake=True)
        for p in (eco, thesis)
    ]
    d_fast, d_slow = fast.differences["decentralised"], slow[0].differences["decentralised"]
    assert d_slow["fuel_saving_pct"].mean == slow[1].differences["decentralised"]["fuel_saving_pct"].mean
    assert d_fast["fuel_saving_pct"].mean > d_slow["fuel_saving_pct"].mean + 0.05
    assert d_fast["added_time_s"].mean > 0.0
