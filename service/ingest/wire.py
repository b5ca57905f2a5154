"""Decoding and validating logger packets (the wire format is documented in ``pipelines/packets.py``).

Everything a client sends passes through :func:`decode_body` (content type, gzip, size and memory
limits) and :func:`parse_packet` (structure, signal names, strict number types, lengths, finiteness,
time order, plausibility, physical range). Both raise :class:`~service.errors.HaulwiseError`
subclasses whose details name the signal, the index and the reason, so a rejected packet is
explained and nothing of it is stored.

Memory is bounded *before* anything is materialised: gzip is inflated in chunks and stops at the
decompressed-size limit; a JSON body's values and objects are counted with two byte scans (a value
needs a comma, an object a brace), a msgpack body's with a skim over its headers
(:func:`msgpack_counts`, vectorised over runs of same-typed numbers). A packet over budget is a 413
naming the limit, at the cost of a scan of its bytes. Validation is vectorised over all of a
packet's samples at once; the per-signal loop runs only to explain a rejection.
"""

from __future__ import annotations

import functools
import math
import zlib
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np
import numpy.typing as npt
import orjson

from pipelines.signals import SIGNALS
from service.errors import BadRequest, InvalidPacket, PayloadTooLarge, UnsupportedMediaType
from service.ingest.schemas import Columns, ParsedPacket

__all__ = ["DecodeLimits", "ParsedPacket", "decode_body", "gunzip_limited", "msgpack_counts", "parse_packet"]

JSON_TYPES = frozenset({"application/json"})
MSGPACK_TYPES = frozenset({"application/msgpack", "application/x-msgpack", "application/vnd.msgpack"})
MAX_DETAILS = 20
TOP_LEVEL_KEYS = frozenset({"seq", "sent_at", "truck", "ignition", "signals", "can_frames"})
MAX_SEQ = 2**63 - 1
#: objects (maps) a packet may hold: the packet, ``signals``, one per signal, ``can_frames`` and the
#: ignition events — far more than any logger sends, far fewer than a hostile body of 100 k keys
MAX_OBJECTS = 4096
#: entries a single object may hold (the largest legitimate one is ``signals``)
MAX_OBJECT_ENTRIES = max(len(SIGNALS), len(TOP_LEVEL_KEYS)) + 16
MAX_DEPTH = 16
GUNZIP_CHUNK = 1 << 18
_NUMBER_TYPES = (float, int)
_TV = frozenset({"t", "v"})


@dataclass(frozen=True)
class DecodeLimits:
    """Per-request decode budget: decompressed bytes, values (numbers, strings, …) and objects."""

    max_decompressed_bytes: int
    max_values: int = 1_000_000
    max_objects: int = MAX_OBJECTS


def values_budget(max_samples_per_packet: int) -> int:
    """Values a packet of ``max_samples_per_packet`` samples may need: 2 per sample, 3 per CAN frame."""
    return 3 * max_samples_per_packet + 4096


def _media_type(content_type: str | None) -> str:
    return (content_type or "").split(";", 1)[0].strip().lower()


def _too_many(what: str, n: int, limit: int, setting: str) -> PayloadTooLarge:
    counted = f"{n} counted before decoding; " if n >= 0 else ""
    return PayloadTooLarge(
        f"packet: more than {limit} {what} ({counted}limit: {setting})",
        details=[{"field": "body", "reason": f"more than {limit} {what}", "limit": setting}],
    )


class _JsonBudget:
    """Counts a JSON body's commas (≥ values − 1) and opening braces (= objects) as bytes arrive."""

    def __init__(self, limits: DecodeLimits) -> None:
        self.limits, self.values, self.objects = limits, 0, 0

    def feed(self, chunk: bytes) -> None:
        self.values += chunk.count(b",")
        self.objects += chunk.count(b"{")
        if self.values > self.limits.max_values:
            raise _too_many("values", self.values, self.limits.max_values, "HAULWISE_MAX_SAMPLES_PER_PACKET")
        if self.objects > self.limits.max_objects:
            raise _too_many("objects", self.objects, self.limits.max_objects, f"{MAX_OBJECTS} per packet")


