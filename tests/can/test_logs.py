"""CAN log readers: python-can-written candump/ASC/BLF files, Haulwise CSV, and the real MF4 truck log."""

from __future__ import annotations

import tempfile
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pipelines
from pipelines.can.decode import decode_frames
from pipelines.can.frames import j1939_id, make_frames
from pipelines.can.logs import CanLogError, log_format, read_can_log, read_can_log_report, write_can_csv

T0 = 1.6e9
MF4 = pipelines.DATA_DIR / "can" / "css-truck-idle-j1939.MF4"


def _messages():
    """EEC1 at 1000 rpm from two source addresses, plus frames every reader must skip."""
    eec1 = bytes([0xFF, 0xFF, 175, 0x40, 0x1F, 0xFF, 0xFF, 0xFF])  # 0x1F40 · 0.125 = 1000 rpm, 175 − 125 = 50 %
    return [
        can.Message(timestamp=T0 + 0.00, arbitration_id=0x0CF00400, is_extended_id=True, data=eec1, channel=0),
        can.Message(timestamp=T0 + 0.01, arbitration_id=0x0CF00401, is_extended_id=True, data=eec1, channel=0),
        can.Message(
            timestamp=T0 + 0.02, arbitration_id=0x18FEF100, is_extended_id=True, data=b"\xff\x00\x32", channel=0
        ),  # CCVS1 with DLC 3: 0x3200 / 256 = 50 km/h
        can.Message(timestamp=T0 + 0.03, arbitration_id=0x123, is_extended_id=False, data=b"\x01", channel=0),
        can.Message(timestamp=T0 + 0.04, arbitration_id=0x0, is_error_frame=True, channel=0),
    ]


@pytest.mark.parametrize(
    ("writer", "ext"), [(can.CanutilsLogWriter, "log"), (can.ASCWriter, "asc"), (can.BLFWriter, "blf")]
)
def test_python_can_formats(tmp_path, writer, ext):
    path = tmp_path / f"bus.{ext}"
    w = writer(str(path))
    for m in _messages():
        w.on_message_received(m)
    w.stop()
    frames, report = read_can_log_report(path)
    assert report.counts["kept"] == 3 and report.counts["standard_id"] == 1
    assert report.counts["error_frame"] + report.counts["standard_id"] + report.counts["kept"] == report.counts["read"]
    np.testing.assert_allclose(frames.t_s, T0 + np.array([0.0, 0.01, 0.02]), atol=1e-5)
    np.testing.assert_array_equal(frames.dlc, [8, 8, 3])
    res = decode_frames(frames)
    np.testing.assert_array_equal(res.signals["engine_speed"][1], [1000.0, 1000.0])
    np.testing.assert_array_equal(res.signals["wheel_speed"][1], [50.0])


_frames_st = st.lists(st.tuples(st.floats(1e9, 2e9), st.integers(0, (1 << 29) - 1), st.binary(max_size=8)), max_size=30)


@settings(max_examples=25, deadline=None)
@given(rows=_frames_st)
def test_csv_roundtrip_lossless(rows):
    f = (
        make_frames(
            [r[0] for r in rows],
            [r[1] for r in rows],
            [list(r[2].ljust(8, b"\0")) for r in rows],
            [len(r[2]) for r in rows],
        )
        if rows
        else make_frames([], [], np.zeros((0, 8)))
    )
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bus.csv"
        write_can_csv(f, path)
        g = read_can_log(path)
    np.testing.assert_array_equal(g.t_s, f.t_s)
    np.testing.assert_array_equal(g.can_id, f.can_id)
    np.testing.assert_array_equal(g.dlc, f.dlc)
    np.testing.assert_array_equal(g.data, f.data)


def test_csv_bad_rows_are_reported_not_raised(tmp_path):
    path = tmp_path / "bus.csv"
    path.write_text(
        "t_s,can_id,data\n"
        "1.0,0x0CF00400,FFFFAF401FFFFFFF\n"
        "nan,0CF00400,00\n"
        "2.0,zz,00\n"
        "3.0,20000000,00\n"  # 0x20000000 > 29 bits
        "4.0,0CF00400,000102030405060708\n"  # 9 bytes
        "5.0,0CF00400,\n"
    )  # DLC 0 is valid
    frames, report = read_can_log_report(path)
    assert len(frames) == 2 and report.counts["rejected"] == 4
    assert sorted(r["index"] for r in report.rejects) == [1, 2, 3, 4]
    assert decode_frames(frames).signals["engine_speed"][1].tolist() == [1000.0]


def test_csv_missing_column(tmp_path):
    path = tmp_path / "bus.csv"
    path.write_text("time,id,data\n1,2,00\n")
    with pytest.raises(CanLogError, match="lacks column"):
        read_can_log(path)


def test_format_from_extension_and_errors(tmp_path):
    assert log_format("x.MF4") == "mf4" and log_format("x.log") == "candump" and log_format("x", "blf") == "blf"
    with pytest.raises(CanLogError, match="extension"):
        log_format("x.trc")
    with pytest.raises(CanLogError, match="fmt"):
        log_format("x.log", "pcap")  # type: ignore[arg-type]
    with pytest.raises(CanLogError, match="does not exist"):
        read_can_log(tmp_path / "missing.log")


def test_real_mf4_truck_idle_log():
    """The CSS Electronics CANedge log: bus 1 is J1939 (29-bit), bus 2 a GNSS/IMU module (11-bit ids)."""
    frames, report = read_can_log_report(MF4)
    assert report.counts["standard_id"] > 0  # bus 2's 11-bit frames are skipped
    assert report.counts["kept"] == len(frames) > 40_000
    assert np.all(np.diff(frames.t_s) >= 0)
    assert 1.6e9 < frames.t_s[0] < 1.7e9  # 2021 epoch time from the MDF header start time
    assert len(read_can_log(MF4, channel=1)) == len(frames)  # all extended frames are on bus 1
    assert len(read_can_log(MF4, channel=2)) == 0
    res = decode_frames(frames)
    assert res.counts["error"] == 0 and res.counts["truncated_multipacket"] == 0
    assert res.counts["multipacket_messages"] > 0  # DM1 / engine configuration BAM sessions reassemble
    t, rpm = res.signals["engine_speed"]
    assert t.size > 10_000  # EEC1 at 100 Hz for 127 s
    assert 500 < np.median(rpm) < 800 and rpm.max() - rpm.min() < 50  # a steady diesel idle
    np.testing.assert_array_equal(res.signals["wheel_speed"][1], 0.0)  # parked
    assert np.all(res.extra["CCVS1.ParkingBrakeSwitch"][1] == 1.0)
    assert 60 < np.median(res.signals["coolant_temp"][1]) < 100
    assert 0 < np.median(res.signals["fuel_rate"][1]) < 6  # idle fuel rate [L/h]


def test_channel_filter_on_python_can_log(tmp_path):
    path = tmp_path / "bus.log"
    w = can.CanutilsLogWriter(str(path))
    for ch in (0, 1):
        w.on_message_received(
            can.Message(
                timestamp=T0 + ch,
                arbitration_id=j1939_id(0xF004, 0),
                is_extended_id=True,
                data=bytes(8),
                channel=f"can{ch}",
            )
        )
    w.stop()
    frames, report = read_can_log_report(path, channel="can1")
    assert len(frames) == 1 and report.counts["other_channel"] == 1
