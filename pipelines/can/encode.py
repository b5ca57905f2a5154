"""Encoding canonical FMS signals into raw J1939 frames with the project DBC (the emulator's FMS port).

The inverse of :mod:`pipelines.can.decode`: a trip's FMS signals (thesis Table 2-1, §2.1.1, wire
units) become the FMS parameter groups of ``fms.dbc``, so the emulator can act as a raw-frame logger
and the ingest round trip (issue 11) can be checked: ``decode_frames(encode_trip(trip))`` returns the
trip's signals to each signal's resolution.

Rates: one frame of a parameter group at every time at which any of its member signals has a sample
(union of their timestamps), so frames come at the trip's native rates (Table 2-1 rates in the
emulator). A member signal without a sample at that time is sent as J1939 "not available" (all ones),
as are DBC parameters without a canonical signal (cruise set speed, gears …) and unused bits. Values
are quantised with ``raw = round((value − offset) / scale)`` and clipped to the valid raw range.
Two samples of one signal at the same timestamp share one frame, so only the later one survives.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from pipelines.can.dbc import MessageLayout, fms_layout
from pipelines.can.decode import CANONICAL, VW_LOCATION, VW_MESSAGE, VW_WEIGHT
from pipelines.can.frames import MAX_DLC, Frames, concat_frames, empty_frames, j1939_id
from pipelines.can.transport import PGN_DI, PGN_TP_CM, PGN_TP_DT, PGN_VI, bam_frames_payload
from pipelines.tripdata import RawTrip

FloatArray = npt.NDArray[np.float64]

#: interval of the DI / VI broadcasts the encoder emits [s]
DEFAULT_IDENT_PERIOD_S = 10.0
#: spacing of TP.DT packets within one BAM transfer [s] (J1939-21: 50…200 ms)
BAM_PACKET_GAP_S = 0.05
#: source address of the tachograph (J1939 preferred address 0xEE), sender of DI
TACHOGRAPH_SA = 0xEE
#: axles with a canonical weight signal
ENCODED_AXLES = (1, 2, 3)


def quantise(values: npt.ArrayLike, scale: float, offset: float, max_valid: int, na_raw: int) -> npt.NDArray[np.uint64]:
    """Raw J1939 values for physical ``values``: ``round((v − offset)/scale)`` clipped to 0…``max_valid``.

    NaN becomes ``na_raw`` (not available).
    """
    v = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(v)
    r = np.clip(np.rint((np.where(finite, v, offset) - offset) / scale), 0, max_valid)
    return np.where(finite, r, na_raw).astype(np.uint64)


def encode_message(
    msg: MessageLayout, t_s: npt.ArrayLike, values: Mapping[str, npt.ArrayLike], can_id: int | None = None
) -> Frames:
    """Frames of parameter group ``msg`` at times ``t_s`` [epoch s] (vectorised inverse of decoding).

    Parameters
    ----------
    msg : the message layout (bit positions from the DBC)
    t_s : frame times [epoch s]
    values : DBC signal name → physical values (DBC unit), one per frame; NaN or an absent signal is
        sent as not available
    can_id : identifier to send with (the DBC's frame id by default)

    Raises
    ------
    KeyError
        for a signal name that the message does not have; ``ValueError`` for a length mismatch.
    """
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    n = t.size
    word = np.full(n, np.uint64(0xFFFFFFFFFFFFFFFF))  # unused bits are sent as ones (J1939-71)
    for name in values:
        msg.signal(name)  # raises KeyError naming the message's signals
    for sig in msg.signals:
        if sig.name in values:
            v = np.asarray(values[sig.name], dtype=np.float64).reshape(-1)
            if v.size != n:
                raise ValueError(f"{msg.name}.{sig.name}: {v.size} values for {n} frame times")
        else:
            v = np.full(n, np.nan)
        raw = quantise(v, sig.scale, sig.offset, sig.limits.max_valid, sig.mask)  # all ones = not available
        field_mask = np.uint64(sig.mask << sig.start_bit)
        word = (word & ~field_mask) | (raw << np.uint64(sig.start_bit))
    data = word.astype("<u8").view(np.uint8).reshape(n, MAX_DLC)
    ident = msg.frame_id if can_id is None else can_id
    return Frames(t.copy(), np.full(n, ident, np.uint32), np.full(n, MAX_DLC, np.uint8), data.copy())


def _message_ids(layout: Mapping[int, MessageLayout], rng: np.random.Generator | None) -> dict[str, int]:
    """Identifier per message: the DBC's, or with ``rng`` a random priority and source address."""
    if rng is None:
        return {m.name: m.frame_id for m in layout.values()}
    return {m.name: j1939_id(m.pgn, int(rng.integers(0, 254)), int(rng.integers(0, 8))) for m in layout.values()}


def _union_grid(series: Mapping[str, tuple[FloatArray, FloatArray]]) -> tuple[FloatArray, dict[str, FloatArray]]:
    """Union of the series' times and each series' values on it (NaN where it has no sample)."""
    grid = np.unique(np.concatenate([t for t, _ in series.values()]))
    on_grid: dict[str, FloatArray] = {}
    for name, (t, v) in series.items():
        out = np.full(grid.size, np.nan)
        out[np.searchsorted(grid, t)] = v
        on_grid[name] = out
    return grid, on_grid


def identification_frames(pgn: int, text: str, t_s: npt.ArrayLike, source_address: int) -> Frames:
    """DI / VI broadcasts of ``text`` (ASCII) at times ``t_s`` [epoch s], BAM when longer than 8 bytes.

    A payload of up to 8 bytes goes out as one frame of the PGN itself (padded with 0xFF), as J1939
    requires; longer ones as a TP.CM BAM announcement followed by TP.DT packets 50 ms apart.
    """
    payload = text.encode("ascii", errors="replace")
    times = np.asarray(t_s, dtype=np.float64).reshape(-1)
    if times.size == 0:
        return empty_frames()
    if len(payload) <= MAX_DLC:
        row = np.frombuffer(payload.ljust(MAX_DLC, b"\xff"), np.uint8)
        return Frames(
            times.copy(),
            np.full(times.size, j1939_id(pgn, source_address, 6), np.uint32),
            np.full(times.size, MAX_DLC, np.uint8),
            np.tile(row, (times.size, 1)),
        )
    cm, dts = bam_frames_payload(pgn, payload)
    per = 1 + len(dts)
    rows = np.frombuffer(b"".join([cm, *dts]), np.uint8).reshape(per, MAX_DLC)
    ids = np.array(
        [j1939_id(PGN_TP_CM, source_address, 7)] + [j1939_id(PGN_TP_DT, source_address, 7)] * len(dts), np.uint32
    )
    t = (times[:, None] + BAM_PACKET_GAP_S * np.arange(per)[None, :]).reshape(-1)
    return Frames(t, np.tile(ids, times.size), np.full(t.size, MAX_DLC, np.uint8), np.tile(rows, (times.size, 1)))


def encode_trip(
    raw: RawTrip, rng: np.random.Generator | None = None, ident_period_s: float = DEFAULT_IDENT_PERIOD_S
) -> Frames:
    """The raw FMS frames a truck's bus would carry for ``raw``'s FMS signals (issue 11 emulator).

    Parameters
    ----------
    raw : trip with canonical Table 2-1 signals in wire units; non-FMS signals are ignored.
        ``meta["driver"]`` (str) is broadcast as DI ``"<driver>**"`` and ``meta["vin"]`` as VI
        ``"<vin>*"`` every ``ident_period_s`` from the trip start.
    rng : when given, every parameter group is sent with a random priority and source address
        (trucks differ in both), exercising the decoder's PGN-only matching; the DBC identifiers
        otherwise.
    ident_period_s : interval of the DI / VI broadcasts [s]

    Returns
    -------
    Frames in time order (stable).
    """
    if not ident_period_s > 0:
        raise ValueError(f"ident_period_s must be > 0 s, got {ident_period_s!r}")
    layout = fms_layout()
    ids = _message_ids(layout, rng)
    by_message: dict[str, dict[str, str]] = {}
    for (msg_name, sig_name), canon in CANONICAL.items():
        by_message.setdefault(msg_name, {})[sig_name] = canon
    batches: list[Frames] = []
    for msg in layout.values():
        if msg.name == VW_MESSAGE:
            for axle in ENCODED_AXLES:
                s = raw.get(f"axle{axle}_weight")
                if s is not None:
                    loc = np.full(len(s), float(axle << 4))
                    batches.append(encode_message(msg, s.t_s, {VW_LOCATION: loc, VW_WEIGHT: s.values}, ids[msg.name]))
            continue
        members = {sig: raw.get(canon) for sig, canon in by_message.get(msg.name, {}).items()}
        present = {sig: (s.t_s, s.values) for sig, s in members.items() if s is not None}
        if not present:
            continue
        grid, on_grid = _union_grid(present)
        batches.append(encode_message(msg, grid, on_grid, ids[msg.name]))
    t0, t1 = raw.t_start_s, raw.t_end_s
    if np.isfinite(t0):
        times = t0 + ident_period_s * np.arange(int(np.floor((t1 - t0) / ident_period_s)) + 1)
        sa = TACHOGRAPH_SA if rng is None else int(rng.integers(0, 254))
        driver, vin = raw.meta.get("driver"), raw.meta.get("vin")
        if isinstance(driver, str) and driver:
            batches.append(identification_frames(PGN_DI, f"{driver}**", times, sa))
        if isinstance(vin, str) and vin:
            batches.append(identification_frames(PGN_VI, f"{vin}*", times + ident_period_s / 2, sa))
    if not batches:
        return empty_frames()
    return concat_frames(batches).sorted_by_time()