def gunzip_limited(body: bytes, limit: int, budget: _JsonBudget | None = None) -> bytes:
    """Inflate a gzip body chunk by chunk, refusing (413) once the output would exceed ``limit`` bytes
    (or, for JSON, once ``budget`` counts too many values): memory never exceeds the limit."""
    d = zlib.decompressobj(16 + zlib.MAX_WBITS)
    out = bytearray()
    data = body
    try:
        while True:
            chunk = d.decompress(data, GUNZIP_CHUNK)
            data = d.unconsumed_tail
            if budget is not None and chunk:
                budget.feed(chunk)
            out += chunk
            if len(out) > limit:
                raise PayloadTooLarge(f"body: decompressed size exceeds the limit of {limit} bytes")
            if d.eof or (not chunk and not data):
                break
    except zlib.error as exc:
        raise BadRequest(f"body: invalid gzip data ({exc})") from None
    if not d.eof:
        raise BadRequest("body: truncated gzip data")
    return bytes(out)


def decode_body(
    body: bytes,
    content_type: str | None,
    content_encoding: str | None,
    *,
    max_decompressed_bytes: int,
    max_values: int = 1_000_000,
    max_objects: int = MAX_OBJECTS,
) -> Any:
    """Bytes on the wire → a Python object (JSON or msgpack, optionally gzip-compressed), within budget."""
    limits = DecodeLimits(max_decompressed_bytes, max_values, max_objects)
    media = _media_type(content_type)
    if media not in JSON_TYPES | MSGPACK_TYPES:
        raise UnsupportedMediaType(
            f"Content-Type {content_type!r} is not supported; use application/json or application/msgpack"
        )
    is_json = media in JSON_TYPES
    budget = _JsonBudget(limits) if is_json else None
    enc = (content_encoding or "identity").strip().lower()
    if enc == "gzip":
        body = gunzip_limited(body, max_decompressed_bytes, budget)
    elif enc != "identity":
        raise UnsupportedMediaType(f"Content-Encoding {content_encoding!r} is not supported; use gzip or none")
    elif len(body) > max_decompressed_bytes:
        raise PayloadTooLarge(f"body: size exceeds the limit of {max_decompressed_bytes} bytes")
    elif budget is not None:
        budget.feed(body)
    if not body:
        raise InvalidPacket("body: empty packet")
    if is_json:
        try:
            return orjson.loads(body)
        except orjson.JSONDecodeError as exc:
            raise BadRequest(f"body: malformed JSON ({exc})") from None
    if len(body) > limits.max_values:  # every value takes a byte: a smaller body cannot exceed the budget
        msgpack_counts(body, limits)
    try:
        return msgpack.unpackb(body, raw=False, strict_map_key=True, max_map_len=MAX_OBJECT_ENTRIES)
    except ValueError as exc:
        if "max_map_len" in str(exc):
            raise _too_many("entries in one object", -1, MAX_OBJECT_ENTRIES, "the known signals") from None
        raise BadRequest(f"body: malformed msgpack ({exc})") from None
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, TypeError) as exc:
        raise BadRequest(f"body: malformed msgpack ({exc})") from None


# ------------------------------------------------------------------------------------ msgpack skim

# fixed-size scalars: tag → total size in bytes
_FIXED = {0xC0: 1, 0xC2: 1, 0xC3: 1, 0xCA: 5, 0xCB: 9, 0xCC: 2, 0xCD: 3, 0xCE: 5, 0xCF: 9}
_FIXED.update({0xD0: 2, 0xD1: 3, 0xD2: 5, 0xD3: 9})
# str/bin with a length field: tag → bytes of the length field
_SIZED = {0xD9: 1, 0xDA: 2, 0xDB: 4, 0xC4: 1, 0xC5: 2, 0xC6: 4}


def _malformed(reason: str) -> BadRequest:
    return BadRequest(f"body: malformed msgpack ({reason})")


