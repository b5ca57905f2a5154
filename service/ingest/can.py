"""Raw CAN frames in ingest (issue 11): decode a batch with the project FMS DBC, encode frames for storage.

Decoded frames become ordinary Table 2-1 signals (a ``source="can"`` sample block), so every
downstream step works unchanged; the raw frames are kept in ``can_blocks`` so a trip can be decoded
again after a DBC change (:func:`service.ingest.service.redecode_trip`). This module holds no SQL and
imports nothing of the service layer (the use cases live in :mod:`service.ingest.service`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from pipelines.can import decode as can_decode
from pipelines.can.frames import Frames


@dataclass(frozen=True)
class DecodedFrames:
    signals: dict[str, tuple[np.ndarray, np.ndarray]]
    counts: dict[str, int]
    driver_ids: list[tuple[float, str]] = field(default_factory=list)


def decode(frames: Frames, rejects: list[dict[str, Any]] | None = None) -> DecodedFrames:
    """Decode a batch; ``counts`` adds the frames rejected at parse time (``invalid``)."""
    res = can_decode.decode_frames(frames)
    counts = {k: int(v) for k, v in res.counts.items()}
    counts["invalid"] = len(rejects or [])
    order = np.diff(frames.t_s) < 0 if len(frames) > 1 else np.zeros(0, bool)
    counts["out_of_order"] = int(order.sum())
    signals = {n: (np.asarray(t, np.float64), np.asarray(v, np.float64)) for n, (t, v) in res.signals.items()}
    return DecodedFrames(signals, counts, can_decode.driver_changes(res.driver_ids))


def encode_frames(frames: Frames) -> bytes:
    return msgpack.packb(
        {
            "t": np.ascontiguousarray(frames.t_s, "<f8").tobytes(),
            "id": np.ascontiguousarray(frames.can_id, "<u4").tobytes(),
            "dlc": np.ascontiguousarray(frames.dlc, "u1").tobytes(),
            "d": np.ascontiguousarray(frames.data, "u1").tobytes(),
        },
        use_bin_type=True,
    )


def decode_stored_frames(data: bytes) -> Frames:
    d = msgpack.unpackb(data, raw=False)
    t = np.frombuffer(d["t"], "<f8").astype(np.float64)
    return Frames(
        t,
        np.frombuffer(d["id"], "<u4").astype(np.uint32),
        np.frombuffer(d["dlc"], "u1").copy(),
        np.frombuffer(d["d"], "u1").reshape(-1, 8).copy(),
    )


def driver_card(driver_ids: list[tuple[float, str]]) -> str | None:
    """The driver card number first seen on the bus (DI message), or None."""
    if not driver_ids:
        return None
    card = driver_ids[0][1].strip()
    return card or None


IMPORT_DEVICE_PREFIX = "import-"
