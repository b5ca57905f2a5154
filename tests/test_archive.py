"""MCAP trip archive: lossless round trip, standard-reader compatibility, fsspec URLs, bad input."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from pipelines.archive import GROUPS, SCHEMA_NAME, ArchiveError, decode_block, encode_block, read_archive, write_archive
from pipelines.signals import SIGNAL_NAMES
from pipelines.tripdata import RawTrip, SignalSeries

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**53), 2**53)
    | st.text(max_size=8)
    | st.floats(allow_nan=False, allow_infinity=False),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
    max_leaves=6,
)


@st.composite
def raw_trips(draw):
    names = draw(st.lists(st.sampled_from(SIGNAL_NAMES), unique=True, max_size=6))
    signals = {}
    for name in names:
        n = draw(st.integers(0, 40))
        t0 = draw(st.floats(-1e10, 2e9, allow_nan=False))
        steps = draw(st.lists(st.floats(0, 200, allow_nan=False), min_size=n, max_size=n))
        t = t0 + np.cumsum(np.asarray(steps, dtype=np.float64))
        v = np.asarray(draw(st.lists(floats, min_size=n, max_size=n)), dtype=np.float64)
        signals[name] = SignalSeries(t, v)
    meta = draw(st.dictionaries(st.text(min_size=1, max_size=10), json_values, max_size=4))
    return RawTrip(signals, meta)


def _same(a: RawTrip, b: RawTrip) -> None:
    assert list(a.signals) == list(b.signals)
    for name in a.signals:
        assert a.signals[name].t_s.tobytes() == b.signals[name].t_s.tobytes()
        assert a.signals[name].values.tobytes() == b.signals[name].values.tobytes()
    assert json.dumps(a.meta, sort_keys=True) == json.dumps(b.meta, sort_keys=True)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trip=raw_trips(), block_s=st.sampled_from([0.5, 60.0]))
def test_round_trip_is_bit_identical(trip, block_s):
    buf = io.BytesIO()
    write_archive(trip, buf, block_s=block_s)
    back = read_archive(io.BytesIO(buf.getvalue()))
    _same(trip, back)


@given(t=st.lists(floats, max_size=30), name=st.sampled_from(SIGNAL_NAMES))
def test_cdr_block_round_trip(t, name):
    arr = np.asarray(t, dtype=np.float64)
    sig, t_back, v_back = decode_block(encode_block(name, "unit", arr, arr[::-1].copy()))
    assert sig == name
    assert t_back.tobytes() == arr.tobytes()
    assert v_back.tobytes() == arr[::-1].tobytes()


def _trip() -> RawTrip:
    rng = np.random.default_rng(0)
    t = 1.49e9 + np.arange(0, 300, 0.05)
    return RawTrip(
        {
            "wheel_speed": SignalSeries(t, rng.normal(50, 1, t.size)),
            "latitude": SignalSeries(t[::20], rng.normal(51, 1e-3, t[::20].size)),
            "accel_lat": SignalSeries(t, rng.normal(0, 1, t.size)),
            "fuel_used_hr": SignalSeries(t[::20], np.arange(t[::20].size) * 0.001),
            "ignition": SignalSeries(np.array([t[0], t[-1]]), np.array([1.0, 0.0])),
        },
        {"truck": "HW16 ABC", "trip_code": "2016.09.05-1", "weighbridge_mass_kg": 41000.5},
    )


def test_standard_mcap_reader_sees_groups_schema_and_metadata(tmp_path):
    path = tmp_path / "trip.mcap"
    write_archive(_trip(), path)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert topics <= set(GROUPS) and {"fms_fast", "fms_slow", "gps", "imu", "events"} == topics
        assert {s.name for s in summary.schemas.values()} == {SCHEMA_NAME}
        assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
        assert all(c.message_encoding == "cdr" for c in summary.channels.values())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert json.loads(meta["haulwise.trip"]["truck"]) == "HW16 ABC"


def test_fsspec_url_and_path_forms(tmp_path):
    import fsspec

    trip = _trip()
    buf = io.BytesIO()
    write_archive(trip, buf)
    with fsspec.open("memory://archives/trip.mcap", "wb") as fh:
        fh.write(buf.getvalue())
    _same(trip, read_archive("memory://archives/trip.mcap"))
    path = tmp_path / "t.mcap"
    path.write_bytes(buf.getvalue())
    _same(trip, read_archive(str(path)))
    _same(trip, read_archive(f"file://{path}"))


def test_bad_inputs_raise_archive_errors(tmp_path):
    with pytest.raises(ArchiveError, match=r"meta\['x'\]"):
        write_archive(RawTrip({}, {"x": object()}), io.BytesIO())
    with pytest.raises(ArchiveError, match="compression"):
        write_archive(_trip(), io.BytesIO(), compression="gzip")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(ArchiveError):
        read_archive(bad)
    with pytest.raises(FileNotFoundError):
        read_archive(tmp_path / "missing.mcap")
