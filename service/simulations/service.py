"""What-if simulations (issue 9): per driver, their fitted weights on cycles or their own trips.

:func:`submit` (``POST /v1/simulations``) checks everything at submission — drivers exist in the
caller's fleet and have fitted weights, and each driver's :class:`~service.simulations.schemas.SimulationSpec`
validates (frameworks, ρ1, weights, horizon, pedal, limits, the truck's maps) — then queues one
``simulation`` job per driver, so any number of workers share a fleet what-if. The simulation's status,
progress and results are derived from its jobs. :func:`run_spec` runs one spec: the ``simulation`` job
and ``haulwise whatif`` both call it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from pydantic import ValidationError
from sqlalchemy.orm import Session

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.simulation import run_simulation
from pipelines.jsonsafe import json_clean
from service import jobs
from service.admin import repository as admin_repo
from service.drivermodel.service import latest_adaptation, latest_weights
from service.errors import NotFound, Unprocessable
from service.models import Job, JobStatus, Simulation
from service.simulations import repository as repo
from service.simulations.schemas import (
    CaseRow,
    SimulationJob,
    SimulationPublic,
    SimulationRequest,
    SimulationSpec,
    SummaryRow,
)

SIMULATION_JOB = "simulation"
WEIGHT_KEYS = ("q1s", "q1phi", "q1phidot", "q1d", "r1")
#: keys of the request that go into every driver's spec as they are
SPEC_KEYS = ("frameworks", "rho1", "feedback", "horizon_s", "dt_s", "model", "task", "optimise", "pedal", "brake")


def trip_speed_profiles(session: Session, driver_id: int, max_trips: int, duration_s: float) -> list[dict[str, Any]]:
    """The driver's own routes: recorded wheel speed of their latest trips at 1 Hz [m/s], ``duration_s`` long."""
    from pipelines.signals import to_si
    from service.trips.repository import read_samples

    out = []
    for t in repo.latest_closed_trips(session, driver_id, max_trips):
        s = read_samples(session, t.id, ["wheel_speed"]).get("wheel_speed")
        if s is None or len(s) < 10:
            continue
        v = to_si("wheel_speed", s.values)
        moving = np.flatnonzero(v > 0.5)
        if moving.size < 10:
            continue
        t0 = s.t_s[moving[0]]
        grid = np.arange(0.0, min(duration_s, s.t_s[-1] - t0), 1.0)
        if grid.size < 30:
            continue
        out.append(
            {
                "name": f"trip {t.id} ({t.code})",
                "t_s": grid.tolist(),
                "speed_mps": np.interp(t0 + grid, s.t_s, v).tolist(),
            }
        )
    return out


def truck_maps(session: Session, driver_id: int) -> dict[str, Any] | None:
    """The fuel maps (coefficients only) of the latest fitted map of the driver's truck, for the prediction.

    The truck is the one of the driver's latest closed trip, else of their latest assignment.
    """
    from service.maps.service import latest_map

    truck_id = repo.driver_truck_id(session, driver_id)
    m = latest_map(session, truck_id) if truck_id is not None else None
    if m is None or not (m.power_fuel or m.fuel):
        return None
    steady = (m.fuel or {}).get("steady") or {}
    fuel = (
        {
            "steady": {"coefficients": steady.get("coefficients"), "bins": steady.get("bins")},
            "coefficients": m.fuel.get("coefficients"),
        }
        if m.fuel
        else None
    )
    return {  # with the power map's trip bootstrap and the (v, φ) map's bins: the map's uncertainty (issue 19)
        "truck_id": truck_id,
        "version": m.version,
        "power_fuel": {"coefficients": m.power_fuel["coefficients"], "bootstrap": m.power_fuel.get("bootstrap")}
        if m.power_fuel
        else None,
        "fuel": fuel,
    }


def validate_spec(spec: dict[str, Any]) -> SimulationSpec:
    """``spec`` as a :class:`SimulationSpec`; 422 naming the first bad field (``scenarios[0].cycle: …``)."""
    try:
        return SimulationSpec.model_validate(spec)
    except ValidationError as exc:
        raise Unprocessable.from_validation(exc.errors()) from None


