"""One error tree for the service, mapped to HTTP in one handler (service/app.py).

Every error carries a machine-readable ``code`` and a message naming the field, the value and what
was expected; ``details`` can list per-item problems (e.g. ``[{"signal": "wheel_speed", "index": 12,
"reason": "..."}]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

#: Longest client value echoed back in an error (a 1 MB signal name must not come back as a 2 MB error).
ECHO_CHARS = 200
#: Longest error message; longer messages are cut (they can only be long by echoing client input).
MESSAGE_CHARS = 2000


def echo(value: object, limit: int = ECHO_CHARS) -> str:
    """``repr(value)`` for an error message, cut to ``limit`` characters (with the original length)."""
    text = repr(value)
    if len(text) <= limit:
        return text
    return f"{text[:limit]}… ({len(text)} characters)"


def _cap(value: Any, limit: int) -> Any:
    """Strings in an error document cut to ``limit`` characters (recursively in lists and dicts)."""
    if isinstance(value, str):
        return value if len(value) <= limit else f"{value[:limit]}… ({len(value)} characters)"
    if isinstance(value, dict):
        return {str(k)[:ECHO_CHARS]: _cap(v, limit) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_cap(v, limit) for v in value]
    return value


def error_document(code: str, message: str, details: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The JSON error body ``{"error", "message", "details"?}`` with echoed client values bounded."""
    out: dict[str, Any] = {"error": code, "message": _cap(message, MESSAGE_CHARS)}
    if details:
        out["details"] = _cap(details[:100], ECHO_CHARS)
    return out


def field_path(loc: Sequence[Any]) -> str:
    """A pydantic error location as a field path: ``("body", "pedal", "target")`` → ``pedal.target``,
    ``("scenarios", 0, "cycle")`` → ``scenarios[0].cycle``."""
    out = ""
    for part in loc:
        if part in ("query", "path", "body", "header"):
            continue
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "body"


def validation_document(errors: Sequence[Any], location: str | None = None) -> dict[str, Any]:
    """The 422 body for pydantic errors: every problem with its parameter, location and reason.

    The client's input is not echoed (a 1 MB field must not come back as a 1 MB error)."""
    details = [
        {
            "parameter": field_path(e.get("loc", ())),
            "location": location or str((e.get("loc") or ["?"])[0]),
            "reason": e.get("msg", "invalid"),
        }
        for e in errors
    ]
    first = details[0] if details else {"parameter": "?", "location": "?", "reason": "invalid"}
    return error_document(
        "unprocessable", f"{first['location']} parameter '{first['parameter']}': {first['reason']}", details
    )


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
        return error_document(self.code, self.message, self.details)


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

    @classmethod
    def from_validation(cls, errors: Sequence[Any]) -> Unprocessable:
        """A 422 from pydantic errors of a schema a service validated: ``"field: reason"`` of the first one,
        every problem in ``details``."""
        doc = validation_document(errors, location="body")
        details = doc.get("details") or []
        first = details[0] if details else {"parameter": "body", "reason": "invalid"}
        return cls(f"{first['parameter']}: {first['reason']}", details=details)


class TooManyRequests(HaulwiseError):
    status, code = 429, "too_many_requests"


class Overloaded(HaulwiseError):
    status, code = 503, "overloaded"


class DatabaseUnavailable(Overloaded):
    code = "database_unavailable"


class InsufficientData(Unprocessable):
    code = "insufficient_data"
