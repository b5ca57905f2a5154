"""One error tree for the service, mapped to HTTP in one handler (service/app.py).

Every error carries a machine-readable ``code`` and a message naming the field, the value and what
was expected; ``details`` can list per-item problems (e.g. ``[{"signal": "wheel_speed", "index": 12,
"reason": "..."}]``).
"""

from __future__ import annotations

from typing import Any


class HaulwiseError(Exception):
    """Base of all service errors; ``status`` is the HTTP status it maps to."""

    status: int = 500
    code: str = "internal_error"

    def __init__(
        self, message: str, *, details: list[dict[str, Any]] | None = None, headers: dict[str, str] | None = None
    ) -> None:
        super().__init__(message)
        self.message = message
        self.details = details or []
        self.headers = headers or {}

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"error": self.code, "message": self.message}
        if self.details:
            out["details"] = self.details
        return out


class BadRequest(HaulwiseError, ValueError):
    status, code = 400, "bad_request"


class InvalidPacket(BadRequest):
    status, code = 422, "invalid_packet"


class Unauthorized(HaulwiseError):
    status, code = 401, "unauthorized"


class Forbidden(HaulwiseError):
    status, code = 403, "forbidden"


class NotFound(HaulwiseError, LookupError):
    status, code = 404, "not_found"


class Conflict(HaulwiseError):
    status, code = 409, "conflict"


class PayloadTooLarge(HaulwiseError):
    status, code = 413, "payload_too_large"


class UnsupportedMediaType(HaulwiseError):
    status, code = 415, "unsupported_media_type"


class Unprocessable(HaulwiseError, ValueError):
    status, code = 422, "unprocessable"


class TooManyRequests(HaulwiseError):
    status, code = 429, "too_many_requests"


class Overloaded(HaulwiseError):
    status, code = 503, "overloaded"


class InsufficientData(Unprocessable):
    code = "insufficient_data"
