"""Base classes of every domain's pydantic schemas (``service/<domain>/schemas.py``).

* :class:`RequestModel` — request bodies: NaN and ±inf are refused (``json.loads`` accepts ``NaN``, and
  a NaN time or mass would reach the database), so ``{"from_s": NaN}`` is a 422 naming the field.
* :class:`PublicModel` — response documents; built from ORM rows by attribute (``from_attributes``).
"""

from __future__ import annotations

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
