"""Report API for fleet managers, analysts and admins: reports (JSON/CSV), ranking, charts (PNG/SVG).

Every read is scoped to the token's fleet; another fleet's driver, truck or fleet answers 404.
"""

from __future__ import annotations

import hashlib
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response

from service.deps import Reader, SessionDep
from service.params import Id, parse_time
from service.reports import service as svc
from service.reports.charts import ChartName
from service.reports.schemas import MePublic, RankingPublic, ReportPublic
from service.schemas import file_response
from service.tables import XLSX_MEDIA_TYPE

router = APIRouter(tags=["reports"])

From = Annotated[
    str | None,
    Query(
        alias="from",
        description="period start, epoch s or ISO 8601 (inclusive; without an offset: the fleet's local time)",
    ),
]
To = Annotated[
    str | None,
    Query(description="period end, epoch s or ISO 8601 (exclusive; without an offset: the fleet's local time)"),
]
Format = Annotated[
    Literal["json", "csv", "xlsx"],
    Query(
        description="json (default), csv or xlsx: a wide table, one row per driver (fleet report: one row per "
        "driver and a fleet total row); not-measured figures read 'not measured', never 0"
    ),
]
IncludeAssumed = Annotated[
    bool,
    Query(
        description="include trips whose gross mass is only assumed (nominal) in mass statistics, t·km and "
        "per-t·km figures (marked 'assumed'); by default they are left out"
    ),
]
CompareTo = Annotated[
    Id | None, Query(description="another driver of the fleet: adds the Welch t-test of trip masses (Table 2-8)")
]

REPORT_DOC = """Distance, driving and engine-on time, fuel (L, L/100 km, L/100 t·km), CO2; Group A shares of
engine-on time and Group B shares of non-stationary time (Figs 2-31/2-32); idle time; PDFs of speed,
acceleration and pedal (Figs 2-33…2-35); speed × pedal (Fig 2-36); cruise control vs speed and acceleration
(Figs 2-37/2-38); gross mass statistics (Table 2-8); harsh events per 100 km; the mass-and-route-adjusted
fuel figure; coaching findings (driver reports). An empty period gives a valid report with
`has_data: false`."""
CSV_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {
            "text/csv": {"schema": {"type": "string"}},
            XLSX_MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}},
        },
        "description": "JSON, or a wide CSV / XLSX table",
    }
}


def _download(body: bytes, media_type: str, name: str, fmt: str) -> Response:
    return Response(
        body, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{name}.{fmt}"'}
    )


def _json(request: Request, body: bytes) -> Response:
    """The stored JSON document as it is (serialised once per cached period), with an ETag; a request whose
    ``If-None-Match`` names it gets ``304 Not Modified`` without the body."""
    etag = '"' + hashlib.blake2b(body, digest_size=16).hexdigest() + '"'
    headers = {"ETag": etag, "Cache-Control": "private, no-cache"}
    inm = request.headers.get("if-none-match")
    if inm is not None and (inm.strip() == "*" or etag in {t.strip().removeprefix("W/") for t in inm.split(",")}):
        return Response(status_code=304, headers=headers)
    return Response(body, media_type="application/json", headers=headers)


def _report(
    request: Request,
    session: SessionDep,
    user: Reader,
    kind: svc.SubjectKind,
    subject_id: int,
    from_: str | None,
    to: str | None,
    fmt: str,
    compare_to: int | None = None,
    include_assumed_mass: bool = False,
) -> Any:
    zone = svc.caller_zone(session, user, kind, subject_id)
    from_s, to_s = parse_time(from_, "from", zone), parse_time(to, "to", zone)
    if fmt in ("csv", "xlsx"):
        body, media = svc.report_export(session, user, kind, subject_id, from_s, to_s, fmt, include_assumed_mass)
        return _download(body, media, f"{kind}-{subject_id}-report", fmt)
    # serialised once per cached period (validated against ReportPublic there)
    return _json(
        request, svc.report_json(session, user, kind, subject_id, from_s, to_s, compare_to, include_assumed_mass)
    )


@router.get(
    "/v1/drivers/{driver_id}/report",
    response_model=ReportPublic,
    responses=CSV_RESPONSE,
    summary="Driver report over a period",
    description=REPORT_DOC,
)
def driver_report(
    request: Request,
    driver_id: Id,
    session: SessionDep,
    user: Reader,
    from_: From = None,
    to: To = None,
    format: Format = "json",
    compare_to: CompareTo = None,
    include_assumed_mass: IncludeAssumed = False,
) -> Any:
    return _report(request, session, user, "driver", driver_id, from_, to, format, compare_to, include_assumed_mass)


