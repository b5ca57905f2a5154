"""Report API for fleet managers, analysts and admins: reports (JSON/CSV), ranking, charts (PNG/SVG).

Every read is scoped to the token's fleet; another fleet's driver, truck or fleet answers 404.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query
from fastapi.responses import Response

from service.deps import Reader, SessionDep
from service.params import Id, parse_time
from service.reports import service as svc
from service.reports.charts import ChartName
from service.reports.schemas import MePublic, RankingPublic, ReportPublic
from service.schemas import also_as, file_response

router = APIRouter(tags=["reports"])

From = Annotated[str | None, Query(alias="from", description="period start, epoch s or ISO 8601 (inclusive)")]
To = Annotated[str | None, Query(description="period end, epoch s or ISO 8601 (exclusive)")]
Format = Annotated[Literal["json", "csv"], Query(description="json (default) or csv (section,key,value)")]
CompareTo = Annotated[
    Id | None, Query(description="another driver of the fleet: adds the Welch t-test of trip masses (Table 2-8)")
]

REPORT_DOC = """Distance, driving and engine-on time, fuel (L, L/100 km, L/100 t·km), CO2; Group A shares of
engine-on time and Group B shares of non-stationary time (Figs 2-31/2-32); idle time; PDFs of speed,
acceleration and pedal (Figs 2-33…2-35); speed × pedal (Fig 2-36); cruise control vs speed and acceleration
(Figs 2-37/2-38); gross mass statistics (Table 2-8); harsh events per 100 km; the mass-and-route-adjusted
fuel figure; coaching findings (driver reports). An empty period gives a valid report with
`has_data: false`."""
CSV_RESPONSE = also_as("text/csv", "JSON report or CSV")


def _report(
    session: SessionDep,
    user: Reader,
    kind: svc.SubjectKind,
    subject_id: int,
    from_: str | None,
    to: str | None,
    fmt: str,
    compare_to: int | None = None,
) -> Any:
    from_s, to_s = parse_time(from_, "from"), parse_time(to, "to")
    if fmt == "csv":
        doc = svc.report(session, user, kind, subject_id, from_s, to_s, compare_to)
        return Response(
            svc.report_csv(doc),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="{kind}-{subject_id}-report.csv"'},
        )
    # serialised once per cached period (validated against ReportPublic there)
    return Response(
        svc.report_json(session, user, kind, subject_id, from_s, to_s, compare_to), media_type="application/json"
    )


@router.get(
    "/v1/drivers/{driver_id}/report",
    response_model=ReportPublic,
    responses=CSV_RESPONSE,
    summary="Driver report over a period",
    description=REPORT_DOC,
)
def driver_report(
    driver_id: Id,
    session: SessionDep,
    user: Reader,
    from_: From = None,
    to: To = None,
    format: Format = "json",
    compare_to: CompareTo = None,
) -> Any:
    return _report(session, user, "driver", driver_id, from_, to, format, compare_to)


@router.get(
    "/v1/trucks/{truck_id}/report",
    response_model=ReportPublic,
    responses=CSV_RESPONSE,
    summary="Truck report over a period",
    description=REPORT_DOC,
)
def truck_report(
    truck_id: Id, session: SessionDep, user: Reader, from_: From = None, to: To = None, format: Format = "json"
) -> Any:
    return _report(session, user, "truck", truck_id, from_, to, format)


@router.get(
    "/v1/fleets/{fleet_id}/report",
    response_model=ReportPublic,
    responses=CSV_RESPONSE,
    summary="Fleet report over a period (with the weekly fuel trend)",
    description=REPORT_DOC,
)
def fleet_report(
    fleet_id: Id, session: SessionDep, user: Reader, from_: From = None, to: To = None, format: Format = "json"
) -> Any:
    return _report(session, user, "fleet", fleet_id, from_, to, format)


@router.get(
    "/v1/fleets/{fleet_id}/ranking",
    response_model=RankingPublic,
    summary="The fleet's drivers ranked on mass-and-route-adjusted fuel",
)
def fleet_ranking(fleet_id: Id, session: SessionDep, user: Reader, from_: From = None, to: To = None) -> Response:
    """Ranked lowest adjusted L/100 km first (the L/100 km each driver would have on the fleet's average
    work, from the fleet's fuel per tonne-km in each speed band); raw L/100 km, L/100 t·km, mean mass and
    speed-band shares alongside, and how comparable the drivers' work was."""
    return Response(
        svc.ranking_json(session, user, fleet_id, parse_time(from_, "from"), parse_time(to, "to")),
        media_type="application/json",
    )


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
    body = svc.chart(session, user, driver_id, name, fmt, parse_time(from_, "from"), parse_time(to, "to"))
    return Response(body, media_type="image/png" if fmt == "png" else "image/svg+xml")


@router.get("/v1/me", response_model=MePublic, summary="The token's role and fleet, with its drivers and trucks")
def whoami(session: SessionDep, user: Reader) -> MePublic:
    return MePublic.model_validate(svc.me(session, user))
