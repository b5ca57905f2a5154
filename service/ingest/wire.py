"""Decoding and validating logger packets (the wire format is documented in ``pipelines/packets.py``).

Everything a client sends passes through :func:`decode_body` (content type, gzip, size limits) and
:func:`parse_packet` (structure, signal names, lengths, finiteness, time order, plausibility, physical
range). Both raise :class:`~service.errors.HaulwiseError` subclasses whose details name the signal,
the index and the reason, so a rejected packet is explained and nothing of it is stored.
"""

from __future__ import annotations

import hashlib
import math
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np
import numpy.typing as npt
import orjson

from pipelines.signals import SIGNALS
from service.errors import BadRequest, InvalidPacket, PayloadTooLarge, UnsupportedMediaType

JSON_TYPES = frozenset({"application/json"})
MSGPACK_TYPES = frozenset({"application/msgpack", "application/x-msgpack", "application/vnd.msgpack"})
MAX_DETAILS = 20
TOP_LEVEL_KEYS = frozenset({"seq", "sent_at", "truck", "ignition", "signals", "can_frames"})
MAX_SEQ = 2**63 - 1


@dataclass(frozen=True)
class ParsedPacket:
    """A validated packet: per-signal float64 arrays in wire units, ignition events, raw CAN frames."""

    seq: int
    signals: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]
    ignition: list[tuple[float, bool]] = field(default_factory=list)
    can_frames: Any = None  # pipelines.can.Frames of the valid raw frames, time-ordered as sent
    can_rejects: list[dict[str, Any]] = field(default_factory=list)  # frames dropped, with reasons
    sent_at: float | None = None
    truck: str | None = None  # optional registration the logger believes it is installed in

    @property
    def n_samples(self) -> int:
        return sum(int(t.shape[0]) for t, _ in self.signals.values())

    @property
    def time_range(self) -> tuple[float, float]:
        lo, hi = math.inf, -math.inf
        for t, _ in self.signals.values():
            if t.shape[0]:
                lo, hi = min(lo, float(t[0])), max(hi, float(t[-1]))
        for t, _on in self.ignition:
            lo, hi = min(lo, t), max(hi, t)
        if self.can_frames is not None and len(self.can_frames):
            lo = min(lo, float(np.min(self.can_frames.t_s)))
            hi = max(hi, float(np.max(self.can_frames.t_s)))
        return lo, hi

    def content_hash(self) -> str:
        """SHA-256 of the packet's content (not of its encoding, not of ``sent_at``), so a retried packet
        is recognised whether it was re-sent as JSON, msgpack or gzip."""
        h = hashlib.sha256()
        h.update(struct.pack("<q", self.seq))
        for name in sorted(self.signals):
            t, v = self.signals[name]
            h.update(name.encode())
            h.update(struct.pack("<q", t.shape[0]))
            h.update(t.astype("<f8").tobytes())
            h.update(v.astype("<f8").tobytes())
        for t, on in sorted(self.ignition):
            h.update(struct.pack("<d?", t, on))
        if self.can_frames is not None:
            f = self.can_frames
            h.update(b"can")
            for arr, dt in ((f.t_s, "<f8"), (f.can_id, "<u4"), (f.dlc, "u1"), (f.data, "u1")):
                h.update(np.ascontiguousarray(arr, dt).tobytes())
            h.update(str(len(self.can_rejects)).encode())
        return h.hexdigest()


def _media_type(content_type: str | None) -> str:
    return (content_type or "").split(";", 1)[0].strip().lower()


def gunzip_limited(body: bytes, limit: int) -> bytes:
    """Decompress a gzip body, refusing (413) once the output would exceed ``limit`` bytes."""
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        out = d.decompress(body, limit + 1)
    except zlib.error as exc:
        raise BadRequest(f"body: invalid gzip data ({exc})") from None
    if len(out) > limit or d.unconsumed_tail:
        raise PayloadTooLarge(f"body: decompressed size exceeds the limit of {limit} bytes")
    if not d.eof:
        raise BadRequest("body: truncated gzip data")
    return out