def msgpack_counts(buf: bytes, limits: DecodeLimits) -> tuple[int, int]:
    """Values and objects in a msgpack document, counted from its headers without building it.

    Raises 413 (:class:`PayloadTooLarge`) as soon as either exceeds ``limits`` or an object has more
    than :data:`MAX_OBJECT_ENTRIES` entries, 400 for truncated, over-deep or extension-typed data.
    An array of same-typed numbers (float64, float32, small ints) is skipped in one vectorised step.
    """
    n = len(buf)
    arr = np.frombuffer(buf, np.uint8)
    pos, values, objects = 0, 0, 0
    stack = [1]
    while stack:
        if stack[-1] == 0:
            stack.pop()
            continue
        stack[-1] -= 1
        if pos >= n:
            raise _malformed("truncated")
        b = buf[pos]
        if b <= 0x7F or b >= 0xE0:
            pos += 1
            continue
        if 0xA0 <= b <= 0xBF:
            pos += 1 + (b & 0x1F)
            continue
        size = _FIXED.get(b)
        if size is not None:
            pos += size
            continue
        width = _SIZED.get(b)
        if width is not None:
            if pos + 1 + width > n:
                raise _malformed("truncated")
            pos += 1 + width + int.from_bytes(buf[pos + 1 : pos + 1 + width], "big")
            continue
        if 0x90 <= b <= 0x9F or b in (0xDC, 0xDD):
            width = 0 if b <= 0x9F else (2 if b == 0xDC else 4)
            length = (b & 0x0F) if width == 0 else int.from_bytes(buf[pos + 1 : pos + 1 + width], "big")
            pos += 1 + width
            values += length
            if values > limits.max_values:
                raise _too_many("values", values, limits.max_values, "HAULWISE_MAX_SAMPLES_PER_PACKET")
            step = _uniform_run(arr, pos, length)
            if step:
                pos += step
                continue
        elif 0x80 <= b <= 0x8F or b in (0xDE, 0xDF):
            width = 0 if b <= 0x8F else (2 if b == 0xDE else 4)
            entries = (b & 0x0F) if width == 0 else int.from_bytes(buf[pos + 1 : pos + 1 + width], "big")
            pos += 1 + width
            objects += 1
            if entries > MAX_OBJECT_ENTRIES:
                raise _too_many("entries in one object", entries, MAX_OBJECT_ENTRIES, "the known signals")
            if objects > limits.max_objects:
                raise _too_many("objects", objects, limits.max_objects, f"{MAX_OBJECTS} per packet")
            length = 2 * entries
            values += entries
            if values > limits.max_values:
                raise _too_many("values", values, limits.max_values, "HAULWISE_MAX_SAMPLES_PER_PACKET")
        else:
            raise _malformed(f"unsupported type byte 0x{b:02x} at offset {pos}")
        if len(stack) > MAX_DEPTH:
            raise _malformed(f"nested deeper than {MAX_DEPTH} levels")
        stack.append(length)
    if pos > n:
        raise _malformed("truncated")
    if pos < n:
        raise _malformed(f"extra data after the document at offset {pos}")
    return values, objects


def _uniform_run(arr: npt.NDArray[np.uint8], pos: int, length: int) -> int:
    """Bytes taken by ``length`` array elements at ``pos`` if they all have one fixed-size number type
    (float64, float32 or positive fixint), else 0."""
    if length < 8:
        return 0
    tag = int(arr[pos]) if pos < arr.size else -1
    size = 9 if tag == 0xCB else 5 if tag == 0xCA else 1 if 0 <= tag <= 0x7F else 0
    if not size or pos + size * length > arr.size:
        return 0
    tags = arr[pos : pos + size * length : size]
    ok = bool(np.all(tags == tag)) if size > 1 else bool(np.all(tags <= 0x7F))
    return size * length if ok else 0


# ------------------------------------------------------------------------------------------ validation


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
            where = ", ".join(f"{k}={v!r:.80}" for k, v in first.items() if k != "reason")
            more = f" (and {len(self.items) - 1} more)" if len(self.items) > 1 else ""
            raise InvalidPacket(f"invalid packet: {where}: {first['reason']}{more}", details=self.items)


def _type_name(x: Any) -> str:
    if x is None:
        return "null"
    return "string" if isinstance(x, str) else "boolean" if isinstance(x, bool) else type(x).__name__


