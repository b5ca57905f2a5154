"""The FMS PTO governor state (CCVS1 byte 7 bits 1-5, SPN 976) as the ``pto_state`` signal (issue 15)."""

from __future__ import annotations

import numpy as np
import pytest

from pipelines.can.decode import decode_frames
from pipelines.can.encode import encode_trip
from pipelines.can.frames import j1939_id, make_frames
from pipelines.tripdata import RawTrip, SignalSeries

FF = 0xFF


def _ccvs1(byte7: int) -> dict:
    data = [FF] * 8
    data[6] = byte7
    return decode_frames(make_frames([100.0], [j1939_id(0xFEF1, 0x00, 6)], [data])).signals


@pytest.mark.parametrize(("byte7", "state"), [(0xE0, 0.0), (0xE5, 5.0), (0xE3, 3.0), (0xFD, 29.0)])
def test_pto_state_decodes_from_ccvs1_byte_7(byte7, state):
    sig = _ccvs1(byte7)
    assert sig["pto_state"][1].tolist() == [state]


@pytest.mark.parametrize("byte7", [0xFF, 0xFE])  # 31 not available, 30 error (5-bit J1939 field)
def test_pto_state_not_available_or_error_is_missing(byte7):
    assert "pto_state" not in _ccvs1(byte7)


def test_pto_state_round_trips_through_the_project_dbc():
    t = 1.6e9 + np.arange(0.0, 20.0, 0.1)
    v = np.where((t - t[0] > 5) & (t - t[0] < 12), 5.0, 0.0)
    raw = RawTrip({"pto_state": SignalSeries(t, v), "wheel_speed": SignalSeries(t, np.zeros_like(t))}, {})
    got = decode_frames(encode_trip(raw)).signals["pto_state"]
    assert np.array_equal(got[0], t) and np.array_equal(got[1], v)
