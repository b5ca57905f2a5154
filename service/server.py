"""``haulwise serve``: uvicorn with the connection limits a public ingest endpoint needs (issue 17).

uvicorn's own settings cover the idle keep-alive timeout (``timeout_keep_alive``) but, with the
fast httptools parser, neither a bound on header size (llhttp buffers a header of any length) nor a
deadline for the headers to arrive, and ``limit_concurrency`` answers 503 to everyone once idle
sockets fill it. :class:`GuardedHttpToolsProtocol` is a thin wrapper over uvicorn's httptools
protocol that adds, per connection:

* a **header size bound** (``HAULWISE_MAX_HEADER_BYTES``): bytes are counted as they arrive, before
  the parser buffers them; beyond the bound the client gets 431 and the connection is closed;
* a **header deadline** (``HAULWISE_HEADER_TIMEOUT_S``): from the first byte of a request (or the
  connection's opening) until its headers are complete; a slow-loris client gets 408 and is closed;
* a **connection cap** (``HAULWISE_MAX_CONNECTIONS`` per process): when a new connection would
  exceed it, the connection idle the longest (no request in progress) is closed to make room; if
  every connection is busy, the new one is refused with 503;
* the **idle keep-alive timeout** is uvicorn's (``HAULWISE_KEEPALIVE_TIMEOUT_S``).

The ingest endpoint itself bounds the body: key first, then the body within
``HAULWISE_BODY_TIMEOUT_S``, then an in-flight slot (``service/ingest/endpoints.py``).
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

log = logging.getLogger("haulwise.server")

_HEADER_END = b"\r\n\r\n"


def _limits() -> Any:
    from service.settings import get_settings

    return get_settings()


def _plain(status: int, reason: str, message: str) -> bytes:
    body = message.encode()
    return (
        f"HTTP/1.1 {status} {reason}\r\ncontent-type: text/plain; charset=utf-8\r\n"
        f"content-length: {len(body)}\r\nconnection: close\r\n\r\n"
    ).encode() + body


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with header bounds, a header deadline and a connection cap."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        s = _limits()
        self._max_header_bytes: int = s.max_header_bytes
        self._header_timeout_s: float = s.header_timeout_s
        self._max_connections: int = s.max_connections
        self._in_headers = True
        self._header_bytes = 0
        self._header_tail = b""
        self._header_timer: asyncio.TimerHandle | None = None
        self._last_active = time.monotonic()

    # -- the connection cap

    def _busy(self) -> bool:
        return self.cycle is not None and not self.cycle.response_complete

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        if len(self.connections) > self._max_connections:
            idle = [c for c in self.connections if c is not self and isinstance(c, GuardedHttpToolsProtocol)]
            idle = [c for c in idle if not c._busy() and c.transport is not None and not c.transport.is_closing()]
            if idle:
                victim = min(idle, key=lambda c: c._last_active)
                victim.transport.close()
                self.connections.discard(victim)
            else:
                log.warning("connection refused: %d connections open, all busy", len(self.connections))
                self._refuse(503, "Service Unavailable", "too many connections; retry later")
                return
        self._arm_header_timer()

    # -- header size and deadline

    def _arm_header_timer(self) -> None:
        self._in_headers = True
        self._header_bytes = 0
        self._header_tail = b""
        if self._header_timer is not None:
            self._header_timer.cancel()
        self._header_timer = self.loop.call_later(self._header_timeout_s, self._header_timeout)

    def _disarm_header_timer(self) -> None:
        self._in_headers = False
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _header_timeout(self) -> None:
        self._header_timer = None
        if self._in_headers and self.transport is not None and not self.transport.is_closing():
            self._refuse(408, "Request Timeout", f"headers not complete within {self._header_timeout_s:g} s")

    def _refuse(self, status: int, reason: str, message: str) -> None:
        self._disarm_header_timer()
        if self.transport is not None and not self.transport.is_closing():
            self.transport.write(_plain(status, reason, message))
            self.transport.close()

    def data_received(self, data: bytes) -> None:
        self._last_active = time.monotonic()
        if self._in_headers:
            window = self._header_tail + data
            end = window.find(_HEADER_END)
            counted = len(data) if end < 0 else max(0, end + len(_HEADER_END) - len(self._header_tail))
            self._header_bytes += counted
            self._header_tail = window[-3:]
            if self._header_bytes > self._max_header_bytes:
                self._refuse(431, "Request Header Fields Too Large", f"headers exceed {self._max_header_bytes} bytes")
                return
        super().data_received(data)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        if self._header_timer is None:  # the next request on a kept-alive connection: its deadline starts
            self._header_timer = self.loop.call_later(self._header_timeout_s, self._header_timeout)

    def on_headers_complete(self) -> None:
        self._disarm_header_timer()
        super().on_headers_complete()

    def on_response_complete(self) -> None:
        self._last_active = time.monotonic()
        super().on_response_complete()
        self._in_headers = True  # bytes from now on belong to the next request's headers
        self._header_bytes = 0
        self._header_tail = b""

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm_header_timer()
        super().connection_lost(exc)


def run(host: str, port: int, workers: int) -> None:
    """Serve ``service.asgi:app`` with the guarded protocol and the configured limits."""
    import uvicorn

    s = _limits()
    uvicorn.run(
        "service.asgi:app",
        host=host,
        port=port,
        workers=workers,
        http="service.server:GuardedHttpToolsProtocol",
        timeout_keep_alive=s.keepalive_timeout_s,
        log_level=s.log_level.lower(),
        access_log=False,
        timeout_graceful_shutdown=5,
    )
