"""Structured logging, Prometheus metrics, per-device rate limiting and load shedding.

Metrics are per process; set ``PROMETHEUS_MULTIPROC_DIR`` to aggregate across uvicorn workers.
The rate limiter is a token bucket per device in each API process: with R replicas behind a
balancer a device gets at most R× the configured rate, which still stops a runaway logger from
starving the others.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from prometheus_client import multiprocess as prom_mp

REQUESTS = Counter("haulwise_http_requests_total", "HTTP requests", ["route", "method", "status"])
LATENCY = Histogram(
    "haulwise_http_request_seconds",
    "HTTP request latency",
    ["route"],
    buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10),
)
PACKETS = Counter("haulwise_ingest_packets_total", "ingested packets", ["outcome"])
SAMPLES = Counter("haulwise_ingest_samples_total", "samples durably accepted")
REJECTS = Counter("haulwise_ingest_rejects_total", "rejected ingest requests", ["reason"])
INFLIGHT = Gauge("haulwise_ingest_inflight", "ingest requests in progress", multiprocess_mode="livesum")


def metrics_payload() -> bytes:
    import os

    if os.environ.get("PROMETHEUS_MULTIPROC_DIR"):
        registry = CollectorRegistry()
        prom_mp.MultiProcessCollector(registry)
        return generate_latest(registry)
    return generate_latest()


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        out = {
            "ts": round(record.created, 3),
            "level": record.levelname,
            "logger": record.name,
            "msg": record.getMessage(),
        }
        for k, v in record.__dict__.items():
            if k.startswith("hw_"):
                out[k[3:]] = v
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


def configure_logging(level: str = "INFO", as_json: bool = True) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(
        JsonFormatter() if as_json else logging.Formatter("%(asctime)s %(levelname)s %(name)s %(message)s")
    )
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


class TokenBuckets:
    """Per-key token bucket: ``rate`` tokens per second, at most ``burst`` banked."""

    def __init__(self, rate: float, burst: int, max_keys: int = 100_000) -> None:
        self.rate, self.burst, self.max_keys = rate, float(burst), max_keys
        self._state: dict[object, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def take(self, key: object, now: float | None = None) -> float:
        """Take one token; returns 0 if allowed, else the seconds until one is available."""
        now = time.monotonic() if now is None else now
        with self._lock:
            tokens, last = self._state.get(key, (self.burst, now))
            tokens = min(self.burst, tokens + (now - last) * self.rate)
            if tokens >= 1.0:
                self._state[key] = (tokens - 1.0, now)
                return 0.0
            self._state[key] = (tokens, now)
            if len(self._state) > self.max_keys:  # bounded memory: forget the fullest buckets
                self._state.clear()
            return (1.0 - tokens) / self.rate


class InflightLimiter:
    """Counts requests in progress; beyond ``limit`` new ones are shed (503) instead of queueing."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self._n = 0
        self._lock = threading.Lock()

    def try_enter(self) -> bool:
        with self._lock:
            if self._n >= self.limit:
                return False
            self._n += 1
            INFLIGHT.inc()
            return True

    def leave(self) -> None:
        with self._lock:
            self._n -= 1
            INFLIGHT.dec()
