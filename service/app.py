"""The FastAPI application: routers, error mapping, metrics middleware, health endpoints."""

from __future__ import annotations

import logging
import time
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse
from pydantic import ValidationError
from sqlalchemy.exc import DataError, DBAPIError, OperationalError
from starlette.requests import ClientDisconnect

from service.db import make_engine, ping, read_session_factory, session_factory, writer
from service.errors import HaulwiseError, error_document, validation_document
from service.observability import LATENCY, REJECTS, REQUESTS, metrics_payload
from service.schemas import Health, Migrations, Readiness, file_response
from service.settings import Settings, get_settings

log = logging.getLogger("haulwise.api")

API_DESCRIPTION = """Haulwise: fleet telematics analytics for heavy goods vehicles.

* **Loggers** POST packets to `/v1/ingest/packets` with `X-Device-Key: hwd_…`.
* **Fleet managers / analysts / admins** use `Authorization: Bearer hwt_…` tokens; every read is scoped
  to the token's fleet, and another fleet's objects answer 404.
* Errors are JSON `{"error": code, "message": …, "details": [{field/signal, index, reason}]}`.
"""


class MetricsMiddleware:
    """Counts requests and latency per route template (pure ASGI: no per-request task overhead)."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = {"code": 500}

        async def _send(msg: dict[str, Any]) -> None:
            if msg["type"] == "http.response.start":
                status["code"] = msg["status"]
            await send(msg)

        try:
            await self.app(scope, receive, _send)
        finally:
            route = scope.get("route")
            label = getattr(route, "path", "unmatched")
            LATENCY.labels(label).observe(time.perf_counter() - t0)
            REQUESTS.labels(label, scope.get("method", ""), str(status["code"])).inc()


#: Headers of every dashboard response: scripts, styles and images from the service itself only (charts are
#: fetched and shown as blob: URLs), no framing by other sites, no MIME sniffing.
DASHBOARD_HEADERS: dict[str, str] = {
    "Content-Security-Policy": (
        "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' blob: data:; "
        "connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
    ),
    "X-Frame-Options": "DENY",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}


def dashboard_headers(tile_url: str = "") -> dict[str, str]:
    """:data:`DASHBOARD_HEADERS` with the basemap tile server's origin (the ``map_tile_url`` setting) allowed as
    an image source, so the trip map's tiles load and nothing else does."""
    import re
    from urllib.parse import urlsplit

    parts = urlsplit(tile_url) if tile_url else None
    if parts is None or parts.scheme not in ("http", "https") or not parts.netloc:
        return dict(DASHBOARD_HEADERS)
    host = re.sub(r"^\{s\}\.", "*.", parts.netloc)  # {s}.tile.example.org: any subdomain
    if "{" in host or " " in host or ";" in host:
        return dict(DASHBOARD_HEADERS)
    origin = f"{parts.scheme}://{host}"
    csp = DASHBOARD_HEADERS["Content-Security-Policy"].replace("img-src 'self'", f"img-src 'self' {origin}")
    return {**DASHBOARD_HEADERS, "Content-Security-Policy": csp}


class SecurityHeadersMiddleware:
    """``X-Content-Type-Options: nosniff`` on every response; the dashboard's CSP and framing headers on
    ``/dashboard`` responses (pure ASGI, like :class:`MetricsMiddleware`)."""

    def __init__(self, app: Any, tile_url: str = "") -> None:
        self.app = app
        self.dashboard_raw = [(k.lower().encode(), v.encode()) for k, v in dashboard_headers(tile_url).items()]

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope.get("path", "")
        dashboard = path == "/dashboard" or path.startswith("/dashboard/")
        extra_raw = self.dashboard_raw if dashboard else _NOSNIFF_RAW

        async def _send(msg: dict[str, Any]) -> None:
            if msg["type"] == "http.response.start":
                present = {k.lower() for k, _ in msg.get("headers", [])}
                added = [(k, v) for k, v in extra_raw if k not in present]
                msg = {**msg, "headers": [*msg.get("headers", []), *added]}
            await send(msg)

        await self.app(scope, receive, _send)


_NOSNIFF_RAW = [(b"x-content-type-options", b"nosniff")]


