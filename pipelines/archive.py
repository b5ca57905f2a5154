"""Trip archives: one MCAP file per trip, lossless and fast to read back (issue 4 item 1).

Layout of an archive
--------------------
* One MCAP **channel per signal group** — ``fms_fast`` (FMS signals at ≥ 10 Hz), ``fms_slow``
  (FMS signals below 10 Hz), ``gps`` (phone position, altitude, bearing, speed), ``imu`` (phone
  accelerometer) and ``events`` (the logger's ``ignition`` on/off events). Channel metadata lists
  the group's signals.
* One embedded **schema**, ``haulwise_msgs/msg/SignalBlock`` in ``ros2msg`` syntax with ``cdr``
  message encoding, so standard MCAP tooling (``mcap`` CLI, Foxglove, the ``mcap-ros2-support``
  decoder) can read the messages::

      string signal      # canonical Table 2-1 name
      string unit        # wire unit
      float64[] t_s      # epoch seconds
      float64[] values   # wire-unit values

  A message carries one signal's samples of one time block (:data:`BLOCK_S` seconds); its
  ``log_time`` is the block's first timestamp in nanoseconds (clipped at 0).
* One **metadata record** ``haulwise.trip`` holding ``RawTrip.meta``: each value JSON-encoded
  (so numbers, strings, booleans, ``None``, lists and dicts round-trip; tuples come back as lists),
  plus the record ``haulwise.signals`` with the signal order.

The payloads are raw little-endian float64 arrays inside CDR, so reading is ``numpy.frombuffer``
per block, not per-sample parsing; a read-back is bit-identical to what was written (NaNs included).
"""

from __future__ import annotations

import io
import json
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any, Final

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from pipelines.signals import SIGNALS, Source
from pipelines.tripdata import RawTrip, SignalSeries

#: seconds of samples per MCAP message (per signal)
BLOCK_S: Final = 600.0
SCHEMA_NAME: Final = "haulwise_msgs/msg/SignalBlock"
SCHEMA_TEXT: Final = (
    "# Haulwise signal block: samples of one thesis Table 2-1 signal in wire units\n"
    "string signal\nstring unit\nfloat64[] t_s\nfloat64[] values\n"
)
META_RECORD: Final = "haulwise.trip"
ORDER_RECORD: Final = "haulwise.signals"
PROFILE: Final = "haulwise-trip-v1"
GROUPS: Final = ("fms_fast", "fms_slow", "gps", "imu", "events")
_CDR_LE_HEADER: Final = b"\x00\x01\x00\x00"


class ArchiveError(ValueError):
    """An archive cannot be written or read (bad meta value, not a Haulwise MCAP file, corrupt block)."""


def signal_group(name: str) -> str:
    """The MCAP channel (signal group) a Table 2-1 signal is archived on."""
    s = SIGNALS[name]
    if name == "ignition":
        return "events"
    if s.source is Source.PHONE:
        return "imu" if name.startswith("accel_") else "gps"
    return "fms_fast" if s.rate_hz >= 10 else "fms_slow"


def _pad(n: int, align: int) -> int:
    return (-n) % align


def encode_block(signal: str, unit: str, t_s: np.ndarray, values: np.ndarray) -> bytes:
    """CDR (little-endian) encoding of one ``SignalBlock`` message.

    Alignment is relative to the byte after the 4-byte encapsulation header, as CDR requires.
    """
    parts: list[bytes] = []
    pos = 0
    for text in (signal, unit):
        raw = text.encode("utf-8") + b"\x00"
        pad = _pad(pos, 4)
        parts.append(b"\x00" * pad + struct.pack("<I", len(raw)) + raw)
        pos += pad + 4 + len(raw)
    for arr in (t_s, values):
        pad = _pad(pos, 4)
        parts.append(b"\x00" * pad + struct.pack("<I", arr.shape[0]))
        pos += pad + 4
        pad = _pad(pos, 8) if arr.shape[0] else 0
        data = np.ascontiguousarray(arr, dtype="<f8").tobytes()
        parts.append(b"\x00" * pad + data)
        pos += pad + len(data)
    return _CDR_LE_HEADER + b"".join(parts)


