"""The packet decoder (``service/ingest/wire.py``): strict number types, exact read-back, decode budget.

Hypothesis draws packets, encodes them as JSON, msgpack with number lists or msgpack with float64
binaries, optionally gzip, and checks (a) valid packets decode to exactly the arrays that were
encoded, (b) a string, boolean or null anywhere in a ``t``/``v`` array is a 422 naming the signal,
the field, the index and the reason, (c) the msgpack skim counts exactly the values and objects of
the document, so the budget is enforced before anything is built.
"""

from __future__ import annotations

import gzip
import time
from typing import Any

import msgpack
import numpy as np
import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.signals import SIGNALS, STREAMED_SIGNALS
from service.errors import InvalidPacket, PayloadTooLarge
from service.ingest.wire import DecodeLimits, decode_body, msgpack_counts, parse_packet
from tests.service.test_ingest import URL, counts

NOW = time.time()
T0 = float(int(NOW) - 86400)
LIMIT = 1 << 24
ENCODINGS = ["json", "msgpack-list", "msgpack-bin"]


def encode(pkt: dict[str, Any], encoding: str, gz: bool) -> tuple[bytes, str]:
    if encoding == "json":
        body, ctype = orjson.dumps(pkt), "application/json"
    elif encoding == "msgpack-list":
        body, ctype = msgpack.packb(pkt, use_bin_type=True), "application/msgpack"
    else:
        doc = dict(pkt)
        doc["signals"] = {
            n: {k: np.asarray(c[k], "<f8").tobytes() for k in ("t", "v")} for n, c in pkt["signals"].items()
        }
        body, ctype = msgpack.packb(doc, use_bin_type=True), "application/msgpack"
    return (gzip.compress(body) if gz else body), ctype


def decode(body: bytes, ctype: str, gz: bool) -> Any:
    obj = decode_body(body, ctype, "gzip" if gz else None, max_decompressed_bytes=LIMIT)
    return parse_packet(obj, now_s=NOW, future_tolerance_s=300.0, earliest_s=946684800.0, max_samples=200_000)


@st.composite
def packets(draw: st.DrawFn) -> dict[str, Any]:
    """Valid packets; values are floats or (for JSON and msgpack lists) whole numbers as ints."""
    names = draw(st.lists(st.sampled_from(STREAMED_SIGNALS), min_size=1, max_size=5, unique=True))
    sig = {}
    for name in names:
        s = SIGNALS[name]
        n = draw(st.integers(1, 40))
        t = (T0 + np.cumsum(draw(st.lists(st.floats(0, 1.0), min_size=n, max_size=n)))).tolist()
        lo, hi = max(s.lo, -1e6), min(s.hi, 1e6)
        v = draw(
            st.lists(
                st.one_of(st.floats(lo, hi, allow_nan=False), st.integers(int(np.ceil(lo)), int(np.floor(hi)))),
                min_size=n,
                max_size=n,
            )
        )
        sig[name] = {"t": t, "v": v}
    return {"seq": draw(st.integers(0, 2**62)), "signals": sig}


@settings(max_examples=150, deadline=None)
@given(pkt=packets(), encoding=st.sampled_from(ENCODINGS), gz=st.booleans())
def test_valid_packets_decode_bit_exactly(pkt, encoding, gz):
    body, ctype = encode(pkt, encoding, gz)
    out = decode(body, ctype, gz)
    assert out.seq == pkt["seq"] and set(out.signals) == set(pkt["signals"])
    for name, col in pkt["signals"].items():
        t, v = out.signals[name]
        assert t.dtype == np.float64 and v.dtype == np.float64
        assert t.tolist() == [float(x) for x in col["t"]] and v.tolist() == [float(x) for x in col["v"]]


WRONG = st.one_of(
    st.text(max_size=8).map(lambda s: ("string", s)),
    st.sampled_from([("string", "50.0"), ("string", "51"), ("string", "")]),
    st.booleans().map(lambda b: ("boolean", b)),
    st.just(("null", None)),
)


