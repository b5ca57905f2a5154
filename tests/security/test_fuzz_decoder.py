"""Fuzzing the packet decoder: malformed JSON, msgpack and gzip — only HaulwiseError subclasses come out.

``decode_body`` and ``parse_packet`` see every byte a client sends. Whatever the bytes, they must either
return a value (``decode_body``) / a validated packet (``parse_packet``) or raise a
:class:`service.errors.HaulwiseError` with a 4xx status; any other exception would be a 500.
Strategies: random bytes; valid packets mutated (byte flips, truncation, insertion); structurally valid
documents with hostile values (wrong types, huge/NaN numbers, deep nesting, odd keys); gzip of any of
those, truncated gzip, and gzip bombs.
"""

from __future__ import annotations

import gzip
import math
import time
from typing import Any

import msgpack
import numpy as np
import orjson
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipelines.signals import SIGNALS
from service.errors import HaulwiseError
from service.ingest.wire import decode_body, parse_packet
from service.loggerclient import encode_packet
from tests.service.factories import make_packet

NOW = time.time()
LIMIT = 1 << 20
CTYPES = [
    "application/json",
    "application/msgpack",
    "application/x-msgpack",
    "text/plain",
    None,
    "",
    "application/json; charset=utf-8",
    "APPLICATION/MSGPACK",
]
ENCODINGS = [None, "gzip", "identity", "br", "GZIP", "deflate"]
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def run_decoder(body: bytes, ctype: str | None, enc: str | None) -> Any:
    """The endpoint's decode path; returns the packet, or the HaulwiseError raised (anything else fails)."""
    try:
        obj = decode_body(body, ctype, enc, max_decompressed_bytes=LIMIT)
        return parse_packet(obj, now_s=NOW, future_tolerance_s=300.0, earliest_s=946684800.0, max_samples=50_000)
    except HaulwiseError as exc:
        assert 400 <= exc.status < 500, (exc.status, exc.message)
        assert exc.message and isinstance(exc.to_dict()["error"], str)
        orjson.dumps(exc.to_dict())  # the error document itself is serialisable
        return exc


def valid_body(seed: int, encoding: str) -> bytes:
    pkt = make_packet(
        seed,
        NOW - 3600,
        np.random.default_rng(seed),
        seconds=1.0,
        signals=("wheel_speed", "engine_speed", "brake_switch"),
        ignition_on=seed % 2 == 0,
    )
    return encode_packet(pkt, encoding)[0]  # type: ignore[arg-type]


scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.binary(max_size=24),
)
hostile = st.recursive(
    scalars,
    lambda kids: st.one_of(st.lists(kids, max_size=5), st.dictionaries(st.text(max_size=12), kids, max_size=5)),
    max_leaves=30,
)
signal_names = st.one_of(st.sampled_from(sorted(SIGNALS)), st.text(max_size=16))
columns = st.dictionaries(
    st.sampled_from(["t", "v", "x"]),
    st.one_of(st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=8), st.binary(max_size=40), hostile),
    max_size=3,
)
packets = st.fixed_dictionaries(
    {"seq": st.one_of(st.integers(min_value=-5, max_value=2**64), hostile)},
    optional={
        "signals": st.one_of(st.dictionaries(signal_names, columns, max_size=4), hostile),
        "ignition": st.one_of(st.lists(st.fixed_dictionaries({"t": scalars, "on": scalars}), max_size=3), hostile),
        "sent_at": scalars,
        "truck": scalars,
        "can_frames": st.one_of(st.fixed_dictionaries({"t": hostile, "id": hostile, "data": hostile}), hostile),
        "extra": hostile,
    },
)


@FUZZ
@given(body=st.binary(max_size=512), ctype=st.sampled_from(CTYPES), enc=st.sampled_from(ENCODINGS))
def test_random_bytes(body: bytes, ctype: str | None, enc: str | None) -> None:
    run_decoder(body, ctype, enc)


