"""Simulator sessions and driver-model fits (issue 8): the HTTP face of :mod:`service.drivermodel.service`."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Query, Request
from fastapi.responses import Response

from service.deps import Analyst, Reader, SessionDep
from service.drivermodel import service as svc
from service.drivermodel.schemas import FitPublic, FitRequest, SessionPublic
from service.errors import BadRequest, PayloadTooLarge, UnsupportedMediaType
from service.params import Id, Name
from service.schemas import file_response

router = APIRouter(tags=["driver model"])

#: largest simulator-session CSV accepted [bytes]
MAX_SESSION_BYTES = 64 * 1024 * 1024
SESSION_CSV_DOC = (
    "CSV with header `time_s,pedal_position_rad,pedal_force_n,feedback_force_n,speed_mps"
    "[,position_m][,target_speed_mps][,lead_position_m]` (pipelines/drivermodel/sessions.py): "
    "time in s (strictly increasing), pedal angle in rad (0–0.36), forces in N, speed in m/s, "
    "positions in m; `lead_position_m` makes it a car-following session, else "
    "`target_speed_mps` is required. Wrong units are detected by range."
)


async def _csv_body(request: Request) -> str:
    """The request body as UTF-8 CSV text (415 for another content type, 413 beyond 64 MiB)."""
    ctype = (request.headers.get("content-type") or "").split(";")[0].strip()
    if ctype not in ("text/csv", "text/plain"):
        raise UnsupportedMediaType(f"Content-Type {ctype!r}: send the session as text/csv")
    body = await request.body()
    if len(body) > MAX_SESSION_BYTES:
        raise PayloadTooLarge("session CSV exceeds 64 MiB")
    try:
        return body.decode("utf-8")
    except UnicodeDecodeError:
        raise BadRequest("body: the session CSV is not UTF-8 text") from None


@router.post(
    "/v1/sessions",
    status_code=201,
    response_model=SessionPublic,
    summary="Import a driving-simulator session (CSV body)",
    description=SESSION_CSV_DOC,
    openapi_extra={"requestBody": {"required": True, "content": {"text/csv": {"schema": {"type": "string"}}}}},
)
async def import_session(
    request: Request,
    session: SessionDep,
    user: Analyst,
    driver: Annotated[Id, Query(description="driver id")],
    name: Annotated[Name | None, Query()] = None,
) -> SessionPublic:
    return svc.import_session(session, driver, user.fleet_id, await _csv_body(request), name)


@router.get("/v1/sessions", response_model=list[SessionPublic], summary="List simulator sessions")
def list_sessions(
    session: SessionDep, user: Reader, driver: Annotated[Id | None, Query(description="driver id")] = None
) -> list[SessionPublic]:
    return svc.list_sessions(session, user.fleet_id, driver)


@router.post(
    "/v1/drivers/{driver_id}/fits",
    status_code=202,
    response_model=FitPublic,
    summary="Fit a driver's MPC weights (a job)",
)
def submit_fit(driver_id: Id, session: SessionDep, user: Analyst, body: Annotated[FitRequest, Body()]) -> FitPublic:
    return svc.submit_fit(
        session, driver_id, user.fleet_id, session_ids=body.session_ids, trip_ids=body.trip_ids, weights=body.weights
    )


@router.get(
    "/v1/drivers/{driver_id}/fits/{fit_id}",
    response_model=FitPublic,
    summary="A fit: status, weights and fitting-function value",
)
def get_fit(driver_id: Id, fit_id: Id, session: SessionDep, user: Reader) -> FitPublic:
    return svc.get_fit(session, driver_id, fit_id, user.fleet_id)


@router.get("/v1/drivers/{driver_id}/fits", response_model=list[FitPublic], summary="A driver's fits, newest first")
def list_fits(driver_id: Id, session: SessionDep, user: Reader) -> list[FitPublic]:
    return svc.list_fits(session, driver_id, user.fleet_id)


@router.get(
    "/v1/drivers/{driver_id}/fits/{fit_id}/charts/fit.png",
    response_class=Response,
    summary="Measured vs modelled speed/gap, pedal position and force (Figs 3-37–3-39, 3-46–3-49)",
    responses=file_response("image/png", description="the chart"),
)
def fit_chart(driver_id: Id, fit_id: Id, session: SessionDep, user: Reader) -> Response:
    return Response(svc.fit_chart(session, driver_id, fit_id, user.fleet_id), media_type="image/png")
