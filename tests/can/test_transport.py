"""J1939 BAM / RTS reassembly of DI and VI, truncated and interleaved sessions (hand-built frames)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.can.decode import decode_frames
from pipelines.can.frames import concat_frames, make_frames
from pipelines.can.transport import parse_identification, reassemble

FF = 0xFF


def bam(
    pgn: int,
    payload: bytes,
    sa: int,
    t0: float,
    gap: float = 0.05,
    drop: tuple[int, ...] = (),
    control: int = 0x20,
    da: int = 0xFF,
):
    """A TP.CM + TP.DT sequence built byte by byte from the J1939-21 layout (not via the encoder)."""
    n = (len(payload) + 6) // 7
    cm = [
        control,
        len(payload) & 0xFF,
        len(payload) >> 8,
        n,
        FF if control == 0x20 else n,
        pgn & 0xFF,
        (pgn >> 8) & 0xFF,
        pgn >> 16,
    ]
    rows, ids, ts = [cm], [0x1CEC0000 | (da << 8) | sa], [t0]
    padded = payload + b"\xff" * (7 * n - len(payload))
    for i in range(n):
        if i + 1 in drop:
            continue
        rows.append([i + 1, *padded[7 * i : 7 * i + 7]])
        ids.append(0x1CEB0000 | (da << 8) | sa)
        ts.append(t0 + gap * (i + 1))
    return make_frames(ts, ids, rows)


DRIVER = b"NB00012345678901**"  # 18 bytes → 3 packets


def test_bam_driver_identification():
    res = decode_frames(bam(0xFE6B, DRIVER, 0xEE, 100.0))
    assert res.driver_ids == [(100.15, "NB00012345678901")]
    assert res.counts["multipacket_messages"] == 1 and res.counts["transport"] == 4
    assert res.counts["unknown_pgn"] == 0


def test_bam_vehicle_identification():
    res = decode_frames(bam(0xFEEC, b"XLRTEH4300G123456*", 0x17, 5.0))
    assert res.vehicle_ids == [(5.0 + 0.15, "XLRTEH4300G123456")]


def test_rts_session_observed_passively():
    res = decode_frames(bam(0xFE6B, DRIVER, 0xEE, 1.0, control=0x10, da=0x21))
    assert [d for _, d in res.driver_ids] == ["NB00012345678901"]


def test_missing_packet_is_truncated():
    res = decode_frames(bam(0xFE6B, DRIVER, 0xEE, 1.0, drop=(2,)))
    assert res.driver_ids == [] and res.counts["truncated_multipacket"] == 1


def test_gap_longer_than_t1_truncates():
    res = decode_frames(bam(0xFE6B, DRIVER, 0xEE, 1.0, gap=1.0))  # 1 s between packets > T1 = 750 ms
    assert res.driver_ids == [] and res.counts["truncated_multipacket"] == 1


def test_new_announcement_aborts_previous_session():
    first = bam(0xFE6B, DRIVER, 0xEE, 1.0, drop=(3,))
    second = bam(0xFE6B, b"SECOND-DRIVER-ID**", 0xEE, 1.2)
    res = decode_frames(concat_frames([first, second]))
    assert [d for _, d in res.driver_ids] == ["SECOND-DRIVER-ID"]
    assert res.counts["truncated_multipacket"] == 1


def test_interleaved_sessions_from_two_sources():
    a = bam(0xFE6B, DRIVER, 0xEE, 1.0, gap=0.1)
    b = bam(0xFEEC, b"VIN0000000000TEST*", 0x17, 1.05, gap=0.1)
    both = concat_frames([a, b]).sorted_by_time()
    res = decode_frames(both)
    assert [d for _, d in res.driver_ids] == ["NB00012345678901"]
    assert [v for _, v in res.vehicle_ids] == ["VIN0000000000TEST"]


def test_malformed_announcement_and_orphans():
    bad = make_frames([0.0], [0x1CECFF00], [[0x20, 18, 0, 9, FF, 0x6B, 0xFE, 0x00]])  # 18 bytes ≠ 9 packets
    orphan = make_frames([5.0], [0x1CEBFF01], [[1, 65, 66, 67, 68, 69, 70, 71]])
    r = reassemble(concat_frames([bad, orphan]))
    assert r.counts["malformed_multipacket"] == 1 and r.counts["orphan_transport"] == 1 and r.messages == ()


def test_other_pgns_reassembled_but_not_identification():
    res = decode_frames(bam(0xFECA, bytes(range(18)), 0x00, 0.0))  # DM1
    assert res.counts["multipacket_messages"] == 1 and res.driver_ids == [] and res.vehicle_ids == []


def test_parse_identification():
    assert parse_identification(b"AB*CD*\xff\xff") == ("AB", "CD")
    assert parse_identification(b"AB**") == ("AB", "")
    assert parse_identification(b"VIN123*") == ("VIN123",)


@settings(max_examples=60, deadline=None)
@given(payload=st.binary(min_size=9, max_size=300), sa=st.integers(0, 253), t0=st.floats(0, 1e9))
def test_bam_reassembly_recovers_payload(payload, sa, t0):
    r = reassemble(bam(0xFEEC, payload, sa, t0))
    assert len(r.messages) == 1
    m = r.messages[0]
    assert m.payload == payload and m.source_address == sa and m.pgn == 0xFEEC
    assert np.isclose(m.t_s, t0 + 0.05 * ((len(payload) + 6) // 7))