@FUZZ
@given(
    seed=st.integers(0, 50),
    encoding=st.sampled_from(["json", "msgpack"]),
    gz=st.booleans(),
    cuts=st.lists(
        st.tuples(st.integers(0, 10**6), st.integers(0, 255), st.sampled_from(["flip", "del", "ins"])),
        min_size=1,
        max_size=6,
    ),
    truncate=st.one_of(st.none(), st.integers(0, 10**6)),
)
def test_mutated_valid_packets(
    seed: int, encoding: str, gz: bool, cuts: list[tuple[int, int, str]], truncate: int | None
) -> None:
    body = bytearray(valid_body(seed, encoding))
    for pos, byte, op in cuts:
        i = pos % max(1, len(body))
        if op == "flip" and body:
            body[i] ^= byte or 1
        elif op == "del" and body:
            del body[i]
        else:
            body.insert(i, byte)
    data = bytes(body)
    if gz:
        data = gzip.compress(data)
    if truncate is not None:
        data = data[: truncate % (len(data) + 1)]
    ctype = "application/json" if encoding == "json" else "application/msgpack"
    run_decoder(data, ctype, "gzip" if gz else None)


@FUZZ
@given(doc=packets, as_json=st.booleans(), gz=st.booleans())
def test_hostile_documents(doc: dict[str, Any], as_json: bool, gz: bool) -> None:
    if as_json:
        try:
            body = orjson.dumps(doc, default=lambda o: o.hex() if isinstance(o, bytes) else str(o))
        except (TypeError, orjson.JSONEncodeError):  # NaN, huge ints: send Python's permissive JSON instead
            import json

            body = json.dumps(doc, default=lambda o: o.hex() if isinstance(o, bytes) else str(o)).encode()
    else:
        try:
            body = msgpack.packb(doc, use_bin_type=True)
        except (OverflowError, TypeError, ValueError):
            return  # not representable in msgpack at all; nothing a client could send
    if gz:
        body = gzip.compress(body)
    out = run_decoder(body, "application/json" if as_json else "application/msgpack", "gzip" if gz else None)
    if not isinstance(out, HaulwiseError):  # accepted: then it really is a valid packet
        assert out.seq >= 0 and all(np.all(np.isfinite(t)) and np.all(np.diff(t) >= 0) for t, _ in out.signals.values())


def test_valid_packets_still_decode() -> None:
    """The fuzz harness is not vacuous: unmodified packets pass in every encoding."""
    for enc in ("json", "msgpack"):
        for gz in (False, True):
            body = valid_body(3, enc)
            body = gzip.compress(body) if gz else body
            out = run_decoder(body, f"application/{enc}", "gzip" if gz else None)
            assert not isinstance(out, HaulwiseError), out
            assert out.n_samples > 0


def gzip_stream(head: bytes, chunk: bytes, n_chunks: int, tail: bytes) -> bytes:
    """gzip of head + chunk × n + tail, compressed chunk by chunk (a bomb without building the plaintext)."""
    import zlib

    c = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
    parts = [c.compress(head)] + [c.compress(chunk) for _ in range(n_chunks)] + [c.compress(tail), c.flush()]
    return b"".join(parts)


@pytest.mark.parametrize("factor", [2, 64])
def test_gzip_bomb_is_413(factor: int) -> None:
    bomb = gzip_stream(b"[", b"0," * (1 << 19), factor, b"0]")
    assert len(bomb) < LIMIT * factor // 100  # really a bomb
    out = run_decoder(bomb, "application/json", "gzip")
    assert isinstance(out, HaulwiseError) and out.status == 413


@pytest.mark.parametrize("depth", [1000, 100_000])
def test_deep_nesting(depth: int) -> None:
    for body, ctype in (
        (b"[" * depth + b"]" * depth, "application/json"),
        (b"\x91" * depth + b"\xc0", "application/msgpack"),
    ):
        out = run_decoder(body, ctype, None)
        assert isinstance(out, HaulwiseError)


def test_non_finite_and_huge_numbers_are_4xx() -> None:
    for bad in (math.nan, math.inf, 1e308 * 10, 2**64):
        doc = {"seq": 1, "signals": {"wheel_speed": {"t": [NOW - 10, NOW - 9], "v": [bad, 1.0]}}}
        import json

        out = run_decoder(
            msgpack.packb(doc) if isinstance(bad, float) else json.dumps({**doc, "seq": bad}).encode(),
            "application/msgpack" if isinstance(bad, float) else "application/json",
            None,
        )
        assert isinstance(out, HaulwiseError) and out.status in (400, 422)
