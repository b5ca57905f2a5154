"""``GET /v1/trips/{trip_id}/results``: the per-trip pipeline results (issue 4)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from sqlalchemy import select

from service.deps import Reader, SessionDep
from service.ingest.service import pipeline_dedupe_key
from service.models import Job
from service.params import Id
from service.results.service import get_result, result_public
from service.trips.endpoints import get_trip_for

router = APIRouter(prefix="/v1/trips", tags=["trips"])


def job_status(session: SessionDep, trip_id: int) -> str | None:
    return session.scalar(select(Job.status).where(Job.dedupe_key == pipeline_dedupe_key(trip_id)))


@router.get("/{trip_id}/results", summary="Pipeline results of a trip: summary, states, segments, junctions")
def trip_results(trip_id: Id, session: SessionDep, user: Reader) -> dict[str, Any]:
    """Summary (distance, duration, engine-on time, fuel, L/100 km, mass and method, gaps), Group A/B
    shares and durations, segment count, junction events and per-step status (``ok`` or
    ``skipped: reason``); ``status`` is ``pending`` while the pipeline job has not finished."""
    trip = get_trip_for(session, user, trip_id)
    return result_public(trip, get_result(session, trip.id), job_status(session, trip.id))
