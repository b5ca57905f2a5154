"""Per-device admission for ingest: token buckets by requests, bytes and samples (issue 17).

A device's cost is not its request count: one 5 MB packet costs as much decoding as a hundred
ordinary ones. So each device has three buckets — packets, bytes on the wire and samples — refilled
at the configured rates up to their bursts; a request that would overdraw one is refused with 429,
a ``Retry-After`` of when it would fit, and the name of the limit (a single request larger than a
burst can never fit: 413). Buckets live in each API process
(with R replicas a device gets at most R× the rates).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from service.errors import PayloadTooLarge, TooManyRequests


@dataclass(frozen=True)
class Limit:
    """One bucket's definition: ``rate`` units per second, at most ``burst`` banked."""

    name: str  # "packets", "bytes", "samples"
    rate: float
    burst: float
    setting: str  # the HAULWISE_* variable that sets the rate


class CostBuckets:
    """Token buckets per key for one :class:`Limit`, taking any number of tokens at once."""

    def __init__(self, limit: Limit, max_keys: int = 100_000) -> None:
        self.limit = limit
        self.max_keys = max_keys
        self._state: dict[object, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def take(self, key: object, n: float = 1.0, now: float | None = None) -> float:
        """Take ``n`` tokens; 0 if allowed, else the seconds until they would be available."""
        now = time.monotonic() if now is None else now
        lim = self.limit
        with self._lock:
            tokens, last = self._state.get(key, (lim.burst, now))
            tokens = min(lim.burst, tokens + (now - last) * lim.rate)
            if tokens >= n:
                self._state[key] = (tokens - n, now)
                return 0.0
            self._state[key] = (tokens, now)
            if len(self._state) > self.max_keys:  # bounded memory: forget everyone (they start full)
                self._state.clear()
            return (min(n, lim.burst) - tokens) / lim.rate

    def admit(self, key: object, n: float = 1.0, *, who: str) -> None:
        """Take ``n`` tokens or raise 429 naming this limit, with ``Retry-After``."""
        lim = self.limit
        if n > lim.burst:  # waiting would not help: too large for this device's budget at all
            raise PayloadTooLarge(
                f"{who}: one request of {n:g} {lim.name} exceeds the burst of {lim.burst:g} {lim.name} "
                f"({lim.setting.replace('_PER_S', '_BURST')})",
                details=[{"limit": lim.name, "reason": "request larger than the burst", "setting": lim.setting}],
            )
        wait = self.take(key, n)
        if wait > 0:
            raise TooManyRequests(
                f"{who} exceeds {lim.rate:g} {lim.name}/s ({lim.setting}); retry in {wait:.1f} s",
                details=[{"limit": lim.name, "reason": f"more than {lim.rate:g} {lim.name}/s", "setting": lim.setting}],
                headers={"Retry-After": str(max(1, int(wait + 0.999)))},
            )
