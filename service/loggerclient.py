"""A logger's HTTP client: posts packets like the in-cab phone does.

Retries with exponential backoff (and the server's ``Retry-After``) on 5xx, 429, timeouts and
connection errors, always re-sending the same ``seq`` with the same content, so the server's
idempotency turns a retry after a lost reply into a duplicate, never a second copy. A 4xx other than
429 is final: the packet is rejected and reported.
"""

from __future__ import annotations

import gzip as gzip_mod
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

import httpx
import msgpack
import numpy as np
import orjson


@dataclass
class SendReport:
    """What happened to each packet: the replay's printed counts."""

    accepted: int = 0
    duplicate: int = 0
    rejected: int = 0
    gave_up: int = 0
    retries: int = 0
    samples: int = 0
    rejections: list[dict[str, Any]] = field(default_factory=list)
    gave_up_seqs: list[int] = field(default_factory=list)
    acked_seqs: list[int] = field(default_factory=list)
    last_trip_ids: list[int] = field(default_factory=list)  # trips of the most recently acknowledged packet
    last_error: str | None = None  # why the latest retry was needed ("HTTP 503", "ConnectError: …")

    def merge(self, other: SendReport) -> None:
        for k in ("accepted", "duplicate", "rejected", "gave_up", "retries", "samples"):
            setattr(self, k, getattr(self, k) + getattr(other, k))
        self.rejections += other.rejections
        self.gave_up_seqs += other.gave_up_seqs
        self.acked_seqs += other.acked_seqs


def encode_packet(
    pkt: dict[str, Any], encoding: Literal["json", "msgpack"] = "msgpack", compress: bool = False
) -> tuple[bytes, dict[str, str]]:
    """Serialise a packet; msgpack sends t/v arrays as float64 little-endian binaries (compact, exact)."""
    if encoding == "json":
        body = orjson.dumps(pkt, option=orjson.OPT_SERIALIZE_NUMPY)
        headers = {"Content-Type": "application/json"}
    else:

        def _bin(col: dict[str, Any]) -> dict[str, bytes]:
            return {k: np.asarray(col[k], dtype="<f8").tobytes() for k in ("t", "v")}

        doc = dict(pkt)
        if "signals" in doc:
            doc["signals"] = {n: _bin(c) for n, c in doc["signals"].items()}
        body = msgpack.packb(doc, use_bin_type=True)
        headers = {"Content-Type": "application/msgpack"}
    if compress:
        body = gzip_mod.compress(body, compresslevel=1)
        headers["Content-Encoding"] = "gzip"
    return body, headers


class LoggerClient:
    """Posts packets for one device key to ``base_url`` with retries."""

    def __init__(
        self,
        base_url: str,
        device_key: str,
        *,
        max_retries: int = 8,
        backoff_s: float = 0.25,
        max_backoff_s: float = 10.0,
        timeout_s: float = 30.0,
        encoding: Literal["json", "msgpack"] = "msgpack",
        compress: bool = False,
        client: httpx.Client | None = None,
        on_retry: Callable[[int, str, float], None] | None = None,
    ) -> None:
        """``on_retry(seq, reason, wait_s)`` is told of every retry (the replay's progress line shows them)."""
        self.url = base_url.rstrip("/") + "/v1/ingest/packets"
        self.key = device_key
        self.max_retries, self.backoff_s, self.max_backoff_s = max_retries, backoff_s, max_backoff_s
        self.encoding, self.compress = encoding, compress
        self._client = client or httpx.Client(timeout=timeout_s)
        self._own = client is None
        self.on_retry = on_retry

    def close(self) -> None:
        if self._own:
            self._client.close()

    def __enter__(self) -> LoggerClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(
        self, pkt: dict[str, Any], report: SendReport | None = None, body: tuple[bytes, dict[str, str]] | None = None
    ) -> SendReport:
        """Send one packet until it is acknowledged, rejected, or the retries run out."""
        report = report or SendReport()
        data, headers = body or encode_packet(pkt, self.encoding, self.compress)
        headers = {**headers, "X-Device-Key": self.key}
        delay = self.backoff_s
        for attempt in range(self.max_retries + 1):
            retry_after: float | None = None
            try:
                r = self._client.post(self.url, content=data, headers=headers)
            except httpx.TransportError as exc:
                r = None
                report.last_error = f"{type(exc).__name__}: {str(exc).strip() or 'no reply'}"
            if r is not None and r.status_code in (200, 201):
                j = r.json()
                if j["status"] == "duplicate":
                    report.duplicate += 1
                else:
                    report.accepted += 1
                    report.samples += int(j["samples"])
                report.acked_seqs.append(int(pkt["seq"]))
                report.last_trip_ids = list(j.get("trip_ids", []))
                return report
            if r is not None and r.status_code < 500 and r.status_code != 429:
                report.rejected += 1
                try:
                    detail = r.json()
                except ValueError:
                    detail = {"message": r.text[:200]}
                report.rejections.append({"seq": pkt.get("seq"), "status": r.status_code, **detail})
                return report
            if r is not None:
                report.last_error = f"HTTP {r.status_code}"
            if r is not None and "retry-after" in r.headers:
                try:
                    retry_after = float(r.headers["retry-after"])
                except ValueError:
                    retry_after = None
            if attempt == self.max_retries:
                break
            report.retries += 1
            wait = min(self.max_backoff_s, retry_after if retry_after is not None else delay)
            if self.on_retry is not None:
                self.on_retry(int(pkt["seq"]), report.last_error or "?", wait)
            time.sleep(wait)
            delay = min(self.max_backoff_s, delay * 2)
        report.gave_up += 1
        report.gave_up_seqs.append(int(pkt["seq"]))
        return report

    def send_all(self, packets: Iterable[dict[str, Any]]) -> SendReport:
        report = SendReport()
        for pkt in packets:
            self.send(pkt, report)
        return report