def _as_float_array(x: Any, problems: _Problems, **where: Any) -> npt.NDArray[np.float64] | None:
    """A list of numbers (ints or floats — never booleans, strings or nulls), or a msgpack bin of
    little-endian float64, as a float64 array (a bin is viewed, not copied)."""
    if isinstance(x, bytes | bytearray):
        if len(x) % 8:
            problems.add(f"binary array length {len(x)} is not a multiple of 8 (float64)", **where)
            return None
        return np.frombuffer(x, dtype="<f8")
    if not isinstance(x, list):
        problems.add(f"expected an array of numbers, got {_type_name(x)}", **where)
        return None
    if not set(map(type, x)) <= {float, int}:
        i, item = next((i, e) for i, e in enumerate(x) if type(e) not in _NUMBER_TYPES)
        problems.add(f"expected a number, got {_type_name(item)} {item!r:.40}", index=i, **where)
        return None
    return np.array(x, dtype=np.float64)


def _check_column(
    name: str, t: npt.NDArray[np.float64], v: npt.NDArray[np.float64], p: _Problems, **lim: float
) -> None:
    """Explain why one signal's column failed the vectorised checks (first failing check only)."""
    spec = SIGNALS[name]
    t_max, earliest_s, future_tolerance_s = lim["t_max"], lim["earliest_s"], lim["future_tolerance_s"]
    bad = ~np.isfinite(t)
    if bad.any():
        p.add("non-finite timestamp", signal=name, field="t", index=_first(bad))
        return
    bad = ~np.isfinite(v)
    if bad.any():
        p.add("non-finite value", signal=name, field="v", index=_first(bad))
        return
    back = np.diff(t) < 0
    if back.any():
        i = _first(back) + 1
        p.add(f"timestamp goes backwards ({float(t[i])!r} after {float(t[i - 1])!r})", signal=name, field="t", index=i)
        return
    if t[-1] > t_max:
        i = _first(t > t_max)
        p.add(
            f"timestamp {float(t[i])!r} lies more than {future_tolerance_s:g} s in the future",
            signal=name,
            field="t",
            index=i,
        )
        return
    if t[0] < earliest_s:
        p.add(
            f"timestamp {float(t[0])!r} is implausibly early (before {earliest_s:g})", signal=name, field="t", index=0
        )
        return
    out = (v < spec.lo) | (v > spec.hi)
    if out.any():
        i = _first(out)
        p.add(
            f"value {float(v[i])!r} outside the physical range [{spec.lo:g}, {spec.hi:g}] {spec.wire_unit}",
            signal=name,
            field="v",
            index=i,
        )


def _first(mask: npt.NDArray[np.bool_]) -> int:
    return int(np.argmax(mask))