def decode_block(data: bytes) -> tuple[str, np.ndarray, np.ndarray]:
    """Decode a ``SignalBlock`` payload into ``(signal, t_s, values)`` (arrays are copies, float64)."""
    if data[:4] != _CDR_LE_HEADER:
        raise ArchiveError(f"SignalBlock payload: expected CDR little-endian header 00 01 00 00, got {data[:4].hex()}")
    body = memoryview(data)[4:]
    pos = 0
    texts: list[str] = []
    for _ in range(2):
        pos += _pad(pos, 4)
        (n,) = struct.unpack_from("<I", body, pos)
        pos += 4
        texts.append(bytes(body[pos : pos + n - 1]).decode("utf-8"))
        pos += n
    arrays: list[np.ndarray] = []
    for _ in range(2):
        pos += _pad(pos, 4)
        (n,) = struct.unpack_from("<I", body, pos)
        pos += 4
        if n:
            pos += _pad(pos, 8)
        if pos + 8 * n > len(body):
            raise ArchiveError(
                f"SignalBlock for {texts[0]!r} truncated: needs {8 * n} bytes at {pos}, payload has {len(body)}"
            )
        arrays.append(np.frombuffer(body, dtype="<f8", count=n, offset=pos).astype(np.float64))
        pos += 8 * n
    return texts[0], arrays[0], arrays[1]


def _meta_record(meta: Mapping[str, object]) -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in meta.items():
        try:
            out[str(key)] = json.dumps(value, sort_keys=True, allow_nan=True)
        except TypeError as exc:
            raise ArchiveError(
                f"RawTrip.meta[{key!r}] = {value!r} is not JSON-serialisable; expected numbers, "
                "strings, booleans, None, lists or dicts"
            ) from exc
    return out


def _block_edges(t_s: np.ndarray, block_s: float) -> np.ndarray:
    """Start indices of the time blocks of ``t_s`` (sorted), always including 0."""
    if t_s.shape[0] == 0:
        return np.zeros(1, dtype=np.int64)
    finite = np.isfinite(t_s)
    if not finite.all():  # non-finite timestamps: one block, kept verbatim
        return np.zeros(1, dtype=np.int64)
    k = np.floor((t_s - t_s[0]) / block_s).astype(np.int64)
    starts = np.flatnonzero(np.diff(k, prepend=k[0] - 1) != 0)
    return starts


def _log_time_ns(t: float) -> int:
    if not np.isfinite(t) or t <= 0:
        return 0
    return int(min(t * 1e9, 2**63 - 1))


def write_archive(
    trip: RawTrip, path: str | Path | IO[bytes], *, block_s: float = BLOCK_S, compression: str = "zstd"
) -> None:
    """Write ``trip`` as one MCAP file (layout in the module docstring).

    Parameters
    ----------
    trip : the raw trip; its signals (wire units) and ``meta`` are stored losslessly
    path : file path or a writable binary stream
    block_s : seconds of samples per message [s]
    compression : MCAP chunk compression, ``"zstd"``, ``"lz4"`` or ``"none"``

    Raises
    ------
    ArchiveError
        if a ``meta`` value is not JSON-serialisable, or ``compression``/``block_s`` are invalid.
    """
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}.get(compression)
    if comp is None:
        raise ArchiveError(f"compression={compression!r}; expected 'zstd', 'lz4' or 'none'")
    if not block_s > 0:
        raise ArchiveError(f"block_s={block_s!r}; expected a positive number of seconds")
    meta = _meta_record(trip.meta)
    own = isinstance(path, str | Path)
    fh: IO[bytes] = open(path, "wb") if isinstance(path, str | Path) else path  # noqa: SIM115
    try:
        w = Writer(fh, compression=comp, chunk_size=4 * 1024 * 1024)
        w.start(profile=PROFILE, library="haulwise")
        schema_id = w.register_schema(SCHEMA_NAME, "ros2msg", SCHEMA_TEXT.encode())
        names = list(trip.signals)
        channels: dict[str, int] = {}
        for group in GROUPS:
            members = [n for n in names if signal_group(n) == group]
            if members:
                channels[group] = w.register_channel(group, "cdr", schema_id, {"signals": ",".join(members)})
        # messages in time order of their blocks (stable by signal order) so the file is time-indexed
        pending: list[tuple[int, int, str, int, int]] = []
        for i, name in enumerate(names):
            s = trip.signals[name]
            starts = _block_edges(s.t_s, block_s)
            ends = np.append(starts[1:], len(s))
            for lo, hi in zip(starts.tolist(), ends.tolist(), strict=True):
                t_first = float(s.t_s[lo]) if hi > lo else 0.0
                pending.append((_log_time_ns(t_first), i, name, lo, hi))
        pending.sort(key=lambda p: (p[0], p[1]))
        for seq, (log_ns, _, name, lo, hi) in enumerate(pending):
            s = trip.signals[name]
            payload = encode_block(name, SIGNALS[name].wire_unit, s.t_s[lo:hi], s.values[lo:hi])
            w.add_message(
                channels[signal_group(name)], log_time=log_ns, data=payload, publish_time=log_ns, sequence=seq
            )
        w.add_metadata(ORDER_RECORD, {"order": ",".join(names)})
        w.add_metadata(META_RECORD, meta)
        w.finish()
    finally:
        if own:
            fh.close()