@router.get(
    "/v1/trucks/{truck_id}/report",
    response_model=ReportPublic,
    responses=CSV_RESPONSE,
    summary="Truck report over a period",
    description=REPORT_DOC,
)
def truck_report(
    request: Request,
    truck_id: Id,
    session: SessionDep,
    user: Reader,
    from_: From = None,
    to: To = None,
    format: Format = "json",
    include_assumed_mass: IncludeAssumed = False,
) -> Any:
    return _report(request, session, user, "truck", truck_id, from_, to, format, None, include_assumed_mass)


@router.get(
    "/v1/fleets/{fleet_id}/report",
    response_model=ReportPublic,
    responses=CSV_RESPONSE,
    summary="Fleet report over a period (with the weekly fuel trend)",
    description=REPORT_DOC,
)
def fleet_report(
    request: Request,
    fleet_id: Id,
    session: SessionDep,
    user: Reader,
    from_: From = None,
    to: To = None,
    format: Format = "json",
    include_assumed_mass: IncludeAssumed = False,
) -> Any:
    return _report(request, session, user, "fleet", fleet_id, from_, to, format, None, include_assumed_mass)


@router.get(
    "/v1/fleets/{fleet_id}/ranking",
    response_model=RankingPublic,
    responses=CSV_RESPONSE,
    summary="The fleet's drivers ranked on mass-and-route-adjusted fuel",
)
def fleet_ranking(
    request: Request,
    fleet_id: Id,
    session: SessionDep,
    user: Reader,
    from_: From = None,
    to: To = None,
    format: Format = "json",
    include_assumed_mass: IncludeAssumed = False,
    sort: Annotated[
        Literal["adjusted_fuel", "score", "adjusted_score"],
        Query(
            description="adjusted_fuel (default: lowest adjusted L/100 km first), score or adjusted_score "
            "(the difficulty-adjusted score; highest first)"
        ),
    ] = "adjusted_fuel",
) -> Response:
    """Ranked lowest adjusted L/100 km first (the L/100 km each driver would have on the fleet's average
    work, from the fleet's fuel per tonne-km in each speed band); raw L/100 km, L/100 t·km, mean mass and
    speed-band shares alongside, and how comparable the drivers' work was. ``format=csv|xlsx``: one row
    per driver."""
    zone = svc.caller_zone(session, user, "fleet", fleet_id)
    from_s, to_s = parse_time(from_, "from", zone), parse_time(to, "to", zone)
    if format in ("csv", "xlsx"):
        from service.tables import export

        doc = svc.ranking(session, user, fleet_id, from_s, to_s, include_assumed_mass, sort)
        body, media = export(svc.ranking_rows(doc), format, "ranking")
        return _download(body, media, f"fleet-{fleet_id}-ranking", format)
    return _json(request, svc.ranking_json(session, user, fleet_id, from_s, to_s, include_assumed_mass, sort))


@router.get(
    "/v1/drivers/{driver_id}/charts/{name}.{fmt}",
    summary="A figure of the driver report (PNG or SVG)",
    response_class=Response,
    responses=file_response("image/png", "image/svg+xml", description="the chart"),
)
def driver_chart(
    driver_id: Id,
    name: ChartName,
    fmt: Literal["png", "svg"],
    session: SessionDep,
    user: Reader,
    from_: From = None,
    to: To = None,
) -> Response:
    """`name`: state_a (Fig 2-31), state_b (2-32), speed_pdf (2-33), accel_pdf (2-34), pedal_pdf (2-35),
    speed_pedal (2-36), cruise_speed (2-37), cruise_accel (2-38), mass_pdf (2-30), fuel_trend."""
    zone = svc.caller_zone(session, user, "driver", driver_id)
    body = svc.chart(session, user, driver_id, name, fmt, parse_time(from_, "from", zone), parse_time(to, "to", zone))
    return Response(body, media_type="image/png" if fmt == "png" else "image/svg+xml")


@router.get("/v1/me", response_model=MePublic, summary="The token's role and fleet, with its drivers and trucks")
def whoami(session: SessionDep, user: Reader) -> MePublic:
    return MePublic.model_validate(svc.me(session, user))
