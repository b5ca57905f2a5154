"""Issue-19 items 4–5: propagated what-if intervals (routes, weights, fuel map), the gap to the fleet's best driver."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.drivermodel.adaptation import adapted_case
from pipelines.drivermodel.cases import DriverModel, run_whatif_cases
from pipelines.drivermodel.fleetgap import FleetDriver, fleet_gap
from pipelines.drivermodel.fuelmodels import PowerMapFuel
from pipelines.drivermodel.nmpc import Powertrain
from pipelines.drivermodel.quality import Identifiability, WeightInterval
from pipelines.drivermodel.tasks import DriverWeights
from pipelines.drivermodel.uncertainty import (
    NOT_DETECTABLE,
    FuelEnsemble,
    combine_saving,
    fuel_ensemble,
    fuel_litres,
    weight_draws,
)
from pipelines.drivermodel.whatif import cycle_scenario

C0 = (2.0, 0.01, 0.0, 20.0, 0.1, 0.5)


def _interval(q: float, lo: float, hi: float) -> WeightInterval:
    return WeightInterval("q1s", q, lo, hi, False, False, 0.95, 50.0, Identifiability.POINT)


def test_combine_saving_reduces_to_the_route_interval_without_other_sources() -> None:
    rng = np.random.default_rng(0)
    v = rng.normal(1.0, 0.5, (1, 1, 30))
    s = combine_saving(v, rng)
    assert s.mean == pytest.approx(v.mean()) and s.weights is None and s.fuel_map is None
    assert (s.low, s.high) == pytest.approx(s.routes, abs=0.05)
    assert s.detectable and s.reading == "saving"


def test_weight_and_map_spread_widen_the_interval_and_zero_is_not_detectable() -> None:
    rng = np.random.default_rng(1)
    routes = rng.normal(0.3, 0.1, 20)
    base = np.broadcast_to(routes, (5, 11, 20)).copy()
    tight = combine_saving(base, np.random.default_rng(2))
    base += np.linspace(-1, 1, 5)[:, None, None] + np.r_[0.0, np.linspace(-0.5, 0.5, 10)][None, :, None]
    wide = combine_saving(base, np.random.default_rng(2))
    assert tight.detectable and not wide.detectable and wide.reading == NOT_DETECTABLE
    assert wide.low < tight.low and wide.high > tight.high
    assert wide.weights is not None and wide.weights[1] - wide.weights[0] > 1.0
    assert wide.fuel_map is not None and wide.fuel_map[1] - wide.fuel_map[0] > 0.5


def test_weight_draws_follow_the_split_normal() -> None:
    d = weight_draws(DriverWeights(q1s=100.0), _interval(100.0, 50.0, 400.0))
    q = [w.q1s for w in d]
    assert q[2] == pytest.approx(100.0) and q == sorted(q)
    # the 10 % / 90 % points: ±1.2816 σ with σ = side / 1.96 in log10
    assert np.log10(q[0]) == pytest.approx(2 - 1.2816 * np.log10(2) / 1.96, abs=1e-3)
    assert np.log10(q[4]) == pytest.approx(2 + 1.2816 * np.log10(4) / 1.96, abs=1e-3)
    assert weight_draws(DriverWeights(q1s=5.0), None) == (DriverWeights(q1s=5.0),)


def test_fuel_ensemble_sources() -> None:
    rng = np.random.default_rng(0)
    pt = Powertrain()
    coeffs = {f"q{i}{j}": c for (i, j), c in zip(((0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (0, 2)), C0, strict=True)}
    draws = [[c * (1 + 0.05 * k) for c in C0] for k in range(-3, 4)]
    ens = fuel_ensemble({"power_fuel": {"coefficients": coeffs, "bootstrap": {"draws": draws}}}, pt, rng)
    assert len(ens.draws) == 7 and "trip bootstrap" in ens.uncertainty
    none = fuel_ensemble({"power_fuel": {"coefficients": coeffs}}, pt, rng)
    assert none.draws == () and none.uncertainty.startswith("missing")
    vecto = fuel_ensemble(None, pt, rng)
    assert vecto.draws == () and "VECTO" in vecto.uncertainty


def test_fuel_litres_matches_the_scalar_integral() -> None:
    from pipelines.drivermodel.nmpc import fuel_used_l

    t = np.arange(0, 100, 0.1)
    v = 10 + 5 * np.sin(t / 10)
    f = 5000 + 3000 * np.cos(t / 7)
    pm = PowerMapFuel(C0, 0.92)
    got = fuel_litres(t, v, f, np.zeros_like(t), [pm, pm], Powertrain())
    assert got == pytest.approx([fuel_used_l(t, v, f, Powertrain(), pm)] * 2, rel=1e-12)


def _driver(q: float) -> DriverModel:
    w = DriverWeights(q1s=q)
    return DriverModel(
        w, _interval(q, q / 1.5, q * 1.5), adapted=adapted_case(w, "drive-cycle", None, np.random.default_rng(0), 5)
    )


def test_whatif_cases_report_fixed_and_adapted_side_by_side() -> None:
    rng = np.random.default_rng(3)
    ens = FuelEnsemble(
        PowerMapFuel(C0, 0.92),
        tuple(PowerMapFuel(tuple(np.asarray(C0) * (1 + 0.05 * rng.standard_normal(6))), 0.92) for _ in range(10)),
        "power map",
        "trip bootstrap",
    )
    out = run_whatif_cases(
        _driver(300.0), [cycle_scenario("cshvr"), cycle_scenario("ukbus6")], ["decentralised"], ensemble=ens
    )
    assert set(out.cases) == {"fixed", "adapted"}
    assert out.cases["adapted"].source == "thesis Chapter 4 prior"
    assert out.n_simulations == 5 * 2 * 3  # 5 weight draws x 2 routes x (baseline, fixed, adapted)
    d = out.cases["fixed"].differences["decentralised"]["fuel_saving_pct"]
    assert d.weights is not None and d.fuel_map is not None and d.low <= d.mean <= d.high
    assert out.as_dict()["fuel"]["n_map_draws"] == 10


def test_fleet_gap_finds_the_best_driver_and_their_zero_gap() -> None:
    """Two drivers on two routes each: the best model's own gap is exactly zero; the other's is model − best."""
    ds = [
        FleetDriver("a", _driver(50.0), (cycle_scenario("cshvr"), cycle_scenario("ukbus6"))),
        FleetDriver("b", _driver(2000.0), (cycle_scenario("wvusub"), cycle_scenario("nyctruck"))),
    ]
    g = fleet_gap(ds, brake=False)
    assert g.best == min(g.mean_l_per_100km, key=g.mean_l_per_100km.get)  # type: ignore[arg-type]
    best = next(x for x in g.gaps if x.driver == g.best)
    assert best.gap_l_per_100km.mean == 0.0 and best.own_l_per_100km == best.best_l_per_100km
    other = next(x for x in g.gaps if x.driver != g.best)
    assert other.gap_l_per_100km.mean == pytest.approx(other.own_l_per_100km - other.best_l_per_100km)
    assert g.n_simulations == 2 * 2 * 5 * 2  # route owners x models x weight draws x routes
