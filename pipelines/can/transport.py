"""J1939 transport protocol: reassembly of multi-packet messages (BAM and passively observed RTS/CTS).

FMS parameter groups longer than 8 bytes — driver identification DI (PGN 0xFE6B) and vehicle
identification VI (PGN 0xFEEC) — are sent with the J1939-21 transport protocol (issue 11; the
driver identity is what thesis §2.1.2 keys trips on: one driver per truck, trip codes per truck).

Frames (all PDU1, so the identifier's PS byte is the destination address, 0xFF for broadcast)::

    TP.CM  PGN 0xEC00  byte 1 control (0x20 BAM, 0x10 RTS), bytes 2-3 total size [bytes, LE],
                       byte 4 number of packets, byte 5 reserved / max packets, bytes 6-8 PGN (LE)
    TP.DT  PGN 0xEB00  byte 1 sequence number 1…n, bytes 2-8 data (7 bytes per packet)

A session is keyed by (source address, destination address): a TP.DT belongs to the latest TP.CM of
the same key before it. The transport layer is the one place where the source address matters.
A session is complete when packets 1…n all arrive with no gap longer than ``t1_s`` (J1939-21 T1,
750 ms); otherwise it counts as truncated and yields nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipelines.can.frames import Frames

#: transport protocol connection management / data transfer PGNs (J1939-21)
PGN_TP_CM = 0xEC00
PGN_TP_DT = 0xEB00
#: FMS multi-packet parameter groups
PGN_DI = 0xFE6B
PGN_VI = 0xFEEC
#: TP.CM control bytes that open a transfer
TP_BAM = 0x20
TP_RTS = 0x10
#: J1939-21 limits: at most 255 packets of 7 bytes; T1 = 750 ms between packets
MAX_TP_SIZE = 1785
DEFAULT_T1_S = 0.75
#: bytes of payload per TP.DT packet
DT_PAYLOAD = 7


@dataclass(frozen=True)
class MultiPacket:
    """One reassembled transport message: completion time [epoch s], PGN, source address, payload."""

    t_s: float
    pgn: int
    source_address: int
    payload: bytes


@dataclass(frozen=True)
class TransportResult:
    """Reassembled messages plus counts: ``multipacket_messages``, ``truncated_multipacket``,
    ``malformed_multipacket`` (an announcement whose size and packet count disagree),
    ``orphan_transport`` (TP.DT frames outside any announced session)."""

    messages: tuple[MultiPacket, ...]
    counts: dict[str, int]


def reassemble(frames: Frames, t1_s: float = DEFAULT_T1_S) -> TransportResult:
    """Reassemble all BAM / RTS transport sessions in ``frames`` (any PGN they announce).

    Parameters
    ----------
    frames : a frame batch in any order (sessions are rebuilt in time order, stable)
    t1_s : longest allowed gap between consecutive packets of one session [s] (J1939-21 T1)

    Returns
    -------
    TransportResult with the messages sorted by completion time.
    """
    pgn = frames.pgn
    key = (frames.can_id & np.uint32(0xFFFF)).astype(np.int64)  # DA << 8 | SA
    ctrl = frames.data[:, 0]
    is_cm = (pgn == PGN_TP_CM) & ((ctrl == TP_BAM) | (ctrl == TP_RTS)) & (frames.dlc >= 8)
    is_dt = (pgn == PGN_TP_DT) & (frames.dlc >= 2)
    cm = np.flatnonzero(is_cm)
    dt = np.flatnonzero(is_dt)
    counts = {"multipacket_messages": 0, "truncated_multipacket": 0, "malformed_multipacket": 0, "orphan_transport": 0}
    if cm.size == 0:
        counts["orphan_transport"] = int(dt.size)
        return TransportResult((), counts)
    # sessions sorted by (key, time); each DT goes to the latest CM of its key at or before it
    cm = cm[np.lexsort((frames.t_s[cm], key[cm]))]
    dt = dt[np.lexsort((frames.t_s[dt], key[dt]))]
    cm_key, cm_t = key[cm], frames.t_s[cm]
    dt_key, dt_t = key[dt], frames.t_s[dt]
    # composite sort position: sessions of one key are contiguous, so search within the key's block
    block_lo = np.searchsorted(cm_key, dt_key, side="left")
    block_hi = np.searchsorted(cm_key, dt_key, side="right")
    owner = np.full(dt.size, -1, np.int64)
    has_block = block_hi > block_lo
    for k in np.unique(dt_key[has_block]):  # loop over address pairs (a handful), not over frames
        sel = np.flatnonzero(dt_key == k)
        lo, hi = int(block_lo[sel[0]]), int(block_hi[sel[0]])
        pos = np.searchsorted(cm_t[lo:hi], dt_t[sel], side="right") - 1
        owner[sel] = np.where(pos >= 0, lo + pos, -1)
    counts["orphan_transport"] = int(np.count_nonzero(owner < 0))
    data = frames.data
    messages: list[MultiPacket] = []
    dt_order = np.argsort(owner, kind="stable")  # DTs grouped per session, time order inside
    owner_sorted = owner[dt_order]
    starts = np.searchsorted(owner_sorted, np.arange(cm.size), side="left")
    ends = np.searchsorted(owner_sorted, np.arange(cm.size), side="right")
    for s in range(cm.size):  # loop over sessions (a few per minute on an FMS bus)
        row = data[cm[s]]
        size = int(row[1]) | (int(row[2]) << 8)
        n_packets = int(row[3])
        announced = int(row[5]) | (int(row[6]) << 8) | (int(row[7]) << 16)
        if not 0 < size <= MAX_TP_SIZE or n_packets != -(-size // DT_PAYLOAD):
            counts["malformed_multipacket"] += 1
            continue
        mine = dt[dt_order[starts[s] : ends[s]]]
        t_seq = np.concatenate(([cm_t[s]], frames.t_s[mine]))
        gaps = np.diff(t_seq) > t1_s
        if gaps.any():
            mine = mine[: int(np.argmax(gaps))]  # packets after a T1 timeout do not belong here
        seq = data[mine, 0].astype(np.int64)
        wanted = (seq >= 1) & (seq <= n_packets)
        mine, seq = mine[wanted], seq[wanted]
        uniq_seq, first = np.unique(seq, return_index=True)  # first copy of each sequence number
        if uniq_seq.size != n_packets:
            counts["truncated_multipacket"] += 1
            continue
        body = data[mine[first], 1:8].reshape(-1)[:size].tobytes()
        done = float(frames.t_s[mine[first]].max())
        messages.append(MultiPacket(done, announced, int(frames.can_id[cm[s]] & 0xFF), body))
        counts["multipacket_messages"] += 1
    messages.sort(key=lambda m: m.t_s)
    return TransportResult(tuple(messages), counts)


def parse_identification(payload: bytes) -> tuple[str, ...]:
    """Split a DI / VI payload into its ``*``-delimited ASCII fields (FMS-Standard DI and VI).

    DI is ``driver 1 identification * driver 2 identification *``; VI is ``VIN *``. Trailing padding
    (0xFF / NUL) and whitespace are removed; non-ASCII bytes are replaced.
    """
    text = payload.rstrip(b"\xff\x00").decode("ascii", errors="replace")
    fields = text.split("*")
    if fields and fields[-1].strip() == "":
        fields = fields[:-1]
    return tuple(f.strip() for f in fields)


def bam_frames_payload(pgn: int, payload: bytes) -> tuple[bytes, list[bytes]]:
    """The TP.CM (BAM) payload and TP.DT payloads announcing and carrying ``payload`` for ``pgn``.

    Unused bytes of the last packet are 0xFF (J1939-21). Raises ``ValueError`` for an empty or
    oversized payload.
    """
    if not 0 < len(payload) <= MAX_TP_SIZE:
        raise ValueError(f"transport payload must be 1…{MAX_TP_SIZE} bytes, got {len(payload)}")
    n = -(-len(payload) // DT_PAYLOAD)
    cm = bytes(
        [TP_BAM, len(payload) & 0xFF, len(payload) >> 8, n, 0xFF, pgn & 0xFF, (pgn >> 8) & 0xFF, (pgn >> 16) & 0xFF]
    )
    padded = payload + b"\xff" * (n * DT_PAYLOAD - len(payload))
    dts = [bytes([i + 1]) + padded[DT_PAYLOAD * i : DT_PAYLOAD * (i + 1)] for i in range(n)]
    return cm, dts
