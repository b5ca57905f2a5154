"""Raw CAN frame batches: the columnar :class:`Frames` type, J1939 identifier fields, the wire form.

A logger that does not decode the FMS port forwards the raw 29-bit extended CAN frames it sees (issue
11; thesis §2.1.1, Fig 2-1: the SRF logger reads the truck's FMS port, whose signals are listed in
Table 2-1). Haulwise keeps such frames losslessly as a :class:`Frames` batch of numpy columns and
decodes them with :mod:`pipelines.can.decode`.

J1939 identifier (29 bits, SAE J1939-21 layout, as restated in the FMS-Standard)::

    bits 26-28 priority | 25 EDP | 24 DP | 16-23 PF (PDU format) | 8-15 PS (PDU specific) | 0-7 SA

``PF < 240`` is PDU1 (PS is a destination address, the PGN's low byte is 0); ``PF >= 240`` is PDU2
(PS is the group extension and part of the PGN).

Wire form inside an ingest packet (``pipelines.packets``)::

    "can_frames": {"t": [epoch s, ...], "id": [29-bit int, ...], "data": ["hex", ...]}

with ``DLC = len(hex) / 2``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
U32Array = npt.NDArray[np.uint32]
U8Array = npt.NDArray[np.uint8]

#: largest 29-bit extended identifier
MAX_EXTENDED_ID = (1 << 29) - 1
#: classic CAN payload length [bytes]
MAX_DLC = 8
#: PDU format values at or above this are PDU2 (broadcast, PS = group extension), J1939-21
PDU2_MIN_PF = 240


class CanFrameError(ValueError):
    """Base class of raw-CAN input errors (a ``ValueError``)."""


class WireFormatError(CanFrameError):
    """A ``can_frames`` object that is structurally wrong (not per-frame bad data)."""


@dataclass(frozen=True)
class Frames:
    """A batch of raw CAN frames as numpy columns (n frames).

    Attributes
    ----------
    t_s : float64 (n,) — receive time [epoch s]
    can_id : uint32 (n,) — 29-bit extended identifier (priority, PGN, source address)
    dlc : uint8 (n,) — data length code [bytes], 0…8
    data : uint8 (n, 8) — payload, zero-padded beyond ``dlc``

    Functions of this package never write into a batch's arrays; they return new batches.
    """

    t_s: FloatArray
    can_id: U32Array
    dlc: U8Array
    data: U8Array

    def __post_init__(self) -> None:
        n = self.t_s.shape[0] if self.t_s.ndim == 1 else -1
        checks = (
            ("t_s", self.t_s, np.float64, (n,)),
            ("can_id", self.can_id, np.uint32, (n,)),
            ("dlc", self.dlc, np.uint8, (n,)),
            ("data", self.data, np.uint8, (n, MAX_DLC)),
        )
        for name, arr, dtype, shape in checks:
            if not isinstance(arr, np.ndarray) or arr.dtype != dtype or arr.shape != shape:
                got = (arr.dtype, arr.shape) if isinstance(arr, np.ndarray) else type(arr).__name__
                raise CanFrameError(f"Frames.{name} must be a {np.dtype(dtype)} array of shape {shape}, got {got}")

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def pgn(self) -> U32Array:
        """Parameter group number of every frame (see :func:`pgn_of`)."""
        return pgn_of(self.can_id)

    @property
    def source_address(self) -> U8Array:
        """J1939 source address (identifier bits 0-7) of every frame."""
        return (self.can_id & np.uint32(0xFF)).astype(np.uint8)

    def take(self, index: npt.ArrayLike) -> Frames:
        """A new batch with the frames at ``index`` (integer indices or a boolean mask)."""
        idx = np.asarray(index)
        return Frames(self.t_s[idx].copy(), self.can_id[idx].copy(), self.dlc[idx].copy(), self.data[idx].copy())

    def sorted_by_time(self) -> Frames:
        """A new batch in non-decreasing time order (stable, so equal times keep bus order)."""
        return self.take(np.argsort(self.t_s, kind="stable"))


def frames_window(frames: Frames, t0_s: float | None = None, t1_s: float | None = None) -> Frames:
    """The frames with ``t0_s <= t_s < t1_s`` [epoch s] (either bound optional), in batch order.

    Used to cut an emulated bus into the ~10 s ingest packets of :func:`pipelines.packets.packetize`.
    """
    keep = np.ones(len(frames), bool)
    if t0_s is not None:
        keep &= frames.t_s >= t0_s
    if t1_s is not None:
        keep &= frames.t_s < t1_s
    return frames.take(keep)


def empty_frames() -> Frames:
    """A batch with no frames."""
    return Frames(np.zeros(0), np.zeros(0, np.uint32), np.zeros(0, np.uint8), np.zeros((0, MAX_DLC), np.uint8))


def make_frames(
    t_s: npt.ArrayLike, can_id: npt.ArrayLike, data: npt.ArrayLike, dlc: npt.ArrayLike | None = None
) -> Frames:
    """Build a :class:`Frames` batch from array-likes, padding ``data`` to 8 bytes per frame.

    Parameters
    ----------
    t_s : receive times [epoch s]
    can_id : 29-bit identifiers
    data : (n, k) bytes with ``k <= 8``
    dlc : payload lengths [bytes]; ``k`` for every frame when omitted

    Raises
    ------
    CanFrameError
        if an identifier exceeds 29 bits, a DLC exceeds 8 or the shapes disagree.
    """
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    ids = np.asarray(can_id, dtype=np.int64).reshape(-1)
    d = np.asarray(data, dtype=np.uint8)
    if d.ndim != 2 or d.shape[0] != t.shape[0] or d.shape[1] > MAX_DLC:
        raise CanFrameError(f"data must have shape (n={t.shape[0]}, k<=8), got {d.shape}")
    if ids.shape != t.shape:
        raise CanFrameError(f"can_id must have {t.shape[0]} entries, got {ids.shape[0]}")
    if ids.size and (ids.min() < 0 or ids.max() > MAX_EXTENDED_ID):
        raise CanFrameError(f"can_id must be 29-bit (0…{MAX_EXTENDED_ID:#x}), got range {ids.min():#x}…{ids.max():#x}")
    lens = np.full(t.shape, d.shape[1], np.int64) if dlc is None else np.asarray(dlc, np.int64).reshape(-1)
    if lens.shape != t.shape or (lens.size and (lens.min() < 0 or lens.max() > MAX_DLC)):
        raise CanFrameError(f"dlc must be {t.shape[0]} values in 0…8, got {lens!r}")
    padded = np.zeros((t.shape[0], MAX_DLC), np.uint8)
    padded[:, : d.shape[1]] = d
    padded[np.arange(MAX_DLC)[None, :] >= lens[:, None]] = 0  # bytes beyond the DLC are not data
    return Frames(t.copy(), ids.astype(np.uint32), lens.astype(np.uint8), padded)


def concat_frames(batches: Sequence[Frames]) -> Frames:
    """Concatenate batches in the given order (no re-sorting)."""
    if not batches:
        return empty_frames()
    return Frames(
        np.concatenate([b.t_s for b in batches]),
        np.concatenate([b.can_id for b in batches]),
        np.concatenate([b.dlc for b in batches]),
        np.concatenate([b.data for b in batches]),
    )


def pgn_of(can_id: npt.ArrayLike) -> U32Array:
    """Parameter group number of 29-bit J1939 identifiers (J1939-21, restated in FMS-Standard §3).

    ``PGN = EDP·2¹⁷ + DP·2¹⁶ + PF·2⁸ + (PS if PF >= 240 else 0)``: in PDU1 frames (PF < 240) PS is a
    destination address and not part of the PGN. Priority (bits 26-28) and source address (bits 0-7)
    never enter the PGN, so decoding does not depend on them (they differ per truck maker).
    """
    ids = np.asarray(can_id, dtype=np.uint32)
    pf = (ids >> np.uint32(16)) & np.uint32(0xFF)
    high = (ids >> np.uint32(8)) & np.uint32(0x3FF00)  # EDP, DP, PF
    ps = (ids >> np.uint32(8)) & np.uint32(0xFF)
    return (high | np.where(pf >= PDU2_MIN_PF, ps, np.uint32(0))).astype(np.uint32)


def j1939_id(pgn: int, source_address: int, priority: int = 6, destination: int = 0xFF) -> int:
    """Compose a 29-bit identifier from a PGN, source address, priority and (PDU1) destination address.

    Raises
    ------
    CanFrameError
        if a field is out of range (PGN > 18 bits, address > 255, priority > 7).
    """
    if not 0 <= pgn < (1 << 18):
        raise CanFrameError(f"pgn must be an 18-bit number, got {pgn!r}")
    if not 0 <= source_address <= 0xFF or not 0 <= destination <= 0xFF:
        raise CanFrameError(f"addresses must be 0…255, got source {source_address!r}, destination {destination!r}")
    if not 0 <= priority <= 7:
        raise CanFrameError(f"priority must be 0…7, got {priority!r}")
    pf = (pgn >> 8) & 0xFF
    if pf < PDU2_MIN_PF:
        pgn = (pgn & 0x3FF00) | destination
    return (priority << 26) | (pgn << 8) | source_address


# --------------------------------------------------------------------------------------------- wire form

_HEX = frozenset("0123456789abcdefABCDEF")


def _is_int(x: object) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool | np.bool_)


def _is_finite_number(x: object) -> bool:
    if not isinstance(x, int | float | np.integer | np.floating) or isinstance(x, bool | np.bool_):
        return False
    try:
        return math.isfinite(float(x))
    except OverflowError:  # an integer too large for a float
        return False


def _frame_reject(t: object, ident: object, hexdata: object) -> tuple[str, str] | None:
    """The first problem with one wire frame as ``(field, reason)``, or ``None`` if it is valid."""
    if not _is_finite_number(t):
        return "t", f"timestamp must be a finite number of epoch seconds, got {t!r}"
    if not _is_int(ident):
        return "id", f"identifier must be an integer, got {ident!r}"
    if not 0 <= int(ident) <= MAX_EXTENDED_ID:  # type: ignore[call-overload]
        return "id", f"identifier must be a 29-bit extended id 0…{MAX_EXTENDED_ID:#x}, got {ident!r}"
    if not isinstance(hexdata, str):
        return "data", f"data must be a hex string, got {type(hexdata).__name__}"
    if len(hexdata) % 2 or not _HEX.issuperset(hexdata):
        return "data", f"data must be an even-length hex string, got {hexdata!r}"
    if len(hexdata) > 2 * MAX_DLC:
        return "data", f"DLC {len(hexdata) // 2} > 8: classic CAN frames carry at most 8 bytes"
    return None


def frames_from_wire(obj: Mapping[str, Any]) -> tuple[Frames, list[dict[str, Any]]]:
    """Parse a packet's ``can_frames`` object into a :class:`Frames` batch plus per-frame rejects.

    Valid frames are kept in their original order (also when timestamps go backwards; the decoder
    counts that). A frame is rejected — never raised on — for a non-finite or non-numeric timestamp,
    an identifier that is not an integer in 0…2²⁹−1, data that is not an even-length hex string, or a
    DLC above 8.

    Parameters
    ----------
    obj : ``{"t": [...], "id": [...], "data": [...]}`` with equally long lists

    Returns
    -------
    (Frames, rejects) where each reject is ``{"index": i, "field": "t" | "id" | "data", "reason": str}``.

    Raises
    ------
    WireFormatError
        only when ``obj`` itself is structurally wrong (not a mapping, a key missing, a column not a
        list, columns of different lengths).
    """
    if not isinstance(obj, Mapping):
        raise WireFormatError(f"can_frames must be an object with keys t, id, data; got {type(obj).__name__}")
    missing = [k for k in ("t", "id", "data") if k not in obj]
    if missing:
        raise WireFormatError(f"can_frames lacks key(s) {missing}; expected t, id, data")
    cols = {k: obj[k] for k in ("t", "id", "data")}
    for k, v in cols.items():
        if not isinstance(v, list | tuple):
            raise WireFormatError(f"can_frames.{k} must be a list, got {type(v).__name__}")
    lengths = {k: len(v) for k, v in cols.items()}
    if len(set(lengths.values())) != 1:
        raise WireFormatError(f"can_frames columns must have equal lengths, got {lengths}")
    t_list, id_list, hex_list = cols["t"], cols["id"], cols["data"]
    fast = _parse_all_valid(t_list, id_list, hex_list)
    if fast is not None:
        return fast, []
    rejects: list[dict[str, Any]] = []
    keep: list[int] = []
    for i, (t, ident, h) in enumerate(zip(t_list, id_list, hex_list, strict=True)):
        problem = _frame_reject(t, ident, h)
        if problem is None:
            keep.append(i)
        else:
            rejects.append({"index": i, "field": problem[0], "reason": problem[1]})
    frames = _build([float(t_list[i]) for i in keep], [int(id_list[i]) for i in keep], [hex_list[i] for i in keep])
    return frames, rejects


def _build(t: list[float], ids: list[int], hexes: list[str]) -> Frames:
    """Frames from validated wire columns (hex strings of even length <= 16)."""
    n = len(hexes)
    dlc = np.fromiter(map(len, hexes), dtype=np.int64, count=n) // 2
    data = np.zeros((n, MAX_DLC), np.uint8)
    flat = np.frombuffer(bytes.fromhex("".join(hexes)), dtype=np.uint8)
    rows = np.repeat(np.arange(n), dlc)
    cols_idx = np.arange(flat.size) - np.repeat(np.cumsum(dlc) - dlc, dlc)
    data[rows, cols_idx] = flat
    return Frames(
        np.asarray(t, np.float64).reshape(n),
        np.asarray(ids, np.int64).astype(np.uint32).reshape(n),
        dlc.astype(np.uint8),
        data,
    )


def _parse_all_valid(t_list: Sequence[Any], id_list: Sequence[Any], hex_list: Sequence[Any]) -> Frames | None:
    """Vectorised parse when every frame is valid (the normal case); ``None`` sends the caller to the
    per-frame checks that name each problem."""
    if (
        not set(map(type, t_list)) <= {float, int}
        or not set(map(type, id_list)) <= {int}
        or not set(map(type, hex_list)) <= {str}
    ):
        return None
    try:
        t = np.asarray(t_list, dtype=np.float64)
        ids = np.asarray(id_list, dtype=np.int64)
        flat_len = len(bytes.fromhex("".join(hex_list)))
    except (OverflowError, ValueError):
        return None
    lens = np.fromiter(map(len, hex_list), dtype=np.int64, count=len(hex_list))
    if not (
        np.all(np.isfinite(t))
        and np.all((ids >= 0) & (ids <= MAX_EXTENDED_ID))
        and np.all(lens % 2 == 0)
        and np.all(lens <= 2 * MAX_DLC)
        and flat_len * 2 == int(lens.sum())
    ):
        return None  # (the length check catches whitespace that bytes.fromhex would skip)
    return _build(t.tolist(), ids.tolist(), list(hex_list))


def frames_to_wire(frames: Frames) -> dict[str, list[Any]]:
    """The wire form of a batch (inverse of :func:`frames_from_wire`; lossless, keeps order)."""
    allhex = frames.data.tobytes().hex()  # one conversion, then slice 16 hex digits per frame
    hexes = [allhex[16 * i : 16 * i + 2 * n] for i, n in enumerate(frames.dlc.tolist())]
    return {"t": frames.t_s.tolist(), "id": frames.can_id.astype(np.int64).tolist(), "data": hexes}