@functools.lru_cache(maxsize=256)
def _ranges(names: tuple[str, ...]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    return (
        np.array([SIGNALS[n].lo for n in names], dtype=np.float64),
        np.array([SIGNALS[n].hi for n in names], dtype=np.float64),
    )


def _columns_valid(
    names: list[str],
    t_all: npt.NDArray[np.float64],
    v_all: npt.NDArray[np.float64],
    starts: npt.NDArray[np.intp],
    *,
    t_max: float,
    earliest_s: float,
) -> bool:
    """All checks of every column at once, over the concatenated samples (column k starts at
    ``starts[k]``; no column is empty). NaN fails every comparison, so it fails the range checks."""
    if not names:
        return True
    lo, hi = _ranges(tuple(names))
    if not (np.minimum.reduceat(v_all, starts) >= lo).all() or not (np.maximum.reduceat(v_all, starts) <= hi).all():
        return False
    if not (t_all.min() >= earliest_s and t_all.max() <= t_max):
        return False
    d = np.diff(t_all)
    d[starts[1:] - 1] = 0.0  # the step from one column to the next does not count
    return not bool((d < 0).any())


def parse_packet(
    obj: Any, *, now_s: float, future_tolerance_s: float, earliest_s: float, max_samples: int
) -> ParsedPacket:
    """Validate a decoded packet; raise :class:`InvalidPacket` listing every problem found."""
    p = _Problems()
    if not isinstance(obj, dict):
        raise InvalidPacket(f"packet: expected a JSON/msgpack object, got {_type_name(obj)}")
    unknown = sorted(str(k) for k in obj if k not in TOP_LEVEL_KEYS)
    if unknown:
        raise InvalidPacket(
            f"packet: unknown field(s) {[u[:40] for u in unknown[:MAX_DETAILS]]}; expected {sorted(TOP_LEVEL_KEYS)}",
            details=[{"field": k[:80], "reason": "unknown field"} for k in unknown[:MAX_DETAILS]],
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

    raw_signals = obj.get("signals", {})
    if not isinstance(raw_signals, dict):
        raise InvalidPacket("signals: expected an object mapping signal name to {t, v}")
    for name in [k for k in raw_signals if k not in SIGNALS or k == "ignition"]:
        hint = " (send ignition as the 'ignition' event list)" if name == "ignition" else ""
        p.add(f"unknown signal name{hint}; see thesis Table 2-1 / pipelines.signals", signal=str(name)[:80])
    names: list[str] = []
    t_parts: list[Any] = []
    v_parts: list[Any] = []
    for name, col in raw_signals.items():
        if name not in SIGNALS or name == "ignition":
            continue
        if type(col) is not dict or col.keys() != _TV:
            p.add("expected an object with exactly the arrays 't' and 'v'", signal=name)
            continue
        t_raw, v_raw = col["t"], col["v"]
        if type(t_raw) is bytes and type(v_raw) is bytes and len(t_raw) == len(v_raw) and not len(t_raw) % 8:
            if t_raw:  # the common case, float64 binaries: joined below without a copy per column
                names.append(name)
                t_parts.append(t_raw)
                v_parts.append(v_raw)
            continue
        t = _as_float_array(t_raw, p, signal=name, field="t")
        v = _as_float_array(v_raw, p, signal=name, field="v")
        if t is None or v is None:
            continue
        if t.shape != v.shape:
            p.add(f"arrays of unequal length: t has {t.shape[0]}, v has {v.shape[0]}", signal=name)
            continue
        if t.shape[0]:
            names.append(name)
            t_parts.append(t.astype("<f8").tobytes())
            v_parts.append(v.astype("<f8").tobytes())
    t_all = np.frombuffer(b"".join(t_parts), "<f8")
    v_all = np.frombuffer(b"".join(v_parts), "<f8")
    total = int(t_all.size)
    if total > max_samples:
        raise PayloadTooLarge(f"packet: {total} samples exceed the limit of {max_samples} per packet")
    ends = np.cumsum([len(b) // 8 for b in t_parts], dtype=np.intp)
    starts = ends - np.array([len(b) // 8 for b in t_parts], dtype=np.intp)
    signals: Columns = {
        n: (t_all[a:b], v_all[a:b]) for n, a, b in zip(names, starts.tolist(), ends.tolist(), strict=True)
    }
    if not _columns_valid(names, t_all, v_all, starts, t_max=t_max, earliest_s=earliest_s):
        lim = {"t_max": t_max, "earliest_s": earliest_s, "future_tolerance_s": future_tolerance_s}
        for name, (t, v) in signals.items():
            _check_column(name, t, v, p, **lim)

    ignition: list[tuple[float, bool]] = []
    raw_ign = obj.get("ignition", [])
    if not isinstance(raw_ign, list):
        p.add("expected a list of {t, on} events", field="ignition")
        raw_ign = []
    for i, ev in enumerate(raw_ign):
        if (
            not isinstance(ev, dict)
            or ev.keys() != {"t", "on"}
            or not isinstance(ev["on"], bool)
            or isinstance(ev["t"], bool)
            or not isinstance(ev["t"], int | float)
        ):
            p.add('expected {"t": epoch seconds, "on": true|false}', field="ignition", index=i)
            continue
        t_ev = float(ev["t"])
        if not math.isfinite(t_ev) or t_ev > t_max or t_ev < earliest_s:
            p.add(f"implausible event time {t_ev!r}", field="ignition", index=i)
            continue
        ignition.append((t_ev, ev["on"]))

    can_frames: Any = None
    can_rejects: list[dict[str, Any]] = []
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
