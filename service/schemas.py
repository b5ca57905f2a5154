"""Base classes of every domain's pydantic schemas (``service/<domain>/schemas.py``).

* :class:`RequestModel` — request bodies: NaN and ±inf are refused (``json.loads`` accepts ``NaN``, and
  a NaN time or mass would reach the database), so ``{"from_s": NaN}`` is a 422 naming the field.
* :class:`PublicModel` — response documents; built from ORM rows by attribute (``from_attributes``).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict


class RequestModel(BaseModel):
    """A request body: finite numbers only."""

    model_config = ConfigDict(allow_inf_nan=False)


class StrictRequestModel(RequestModel):
    """A request object whose unknown keys are an error naming them (nested settings such as ``pedal``)."""

    model_config = ConfigDict(allow_inf_nan=False, extra="forbid")


class PublicModel(BaseModel):
    """A response document."""

    model_config = ConfigDict(from_attributes=True)


#: the OpenAPI schema of a file body (PNG, SVG, HTML, JavaScript, CSV)
FILE_SCHEMA: dict[str, Any] = {"type": "string", "format": "binary"}


def file_response(*media_types: str, description: str) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` of a route whose 200 is a file of one of ``media_types`` (no JSON)."""
    return {200: {"content": {m: {"schema": FILE_SCHEMA} for m in media_types}, "description": description}}


def also_as(media_type: str, description: str) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` of a JSON route that can also answer ``media_type`` (e.g. ``format=csv``)."""
    return {200: {"content": {media_type: {"schema": {"type": "string"}}}, "description": description}}


class Health(PublicModel):
    """``GET /healthz``: the process answers."""

    status: str


class Migrations(PublicModel):
    current: str | None
    head: str | None


class Readiness(PublicModel):
    """``GET /readyz``: database reachable and migrations at head (503 otherwise, saying which)."""

    status: str
    database: str | None = None
    migrations: Migrations | None = None
