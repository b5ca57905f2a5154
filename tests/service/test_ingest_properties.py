"""Property-based ingest: random valid packets read back exactly; random invalid ones change nothing."""

from __future__ import annotations

import io
import time

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipelines.signals import SIGNALS, STREAMED_SIGNALS
from pipelines.tripdata import read_long_csv, write_long_csv
from service.loggerclient import LoggerClient
from tests.service.test_ingest import URL, counts

NOW = float(int(time.time()) - 86400)

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def signal_column(draw: st.DrawFn, name: str) -> dict[str, list[float]]:
    s = SIGNALS[name]
    n = draw(st.integers(1, 30))
    dts = draw(st.lists(st.floats(0, 2.0, allow_nan=False), min_size=n, max_size=n))
    t = (NOW + draw(st.floats(0, 3600)) + np.cumsum(dts)).tolist()
    v = draw(st.lists(st.floats(s.lo, s.hi, allow_nan=False, allow_infinity=False), min_size=n, max_size=n))
    return {"t": t, "v": v}


@st.composite
def valid_packet(draw: st.DrawFn) -> dict:
    names = draw(st.lists(st.sampled_from(STREAMED_SIGNALS), min_size=1, max_size=6, unique=True))
    return {"signals": {n: draw(signal_column(n)) for n in names}}


CORRUPTIONS = ["unknown", "length", "nan", "backwards", "future", "range", "type", "empty"]


@st.composite
def invalid_packet(draw: st.DrawFn) -> tuple[dict, str]:
    pkt = draw(valid_packet())
    kind = draw(st.sampled_from(CORRUPTIONS))
    name = next(iter(pkt["signals"]))
    col = pkt["signals"][name]
    i = draw(st.integers(0, len(col["t"]) - 1))
    s = SIGNALS[name]
    if kind == "unknown":
        pkt["signals"]["not_a_signal"] = {"t": [NOW], "v": [0.0]}
    elif kind == "length":
        col["v"].append(0.0)
    elif kind == "nan":
        col["v"][i] = float("nan")
    elif kind == "backwards":
        if len(col["t"]) < 2:
            col["t"].append(col["t"][0] - 1.0)
            col["v"].append(col["v"][0])
        else:
            col["t"][i] = col["t"][i - 1] - 1.0 if i > 0 else col["t"][1] + 1.0
    elif kind == "future":
        col["t"][-1] = time.time() + 10 * 86400
    elif kind == "range":
        col["v"][i] = s.hi + 1.0 + abs(s.hi)
    elif kind == "type":
        col["t"][i] = None
    elif kind == "empty":
        pkt["signals"] = {}
    return pkt, kind


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_valid_read_back_exactly_invalid_leave_database_unchanged(client, fleet, engine, data):
    import msgpack

    seq = data.draw(st.integers(0, 2**62))
    if data.draw(st.booleans()):
        pkt = data.draw(valid_packet())
        pkt["seq"] = seq
        r = client.post(URL, content=msgpack.packb(pkt), headers={**fleet.dev, "Content-Type": "application/msgpack"})
        if r.status_code == 200:  # hypothesis repeated a seq with the same content
            assert r.json()["status"] == "duplicate"
            return
        if r.status_code == 409:  # a repeated seq with new content: conflict, nothing stored
            return
        assert r.status_code == 201, r.text
        trip_ids = r.json()["trip_ids"]
        got: dict[str, list[float]] = {}
        for trip_id in trip_ids:
            sig = client.get(f"/v1/trips/{trip_id}/samples", headers=fleet.h(fleet.manager)).json()["signals"]
            for n, c in sig.items():
                got.setdefault(n, []).extend(zip(c["t"], c["v"], strict=True))
        for n, c in pkt["signals"].items():
            expected = set(zip(c["t"], c["v"], strict=True))
            assert expected <= set(got[n]), n  # every sample stored bit-exactly
    else:
        pkt, kind = data.draw(invalid_packet())
        pkt["seq"] = seq
        before = counts(engine)
        r = client.post(URL, content=msgpack.packb(pkt), headers={**fleet.dev, "Content-Type": "application/msgpack"})
        assert r.status_code in (400, 409, 422), (kind, r.status_code, r.text)
        assert counts(engine) == before, kind


def test_replayed_trip_reads_back_sample_for_sample(client, fleet):
    """A trip file replayed by the logger client reads back identical through the CSV endpoint."""
    from tests.service.factories import make_packet

    rng = np.random.default_rng(21)
    cols: dict[str, tuple[list[float], list[float]]] = {}
    for k in range(4):
        p = make_packet(k, NOW + 10 * k, rng, signals=("wheel_speed", "engine_speed", "latitude", "cruise_active"))
        for n, c in p["signals"].items():
            cols.setdefault(n, ([], []))
            cols[n][0].extend(c["t"])
            cols[n][1].extend(c["v"])
    from pipelines.packets import packetize
    from pipelines.tripdata import from_columns

    cols["ignition"] = ([NOW, NOW + 40], [1.0, 0.0])
    trip = from_columns(cols)
    buf = io.StringIO()
    write_long_csv(trip, buf)
    original = buf.getvalue()
    trip_back = read_long_csv(io.StringIO(original))
    lc = LoggerClient("http://testserver", fleet.device_key, client=client)
    rep = lc.send_all(packetize(trip_back, 10.0))
    assert rep.rejected == 0 and rep.gave_up == 0 and rep.accepted > 0
    trips = client.get("/v1/trips", headers=fleet.h(fleet.manager)).json()
    assert len(trips) == 1 and trips[0]["status"] == "closed"
    csv = client.get(f"/v1/trips/{trips[0]['id']}/samples?format=csv", headers=fleet.h(fleet.manager)).text
    assert csv == original
    # and replaying again is all duplicates
    rep2 = lc.send_all(packetize(trip_back, 10.0))
    assert rep2.duplicate == rep.accepted and rep2.accepted == 0
