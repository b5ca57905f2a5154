"""The logger's wire packet: how a trip is cut into ~10 s packets for the ingest API.

A packet is a JSON (or msgpack) document::

    {
      "seq": 17,                              # device sequence number, >= 0, unique per device
      "sent_at": 1490083210.0,                # optional: when the logger sent it [epoch s]
      "truck": "HW-01",                       # optional: registration of the truck (403 if not the key's)
      "ignition": [{"t": 1490083200.0, "on": true}],        # optional ignition events
      "signals": {                            # columnar arrays per Table 2-1 signal, wire units
        "wheel_speed": {"t": [1490083200.00, 1490083200.05], "v": [52.3, 52.4]},
        "engine_speed": {"t": [...], "v": [...]}
      },
      "can_frames": {"t": [...], "id": [...], "data": ["0011223344556677", ...]}   # optional raw CAN
    }

Timestamps are epoch seconds (float64); within a signal they must not decrease. ``ignition``
events are the ``ignition`` signal of :mod:`pipelines.signals` (1 = on, 0 = off).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipelines.tripdata import RawTrip


def packetize(trip: RawTrip, packet_s: float = 10.0, first_seq: int = 0) -> list[dict[str, Any]]:
    """Cut ``trip`` into consecutive packets of ``packet_s`` seconds [s] of data each.

    Every sample lands in exactly one packet; packets with no samples are not produced. The ``seq``
    numbers count up from ``first_seq``. ``sent_at`` is the end of the packet's time window.
    """
    if not packet_s > 0:
        raise ValueError(f"packet_s must be > 0, got {packet_s!r}")
    t0 = trip.t_start_s
    if not np.isfinite(t0):
        return []
    n_packets = int(np.floor((trip.t_end_s - t0) / packet_s)) + 1
    # per signal: split indices at the packet boundaries
    edges = t0 + packet_s * np.arange(1, n_packets)
    splits = {name: np.searchsorted(s.t_s, edges, side="left") for name, s in trip.signals.items()}
    packets: list[dict[str, Any]] = []
    seq = first_seq
    for k in range(n_packets):
        sig: dict[str, dict[str, list[float]]] = {}
        ignition: list[dict[str, Any]] = []
        for name, s in trip.signals.items():
            idx = splits[name]
            lo = 0 if k == 0 else int(idx[k - 1])
            hi = len(s) if k == n_packets - 1 else int(idx[k])
            if hi <= lo:
                continue
            if name == "ignition":
                ignition = [
                    {"t": float(t), "on": bool(v >= 0.5)}
                    for t, v in zip(s.t_s[lo:hi].tolist(), s.values[lo:hi].tolist(), strict=True)
                ]
            else:
                sig[name] = {"t": s.t_s[lo:hi].tolist(), "v": s.values[lo:hi].tolist()}
        if not sig and not ignition:
            continue
        pkt: dict[str, Any] = {"seq": seq, "sent_at": float(t0 + packet_s * (k + 1)), "signals": sig}
        if ignition:
            pkt["ignition"] = ignition
        packets.append(pkt)
        seq += 1
    return packets
