"""All SQL of what-if simulations: the simulation rows, their jobs, and the drivers' routes and trucks."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from service.models import Driver, DriverAssignment, Job, Simulation, Trip, TripStatus


def fleet_driver_ids(session: Session, fleet_id: int) -> list[int]:
    return list(session.scalars(select(Driver.id).where(Driver.fleet_id == fleet_id).order_by(Driver.id)))


def get_driver(session: Session, driver_id: int) -> Driver | None:
    return session.get(Driver, driver_id)


def latest_closed_trips(session: Session, driver_id: int, limit: int) -> Sequence[Trip]:
    """The driver's latest closed trips, newest first."""
    return session.scalars(
        select(Trip)
        .where(Trip.driver_id == driver_id, Trip.status == TripStatus.CLOSED)
        .order_by(Trip.start_s.desc())
        .limit(limit)
    ).all()


def driver_truck_id(session: Session, driver_id: int) -> int | None:
    """The truck of the driver's latest closed trip, else of their latest assignment."""
    return session.scalar(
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


def get_simulation(session: Session, sim_id: int) -> Simulation | None:
    return session.get(Simulation, sim_id)


def list_simulations(session: Session, fleet_id: int | None, limit: int = 200) -> Sequence[Simulation]:
    """The newest simulations (of the fleet when given)."""
    q = select(Simulation)
    if fleet_id is not None:
        q = q.where(Simulation.fleet_id == fleet_id)
    return session.scalars(q.order_by(Simulation.id.desc()).limit(limit)).all()


def jobs_by_ids(session: Session, ids: Sequence[int]) -> Sequence[Job]:
    return session.scalars(select(Job).where(Job.id.in_(list(ids)))).all() if ids else []
