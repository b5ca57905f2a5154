"""What-if simulations (issue 9): per driver, their fitted weights on cycles or their own trips.

``POST /v1/simulations`` checks everything at submission — drivers exist in the caller's fleet and
have fitted weights, the spec passes :func:`pipelines.drivermodel.whatif.validate_simulation_spec`
(frameworks, ρ1, weights, horizon, limits) — then queues one ``simulation`` job per driver, so any
number of workers share a fleet what-if. The simulation's status, progress and results are derived
from its jobs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.whatif import run_simulation, validate_simulation_spec
from service import jobs
from service.drivermodel.service import latest_adaptation, latest_weights
from service.errors import NotFound, Unprocessable
from service.models import Driver, Job, JobStatus, Simulation, Trip, TripStatus

SIMULATION_JOB = "simulation"
WEIGHT_KEYS = ("q1s", "q1phi", "q1phidot", "q1d", "r1")


def trip_speed_profiles(session: Session, driver_id: int, max_trips: int, duration_s: float) -> list[dict[str, Any]]:
    """The driver's own routes: recorded wheel speed of their latest trips at 1 Hz [m/s], ``duration_s`` long."""
    from pipelines.signals import to_si
    from service.trips.repository import read_samples

    trips = session.scalars(
        select(Trip)
        .where(Trip.driver_id == driver_id, Trip.status == TripStatus.CLOSED)
        .order_by(Trip.start_s.desc())
        .limit(max_trips)
    ).all()
    out = []
    for t in trips:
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
    from service.models import DriverAssignment

    truck_id = session.scalar(
        select(Trip.truck_id)
        .where(Trip.driver_id == driver_id, Trip.status == TripStatus.CLOSED)
        .order_by(Trip.start_s.desc())
        .limit(1)
    ) or session.scalar(
        select(DriverAssignment.truck_id)
        .where(DriverAssignment.driver_id == driver_id)
        .order_by(DriverAssignment.valid_from_s.desc())
        .limit(1)
    )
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
    return {
        "truck_id": truck_id,
        "version": m.version,
        "power_fuel": {"coefficients": m.power_fuel["coefficients"], "bootstrap": m.power_fuel.get("bootstrap")}
        if m.power_fuel
        else None,
        "fuel": fuel,
    }


def check_fit_usable(driver_id: int, fit: dict[str, Any], allow_unreliable: bool) -> None:
    """A failed fit never feeds a simulation: 422 naming the fit and its reasons, unless ``allow_unreliable``."""
    if fit.get("verdict") == "failed" and not allow_unreliable:
        reasons = "; ".join((fit.get("quality") or {}).get("reasons") or ["no reason recorded"])
        raise Unprocessable(
            f"drivers: driver {driver_id}'s fit {fit.get('fit_id')} is failed ({reasons}); refit the driver "
            "(more or other trips/sessions) or pass allow_unreliable: true to simulate it anyway"
        )


def driver_model_spec(fit: dict[str, Any]) -> dict[str, Any]:
    """The parts of a stored fit the what-if needs besides the weights: interval, vehicle, hold, headway, verdict."""
    out: dict[str, Any] = {"fit_id": fit.get("fit_id"), "verdict": fit.get("verdict") or "unassessed"}
    if fit.get("interval"):
        out["interval"] = fit["interval"]
    vehicle = (fit.get("on_road") or {}).get("model")
    if vehicle:
        out["vehicle"] = vehicle
    if fit.get("hold_s"):
        out["hold_s"] = float(fit["hold_s"])
    if fit.get("headway"):
        out["headway"] = fit["headway"]
    return out


def adaptation_spec(session: Session, driver_id: int, task: str, req: dict[str, Any]) -> dict[str, Any] | None:
    """The driver's own assisted fit for the ``adapted`` case (None: the thesis Chapter 4 prior is used)."""
    a = latest_adaptation(session, driver_id, task)
    if a is None or (a.get("verdict") == "failed" and not req.get("allow_unreliable")):
        return None
    return {
        "fit_id": a["fit_id"],
        "verdict": a.get("verdict"),
        "framework": a.get("framework"),
        "rho1": a.get("rho1"),
        "weights": a.get("weights"),
        "interval": a.get("interval"),
    }


def submit(session: Session, fleet_id: int, req: dict[str, Any]) -> dict[str, Any]:
    """Validate a what-if request for every driver now (4xx on any problem) and queue the jobs."""
    specs = build_specs(session, fleet_id, req)
    return _enqueue(session, fleet_id, req, specs)


