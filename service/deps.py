"""FastAPI dependencies: the database session per request and the authenticated principal.

The lookups of tokens and device keys are in :mod:`service.admin.repository`; this module only reads
the credentials from the request and decides.
"""

from __future__ import annotations

import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Annotated, Any

import psycopg
from fastapi import Depends, Request
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from service import auth
from service.admin import repository as admin_repo
from service.db import holds_transaction
from service.errors import DatabaseUnavailable, Forbidden, NotFound, Unauthorized, Unprocessable
from service.models import Role
from service.settings import Settings


async def get_settings_dep(request: Request) -> Settings:
    """The app's settings (``async``: no I/O, so FastAPI runs it on the event loop, not in a thread)."""
    settings: Settings = request.app.state.settings
    return settings


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]


async def get_session(request: Request) -> AsyncIterator[Session]:
    """One session per request; endpoints that write commit explicitly at the request boundary.

    Reads (GET/HEAD) get a read-only session (:func:`service.db.read_session_factory`: a deferred
    transaction on SQLite, autocommit on PostgreSQL); other methods take SQLite's write lock up front, so a
    write request waits its turn behind ingest instead of failing on a read-to-write upgrade.

    ``async`` so that FastAPI does not move it to a worker thread twice per request (enter and exit): making
    a session does no I/O (the connection is checked out at its first statement, in the endpoint's thread);
    the closing rollback and the connection's return to the pool, which do, run in a worker thread, and only
    when the session holds a database transaction.
    """
    factory = (
        request.app.state.sessions if request.method in ("GET", "HEAD", "OPTIONS") else request.app.state.write_sessions
    )
    session = factory()
    try:
        yield session
    finally:
        if holds_transaction(session):
            await run_in_threadpool(_close, session)
        else:
            session.close()


def _close(session: Session) -> None:
    try:
        session.rollback()
    finally:
        session.close()


SessionDep = Annotated[Session, Depends(get_session)]


@dataclass(frozen=True)
class User:
    """An authenticated user token: its role and fleet (``None`` = every fleet, admins only)."""

    token_id: int
    role: Role
    fleet_id: int | None

    def can_see_fleet(self, fleet_id: int) -> bool:
        return self.fleet_id is None or self.fleet_id == fleet_id


@dataclass(frozen=True)
class DevicePrincipal:
    device_id: int
    truck_id: int
    fleet_id: int


def _bearer(request: Request) -> str | None:
    h = request.headers.get("authorization", "")
    if h.lower().startswith("bearer "):
        return h[7:].strip()
    return None


async def current_user(request: Request, session: SessionDep) -> User:
    """The token's user, read on every request (a revoked token fails at once, on every replica).

    ``async``: on PostgreSQL the lookup is one autocommit statement on the event loop (the async psycopg
    pool the ingest path uses, ``app.state.pg``), no worker-thread hop; on SQLite it runs in a worker
    thread on the request's session."""
    cred = _bearer(request)
    if not cred:
        raise Unauthorized(
            "missing credentials: send 'Authorization: Bearer <token>'", headers={"WWW-Authenticate": "Bearer"}
        )
    parts = auth.split(cred, auth.TOKEN_KIND)
    if parts is None:
        raise Unauthorized("malformed or wrong kind of token", headers={"WWW-Authenticate": "Bearer"})
    pg = getattr(request.app.state, "pg", None)
    tok: Any
    if pg is not None:
        tok = await _token_pg(pg, parts[0])
    else:
        tok = await run_in_threadpool(admin_repo.token_by_prefix, session, parts[0])
    if tok is None:
        raise Unauthorized("invalid or revoked token", headers={"WWW-Authenticate": "Bearer"})
    token_id, role, fleet_id, token_hash, revoked_at = tok
    if revoked_at is not None or not auth.verify(parts[1], token_hash):
        raise Unauthorized("invalid or revoked token", headers={"WWW-Authenticate": "Bearer"})
    return User(token_id, Role(role), fleet_id)


async def _token_pg(pg: Any, prefix: str) -> Any:
    """The token row from the async pool; a failed connection (a server restart kills every pooled one)
    empties the pool's idle connections and the lookup is tried once more on a new connection."""
    for attempt in (1, 2):
        try:
            async with pg.connection() as aconn:
                return await admin_repo.token_by_prefix_pg(aconn, prefix)
        except psycopg.OperationalError:
            if attempt == 2:
                raise DatabaseUnavailable("the database is unavailable; retry", headers={"Retry-After": "2"}) from None
            await pg.discard_idle()
    raise AssertionError("unreachable")


UserDep = Annotated[User, Depends(current_user)]


def require(*roles: Role) -> Any:
    """Dependency factory: the user must have one of ``roles``."""

    async def _dep(user: UserDep) -> User:  # async: no I/O, no worker-thread hop
        if user.role not in roles:
            raise Forbidden(
                f"this action needs role {' or '.join(r.value for r in roles)}; your token has role {user.role.value}"
            )
        return user

    return Depends(_dep)


ANY_USER = (Role.MANAGER, Role.ANALYST, Role.ADMIN)
Reader = Annotated[User, require(*ANY_USER)]
Analyst = Annotated[User, require(Role.ANALYST, Role.ADMIN)]
Admin = Annotated[User, require(Role.ADMIN)]


#: verified device keys → (principal, expiry); a revoked key stops working within DEVICE_CACHE_S
DEVICE_CACHE_S = 5.0
_device_cache: dict[str, tuple[DevicePrincipal, float]] = {}


def current_device(request: Request, session: SessionDep) -> DevicePrincipal:
    cred = request.headers.get("x-device-key") or _bearer(request)
    if not cred:
        raise Unauthorized("missing device key: send 'X-Device-Key: <key>'")
    now = time.monotonic()
    hit = _device_cache.get(cred)
    if hit is not None and hit[1] > now:
        return hit[0]
    parts = auth.split(cred, auth.DEVICE_KIND)
    if parts is None:
        raise Unauthorized("malformed device key")
    dev = admin_repo.device_by_prefix(session, parts[0])
    if dev is None or dev.revoked_at is not None or not auth.verify(parts[1], dev.key_hash):
        raise Unauthorized("invalid or revoked device key")
    fleet_id = admin_repo.truck_fleet_id(session, dev.truck_id)
    assert fleet_id is not None
    principal = DevicePrincipal(dev.id, dev.truck_id, fleet_id)
    if len(_device_cache) > 50_000:
        _device_cache.clear()
    _device_cache[cred] = (principal, now + DEVICE_CACHE_S)
    return principal


DeviceDep = Annotated[DevicePrincipal, Depends(current_device)]


def caller_fleet(session: Session, user: User, fleet: int | None) -> int:
    """The fleet a write acts on: the token's own, or for a global admin the ``?fleet=`` it names (422 when
    missing, 404 when no such fleet)."""
    if user.fleet_id is not None:
        return user.fleet_id
    if fleet is None:
        raise Unprocessable("query parameter 'fleet': a global admin must say which fleet")
    if not admin_repo.fleet_exists(session, fleet):
        raise NotFound(f"fleet {fleet} not found")
    return fleet


def check_fleet(user: User, fleet_id: int | None, what: str) -> None:
    """404 (not 403) for another fleet's resource, so existence does not leak."""
    if fleet_id is None or not user.can_see_fleet(fleet_id):
        raise NotFound(f"{what} not found")
