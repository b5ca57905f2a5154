"""The web dashboard at ``/dashboard``: static HTML/JS/CSS that calls the JSON API in the browser.

The pages (sign-in, fleet overview, driver, trip, roundabouts) are one small single-page app; the
manager's token stays in the browser's ``sessionStorage`` and is sent as ``Authorization: Bearer``
to the API, so the dashboard itself needs no server-side session.
"""

from __future__ import annotations

import re
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse, RedirectResponse

from service.errors import NotFound, echo
from service.schemas import file_response

STATIC_DIR = Path(__file__).resolve().parent / "static"
MEDIA_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".svg": "image/svg+xml",
    ".txt": "text/plain; charset=utf-8",
}
#: third-party files vendored unmodified (Leaflet for the trip map; version and licence in the folder)
VENDOR_DIR = STATIC_DIR / "vendor"

#: a static file's name: letters, digits, '_', '-' and a single extension
SAFE_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}\.[a-z]{1,8}")

router = APIRouter(tags=["dashboard"])


@router.get(
    "/dashboard",
    summary="The web dashboard for fleet managers (HTML)",
    response_class=FileResponse,
    responses=file_response("text/html", description="the dashboard page"),
)
def dashboard() -> FileResponse:
    """Sign in with a manager token; fleet overview, driver, trip and roundabout pages."""
    return FileResponse(
        STATIC_DIR / "index.html", media_type=MEDIA_TYPES[".html"], headers={"Cache-Control": "no-cache"}
    )


@router.get("/dashboard/", include_in_schema=False)
def dashboard_slash() -> RedirectResponse:
    return RedirectResponse("/dashboard")


@router.get(
    "/dashboard/static/{name}",
    summary="A static file of the dashboard",
    response_class=FileResponse,
    responses=file_response(*sorted(set(MEDIA_TYPES.values())), description="the file"),
)
def static_file(name: str) -> FileResponse:
    # only plain file names (no NUL, separators or "..": Path() raises on a NUL byte)
    if not SAFE_NAME.fullmatch(name):
        raise NotFound(f"dashboard file {echo(name)} not found")
    path = (STATIC_DIR / name).resolve()
    if path.parent != STATIC_DIR or not path.is_file() or path.suffix not in MEDIA_TYPES:
        raise NotFound(f"dashboard file {echo(name)} not found")
    return FileResponse(path, media_type=MEDIA_TYPES[path.suffix], headers={"Cache-Control": "no-cache"})


@router.get(
    "/dashboard/static/vendor/{package}/{name}",
    summary="A vendored third-party file of the dashboard (Leaflet)",
    response_class=FileResponse,
    responses=file_response(*sorted(set(MEDIA_TYPES.values())), description="the file"),
)
def vendor_file(package: str, name: str) -> FileResponse:
    if not (SAFE_NAME.fullmatch(name) and re.fullmatch(r"[a-z0-9-]{1,32}", package)):
        raise NotFound(f"dashboard file {echo(package)}/{echo(name)} not found")
    path = (VENDOR_DIR / package / name).resolve()
    if path.parent.parent != VENDOR_DIR or not path.is_file() or path.suffix not in MEDIA_TYPES:
        raise NotFound(f"dashboard file {echo(package)}/{echo(name)} not found")
    return FileResponse(path, media_type=MEDIA_TYPES[path.suffix], headers={"Cache-Control": "no-cache"})