def _scenarios(session: Session, driver_id: int, req: SimulationRequest) -> list[dict[str, Any]]:
    if req.scenario.startswith("cycle:"):
        return [{"cycle": req.scenario[6:], "duration_s": float(req.duration_s)}]
    if req.scenario == "trips":
        scenarios = trip_speed_profiles(session, driver_id, req.max_trips, float(req.duration_s))
        if not scenarios:
            raise Unprocessable(f"scenario: driver {driver_id} has no closed trips with speed data to use as routes")
        return scenarios
    raise Unprocessable(f"scenario: expected 'cycle:NAME' or 'trips', got {req.scenario!r:.200}")


def check_fit_usable(driver_id: int, fit: dict[str, Any], allow_unreliable: bool) -> None:
    """A failed fit never feeds a simulation: 422 naming the fit and its reasons, unless ``allow_unreliable``."""
    if fit.get("verdict") == "failed" and not allow_unreliable:
        reasons = "; ".join((fit.get("quality") or {}).get("reasons") or ["no reason recorded"])
        raise Unprocessable(
            f"drivers: driver {driver_id}'s fit {fit.get('fit_id')} is failed ({reasons}); refit the driver "
            "(more or other trips/sessions) or pass allow_unreliable: true to simulate it anyway"
        )


def driver_model_spec(fit: dict[str, Any]) -> dict[str, Any]:
    """The spec's ``driver`` from a stored fit: weights and what else the fit says (interval, vehicle, hold, THW)."""
    out: dict[str, Any] = {
        "weights": {k: v for k, v in (fit.get("weights") or {}).items() if k in WEIGHT_KEYS},
        "fit_id": fit.get("fit_id"),
        "verdict": fit.get("verdict") or "unassessed",
    }
    iv = fit.get("interval")
    if iv and iv.get("low", 0) > 0:
        out["interval"] = {k: iv[k] for k in ("name", "estimate", "low", "high", "level") if k in iv}
    vehicle = (fit.get("on_road") or {}).get("model")
    if vehicle:
        out["vehicle"] = vehicle
    if fit.get("hold_s"):
        out["hold_s"] = float(fit["hold_s"])
    if fit.get("headway"):
        out["headway"] = fit["headway"]
    return out


def adaptation_spec(session: Session, driver_id: int, task: str, allow_unreliable: bool) -> dict[str, Any] | None:
    """The driver's own assisted fit for the ``adapted`` case (None: the thesis Chapter 4 prior is used)."""
    a = latest_adaptation(session, driver_id, task)
    if a is None or (a.get("verdict") == "failed" and not allow_unreliable):
        return None
    out = {k: a.get(k) for k in ("fit_id", "verdict", "framework", "rho1")}
    out["weights"] = {k: v for k, v in (a.get("weights") or {}).items() if k in WEIGHT_KEYS}
    iv = a.get("interval")
    if iv and iv.get("low", 0) > 0:
        out["interval"] = {k: iv[k] for k in ("name", "estimate", "low", "high", "level") if k in iv}
    return out


def submit(session: Session, fleet_id: int, req: SimulationRequest) -> SimulationPublic:
    """Validate a what-if request for every driver now (4xx on any problem) and queue one job per driver."""
    driver_ids = req.drivers
    if driver_ids is None:
        driver_ids = [d for d in repo.fleet_driver_ids(session, fleet_id) if latest_weights(session, d) is not None]
        if not driver_ids:
            raise Unprocessable(
                "drivers: no driver of this fleet has fitted weights yet; fit drivers first "
                "(POST /v1/drivers/{id}/fits)"
            )
    if not driver_ids:
        raise Unprocessable("drivers: expected a non-empty list of driver ids")
    shared = req.model_dump(mode="json", include=set(SPEC_KEYS), exclude_none=True)
    specs: dict[int, SimulationSpec] = {}
    fits: dict[int, dict[str, Any]] = {}
    for did in driver_ids:
        d = repo.get_driver(session, did)
        if d is None or d.fleet_id != fleet_id:
            raise NotFound(f"driver {did} not found")
        fit = latest_weights(session, did)
        if fit is None:
            raise Unprocessable(
                f"drivers: driver {did} has no fitted weights; fit the driver first "
                f"(POST /v1/drivers/{did}/fits with session_ids or trip_ids)"
            )
        check_fit_usable(did, fit, req.allow_unreliable)
        fits[did] = fit
    gap = (req.scenario == "trips" if req.gap_to_best is None else req.gap_to_best) and len(driver_ids) > 1
    for did in driver_ids:
        spec: dict[str, Any] = {
            "driver": driver_model_spec(fits[did]),
            "scenarios": _scenarios(session, did, req),
            **shared,
        }
        maps = truck_maps(session, did) if req.maps == "truck" else None
        if maps is not None:
            spec["maps"] = maps
        if req.cases:  # issue 19: fixed and adapted side by side, intervals propagated, the gap to the best
            spec["cases"] = list(req.cases)
            spec["adaptation"] = adaptation_spec(session, did, str(req.task), req.allow_unreliable)
            if gap:
                spec["gap_models"] = [
                    {
                        "name": str(o),
                        **{
                            k: v
                            for k, v in driver_model_spec(fits[o]).items()
                            if k in ("weights", "interval", "hold_s")
                        },
                    }
                    for o in driver_ids
                ]
        specs[did] = validate_spec(spec)
    sim = Simulation(fleet_id=fleet_id, request=req.model_dump(mode="json", exclude_none=True), job_ids=[])
    session.add(sim)
    session.flush()
    ids = []
    for did, s in specs.items():
        payload = {"simulation_id": sim.id, "driver_id": did, "spec": s.model_dump(mode="json", exclude_none=True)}
        ids.append(jobs.enqueue(session, SIMULATION_JOB, payload, fleet_id=fleet_id, max_attempts=3).id)
    sim.job_ids = ids
    session.commit()
    return public(session, sim, with_results=False)


