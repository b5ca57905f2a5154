"""Hand-computed FMS test vectors for every signal of issue 11, not-available and error values, and
the vectorised decoder checked against cantools' per-frame decoder.

Every expected value below is computed by hand from the FMS-Standard byte layout written in the
comment next to it (byte/bit numbers from 1, little-endian), not from the decoder.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.can.dbc import fms_layout, load_fms_dbc
from pipelines.can.decode import decode_frames, driver_changes, to_raw_trip
from pipelines.can.frames import j1939_id, make_frames

FF = 0xFF


def one(pgn: int, data: list[int], sa: int = 0x00, prio: int = 6, t: float = 100.0, dlc: int | None = None):
    """Decode a single frame of ``pgn`` with payload ``data``."""
    return decode_frames(make_frames([t], [j1939_id(pgn, sa, prio)], [data], None if dlc is None else [dlc]))


def value(res, name: str) -> float | None:
    """The single decoded value of canonical or extra signal ``name`` (None when missing)."""
    src = res.signals if name in res.signals else res.extra
    if name not in src:
        return None
    t, v = src[name]
    assert t.shape == v.shape == (1,)
    return float(v[0])


# (pgn, payload, {signal: expected physical value}) — hand-computed
VECTORS = [
    # CCVS1: B1 bits 3-4 parking brake = 01 (0b0000_0100); B2-3 speed 0x2580 = 9600 → 9600/256 km/h;
    # B4 = clutch(7-8) 01, brake(5-6) 00, cruise enable(3-4) 11, cruise active(1-2) 01 = 0b0100_1101;
    # B6 cruise set speed 88 km/h
    (
        0xFEF1,
        [0b0000_0100, 0x80, 0x25, 0b0100_1101, FF, 88, FF, FF],
        {
            "wheel_speed": 9600 / 256,
            "cruise_active": 1.0,
            "brake_switch": 0.0,
            "clutch_switch": 1.0,
            "CCVS1.ParkingBrakeSwitch": 1.0,
            "CCVS1.CruiseControlSetSpeed": 88.0,
        },
    ),
    # brake pressed (5-6 = 01), clutch released (7-8 = 00), cruise off (1-2 = 00): 0b0001_1100
    (
        0xFEF1,
        [FF, 0x00, 0x00, 0b0001_1100, FF, FF, FF, FF],
        {"wheel_speed": 0.0, "cruise_active": 0.0, "brake_switch": 1.0, "clutch_switch": 0.0},
    ),
    # EEC1: B3 torque 0xAF = 175 → 175 − 125 %; B4-5 speed 0x1F40 = 8000 → 8000 · 0.125 rpm
    (0xF004, [FF, FF, 0xAF, 0x40, 0x1F, FF, FF, FF], {"engine_torque": 50.0, "engine_speed": 1000.0}),
    # EEC1 torque 0x00 → −125 %, speed 0xFAFF = 64255 → the largest valid 8031.875 rpm
    (0xF004, [FF, FF, 0x00, 0xFF, 0xFA, FF, FF, FF], {"engine_torque": -125.0, "engine_speed": 64255 * 0.125}),
    # EEC2: B2 pedal 0xC8 = 200 → 200 · 0.4 %; B3 load 0x4B = 75 %
    (0xF003, [FF, 0xC8, 0x4B, FF, FF, FF, FF, FF], {"accel_pedal": 80.0, "engine_load": 75.0}),
    # LFE1: B1-2 fuel rate 0x03E8 = 1000 → 1000 · 0.05 L/h; B3-4 economy 0x0A00 = 2560 → 2560/512 km/L
    (0xFEF2, [0xE8, 0x03, 0x00, 0x0A, FF, FF, FF, FF], {"fuel_rate": 50.0, "fuel_economy": 5.0}),
    # LFC1: B1-4 trip fuel 2 → 1 L; B5-8 total 0x00002710 = 10000 → 10000 · 0.5 L
    (
        0xFEE9,
        [0x02, 0x00, 0x00, 0x00, 0x10, 0x27, 0x00, 0x00],
        {"fuel_used_lowres": 5000.0, "LFC1.EngineTripFuel": 1.0},
    ),
    # HRLFC: B5-8 total 0x0001E240 = 123456 → 123456 · 0.001 L
    (0xFD09, [FF, FF, FF, FF, 0x40, 0xE2, 0x01, 0x00], {"fuel_used_hr": 123.456}),
    # VDHR: B1-4 distance 0x000186A0 = 100000 → 100000 · 5 m
    (0xFEC1, [0xA0, 0x86, 0x01, 0x00, FF, FF, FF, FF], {"distance_hr": 500000.0}),
    # ET1: B1 coolant 0x78 = 120 → 120 − 40 °C
    (0xFEEE, [0x78, FF, FF, FF, FF, FF, FF, FF], {"coolant_temp": 80.0}),
    # AMB: B4-5 ambient 0x2440 = 9280 → 9280 · 0.03125 − 273 °C
    (0xFEF5, [FF, FF, FF, 0x40, 0x24, FF, FF, FF], {"ambient_temp": 17.0}),
    # VW: B1 location 0x20 = axle 2 (high nibble), B2-3 weight 0xC350 = 50000 → 50000 · 0.5 kg
    (0xFEEA, [0x20, 0x50, 0xC3, FF, FF, FF, FF, FF], {"axle2_weight": 25000.0}),
    # VW axle 1 (0x10), weight 0x3A98 = 15000 → 7500 kg
    (0xFEEA, [0x10, 0x98, 0x3A, FF, FF, FF, FF, FF], {"axle1_weight": 7500.0}),
    # VW axle 3 given as bare number 0x03 in the low nibble, weight 0x4E20 = 20000 → 10000 kg
    (0xFEEA, [0x03, 0x20, 0x4E, FF, FF, FF, FF, FF], {"axle3_weight": 10000.0}),
    # VW axle 4 (0x41) has no canonical signal: kept as an extra
    (0xFEEA, [0x41, 0x10, 0x27, FF, FF, FF, FF, FF], {"VW.axle4_weight": 5000.0}),
    # CVW: B3-4 gross combination weight 0x1010 = 4112 → 4112 · 10 kg
    (0xFE70, [FF, FF, 0x10, 0x10, FF, FF, FF, FF], {"gross_weight": 41120.0}),
    # AIR1: B3 circuit 1 0x64 = 100 → 800 kPa; B4 circuit 2 0x60 = 96 → 768 kPa
    (0xFEAE, [FF, FF, 0x64, 0x60, FF, FF, FF, FF], {"brake_air_pressure1": 800.0, "brake_air_pressure2": 768.0}),
    # AT1T1I: B1 DEF level 0xAF = 175 → 175 · 0.4 %
    (0xFE56, [0xAF, FF, FF, FF, FF, FF, FF, FF], {"def_level": 70.0}),
    # ERC1: B2 retarder torque 0x64 = 100 → 100 − 125 %
    (0xF000, [FF, 0x64, FF, FF, FF, FF, FF, FF], {"retarder_torque": -25.0}),
    # ETC2: B1 selected gear 0x89 = 137 → 12; B2-3 ratio 0x0F3C = 3900 → 3.9; B4 current gear 0x88 → 11
    (
        0xF005,
        [0x89, 0x3C, 0x0F, 0x88, FF, FF, FF, FF],
        {
            "ETC2.TransmissionSelectedGear": 12.0,
            "ETC2.TransmissionActualGearRatio": 3.9,
            "ETC2.TransmissionCurrentGear": 11.0,
        },
    ),
    # ETC2 reverse: 0x7C = 124 → −1
    (
        0xF005,
        [0x7C, FF, FF, 0x7C, FF, FF, FF, FF],
        {"ETC2.TransmissionSelectedGear": -1.0, "ETC2.TransmissionCurrentGear": -1.0},
    ),
    # VDC2: B6-7 lateral 0x8000 = 32768 → 32768/2048 − 15.687 m/s²; B8 longitudinal 0x82 = 130 → 13 − 12.5
    (
        0xF009,
        [FF, FF, FF, FF, FF, 0x00, 0x80, 0x82],
        {"VDC2.LateralAcceleration": 16.0 - 15.687, "VDC2.LongitudinalAcceleration": 0.5},
    ),
    # TCO1: B1 = motion(7-8) 01, driver 2 state(4-6) 000 rest, driver 1 state(1-3) 011 drive = 0b01_000_011;
    # B7-8 tachograph speed 0x5000 = 20480 → 20480/256 km/h
    (
        0xFE6C,
        [0b0100_0011, FF, FF, FF, FF, FF, 0x00, 0x50],
        {
            "TCO1.Driver1WorkingState": 3.0,
            "TCO1.Driver2WorkingState": 0.0,
            "TCO1.VehicleMotion": 1.0,
            "TCO1.TachographVehicleSpeed": 80.0,
        },
    ),
]


@pytest.mark.parametrize(("pgn", "data", "expected"), VECTORS)
def test_hand_vectors(pgn, data, expected):
    res = one(pgn, data)
    for name, want in expected.items():
        got = value(res, name)
        assert got is not None, f"{name} missing"
        assert got == pytest.approx(want, abs=1e-9), name
        if name in res.signals:
            assert res.signals[name][0][0] == 100.0


# (pgn, payload, signal) whose value is J1939 not available (all ones) — must be missing, not a number
NOT_AVAILABLE = [
    (0xFEF1, [FF] * 8, "wheel_speed"),
    (0xFEF1, [FF] * 8, "cruise_active"),
    (0xFEF1, [FF] * 8, "brake_switch"),
    (0xFEF1, [FF] * 8, "clutch_switch"),
    (0xF004, [FF] * 8, "engine_torque"),
    (0xF004, [FF] * 8, "engine_speed"),
    (0xF003, [FF] * 8, "accel_pedal"),
    (0xF003, [FF] * 8, "engine_load"),
    (0xFEF2, [FF] * 8, "fuel_rate"),
    (0xFEF2, [FF] * 8, "fuel_economy"),
    (0xFEE9, [FF] * 8, "fuel_used_lowres"),
    (0xFD09, [FF] * 8, "fuel_used_hr"),
    (0xFEC1, [FF] * 8, "distance_hr"),
    (0xFEEE, [FF] * 8, "coolant_temp"),
    (0xFEF5, [FF] * 8, "ambient_temp"),
    (0xFEEA, [0x10, FF, FF, FF, FF, FF, FF, FF], "axle1_weight"),
    (0xFE70, [FF] * 8, "gross_weight"),
    (0xFEAE, [FF] * 8, "brake_air_pressure1"),
    (0xFEAE, [FF] * 8, "brake_air_pressure2"),
    (0xFE56, [FF] * 8, "def_level"),
    (0xF000, [FF] * 8, "retarder_torque"),
    (0xF005, [FF] * 8, "ETC2.TransmissionCurrentGear"),
    (0xF009, [FF] * 8, "VDC2.LateralAcceleration"),
    (0xF009, [FF] * 8, "VDC2.LongitudinalAcceleration"),
    (0xFE6C, [FF] * 8, "TCO1.TachographVehicleSpeed"),
    (0xFE6C, [FF] * 8, "TCO1.Driver1WorkingState"),
    (0xFEF1, [FF] * 8, "CCVS1.CruiseControlSetSpeed"),
    # the lowest not-available values of 2- and 4-byte parameters: 0xFF00 and 0xFF000000
    (0xF004, [FF, FF, FF, 0x00, 0xFF, FF, FF, FF], "engine_speed"),
    (0xFEC1, [0x00, 0x00, 0x00, 0xFF, FF, FF, FF, FF], "distance_hr"),
]

# (pgn, payload, signal) whose value is a J1939 error indicator (0xFE.., or 10 for a 2-bit switch)
ERRORS = [
    (0xFEF1, [FF, 0x00, 0xFE, 0b1010_1010, FF, 0xFE, FF, FF], "wheel_speed"),
    (0xFEF1, [FF, 0x00, 0xFE, 0b1010_1010, FF, 0xFE, FF, FF], "cruise_active"),
    (0xFEF1, [FF, 0x00, 0xFE, 0b1010_1010, FF, 0xFE, FF, FF], "brake_switch"),
    (0xFEF1, [FF, 0x00, 0xFE, 0b1010_1010, FF, 0xFE, FF, FF], "clutch_switch"),
    (0xF004, [FF, FF, 0xFE, 0x12, 0xFE, FF, FF, FF], "engine_torque"),
    (0xF004, [FF, FF, 0xFE, 0x12, 0xFE, FF, FF, FF], "engine_speed"),
    (0xF003, [FF, 0xFE, 0xFE, FF, FF, FF, FF, FF], "accel_pedal"),
    (0xF003, [FF, 0xFE, 0xFE, FF, FF, FF, FF, FF], "engine_load"),
    (0xFEF2, [0x00, 0xFE, 0xAB, 0xFE, FF, FF, FF, FF], "fuel_rate"),
    (0xFEF2, [0x00, 0xFE, 0xAB, 0xFE, FF, FF, FF, FF], "fuel_economy"),
    (0xFEE9, [FF, FF, FF, FF, 0x00, 0x00, 0x00, 0xFE], "fuel_used_lowres"),
    (0xFD09, [FF, FF, FF, FF, 0x01, 0x02, 0x03, 0xFE], "fuel_used_hr"),
    (0xFEC1, [0x00, 0x00, 0x00, 0xFE, FF, FF, FF, FF], "distance_hr"),
    (0xFEEE, [0xFE, FF, FF, FF, FF, FF, FF, FF], "coolant_temp"),
    (0xFEF5, [FF, FF, FF, 0x00, 0xFE, FF, FF, FF], "ambient_temp"),
    (0xFEEA, [0x20, 0x00, 0xFE, FF, FF, FF, FF, FF], "axle2_weight"),
    (0xFE70, [FF, FF, 0x00, 0xFE, FF, FF, FF, FF], "gross_weight"),
    (0xFEAE, [FF, FF, 0xFE, 0xFE, FF, FF, FF, FF], "brake_air_pressure1"),
    (0xFEAE, [FF, FF, 0xFE, 0xFE, FF, FF, FF, FF], "brake_air_pressure2"),
    (0xFE56, [0xFE, FF, FF, FF, FF, FF, FF, FF], "def_level"),
    (0xF000, [FF, 0xFE, FF, FF, FF, FF, FF, FF], "retarder_torque"),
    (0xF005, [0xFE, FF, FF, 0xFE, FF, FF, FF, FF], "ETC2.TransmissionSelectedGear"),
    (0xF009, [FF, FF, FF, FF, FF, 0x00, 0xFE, 0xFE], "VDC2.LateralAcceleration"),
    (0xF009, [FF, FF, FF, FF, FF, 0x00, 0xFE, 0xFE], "VDC2.LongitudinalAcceleration"),
    (0xFE6C, [0b1111_1110, FF, FF, FF, FF, FF, 0x00, 0xFE], "TCO1.TachographVehicleSpeed"),
    (0xFE6C, [0b1111_1110, FF, FF, FF, FF, FF, 0x00, 0xFE], "TCO1.Driver1WorkingState"),  # 110 = error
]


@pytest.mark.parametrize(("pgn", "data", "name"), NOT_AVAILABLE)
def test_not_available_is_missing(pgn, data, name):
    res = one(pgn, data)
    assert value(res, name) is None
    assert res.counts["not_available"] >= 1


@pytest.mark.parametrize(("pgn", "data", "name"), ERRORS)
def test_error_is_missing(pgn, data, name):
    res = one(pgn, data)
    assert value(res, name) is None
    assert res.counts["error"] >= 1


def test_reserved_range_is_missing_and_counted():
    # 1-byte 0xFB (for gears: "park") and 2-byte 0xFB00…0xFDFF are reserved / indicators, not values
    res = one(0xF005, [0xFB, 0x00, 0xFC, 0xFD, FF, FF, FF, FF])
    assert value(res, "ETC2.TransmissionSelectedGear") is None
    assert value(res, "ETC2.TransmissionActualGearRatio") is None
    assert value(res, "ETC2.TransmissionCurrentGear") is None
    assert res.counts["reserved"] == 3


def test_largest_valid_values_decode():
    # 1-byte 0xFA and 2-byte 0xFAFF are the largest values, not indicators
    res = one(0xF003, [FF, 0xFA, 0xFA, FF, FF, FF, FF, FF])
    assert value(res, "accel_pedal") == pytest.approx(250 * 0.4)
    assert value(res, "engine_load") == 250.0


@pytest.mark.parametrize("sa", [0x00, 0x01, 0x17, 0x27, 0xEE, 0xFD])
@pytest.mark.parametrize("prio", [0, 3, 6, 7])
def test_matching_ignores_source_address_and_priority(sa, prio):
    res = one(0xF004, [FF, FF, 0xAF, 0x40, 0x1F, FF, FF, FF], sa=sa, prio=prio)
    assert value(res, "engine_speed") == 1000.0
    assert res.counts["decoded"] == 1 and res.counts["unknown_pgn"] == 0


def test_pdu1_destination_is_not_part_of_the_pgn():
    # EBC1-like PDU1 frames (PF < 240) are unknown to the FMS DBC whatever the destination
    for da in (0x00, 0x21, 0xFF):
        res = decode_frames(make_frames([0.0], [j1939_id(0xEF00, 0x03, 6, destination=da)], [[0] * 8]))
        assert res.counts["unknown_pgn"] == 1 and not res.signals


def test_unknown_pgn_counted_not_error():
    ids = [j1939_id(0xFECA, 0), j1939_id(0xFEF1, 0), j1939_id(0xFF42, 0x21)]
    res = decode_frames(make_frames([0.0, 0.1, 0.2], ids, [[0] * 8, [FF, 0, 0x10, 0, FF, FF, FF, FF], [1] * 8]))
    assert res.counts["frames"] == 3 and res.counts["unknown_pgn"] == 2 and res.counts["decoded"] == 1
    assert value(res, "wheel_speed") == 16.0  # 0x1000 / 256


def test_short_dlc_drops_only_the_missing_bytes():
    # EEC1 with DLC 4: torque (byte 3) present, engine speed (bytes 4-5) cut off
    res = one(0xF004, [FF, FF, 0xAF, 0x40], dlc=4)
    assert value(res, "engine_torque") == 50.0
    assert value(res, "engine_speed") is None
    assert res.counts["short_dlc"] == 1


def test_out_of_order_frames_counted_and_sorted():
    t = [3.0, 1.0, 2.0]
    speeds = [0x0300, 0x0100, 0x0200]  # speed raw = 256 · t so the value tells the frame's time
    data = [[FF, s & 0xFF, s >> 8, FF, FF, FF, FF, FF] for s in speeds]
    res = decode_frames(make_frames(t, [j1939_id(0xFEF1, 0)] * 3, data))
    assert res.counts["out_of_order"] == 1
    tt, v = res.signals["wheel_speed"]
    np.testing.assert_array_equal(tt, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(v, [1.0, 2.0, 3.0])


def test_single_frame_driver_id_and_changes():
    di = [j1939_id(0xFE6B, 0xEE)] * 3
    data = [list(b"AB12**\xff\xff"), list(b"AB12**\xff\xff"), list(b"CD34**\xff\xff")]
    res = decode_frames(make_frames([0.0, 10.0, 20.0], di, data))
    assert res.driver_ids == [(0.0, "AB12"), (10.0, "AB12"), (20.0, "CD34")]
    assert driver_changes(res.driver_ids) == [(0.0, "AB12"), (20.0, "CD34")]
    trip = to_raw_trip(res, {"truck": "T1"})
    assert trip.meta["driver"] == "AB12" and trip.meta["truck"] == "T1"


def test_empty_batch():
    res = decode_frames(make_frames(np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 8), np.uint8)))
    assert res.counts["frames"] == 0 and not res.signals and not res.driver_ids


def test_input_frames_not_mutated():
    f = make_frames([2.0, 1.0], [j1939_id(0xFEF1, 0)] * 2, [[FF, 0, 1, FF, FF, FF, FF, FF]] * 2)
    before = (f.t_s.copy(), f.data.copy())
    decode_frames(f)
    np.testing.assert_array_equal(f.t_s, before[0])
    np.testing.assert_array_equal(f.data, before[1])


# ---------------------------------------------------------------- cross-check against cantools per frame

_DB = load_fms_dbc()
_MSGS = [m for m in fms_layout().values() if m.name != "VW"]  # VW maps by axle location, checked above


@settings(max_examples=150, deadline=None)
@given(
    msg_i=st.integers(0, len(_MSGS) - 1),
    payload=st.binary(min_size=8, max_size=8),
    sa=st.integers(0, 253),
    prio=st.integers(0, 7),
)
def test_vectorised_matches_cantools(msg_i, payload, sa, prio):
    """Every value we keep equals cantools' decode of the same bytes; every value we drop is one that
    cantools decodes outside the DBC's [minimum, maximum] (the J1939 valid range)."""
    layout = _MSGS[msg_i]
    msg = _DB.get_message_by_frame_id(layout.frame_id)
    ref = msg.decode(payload, decode_choices=False, scaling=True)
    res = decode_frames(make_frames([5.0], [j1939_id(layout.pgn, sa, prio)], [list(payload)]))
    from pipelines.can.decode import CANONICAL

    for s in msg.signals:
        name = CANONICAL.get((layout.name, s.name), f"{layout.name}.{s.name}")
        got = value(res, name)
        in_range = s.minimum - 1e-9 <= ref[s.name] <= s.maximum + 1e-9
        if got is None:
            assert not in_range, f"{s.name}: dropped {ref[s.name]} inside [{s.minimum}, {s.maximum}]"
        else:
            assert in_range
            assert got == pytest.approx(ref[s.name], rel=1e-12, abs=1e-9), s.name


