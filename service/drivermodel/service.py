"""Driver-model domain logic (issues 8, 19): simulator sessions, fit jobs and their results.

Sessions are validated and summarised on import (RMS pedal force, RMS speed error, RMS distance
error, mean THW over 60–240 s, eq 3.45); fits run as worker jobs calling
:func:`pipelines.drivermodel.fitting.fit_driver` / ``fit_driver_sessions`` (unassisted sessions),
:func:`pipelines.drivermodel.adaptation.fit_adaptation` (assisted sessions: framework, weights, ρ1) or
:func:`pipelines.drivermodel.onroad.fit_on_road_stretches` (the driver's trips). Every fit carries its
verdict (good / weak / failed) and the reasons; a failed fit never feeds a simulation unless the request
says ``allow_unreliable``.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from pipelines.drivermodel.errors import DriverModelError
from pipelines.drivermodel.sessions import parse_session_csv, session_metrics
from pipelines.drivermodel.tasks import DriverWeights
from pipelines.jsonsafe import json_clean
from service import jobs
from service.admin import repository as admin_repo
from service.admin.service import spec_from_dict
from service.db import session_scope
from service.drivermodel import repository as repo
from service.drivermodel.schemas import FitPublic, SessionPublic
from service.errors import NotFound, Unprocessable
from service.models import Driver, DriverFit, SimulatorSession
from service.trips.repository import get_trip, load_raw_trip

FIT_JOB = "driver_fit"
WEIGHT_NAMES = tuple(f.name for f in dataclasses.fields(DriverWeights))


def _driver(session: Session, driver_id: int, fleet_id: int | None) -> Driver:
    d = repo.get_driver(session, driver_id)
    if d is None or (fleet_id is not None and d.fleet_id != fleet_id):
        raise NotFound(f"driver {driver_id} not found")
    return d


def import_session(
    session: Session, driver_id: int, fleet_id: int | None, csv_text: str, name: str | None = None
) -> SessionPublic:
    """Validate and store a simulator session CSV for ``driver_id``; 422 naming the problem."""
    d = _driver(session, driver_id, fleet_id)
    try:
        s = parse_session_csv(csv_text, name or "session")
        metrics = session_metrics(s).as_dict()
    except DriverModelError as exc:
        raise Unprocessable(f"session: {exc}") from None
    row = SimulatorSession(
        fleet_id=d.fleet_id,
        driver_id=d.id,
        name=s.name,
        task=str(s.task),
        assisted=bool(abs(s.feedback_force_n).max() > 0),
        n_samples=len(s.t_s),
        duration_s=float(s.t_s[-1] - s.t_s[0]),
        metrics=metrics,
        csv=csv_text,
    )
    session.add(row)
    session.flush()
    session.commit()
    return session_public(row)


def session_public(r: SimulatorSession) -> SessionPublic:
    return SessionPublic(
        id=r.id,
        driver_id=r.driver_id,
        name=r.name,
        task=r.task,  # type: ignore[arg-type]  # a TaskKind value, validated by pydantic
        assisted=r.assisted,
        n_samples=r.n_samples,
        duration_s=r.duration_s,
        metrics=r.metrics,
        created_at=r.created_at.isoformat() if r.created_at else None,
    )


def list_sessions(session: Session, fleet_id: int | None, driver_id: int | None = None) -> list[SessionPublic]:
    return [session_public(r) for r in repo.list_sessions(session, fleet_id, driver_id)]


def submit_fit(
    session: Session,
    driver_id: int,
    fleet_id: int | None,
    *,
    session_ids: list[int] | None,
    trip_ids: list[int] | None,
    weights: list[str] | None,
) -> FitPublic:
    """Check a fit request now (so a bad one is a 4xx, not a failed job) and queue it."""
    d = _driver(session, driver_id, fleet_id)
    if bool(session_ids) == bool(trip_ids):
        raise Unprocessable("give exactly one of session_ids (simulator sessions) or trip_ids (on-road fit)")
    for w in weights or []:
        if w not in WEIGHT_NAMES or w == "r1":
            raise Unprocessable(
                f"weights: {w!r} is not a fittable weight; expected some of "
                f"{[n for n in WEIGHT_NAMES if n != 'r1']} (r1 = 1 is fixed, §3.5)"
            )
    if session_ids:
        rows = repo.sessions_by_ids(session, session_ids)
        found = {r.id for r in rows if r.driver_id == d.id}
        missing = sorted(set(session_ids) - found)
        if missing:
            raise NotFound(f"session(s) {missing} not found for driver {driver_id}")
        if len({r.task for r in rows}) > 1:
            raise Unprocessable("session_ids: sessions of one fit must share a task (drive-cycle or car-following)")
        if len({r.assisted for r in rows}) > 1:
            raise Unprocessable(
                "session_ids: assisted sessions (feedback recorded) and unassisted sessions are separate fits: "
                "fit the unassisted ones first, then the assisted ones (their adaptation, thesis §4.5)"
            )
        task = rows[0].task
        assisted = rows[0].assisted
    else:
        assert trip_ids is not None
        trips = repo.trips_by_ids(session, trip_ids)
        found = {t.id for t in trips if t.driver_id == d.id}
        missing = sorted(set(trip_ids) - found)
        if missing:
            raise NotFound(f"trip(s) {missing} not found for driver {driver_id}")
        task = "drive-cycle"
        assisted = False
    fit = DriverFit(
        fleet_id=d.fleet_id,
        driver_id=d.id,
        source=("assisted" if assisted else "sessions") if session_ids else "trips",
        task=task,
        request={"session_ids": session_ids, "trip_ids": trip_ids, "weights": weights},
        status="queued",
    )
    session.add(fit)
    session.flush()
    job = jobs.enqueue(session, FIT_JOB, {"fit_id": fit.id}, fleet_id=d.fleet_id)
    fit.job_id = job.id
    session.commit()
    return fit_public(fit, job.status)


def fit_public(f: DriverFit, job_status: str | None = None, *, with_curve: bool = True) -> FitPublic:
    result = f.result if with_curve or not f.result else {k: v for k, v in f.result.items() if k != "curve"}
    return FitPublic(
        id=f.id,
        driver_id=f.driver_id,
        job_id=f.job_id,
        source=f.source,  # type: ignore[arg-type]  # "sessions" | "trips", validated by pydantic
        task=f.task,  # type: ignore[arg-type]
        request=f.request,
        status=f.status if f.status in ("done", "failed") else (job_status or f.status),  # type: ignore[arg-type]
        verdict=(f.result or {}).get("verdict"),
        reasons=((f.result or {}).get("quality") or {}).get("reasons"),
        result=result,
        error=f.error,
        created_at=f.created_at.isoformat() if f.created_at else None,
        finished_at=f.finished_at.isoformat() if f.finished_at else None,
    )


def _fit(session: Session, driver_id: int, fit_id: int, fleet_id: int | None) -> DriverFit:
    f = repo.get_fit(session, fit_id)
    if f is None or f.driver_id != driver_id or (fleet_id is not None and f.fleet_id != fleet_id):
        raise NotFound(f"fit {fit_id} of driver {driver_id} not found")
    return f


def get_fit(session: Session, driver_id: int, fit_id: int, fleet_id: int | None) -> FitPublic:
    f = _fit(session, driver_id, fit_id, fleet_id)
    return fit_public(f, repo.job_status(session, f.job_id))


def latest_weights(session: Session, driver_id: int) -> dict[str, Any] | None:
    """The driver's most recent successful unassisted fit (``fit_id``, weights, Γ, verdict, interval, …), or None.

    Assisted fits (the driver's adaptation to feedback) are not a driver's weights: :func:`latest_adaptation`.
    """
    f = repo.latest_done_fit(session, driver_id)
    return None if f is None else {"fit_id": f.id, "source": f.source, **(f.result or {})}


def latest_adaptation(session: Session, driver_id: int, task: str) -> dict[str, Any] | None:
    """The driver's most recent successful assisted fit of ``task`` (framework, weights, ρ1; thesis §4.5), or None."""
    f = repo.latest_done_fit(session, driver_id, ("assisted",), task)
    return None if f is None else {"fit_id": f.id, **(f.result or {})}


def _on_road_stretches(engine: Engine, trip_ids: list[int]) -> tuple[list[Any], Any]:
    """The driver's accelerator stretches of the trips' 20 Hz frames (``pipelines.drivermodel.onroad``) and the truck.

    The truck (C_dA, C_rr, gears, inertias) is the first trip's; stretches of every trip are pooled.
    """
    from pipelines.drivermodel.onroad import driver_stretches
    from pipelines.flows import run_trip

    out: list[Any] = []
    spec0 = None
    for tid in trip_ids:
        with session_scope(engine) as s:
            trip = get_trip(s, tid)
            assert trip is not None
            truck = admin_repo.get_truck(s, trip.truck_id)
            spec = spec_from_dict(truck.spec if truck else None)
            raw = load_raw_trip(s, trip)
            code = trip.code
        spec0 = spec0 or spec
        fr = run_trip(raw, spec, weighbridge_mass_kg=trip.weighbridge_mass_kg).frame
        out.extend(driver_stretches(fr, spec, f"trip {tid} ({code})"))
    return out, spec0


def _unassisted_fit(engine: Engine, driver_id: int, task: str) -> Any:
    """The driver's latest good-or-weak unassisted session fit of ``task`` as a FitResult (its THW for §4.5.2)."""
    with session_scope(engine) as s:
        f = repo.latest_done_fit(s, driver_id, ("sessions",), task)
        res = None if f is None else dict(f.result or {})
    if res is None or res.get("verdict") == "failed":
        return None
    return _fit_result(res)


def run_fit(engine: Engine, fit_id: int, progress: Any = None) -> dict[str, Any]:
    """The ``driver_fit`` job: fit and store the result on the fit row."""
    from pipelines.drivermodel.fitting import fit_driver, fit_driver_sessions

    with session_scope(engine) as s:
        f = repo.get_fit(s, fit_id)
        if f is None:
            raise NotFound(f"fit {fit_id} not found")
        f.status = "running"
        req = dict(f.request)
        source, driver_id, task = f.source, f.driver_id, f.task
        csvs = [(r.csv, r.name) for r in repo.sessions_by_ids(s, req.get("session_ids") or [])]
    weights = req.get("weights") or None
    try:
        if req.get("session_ids") and source == "assisted":
            from pipelines.drivermodel.adaptation import fit_adaptation

            sessions = [parse_session_csv(text, name) for text, name in csvs]
            af = fit_adaptation(sessions, _unassisted_fit(engine, driver_id, str(task)))
            result = {**af.best.fit.as_dict(), "framework": str(af.best.framework), "rho1": af.best.rho1}
            result["adaptation"] = af.as_dict()
        elif req.get("session_ids"):
            sessions = [parse_session_csv(text, name) for text, name in csvs]
            res = (
                fit_driver(sessions[0], weights=weights)
                if len(sessions) == 1
                else fit_driver_sessions(sessions, weights=weights)
            )
            result = res.as_dict()
        else:
            from pipelines.drivermodel.onroad import fit_on_road_stretches

            stretches, truck = _on_road_stretches(engine, list(req["trip_ids"]))
            result = fit_on_road_stretches(stretches, truck).as_dict()
    except Exception as exc:
        with session_scope(engine) as s:
            f = repo.get_fit(s, fit_id)
            if f is not None:
                f.status, f.error, f.finished_at = "failed", str(exc), dt.datetime.now(dt.UTC)
        raise
    result = json_clean(result)
    with session_scope(engine) as s:
        f = repo.get_fit(s, fit_id)
        assert f is not None
        f.status, f.result, f.error, f.finished_at = "done", result, None, dt.datetime.now(dt.UTC)
    return {
        "fit_id": fit_id,
        "gamma": result.get("gamma"),
        "converged": result.get("converged"),
        "verdict": result.get("verdict"),
    }


def list_fits(session: Session, driver_id: int, fleet_id: int | None) -> list[FitPublic]:
    """The driver's fits, newest first (results without the Γ curve)."""
    _driver(session, driver_id, fleet_id)
    return [
        fit_public(f, repo.job_status(session, f.job_id), with_curve=False)
        for f in repo.driver_fits(session, driver_id)
    ]


def fit_chart(session: Session, driver_id: int, fit_id: int, fleet_id: int | None) -> bytes:
    """Measured vs modelled speed (or gap), pedal position and force of a session fit (Figs 3-37–3-39)."""
    from pipelines.drivermodel.fitting import fit_chart_png
    from pipelines.drivermodel.sessions import parse_session_csv

    f = _fit(session, driver_id, fit_id, fleet_id)
    if f.status != "done" or not f.result:
        raise Unprocessable(f"fit {fit_id} is {f.status}; charts exist once it is done")
    ids = (f.request or {}).get("session_ids") or []
    if not ids:
        raise Unprocessable(f"fit {fit_id} is an on-road fit; the chart compares simulator sessions")
    row = repo.get_session(session, ids[0])
    assert row is not None
    s = parse_session_csv(row.csv, row.name)
    return fit_chart_png(s, _fit_result(f.result))


def _fit_result(d: dict[str, Any]) -> Any:
    """A :class:`FitResult` rebuilt from its stored ``as_dict`` form (for charts)."""
    import numpy as np

    from pipelines.drivermodel.fitting import FitMethod, FitResult, FitStatus, GammaValue
    from pipelines.drivermodel.tasks import Headway, TaskKind

    hw = d.get("headway")
    return FitResult(
        DriverWeights(**d["weights"]),
        tuple(d.get("fitted", ())),
        GammaValue(d["gamma"], d.get("gamma_pedal") or 0.0, d.get("gamma_task") or 0.0),
        TaskKind(d["task"]),
        Headway(hw["t_thw_s"], hw["l_thw_m"]) if hw else None,
        FitStatus(bool(d.get("converged")), str(d.get("message", "")), int(d.get("n_evaluations", 0))),
        (np.asarray(d.get("curve", {}).get("log10_weight", [])), np.asarray(d.get("curve", {}).get("gamma", []))),
        FitMethod(d.get("method", "output-error")),
        float(d.get("hold_s") or 0.0),
        d.get("prediction_error"),
    )