def _error_response(exc: HaulwiseError) -> JSONResponse:
    if exc.status >= 400 and exc.status != 500:
        REJECTS.labels(exc.code).inc()
    return JSONResponse(exc.to_dict(), status_code=exc.status, headers=exc.headers)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    app = FastAPI(title="Haulwise", version="0.1.0", description=API_DESCRIPTION)
    engine = make_engine(
        settings.database_url, pool_size=settings.db_pool_size, sqlite_synchronous=settings.sqlite_synchronous
    )
    app.state.settings = settings
    app.state.engine = engine
    app.state.sessions = read_session_factory(engine)  # read requests: deferred (SQLite), autocommit (PostgreSQL)
    app.state.write_sessions = session_factory(writer(engine))  # ingest: takes SQLite's write lock up front
    from service.ingest.service import IngestGateway

    app.state.ingest = IngestGateway(settings, engine, app.state.write_sessions, app.state.sessions)
    app.state.pg = app.state.ingest.pg  # PostgreSQL: the async autocommit pool (token lookups too); else None

    @app.exception_handler(HaulwiseError)
    async def _haulwise_error(_req: Request, exc: HaulwiseError) -> JSONResponse:
        return _error_response(exc)

    @app.exception_handler(ClientDisconnect)
    async def _client_gone(_req: Request, _exc: ClientDisconnect) -> JSONResponse:
        # the client went away mid-request: a client abort (nginx's 499), not a server error
        REJECTS.labels("client_closed_request").inc()
        return JSONResponse({"error": "client_closed_request", "message": "client disconnected"}, status_code=499)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_req: Request, exc: RequestValidationError) -> JSONResponse:
        REJECTS.labels("validation").inc()
        return JSONResponse(validation_document(exc.errors()), status_code=422)

    @app.exception_handler(ValidationError)
    async def _schema_error(_req: Request, exc: ValidationError) -> JSONResponse:
        # a schema built by a service from client input (e.g. a simulation spec per driver)
        REJECTS.labels("validation").inc()
        return JSONResponse(validation_document(exc.errors(), location="body"), status_code=422)

    @app.exception_handler(OperationalError)
    async def _db_down(_req: Request, exc: OperationalError) -> JSONResponse:
        log.warning("database unavailable: %s", exc.__class__.__name__)
        return JSONResponse(
            {"error": "database_unavailable", "message": "the database is unavailable; retry"},
            status_code=503,
            headers={"Retry-After": "2"},
        )

    @app.exception_handler(DataError)
    async def _db_data_error(_req: Request, _exc: DataError) -> JSONResponse:
        # SQLSTATE class 22 (e.g. an id beyond BIGINT): the value sent is wrong, not the server
        REJECTS.labels("validation").inc()
        # (validation stops ids beyond 2^63-1 and NUL bytes first; this is the last line of defence)
        return JSONResponse(
            error_document(
                "unprocessable", "a value in the request cannot be stored or compared by the database (SQLSTATE 22)"
            ),
            status_code=422,
        )

    @app.exception_handler(DBAPIError)
    async def _db_error(_req: Request, exc: DBAPIError) -> JSONResponse:
        if exc.connection_invalidated:
            return JSONResponse(
                {"error": "database_unavailable", "message": "database connection lost; retry"},
                status_code=503,
                headers={"Retry-After": "2"},
            )
        log.exception("database error")
        return JSONResponse(error_document("internal_error", "internal database error"), status_code=500)

    @app.get("/healthz", tags=["ops"], response_model=Health, summary="Liveness: the process answers")
    def healthz() -> Health:
        return Health(status="ok")

    @app.get(
        "/readyz",
        tags=["ops"],
        response_model=Readiness,
        responses={503: {"model": Readiness, "description": "database unreachable or migrations not at head"}},
        summary="Readiness: database reachable and migrations current",
    )
    def readyz() -> JSONResponse:
        from service.migrate import current_revision, head_revision

        try:
            ping(engine)
            current, head = current_revision(engine), head_revision()
        except Exception as exc:  # noqa: BLE001 - any failure means not ready
            doc = Readiness(status="unavailable", database=f"unreachable: {exc.__class__.__name__}")
            return JSONResponse(doc.model_dump(exclude_unset=True), status_code=503)
        migrations = Migrations(current=current, head=head)
        ready = current == head
        doc = Readiness(status="ok" if ready else "unavailable", migrations=migrations)
        return JSONResponse(doc.model_dump(exclude_unset=True), status_code=200 if ready else 503)

    @app.get(
        "/metrics",
        tags=["ops"],
        summary="Prometheus metrics",
        response_class=PlainTextResponse,
        responses=file_response("text/plain", description="Prometheus text exposition format 0.0.4"),
    )
    def metrics() -> PlainTextResponse:
        return PlainTextResponse(metrics_payload().decode(), media_type="text/plain; version=0.0.4")

    from service.admin.endpoints import router as admin_router
    from service.dashboard.endpoints import router as dashboard_router
    from service.drivermodel.endpoints import router as drivermodel_router
    from service.geofences.endpoints import router as geofences_router
    from service.ingest.endpoints import router as ingest_router
    from service.maps.endpoints import router as maps_router
    from service.reports.endpoints import router as reports_router
    from service.results.endpoints import router as results_router
    from service.simulations.endpoints import router as simulations_router
    from service.trips.endpoints import router as trips_router

    for r in (
        ingest_router,
        trips_router,
        results_router,
        maps_router,
        drivermodel_router,
        geofences_router,
        simulations_router,
        admin_router,
        reports_router,
        dashboard_router,
    ):
        app.include_router(r)
    app.add_middleware(SecurityHeadersMiddleware, tile_url=settings.map_tile_url)
    app.add_middleware(MetricsMiddleware)
    return app
