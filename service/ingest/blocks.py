"""The binary layout of a stored sample block: msgpack ``{"s": {name: [t_bytes, v_bytes]}}``.

Timestamps and values are little-endian float64, so reading back is ``np.frombuffer`` — bit-exact
and zero-parse. Storage is left uncompressed: 20 Hz float timestamps and sensor noise compress
poorly, and the CPU is better spent on ingest.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import msgpack
import numpy as np
import numpy.typing as npt

Columns = Mapping[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]


def encode_block(signals: Columns) -> bytes:
    return msgpack.packb({"s": {n: [np.ascontiguousarray(t, "<f8").tobytes(), np.ascontiguousarray(v, "<f8")
                                    .tobytes()] for n, (t, v) in signals.items()}}, use_bin_type=True)


def decode_block(data: bytes, names: Iterable[str] | None = None
                 ) -> dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]:
    doc = msgpack.unpackb(data, raw=False)["s"]
    wanted = set(names) if names is not None else None
    return {n: (np.frombuffer(tv[0], "<f8"), np.frombuffer(tv[1], "<f8"))
            for n, tv in doc.items() if wanted is None or n in wanted}
