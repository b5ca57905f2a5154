"""Emulator round trip: decode(encode(trip)) returns the trip's FMS signals to each signal's resolution."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.can.dbc import fms_layout
from pipelines.can.decode import CANONICAL, decode_frames
from pipelines.can.encode import encode_message, encode_trip, quantise
from pipelines.can.frames import frames_from_wire, frames_to_wire
from pipelines.tripdata import RawTrip, SignalSeries, from_columns

# canonical signal → (resolution, physical minimum, physical maximum) of its DBC parameter
_LAYOUT = {m.name: m for m in fms_layout().values()}
RES: dict[str, tuple[float, float, float]] = {}
for (msg_name, sig_name), canon in CANONICAL.items():
    s = _LAYOUT[msg_name].signal(sig_name)
    RES[canon] = (s.scale, s.offset, s.limits.max_valid * s.scale + s.offset)
_w = _LAYOUT["VW"].signal("AxleWeight")
for axle in (1, 2, 3):
    RES[f"axle{axle}_weight"] = (_w.scale, _w.offset, _w.limits.max_valid * _w.scale + _w.offset)
FMS_NAMES = sorted(RES)


@st.composite
def fms_trips(draw):
    names = draw(st.lists(st.sampled_from(FMS_NAMES), min_size=1, max_size=8, unique=True))
    t0 = draw(st.floats(1.4e9, 1.8e9))
    cols = {}
    for name in names:
        n = draw(st.integers(1, 30))
        dt = draw(st.lists(st.floats(0.001, 2.0), min_size=n, max_size=n))
        t = t0 + np.cumsum(dt)
        scale, lo, hi = RES[name]
        if scale == 1 and hi - lo <= 1:  # 0/1 switches
            v = draw(st.lists(st.sampled_from([0.0, 1.0]), min_size=n, max_size=n))
        else:
            v = draw(st.lists(st.floats(lo, hi), min_size=n, max_size=n))
        cols[name] = (t, np.asarray(v))
    driver = draw(
        st.one_of(
            st.none(),
            st.text(st.characters(min_codepoint=48, max_codepoint=90), min_size=1, max_size=20).filter(
                lambda s: "*" not in s
            ),
        )
    )
    return from_columns(cols, {"driver": driver} if driver else {})


@settings(max_examples=60, deadline=None)
@given(trip=fms_trips(), seed=st.one_of(st.none(), st.integers(0, 2**32 - 1)))
def test_roundtrip_to_resolution(trip: RawTrip, seed):
    rng = None if seed is None else np.random.default_rng(seed)
    frames = encode_trip(trip, rng)
    res = decode_frames(frames)
    assert set(res.signals) == set(trip.signals)
    for name, s in trip.signals.items():
        t, v = res.signals[name]
        np.testing.assert_array_equal(t, s.t_s)
        scale = RES[name][0]
        assert np.all(np.abs(v - s.values) <= scale / 2 + 1e-9 * np.abs(s.values) + 1e-12), name
    assert res.counts["unknown_pgn"] == 0 and res.counts["error"] == 0
    if trip.meta.get("driver"):
        assert res.driver_ids and all(d == trip.meta["driver"] for _, d in res.driver_ids)


@settings(max_examples=30, deadline=None)
@given(trip=fms_trips())
def test_roundtrip_survives_the_wire_form(trip: RawTrip):
    frames = encode_trip(trip)
    parsed, rejects = frames_from_wire(frames_to_wire(frames))
    assert rejects == []
    a, b = decode_frames(frames), decode_frames(parsed)
    for name in a.signals:
        np.testing.assert_array_equal(a.signals[name][1], b.signals[name][1])


def test_encode_message_hand_bytes():
    # EEC1 at 1000 rpm, torque 50 %: bytes 3 = 175, 4-5 = 0x1F40 LE; bytes 1, 2, 6-8 unused → 0xFF
    f = encode_message(_LAYOUT["EEC1"], [0.0], {"EngineSpeed": [1000.0], "ActualEnginePercentTorque": [50.0]})
    assert f.data[0].tolist() == [0xFF, 0xFF, 175, 0x40, 0x1F, 0xFF, 0xFF, 0xFF]
    assert int(f.can_id[0]) == 0x0CF00400 and int(f.dlc[0]) == 8


def test_nan_and_out_of_range_values():
    s = _LAYOUT["CCVS1"].signal("WheelBasedVehicleSpeed")
    raw = quantise([np.nan, -5.0, 300.0, 37.5], s.scale, s.offset, s.limits.max_valid, s.mask)
    assert raw.tolist() == [0xFFFF, 0, 0xFAFF, 9600]  # not available, clipped low, clipped high, value


def test_signals_sharing_a_message_at_different_rates():
    t = 1.0e9 + np.arange(0, 2, 0.05)
    trip = RawTrip(
        {
            "wheel_speed": SignalSeries(t, np.full(t.size, 80.0)),
            "brake_switch": SignalSeries(t[::2], np.ones(t[::2].size)),
        }
    )
    frames = encode_trip(trip)
    assert len(frames) == t.size  # one CCVS1 frame per 20 Hz instant; the switch is "not available" between
    res = decode_frames(frames)
    np.testing.assert_array_equal(res.signals["brake_switch"][0], t[::2])


def test_random_identifiers_still_decode():
    t = 1.0e9 + np.arange(10.0)
    trip = RawTrip({"engine_speed": SignalSeries(t, np.full(10, 650.0))})
    ids = {int(encode_trip(trip, np.random.default_rng(k)).can_id[0]) for k in range(5)}
    assert len(ids) > 1
    for k in range(5):
        res = decode_frames(encode_trip(trip, np.random.default_rng(k)))
        np.testing.assert_array_equal(res.signals["engine_speed"][1], np.full(10, 650.0))


def test_unknown_signal_name_raises():
    with pytest.raises(KeyError, match="EEC1"):
        encode_message(_LAYOUT["EEC1"], [0.0], {"NoSuchSignal": [1.0]})


def test_emulated_packets_decode_like_the_whole_bus():
    """Cut the emulated bus into 10 s ingest packets (wire form), decode each: same signals as the trip."""
    from pipelines.can.frames import concat_frames, frames_window

    rng = np.random.default_rng(3)
    t = 1.6e9 + np.arange(0, 35, 0.02)
    trip = RawTrip(
        {
            "engine_speed": SignalSeries(t, np.round(rng.uniform(600, 1800, t.size), 3)),
            "wheel_speed": SignalSeries(t[::5], rng.uniform(0, 90, t[::5].size)),
            "fuel_used_hr": SignalSeries(t[::50], 1000 + 0.01 * np.arange(t[::50].size)),
        },
        {"driver": "NB00012345678901"},
    )
    frames = encode_trip(trip, rng)
    edges = trip.t_start_s + 10.0 * np.arange(5)
    parts = [frames_from_wire(frames_to_wire(frames_window(frames, a, b)))[0] for a, b in itertools.pairwise(edges)]
    assert sum(len(p) for p in parts) == len(frames)
    per_packet = [decode_frames(p) for p in parts]
    for name, s in trip.signals.items():
        tt = np.concatenate([r.signals[name][0] for r in per_packet if name in r.signals])
        vv = np.concatenate([r.signals[name][1] for r in per_packet if name in r.signals])
        np.testing.assert_array_equal(tt, s.t_s)
        assert np.max(np.abs(vv - s.values)) <= RES[name][0] / 2 + 1e-6
    assert [d for r in per_packet for _, d in r.driver_ids] == ["NB00012345678901"] * 4
    whole = decode_frames(concat_frames(parts))
    assert whole.counts["truncated_multipacket"] == 0
