"""A minimal round-robin TCP reverse proxy (the role nginx plays in docker-compose.yml), for the e2e test.

Each accepted connection is piped to the next backend in turn; counts per backend show the load spread.
"""

from __future__ import annotations

import asyncio
import threading
from collections import Counter


class RoundRobinProxy:
    def __init__(self, backends: list[tuple[str, int]], port: int) -> None:
        self.backends, self.port = backends, port
        self.connections: Counter[int] = Counter()
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True)
        self._server: asyncio.base_events.Server | None = None
        self._next = 0

    async def _pipe(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while data := await reader.read(65536):
                writer.write(data)
                await writer.drain()
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            writer.close()

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        for _ in range(len(self.backends)):  # skip a backend that refuses (like proxy_next_upstream)
            i = self._next % len(self.backends)
            self._next += 1
            try:
                br, bw = await asyncio.open_connection(*self.backends[i])
            except OSError:
                continue
            self.connections[i] += 1
            await asyncio.gather(self._pipe(reader, bw), self._pipe(br, writer))
            return
        writer.close()

    def start(self) -> RoundRobinProxy:
        self._thread.start()
        fut = asyncio.run_coroutine_threadsafe(asyncio.start_server(self._handle, "127.0.0.1", self.port), self._loop)
        self._server = fut.result(10)
        return self

    async def _shutdown(self) -> None:
        """Stop accepting, then cancel the open pipes so each closes its socket while the loop still runs."""
        if self._server is not None:
            self._server.close()
        tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    def stop(self) -> None:
        asyncio.run_coroutine_threadsafe(self._shutdown(), self._loop).result(10)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)
        self._loop.close()