def run_spec(spec: SimulationSpec) -> dict[str, Any]:
    """Run one driver's what-if: ``{"spec", "fuel_model", "whatif", "strategy"?}``, JSON-safe."""
    out = run_simulation(spec.to_whatif())
    clean: dict[str, Any] = json_clean({"spec": spec.model_dump(mode="json", exclude_none=True), **out})
    return clean


def run_job(payload: dict[str, Any], progress: Any = None) -> dict[str, Any]:
    """The ``simulation`` job: one driver's what-if (the spec was validated at submission)."""
    out = run_spec(SimulationSpec.model_validate(payload["spec"]))
    out.pop("spec", None)
    drv = payload["spec"].get("driver") or {}
    return {"driver_id": payload["driver_id"], "fit": {k: drv.get(k) for k in ("fit_id", "verdict")}, **out}


def _status(statuses: Sequence[str]) -> JobStatus:
    if not statuses:
        return JobStatus.DONE
    if all(s == JobStatus.CANCELLED for s in statuses):
        return JobStatus.CANCELLED
    if any(s in (JobStatus.RUNNING, JobStatus.QUEUED) for s in statuses):
        return JobStatus.RUNNING if any(s != JobStatus.QUEUED for s in statuses) else JobStatus.QUEUED
    if any(s == JobStatus.FAILED for s in statuses):
        return JobStatus.FAILED
    return JobStatus.DONE if all(s == JobStatus.DONE for s in statuses) else JobStatus.CANCELLED


def _job(r: Job) -> SimulationJob:
    return SimulationJob(
        job_id=r.id,
        driver_id=r.payload.get("driver_id"),
        status=JobStatus(r.status),
        attempts=r.attempts,
        error=(r.error or "")[:500] or None,
    )


def public(session: Session, sim: Simulation, with_results: bool = True) -> SimulationPublic:
    rows = repo.jobs_by_ids(session, sim.job_ids or [])
    out = SimulationPublic(
        id=sim.id,
        status=_status([r.status for r in rows]),
        request=sim.request,
        progress=float(np.mean([r.progress for r in rows])) if rows else 1.0,
        jobs=[_job(r) for r in rows],
        created_at=sim.created_at.isoformat() if sim.created_at else None,
    )
    if with_results:
        out.results = [r.result for r in rows if r.result is not None]
        out.summary = fleet_summary(out.results)
        out.cases = case_summary(out.results)
        if out.status == JobStatus.DONE:
            out.gap_to_best = gap_summary(out.results)
    return out


def case_summary(results: list[dict[str, Any]]) -> list[CaseRow]:
    """Per driver, case (fixed / adapted) and framework: the saving with its propagated interval and reading."""
    keys = ("fuel_saving_pct", "fuel_saving_l_per_100km", "added_time_s", "peak_pedal_change_pct")
    return [
        CaseRow(
            driver_id=r["driver_id"],
            case=case,
            source=cr.get("source"),
            framework=fw,
            **{k: diffs[k] for k in keys if k in diffs},
        )
        for r in results
        for case, cr in ((r.get("cases") or {}).get("cases") or {}).items()
        for fw, diffs in (cr.get("differences") or {}).items()
    ]


