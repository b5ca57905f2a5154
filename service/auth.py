"""Credentials: device keys and user tokens, stored hashed, compared in constant time.

A credential is ``<kind>_<prefix>_<secret>``: ``hwd_`` for a device key, ``hwt_`` for a user token.
The prefix is a public lookup id; only the SHA-256 of the 256-bit random secret is stored, so a
database leak reveals no usable credential (a slow hash adds nothing for secrets of this entropy).
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass

DEVICE_KIND = "hwd"
TOKEN_KIND = "hwt"


@dataclass(frozen=True)
class NewSecret:
    """A freshly minted credential: ``plaintext`` is shown once, ``prefix``/``digest`` are stored."""

    plaintext: str
    prefix: str
    digest: str


def hash_secret(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


def mint(kind: str) -> NewSecret:
    """Create a new credential of ``kind`` (``hwd`` or ``hwt``)."""
    prefix = secrets.token_hex(6)
    secret = secrets.token_urlsafe(32)
    return NewSecret(f"{kind}_{prefix}_{secret}", prefix, hash_secret(secret))


def split(credential: str, kind: str) -> tuple[str, str] | None:
    """``(prefix, secret)`` of a well-formed credential of ``kind``, else ``None``."""
    parts = credential.split("_", 2)
    if len(parts) != 3 or parts[0] != kind or not parts[1] or not parts[2]:
        return None
    return parts[1], parts[2]


def verify(secret: str, digest: str) -> bool:
    """Constant-time check of ``secret`` against a stored digest."""
    return hmac.compare_digest(hash_secret(secret), digest)


def redact(credential: str | None) -> str:
    """A credential safe to log: kind and prefix only."""
    if not credential:
        return "-"
    parts = credential.split("_", 2)
    return f"{parts[0]}_{parts[1]}_…" if len(parts) == 3 else "malformed"
