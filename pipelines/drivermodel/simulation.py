"""A what-if simulation job: a :class:`~pipelines.drivermodel.whatif.WhatIfSpec` in, JSON-ready results out
(the worker's and the CLI's entry point): the Chapter 4 what-if, the fixed/adapted cases and the fleet gap.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipelines.drivermodel.aap import Framework
from pipelines.drivermodel.adaptation import adapted_case, adapted_case_from_fit
from pipelines.drivermodel.cases import DriverModel, run_whatif_cases
from pipelines.drivermodel.fleetgap import FleetDriver, fuel_table
from pipelines.drivermodel.fuelmodels import fuel_model_from_maps
from pipelines.drivermodel.nmpc import Powertrain
from pipelines.drivermodel.uncertainty import fuel_ensemble, weight_draws
from pipelines.drivermodel.vehicle import VehiclePedalModel
from pipelines.drivermodel.whatif import WhatIfSpec, optimise_pedal_strategy, run_whatif


def run_simulation(spec: WhatIfSpec) -> dict[str, Any]:
    """The what-if of ``spec`` (and its pedal-strategy search) as JSON-ready dicts, for the worker and the CLI:
    ``{"fuel_model": description, "whatif": WhatIfReport.as_dict(), "strategy": StrategyResult.as_dict()?}``."""
    pt = Powertrain()
    fuel, fuel_desc = fuel_model_from_maps(spec.maps, pt)
    rep = run_whatif(
        spec.weights,
        spec.scenarios,
        spec.frameworks,
        spec.task,
        spec.rho1,
        spec.feedback,
        powertrain=pt,
        fuel=fuel,
        dt_s=spec.dt_s,
        horizon_s=spec.horizon_s,
        nonlinear=spec.nonlinear,
        pedal=spec.pedal,
        brake=spec.brake,
    )
    out: dict[str, Any] = {"fuel_model": fuel_desc, "whatif": rep.as_dict()}
    if spec.cases:
        out.update(run_cases(spec))
    if spec.optimise is not None:
        o = spec.optimise
        fw = next((f for f in spec.frameworks if f is not Framework.NONE), Framework.DECENTRALISED)
        grids: dict[str, Any] = {
            k: v for k, v in (("q2s_grid", o.q2s_grid), ("q2phi_grid", o.q2phi_grid)) if v is not None
        }
        res = optimise_pedal_strategy(
            spec.weights,
            spec.scenarios,
            fw,
            spec.rho1,
            o.limits,
            task=spec.task,
            base=spec.feedback,
            dt_s=spec.dt_s,
            fuel=fuel,
            pedal=spec.pedal,
            brake=spec.brake,
            **grids,
        )
        out["strategy"] = res.as_dict()
    return out


def run_cases(spec: WhatIfSpec) -> dict[str, Any]:
    """The issue-19 part of :func:`run_simulation`: the fixed/adapted cases with propagated intervals, and the fuel
    of the fleet's driver models on this driver's routes (for the gap to the best driver, ``fleetgap``)."""
    rng = np.random.default_rng(spec.seed)
    vehicle = spec.vehicle.vehicle_pedal_model() if spec.vehicle is not None else VehiclePedalModel()
    n_w = len(weight_draws(spec.weights, spec.interval))
    adapted = (
        adapted_case_from_fit(dict(spec.adaptation), spec.task, rng, n_w)
        if spec.adaptation
        else adapted_case(spec.weights, spec.task, None, rng, n_w)
    )
    driver = DriverModel(spec.weights, spec.interval, vehicle, spec.hold_s, adapted)
    pt = Powertrain()
    ens = fuel_ensemble(spec.maps, pt, rng, spec.n_map_draws)
    wc = run_whatif_cases(
        driver,
        spec.scenarios,
        spec.frameworks,
        spec.task,
        spec.rho1,
        spec.feedback,
        pt,
        ens,
        spec.dt_s,
        spec.horizon_s,
        spec.headway,
        spec.pedal,
        spec.brake,
        spec.cases,
        rng,
    )
    out: dict[str, Any] = {
        "cases": wc.as_dict(),
        "savings_l_per_100km": {
            f"{c}/{fw}": cr.samples[fw]["fuel_saving_l_per_100km"].tolist()
            for c, cr in wc.cases.items()
            for fw in cr.samples
        },
    }
    if spec.gap_models:
        me = FleetDriver("self", driver, tuple(spec.scenarios), ens, pt)
        cands = {m.name: DriverModel(m.weights, m.interval, vehicle, m.hold_s) for m in spec.gap_models}
        table, n = fuel_table(me, cands, spec.task, spec.dt_s, spec.horizon_s, spec.headway, spec.brake)
        out["gap_fuel_l_per_100km"] = {k: v.tolist() for k, v in table.items()}
        out["cases"]["n_simulations"] += n
    return out
