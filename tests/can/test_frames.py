"""Frames batch, J1939 identifier fields (PDU1 vs PDU2) and the wire-form parser."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.can.frames import (
    CanFrameError,
    Frames,
    WireFormatError,
    frames_from_wire,
    frames_to_wire,
    frames_window,
    j1939_id,
    make_frames,
    pgn_of,
)


@pytest.mark.parametrize(
    ("can_id", "pgn"),
    [
        (0x0CF00400, 0xF004),  # EEC1, priority 3, SA 0x00: PDU2 (PF 0xF0 = 240)
        (0x18FEF117, 0xFEF1),  # CCVS1 from the instrument cluster 0x17
        (0x18FD0900, 0xFD09),  # HRLFC
        (0x1CECFF00, 0xEC00),  # TP.CM broadcast: PDU1 (PF 0xEC), PS = destination 0xFF not in the PGN
        (0x1CEB2100, 0xEB00),  # TP.DT to destination 0x21
        (0x18EF2103, 0xEF00),  # proprietary A, PDU1
        (0x0DF00400, 0x1F004),  # data page bit set
        (0x03F00400, 0x3F004),  # extended data page and data page set
    ],
)
def test_pgn_hand_cases(can_id, pgn):
    assert int(pgn_of(can_id)) == pgn


@given(pgn=st.integers(0, (1 << 18) - 1), sa=st.integers(0, 255), prio=st.integers(0, 7), da=st.integers(0, 255))
def test_pgn_roundtrip_independent_of_priority_and_address(pgn, sa, prio, da):
    ident = j1939_id(pgn, sa, prio, destination=da)
    assert 0 <= ident < (1 << 29)
    pf = (pgn >> 8) & 0xFF
    expected = pgn if pf >= 240 else pgn & 0x3FF00  # PDU1 PGNs have a zero low byte
    assert int(pgn_of(ident)) == expected
    assert ident & 0xFF == sa and ident >> 26 == prio
    if pf < 240:
        assert (ident >> 8) & 0xFF == da


def test_j1939_id_rejects_out_of_range():
    with pytest.raises(CanFrameError, match="pgn"):
        j1939_id(1 << 18, 0)
    with pytest.raises(CanFrameError, match="priority"):
        j1939_id(0xF004, 0, priority=8)


def test_frames_validates_dtype_and_shape():
    with pytest.raises(CanFrameError, match="data"):
        Frames(np.zeros(2), np.zeros(2, np.uint32), np.zeros(2, np.uint8), np.zeros((2, 7), np.uint8))
    with pytest.raises(CanFrameError, match="can_id"):
        Frames(np.zeros(2), np.zeros(2, np.int64), np.zeros(2, np.uint8), np.zeros((2, 8), np.uint8))


def test_make_frames_pads_and_clears_bytes_beyond_dlc():
    f = make_frames([1.0], [0x18FEF100], [[1, 2, 3, 4, 5, 6, 7, 8]], dlc=[3])
    np.testing.assert_array_equal(f.data[0], [1, 2, 3, 0, 0, 0, 0, 0])
    with pytest.raises(CanFrameError, match="29-bit"):
        make_frames([1.0], [1 << 29], [[0]])


def test_wire_parse_valid():
    obj = {"t": [1.5, 1.0], "id": [0x18FEF100, 0x0CF00400], "data": ["FF0032", "00112233445566aa"]}
    f, rejects = frames_from_wire(obj)
    assert rejects == []
    np.testing.assert_array_equal(f.t_s, [1.5, 1.0])  # order kept
    np.testing.assert_array_equal(f.can_id, [0x18FEF100, 0x0CF00400])
    np.testing.assert_array_equal(f.dlc, [3, 8])
    np.testing.assert_array_equal(f.data[0], [0xFF, 0x00, 0x32, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(f.data[1], [0x00, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0xAA])


def test_wire_rejects_each_bad_field():
    obj = {
        "t": [0.0, float("nan"), 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, "8", 9.0, 10.0],
        "id": [0x100, 0x100, -1, 1 << 29, 3.0, 0x100, 0x100, 0x100, 0x100, True, 0x1FFFFFFF],
        "data": ["00", "00", "00", "00", "00", "0" * 18, "0g", "abc", "00", "00", ""],
    }
    f, rejects = frames_from_wire(obj)
    by_index = {r["index"]: r for r in rejects}
    assert sorted(by_index) == [1, 2, 3, 4, 5, 6, 7, 8, 9]
    assert by_index[1]["field"] == "t" and by_index[8]["field"] == "t"
    assert all(by_index[i]["field"] == "id" for i in (2, 3, 4, 9))
    assert "29-bit" in by_index[3]["reason"]
    assert by_index[5]["field"] == "data" and "DLC 9 > 8" in by_index[5]["reason"]
    assert by_index[6]["field"] == "data" and by_index[7]["field"] == "data"
    assert len(f) == 2  # frames 0 and 10 (DLC 0 is a valid frame)
    np.testing.assert_array_equal(f.dlc, [1, 0])


@pytest.mark.parametrize(
    "obj",
    [
        [1, 2, 3],
        {"t": [1.0], "id": [1]},
        {"t": 1.0, "id": [1], "data": ["00"]},
        {"t": [1.0, 2.0], "id": [1], "data": ["00"]},
    ],
)
def test_wire_structural_errors_raise(obj):
    with pytest.raises(WireFormatError):
        frames_from_wire(obj)


_frame = st.tuples(st.floats(1e9, 2e9, allow_nan=False), st.integers(0, (1 << 29) - 1), st.binary(max_size=8))


@given(st.lists(_frame, max_size=40))
def test_wire_roundtrip_lossless(frames):
    obj = {"t": [f[0] for f in frames], "id": [f[1] for f in frames], "data": [f[2].hex() for f in frames]}
    parsed, rejects = frames_from_wire(obj)
    assert rejects == []
    assert frames_to_wire(parsed) == obj


_junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(1 << 40), 1 << 40),
    st.just(10**400),
    st.floats(),
    st.text(max_size=20),
    st.binary(max_size=10),
    st.lists(st.integers(), max_size=2),
)


@settings(max_examples=200)
@given(st.lists(st.tuples(_junk, _junk, _junk), max_size=20))
def test_wire_never_raises_on_frame_content(rows):
    obj = {"t": [r[0] for r in rows], "id": [r[1] for r in rows], "data": [r[2] for r in rows]}
    f, rejects = frames_from_wire(obj)
    assert len(f) + len(rejects) == len(rows)
    assert all(set(r) == {"index", "field", "reason"} for r in rejects)
    assert np.all(np.isfinite(f.t_s)) and np.all(f.dlc <= 8)
    kept = sorted(set(range(len(rows))) - {r["index"] for r in rejects})
    for j, i in enumerate(kept):  # every kept frame is exactly the input frame
        assert f.can_id[j] == rows[i][1] and math.isclose(f.t_s[j], float(rows[i][0]))
        assert f.data[j, : f.dlc[j]].tobytes().hex() == rows[i][2].lower()


def test_frames_window_partitions_a_batch():
    f = make_frames([0.0, 5.0, 10.0, 12.0, 9.99], [1, 2, 3, 4, 5], [[0]] * 5)
    parts = [frames_window(f, None, 5.0), frames_window(f, 5.0, 10.0), frames_window(f, 10.0, None)]
    assert [p.can_id.tolist() for p in parts] == [[1], [2, 5], [3, 4]]
