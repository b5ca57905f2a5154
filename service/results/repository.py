"""All SQL of per-trip pipeline results: stored results, the pipeline job's status, trips to (re)process."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from service.ingest.service import pipeline_dedupe_key
from service.models import Job, Trip, TripResult, TripStatus


def get_result(session: Session, trip_id: int) -> TripResult | None:
    return session.scalar(select(TripResult).where(TripResult.trip_id == trip_id))


def replace_result(session: Session, row: TripResult) -> None:
    """Replace the trip's stored results with ``row`` (results are replaced wholesale: reruns are idempotent)."""
    session.execute(delete(TripResult).where(TripResult.trip_id == row.trip_id))
    session.add(row)


def pipeline_job_status(session: Session, trip_id: int) -> str | None:
    """Status of the trip's pipeline job (queued/running while one is pending), or None."""
    return session.scalar(select(Job.status).where(Job.dedupe_key == pipeline_dedupe_key(trip_id)))


def trip_by_id_or_code(session: Session, ref: int | str) -> Trip | None:
    """A trip by id, or the first trip with code ``ref`` (``YYYY.MM.DD-t``)."""
    if isinstance(ref, int):
        return session.get(Trip, ref)
    return session.scalars(select(Trip).where(Trip.code == ref).order_by(Trip.id)).first()


def trips_by_code(session: Session, code: str, truck_id: int | None = None) -> Sequence[Trip]:
    """Every trip with code ``code`` (one per truck and day-ordinal), optionally of one truck, by id."""
    q = select(Trip).where(Trip.code == code)
    if truck_id is not None:
        q = q.where(Trip.truck_id == truck_id)
    return session.scalars(q.order_by(Trip.id)).all()


def closed_trip_ids(
    session: Session,
    *,
    fleet_id: int | None = None,
    truck_id: int | None = None,
    driver_id: int | None = None,
    from_s: float | None = None,
    to_s: float | None = None,
    skip_version: str | None = None,
) -> list[int]:
    """Closed trips (started in ``[from_s, to_s)``), without those whose results are of ``skip_version``."""
    q: Any = select(Trip.id).where(Trip.status == TripStatus.CLOSED)
    if fleet_id is not None:
        q = q.where(Trip.fleet_id == fleet_id)
    if truck_id is not None:
        q = q.where(Trip.truck_id == truck_id)
    if driver_id is not None:
        q = q.where(Trip.driver_id == driver_id)
    if from_s is not None:
        q = q.where(Trip.start_s >= from_s)
    if to_s is not None:
        q = q.where(Trip.start_s < to_s)
    if skip_version is not None:
        done = select(TripResult.trip_id).where(
            TripResult.trip_id == Trip.id, TripResult.pipeline_version == skip_version
        )
        q = q.where(~done.exists())
    return list(session.scalars(q.order_by(Trip.id)).all())


def fleet_result_extents(session: Session, fleet_id: int) -> list[tuple[int, list[float] | None]]:
    """``(trip id, [lat_min, lon_min, lat_max, lon_max] or None)`` of the fleet's processed trips (None:
    results from before trips carried their extent, or a trip without GPS)."""
    rows = session.execute(select(TripResult.trip_id, TripResult.summary).where(TripResult.fleet_id == fleet_id))
    out: list[tuple[int, list[float] | None]] = []
    for t, summary in rows:
        box = (summary or {}).get("bbox_deg")
        out.append((int(t), [float(x) for x in box] if isinstance(box, list) and len(box) == 4 else None))
    return out


def fleet_junctions(session: Session, fleet_id: int) -> list[tuple[int, list[dict[str, Any]]]]:
    """``(trip id, junction events)`` of the fleet's processed trips."""
    rows = session.execute(select(TripResult.trip_id, TripResult.junctions).where(TripResult.fleet_id == fleet_id))
    return [(int(t), list(j or [])) for t, j in rows]
