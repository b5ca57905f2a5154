"""Ingest schemas: the validated packet the decoder hands on, the reply, and the documented wire models.

:class:`ParsedPacket` is a frozen dataclass of numpy arrays, not a pydantic model: validating 5,000+
samples per packet element by element in pydantic would cost more than the rest of the request
(the decoder in :mod:`service.ingest.wire` validates whole arrays at once). The pydantic models
below document the JSON wire format in OpenAPI and shape the reply.
"""

from __future__ import annotations

import functools
import hashlib
import math
import struct
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, Field

Columns = dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]


@dataclass(frozen=True)
class ParsedPacket:
    """A validated packet: per-signal float64 arrays in wire units, ignition events, raw CAN frames."""

    seq: int
    signals: Columns
    ignition: list[tuple[float, bool]] = field(default_factory=list)
    can_frames: Any = None  # pipelines.can.Frames of the valid raw frames, time-ordered as sent
    can_rejects: list[dict[str, Any]] = field(default_factory=list)  # frames dropped, with reasons
    sent_at: float | None = None
    truck: str | None = None  # optional registration the logger believes it is installed in

    @functools.cached_property
    def n_samples(self) -> int:
        return sum(int(t.shape[0]) for t, _ in self.signals.values())

    @functools.cached_property
    def time_range(self) -> tuple[float, float]:
        """First and last time of anything in the packet (samples, events, frames) [epoch s]."""
        lo, hi = math.inf, -math.inf
        for ts, _ in self.signals.values():
            if ts.shape[0]:
                lo, hi = min(lo, float(ts[0])), max(hi, float(ts[-1]))
        for t_ev, _on in self.ignition:
            lo, hi = min(lo, t_ev), max(hi, t_ev)
        if self.can_frames is not None and len(self.can_frames):
            lo = min(lo, float(np.min(self.can_frames.t_s)))
            hi = max(hi, float(np.max(self.can_frames.t_s)))
        return lo, hi

    def content_hash(self) -> str:
        """SHA-256 of the packet's content (not of its encoding, not of ``sent_at``), so a retried packet
        is recognised whether it was re-sent as JSON, msgpack or gzip.

        The byte sequence hashed is fixed (stored hashes of earlier packets must keep matching): seq,
        then per signal in name order its name, length, timestamps and values as little-endian float64,
        the ignition events, the CAN frames."""
        h = hashlib.sha256()
        h.update(struct.pack("<q", self.seq))
        for name in sorted(self.signals):
            t, v = self.signals[name]
            h.update(name.encode())
            h.update(struct.pack("<q", t.shape[0]))
            h.update(np.ascontiguousarray(t, "<f8").data)
            h.update(np.ascontiguousarray(v, "<f8").data)
        for t_s, on in sorted(self.ignition):
            h.update(struct.pack("<d?", t_s, on))
        if self.can_frames is not None:
            f = self.can_frames
            h.update(b"can")
            for arr, dt in ((f.t_s, "<f8"), (f.can_id, "<u4"), (f.dlc, "u1"), (f.data, "u1")):
                h.update(np.ascontiguousarray(arr, dt).tobytes())
            h.update(str(len(self.can_rejects)).encode())
        return h.hexdigest()


# ------------------------------------------------------------------------------ documented wire format


class SignalColumns(BaseModel):
    t: list[float] = Field(description="sample timestamps, epoch seconds, non-decreasing (numbers only)")
    v: list[float] = Field(description="values in the signal's wire unit (pipelines.signals; numbers only)")


class IgnitionEvent(BaseModel):
    t: float = Field(description="epoch seconds")
    on: bool


class CanFrames(BaseModel):
    t: list[float] = Field(description="frame timestamps, epoch seconds")
    id: list[int] = Field(description="29-bit extended CAN identifiers")
    data: list[str] = Field(description="payload as hex, at most 8 bytes (DLC = len/2)")


class PacketDoc(BaseModel):
    """The logger packet (JSON or msgpack; msgpack may carry t/v as float64 little-endian bin)."""

    seq: int = Field(ge=0, description="device sequence number; a retry reuses it with identical content")
    sent_at: float | None = Field(default=None, description="when the logger sent it (epoch s)")
    truck: str | None = Field(default=None, description="registration the logger is installed in (optional)")
    ignition: list[IgnitionEvent] = Field(default_factory=list)
    signals: dict[str, SignalColumns] = Field(
        default_factory=dict, description="canonical Table 2-1 signal name → columns"
    )
    can_frames: CanFrames | None = None

    model_config = {
        "json_schema_extra": {
            "examples": [
                {
                    "seq": 0,
                    "sent_at": 1490083210.0,
                    "ignition": [{"t": 1490083200.0, "on": True}],
                    "signals": {
                        "wheel_speed": {"t": [1490083200.0, 1490083200.05], "v": [0.0, 0.4]},
                        "engine_speed": {"t": [1490083200.0, 1490083200.02], "v": [612.5, 615.0]},
                    },
                }
            ]
        }
    }


class IngestReply(BaseModel):
    status: Literal["accepted", "duplicate"]
    seq: int
    packet_id: int
    samples: int = Field(description="samples stored by this packet (or by the original, for a duplicate)")
    trip_ids: list[int]
    can: dict[str, int] | None = Field(
        default=None,
        description="per-frame counts when CAN frames were sent: "
        "frames, decoded, unknown_pgn (kept raw), invalid (dropped: DLC > 8, "
        "malformed id or data), truncated_multipacket, out_of_order, …",
    )
    can_rejects: list[dict[str, Any]] | None = Field(
        default=None, description="the dropped frames: index, field, reason (first 20)"
    )


class DeviceSequence(BaseModel):
    """``GET /v1/ingest/sequence``: where the calling device's packet numbering stands, so a logger (or
    ``haulwise replay``) that lost its counter continues it instead of reusing numbers (a reused ``seq``
    with other content is a 409)."""

    device_id: int
    packets: int = Field(description="packets stored for this device")
    next_seq: int = Field(description="one past the highest stored seq (0 for a device that sent nothing)")
    seq_at: int | None = Field(
        default=None,
        description="with ?at=T: the seq of the device's first stored packet whose time range holds T "
        "(the data from T was sent before: resending from this seq is idempotent); null when none",
    )
