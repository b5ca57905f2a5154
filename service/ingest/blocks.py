"""The binary layout of a stored sample block: an LZ4 frame of msgpack ``{"s": {name: [t_bytes, v_bytes]}}``.

Timestamps and values are little-endian float64, so reading back is ``np.frombuffer`` — bit-exact.
LZ4 (≈ 0.05–0.3 ms per 10 s packet) shrinks a block 1.7–2.6× (regular timestamps, quantised FMS
values), which halves the database's TOAST and WAL work per packet; zlib would compress more but
costs ~2 ms per packet of ingest CPU. Uncompressed blocks (no LZ4 magic) are read as well.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import lz4.frame
import msgpack
import numpy as np
import numpy.typing as npt

Columns = Mapping[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]


LZ4_MAGIC = b"\x04\x22\x4d\x18"


def encode_block(signals: Columns) -> bytes:
    raw = msgpack.packb(
        {
            "s": {
                n: [np.ascontiguousarray(t, "<f8").tobytes(), np.ascontiguousarray(v, "<f8").tobytes()]
                for n, (t, v) in signals.items()
            }
        },
        use_bin_type=True,
    )
    return bytes(lz4.frame.compress(raw, compression_level=0))


def decode_block(
    data: bytes, names: Iterable[str] | None = None
) -> dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]:
    if data[:4] == LZ4_MAGIC:
        data = lz4.frame.decompress(data)
    doc = msgpack.unpackb(data, raw=False)["s"]
    wanted = set(names) if names is not None else None
    return {
        n: (np.frombuffer(tv[0], "<f8"), np.frombuffer(tv[1], "<f8"))
        for n, tv in doc.items()
        if wanted is None or n in wanted
    }
