"""A small pool of autocommit psycopg ``AsyncConnection`` for ingest's PostgreSQL hot path.

Connections are bound to the event loop that opened them; if the loop changes (a test client
starting a new one) the idle connections are dropped and new ones opened. A connection goes back to
the pool only when it is idle and healthy; anything else is closed. There is no pre-ping: a
connection broken by a database restart fails its next statement, which the caller turns into a 503
(the logger retries; nothing was acknowledged), or — for a read such as a token lookup — retries once
after :meth:`AsyncPgPool.discard_idle` (a restart leaves every pooled connection dead).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from typing import Any

import psycopg
from psycopg.pq import TransactionStatus
from sqlalchemy.engine import make_url


def libpq_dsn(sqlalchemy_url: str) -> str:
    """``postgresql+psycopg://…`` → the libpq URL psycopg connects with."""
    return make_url(sqlalchemy_url).set(drivername="postgresql").render_as_string(hide_password=False)


class AsyncPgPool:
    """At most ``size`` connections in use at once per event loop; waiters queue on a semaphore."""

    def __init__(self, sqlalchemy_url: str, size: int) -> None:
        self.dsn = libpq_dsn(sqlalchemy_url)
        self.size = size
        self._idle: list[psycopg.AsyncConnection[Any]] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._sem: asyncio.Semaphore | None = None

    def _bind(self) -> asyncio.Semaphore:
        loop = asyncio.get_running_loop()
        if self._loop is not loop or self._sem is None:
            self._idle = []  # opened on another loop: unusable here
            self._loop = loop
            self._sem = asyncio.Semaphore(self.size)
        return self._sem

    @contextlib.asynccontextmanager
    async def connection(self) -> AsyncIterator[psycopg.AsyncConnection[Any]]:
        sem = self._bind()
        async with sem:
            conn = self._idle.pop() if self._idle else None
            if conn is None or conn.closed:
                conn = await psycopg.AsyncConnection.connect(self.dsn, autocommit=True)
            try:
                yield conn
            finally:
                if not conn.closed and conn.info.transaction_status == TransactionStatus.IDLE:
                    self._idle.append(conn)
                else:
                    with contextlib.suppress(Exception):
                        await conn.close()

    async def discard_idle(self) -> None:
        """Close the idle connections (after a connection failed: the server may have restarted)."""
        await self.close()

    async def close(self) -> None:
        idle, self._idle = self._idle, []
        for conn in idle:
            with contextlib.suppress(Exception):
                await conn.close()
