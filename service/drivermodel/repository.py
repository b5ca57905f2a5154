"""All SQL of simulator sessions and driver-model fits."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.models import Driver, DriverFit, Job, SimulatorSession, Trip


def get_driver(session: Session, driver_id: int) -> Driver | None:
    return session.get(Driver, driver_id)


def list_sessions(session: Session, fleet_id: int | None, driver_id: int | None = None) -> Sequence[SimulatorSession]:
    q = select(SimulatorSession)
    if fleet_id is not None:
        q = q.where(SimulatorSession.fleet_id == fleet_id)
    if driver_id is not None:
        q = q.where(SimulatorSession.driver_id == driver_id)
    return session.scalars(q.order_by(SimulatorSession.id)).all()


def sessions_by_ids(session: Session, ids: Sequence[int]) -> Sequence[SimulatorSession]:
    return session.scalars(
        select(SimulatorSession).where(SimulatorSession.id.in_(list(ids))).order_by(SimulatorSession.id)
    ).all()


def get_session(session: Session, session_id: int) -> SimulatorSession | None:
    return session.get(SimulatorSession, session_id)


def trips_by_ids(session: Session, ids: Sequence[int]) -> Sequence[Trip]:
    return session.scalars(select(Trip).where(Trip.id.in_(list(ids)))).all()


def get_fit(session: Session, fit_id: int) -> DriverFit | None:
    return session.get(DriverFit, fit_id)


def driver_fits(session: Session, driver_id: int) -> Sequence[DriverFit]:
    """The driver's fits, newest first."""
    return session.scalars(
        select(DriverFit).where(DriverFit.driver_id == driver_id).order_by(DriverFit.id.desc())
    ).all()


def latest_done_fit(
    session: Session, driver_id: int, sources: Sequence[str] = ("sessions", "trips"), task: str | None = None
) -> DriverFit | None:
    """The driver's newest done fit from ``sources`` (unassisted by default; ``("assisted",)`` for adaptation)."""
    q = select(DriverFit).where(
        DriverFit.driver_id == driver_id, DriverFit.status == "done", DriverFit.source.in_(list(sources))
    )
    if task is not None:
        q = q.where(DriverFit.task == task)
    return session.scalars(q.order_by(DriverFit.id.desc())).first()


def job_status(session: Session, job_id: int | None) -> str | None:
    job = session.get(Job, job_id) if job_id else None
    return job.status if job else None