@settings(max_examples=200, deadline=None)
@given(
    pkt=packets(),
    encoding=st.sampled_from(["json", "msgpack-list"]),
    gz=st.booleans(),
    wrong=WRONG,
    where=st.tuples(st.integers(0, 10**6), st.sampled_from(["t", "v"]), st.integers(0, 10**6)),
)
def test_strings_booleans_and_nulls_are_rejected_naming_signal_and_index(pkt, encoding, gz, wrong, where):
    kind, value = wrong
    names = sorted(pkt["signals"])
    name = names[where[0] % len(names)]
    field = where[1]
    col = pkt["signals"][name][field]
    index = where[2] % len(col)
    col[index] = value
    body, ctype = encode(pkt, encoding, gz)
    with pytest.raises(InvalidPacket) as exc:
        decode(body, ctype, gz)
    d = exc.value.details[0]
    assert exc.value.status == 422
    assert d["signal"] == name and d["field"] == field and d["index"] == index
    assert d["reason"].startswith(f"expected a number, got {kind}")


def _count(obj: Any) -> tuple[int, int]:
    """Oracle: values (array elements + map entries) and objects (maps) of a decoded document."""
    if isinstance(obj, list):
        sub = [_count(x) for x in obj]
        return len(obj) + sum(v for v, _ in sub), sum(o for _, o in sub)
    if isinstance(obj, dict):
        sub = [_count(x) for x in obj.values()]
        return len(obj) + sum(v for v, _ in sub), 1 + sum(o for _, o in sub)
    return 0, 0


documents = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**63), 2**64 - 1),
        st.floats(),
        st.text(max_size=40),
        st.binary(max_size=300),
        st.lists(st.floats(width=64), min_size=8, max_size=40),  # uniform float64 runs (vectorised skip)
        st.lists(st.integers(0, 127), min_size=8, max_size=40),  # uniform fixint runs
    ),
    lambda kids: st.one_of(st.lists(kids, max_size=20), st.dictionaries(st.text(max_size=6), kids, max_size=12)),
    max_leaves=60,
)


@settings(max_examples=300, deadline=None)
@given(doc=documents)
def test_msgpack_skim_counts_exactly_what_decoding_would_build(doc):
    body = msgpack.packb(doc, use_bin_type=True)
    values, objects = msgpack_counts(body, DecodeLimits(LIMIT, 10**9, 10**9))
    assert (values, objects) == _count(msgpack.unpackb(body, raw=False, strict_map_key=False))
    if values:
        with pytest.raises(PayloadTooLarge, match="values"):
            msgpack_counts(body, DecodeLimits(LIMIT, values - 1, 10**9))


def test_budget_refuses_large_documents_before_building_them():
    many = msgpack.packb({"seq": 1, "signals": {"wheel_speed": {"t": [1.5] * 100_000, "v": [1.5] * 100_000}}})
    with pytest.raises(PayloadTooLarge, match="values"):
        decode_body(many, "application/msgpack", None, max_decompressed_bytes=LIMIT, max_values=150_000)
    as_json = orjson.dumps({"seq": 1, "signals": {"wheel_speed": {"t": [1.5] * 100_000, "v": [1.5] * 100_000}}})
    with pytest.raises(PayloadTooLarge, match="values"):
        decode_body(as_json, "application/json", "identity", max_decompressed_bytes=LIMIT, max_values=150_000)
    with pytest.raises(PayloadTooLarge, match="values"):
        decode_body(
            gzip.compress(as_json), "application/json", "gzip", max_decompressed_bytes=LIMIT, max_values=150_000
        )


@pytest.mark.parametrize(
    "bad, kind",
    [(["50.0", "51"], "string"), ([True, False], "boolean"), ([50.0, None], "null")],
)
def test_issue_examples_store_nothing(client, fleet, engine, bad, kind):
    """``"v": ["50.0","51"]`` and ``[true,false]`` used to read back 50.0, 51.0 and 1.0, 0.0."""
    t = [T0, T0 + 0.05]
    before = counts(engine)
    for enc in ("json", "msgpack-list"):
        pkt = {"seq": 1, "signals": {"wheel_speed": {"t": t, "v": bad}}}
        body, ctype = encode(pkt, enc, False)
        r = client.post(URL, content=body, headers={**fleet.dev, "Content-Type": ctype})
        assert r.status_code == 422, r.text
        d = r.json()["details"][0]
        assert d["signal"] == "wheel_speed" and d["field"] == "v" and d["index"] == (0 if kind != "null" else 1)
        assert kind in d["reason"] and d["reason"] in r.json()["message"]
    assert counts(engine) == before