def decode_body(
    body: bytes, content_type: str | None, content_encoding: str | None, *, max_decompressed_bytes: int
) -> Any:
    """Bytes on the wire → a Python object (JSON or msgpack, optionally gzip-compressed)."""
    media = _media_type(content_type)
    if media not in JSON_TYPES | MSGPACK_TYPES:
        raise UnsupportedMediaType(
            f"Content-Type {content_type!r} is not supported; use application/json or application/msgpack"
        )
    enc = (content_encoding or "identity").strip().lower()
    if enc == "gzip":
        body = gunzip_limited(body, max_decompressed_bytes)
    elif enc != "identity":
        raise UnsupportedMediaType(f"Content-Encoding {content_encoding!r} is not supported; use gzip or none")
    if len(body) > max_decompressed_bytes:
        raise PayloadTooLarge(f"body: size exceeds the limit of {max_decompressed_bytes} bytes")
    if not body:
        raise InvalidPacket("body: empty packet")
    try:
        if media in JSON_TYPES:
            return orjson.loads(body)
        return msgpack.unpackb(body, raw=False, strict_map_key=True)
    except (
        orjson.JSONDecodeError,
        ValueError,
        msgpack.ExtraData,
        msgpack.FormatError,
        msgpack.StackError,
        TypeError,
    ) as exc:
        kind = "JSON" if media in JSON_TYPES else "msgpack"
        raise BadRequest(f"body: malformed {kind} ({exc})") from None


class _Problems:
    """Collects per-item validation problems and raises them together."""

    def __init__(self) -> None:
        self.items: list[dict[str, Any]] = []

    def add(self, reason: str, **where: Any) -> None:
        if len(self.items) < MAX_DETAILS:
            self.items.append({**where, "reason": reason})

    def raise_if_any(self) -> None:
        if self.items:
            first = self.items[0]
            where = ", ".join(f"{k}={v!r}" for k, v in first.items() if k != "reason")
            more = f" (and {len(self.items) - 1} more)" if len(self.items) > 1 else ""
            raise InvalidPacket(f"invalid packet: {where}: {first['reason']}{more}", details=self.items)


def _as_float_array(x: Any, problems: _Problems, **where: Any) -> npt.NDArray[np.float64] | None:
    """A JSON/msgpack list of numbers, or a msgpack bin of little-endian float64, as an array."""
    if isinstance(x, bytes | bytearray):
        if len(x) % 8:
            problems.add(f"binary array length {len(x)} is not a multiple of 8 (float64)", **where)
            return None
        return np.frombuffer(x, dtype="<f8").astype(np.float64)
    if not isinstance(x, list):
        problems.add(f"expected an array of numbers, got {type(x).__name__}", **where)
        return None
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        for i, item in enumerate(x):
            if isinstance(item, bool) or not isinstance(item, int | float):
                problems.add(f"expected a number, got {type(item).__name__} {item!r:.40}", index=i, **where)
                break
        return None
    if arr.ndim != 1:
        problems.add("expected a flat array of numbers", **where)
        return None
    return arr


def _first(mask: npt.NDArray[np.bool_]) -> int:
    return int(np.argmax(mask))


