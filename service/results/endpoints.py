"""``GET /v1/trips/{trip_id}/results``: the per-trip pipeline results (issue 4)."""

from __future__ import annotations

from fastapi import APIRouter

from service.deps import Reader, SessionDep
from service.params import Id
from service.results import service as svc
from service.results.schemas import TripResultsPublic

router = APIRouter(prefix="/v1/trips", tags=["trips"])


@router.get(
    "/{trip_id}/results",
    response_model=TripResultsPublic,
    summary="Pipeline results of a trip: summary, states, segments, junctions",
)
def trip_results(trip_id: Id, session: SessionDep, user: Reader) -> TripResultsPublic:
    """Summary (distance, duration, engine-on time, fuel, L/100 km, mass and method, gaps), Group A/B
    shares and durations, segment count, junction events and per-step status (``ok`` or
    ``skipped: reason``); ``status`` is ``pending`` while the pipeline job has not finished."""
    return svc.trip_results(session, user, trip_id)