def build_specs(session: Session, fleet_id: int, req: dict[str, Any]) -> dict[int, dict[str, Any]]:
    """The validated what-if spec of every requested driver (the API and ``haulwise whatif`` share it).

    Raises :class:`Unprocessable` / :class:`NotFound` naming the driver, fit or field.
    """
    driver_ids = req.get("drivers")
    if driver_ids is None:
        driver_ids = list(session.scalars(select(Driver.id).where(Driver.fleet_id == fleet_id).order_by(Driver.id)))
        driver_ids = [d for d in driver_ids if latest_weights(session, d) is not None]
        if not driver_ids:
            raise Unprocessable(
                "drivers: no driver of this fleet has fitted weights yet; fit drivers first "
                "(POST /v1/drivers/{id}/fits)"
            )
    if not isinstance(driver_ids, list) or not driver_ids or not all(isinstance(d, int) for d in driver_ids):
        raise Unprocessable("drivers: expected a non-empty list of driver ids")
    scenario = req.get("scenario", "cycle:cshvr")
    if req.get("maps", "truck") not in ("truck", "vecto"):
        raise Unprocessable(
            f"maps: expected 'truck' (the truck's latest fitted fuel map when it has one) or "
            f"'vecto' (the VECTO engine map), got {req.get('maps')!r}"
        )
    specs = {}
    fits = {}
    for did in driver_ids:
        d = session.get(Driver, did)
        if d is None or d.fleet_id != fleet_id:
            raise NotFound(f"driver {did} not found")
        fit = latest_weights(session, did)
        if fit is None:
            raise Unprocessable(
                f"drivers: driver {did} has no fitted weights; fit the driver first "
                f"(POST /v1/drivers/{did}/fits with session_ids or trip_ids)"
            )
        check_fit_usable(did, fit, bool(req.get("allow_unreliable")))
        fits[did] = fit
    cases = req.get("cases", ["fixed", "adapted"])
    gap = bool(req.get("gap_to_best", scenario == "trips")) and len(driver_ids) > 1
    for did in driver_ids:
        fit = fits[did]
        weights = {k: v for k, v in (fit.get("weights") or {}).items() if k in WEIGHT_KEYS}
        if isinstance(scenario, str) and scenario.startswith("cycle:"):
            scenarios: list[dict[str, Any]] = [
                {"cycle": scenario[6:], "duration_s": float(req.get("duration_s", 240.0))}
            ]
        elif scenario == "trips":
            scenarios = trip_speed_profiles(
                session, did, int(req.get("max_trips", 5)), float(req.get("duration_s", 600.0))
            )
            if not scenarios:
                raise Unprocessable(f"scenario: driver {did} has no closed trips with speed data to use as routes")
        else:
            raise Unprocessable(f"scenario: expected 'cycle:NAME' or 'trips', got {scenario!r}")
        spec = {
            "driver": {"weights": weights, **driver_model_spec(fit)},
            "scenarios": scenarios,
            **{
                k: req[k]
                for k in (
                    "frameworks",
                    "framework",
                    "rho1",
                    "feedback",
                    "horizon_s",
                    "dt_s",
                    "model",
                    "task",
                    "optimise",
                    "pedal",
                    "brake",
                )
                if k in req
            },
        }
        maps = truck_maps(session, did) if req.get("maps", "truck") == "truck" else None
        if maps is not None:
            spec["maps"] = maps
        if cases:  # issue 19: fixed and adapted side by side, intervals propagated, the gap to the fleet's best
            spec["cases"] = cases
            spec["adaptation"] = adaptation_spec(session, did, str(req.get("task", "drive-cycle")), req)
            if gap:
                spec["gap_models"] = [
                    {
                        "name": str(o),
                        **{k: v for k, v in driver_model_spec(fits[o]).items() if k in ("interval", "hold_s")},
                    }
                    | {"weights": {k: v for k, v in (fits[o].get("weights") or {}).items() if k in WEIGHT_KEYS}}
                    for o in driver_ids
                ]
        try:
            specs[did] = validate_simulation_spec(spec)
        except DriverModelError as exc:
            raise Unprocessable(f"{exc}") from None
    return specs


def _enqueue(session: Session, fleet_id: int, req: dict[str, Any], specs: dict[int, dict[str, Any]]) -> dict[str, Any]:
    sim = Simulation(fleet_id=fleet_id, request=req, job_ids=[])
    session.add(sim)
    session.flush()
    ids = []
    for did, spec in specs.items():
        job = jobs.enqueue(
            session,
            SIMULATION_JOB,
            {"simulation_id": sim.id, "driver_id": did, "spec": spec},
            fleet_id=fleet_id,
            max_attempts=3,
        )
        ids.append(job.id)
    sim.job_ids = ids
    return public(session, sim, with_results=False)


