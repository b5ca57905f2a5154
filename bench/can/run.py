"""Benchmark: vectorised FMS decode throughput on a synthetic 1-hour 250 kbit/s J1939 bus log.

Baseline, measured in the same run: plain ``cantools`` ``db.decode_message`` called per frame (after a
per-frame PGN → DBC frame-id lookup, since cantools matches full identifiers) on a slice of the same
log; its frames/s is extrapolated from the slice. Figures are medians of repeated runs.

Run: ``.venv/bin/python bench/can/run.py [--minutes 60] [--repeats 5]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import cantools.database
import numpy as np

from pipelines.can.dbc import fms_layout, load_fms_dbc
from pipelines.can.decode import decode_frames
from pipelines.can.encode import encode_message, identification_frames
from pipelines.can.frames import Frames, concat_frames, frames_from_wire, frames_to_wire, make_frames, pgn_of
from pipelines.can.transport import PGN_DI

#: FMS parameter groups and their periods [s] on the bus (FMS-Standard rates; EEC1 at 10 ms as in the
#: real CSS truck log, VDC2 at 10 ms per FMS v04)
PERIODS_S = {
    "EEC1": 0.01,
    "VDC2": 0.01,
    "EEC2": 0.05,
    "TCO1": 0.05,
    "CCVS1": 0.1,
    "LFE1": 0.1,
    "ETC2": 0.1,
    "ERC1": 0.1,
    "ET1": 1.0,
    "AMB": 1.0,
    "LFC1": 1.0,
    "HRLFC": 1.0,
    "VDHR": 1.0,
    "VW": 1.0 / 3,
    "AIR1": 1.0,
    "AT1T1I": 1.0,
    "CVW": 10.0,
}
BITRATE_BPS = 250_000
BUS_LOAD = 0.5
#: bits on the wire of one 29-bit identifier frame with 8 data bytes incl. typical stuff bits
BITS_PER_FRAME = 140


def synthetic_bus_log(duration_s: float, rng: np.random.Generator) -> Frames:
    """FMS traffic at FMS-Standard rates with random in-range values (2 % not available), a DI BAM
    every 10 s, and other J1939 PGNs filling the bus to ``BUS_LOAD`` of 250 kbit/s; time-sorted."""
    layout = {m.name: m for m in fms_layout().values()}
    batches: list[Frames] = []
    for name, period in PERIODS_S.items():
        msg = layout[name]
        n = int(duration_s / period)
        t = rng.uniform(0, period) + period * np.arange(n) + rng.normal(0, 2e-4, n)
        values = {}
        for s in msg.signals:
            hi = s.limits.max_valid * s.scale + s.offset
            v = rng.uniform(s.offset, hi, n)
            if s.length < 8:
                v = np.round(v)
            v[rng.random(n) < 0.02] = np.nan
            values[s.name] = v
        batches.append(encode_message(msg, t, values))
    batches.append(identification_frames(PGN_DI, "NB00012345678901**", np.arange(0, duration_s, 10.0), 0xEE))
    fms_frames = sum(len(b) for b in batches)
    n_other = max(int(duration_s * BITRATE_BPS * BUS_LOAD / BITS_PER_FRAME) - fms_frames, 0)
    other_pgns = np.array([0xFECA, 0xFEDF, 0xF00E, 0xF00F, 0xFDA3, 0xFCE1, 0xFE92, 0xFF10, 0xFF21, 0xFD94])
    ids = (
        (np.uint32(6) << np.uint32(26))
        | (rng.choice(other_pgns, n_other).astype(np.uint32) << np.uint32(8))
        | rng.integers(0, 254, n_other).astype(np.uint32)
    )
    batches.append(make_frames(rng.uniform(0, duration_s, n_other), ids, rng.integers(0, 256, (n_other, 8))))
    log = concat_frames(batches).sorted_by_time()
    return Frames(log.t_s + 1.7e9, log.can_id.copy(), log.dlc.copy(), log.data.copy())


def cantools_per_frame(
    frames: Frames, db: cantools.database.can.Database, pgn_to_id: dict[int, int]
) -> tuple[int, float]:
    """Decode frame by frame with ``db.decode_message``; returns (frames decoded, seconds)."""
    ids = frames.can_id.tolist()
    payloads = [row[:n].tobytes() for row, n in zip(frames.data, frames.dlc.tolist(), strict=True)]
    t = time.perf_counter()
    decoded = 0
    for ident, payload in zip(ids, payloads, strict=True):
        pf = (ident >> 16) & 0xFF
        pgn = ((ident >> 8) & 0x3FF00) | (((ident >> 8) & 0xFF) if pf >= 240 else 0)
        fid = pgn_to_id.get(pgn)
        if fid is not None:
            db.decode_message(fid, payload, decode_choices=False)
            decoded += 1
    return decoded, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline-frames", type=int, default=20_000)
    args = ap.parse_args()
    rng = np.random.default_rng(11)
    t = time.perf_counter()
    log = synthetic_bus_log(60.0 * args.minutes, rng)
    fms = np.isin(pgn_of(log.can_id), list(fms_layout()))
    print(
        f"synthetic log: {args.minutes:g} min, {len(log):,} frames ({len(log) / (60 * args.minutes):,.0f}/s, "
        f"{np.count_nonzero(fms):,} FMS), built in {time.perf_counter() - t:.1f} s"
    )
    decode_frames(log)  # warm-up (DBC parse, caches)
    times = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        res = decode_frames(log)
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    ours = len(log) / med
    print(
        f"vectorised decode_frames: median {med:.3f} s over {args.repeats} runs -> {ours:,.0f} frames/s "
        f"({res.counts['samples']:,} samples, {len(res.driver_ids)} DI messages)"
    )
    db = load_fms_dbc()
    pgn_to_id = {m.pgn: m.frame_id for m in fms_layout().values()}
    start = len(log) // 2
    sl = log.take(np.arange(start, min(start + args.baseline_frames, len(log))))
    base_times = []
    for _ in range(3):
        n_dec, dt = cantools_per_frame(sl, db, pgn_to_id)
        base_times.append(dt)
    base_med = statistics.median(base_times)
    base = len(sl) / base_med
    print(
        f"cantools decode_message per frame: median {base_med:.3f} s for {len(sl):,} frames ({n_dec:,} FMS) "
        f"over 3 runs -> {base:,.0f} frames/s (full log would take {len(log) / base:,.0f} s)"
    )
    print(
        f"ratio vectorised / cantools: {ours / base:,.1f}x; target >= 500,000 frames/s: "
        f"{'met' if ours >= 500_000 else 'NOT met'}"
    )
    # the same comparison on FMS frames only (every frame is decoded, no unknown-PGN shortcut)
    only = log.take(np.flatnonzero(fms))
    ft = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        decode_frames(only)
        ft.append(time.perf_counter() - t)
    ours_fms = len(only) / statistics.median(ft)
    sl_fms = only.take(np.arange(len(only) // 2, min(len(only) // 2 + args.baseline_frames, len(only))))
    base_fms = len(sl_fms) / statistics.median([cantools_per_frame(sl_fms, db, pgn_to_id)[1] for _ in range(3)])
    print(
        f"FMS frames only ({len(only):,}): vectorised {ours_fms:,.0f} frames/s, cantools {base_fms:,.0f} frames/s, "
        f"ratio {ours_fms / base_fms:,.1f}x"
    )
    wire_sl = log.take(np.arange(0, min(9000, len(log))))  # about one 10 s ingest packet
    obj = frames_to_wire(wire_sl)
    wt = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        frames_from_wire(obj)
        wt.append(time.perf_counter() - t)
    print(
        f"frames_from_wire (one ~10 s packet, {len(wire_sl):,} frames): median {statistics.median(wt) * 1e3:.1f} ms "
        f"-> {len(wire_sl) / statistics.median(wt):,.0f} frames/s"
    )


if __name__ == "__main__":
    main()