def _open(path_or_url: str | Path | IO[bytes]) -> tuple[IO[bytes], bool]:
    if isinstance(path_or_url, Path):
        return open(path_or_url, "rb"), True
    if isinstance(path_or_url, str):
        if "://" in path_or_url and not path_or_url.startswith("file://"):
            import fsspec

            with fsspec.open(path_or_url, "rb") as remote:
                return io.BytesIO(remote.read()), True
        local = path_or_url.removeprefix("file://")
        return open(local, "rb"), True
    return path_or_url, False


def read_archive(path_or_url: str | Path | IO[bytes]) -> RawTrip:
    """Read an archive written by :func:`write_archive` back into a :class:`RawTrip`.

    Parameters
    ----------
    path_or_url : local path, ``file://`` path, any fsspec URL (``s3://…``, ``memory://…``) or a binary stream

    Raises
    ------
    ArchiveError
        if the file is not a Haulwise trip archive (wrong schema) or a block is corrupt.
    FileNotFoundError
        if the path does not exist.
    """
    fh, own = _open(path_or_url)
    try:
        data = fh.read()
    finally:
        if own:
            fh.close()
    blocks: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    try:
        reader = make_reader(io.BytesIO(data))
        for schema, _channel, message in reader.iter_messages(log_time_order=False):
            if schema is None or schema.name != SCHEMA_NAME:
                raise ArchiveError(f"message with schema {getattr(schema, 'name', None)!r}; expected {SCHEMA_NAME!r}")
            name, t, v = decode_block(message.data)
            blocks.setdefault(name, []).append((t, v))
        meta_raw: dict[str, str] = {}
        order: list[str] = []
        for record in reader.iter_metadata():
            if record.name == META_RECORD:
                meta_raw = dict(record.metadata)
            elif record.name == ORDER_RECORD:
                order = [n for n in record.metadata.get("order", "").split(",") if n]
    except ArchiveError:
        raise
    except Exception as exc:  # the mcap reader raises its own types for malformed files
        raise ArchiveError(f"{path_or_url!r} is not a readable MCAP trip archive: {exc}") from exc
    names = order + sorted(set(blocks) - set(order))
    signals: dict[str, SignalSeries] = {}
    for name in names:
        parts = blocks.get(name, [])
        if not parts:
            t = v = np.zeros(0, dtype=np.float64)
        elif len(parts) == 1:
            t, v = parts[0]
        else:
            t = np.concatenate([p[0] for p in parts])
            v = np.concatenate([p[1] for p in parts])
        signals[name] = SignalSeries(t, v)
    meta: dict[str, Any] = {k: json.loads(val) for k, val in meta_raw.items()}
    return RawTrip(signals, meta)