def parse_packet(
    obj: Any, *, now_s: float, future_tolerance_s: float, earliest_s: float, max_samples: int
) -> ParsedPacket:
    """Validate a decoded packet; raise :class:`InvalidPacket` listing every problem found."""
    p = _Problems()
    if not isinstance(obj, dict):
        raise InvalidPacket(f"packet: expected a JSON/msgpack object, got {type(obj).__name__}")
    unknown = sorted(str(k) for k in obj if k not in TOP_LEVEL_KEYS)
    if unknown:
        raise InvalidPacket(
            f"packet: unknown field(s) {unknown}; expected {sorted(TOP_LEVEL_KEYS)}",
            details=[{"field": k, "reason": "unknown field"} for k in unknown],
        )
    seq = obj.get("seq")
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= MAX_SEQ:
        raise InvalidPacket(
            f"seq: expected an integer in 0..2^63-1, got {seq!r:.40}",
            details=[{"field": "seq", "reason": "expected a non-negative integer"}],
        )
    sent_at = obj.get("sent_at")
    if sent_at is not None and (
        isinstance(sent_at, bool) or not isinstance(sent_at, int | float) or not math.isfinite(sent_at)
    ):
        p.add("expected a finite number of epoch seconds", field="sent_at")
    truck = obj.get("truck")
    if truck is not None and not isinstance(truck, str):
        p.add("expected the truck's registration as a string", field="truck")
        truck = None
    t_max = now_s + future_tolerance_s

    signals: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = {}
    raw_signals = obj.get("signals", {})
    if not isinstance(raw_signals, dict):
        raise InvalidPacket("signals: expected an object mapping signal name to {t, v}")
    total = 0
    for name, col in raw_signals.items():
        if name not in SIGNALS or name == "ignition":
            hint = " (send ignition as the 'ignition' event list)" if name == "ignition" else ""
            p.add(f"unknown signal name{hint}; see thesis Table 2-1 / pipelines.signals", signal=name)
            continue
        if not isinstance(col, dict) or set(col) != {"t", "v"}:
            p.add("expected an object with exactly the arrays 't' and 'v'", signal=name)
            continue
        t = _as_float_array(col["t"], p, signal=name, field="t")
        v = _as_float_array(col["v"], p, signal=name, field="v")
        if t is None or v is None:
            continue
        if t.shape != v.shape:
            p.add(f"arrays of unequal length: t has {t.shape[0]}, v has {v.shape[0]}", signal=name)
            continue
        if t.shape[0] == 0:
            continue
        total += int(t.shape[0])
        spec = SIGNALS[name]
        bad = ~np.isfinite(t)
        if bad.any():
            p.add("non-finite timestamp", signal=name, field="t", index=_first(bad))
            continue
        bad = ~np.isfinite(v)
        if bad.any():
            p.add("non-finite value", signal=name, field="v", index=_first(bad))
            continue
        back = np.diff(t) < 0
        if back.any():
            i = _first(back) + 1
            p.add(
                f"timestamp goes backwards ({float(t[i])!r} after {float(t[i - 1])!r})", signal=name, field="t", index=i
            )
            continue
        if t[-1] > t_max:
            i = _first(t > t_max)
            p.add(
                f"timestamp {float(t[i])!r} lies more than {future_tolerance_s:g} s in the future",
                signal=name,
                field="t",
                index=i,
            )
            continue
        if t[0] < earliest_s:
            p.add(
                f"timestamp {float(t[0])!r} is implausibly early (before {earliest_s:g})",
                signal=name,
                field="t",
                index=0,
            )
            continue
        out = (v < spec.lo) | (v > spec.hi)
        if out.any():
            i = _first(out)
            p.add(
                f"value {float(v[i])!r} outside the physical range [{spec.lo:g}, {spec.hi:g}] {spec.wire_unit}",
                signal=name,
                field="v",
                index=i,
            )
            continue
        signals[name] = (t, v)

    ignition: list[tuple[float, bool]] = []
    raw_ign = obj.get("ignition", [])
    if not isinstance(raw_ign, list):
        p.add("expected a list of {t, on} events", field="ignition")
        raw_ign = []
    for i, ev in enumerate(raw_ign):
        if (
            not isinstance(ev, dict)
            or set(ev) != {"t", "on"}
            or not isinstance(ev["on"], bool)
            or isinstance(ev["t"], bool)
            or not isinstance(ev["t"], int | float)
        ):
            p.add('expected {"t": epoch seconds, "on": true|false}', field="ignition", index=i)
            continue
        t = float(ev["t"])
        if not math.isfinite(t) or t > t_max or t < earliest_s:
            p.add(f"implausible event time {t!r}", field="ignition", index=i)
            continue
        ignition.append((t, ev["on"]))

    can_frames, can_rejects = None, []
    if obj.get("can_frames") is not None:
        parsed = parse_can_frames(obj["can_frames"], p, t_max=t_max, earliest_s=earliest_s)
        if parsed is not None:
            can_frames, can_rejects = parsed
            total += len(can_frames)

    p.raise_if_any()
    if total == 0 and not ignition:
        raise InvalidPacket(
            "packet: empty packet (no samples, no ignition events, no CAN frames)",
            details=[{"field": "signals", "reason": "empty packet"}],
        )
    if total > max_samples:
        raise PayloadTooLarge(f"packet: {total} samples exceed the limit of {max_samples} per packet")
    return ParsedPacket(
        seq=seq,
        signals=signals,
        ignition=sorted(ignition),
        can_frames=can_frames,
        can_rejects=can_rejects,
        sent_at=float(sent_at) if sent_at is not None else None,
        truck=truck,
    )


def parse_can_frames(
    obj: Any, p: _Problems, *, t_max: float, earliest_s: float
) -> tuple[Any, list[dict[str, Any]]] | None:
    """The ``can_frames`` columns (issue 11) as a :class:`pipelines.can.Frames` batch plus per-frame rejects.

    A structurally wrong object rejects the packet; individual bad frames (DLC > 8, malformed
    identifier, bad hex, implausible time) are dropped and counted, and every valid frame is kept.
    """
    from pipelines.can.frames import WireFormatError, frames_from_wire

    try:
        frames, rejects = frames_from_wire(obj)
    except WireFormatError as exc:
        p.add(str(exc), field="can_frames")
        return None
    bad = (frames.t_s > t_max) | (frames.t_s < earliest_s)
    if bad.any():
        idx = np.flatnonzero(bad)
        rejects = [*rejects, *({"index": int(i), "field": "t", "reason": "implausible timestamp"} for i in idx[:20])]
        frames = frames.take(np.flatnonzero(~bad))
    return frames, rejects