def run_job(payload: dict[str, Any], progress: Any = None) -> dict[str, Any]:
    """The ``simulation`` job: one driver's what-if."""
    from service.results.service import json_clean

    out = run_simulation(payload["spec"])
    out.pop("spec", None)
    out["fit"] = {k: (payload["spec"].get("driver_extra") or {}).get(k) for k in ("fit_id", "verdict")}
    return json_clean({"driver_id": payload["driver_id"], **out})  # type: ignore[no-any-return]


def _status(statuses: list[str]) -> str:
    if not statuses:
        return JobStatus.DONE
    if all(s == JobStatus.CANCELLED for s in statuses):
        return JobStatus.CANCELLED
    if any(s in (JobStatus.RUNNING, JobStatus.QUEUED) for s in statuses):
        return JobStatus.RUNNING if any(s != JobStatus.QUEUED for s in statuses) else JobStatus.QUEUED
    if any(s == JobStatus.FAILED for s in statuses):
        return JobStatus.FAILED
    return JobStatus.DONE if all(s == JobStatus.DONE for s in statuses) else JobStatus.CANCELLED


def public(session: Session, sim: Simulation, with_results: bool = True) -> dict[str, Any]:
    rows = session.scalars(select(Job).where(Job.id.in_(sim.job_ids or []))).all() if sim.job_ids else []
    statuses = [r.status for r in rows]
    out: dict[str, Any] = {
        "id": sim.id,
        "status": _status(statuses),
        "request": sim.request,
        "progress": float(np.mean([r.progress for r in rows])) if rows else 1.0,
        "jobs": [
            {
                "job_id": r.id,
                "driver_id": r.payload.get("driver_id"),
                "status": r.status,
                "attempts": r.attempts,
                "error": (r.error or "")[:500] or None,
            }
            for r in rows
        ],
        "created_at": sim.created_at.isoformat() if sim.created_at else None,
    }
    if with_results:
        out["results"] = [r.result for r in rows if r.result is not None]
        out["summary"] = fleet_summary(out["results"])
        out["cases"] = case_summary(out["results"])
        if out["status"] == JobStatus.DONE:
            out["gap_to_best"] = gap_summary(out["results"])
    return out


def case_summary(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per driver, case (fixed / adapted) and framework: the saving with its propagated interval and reading."""
    rows = []
    for r in results:
        for case, cr in ((r.get("cases") or {}).get("cases") or {}).items():
            for fw, diffs in (cr.get("differences") or {}).items():
                rows.append(
                    {
                        "driver_id": r["driver_id"],
                        "case": case,
                        "source": cr.get("source"),
                        "framework": fw,
                        **{
                            k: diffs[k]
                            for k in (
                                "fuel_saving_pct",
                                "fuel_saving_l_per_100km",
                                "added_time_s",
                                "peak_pedal_change_pct",
                            )
                            if k in diffs
                        },
                    }
                )
    return rows


def gap_summary(results: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Each driver's fuel gap to the fleet's best driver model and the share each setting closes (issue 19 item 5)."""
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


def fleet_summary(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per driver and framework: predicted fuel saving, added time, peak-pedal change (with CIs)."""
    rows = []
    for r in results:
        for fw, diffs in (r.get("whatif", {}).get("differences") or {}).items():
            rows.append(
                {
                    "driver_id": r["driver_id"],
                    "framework": fw,
                    **{
                        k: diffs[k]
                        for k in (
                            "fuel_saving_pct",
                            "added_time_s",
                            "peak_pedal_change_pct",
                            "speed_error_increase_mps",
                            "rms_feedback_force_n",
                        )
                        if k in diffs
                    },
                }
            )
    return rows


def get(session: Session, sim_id: int, fleet_id: int | None) -> Simulation:
    sim = session.get(Simulation, sim_id)
    if sim is None or (fleet_id is not None and sim.fleet_id != fleet_id):
        raise NotFound(f"simulation {sim_id} not found")
    return sim


def list_simulations(session: Session, fleet_id: int | None, status: str | None) -> list[dict[str, Any]]:
    q = select(Simulation)
    if fleet_id is not None:
        q = q.where(Simulation.fleet_id == fleet_id)
    out = [public(session, s, with_results=False) for s in session.scalars(q.order_by(Simulation.id.desc()).limit(200))]
    return [s for s in out if status is None or s["status"] == status]


def cancel(session: Session, sim_id: int, fleet_id: int | None) -> dict[str, Any]:
    sim = get(session, sim_id, fleet_id)
    for job in session.scalars(select(Job).where(Job.id.in_(sim.job_ids or []))):
        jobs.request_cancel(session, job)
    session.flush()
    return public(session, sim, with_results=False)