def gap_summary(results: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Each driver's fuel gap to the fleet's best driver model and the share each case closes (issue 19 item 5)."""
    from pipelines.drivermodel.fleetgap import gaps_from_tables

    tables = {str(r["driver_id"]): r["gap_fuel_l_per_100km"] for r in results if r.get("gap_fuel_l_per_100km")}
    if len(tables) < 2 or len(tables) != len(results):
        return None
    savings = {str(r["driver_id"]): r.get("savings_l_per_100km") or {} for r in results}
    try:
        g = gaps_from_tables(
            {k: {c: np.asarray(v, float) for c, v in t.items()} for k, t in tables.items()},
            {k: {c: np.asarray(v, float) for c, v in t.items()} for k, t in savings.items()},
        )
    except DriverModelError as exc:
        return {"error": str(exc)}
    return g.as_dict()


def fleet_summary(results: list[dict[str, Any]]) -> list[SummaryRow]:
    """Per driver and framework: predicted fuel saving, added time, peak-pedal change (with CIs)."""
    keys = (
        "fuel_saving_pct",
        "added_time_s",
        "peak_pedal_change_pct",
        "speed_error_increase_mps",
        "rms_feedback_force_n",
    )
    return [
        SummaryRow(driver_id=r["driver_id"], framework=fw, **{k: diffs[k] for k in keys if k in diffs})
        for r in results
        for fw, diffs in (r.get("whatif", {}).get("differences") or {}).items()
    ]


def get(session: Session, sim_id: int, fleet_id: int | None) -> Simulation:
    sim = repo.get_simulation(session, sim_id)
    if sim is None or (fleet_id is not None and sim.fleet_id != fleet_id):
        raise NotFound(f"simulation {sim_id} not found")
    return sim


def show(session: Session, sim_id: int, fleet_id: int | None) -> SimulationPublic:
    """Status, progress, per-driver results and the fleet summary of a simulation."""
    return public(session, get(session, sim_id, fleet_id))


def list_simulations(session: Session, fleet_id: int | None, status: str | None) -> list[SimulationPublic]:
    out = [public(session, s, with_results=False) for s in repo.list_simulations(session, fleet_id)]
    return [s for s in out if status is None or s.status == status]


def cancel(session: Session, sim_id: int, fleet_id: int | None) -> SimulationPublic:
    """Cancel a simulation's queued jobs now and ask the workers running the others to stop."""
    sim = get(session, sim_id, fleet_id)
    for job in repo.jobs_by_ids(session, sim.job_ids or []):
        jobs.request_cancel(session, job)
    session.commit()
    return public(session, sim, with_results=False)


def driver_spec(session: Session, driver_ref: str, spec: dict[str, Any], *, own_trips: bool) -> SimulationSpec:
    """``haulwise whatif --driver D`` for a driver in the database: ``spec`` with the driver's latest fit (refused
    when failed unless ``spec["allow_unreliable"]``; its interval, vehicle, hold and THW), the truck's fitted
    maps, their assisted fit for the ``adapted`` case and, with ``own_trips``, their recorded trips as the routes
    (5 trips, 600 s each)."""
    driver = admin_repo.driver_by_ref(session, driver_ref, None, "--driver")
    if driver is None:
        raise NotFound(f"driver {driver_ref!r} not found")
    fit = latest_weights(session, driver.id)
    if fit is None:
        raise Unprocessable(
            f"whatif: driver {driver.id} ({driver.name}) has no fitted weights; fit first: "
            "POST /v1/drivers/{id}/fits or haulwise drivermodel fit"
        )
    check_fit_usable(driver.id, fit, bool(spec.pop("allow_unreliable", False)))
    out = {**spec, "driver": driver_model_spec(fit)}
    maps = truck_maps(session, driver.id)  # the truck's fitted map, as the service's what-if uses (issue 19)
    if maps is not None:
        out["maps"] = maps
    if out.get("cases"):
        out["adaptation"] = adaptation_spec(session, driver.id, str(out.get("task", "drive-cycle")), False)
    if own_trips:
        out["scenarios"] = trip_speed_profiles(session, driver.id, 5, 600.0)
        if not out["scenarios"]:
            raise Unprocessable(f"scenario: driver {driver.id} has no closed trips with speed data to use as routes")
    return validate_spec(out)