_PGNS = [*fms_layout(), 0xFE6B, 0xFEEC, 0xEC00, 0xEB00, 0xFECA, 0xEF00, 0x1F004]


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0, 100), st.sampled_from(_PGNS), st.integers(0, 255), st.integers(0, 7), st.binary(max_size=8)
        ),
        max_size=60,
    )
)
def test_decode_never_raises_and_counts_add_up(rows):
    """Arbitrary frames (known, transport, unknown PGNs, any DLC, any order) decode without raising; every
    frame is counted exactly once and no decoded value is NaN or outside its signal's range."""
    if rows:
        t, p, sa, prio, payload = zip(*rows, strict=True)
        data = [list(b.ljust(8, b"\0")) for b in payload]
        f = make_frames(
            t, [j1939_id(pg, s, pr) for pg, s, pr in zip(p, sa, prio, strict=True)], data, [len(b) for b in payload]
        )
    else:
        f = make_frames(np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 8), np.uint8))
    res = decode_frames(f)
    c = res.counts
    assert c["frames"] == len(rows) == c["decoded"] + c["transport"] + c["unknown_pgn"]
    from pipelines.signals import SIGNALS

    for name, (tt, v) in res.signals.items():
        assert np.all(np.diff(tt) >= 0) and np.all(np.isfinite(v))
        assert np.all((v >= SIGNALS[name].lo - 1e-9) & (v <= SIGNALS[name].hi + 1e-9)), name
